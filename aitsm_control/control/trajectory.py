"""Joint trajectories for the controller's reference: validation and sampling, ROS-free.

A ``trajectory_msgs/JointTrajectory`` sent to the controller becomes the reference
``qd, dqd, ddqd`` of the law in three steps, each a plain function of arrays (the node turns
the message into arrays; nothing here imports rclpy):

1. :func:`validate_trajectory` checks the message's arrays against the controller's joints
   and limits and returns a :class:`Trajectory` in the controller's joint order, or raises
   :class:`TrajectoryRejected` saying which rule which joint or point breaks. A message is
   taken whole or not at all.
2. :meth:`Trajectory.activate` fixes it in time: at the controller's clock ``now_ns``, from
   the desired state ``(qd, dqd, ddqd)`` the controller is following at that instant, it
   precomputes one polynomial per segment and returns an :class:`ActiveTrajectory`.
3. :meth:`ActiveTrajectory.sample` gives the reference at any time: a bisection over the knot
   times and one small matrix product, a few microseconds per call at 1 kHz.

:class:`HoldReference` (``qd = q0``, ``dqd = ddqd = 0``) has the same ``sample`` interface;
the controller follows it before any trajectory, after an empty one, and after the end of one
(an :class:`ActiveTrajectory` holds its last point by itself). :func:`point_to_point` and
:func:`quintic_move` are the one-point move of the ``goto`` sender.

Semantics
---------
They follow ros2_controllers' ``joint_trajectory_controller`` (JTC) with
``interpolation_method: splines``, which a ROS 2 user already knows.

Times. ``start_ns`` is the message's ``header.stamp`` in integer nanoseconds of the
controller's clock; ``0`` means "start now" (at activation), as in JTC. Point ``k`` is due at
``start_ns + time_from_start[k]``. ``time_from_start`` must be finite, ``>= 0`` and strictly
increasing (compared after rounding to whole nanoseconds, the clock's resolution).

Segments. Each segment is a polynomial in the time since its start, of a degree set by the
data the points carry, as in JTC's ``interpolate_between_points``:

- positions only: linear; the velocity is the constant slope, the acceleration 0 (the
  velocity steps at every point);
- positions and velocities: the cubic Hermite polynomial (position and velocity continuous);
- positions, velocities and accelerations: the quintic (position, velocity and acceleration
  continuous). A single point with zero velocity and acceleration, reached from rest, is the
  minimum-jerk move ``q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t/T``.

The first segment. It runs from the desired state at activation (``now_ns``) to the first
point not yet due, with the degree of the points' data (JTC's ``state_before_traj_msg_``
segment, same degree rule since the controller's state always has velocity and acceleration):
the desired position never jumps; with velocities the desired velocity does not jump either,
with accelerations nor does the desired acceleration.

Start in the future. The first segment then lasts from activation to ``start_ns +
time_from_start[0]``: the arm starts moving towards the first point at once, as in JTC.

Start in the past (or ``time_from_start[0] == 0`` with "start now"). Points due at or before
activation (``start_ns + time_from_start[k] <= now_ns``) are skipped; the first segment runs
from the state at activation to the first point due after it, arriving on the message's
schedule; the rest of the message follows unchanged. JTC instead samples the message's own
segment that contains ``now`` (between two of the message's points), so its reference jumps
onto the message's path; here it never jumps. A trajectory whose last point is due at or
before activation is refused (JTC refuses one with a non-zero stamp that ends in the past).

After the last point. The reference holds the last point's position with zero velocity and
zero acceleration. (JTC outputs the last point; the same, since a last point must have zero
velocity, see below.)

Before activation. ``sample(t)`` for ``t`` before ``now_ns`` of activation returns the state
at activation.

Validation. Refused, with a message naming the joint and the point:

- a joint the controller does not drive, a controller joint missing from the message (JTC's
  default ``allow_partial_joints_goal: false``), a name given twice (JTC does not check);
- ``time_from_start`` not one per point, non-finite, negative, or not strictly increasing;
  a first point at ``0`` is accepted only if more points follow: it is the start state the
  way MoveIt writes it, due at once and so skipped when the trajectory starts now; a lone
  point at ``0`` would have no time to move;
- ``positions`` not one per joint; ``velocities`` or ``accelerations`` neither empty nor one
  per joint (as JTC);
- velocities given at some points but not at others, the same for accelerations, or
  accelerations without velocities. JTC accepts these and picks the degree per segment (the
  lower of its two points; linear when there are accelerations without velocities); here a
  trajectory has one degree, so that its smoothness is what its sender wrote;
- a NaN or infinite value;
- a position outside ``[position_min, position_max]`` (at the points);
- a given velocity with ``|v| > velocity_limit``;
- an average velocity ``|q[k+1] - q[k]| / (t[k+1] - t[k]) > velocity_limit`` between
  consecutive points, and, at activation, over the first segment from the desired state (its
  duration is only known then, shortened when the start is in the past);
- a last point with non-zero velocity (JTC's default
  ``allow_nonzero_velocity_at_trajectory_end: false``; the same tolerance, float32 epsilon)
  or non-zero acceleration (JTC does not check it: the hold after the end has zero
  acceleration, and a step in ``ddqd`` is a step in the law's feedforward), unless
  ``allow_moving_end``.

Not checked: the path between the points. A cubic or quintic may overshoot the points'
positions and its peak velocity exceeds the average (by 1.875 times for the minimum-jerk
move); the controller's own position limits act on the measured state.

An empty trajectory (no points) is valid and means "stop": :meth:`Trajectory.activate`
returns a :class:`HoldReference` at the current desired position, with zero velocity (a step
in ``dqd`` if the reference was moving, as JTC's hold). (Jazzy's JTC refuses an empty message
on its topic and holds on a cancelled action goal; ROS 1's JTC stopped on an empty message, as
here.)

Not here: goal and path tolerances, the action interface, partial-joint goals, joint angle
wrap-around; the node decides what to do with a refused message (log it, keep the previous
reference).

Examples
--------
>>> traj = validate_trajectory(['j1', 'j2'], ['j2', 'j1'], [1.0], [[0.2, 0.1]], [[0, 0]],
...                            [[0, 0]])
>>> traj.positions.tolist()          # in the controller's order
[[0.1, 0.2]]
>>> ref = traj.activate(start_ns=0, now_ns=5_000_000_000, q=[0.0, 0.0])
>>> qd, dqd, ddqd = ref.sample(5_500_000_000)   # half way: minimum jerk is at half distance
>>> qd.round(12).tolist(), ref.time_left(5_500_000_000)
([0.05, 0.1], 0.5)
>>> ref.sample(7_000_000_000)[0].tolist(), ref.done(7_000_000_000)
([0.1, 0.2], True)

Why one module of some 700 lines: validation and sampling share the segment rules (which
degree, what the first segment starts from), and half of the length is the semantics next
to joint_trajectory_controller's, written out once here.
"""

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

