"""The safety rules (``aitsm_control.control.safety``) and the core's ``record_applied``, ROS-free.

The process-level behaviour (the controller's watchdog, the simulator's command timeout,
kill -9 of either) is in ``test_faults.py``.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aitsm_control.control import safety
from aitsm_control.core import make_controller

DT = 0.001
OK_VALUES = {'state_timeout': 0.01, 'effort_rate_limit': [0.0, 0.0],
             'position_limits_lower': [-math.inf, -math.inf],
             'position_limits_upper': [math.inf, math.inf], 'fault_hold_time': 0.2,
             'resume_max_fault': 1.0, 'resume_max_error': 0.05}


# ------------------------------------------------------------------ watchdog
class TestWatchdog:
    def test_waits_for_the_first_message(self):
        w = safety.Watchdog(0.01)
        assert w.state == 'waiting'
        assert w.check(100.0) is None and not w.faulted   # nothing to watch yet

    def test_trips_once_past_the_timeout_and_stays_faulted(self):
        w = safety.Watchdog(0.01)
        w.feed(1.0)
        assert w.check(1.0099) is None      # within the timeout: not yet
        assert w.check(1.0101) == 'tripped'
        assert w.faulted and w.trips == 1
        assert w.detection_age == pytest.approx(0.0101)
        assert w.check_gap == pytest.approx(0.0002)   # the first check after the deadline
        for k in range(100):                # every later tick is still faulted
            assert w.check(1.011 + k * DT) is None
            assert w.faulted
        assert w.trip_text('JointState', 'state_timeout') == (
            'no valid JointState for 10.1 ms (state_timeout 10 ms, checked 0.2 ms after the '
            'last check in time)')
        assert w.trips == 1

    def test_recovers_at_the_first_message_without_a_recovery_time(self):
        w = safety.Watchdog(0.01)
        w.feed(0.0)
        assert w.check(0.02) == 'tripped'
        w.feed(0.5)
        assert w.check(0.5005) == 'recovered'
        assert not w.faulted and w.last_fault_duration == pytest.approx(0.4805)
        assert w.check(0.505) is None

    def test_recovery_time_needs_an_unbroken_stream(self):
        w = safety.Watchdog(0.01, recovery_time=0.01)
        w.feed(0.0)
        assert w.check(0.011) == 'tripped'
        w.feed(0.1)                          # one stray message
        assert w.check(0.1005) is None and w.faulted
        assert w.check(0.2) is None and w.faulted    # and it stopped again
        for k in range(11):                  # then 1 kHz for 10 ms
            w.feed(0.3 + k * DT)
            event = w.check(0.3 + k * DT + 0.0005)
        assert event == 'recovered'

    def test_a_late_tick_defers_the_trip_by_one_check(self):
        w = safety.Watchdog(0.01)
        w.feed(0.0)
        assert w.check(0.02, late=True) is None      # our own tick was late: wait one
        w.feed(0.0205)                               # the queued message
        assert w.check(0.021) is None and not w.faulted
        assert w.check(0.04, late=True) is None
        assert w.check(0.041, late=True) == 'tripped'  # deferred once only

    @settings(max_examples=200, deadline=None)
    @given(gaps=st.lists(st.floats(0.0, 0.05), min_size=1, max_size=200),
           timeout=st.floats(0.002, 0.03))
    def test_faulted_exactly_when_the_newest_message_is_too_old(self, gaps, timeout):
        # A message every gap, a check every millisecond in between (no late ticks): at
        # every check, faulted <=> some check since the last message saw age > timeout.
        w = safety.Watchdog(timeout)
        t = 0.0
        w.feed(t)
        for gap in gaps:
            checks = np.arange(t + DT, t + gap, DT)
            for c in checks:
                w.check(c)
                assert w.faulted == (c - t > timeout)
            t += gap
            w.feed(t)
            w.check(t)
            assert not w.faulted


def test_stamp_order():
    s = safety.StampOrder()
    assert s.accept(10) and s.accept(11)
    assert not s.accept(11) and not s.accept(5)
    assert s.accept(12)
    s.forget()
    assert s.accept(1)


# ------------------------------------------------------------------ limits
def test_rate_limit_bounds_the_step_per_tick():
    prev = np.array([1.0, -1.0])
    step = np.array([0.1, np.inf])
    out, limited = safety.limit_rate(np.array([5.0, 30.0]), prev, step)
    np.testing.assert_allclose(out, [1.1, 30.0])
    assert limited.tolist() == [True, False]
    out, limited = safety.limit_rate(np.array([0.95, -1.0]), prev, step)
    np.testing.assert_allclose(out, [0.95, -1.0])
    assert not limited.any()


@settings(max_examples=300, deadline=None)
@given(tau=st.floats(-50, 50), q=st.floats(-3, 3), dq=st.floats(-5, 5),
       lower=st.floats(-2, 0), width=st.floats(0.01, 2))
def test_position_rule_never_pushes_further_out(tau, q, dq, lower, width):
    upper = lower + width
    out, limited = safety.position_limited(np.array([tau]), np.array([q]), np.array([dq]),
                                           np.array([lower]), np.array([upper]))
    (o,) = out
    if q <= lower and dq <= 0.0:
        assert o >= 0.0          # never further down
    if q >= upper and dq >= 0.0:
        assert o <= 0.0          # never further up
    assert o in (tau, 0.0)       # either untouched or zeroed
    assert limited[0] == (o != tau)
    if lower < q < upper:
        assert o == tau          # inside the range nothing changes


def test_position_rule_cases():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    # beyond the lower limit, still: pushing down refused, pushing back allowed
    out, _ = safety.position_limited(np.array([-5.0, 5.0]), np.array([-1.2, -1.2]),
                                     np.zeros(2), lo, hi)
    np.testing.assert_array_equal(out, [0.0, 5.0])
    # beyond the upper limit and already moving back in: anything goes (braking the return)
    out, limited = safety.position_limited(np.array([5.0, -5.0]), np.array([1.2, 1.2]),
                                           np.array([-0.1, -0.1]), lo, hi)
    np.testing.assert_array_equal(out, [5.0, -5.0])
    assert not limited.any()
    # no limits: never limited
    inf = np.full(2, math.inf)
    out, limited = safety.position_limited(np.array([40.0, -40.0]), np.array([1e3, -1e3]),
                                           np.zeros(2), -inf, inf)
    assert not limited.any()


@settings(max_examples=200, deadline=None)
@given(tau=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    min_size=2, max_size=2))
def test_safe_command_is_always_finite_and_within_the_limit(tau):
    limit = np.array([40.0, 30.0])
    out, nonfinite = safety.safe_command(tau, limit)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= limit)
    assert nonfinite == (not all(math.isfinite(v) for v in tau))
    if nonfinite:
        assert np.all(out == 0.0)


def _limits_reference(tau, prev, step, q, dq, lower, upper, limit):
    """The controller's stages one by one, with the numpy functions."""
    out, rate = safety.limit_rate(tau, prev, step)
    out, pos = safety.position_limited(out, q, dq, lower, upper)
    out, nonfinite = safety.safe_command(out, limit)
    return out, rate.astype(float) + 2.0 * pos, not nonfinite


