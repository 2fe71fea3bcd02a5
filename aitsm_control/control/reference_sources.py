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

__all__ = ['ReferenceSource', 'SetPoint', 'SinusoidSource']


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