__all__ = [
    'END_TOLERANCE',
    'ActiveTrajectory',
    'HoldReference',
    'Trajectory',
    'TrajectoryRejected',
    'point_to_point',
    'quintic_move',
    'validate_trajectory',
]

#: A last point's velocity (and acceleration) counts as zero within this, as in JTC's check
#: (``std::numeric_limits<float>::epsilon()``).
END_TOLERANCE = float(np.finfo(np.float32).eps)

_NS_PER_S = 1_000_000_000
_DEGREE_NAMES = {1: 'linear', 3: 'cubic', 5: 'quintic'}


class TrajectoryRejected(ValueError):
    """A trajectory that must not reach the law; the message says which rule it breaks."""


def _quoted(names):
    return ', '.join(repr(n) for n in names)


def _points_text(indices):
    indices = list(indices)
    return ('point ' if len(indices) == 1 else 'points ') + ', '.join(map(str, indices))


def _per_joint_limit(label, value, n, default, unit):
    # Limits are the controller's configuration: a bad one is a ValueError, not a refusal.
    if value is None:
        return np.full(n, default)
    if np.ndim(value) != 0 and np.shape(value) != (n,):
        raise ValueError(f'{label} {np.asarray(value).tolist()!r}: expected one value or one '
                         f'per joint ({n}) [{unit}]')
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if np.any(np.isnan(arr)):
        raise ValueError(f'{label} {arr.tolist()!r}: NaN [{unit}]')
    return arr


