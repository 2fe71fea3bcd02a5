"""control.plausibility: envelope, jump and reference rules, faults and re-acquisition."""

import doctest
import math

import numpy as np
import pytest

from aitsm_control.control import plausibility
from aitsm_control.control.plausibility import (
    DEFAULT_ENCODER_STEP_RAD,
    DEFAULT_ENVELOPE_RAD,
    FAULTED,
    RECOVERED,
    PlausibilityChecker,
    PlausibilityLimits,
)

DT = 0.001


def checker(**overrides):
    return PlausibilityChecker(PlausibilityLimits.default(2, **overrides), ['j1', 'j2'])


def test_default_limits():
    lim = PlausibilityLimits.default(2)
    np.testing.assert_array_equal(lim.position_min, [-4 * math.pi] * 2)
    np.testing.assert_array_equal(lim.position_max, [4 * math.pi] * 2)
    np.testing.assert_array_equal(lim.max_velocity, [20.0, 20.0])
    np.testing.assert_allclose(lim.encoder_step, [math.radians(0.045)] * 2, rtol=1e-15)
    assert (lim.implausible_limit, lim.recovery_points) == (5, 10)


def test_envelope():
    c = checker()
    assert c.check(np.array([DEFAULT_ENVELOPE_RAD, -DEFAULT_ENVELOPE_RAD]), 0.0) is None
    reason = c.check(np.array([0.0, 1e6]), 1.0)
    assert reason == 'j2 q = 1e+06 rad outside [-12.57, 12.57]'
    assert (c.dropped, c.consecutive) == (1, 1)
    # An infinite side is no bound: a continuous joint.
    c = checker(position_max=[math.inf, 1.0])
    assert c.check(np.array([1e6, 0.0]), 0.0) is None


def test_jump_allowance_by_hand():
    # Allowance max_velocity * dt + encoder_step = 2 * 0.01 + 0.001 = 0.021 rad in 10 ms.
    c = checker(max_velocity=2.0, encoder_step=0.001)
    assert c.check(np.array([0.0, 0.0]), 0.0) is None
    assert c.check(np.array([0.021, -0.021]), 0.01) is None
    reason = c.check(np.array([0.021 + 0.0211, 0.0]), 0.02)
    assert reason.startswith('j1 jumped 0.0211 rad in 10 ms') and 'j2' not in reason
    # Dropped points leave the reference where it was: 30 ms after it, 0.061 rad is fine.
    assert c.check(np.array([0.021 + 0.061, -0.021]), 0.04) is None


def test_encoder_count_at_rest_is_plausible():
    # One count back and forth within one sample of 1 ms at standstill: the encoder step.
    c = checker()
    q = np.array([0.1, 0.2])
    assert c.check(q, 0.0) is None
    for k in range(1, 50):
        step = DEFAULT_ENCODER_STEP_RAD * (k % 2)
        assert c.check(q + step, k * DT) is None
    assert c.dropped == 0


def test_fault_after_a_run_and_recovery_after_plausible_points():
    c = checker()
    q = np.array([0.1, -0.1])
    assert c.check(q, 0.0) is None
    events = []
    for k in range(1, 5):
        assert c.check(np.array([1e6, 1e6]), k * DT) is not None
        events.append(c.last_event)
    assert events == [None] * 4 and not c.faulted
    c.check(np.array([1e6, 1e6]), 5 * DT)
    assert c.faulted and c.last_event == FAULTED and c.faults == 1
    c.check(np.array([1e6, 1e6]), 6 * DT)
    assert c.last_event is None and c.faults == 1
    # The real driver is back: plausible points are accepted (None) but the fault holds
    # for recovery_points of them in a row.
    for k in range(7, 16):
        assert c.check(q, k * DT) is None
        assert c.faulted
    assert c.check(q, 16 * DT) is None
    assert not c.faulted and c.last_event == RECOVERED and c.recoveries == 1
    assert c.dropped == 6 and c.consecutive == 0


