"""Joint trajectories (``aitsm_control.control.trajectory``): validation and sampling, ROS-free.

Closed forms (minimum jerk, cubic Hermite, straight lines) are the references; continuity at
the knots is checked on the public ``sample`` one nanosecond either side, with a tolerance
bounded by the next derivative, and on the segment polynomials themselves at ``tau = T``.
"""

import doctest
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P

from aitsm_control.control import trajectory as trajectory_module
from aitsm_control.control.trajectory import (
    END_TOLERANCE,
    ActiveTrajectory,
    HoldReference,
    TrajectoryRejected,
    point_to_point,
    quintic_move,
    validate_trajectory,
)

REPO = Path(__file__).resolve().parents[1]
S = 1_000_000_000          # ns per s
T0 = 1_000 * S             # activation time: any non-zero clock reading
NAMES = ('joint1', 'joint2')
LIMITS = {'position_min': [-1.0, -1.0], 'position_max': [1.0, 1.0], 'velocity_limit': [2.0, 2.0]}
GOOD = {'names': NAMES, 'time_from_start': [0.5, 1.0],
        'positions': [[0.1, 0.2], [0.3, -0.1]],
        'velocities': [[0.2, -0.1], [0.0, 0.0]],
        'accelerations': [[0.0, 0.5], [0.0, 0.0]]}


def make(joint_names=NAMES, limits=LIMITS, **overrides):
    fields = {**GOOD, **overrides}
    return validate_trajectory(joint_names, fields['names'], fields['time_from_start'],
                               fields['positions'], fields['velocities'],
                               fields['accelerations'], **limits)


def min_jerk(q0, q1, T, t):
    """Minimum-jerk rest-to-rest move and its derivatives at times ``t`` (m,) [s]."""
    s = (np.asarray(t, dtype=float) / T)[:, None]
    d = np.asarray(q1) - np.asarray(q0)
    q = q0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    dq = d / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    ddq = d / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    return q, dq, ddq


def sample_many(ref, times_ns):
    return [np.array(x) for x in zip(*(ref.sample(t) for t in times_ns), strict=True)]


# ------------------------------------------------------------------ module
def test_the_module_examples_hold():
    result = doctest.testmod(trajectory_module)
    assert result.attempted >= 5 and result.failed == 0


def test_importing_the_module_does_not_load_rclpy():
    code = ('import sys\n'
            'import aitsm_control.control.trajectory\n'
            "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
            "print('clean')\n")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    res = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert 'clean' in res.stdout


# ------------------------------------------------------------------ closed forms
def test_quintic_move_is_the_minimum_jerk_polynomial():
    q0, q1, T = np.array([0.1, -0.2]), np.array([0.7, 0.5]), 2.0
    ref = quintic_move(q0, q1, T, start_ns=T0)
    t = np.linspace(0.0, T, 41)
    qd, dqd, ddqd = sample_many(ref, [T0 + round(x * S) for x in t])
    q, dq, ddq = min_jerk(q0, q1, T, t)
    np.testing.assert_allclose(qd, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd, dq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddqd, ddq, rtol=0, atol=1e-12)
    # Its peak speed, at half time, is 15/8 of the average (the module's "not checked" note).
    np.testing.assert_allclose(dqd[20], 1.875 * (q1 - q0) / T, rtol=1e-12)
    assert ref.degree == 5 and ref.end_ns == T0 + 2 * S