def _optional_field(label, values, m, n_names):
    # One of velocities/accelerations: None (no point has it), or a sequence of m per-point
    # sequences, each empty or one per name. Returns a (m, n_names) array or None.
    if values is None:
        return None
    if len(values) != m:
        raise TrajectoryRejected(f'{label} given for {len(values)} points, the trajectory has '
                                 f'{m} (time_from_start has {m} entries)')
    sizes = [len(v) for v in values]
    for k, size in enumerate(sizes):
        if size not in (0, n_names):
            raise TrajectoryRejected(f'point {k}: {label} has {size} entries for {n_names} '
                                     'joint names (must be empty or one per name)')
    given = [k for k, size in enumerate(sizes) if size]
    if not given:
        return None
    if len(given) != m:
        missing = [k for k, size in enumerate(sizes) if not size]
        raise TrajectoryRejected(f'{label} given at {_points_text(given)} but not at '
                                 f'{_points_text(missing)}: give them at every point or at '
                                 'none')
    return np.array(values, dtype=float).reshape(m, n_names)


def _check_finite(label, arr, names, unit):
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        k, j = bad[0]
        raise TrajectoryRejected(f'point {k}: {label} of {names[j]!r} is {float(arr[k, j])!r} '
                                 f'[{unit}]: must be finite')


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A validated trajectory in the controller's joint order, not yet placed in time.

    Made by :func:`validate_trajectory` or :func:`point_to_point`; do not build one by hand.

    Attributes
    ----------
    joint_names : tuple of str
        The controller's joints; the columns of the arrays.
    time_from_start_ns : (m,) ndarray of int64 [ns]
        Strictly increasing, ``>= 0``.
    positions : (m, n) ndarray [rad]
    velocities : (m, n) ndarray [rad/s] or None
        ``None`` if the points carry none.
    accelerations : (m, n) ndarray [rad/s^2] or None
        ``None`` if the points carry none (always ``None`` without velocities).
    velocity_limit : (n,) ndarray [rad/s]
        Kept for the check of the first segment at activation; ``inf`` for none.
    """

    joint_names: tuple
    time_from_start_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    accelerations: np.ndarray | None
    velocity_limit: np.ndarray

    @property
    def n_points(self):
        """Number of points ``m`` (0 for the "stop" trajectory)."""
        return int(self.positions.shape[0])

    @property
    def time_from_start(self):
        """(m,) ndarray [s]: the points' times after the start."""
        return self.time_from_start_ns * 1e-9

    @property
    def degree(self):
        """Degree of every segment: 1 (positions), 3 (+ velocities) or 5 (+ accelerations)."""
        if self.velocities is None:
            return 1
        return 3 if self.accelerations is None else 5

    def activate(self, start_ns, now_ns, q, dq=None, ddq=None):
        """Place the trajectory in time, from the desired state at ``now_ns``.

        Parameters
        ----------
        start_ns : int [ns]
            The message's ``header.stamp`` on the controller's clock; ``0``: start now.
        now_ns : int [ns]
            The controller's clock at activation; the first segment starts here.
        q : (n,) array_like [rad]
            Desired position at ``now_ns`` (what the reference gave at that instant).
        dq : (n,) array_like [rad/s], optional
            Desired velocity at ``now_ns``; default 0. Used by cubic and quintic trajectories.
        ddq : (n,) array_like [rad/s^2], optional
            Desired acceleration at ``now_ns``; default 0. Used by quintic trajectories.

        Returns
        -------
        ActiveTrajectory or HoldReference
            A :class:`HoldReference` at ``q`` for the empty trajectory.

        Raises
        ------
        TrajectoryRejected
            If the last point is due at or before ``now_ns``, or the first segment's average
            velocity exceeds ``velocity_limit``.
        ValueError
            If the state does not have one finite value per joint.
        """
        n = len(self.joint_names)
        state = []
        for label, x in (('q', q), ('dq', dq), ('ddq', ddq)):
            x = np.zeros(n) if x is None else np.array(x, dtype=float)
            if x.shape != (n,) or not np.isfinite(x).all():
                raise ValueError(f'activation state {label} = {x.tolist()!r}: expected {n} '
                                 'finite values')
            state.append(x)
        now_ns = int(now_ns)
        if self.n_points == 0:
            return HoldReference(state[0], since_ns=now_ns)
        start_ns = now_ns if int(start_ns) == 0 else int(start_ns)
        due_ns = start_ns + self.time_from_start_ns
        skipped = int(np.searchsorted(due_ns, now_ns, side='right'))
        if skipped == self.n_points:
            raise TrajectoryRejected(
                f'trajectory ends in the past: its last point is due at {int(due_ns[-1])} ns, '
                f'{(now_ns - int(due_ns[-1])) * 1e-9:.9g} s before activation at {now_ns} ns')
        first_s = (int(due_ns[skipped]) - now_ns) * 1e-9
        average = np.abs(self.positions[skipped] - state[0]) / first_s
        over = average > self.velocity_limit
        if over.any():
            j = int(np.argmax(over))
            raise TrajectoryRejected(
                f'first segment (from the desired position at activation to point {skipped}): '
                f'{self.joint_names[j]!r} needs {average[j]:.6g} rad/s on average over '
                f'{first_s:.6g} s, above velocity_limit {self.velocity_limit[j]:.6g} rad/s')
        return ActiveTrajectory(self, start_ns, now_ns, skipped, *state)


