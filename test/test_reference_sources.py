"""Reference sources of the control loop: hold, and a trajectory in force from its start."""

import math

import numpy as np
import pytest

from aitsm_control.control.reference_sources import HoldSource, SinusoidSource, TrajectorySource
from aitsm_control.control.trajectory import validate_trajectory
from aitsm_control.core import SinusoidReference

NAMES = ('joint1', 'joint2')
S = 1_000_000_000  # ns per s


def sinusoid():
    return SinusoidSource(SinusoidReference(amplitude=[0.5, 0.5], period=[4.0, 4.0]))


def one_point(q, t=1.0):
    return validate_trajectory(NAMES, NAMES, [t], [q], [[0.0, 0.0]], [[0.0, 0.0]])


def test_hold_holds_the_position_it_was_activated_with_at_rest():
    hold = HoldSource(2)
    q = np.array([0.3, -0.2])
    hold.activate(5, q, q, np.ones(2), np.ones(2))
    q[:] = 9.0  # the source keeps its own copy
    for t, now in ((0.0, 5), (10.0, 10 * S)):
        qd, dqd, ddqd = hold.sample(t, now)
        np.testing.assert_array_equal(qd, [0.3, -0.2])
        np.testing.assert_array_equal(dqd, [0.0, 0.0])
        np.testing.assert_array_equal(ddqd, [0.0, 0.0])


def test_hold_activated_again_holds_the_new_position():
    hold = HoldSource(2)
    hold.activate(0, np.zeros(2), np.array([0.1, 0.1]), np.zeros(2), np.zeros(2))
    hold.activate(0, np.zeros(2), np.array([-0.4, 0.2]), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(hold.sample(0.0, 0)[0], [-0.4, 0.2])


def test_trajectory_starting_now_starts_from_the_previous_desired_state():
    previous = sinusoid()
    t0, now0 = 0.7, 3 * S
    qd0, dqd0, ddqd0 = (np.array(x) for x in previous.sample(t0, now0))
    src = TrajectorySource(one_point([0.2, -0.1], t=2.0), 0, previous)
    assert not src.started
    qd, dqd, ddqd = src.sample(t0, now0)
    assert src.started
    # Cubic/quintic from the desired state in force: no jump in position, velocity or
    # acceleration at the switch.
    np.testing.assert_allclose(qd, qd0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd, dqd0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ddqd, ddqd0, rtol=0, atol=1e-6)
    # The point is reached on time, then held at rest.
    qd, dqd, ddqd = src.sample(t0 + 2.0, now0 + 2 * S)
    np.testing.assert_allclose(qd, [0.2, -0.1], rtol=0, atol=1e-12)
    assert src.done(now0 + 2 * S) and src.time_left(now0 + 3 * S) == 0.0
    np.testing.assert_array_equal(src.sample(t0 + 9.0, now0 + 9 * S)[1], [0.0, 0.0])


def test_before_its_start_time_the_previous_reference_goes_on():
    previous = sinusoid()
    start = 10 * S
    src = TrajectorySource(one_point([0.2, -0.1], t=1.0), start, previous)
    for k in range(5):
        now = 9 * S + k * 200_000_000
        t = now * 1e-9
        np.testing.assert_array_equal(src.sample(t, now)[0], previous.sample(t, now)[0])
        assert not src.started
    assert math.isclose(src.time_left(9 * S), 2.0)
    qd_prev = np.array(previous.sample(10.0, start)[0])
    qd = src.sample(10.0, start)[0]
    assert src.started
    np.testing.assert_allclose(qd, qd_prev, rtol=0, atol=1e-12)
    np.testing.assert_allclose(src.sample(11.0, start + S)[0], [0.2, -0.1], rtol=0,
                               atol=1e-12)


def test_a_trajectory_that_ended_before_its_start_is_refused_and_the_previous_goes_on():
    previous = sinusoid()
    reasons = []
    # Stamped 5 s ago with its only point at 1 s: every point is already due.
    src = TrajectorySource(one_point([0.2, -0.1], t=1.0), 5 * S, previous,
                           on_reject=reasons.append)
    now = 10 * S
    qd = src.sample(10.0, now)[0]
    np.testing.assert_array_equal(qd, previous.sample(10.0, now)[0])
    assert len(reasons) == 1 and 'past' in reasons[0]
    assert src.rejection == reasons[0] and not src.started
    np.testing.assert_array_equal(src.sample(10.5, now + S // 2)[0],
                                  previous.sample(10.5, now + S // 2)[0])
    assert len(reasons) == 1  # refused once, not every tick


@pytest.mark.parametrize('velocity_limit', [0.05])
def test_a_first_segment_too_fast_for_the_velocity_limit_is_refused(velocity_limit):
    previous = HoldSource(2)
    previous.activate(0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    traj = validate_trajectory(NAMES, NAMES, [0.5], [[0.3, 0.0]], [[0.0, 0.0]],
                               [[0.0, 0.0]], velocity_limit=velocity_limit)
    reasons = []
    src = TrajectorySource(traj, 0, previous, on_reject=reasons.append)
    np.testing.assert_array_equal(src.sample(0.0, S)[0], [0.0, 0.0])
    assert reasons and 'velocity' in reasons[0]


def test_a_trajectory_replacing_one_in_progress_starts_from_where_it_is():
    hold = HoldSource(2)
    hold.activate(0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    first = TrajectorySource(one_point([1.0, 1.0], t=2.0), 0, hold)
    first.sample(0.0, 0)
    mid = first.sample(1.0, S)
    state = tuple(np.array(x) for x in mid)
    assert 0.1 < state[0][0] < 0.9 and state[1][0] > 0.1   # moving
    second = TrajectorySource(one_point([-0.5, 0.0], t=1.0), 0, first)
    qd, dqd, ddqd = second.sample(1.0, S)
    np.testing.assert_allclose(qd, state[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd, state[1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ddqd, state[2], rtol=0, atol=1e-6)
    assert second.previous is None   # the first one is let go once the second starts
    np.testing.assert_allclose(second.sample(2.0, 2 * S)[0], [-0.5, 0.0], rtol=0,
                               atol=1e-12)
