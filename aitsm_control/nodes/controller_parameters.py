"""The controller node's parameters: declare, validate, swap.

:class:`ControllerParameters` declares every parameter of the controller from the spec
tables (the gains: :data:`aitsm_control.core.SPECS`; the node's own:
:data:`aitsm_control.ros.parameters.NODE_PARAMS`; watchdog and limits:
:data:`aitsm_control.control.safety.SAFETY_PARAMS`; and the loop-timing ones below),
validates them at start-up as a whole (the core's :func:`~aitsm_control.core.make_controller`
says which value breaks which rule), and on a live change validates the proposed set as a
whole again and hands it to the loop (:meth:`ControlLoop.stage
<aitsm_control.control.control_loop.ControlLoop.stage>`), which swaps it in at its next tick.

rclpy has already refused read-only parameters and wrong types when the on-set callback
runs. ``SetParameters`` (what ``ros2 param set`` calls) brings one parameter per call, judged
on its own against the values in force; ``SetParametersAtomically`` brings the whole list,
accepted or refused together.
"""

import numpy as np
from rcl_interfaces.msg import SetParametersResult

from aitsm_control.control import realtime, safety
from aitsm_control.control.control_loop import TDE_TORQUES
from aitsm_control.control.plausibility import PLAUSIBILITY_PARAMS, limits_from
from aitsm_control.control.reference_sources import SinusoidSource
from aitsm_control.core import SPECS, make_controller, make_gains
from aitsm_control.core.schema import BOOL, SCALAR, STRING, ParamSpec
from aitsm_control.nodes.controller_trajectory import TRAJECTORY_PARAMS
from aitsm_control.ros import spinning
from aitsm_control.ros.parameters import (
    NODE_PARAM_BY_NAME,
    NODE_PARAMS,
    REFERENCE_PARAMS,
    STRUCTURAL_GAINS,
    check_node_value,
    coerce_to_declared,
    declare_parameters,
    make_reference,
    parameter_mapping,
    python_value,
    warn_unknown,
)

__all__ = ['DEFAULT_LOOP_SPIN_US', 'DEFAULT_TIMER', 'TIMERS', 'TIMING_PARAMS',
           'ControllerParameters']

#: Values of the ``timer`` parameter (what calls the tick); docs/performance.md.
TIMERS = ('loop', 'ros')
DEFAULT_TIMER = 'loop'
#: Default of ``loop_spin_us`` [us].
DEFAULT_LOOP_SPIN_US = 0.0

#: The loop-timing parameters (docs/performance.md), read-only; the last three are the
#: real-time settings of the spinning thread (:mod:`aitsm_control.control.realtime`).
TIMING_PARAMS = (
    spinning.executor_param(note='docs/performance.md'),
    ParamSpec('timer', STRING, '-', 'What calls the tick with trigger: timer: loop = main() '
              'calls it at absolute time.perf_counter deadlines between the executor '
              'callbacks, in the same thread (steady time only; with use_sim_time the rclpy '
              'timer is used); ros = an rclpy timer on the node clock (docs/performance.md).',
              default=DEFAULT_TIMER, read_only=True, choices=TIMERS),
    ParamSpec('loop_spin_us', SCALAR, 'us', 'timer: loop: busy-poll the executor this long '
              'before each tick instead of sleeping (a tick on a CPU just woken from idle runs '
              'slower); 0 = sleep to the deadline.', lower=0.0, default=DEFAULT_LOOP_SPIN_US,
              read_only=True, rule='< 1e6 / rate_hz'),
) + realtime.REALTIME_PARAMS


#: The checks of the controller's input besides plausibility (read-only).
INPUT_PARAMS = (
    ParamSpec('stamp_tolerance', SCALAR, 's', 'A JointState stamped further ahead of the '
              "controller's clock than this is dropped (a bad stamp never locks out the "
              'driver: the next increasing stamps are taken up).', default=0.05, lower=0.0,
              upper=10.0, read_only=True),
    ParamSpec('allow_multiple_publishers', BOOL, '-', 'false: more than one publisher on '
              'joint_states whose samples conflict (dropped as invalid, out of order or '
              'implausible) is a fault from the first such sample: zero effort, every '
              'JointState dropped until one publisher is left or 0.5 s pass without a '
              'conflicting sample. true: reported only (the plausibility rules still '
              'fault on two interleaved streams).', default=False, read_only=True),
    ParamSpec('tde_torque', STRING, '-', 'The torque TDE (14) takes for the last step: '
              "applied = the effort the next JointState reports (the drive's applied torque, "
              'by the driver contract), where it is reported and finite; commanded = the '
              'command sent. applied keeps a command the drive did not apply (its timeout, '
              'its clamp, a lost message) from winding the estimate up, but in real time '
              "the reported effort is not aligned with the law's steps.",
              default='commanded', read_only=True, choices=TDE_TORQUES,
              note='the paper: its TDE uses the control input; measured in real time, '
              'applied tracked 1.1-15x worse (docs/law.md, "TDE and the applied torque")'),
)