def validate_trajectory(joint_names, names, time_from_start, positions, velocities=None,
                        accelerations=None, *, position_min=None, position_max=None,
                        velocity_limit=None, allow_moving_end=False):
    """Check a JointTrajectory's arrays and bring them into the controller's joint order.

    The rules and how they compare with JTC's are in the module's docstring.

    Parameters
    ----------
    joint_names : sequence of str
        The controller's joints, in the law's order (``n`` distinct names).
    names : sequence of str
        The message's ``joint_names``.
    time_from_start : (m,) sequence of float [s]
        Each point's ``time_from_start``.
    positions : (m,) sequence of (len(names),) sequences [rad]
        Each point's ``positions``, in the message's joint order.
    velocities, accelerations : (m,) sequence of sequences, optional
        Each point's ``velocities`` [rad/s] / ``accelerations`` [rad/s^2]: per point empty or
        one per name; ``None`` is the same as all empty.
    position_min, position_max : float or (n,) array_like [rad], optional
        Position limits in the controller's order; default unlimited.
    velocity_limit : float or (n,) array_like [rad/s], optional
        Speed limit in the controller's order (> 0); default none (``inf``).
    allow_moving_end : bool, optional
        Accept a last point with non-zero velocity or acceleration (the hold after the end
        then steps them to zero). Default False, as JTC.

    Returns
    -------
    Trajectory

    Raises
    ------
    TrajectoryRejected
        Naming the rule, the joint and the point.
    ValueError
        For bad controller arguments (``joint_names``, the limits).
    """
    joint_names = tuple(joint_names)
    n = len(joint_names)
    if n == 0 or len(set(joint_names)) != n:
        raise ValueError(f'joint_names {list(joint_names)!r}: expected distinct names')
    pmin = _per_joint_limit('position_min', position_min, n, -math.inf, 'rad')
    pmax = _per_joint_limit('position_max', position_max, n, math.inf, 'rad')
    vlim = _per_joint_limit('velocity_limit', velocity_limit, n, math.inf, 'rad/s')
    if np.any(pmin > pmax):
        raise ValueError(f'position_min {pmin.tolist()!r} above position_max '
                         f'{pmax.tolist()!r} [rad]')
    if np.any(vlim <= 0.0):
        raise ValueError(f'velocity_limit {vlim.tolist()!r}: must be > 0 [rad/s]')

    names = tuple(names)
    m = len(time_from_start)
    if len(positions) != m:
        raise TrajectoryRejected(f'positions given for {len(positions)} points, '
                                 f'time_from_start for {m}')
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise TrajectoryRejected(f'duplicated joint name(s) {_quoted(dup)}')
    unknown = [x for x in names if x not in joint_names]
    if unknown:
        raise TrajectoryRejected(f'unknown joint(s) {_quoted(unknown)} (the controller drives '
                                 f'{_quoted(joint_names)})')
    if m == 0:
        # "Stop": no point, nothing else to check (the names may be empty too).
        empty = np.zeros((0, n))
        return Trajectory(joint_names, np.zeros(0, dtype=np.int64), empty, None, None, vlim)
    missing = [x for x in joint_names if x not in names]
    if missing:
        raise TrajectoryRejected(f'missing joint(s) {_quoted(missing)} (message has '
                                 f'{_quoted(names) or "no names"})')

    times = np.array(time_from_start, dtype=float).reshape(m)
    for k, t in enumerate(times.tolist()):
        if not math.isfinite(t) or t < 0.0:
            raise TrajectoryRejected(f'point {k}: time_from_start {t!r} s: must be finite and '
                                     '>= 0')
    times_ns = np.array([round(t * _NS_PER_S) for t in times.tolist()], dtype=np.int64)
    for k in range(1, m):
        if times_ns[k] <= times_ns[k - 1]:
            raise TrajectoryRejected(
                f'time_from_start not strictly increasing: point {k - 1} at '
                f'{float(times[k - 1])!r} s, point {k} at {float(times[k])!r} s')
    if times_ns[0] == 0 and m == 1:
        raise TrajectoryRejected('point 0: time_from_start 0 s for the only point: no time to '
                                 'move (0 is accepted only for a start point followed by more)')

    for k, p in enumerate(positions):
        if len(p) != n:
            raise TrajectoryRejected(f'point {k}: positions has {len(p)} entries for {n} joint '
                                     'names')
    pos = np.array(positions, dtype=float).reshape(m, n)
    vel = _optional_field('velocities', velocities, m, n)
    acc = _optional_field('accelerations', accelerations, m, n)
    if acc is not None and vel is None:
        raise TrajectoryRejected('accelerations without velocities: give velocities too (a '
                                 'quintic needs both)')

    # Reorder the columns to the controller's joints before naming any joint in a message.
    order = np.array([names.index(x) for x in joint_names], dtype=np.intp)
    pos = pos[:, order]
    vel = None if vel is None else vel[:, order]
    acc = None if acc is None else acc[:, order]
    _check_finite('position', pos, joint_names, 'rad')
    if vel is not None:
        _check_finite('velocity', vel, joint_names, 'rad/s')
    if acc is not None:
        _check_finite('acceleration', acc, joint_names, 'rad/s^2')

    for label, bad, limit, word in (('position_min', pos < pmin, pmin, 'below'),
                                    ('position_max', pos > pmax, pmax, 'above')):
        hit = np.argwhere(bad)
        if hit.size:
            k, j = hit[0]
            raise TrajectoryRejected(f'point {k}: position of {joint_names[j]!r} = '
                                     f'{float(pos[k, j])!r} rad is {word} {label} '
                                     f'{float(limit[j])!r} rad')
    if vel is not None:
        hit = np.argwhere(np.abs(vel) > vlim)
        if hit.size:
            k, j = hit[0]
            raise TrajectoryRejected(f'point {k}: velocity of {joint_names[j]!r} = '
                                     f'{float(vel[k, j])!r} rad/s is above velocity_limit '
                                     f'{float(vlim[j])!r} rad/s')
    if m > 1:
        dt = np.diff(times_ns)[:, None] * 1e-9
        average = np.abs(np.diff(pos, axis=0)) / dt
        hit = np.argwhere(average > vlim)
        if hit.size:
            k, j = hit[0]
            raise TrajectoryRejected(
                f'points {k} to {k + 1}: {joint_names[j]!r} needs {average[k, j]:.6g} rad/s on '
                f'average over {dt[k, 0]:.6g} s, above velocity_limit {float(vlim[j])!r} rad/s')

    if not allow_moving_end:
        for label, arr, unit in (('velocity', vel, 'rad/s'), ('acceleration', acc, 'rad/s^2')):
            if arr is None:
                continue
            hit = np.flatnonzero(np.abs(arr[-1]) > END_TOLERANCE)
            if hit.size:
                j = hit[0]
                raise TrajectoryRejected(
                    f'point {m - 1} (the last): {label} of {joint_names[j]!r} = '
                    f'{float(arr[-1, j])!r} {unit} is not zero (the reference holds still '
                    'after the last point)')
    for arr in (times_ns, pos, vel, acc):
        if arr is not None:
            arr.flags.writeable = False
    return Trajectory(joint_names, times_ns, pos, vel, acc, vlim)