_ANY = st.floats(allow_nan=True, allow_infinity=True, width=64)
_FINITE = st.floats(-100.0, 100.0)


@settings(max_examples=500, deadline=None)
@given(tau=st.lists(_ANY, min_size=3, max_size=3),
       prev=st.lists(st.floats(-40.0, 40.0), min_size=3, max_size=3),
       step=st.lists(st.one_of(st.just(math.inf), st.floats(0.0, 50.0)), min_size=3,
                     max_size=3),
       q=st.lists(_FINITE, min_size=3, max_size=3),
       dq=st.lists(_FINITE, min_size=3, max_size=3),
       lower=st.lists(st.one_of(st.just(-math.inf), st.floats(-2.0, 0.0)), min_size=3,
                      max_size=3),
       upper=st.lists(st.one_of(st.just(math.inf), st.floats(0.0, 2.0)), min_size=3,
                      max_size=3))
def test_the_compiled_limits_equal_the_numpy_stages(tau, prev, step, q, dq, lower, upper):
    args = [np.array(v, dtype=float) for v in (tau, prev, step, q, dq, lower, upper)]
    limit = np.array([40.0, 30.0, 20.0])
    want, want_flags, want_finite = _limits_reference(*args, limit)
    out, flags = np.full(3, np.nan), np.full(3, np.nan)
    finite = safety.limit_command(*args, limit, out, flags)
    assert finite == want_finite
    np.testing.assert_array_equal(out, want)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= limit)
    if finite:  # the flags say what changed, when there was something to change
        np.testing.assert_array_equal(flags, want_flags)


def test_the_compiled_limits_by_hand():
    inf = np.full(2, np.inf)
    out, flags = np.empty(2), np.empty(2)
    # rate limit 0.5 N m per tick from (1, 1); joint 2 at its upper limit pushing further
    assert safety.limit_command(np.array([3.0, 5.0]), np.array([1.0, 1.0]),
                                np.array([0.5, 0.5]), np.array([0.0, 1.0]), np.zeros(2),
                                -inf, np.array([inf[0], 1.0]), np.array([40.0, 40.0]),
                                out, flags)
    np.testing.assert_array_equal(out, [1.5, 0.0])    # 1 + 0.5 > 0 at the upper limit: 0
    np.testing.assert_array_equal(flags, [1.0, 3.0])
    assert not safety.limit_command(np.array([np.nan, 5.0]), np.zeros(2), inf, np.zeros(2),
                                    np.zeros(2), -inf, inf, np.array([40.0, 40.0]), out, flags)
    np.testing.assert_array_equal(out, [0.0, 0.0])


