"""The controller's trajectory interface: ``~/joint_trajectory`` into the loop's reference.

:class:`TrajectoryInput` takes every ``trajectory_msgs/JointTrajectory`` the node receives on
``~/joint_trajectory``, checks it whole (:func:`aitsm_control.control.trajectory.
validate_trajectory`: joints, times, array lengths, finite values, the position limits in
force, or +-4 pi rad where a limit is unset, and ``velocity_limit``) and hands an accepted
one to the loop as a :class:`~aitsm_control.control.reference_sources.TrajectorySource`
(an empty one as a :class:`~aitsm_control.control.reference_sources.HoldSource`: stop where
the reference is).
A refused message never reaches the loop; the reason is logged (throttled), counted and shown
on ``diagnostics`` (:meth:`TrajectoryInput.status`), and the reference in force goes on.

It also follows the trajectory in force for ``diagnostics``: whether one is active, the time
left, and the largest tracking error over the last finished one.

The semantics, next to ros2_controllers' ``joint_trajectory_controller``, are in
``docs/controller.md`` ("Trajectories").
"""

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from aitsm_control.control.control_loop import WARN_PERIOD_S
from aitsm_control.control.plausibility import envelope
from aitsm_control.control.reference_sources import HoldSource, TrajectorySource
from aitsm_control.control.throttle import Throttle
from aitsm_control.control.trajectory import TrajectoryRejected, validate_trajectory
from aitsm_control.core.schema import PER_JOINT, STRING, ParamSpec

__all__ = ['REFERENCE_KINDS', 'TRAJECTORY_PARAMS', 'TrajectoryInput']

#: Values of the ``reference`` parameter.
REFERENCE_KINDS = ('hold', 'sinusoid')

#: The parameters of the reference and the trajectory interface.
TRAJECTORY_PARAMS = (
    ParamSpec('reference', STRING, '-', 'What the arm follows until a JointTrajectory comes: '
              'hold = the position of the first valid JointState, at rest (after a restart '
              "of the law, the position then); sinusoid = the paper's built-in reference "
              '(reference_amplitude, reference_period, reference_offset), as the trials use.',
              default='hold', read_only=True, choices=REFERENCE_KINDS,
              note='not in the paper: a controller next to a real arm holds it still'),
    ParamSpec('velocity_limit', PER_JOINT, 'rad/s', 'Largest joint speed a JointTrajectory may '
              'ask for, at its points and on average between them (also from the desired '
              'state to its first point); a trajectory over it is refused whole; inf = none.',
              default=math.inf, lower=0.0, lower_open=True, finite=False),
)


def _ns(duration):
    return duration.sec * 1_000_000_000 + duration.nanosec