# Hermite interpolation in normalised time s = tau / T: the coefficients of s^1 .. s^d are
# these matrices times the boundary data [p1 - p0, v0 T, (a0 T^2,) v1 T(, a1 T^2)] (the same
# polynomials as JTC's interpolate_between_points, written once as a linear map).
_HERMITE = {
    1: np.array([[1.0]]),
    3: np.array([[0.0, 1.0, 0.0],
                 [3.0, -2.0, -1.0],
                 [-2.0, 1.0, 1.0]]),
    5: np.array([[0.0, 1.0, 0.0, 0.0, 0.0],
                 [0.0, 0.0, 0.5, 0.0, 0.0],
                 [10.0, -6.0, -1.5, -4.0, 0.5],
                 [-15.0, 8.0, 1.5, 7.0, -1.0],
                 [6.0, -3.0, -0.5, -3.0, 0.5]]),
}
# Rows i of [position | velocity | acceleration] coefficient maps: d/dtau of sum c_i tau^i.
_DERIVATIVE = np.diag(np.arange(1.0, 6.0), 1)
_DERIVATIVE_2 = _DERIVATIVE @ _DERIVATIVE


def _coefficients(p0, v0, a0, p1, v1, a1, T, degree):
    # (K, 6, n) coefficients of increasing powers of the time since each segment's start [s],
    # for segments of durations T (K, 1) between (p0, v0, a0) and (p1, v1, a1), each (K, n).
    K, n = p0.shape
    if degree == 1:
        data = [p1 - p0]
    elif degree == 3:
        data = [p1 - p0, v0 * T, v1 * T]
    else:
        T2 = T * T
        data = [p1 - p0, v0 * T, a0 * T2, v1 * T, a1 * T2]
    c = np.zeros((K, 6, n))
    c[:, 0] = p0
    scale = T[:, :, None] ** np.arange(1.0, degree + 1.0)[None, :, None]
    c[:, 1:degree + 1] = (_HERMITE[degree] @ np.stack(data, axis=1)) / scale
    # The start state exactly (not v0 T / T): each knot then gives its point's values.
    if degree >= 3:
        c[:, 1] = v0
    if degree == 5:
        c[:, 2] = 0.5 * a0
    return c