class ControllerParameters:
    """Declares the controller's parameters on ``node`` and validates them.

    Construction declares and validates everything (raising on a bad start-up value); then
    :meth:`attach` makes live changes go to a loop.

    Parameters
    ----------
    node : rclpy.node.Node
    params_file_given : bool, optional
        A ``--params-file`` was on the command line: :meth:`attach` warns if none of its
        entries applies to this node.

    Raises
    ------
    ValueError
        An invalid parameter; the message names it, its value and the rule.

    Attributes
    ----------
    kind : str
        The ``controller_type``, a law of :data:`aitsm_control.core.LAWS`.
    rate_hz, dt : float [Hz], [s]
    n_joints : int
    joint_names : tuple of str
    command_format, trigger : str
    executor_kind, timer_kind : str
        ``executor`` and ``timer`` (read by ``main()`` and the node).
    loop_spin : float [s]
        ``loop_spin_us`` in seconds.
    realtime : aitsm_control.control.realtime.Settings
        ``thread_priority``, ``lock_memory`` and ``cpu_affinity``, checked; ``main()``
        applies them before spinning.
    law, sinusoid, safety_values
        Built from the start-up values: the law, the paper's sinusoid
        (:class:`~aitsm_control.core.SinusoidReference`) and the
        :class:`~aitsm_control.control.safety.SafetyValues`, for the loop.
    reference_kind : {'hold', 'sinusoid'}
        The ``reference`` parameter: the loop's built-in reference.
    velocity_limit : (n,) ndarray [rad/s]
        ``velocity_limit`` at start-up (``inf`` = none); live changes go to the
        :class:`~aitsm_control.nodes.controller_trajectory.TrajectoryInput` of :meth:`attach`.
    """

    def __init__(self, node, params_file_given=False):
        self._node = node
        self._params_file_given = params_file_given
        self._loop = None
        # controller_type first: it decides which gains exist (rclpy reads the params-file
        # value at declaration).
        self.kind = kind = self._declare_node_param('controller_type')
        self.rate_hz = self._declare_node_param('rate_hz')
        self.dt = dt = 1.0 / self.rate_hz
        self.command_format = self._declare_node_param('command_format')
        self.trigger = self._declare_node_param('trigger')
        specs = SPECS[kind]
        names_spec = next(s for s in specs if s.name == 'joint_names')
        names = declare_parameters(node, [names_spec], len(names_spec.default))['joint_names']
        n = self.n_joints = len(names)
        declare_parameters(node, [spec for spec in specs if spec.name != 'joint_names'], n)
        declare_parameters(node, [NODE_PARAM_BY_NAME[name] for name in REFERENCE_PARAMS], n)
        # Watchdog and limits (docs/safety.md), live.
        declare_parameters(node, safety.SAFETY_PARAMS, n)
        self._declare_timing(dt)
        # The reference before any trajectory, and the trajectory interface's limit.
        declared = declare_parameters(node, TRAJECTORY_PARAMS, n)
        parsed = {spec.name: spec.parse(declared[spec.name], n) for spec in TRAJECTORY_PARAMS}
        self.reference_kind = parsed['reference']
        self.velocity_limit = parsed['velocity_limit']
        self._trajectory_input = None
        # The checks of every sample and reference point (docs/safety.md, "Abuse").
        declared = declare_parameters(node, PLAUSIBILITY_PARAMS + INPUT_PARAMS, n)
        self.input_values = {spec.name: spec.parse(declared[spec.name], n)
                             for spec in PLAUSIBILITY_PARAMS + INPUT_PARAMS}

        self._gain_names = tuple(s.name for s in specs)
        self._tunable = frozenset(name for name in self._gain_names + REFERENCE_PARAMS
                                  if name not in STRUCTURAL_GAINS)
        values = self.current_values()
        try:
            self.law = make_controller(kind, values, dt)
            self.sinusoid = make_reference(values, n)
            self.safety_values = safety.check_safety_values(self.safety_mapping(), n, dt)
        except ValueError as exc:
            raise ValueError(f'{exc} (parameters not given take their defaults: the '
                             f"paper's values for {len(names_spec.default)} joints, the first "
                             "joint's on every joint for another number)") from None
        self.joint_names = tuple(self.law.gains.joint_names)
        # Safety settings only go one way while running: the effort limit may be lowered,
        # never raised above what the node started with.
        self.startup_effort_limit = self.law.gains.effort_limit.copy()
        self.plausibility_limits = limits_from(self.input_values,
                                               self.safety_values.position_lower,
                                               self.safety_values.position_upper)

    # ------------------------------------------------------------------ declaration
    def _declare_node_param(self, name):
        """Declare and check one of :data:`~aitsm_control.ros.parameters.NODE_PARAMS`."""
        return check_node_value(name, declare_parameters(self._node,
                                                         [NODE_PARAM_BY_NAME[name]])[name])

    def _declare_timing(self, dt):
        """``executor``, ``timer``, ``loop_spin_us`` and the real-time settings
        (:data:`TIMING_PARAMS`)."""
        values = declare_parameters(self._node, TIMING_PARAMS)
        parsed = {spec.name: spec.parse(values[spec.name]) for spec in TIMING_PARAMS}
        self.executor_kind = parsed['executor']
        self.timer_kind = parsed['timer']
        spin_us = parsed['loop_spin_us']
        if not spin_us < dt * 1e6:
            raise ValueError(f"parameter 'loop_spin_us' = {spin_us!r} is out of range: must "
                             f'be in [0, {dt * 1e6:g}) (the period) [us]')
        self.loop_spin = spin_us * 1e-6
        self.realtime = realtime.parse_settings(values)

    # ------------------------------------------------------------------ values
    def current_values(self):
        """``{name: value}`` of the gains and the reference parameters in force."""
        return parameter_mapping(self._node.get_parameters(self._gain_names + REFERENCE_PARAMS))

    def safety_mapping(self, changes=()):
        """``{name: value}`` of the safety parameters in force, with ``changes`` applied."""
        values = parameter_mapping(self._node.get_parameters(safety.SAFETY_PARAM_NAMES))
        values.update(parameter_mapping(changes))
        return values

    # ------------------------------------------------------------------ live changes
    def attach(self, loop, trajectory_input=None):
        """Send live changes to ``loop`` (and ``velocity_limit`` to ``trajectory_input``)
        from now on; warn about overrides that apply to nothing here."""
        self._loop = loop
        self._trajectory_input = trajectory_input
        node = self._node
        node.add_pre_set_parameters_callback(self.coerce)
        node.add_on_set_parameters_callback(self.on_set)
        log = node.get_logger()
        overrides = getattr(node, '_parameter_overrides', None) or {}
        warn_unknown(node, f'controller_type {self.kind!r}')
        ours = self._gain_names + REFERENCE_PARAMS + tuple(p.name for p in NODE_PARAMS)
        if self._params_file_given and not any(name in overrides for name in ours):
            log.warning(f'no entry of the params file applies to node '
                        f"{node.get_fully_qualified_name()}: running with the paper's "
                        'defaults. Its top-level key must match the node, e.g. '
                        '"/**/controller:" for any namespace')

    def coerce(self, parameters):
        """Pre-set callback: integer values for double parameters become doubles."""
        return coerce_to_declared(self._node, parameters, self.n_joints)

    def on_set(self, parameters):
        """On-set callback: validate a proposed set as a whole; stage it if valid."""
        for p in parameters:
            if p.name == 'use_sim_time' and python_value(p.value) != \
                    self._node.get_parameter('use_sim_time').value:
                return SetParametersResult(successful=False, reason=(
                    'use_sim_time is fixed while the controller runs: its watchdog and '
                    'reference keep time on one clock (restart the node to change it)'))
        mine = [p for p in parameters if p.name in safety.SAFETY_PARAM_NAMES]
        checked = None
        if mine:
            try:
                checked = safety.check_safety_values(self.safety_mapping(mine), self.n_joints,
                                                     self.dt)
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        limit = None
        for p in parameters:
            if p.name == 'velocity_limit':
                try:
                    limit = TRAJECTORY_PARAMS[1].parse(python_value(p.value), self.n_joints)
                except (ValueError, TypeError) as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        ours = [p for p in parameters if p.name in self._tunable]
        gains = reference = None
        if ours:
            values = self.current_values()
            values.update(parameter_mapping(ours))
            try:
                gains = make_gains(self.kind, values, self.dt)
                if np.any(gains.effort_limit > self.startup_effort_limit):
                    raise ValueError(
                        f"parameter 'effort_limit' = {gains.effort_limit.tolist()!r} is above "
                        f'its start-up value {self.startup_effort_limit.tolist()!r} [N m]: '
                        'it can be lowered while the controller runs, never raised (restart '
                        'the node to raise it)')
                sinusoid = make_reference(values, self.n_joints)
                if self.reference_kind == 'sinusoid':
                    # With 'hold' the sinusoid's parameters are checked but not followed.
                    reference = SinusoidSource(sinusoid)
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self._loop.stage(gains=gains, reference=reference, safety_values=checked)
        if limit is not None and self._trajectory_input is not None:
            # Read by the subscription callback only, in the same thread: no tick sees it.
            self._trajectory_input.velocity_limit = limit
        for changed in (mine, ours, [p for p in parameters if p.name == 'velocity_limit']):
            if changed:
                self._node.get_logger().info(
                    'set ' + ', '.join(f'{p.name}={python_value(p.value)!r}' for p in changed)
                    + '; in force from the next tick')
        return SetParametersResult(successful=True)