def test_a_bad_first_sample_does_not_lock_out_the_real_driver():
    # The first sample is plausible on its own but wrong (10 rad); the real samples then all
    # jump from it. After a fault, the real ones (a chain plausible among themselves)
    # become the reference: accepted again, fault over.
    c = checker()
    assert c.check(np.array([10.0, 10.0]), 0.0) is None
    accepted = []
    for k in range(1, 100):
        q = np.array([0.1 + 0.001 * k, -0.1])
        accepted.append(c.check(q, k * DT) is None)
    first = accepted.index(True)
    # The chain starts at k = 1 ms; it is taken up once it spans reacquire_time (50 ms):
    # at k = 51 ms, or 52 where 0.051 - 0.001 rounds below 0.05.
    assert first in (50, 51)
    assert all(accepted[first:])
    assert c.reacquired == 1 and c.faults == 1 and c.recoveries == 1 and not c.faulted


def test_bogus_points_between_real_ones_are_never_taken_up_and_are_a_fault():
    # Bogus points between real ones (a second publisher) never form a long enough chain:
    # the real ones keep being accepted, the bogus ones dropped, and the reference never
    # moves to them. Every point breaks the stream: after 2 * implausible_limit breaks
    # within BREAK_WINDOW_S, a fault that holds while they go on.
    c = checker()
    real = np.array([0.1, -0.1])
    assert c.check(real, 0.0) is None
    faulted_at = None
    for k in range(1, 200, 2):
        assert c.check(np.array([5.0, 5.0]), k * DT) is not None   # a second publisher
        assert c.check(real, (k + 1) * DT) is None
        if c.faulted and faulted_at is None:
            faulted_at = k
    assert faulted_at == 9        # the 10th break: the real point at k + 1 = 10 ms
    assert c.faulted and c.reacquired == 0 and c.faults == 1
    assert c.fault_reason.startswith('conflicting sources: 10 points jumped')
    assert c.dropped == 100 and c.breaks == 200
    # The second source stops: the fault ends once no point has broken the stream for
    # BREAK_WINDOW_S (the last break was the real point at 200 ms), with recovery_points
    # real points in a row.
    recovered_at = None
    for k in range(201, 400):
        assert c.check(real, k * DT) is None
        if recovered_at is None and not c.faulted:
            recovered_at = k
    # 100 ms after the last break (k = 300, or 301 where 0.3 - 0.2 rounds below 0.1),
    # then the 10th plausible point.
    assert recovered_at in (309, 310)
    assert not c.faulted and c.recoveries == 1


def test_a_real_stream_never_breaks():
    # Joints at up to 0.9 max_velocity, read by the encoder (quantized to its counts):
    # no break, ever.
    c = checker(max_velocity=10.0)
    step = DEFAULT_ENCODER_STEP_RAD
    for k in range(5000):
        t = k * DT
        q = np.round(np.array([3.0 * math.sin(3.0 * t), -3.0 * math.cos(3.0 * t)]) / step)
        assert c.check(q * step, t) is None
    assert c.breaks == 0 and c.faults == 0


def test_a_second_source_that_starves_the_driver_for_a_while_is_not_taken_up():
    # The second source's samples overwrite the driver's in a keep-last-1 queue: runs of
    # up to 40 of its samples (8 ms at 5 kHz) between two of the driver's. Its chain is
    # long enough in points, never in time, and the driver's samples are never dropped.
    c = checker()
    real = np.array([0.1, -0.1])
    t = 0.0
    assert c.check(real, t) is None
    rng = np.random.default_rng(0)
    for _ in range(300):
        for _ in range(int(rng.integers(1, 41))):
            t += 0.0002
            assert c.check(real + [0.5, -0.5], t) is not None
        t += 0.0002
        assert c.check(real, t) is None
    assert c.reacquired == 0 and c.faults > 0


def test_a_second_source_that_fits_the_grown_allowance_is_not_accepted():
    # The driver is starved for 30 ms (its samples overwritten by the second source's):
    # the allowance has grown to 0.6 rad, which the second source's 0.5 rad offset fits.
    # Its points continue the ones dropped before, so they are dropped too; the driver's
    # next point, near the last accepted one, is accepted.
    c = checker()
    real = np.array([0.1, -0.1])
    assert c.check(real, 0.0) is None
    other = real + [0.5, -0.5]
    for k in range(1, 150):
        reason = c.check(other, k * 0.0002)
        assert reason is not None, k
    assert 'continues the' in reason and 'a second source' in reason
    assert c.check(real + 0.001, 0.030) is None
    assert c.reacquired == 0
    # A small glitch is not a second source: the next real point is nearer the last
    # accepted one and is accepted.
    c = checker()
    assert c.check(real, 0.0) is None
    assert c.check(real + 0.05, 0.001) is not None       # 0.05 rad in 1 ms: a glitch
    assert c.check(real + 0.004, 0.003) is None