def test_cubic_segment_is_the_hermite_polynomial():
    # From the state (q0, v0) at activation to one point (p1, v1) T later.
    q0, v0, p1, v1, T = np.array([0.1, -0.3]), np.array([0.4, 0.0]), np.array([0.5, 0.2]), \
        np.array([0.0, -0.6]), 0.8
    traj = validate_trajectory(NAMES, NAMES, [T], [p1], [v1], allow_moving_end=True)
    assert traj.degree == 3
    ref = traj.activate(start_ns=0, now_ns=T0, q=q0, dq=v0, ddq=[9.0, -9.0])  # ddq unused
    t = np.linspace(0.0, T, 17)
    s = (t / T)[:, None]
    h00, h10, h01, h11 = 2*s**3 - 3*s**2 + 1, s**3 - 2*s**2 + s, -2*s**3 + 3*s**2, s**3 - s**2
    q = h00 * q0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
    dq = ((6*s**2 - 6*s) * q0 + (3*s**2 - 4*s + 1) * T * v0 + (-6*s**2 + 6*s) * p1
          + (3*s**2 - 2*s) * T * v1) / T
    ddq = ((12*s - 6) * q0 + (6*s - 4) * T * v0 + (-12*s + 6) * p1 + (6*s - 2) * T * v1) / T**2
    qd, dqd, ddqd = sample_many(ref, [T0 + round(x * S) for x in t[:-1]])
    np.testing.assert_allclose(qd, q[:-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd, dq[:-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddqd, ddq[:-1], rtol=0, atol=1e-11)


def test_positions_only_give_straight_lines():
    traj = validate_trajectory(NAMES, NAMES, [1.0, 3.0], [[0.5, -0.5], [0.5, 0.5]])
    assert traj.degree == 1 and traj.velocities is None and traj.accelerations is None
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0], dq=[5.0, 5.0], ddq=[1.0, 1.0])
    for t, q, dq in [(0.0, [0.0, 0.0], [0.5, -0.5]), (0.25, [0.125, -0.125], [0.5, -0.5]),
                     (1.0, [0.5, -0.5], [0.0, 0.5]),       # the next segment's slope from here
                     (2.0, [0.5, 0.0], [0.0, 0.5]), (2.999, [0.5, 0.4995], [0.0, 0.5])]:
        qd, dqd, ddqd = ref.sample(T0 + round(t * S))
        np.testing.assert_allclose(qd, q, rtol=0, atol=1e-12, err_msg=f't={t}')
        np.testing.assert_allclose(dqd, dq, rtol=0, atol=1e-12, err_msg=f't={t}')
        np.testing.assert_array_equal(ddqd, [0.0, 0.0])
    # The position is continuous at the knot, the velocity steps (the documented cost).
    before = ref.sample(T0 + S - 1)
    np.testing.assert_allclose(before[0], [0.5, -0.5], rtol=0, atol=1e-9)
    np.testing.assert_allclose(before[1], [0.5, -0.5], rtol=0, atol=1e-12)


def quintic_three_points():
    traj = validate_trajectory(
        NAMES, NAMES, [0.4, 1.0, 1.5],
        [[0.2, -0.1], [0.5, 0.3], [0.1, 0.4]],
        [[0.8, 0.5], [-0.3, 0.2], [0.0, 0.0]],
        [[1.0, -2.0], [0.5, 3.0], [0.0, 0.0]])
    return traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0], dq=[0.1, -0.2], ddq=[0.3, 0.0]), \
        traj