class ActiveTrajectory:
    """A trajectory placed in time: the reference ``qd, dqd, ddqd`` at any instant.

    Made by :meth:`Trajectory.activate`; see the module's docstring for the semantics.

    Attributes
    ----------
    joint_names : tuple of str
    degree : int
        1, 3 or 5.
    start_ns : int [ns]
        The resolved start time (the activation time if the stamp was 0).
    activated_ns : int [ns]
        Start of the first segment.
    end_ns : int [ns]
        When the last point is due; the reference holds it from then on.
    skipped_points : int
        Points already due at activation and skipped.
    knots_ns : tuple of int [ns]
        Segment boundaries: ``activated_ns``, then the due times of the points not skipped.
    coefficients : (K, 6, n) ndarray
        Segment ``k``'s position is ``sum_i coefficients[k, i] * tau**i`` with ``tau`` the
        time since ``knots_ns[k]`` [s]; unused powers are 0. Read-only.
    """

    def __init__(self, trajectory, start_ns, activated_ns, skipped, q, dq, ddq):
        self.joint_names = trajectory.joint_names
        self.degree = trajectory.degree
        self.start_ns = int(start_ns)
        self.activated_ns = int(activated_ns)
        self.skipped_points = int(skipped)
        n = len(self.joint_names)
        due_ns = self.start_ns + trajectory.time_from_start_ns[skipped:]
        self.knots_ns = (self.activated_ns, *due_ns.tolist())
        self.end_ns = self.knots_ns[-1]
        K = len(due_ns)

        def ends(first, values):
            # Segment start and end states: the activation state, then the remaining points.
            end = np.zeros((K, n)) if values is None else values[skipped:]
            start = np.empty((K, n))
            start[0] = first
            start[1:] = end[:-1]
            return start, end

        p0, p1 = ends(q, trajectory.positions)
        v0, v1 = ends(dq, trajectory.velocities)
        a0, a1 = ends(ddq, trajectory.accelerations)
        durations = np.diff(self.knots_ns)[:, None] * 1e-9
        c = _coefficients(p0, v0, a0, p1, v1, a1, durations, self.degree)
        c.flags.writeable = False
        self.coefficients = c
        # One (6, 3n) matrix per segment: a row of powers of tau times it is [qd, dqd, ddqd].
        matrices = np.concatenate([c, _DERIVATIVE @ c, _DERIVATIVE_2 @ c], axis=2)
        self._matrices = list(matrices)
        self._knots = list(self.knots_ns)
        self._n = n
        self._final = trajectory.positions[-1].copy()
        self._last = K - 1

    def sample(self, now_ns):
        """Reference at ``now_ns``.

        Parameters
        ----------
        now_ns : int [ns]
            The controller's clock.

        Returns
        -------
        qd, dqd, ddqd : (n,) ndarray [rad, rad/s, rad/s^2]
            New arrays on every call. Before ``activated_ns``: the activation state; from
            ``end_ns``: the last position, zero velocity and acceleration.
        """
        k = bisect_right(self._knots, now_ns) - 1
        n = self._n
        if k > self._last:
            return self._final.copy(), np.zeros(n), np.zeros(n)
        if k < 0:
            k, tau = 0, 0.0
        else:
            tau = (now_ns - self._knots[k]) * 1e-9
        t2 = tau * tau
        out = np.array((1.0, tau, t2, t2 * tau, t2 * t2, t2 * t2 * tau)) @ self._matrices[k]
        return out[:n], out[n:2 * n], out[2 * n:]

    def done(self, now_ns):
        """True from ``end_ns`` on: the reference holds the last point."""
        return now_ns >= self.end_ns

    def time_left(self, now_ns):
        """Time until ``end_ns`` [s], 0 once done."""
        return max(0, self.end_ns - now_ns) * 1e-9