# ------------------------------------------------------------------ parameters
def test_safety_values_accept_the_defaults_and_limits():
    v = safety.check_safety_values(OK_VALUES, 2, DT)
    assert v.state_timeout == 0.01
    assert np.all(np.isinf(v.max_step(DT)))
    v = safety.check_safety_values({**OK_VALUES, 'effort_rate_limit': [1000, 0.0],
                                    'position_limits_lower': [-1.0, -math.inf],
                                    'position_limits_upper': [1, 2.0]}, 2, DT)
    np.testing.assert_allclose(v.max_step(DT), [1.0, np.inf])
    np.testing.assert_array_equal(v.position_upper, [1.0, 2.0])
    defaults = {p.name: p.default_value(2) for p in safety.SAFETY_PARAMS}
    assert safety.check_safety_values(defaults, 2, DT).state_timeout == 0.01


@pytest.mark.parametrize('change, phrase', [
    ({'state_timeout': 0.0}, "'state_timeout' = 0.0 is out of range: must be finite and >= 2"),
    ({'state_timeout': 0.0015}, 'out of range'),
    ({'state_timeout': math.inf}, 'out of range'),
    ({'state_timeout': math.nan}, 'out of range'),
    ({'state_timeout': 'fast'}, 'expected a number'),
    ({'state_timeout': True}, 'expected a number'),
    ({'fault_hold_time': -0.1}, "'fault_hold_time' = -0.1 is out of range"),
    ({'fault_hold_time': 1e300}, "'fault_hold_time' = 1e+300 is out of range"),
    ({'resume_max_fault': math.nan}, "'resume_max_fault' = nan is out of range"),
    ({'resume_max_error': 4.0}, "'resume_max_error' = 4.0 is out of range"),
    ({'effort_rate_limit': [1.0]}, "'effort_rate_limit' = [1.0] has 1 values, expected 2"),
    ({'effort_rate_limit': [-1.0, 0.0]}, 'each value must be >= 0'),
    ({'effort_rate_limit': [math.inf, 0.0]}, 'finite and >= 0'),
    ({'effort_rate_limit': True}, 'expected a list of 2 numbers'),
    ({'effort_rate_limit': ['a', 'b']}, 'expected a list of 2 numbers'),
    ({'position_limits_lower': [math.nan, 0.0]}, 'NaN is not a limit'),
    ({'position_limits_lower': [1.0, 0.0], 'position_limits_upper': [1.0, 1.0]},
     'position_limits_lower < position_limits_upper'),
    ({'position_limits_upper': [1.0, 2.0, 3.0]}, 'has 3 values, expected 2'),
])
def test_safety_values_refused_with_the_rule(change, phrase):
    with pytest.raises(ValueError) as info:
        safety.check_safety_values({**OK_VALUES, **change}, 2, DT)
    assert phrase in str(info.value)


def test_divergence():
    assert safety.divergence([0.1, -3.0], [1.0, 2.0]) is None
    assert 'non-finite' in safety.divergence([math.nan, 0.0], [0.0, 0.0])
    assert 'non-finite' in safety.divergence([0.0, 0.0], [math.inf, 0.0])
    assert '|q| > 1000 rad' in safety.divergence([1e3 + 1, 0.0], [0.0, 0.0])
    assert '|dq| > 10000 rad/s' in safety.divergence([0.0, 0.0], [0.0, -2e4])


# ------------------------------------------------------------------ record_applied
@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_record_applied_makes_tde_see_the_applied_torque(kind):
    """w_hat = tau[k-d] - m_bar ddq: with the applied torque recorded, two laws, one told
    about a rate-limited command and one run on a history that held it from the start,
    agree exactly; one not told differs."""
    from aitsm_control.core import load_params_file

    values = load_params_file('config/' + kind + '.yaml')
    told, not_told = (make_controller(kind, values, DT) for _ in range(2))
    q0 = np.array([0.05, -0.05])
    for law in (told, not_told):
        law.reset(q0, [10.0, 2.0])
    d = told.d
    applied = []
    for k in range(3 * d):
        q = q0 + 1e-4 * k
        qd = np.array([0.2, 0.1])
        a = told.step(q, qd, np.zeros(2), np.zeros(2))
        b = not_told.step(q, qd, np.zeros(2), np.zeros(2))
        if k < d:       # identical until the recorded torques reach the estimate
            np.testing.assert_array_equal(a, b)
        limited = np.clip(a, 9.0, 11.0)        # a stage after the law changed it
        told.record_applied(limited)
        applied.append(limited)
        if k >= d:
            # the estimate of this tick used tau[k-d], the torque applied d ticks ago
            w = told.diagnostics()['w_hat'] + told.gains.m_bar * \
                told.diagnostics()['ddq_delayed']
            np.testing.assert_allclose(w, applied[k - d], rtol=0, atol=1e-9)
    assert not np.allclose(told.diagnostics()['w_hat'], not_told.diagnostics()['w_hat'])
    with pytest.raises(ValueError, match='finite'):
        told.record_applied([math.nan, 0.0])


def test_docs_hold_the_generated_safety_table():
    from pathlib import Path

    from aitsm_control.ros.parameters import safety_table_markdown

    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'safety.md').read_text()
    assert safety_table_markdown() in doc, 'paste ros_params.safety_table_markdown()'