def test_every_knot_is_hit_exactly_at_its_time():
    ref, traj = quintic_three_points()
    assert ref.knots_ns == (T0, T0 + 400_000_000, T0 + S, T0 + 1_500_000_000)
    np.testing.assert_allclose(np.array(ref.sample(T0)), [[0.0, 0.0], [0.1, -0.2], [0.3, 0.0]],
                               rtol=0, atol=1e-15)
    for k, knot in enumerate(ref.knots_ns[1:]):
        qd, dqd, ddqd = ref.sample(knot)
        np.testing.assert_allclose(qd, traj.positions[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(dqd, traj.velocities[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ddqd, traj.accelerations[k], rtol=0, atol=1e-12)


def derivative_bound(c, T):
    """Upper bound of |d/dtau sum c_i tau^i| on [0, T] per joint, for c (6, n)."""
    i = np.arange(c.shape[0])[:, None]
    return np.sum(i * np.abs(c) * T ** np.maximum(i - 1, 0), axis=0)


def check_continuity_at_knots(ref, orders):
    """Values 1 ns before each inner knot against those at the knot, up to ``orders``."""
    c = ref.coefficients
    for k, knot in enumerate(ref.knots_ns[1:-1]):
        T = (knot - ref.knots_ns[k]) * 1e-9
        left, right = ref.sample(knot - 1), ref.sample(knot)
        poly = c[k]
        for order in range(orders + 1):
            # A change over 1 ns is at most 1 ns times the bound of the next derivative.
            tol = 1e-9 * derivative_bound(poly, T) + 1e-12 * (1 + np.abs(right[order]))
            assert np.all(np.abs(left[order] - right[order]) <= tol), (k, order)
            poly = P.polyder(poly, axis=0)
        # The polynomial itself at tau = T equals the next point, to rounding.
        poly = c[k]
        for order in range(orders + 1):
            i = np.arange(poly.shape[0])[:, None]
            scale = np.sum(np.abs(poly) * T ** i, axis=0)
            np.testing.assert_allclose(P.polyval(T, poly), right[order], rtol=0,
                                       atol=float(1e-12 * scale.max() + 1e-14))
            poly = P.polyder(poly, axis=0)


def test_quintic_is_continuous_to_the_acceleration_at_the_knots():
    ref, _ = quintic_three_points()
    check_continuity_at_knots(ref, orders=2)


def test_cubic_is_continuous_to_the_velocity_and_steps_in_acceleration():
    traj = validate_trajectory(NAMES, NAMES, [0.5, 1.0, 1.8],
                               [[0.2, 0.1], [0.6, -0.3], [0.3, 0.0]],
                               [[0.5, -0.5], [0.1, 0.2], [0.0, 0.0]])
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0], dq=[0.0, 0.0])
    check_continuity_at_knots(ref, orders=1)
    # C1 only: the acceleration differs either side of the first knot (so the check above
    # could tell C1 from C2).
    knot = ref.knots_ns[1]
    assert np.max(np.abs(ref.sample(knot - 1)[2] - ref.sample(knot)[2])) > 0.1


def test_after_the_last_point_the_reference_holds_it_at_rest():
    ref, traj = quintic_three_points()
    assert ref.end_ns == T0 + 1_500_000_000
    assert not ref.done(ref.end_ns - 1) and ref.done(ref.end_ns)
    assert ref.time_left(T0) == pytest.approx(1.5, abs=1e-12)
    assert ref.time_left(T0 + S) == pytest.approx(0.5, abs=1e-12)
    for t in (ref.end_ns, ref.end_ns + 1, ref.end_ns + 3600 * S):
        qd, dqd, ddqd = ref.sample(t)
        np.testing.assert_array_equal(qd, traj.positions[-1])
        np.testing.assert_array_equal(dqd, [0.0, 0.0])
        np.testing.assert_array_equal(ddqd, [0.0, 0.0])
        assert ref.time_left(t) == 0.0


def test_before_activation_the_reference_is_the_activation_state():
    ref, _ = quintic_three_points()
    for t in (T0 - 1, T0 - 10 * S, 0):
        np.testing.assert_array_equal(np.array(ref.sample(t)),
                                      [[0.0, 0.0], [0.1, -0.2], [0.3, 0.0]])


def test_each_sample_is_a_new_array():
    ref, _ = quintic_three_points()
    qd, dqd, ddqd = ref.sample(T0 + 10)
    qd[:] = 99.0
    dqd[:] = 99.0
    after = ref.sample(ref.end_ns + 1)
    after[0][:] = 99.0
    assert np.all(ref.sample(T0 + 10)[0] < 1.0) and np.all(ref.sample(ref.end_ns + 1)[0] < 1.0)


# ------------------------------------------------------------------ start time
def test_stamp_zero_starts_at_activation():
    traj = make()
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0])
    assert ref.start_ns == T0 and ref.activated_ns == T0 and ref.skipped_points == 0
    assert ref.knots_ns == (T0, T0 + S // 2, T0 + S)


def test_start_in_the_future_moves_towards_the_first_point_at_once():
    traj = make()
    start = T0 + 2 * S
    ref = traj.activate(start_ns=start, now_ns=T0, q=[0.0, 0.0])
    assert ref.start_ns == start and ref.skipped_points == 0
    assert ref.knots_ns == (T0, start + S // 2, start + S)
    # The first segment is the one-point move from the state to point 0, 2.5 s long.
    alone = validate_trajectory(NAMES, NAMES, [2.5], [GOOD['positions'][0]],
                                [GOOD['velocities'][0]], [GOOD['accelerations'][0]],
                                allow_moving_end=True).activate(0, T0, [0.0, 0.0])
    for t in np.linspace(T0, start + S // 2 - 1, 7).astype(np.int64).tolist():
        np.testing.assert_allclose(np.array(ref.sample(t)), np.array(alone.sample(t)),
                                   rtol=0, atol=1e-13)
    assert np.any(ref.sample(T0 + S)[0] != 0.0)     # moving before the stamp


def test_start_in_the_past_skips_the_points_already_due():
    traj = validate_trajectory(NAMES, NAMES, [0.5, 1.0, 2.0, 3.0],
                               [[0.1, 0.1], [0.2, 0.2], [0.4, 0.3], [0.5, 0.5]],
                               [[0.1, 0.1], [0.1, 0.1], [0.2, 0.1], [0.0, 0.0]],
                               [[0.0, 0.0], [0.0, 0.0], [0.1, 0.0], [0.0, 0.0]])
    start = T0 - 1_200_000_000      # points 0 and 1 were due 0.7 s and 0.2 s ago
    q, dq, ddq = [0.05, -0.05], [0.3, 0.0], [0.0, 1.0]
    ref = traj.activate(start_ns=start, now_ns=T0, q=q, dq=dq, ddq=ddq)
    assert ref.skipped_points == 2
    assert ref.knots_ns == (T0, start + 2 * S, start + 3 * S)
    # No jump: the reference starts from the state at activation ...
    np.testing.assert_allclose(np.array(ref.sample(T0)), [q, dq, ddq], rtol=0, atol=1e-15)
    # ... and reaches point 2 on the message's schedule, then follows the message.
    np.testing.assert_allclose(np.array(ref.sample(start + 2 * S)),
                               [[0.4, 0.3], [0.2, 0.1], [0.1, 0.0]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.sample(start + 3 * S)[0], [0.5, 0.5], rtol=0, atol=0)


def test_a_point_due_exactly_at_activation_is_skipped():
    traj = make()
    ref = traj.activate(start_ns=T0 - S // 2, now_ns=T0, q=[0.0, 0.0])
    assert ref.skipped_points == 1 and ref.knots_ns == (T0, T0 + S // 2)


def test_a_start_point_at_time_zero_is_skipped_when_starting_now():
    # The way MoveIt writes a trajectory: point 0 is the start state at time 0.
    traj = validate_trajectory(NAMES, NAMES, [0.0, 1.0], [[0.0, 0.0], [0.4, 0.2]],
                               [[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]])
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.01, 0.0])
    assert ref.skipped_points == 1 and ref.knots_ns == (T0, T0 + S)
    np.testing.assert_allclose(ref.sample(T0)[0], [0.01, 0.0], rtol=0, atol=0)


def test_a_trajectory_that_ended_before_activation_is_refused():
    traj = make()
    for start in (T0 - S, T0 - 5 * S):
        with pytest.raises(TrajectoryRejected, match=r'ends in the past: its last point is due '
                                                     r'at \d+ ns, [\d.]+ s before activation'):
            traj.activate(start_ns=start, now_ns=T0, q=[0.0, 0.0])


def test_the_first_segment_is_held_to_the_velocity_limit_at_activation():
    traj = make()      # point 0 at (0.1, 0.2) due 0.5 s after the stamp; limit 2 rad/s
    # From (0.9, 0.2): 0.8 rad in 0.5 s is 1.6 rad/s: accepted.
    traj.activate(start_ns=0, now_ns=T0, q=[0.9, 0.2])
    # Started 0.3 s late: 0.8 rad in 0.2 s is 4 rad/s.
    with pytest.raises(TrajectoryRejected,
                       match=r"first segment .* to point 0\): 'joint1' needs 4 rad/s on average "
                             r'over 0.2 s, above velocity_limit 2 rad/s'):
        traj.activate(start_ns=T0 - 300_000_000, now_ns=T0, q=[0.9, 0.2])


@pytest.mark.parametrize('state, match', [
    ({'q': [0.0]}, r'activation state q = \[0.0\]: expected 2 finite values'),
    ({'q': [0.0, float('nan')]}, r'activation state q'),
    ({'q': [0.0, 0.0], 'dq': [0.0, float('inf')]}, r'activation state dq'),
    ({'q': [0.0, 0.0], 'ddq': [1.0, 2.0, 3.0]}, r'activation state ddq'),
], ids=['short-q', 'nan-q', 'inf-dq', 'long-ddq'])
def test_a_bad_activation_state_is_a_value_error(state, match):
    with pytest.raises(ValueError, match=match) as info:
        make().activate(start_ns=0, now_ns=T0, **state)
    assert not isinstance(info.value, TrajectoryRejected)   # the caller's bug, not the sender's


# ------------------------------------------------------------------ joint order
def test_points_are_reordered_to_the_controller_joints():
    joints = ('a', 'b', 'c')
    rng = np.random.default_rng(7)
    pos = rng.uniform(-0.5, 0.5, (3, 3))
    vel = np.vstack([rng.uniform(-0.2, 0.2, (2, 3)), np.zeros(3)])
    acc = np.vstack([rng.uniform(-1, 1, (2, 3)), np.zeros(3)])
    times = [0.5, 1.2, 2.0]
    ordered = validate_trajectory(joints, joints, times, pos, vel, acc)
    perm = [2, 0, 1]                 # the message lists c, a, b
    shuffled = validate_trajectory(joints, [joints[i] for i in perm], times, pos[:, perm],
                                   vel[:, perm], acc[:, perm])
    for field in ('positions', 'velocities', 'accelerations'):
        np.testing.assert_array_equal(getattr(shuffled, field), getattr(ordered, field))
    state = dict(start_ns=0, now_ns=T0, q=[0.1, 0.2, 0.3])
    a, b = ordered.activate(**state), shuffled.activate(**state)
    for t in range(T0, T0 + 2 * S + 1, S // 7):
        np.testing.assert_array_equal(np.array(a.sample(t)), np.array(b.sample(t)))


def test_a_refusal_names_the_joint_in_the_message_order_it_came_in():
    # joint2 is listed first in the message; its out-of-range value is named by its name.
    with pytest.raises(TrajectoryRejected, match=r"point 1: position of 'joint2' = 1.5 rad is "
                                                 r'above position_max 1.0 rad'):
        make(names=('joint2', 'joint1'), positions=[[0.1, 0.2], [1.5, 0.0]])


# ------------------------------------------------------------------ refusals
NAN, INF = float('nan'), float('inf')
REFUSALS = [
    ('unknown-joint', {'names': ('joint1', 'elbow')},
     r"unknown joint\(s\) 'elbow' \(the controller drives 'joint1', 'joint2'\)"),
    ('missing-joint', {'names': ('joint1',), 'positions': [[0.1], [0.2]], 'velocities': None,
                       'accelerations': None},
     r"missing joint\(s\) 'joint2' \(message has 'joint1'\)"),
    ('no-names', {'names': (), 'positions': [[], []], 'velocities': None,
                  'accelerations': None},
     r"missing joint\(s\) 'joint1', 'joint2' \(message has no names\)"),
    ('duplicate-name', {'names': ('joint1', 'joint1')}, r"duplicated joint name\(s\) 'joint1'"),
    ('negative-time', {'time_from_start': [-0.1, 1.0]},
     r'point 0: time_from_start -0.1 s: must be finite and >= 0'),
    ('nan-time', {'time_from_start': [0.5, NAN]}, r'point 1: time_from_start nan s'),
    ('inf-time', {'time_from_start': [0.5, INF]}, r'point 1: time_from_start inf s'),
    ('equal-times', {'time_from_start': [0.5, 0.5]},
     r'not strictly increasing: point 0 at 0.5 s, point 1 at 0.5 s'),
    ('decreasing-times', {'time_from_start': [1.0, 0.5]}, r'not strictly increasing'),
    ('times-equal-in-ns', {'time_from_start': [0.5, 0.5 + 1e-10]}, r'not strictly increasing'),
    ('lone-point-at-zero', {'time_from_start': [0.0], 'positions': [[0.1, 0.2]],
                            'velocities': None, 'accelerations': None},
     r'point 0: time_from_start 0 s for the only point: no time to move'),
    ('fewer-positions-than-times', {'positions': [[0.1, 0.2]]},
     r'positions given for 1 points, time_from_start for 2'),
    ('short-positions', {'positions': [[0.1, 0.2], [0.3]]},
     r'point 1: positions has 1 entries for 2 joint names'),
    ('long-velocities', {'velocities': [[0.1, 0.2, 0.3], [0.0, 0.0]]},
     r'point 0: velocities has 3 entries for 2 joint names \(must be empty or one per name\)'),
    ('short-accelerations', {'accelerations': [[0.0, 0.0], [0.0]]},
     r'point 1: accelerations has 1 entries'),
    ('velocities-for-other-point-count', {'velocities': [[0.0, 0.0]]},
     r'velocities given for 1 points, the trajectory has 2'),
    ('velocities-at-some-points', {'velocities': [[0.1, 0.1], []], 'accelerations': None},
     r'velocities given at point 0 but not at point 1: give them at every point or at none'),
    ('accelerations-at-some-points', {'accelerations': [[], [0.0, 0.0]]},
     r'accelerations given at point 1 but not at point 0'),
    ('accelerations-without-velocities', {'velocities': None},
     r'accelerations without velocities'),
    ('nan-position', {'positions': [[0.1, NAN], [0.3, -0.1]]},
     r"point 0: position of 'joint2' is nan \[rad\]: must be finite"),
    ('inf-velocity', {'velocities': [[0.2, -0.1], [-INF, 0.0]]},
     r"point 1: velocity of 'joint1' is -inf \[rad/s\]"),
    ('nan-acceleration', {'accelerations': [[NAN, 0.5], [0.0, 0.0]]},
     r"point 0: acceleration of 'joint1' is nan \[rad/s\^2\]"),
    ('below-position-min', {'positions': [[0.1, -1.25], [0.3, -0.1]]},
     r"point 0: position of 'joint2' = -1.25 rad is below position_min -1.0 rad"),
    ('above-position-max', {'positions': [[0.1, 0.2], [1.0001, -0.1]]},
     r"point 1: position of 'joint1' = 1.0001 rad is above position_max 1.0 rad"),
    ('velocity-over-limit', {'velocities': [[0.2, -2.5], [0.0, 0.0]]},
     r"point 0: velocity of 'joint2' = -2.5 rad/s is above velocity_limit 2.0 rad/s"),
    ('average-velocity-over-limit', {'positions': [[-0.6, 0.2], [0.6, -0.1]]},
     r"points 0 to 1: 'joint1' needs 2.4 rad/s on average over 0.5 s, above velocity_limit"),
    ('moving-end', {'velocities': [[0.2, -0.1], [0.0, 0.01]]},
     r"point 1 \(the last\): velocity of 'joint2' = 0.01 rad/s is not zero"),
    ('accelerating-end', {'accelerations': [[0.0, 0.5], [-0.3, 0.0]]},
     r"point 1 \(the last\): acceleration of 'joint1' = -0.3 rad/s\^2 is not zero"),
]


@pytest.mark.parametrize('overrides, match', [r[1:] for r in REFUSALS],
                         ids=[r[0] for r in REFUSALS])
def test_a_bad_trajectory_is_refused_with_its_reason(overrides, match):
    with pytest.raises(TrajectoryRejected, match=match):
        make(**overrides)


def test_the_good_trajectory_of_the_refusal_table_is_accepted():
    traj = make()      # each refusal above changes one thing of this one
    assert traj.n_points == 2 and traj.degree == 5
    np.testing.assert_array_equal(traj.time_from_start_ns, [S // 2, S])
    np.testing.assert_allclose(traj.time_from_start, [0.5, 1.0], rtol=0, atol=0)


def test_values_at_the_limits_are_accepted():
    # On the position limits, and 2 rad/s on average against a 2 rad/s limit.
    traj = make(positions=[[-1.0, 1.0], [0.0, 1.0]], velocities=[[2.0, -2.0], [0.0, 0.0]])
    assert traj.n_points == 2
    # Within JTC's float32 epsilon, a last velocity counts as zero.
    make(velocities=[[0.2, -0.1], [0.5 * END_TOLERANCE, 0.0]])


def test_a_moving_end_is_accepted_on_request_and_then_held_still():
    traj = make(velocities=[[0.2, -0.1], [0.0, 0.3]], limits={**LIMITS, 'allow_moving_end': True})
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0])
    np.testing.assert_allclose(ref.sample(ref.end_ns - 1)[1], [0.0, 0.3], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(ref.sample(ref.end_ns)[1], [0.0, 0.0])


def test_a_refused_trajectory_leaves_the_input_untouched():
    positions = [[0.1, 0.2], [1.5, -0.1]]
    with pytest.raises(TrajectoryRejected):
        make(positions=positions)
    assert positions == [[0.1, 0.2], [1.5, -0.1]]


@pytest.mark.parametrize('joint_names, limits, match', [
    (('a', 'a'), {}, r"joint_names \['a', 'a'\]: expected distinct names"),
    ((), {}, r'joint_names \[\]'),
    (('a', 'b'), {'position_min': [0.0, 0.0, 0.0]},
     r'position_min \[0.0, 0.0, 0.0\]: expected one value or one per joint \(2\)'),
    (('a', 'b'), {'position_max': [0.0, NAN]}, r'position_max \[0.0, nan\]: NaN'),
    (('a', 'b'), {'position_min': 1.0, 'position_max': 0.0}, r'position_min .* above'),
    (('a', 'b'), {'velocity_limit': [1.0, 0.0]}, r'velocity_limit \[1.0, 0.0\]: must be > 0'),
], ids=['duplicate-joints', 'no-joints', 'limit-shape', 'nan-limit', 'min-above-max',
        'zero-velocity-limit'])
def test_bad_controller_arguments_are_value_errors(joint_names, limits, match):
    with pytest.raises(ValueError, match=match) as info:
        validate_trajectory(joint_names, ['a'], [1.0], [[0.0]], **limits)
    assert not isinstance(info.value, TrajectoryRejected)


def test_scalar_limits_apply_to_every_joint():
    with pytest.raises(TrajectoryRejected, match=r"'joint2' = -0.6 rad is below position_min"):
        make(positions=[[0.1, -0.6], [0.3, -0.1]],
             limits={'position_min': -0.5, 'position_max': 0.5, 'velocity_limit': 2.0})


def test_validated_arrays_are_read_only():
    traj = make()
    for arr in (traj.time_from_start_ns, traj.positions, traj.velocities, traj.accelerations):
        with pytest.raises(ValueError, match='read-only'):
            arr[0] = 0
    ref = traj.activate(start_ns=0, now_ns=T0, q=[0.0, 0.0])
    with pytest.raises(ValueError, match='read-only'):
        ref.coefficients[0, 0, 0] = 1.0


# ------------------------------------------------------------------ stop and hold
def test_an_empty_trajectory_means_hold_the_current_desired_position():
    for names in ((), NAMES, ('joint2',)):
        traj = validate_trajectory(NAMES, names, [], [])
        assert traj.n_points == 0
        ref = traj.activate(start_ns=0, now_ns=T0, q=[0.3, -0.2], dq=[1.0, 1.0], ddq=[2.0, 0.0])
        assert isinstance(ref, HoldReference)
        for t in (0, T0, T0 + 100 * S):
            qd, dqd, ddqd = ref.sample(t)
            np.testing.assert_array_equal(qd, [0.3, -0.2])
            np.testing.assert_array_equal(dqd, [0.0, 0.0])
            np.testing.assert_array_equal(ddqd, [0.0, 0.0])
        assert ref.done(T0) and ref.time_left(T0) == 0.0 and ref.end_ns == T0


def test_an_empty_trajectory_with_a_wrong_name_is_still_refused():
    with pytest.raises(TrajectoryRejected, match=r"unknown joint\(s\) 'wrist'"):
        validate_trajectory(NAMES, ['wrist'], [], [])
    with pytest.raises(TrajectoryRejected, match=r'duplicated'):
        validate_trajectory(NAMES, ['joint1', 'joint1'], [], [])


def test_hold_reference():
    hold = HoldReference([0.1, -0.4], since_ns=5)
    qd, dqd, ddqd = hold.sample(10**18)
    np.testing.assert_array_equal(qd, [0.1, -0.4])
    np.testing.assert_array_equal(dqd, [0.0, 0.0])
    np.testing.assert_array_equal(ddqd, [0.0, 0.0])
    qd[:] = 7.0
    np.testing.assert_array_equal(hold.sample(0)[0], [0.1, -0.4])
    assert hold.done(0) and hold.time_left(0) == 0.0 and hold.end_ns == 5
    with pytest.raises(ValueError, match=r'hold position \[0.0, nan\]: must be finite'):
        HoldReference([0.0, NAN])


# ------------------------------------------------------------------ goto
def test_point_to_point_is_one_point_at_rest():
    traj = point_to_point(NAMES, [0.4, -0.3], 2.5, velocity_limit=1.0)
    np.testing.assert_array_equal(traj.time_from_start_ns, [2_500_000_000])
    np.testing.assert_array_equal(traj.positions, [[0.4, -0.3]])
    np.testing.assert_array_equal(traj.velocities, [[0.0, 0.0]])
    np.testing.assert_array_equal(traj.accelerations, [[0.0, 0.0]])
    # From rest it is the minimum-jerk move.
    ref = traj.activate(start_ns=0, now_ns=T0, q=[-0.1, 0.2])
    t = np.array([0.3, 1.25, 2.0])
    q, dq, ddq = min_jerk(np.array([-0.1, 0.2]), np.array([0.4, -0.3]), 2.5, t)
    got = sample_many(ref, [T0 + round(x * S) for x in t])
    for a, b in zip(got, (q, dq, ddq), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize('duration, match', [
    (0.0, r'time_from_start 0 s for the only point'),
    (-1.0, r'time_from_start -1.0 s'),
    (NAN, r'time_from_start nan s'),
], ids=['zero', 'negative', 'nan'])
def test_point_to_point_refuses_a_duration_without_time(duration, match):
    with pytest.raises(TrajectoryRejected, match=match):
        point_to_point(NAMES, [0.0, 0.0], duration)


def test_quintic_move_is_point_to_point_from_rest():
    move = quintic_move([0.0, 0.1], [0.2, 0.3], 1.0, start_ns=T0, joint_names=NAMES)
    assert isinstance(move, ActiveTrajectory) and move.joint_names == NAMES
    assert quintic_move([0.0], [1.0], 1.0).joint_names == ('joint1',)
    with pytest.raises(TrajectoryRejected, match=r"'joint1' = 2.0 rad is above position_max"):
        point_to_point(NAMES, [2.0, 0.0], 1.0, position_max=1.0)


# ------------------------------------------------------------------ properties
@st.composite
def trajectories(draw, degree):
    n = draw(st.integers(1, 3))
    m = draw(st.integers(1, 5))
    value = st.floats(-2.0, 2.0, allow_nan=False)
    steps = draw(st.lists(st.floats(0.1, 2.0), min_size=m, max_size=m))
    times = np.cumsum(steps).tolist()
    positions = draw(st.lists(st.lists(value, min_size=n, max_size=n), min_size=m, max_size=m))
    velocities = accelerations = None
    if degree >= 3:
        velocities = draw(st.lists(st.lists(value, min_size=n, max_size=n), min_size=m,
                                   max_size=m))
        velocities[-1] = [0.0] * n
    if degree == 5:
        accelerations = draw(st.lists(st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n),
                                      min_size=m, max_size=m))
        accelerations[-1] = [0.0] * n
    names = [f'j{i}' for i in range(n)]
    traj = validate_trajectory(names, names, times, positions, velocities, accelerations)
    state = [draw(st.lists(value, min_size=n, max_size=n)) for _ in range(3)]
    # A start between most of the trajectory ago and 1 s ahead: some points may be skipped,
    # but the last is due at least 50 ms after activation.
    lead = draw(st.floats(-(times[-1] - 0.05), 1.0))
    ref = traj.activate(start_ns=T0 + round(lead * S), now_ns=T0, q=state[0], dq=state[1],
                        ddq=state[2])
    return ref, traj


@settings(max_examples=80, deadline=None)
@given(trajectories(degree=5))
def test_random_quintic_trajectories_are_continuous_to_second_order(case):
    ref, traj = case
    check_continuity_at_knots(ref, orders=2)
    np.testing.assert_allclose(ref.sample(ref.end_ns - 1)[0], traj.positions[-1], rtol=0,
                               atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(trajectories(degree=3))
def test_random_cubic_trajectories_are_continuous_to_first_order(case):
    check_continuity_at_knots(case[0], orders=1)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from([1, 3, 5]).flatmap(trajectories),
       st.lists(st.floats(-1.0, 12.0), min_size=1, max_size=20))
def test_sampling_never_gives_non_finite_values(case, offsets):
    ref, traj = case
    n = len(traj.joint_names)
    for offset in offsets:
        for x in ref.sample(T0 + round(offset * S)):
            assert x.shape == (n,) and np.all(np.isfinite(x))
