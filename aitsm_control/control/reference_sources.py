"""Where the control loop takes its reference from, one tick at a time (ROS-free).

The loop (:class:`aitsm_control.control.control_loop.ControlLoop`) follows one
:class:`ReferenceSource` at a time: its built-in one (the paper's sinusoid,
:class:`SinusoidSource`), or an override a node hands it
(:meth:`ControlLoop.set_reference <aitsm_control.control.control_loop.ControlLoop.set_reference>`;
today the first point of a ``~/reference`` message, :class:`SetPoint`) until a reset. Each
tick it calls :meth:`ReferenceSource.sample` with two clocks, since sources keep time in
different ways:

- ``t`` [s], the *reference time*: time since the law (re)started, which restarts at 0 on a
  reset and on a recovery from a fault (with ``trigger: state``, whole control periods
  ``k * dt``, so that a lockstep run samples exactly the offline reference);
- ``now_ns`` [ns], the loop's clock itself (the node clock, or the stamp of the sample in
  use): what a trajectory with an absolute start time (``header.stamp``) is sampled on.

When a source comes into force (at the tick after it was handed over, or when the law
restarts) the loop calls :meth:`ReferenceSource.activate` with the measured position and
the reference followed until then, so that a source that must start where the arm is
(hold the current position; a trajectory that starts from the desired state in force, as
ros2_controllers' ``joint_trajectory_controller`` does) can do so.
"""

import numpy as np

from aitsm_control.control.trajectory import TrajectoryRejected

__all__ = ['HoldSource', 'ReferenceSource', 'SetPoint', 'SinusoidSource', 'TrajectorySource']


class ReferenceSource:
    """The interface the loop calls; subclass it and implement :meth:`sample`.

    Attributes
    ----------
    keep_after_fault : bool
        Class attribute. Whether this source stays in force when the loop restarts the law
        after a fault (a joint_states timeout that recovered). If False, the loop falls back
        to its built-in source there, activated at the measured position. A reset always
        drops an override.
    """

    keep_after_fault = False

    def activate(self, now_ns, q, qd, dqd, ddqd):
        """The source comes into force at this tick (before its first :meth:`sample`).

        Parameters
        ----------
        now_ns : int [ns]
            The loop's clock at this tick.
        q : (n,) ndarray [rad]
            The measured position.
        qd, dqd, ddqd : (n,) ndarray [rad, rad/s, rad/s^2]
            The reference followed until now; at a (re)start of the law, ``q`` and zeros.
            Views of the loop's buffers: copy what you keep.
        """

    def sample(self, t, now_ns):
        """The reference of this tick.

        Parameters
        ----------
        t : float [s]
            Reference time: since the law (re)started.
        now_ns : int [ns]
            The loop's clock.

        Returns
        -------
        qd, dqd, ddqd : (n,) ndarray [rad, rad/s, rad/s^2]
            Read only until the next call.
        """
        raise NotImplementedError


class SinusoidSource(ReferenceSource):
    """The built-in reference: ``qd(t)`` of a :class:`~aitsm_control.core.SinusoidReference`.

    Parameters
    ----------
    sinusoid : aitsm_control.core.SinusoidReference
    """

    def __init__(self, sinusoid):
        self.sinusoid = sinusoid

    def sample(self, t, now_ns):
        return self.sinusoid.sample(t)


class SetPoint(ReferenceSource):
    """A fixed reference ``(qd, dqd, ddqd)``: a ``~/reference`` point, until a reset.

    Kept after a fault: the law restarts on the same set-point.

    Parameters
    ----------
    qd, dqd, ddqd : (n,) array_like [rad, rad/s, rad/s^2]
    """

    keep_after_fault = True

    def __init__(self, qd, dqd, ddqd):
        self.point = tuple(np.array(x, dtype=np.float64) for x in (qd, dqd, ddqd))

    def sample(self, t, now_ns):
        return self.point


class HoldSource(ReferenceSource):
    """Hold the desired position in force when the source came into force, at rest.

    ``qd`` is the position it was activated with, ``dqd = ddqd = 0``. As the built-in
    source (``reference: hold``) it is activated at every start of the law (the first
    sample, a reset, a restart after a fault) with the measured position, so the arm holds
    where it is then, never at an older set-point. As an override (an empty
    JointTrajectory: stop) it holds the desired position the arm was following.

    Parameters
    ----------
    n_joints : int
    """

    def __init__(self, n_joints):
        self._point = np.zeros((3, int(n_joints)))

    def activate(self, now_ns, q, qd, dqd, ddqd):
        self._point[0] = qd
        self._point[1:] = 0.0

    def sample(self, t, now_ns):
        point = self._point
        return point[0], point[1], point[2]


class TrajectorySource(ReferenceSource):
    """A validated JointTrajectory, in force from its start time.

    Handed to the loop when it arrives, it lets the reference it replaces (``previous``)
    go on until its start time (``header.stamp``; 0 = at once). At the first tick at or
    after that time it activates the trajectory
    (:meth:`aitsm_control.control.trajectory.Trajectory.activate`) from the desired state
    ``previous`` gives at that tick, so the desired position never jumps, and follows it
    from then on, holding its last point after the end. If the trajectory cannot be
    activated then (it ended in the past, or its first segment would be too fast), it is
    refused whole: ``on_reject(reason)`` is called and ``previous`` goes on.

    Not kept after a fault: when the law restarts after a joint_states timeout, the loop
    falls back to its built-in reference at the measured position.

    Parameters
    ----------
    trajectory : aitsm_control.control.trajectory.Trajectory
    start_ns : int [ns]
        The message's ``header.stamp`` on the loop's clock; 0 = start at once.
    previous : ReferenceSource
        The source in force when the trajectory arrived (already active).
    on_reject : callable, optional
        Called as ``on_reject(reason)`` if the trajectory is refused at its start.

    Attributes
    ----------
    active : ActiveTrajectory or None
        The activated trajectory (None before the start, or after a refusal).
    rejection : str or None
        Why it was refused at its start.
    """

    def __init__(self, trajectory, start_ns, previous, on_reject=None):
        self.trajectory = trajectory
        self.start_ns = int(start_ns)
        self.previous = previous
        self.on_reject = on_reject
        self.active = None
        self.rejection = None

    @property
    def started(self):
        """bool: the trajectory has been activated (its start time has come)."""
        return self.active is not None

    def done(self, now_ns):
        """bool: the trajectory has been activated and its last point is due."""
        return self.active is not None and self.active.done(now_ns)

    def time_left(self, now_ns):
        """Time until the last point is due [s] (before the start: until the message's
        last point, counted from its start time)."""
        if self.active is not None:
            return self.active.time_left(now_ns)
        start = self.start_ns if self.start_ns else now_ns
        end = start + int(self.trajectory.time_from_start_ns[-1])
        return max(end - now_ns, 0) * 1e-9

    def sample(self, t, now_ns):
        if self.active is not None:
            return self.active.sample(now_ns)
        previous = self.previous
        if self.rejection is not None or (self.start_ns and now_ns < self.start_ns):
            return previous.sample(t, now_ns)
        qd, dqd, ddqd = previous.sample(t, now_ns)
        try:
            self.active = self.trajectory.activate(self.start_ns, now_ns, qd, dqd, ddqd)
        except TrajectoryRejected as exc:
            self.rejection = str(exc)
            if self.on_reject is not None:
                self.on_reject(self.rejection)
            return qd, dqd, ddqd
        self.previous = None   # nothing older is needed from now on
        return self.active.sample(now_ns)