class HoldReference:
    """Hold a position: ``qd = q0``, ``dqd = ddqd = 0`` at any time.

    Parameters
    ----------
    q0 : (n,) array_like [rad]
    since_ns : int [ns], optional
        When the hold began (its ``end_ns``); 0 by default.

    Examples
    --------
    >>> HoldReference([0.1, 0.2]).sample(123)[0].tolist()
    [0.1, 0.2]
    """

    degree = 0

    def __init__(self, q0, since_ns=0):
        self.q0 = np.array(q0, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self.q0)):
            raise ValueError(f'hold position {self.q0.tolist()!r}: must be finite')
        self.q0.flags.writeable = False
        self.end_ns = int(since_ns)

    def sample(self, now_ns):
        """``(q0, 0, 0)`` as new (n,) ndarrays [rad, rad/s, rad/s^2]."""
        n = self.q0.shape[0]
        return self.q0.copy(), np.zeros(n), np.zeros(n)

    def done(self, now_ns):
        """Always True: a hold has nothing left to do."""
        return True

    def time_left(self, now_ns):
        """Always 0 [s]."""
        return 0.0


def point_to_point(joint_names, q_to, duration, **limits):
    """The one-point trajectory of a move to ``q_to`` in ``duration``, ending at rest.

    One point at ``time_from_start = duration`` with zero velocity and acceleration: activated
    from rest it is the minimum-jerk quintic; from a moving state, the quintic from that state.
    The ``goto`` sender publishes its arrays as a JointTrajectory.

    Parameters
    ----------
    joint_names : sequence of str
    q_to : (n,) array_like [rad]
    duration : float [s]
        > 0.
    **limits
        ``position_min``, ``position_max``, ``velocity_limit`` as in
        :func:`validate_trajectory`.

    Returns
    -------
    Trajectory

    Raises
    ------
    TrajectoryRejected
        As :func:`validate_trajectory` (a non-positive duration included).
    """
    q_to = np.atleast_1d(np.asarray(q_to, dtype=float))
    zeros = [0.0] * q_to.shape[0]
    return validate_trajectory(joint_names, joint_names, [float(duration)], [q_to.tolist()],
                               [zeros], [zeros], **limits)


def quintic_move(q_from, q_to, duration, start_ns=0, joint_names=None):
    """Minimum-jerk move from rest at ``q_from`` to rest at ``q_to``, starting at ``start_ns``.

    ``q(t) = q_from + (q_to - q_from) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - start) /
    duration``: :func:`point_to_point` activated at ``start_ns`` from ``(q_from, 0, 0)``.

    Parameters
    ----------
    q_from, q_to : (n,) array_like [rad]
    duration : float [s]
        > 0.
    start_ns : int [ns], optional
    joint_names : sequence of str, optional
        Default ``joint1 ... jointn``.

    Returns
    -------
    ActiveTrajectory
    """
    q_from = np.atleast_1d(np.asarray(q_from, dtype=float))
    if joint_names is None:
        joint_names = [f'joint{i + 1}' for i in range(q_from.shape[0])]
    traj = point_to_point(joint_names, q_to, duration)
    return traj.activate(start_ns=int(start_ns), now_ns=int(start_ns), q=q_from)