def test_two_disagreeing_sources_without_the_real_one_stay_faulted():
    c = checker()
    assert c.check(np.array([0.0, 0.0]), 0.0) is None
    for k in range(1, 200):
        bogus = np.array([5.0, 5.0]) if k % 2 else np.array([-5.0, -5.0])
        assert c.check(bogus, k * DT) is not None
    assert c.faulted and c.faults == 1 and c.reacquired == 0


def test_reference_rules():
    c = checker(max_velocity=1.0, max_acceleration=10.0)
    assert c.check(np.zeros(2), 0.0, np.array([1.0, -1.0]), np.array([10.0, 0.0])) is None
    reason = c.check(np.zeros(2), DT, np.array([0.5, 1.5]), np.zeros(2))
    assert reason == 'j2 velocity 1.5 rad/s beyond max_velocity 1'
    reason = c.check(np.zeros(2), 2 * DT, np.zeros(2), np.array([-11.0, 0.0]))
    assert reason == 'j1 acceleration -11 rad/s^2 beyond max_acceleration 10'
    # A reference of 1e6 rad for 5 ms, then sane again: five drops (a fault), the sane
    # points are plausible from the last accepted one.
    for k in range(3, 8):
        assert c.check(np.full(2, 1e6), k * DT) is not None
    assert c.faulted
    for k in range(8, 18):
        assert c.check(np.zeros(2), k * DT) is None
    assert not c.faulted


def test_reference_without_the_jump_rule_may_step():
    c = PlausibilityChecker(PlausibilityLimits.default(2), jumps=False)
    assert c.check(np.zeros(2), 0.0, np.zeros(2), np.zeros(2)) is None
    assert c.check(np.array([1.0, -2.0]), DT, np.zeros(2), np.zeros(2)) is None  # a step
    assert c.check(np.array([1e6, 0.0]), 2 * DT, np.zeros(2), np.zeros(2)) is not None


def test_sample_check_form_takes_the_stamp_in_ns():
    c = checker(max_velocity=1.0, encoder_step=0.0)
    assert c(np.zeros(2), 1_000_000_000) is None
    assert c(np.array([0.0011, 0.0]), 1_001_000_000) is not None   # 1.1 rad/s over 1 ms
    assert c(np.array([0.0019, 0.0]), 1_002_000_000) is None       # 0.95 rad/s over 2 ms


def test_forget_checks_only_the_envelope_next():
    c = checker()
    assert c.check(np.zeros(2), 0.0) is None
    c.forget()
    assert c.check(np.array([5.0, -5.0]), DT) is None


@pytest.mark.parametrize('overrides, message', [
    ({'position_min': [1.0, 0.0], 'position_max': [0.0, 1.0]}, 'must be below position_max'),
    ({'max_velocity': [0.0, 1.0]}, "'max_velocity'.*> 0"),
    ({'max_velocity': [math.inf, 1.0]}, "'max_velocity'.*finite"),
    ({'encoder_step': -1.0}, "'encoder_step'.*>= 0"),
    ({'position_min': [math.nan, 0.0]}, 'NaN is not a limit'),
    ({'max_velocity': [1.0, 1.0, 1.0]}, 'one value per joint'),
    ({'implausible_limit': 0}, "'implausible_limit'.*integer >= 1"),
    ({'recovery_points': 2.5}, "'recovery_points'.*integer >= 1"),
])
def test_bad_limits_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        PlausibilityLimits.default(2, **overrides)


def test_docstring_examples():
    result = doctest.testmod(plausibility)
    assert result.attempted > 0 and result.failed == 0


def test_envelope_by_hand():
    lo, hi = plausibility.envelope([-1.0, -math.inf], [math.inf, 2.0], 0.1)
    np.testing.assert_allclose(lo, [-1.1, -DEFAULT_ENVELOPE_RAD], rtol=0, atol=1e-15)
    np.testing.assert_allclose(hi, [DEFAULT_ENVELOPE_RAD, 2.1], rtol=0, atol=1e-15)
    lo, hi = plausibility.envelope([-1.0, -math.inf], [math.inf, 2.0])
    np.testing.assert_array_equal(lo, [-1.0, -DEFAULT_ENVELOPE_RAD])
    np.testing.assert_array_equal(hi, [DEFAULT_ENVELOPE_RAD, 2.0])