class TrajectoryInput:
    """Checks ``~/joint_trajectory`` messages and hands the good ones to the loop.

    Parameters
    ----------
    loop : aitsm_control.control.control_loop.ControlLoop
    logger : object with ``info`` and ``warning``
    velocity_limit : (n,) array_like [rad/s]
        ``inf`` where there is none.

    Attributes
    ----------
    received, accepted, rejected : int
        Messages received, handed to the loop, and refused (at arrival or at their start).
    last_rejection : str
        Why the last one was refused ('' before any).
    last_max_error : (n,) ndarray or None
        Largest ``|qd - q|`` [rad] over the last trajectory that ran to its end.
    """

    def __init__(self, loop, logger, velocity_limit):
        self._loop = loop
        self._log = logger
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        self.received = self.accepted = self.rejected = 0
        self.last_rejection = ''
        self.last_max_error = None
        self._max_error = np.zeros(loop.n_joints)
        self._tracked = None          # the TrajectorySource whose error is being followed
        self._done = False            # ... and it has ended (its error is recorded)
        self._refused_last = False    # the newest message was refused
        self._warn = Throttle(WARN_PERIOD_S)

    @property
    def position_bounds(self):
        """``(position_min, position_max)``, two (n,) ndarray [rad]: the joint limits in
        force, or where one is unset the plausibility envelope's +-4 pi (a point beyond it
        would only be held point by point by the reference plausibility)."""
        return envelope(self._loop.safety.position_lower, self._loop.safety.position_upper)

    def on_message(self, msg):
        """A ``JointTrajectory`` arrived: validate it whole; in force from its start."""
        self.received += 1
        loop = self._loop
        if not loop.running:
            return self._reject('the controller has not started yet (no valid joint_states)')
        points = msg.points
        position_min, position_max = self.position_bounds
        try:
            traj = validate_trajectory(
                loop.joint_names, msg.joint_names,
                [_ns(p.time_from_start) * 1e-9 for p in points],
                [p.positions for p in points], [p.velocities for p in points],
                [p.accelerations for p in points],
                position_min=position_min, position_max=position_max,
                velocity_limit=self.velocity_limit)
        except TrajectoryRejected as exc:
            return self._reject(str(exc))
        self.accepted += 1
        self._refused_last = False
        if traj.n_points == 0:
            source = HoldSource(loop.n_joints)
            self._log.info('empty JointTrajectory: holding the desired position')
        else:
            source = TrajectorySource(traj, _ns(msg.header.stamp), loop.reference,
                                      on_reject=self._reject)
        loop.set_reference(source)
        return True

    def _reject(self, reason):
        self.rejected += 1
        self.last_rejection = reason
        self._refused_last = True
        if self._warn.ready():
            self._log.warning(f'refused a JointTrajectory ({self.rejected} so far): {reason}')
        return False

    def after_tick(self, now_ns, error):
        """Follow the tracking error of the trajectory in force (once per tick).

        Parameters
        ----------
        now_ns : int [ns]
            The loop's clock.
        error : (n,) ndarray [rad]
            ``qd - q`` of the tick.
        """
        source = self._loop.reference
        if not isinstance(source, TrajectorySource) or not source.started:
            self._tracked = None
            return
        if source is not self._tracked:
            self._tracked = source
            self._max_error[:] = 0.0
            self._done = False
        if self._done:
            return
        np.maximum(self._max_error, np.abs(error), out=self._max_error)
        if source.done(now_ns):
            self._done = True
            self.last_max_error = self._max_error.copy()

    def status(self, now_ns, node_name, hardware_id):
        """``<node>: trajectory`` for ``diagnostics``.

        Returns
        -------
        diagnostic_msgs.msg.DiagnosticStatus
            WARN after a refusal (until a trajectory is accepted again), else OK. Keys:
            ``reference`` (the source in force), ``trajectory_active``,
            ``trajectory_time_left_s``, ``trajectories_received``, ``_accepted``,
            ``_rejected``, ``last_trajectory_rejection``,
            ``last_trajectory_max_error_deg``.
        """
        source = self._loop.reference
        active = isinstance(source, TrajectorySource) and source.rejection is None \
            and not source.done(now_ns)
        time_left = source.time_left(now_ns) if active else 0.0
        if active:
            text = f'following a trajectory, {time_left:.2f} s left'
        elif isinstance(source, (TrajectorySource, HoldSource)):
            text = 'holding the end of the last trajectory'
        else:
            text = f'following the built-in reference ({type(source).__name__})'
        level = DiagnosticStatus.WARN if self._refused_last else DiagnosticStatus.OK
        last = self.last_max_error
        values = {
            'reference': type(source).__name__,
            'trajectory_active': 'true' if active else 'false',
            'trajectory_time_left_s': f'{time_left:.3f}',
            'trajectories_received': self.received,
            'trajectories_accepted': self.accepted,
            'trajectories_rejected': self.rejected,
            'last_trajectory_rejection': self.last_rejection or 'none',
            'last_trajectory_max_error_deg': ('none' if last is None else
                                              ', '.join(f'{v:.3f}' for v in np.degrees(last))),
        }
        return DiagnosticStatus(
            level=level, name=f'{node_name}: trajectory', message=text,
            hardware_id=hardware_id,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
