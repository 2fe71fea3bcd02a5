"""ROS 2 node ``simulator``: the simulated cable-driven arm behind the driver contract.

It stands where a real hardware driver stands (see ``docs/driver_contract.md``):

- publishes ``joint_states`` (sensor_msgs/JointState) at ``rate_hz`` from the first tick:
  ``header.stamp`` = the time of the sample's plant tick (see Timing), ``name`` = ``joint_names``,
  ``position`` = quantized encoder reading [rad], ``velocity`` = its finite difference
  [rad/s], ``effort`` = the motor torque applied during the tick [N m];
- subscribes to ``joint_commands`` (sensor_msgs/JointState, ``effort`` matched to the joints
  by name) and ``controller/commands`` (std_msgs/Float64MultiArray, efforts in
  ``joint_names`` order); the last valid command is held and applied every tick, clamped to
  ``effort_limit``; invalid commands are dropped, counted and warned about;
- holds the arm still at its static equilibrium until the first valid command arrives when
  ``hold_until_first_command`` is true, as a drive holding position does before a torque
  controller takes over: time and ``joint_states`` go on, the state stays frozen and the
  reported effort is the holding torque g(q0) the drive applies against gravity. A
  controller that starts from the reported effort (the package's does) takes over without a
  bump; one that starts from zero lets the arm sag until it catches up.

Timing: simulated time keeps up with the clock, as a real arm's physics does. Each timer
callback runs the plant ticks of 1 / ``rate_hz`` that are due by the steady clock since the
first callback (one, normally; more after a late callback, with the held command; none for
a callback that comes right after such a catch-up) and publishes the sample of each,
stamped with the time of its plant tick on that grid: every plant tick has its sample, the
stamps are whole periods apart, and a late callback publishes the samples it owed at
once, as a driver with a send queue does. Late callbacks (gap > 1.5 periods) are counted
and warned about (throttled). After a stall of more than ``MAX_CATCH_UP_TICKS`` the rest
is not replayed: the arm is frozen over it (counted as skipped).

Parameters are those of ``config/simulator.yaml`` (see ``docs/simulator.md``) plus
``hold_until_first_command``, ``command_topic`` and ``commands_array_topic``. Only
``payload_kg`` can be changed while running (``ros2 param set /simulator payload_kg 0.5``);
it takes effect at the next tick. Everything else is read-only.

Run: ``ros2 run aitsm_control simulator --ros-args --params-file config/simulator.yaml``
or ``python -m aitsm_control.nodes.simulator --ros-args --params-file config/simulator.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidTopicNameException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.control import safety
from aitsm_control.plant import ArmParams, FlexibleJointArm
from aitsm_control.ros import spinning
from aitsm_control.ros.lockstep import LockstepDriver, StartGate, lockstep_command_qos
from aitsm_control.ros.parameters import coerce_to_double
from aitsm_control.ros.qos import command_qos, overriding_options, publisher_qos

__all__ = [
    'PARAMETERS',
    'ParamInfo',
    'SimulatorConfigError',
    'SimulatorDiverged',
    'SimulatorNode',
    'SimulatorStats',
    'main',
    'parameter_table_markdown',
]

NODE_NAME = 'simulator'
STATE_TOPIC = 'joint_states'

#: Late callback: the gap since the previous timer callback exceeds this many periods.
LATE_FACTOR = 1.5
#: At most this many plant ticks are run in one callback to catch up with the clock (20 ms
#: at 1 kHz); the rest of a longer stall is skipped, the arm frozen over it: replaying a
#: long stall of the host at once throws the loop off (docs/simulator.md, "Timing").
MAX_CATCH_UP_TICKS = 20
#: Minimum interval between two warnings of the same kind [s].
WARN_THROTTLE_S = 2.0
#: Minimum interval between two "timer late" warnings [s].
LATE_WARN_THROTTLE_S = 10.0

_P = ParameterType


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    """What the node says about one parameter (its ParameterDescriptor and docs row)."""

    type: int  # rcl_interfaces/ParameterType
    unit: str
    source: str  # 'paper', 'assumed' or 'node' (not part of the plant model)
    text: str
    live: bool = False


# Plant keys first, in the order of config/simulator.yaml; their defaults are ArmParams'.
PARAMETERS: dict[str, ParamInfo] = {
    'joint_names': ParamInfo(
        _P.PARAMETER_STRING_ARRAY, '-', 'assumed',
        'names of the two joints in JointState messages'),
    'link_lengths': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'm', 'assumed',
        'link lengths l1, l2 (joint to next joint / joint 2 to tip)'),
    'link_com': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'm', 'assumed',
        'distance from each joint to its link centre of mass (mid-link), 0 <= lc_i <= l_i'),
    'link_masses': ParamInfo(_P.PARAMETER_DOUBLE_ARRAY, 'kg', 'paper', 'link masses'),
    'link_inertias': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'kg*m^2', 'assumed',
        'link inertias about their centres of mass (m*l^2/12)'),
    'motor_inertia': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'kg*m^2', 'assumed',
        'reflected motor inertia I of eq. (1), joint coordinates (rotor x 33^2)'),
    'motor_damping': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m*s/rad', 'assumed',
        'motor viscous damping d_m of eq. (1)'),
    'cable_stiffness': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m/rad', 'assumed',
        'cable (joint) stiffness k_p of eq. (3)'),
    'cable_damping': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m*s/rad', 'assumed',
        'cable (joint) damping k_d of eq. (3)'),
    'coulomb_friction': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m', 'assumed',
        'link Coulomb friction f_c, smoothed as f_c*tanh(dq/v_s)'),
    'viscous_friction': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m*s/rad', 'assumed', 'link viscous friction f_v'),
    'friction_velocity_scale': ParamInfo(
        _P.PARAMETER_DOUBLE, 'rad/s', 'assumed',
        'tanh smoothing velocity v_s of the Coulomb friction'),
    'gravity': ParamInfo(
        _P.PARAMETER_DOUBLE, 'm/s^2', 'assumed',
        'gravitational acceleration along -y (the arm moves in a vertical plane)'),
    'payload_kg': ParamInfo(
        _P.PARAMETER_DOUBLE, 'kg', 'paper',
        'point payload at the tip of link 2, >= 0 (0.5 in the paper scenario two); live: '
        'takes effect at the next tick', live=True),
    'effort_limit': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m', 'assumed',
        'clamp of the applied motor torque, joint side (1.27 N*m x 33, less losses)'),
    'integration_dt': ParamInfo(
        _P.PARAMETER_DOUBLE, 's', 'assumed',
        'RK4 integration step; must divide 1/rate_hz'),
    'encoder_resolution_deg': ParamInfo(
        _P.PARAMETER_DOUBLE, 'deg', 'paper',
        'encoder quantization on the joint side (2000 P/R through the reductions); 0 = off'),
    'position_noise_std': ParamInfo(
        _P.PARAMETER_DOUBLE, 'rad', 'assumed',
        'std of Gaussian position noise added before quantization; 0 = off'),
    'actuation_delay_ticks': ParamInfo(
        _P.PARAMETER_INTEGER, 'ticks', 'assumed',
        'command-to-application delay; 1 = a servo drive one-sample delay'),
    'disturbance_torque': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m', 'assumed',
        'constant disturbance torque tau_d of eq. (2), subtracted on the link side'),
    'disturbance_amplitude': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'N*m', 'assumed',
        'amplitude of the sinusoidal part of tau_d'),
    'disturbance_frequency_hz': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'Hz', 'assumed',
        'frequency of the sinusoidal part of tau_d (its time starts when the arm is '
        'released)'),
    'initial_positions': ParamInfo(
        _P.PARAMETER_DOUBLE_ARRAY, 'rad', 'paper',
        'initial link angles q0, the static equilibrium the arm starts in ((5, -5) deg, the '
        'paper non-zero initial position)'),
    'seed': ParamInfo(
        _P.PARAMETER_INTEGER, '-', 'assumed', 'seed of the measurement-noise generator'),
    'rate_hz': ParamInfo(
        _P.PARAMETER_DOUBLE, 'Hz', 'paper',
        'simulation and joint_states rate: one plant tick and one sample per period, kept '
        'with the clock (1 ms sampling)'),
    'hold_until_first_command': ParamInfo(
        _P.PARAMETER_BOOL, '-', 'node',
        'true: hold the arm still at its static equilibrium until the first valid '
        'command, as a drive holding position does, reporting the holding torque g(q0) '
        'as effort; false: integrate with zero torque from the start (the arm falls '
        'under gravity)'),
    'command_topic': ParamInfo(
        _P.PARAMETER_STRING, '-', 'node',
        'sensor_msgs/JointState effort command topic (a relative name follows the '
        'namespace)'),
    'commands_array_topic': ParamInfo(
        _P.PARAMETER_STRING, '-', 'node',
        'std_msgs/Float64MultiArray effort command topic, efforts in joint_names order'),
    # Lockstep simulation time and the start gate (aitsm_control.ros.lockstep, docs/trials.md).
    'lockstep': ParamInfo(
        _P.PARAMETER_BOOL, '-', 'node',
        'true: publish /clock and step only when the command stamped with the current step '
        'has arrived (deterministic simulation time); false: the plant keeps up with the '
        'wall clock, one step per tick due (Timing, below)'),
    'lockstep_timeout_s': ParamInfo(
        _P.PARAMETER_DOUBLE, 's', 'node',
        'lockstep: wall time to wait for a step command; then the step is taken with the '
        'held command and counted as missed; > 0'),
    'lockstep_steps': ParamInfo(
        _P.PARAMETER_INTEGER, '-', 'node',
        'lockstep: stop after this many steps and go idle (0 = no limit); >= 0'),
    # Safety (aitsm_control.control.safety, docs/safety.md).
    'command_timeout': ParamInfo(
        _P.PARAMETER_DOUBLE, 's', 'node',
        'no valid command for this long (steady clock) after the first one: apply zero '
        'torque, counted and logged, until commands return; 0 = off; >= 0'),
    'start_subscribers': ParamInfo(
        _P.PARAMETER_INTEGER, '-', 'node',
        'hold the first tick until joint_states has this many subscriptions (lockstep: at '
        'least 1, and a command publisher), then 0.5 s more; 0 = start at once; >= 0'),
    'start_topic': ParamInfo(
        _P.PARAMETER_STRING, '-', 'node',
        'also hold the first tick until this topic has a subscription (e.g. a recorder on '
        'controller/state); empty = no such condition'),
    # Loop timing (aitsm_control.ros.spinning, docs/performance.md).
    'executor': ParamInfo(
        _P.PARAMETER_STRING, '-', 'node',
        'executor main() spins the node with: events = rclpy.experimental.EventsExecutor '
        '(lower jitter and CPU), single = rclpy SingleThreadedExecutor'),
}

NODE_DEFAULTS: dict[str, Any] = {
    'hold_until_first_command': True,
    'command_topic': 'joint_commands',
    'commands_array_topic': 'controller/commands',
    'lockstep': False,
    'lockstep_timeout_s': 0.5,
    'lockstep_steps': 0,
    'start_subscribers': 0,
    'start_topic': '',
    'command_timeout': 0.05,
    'executor': spinning.DEFAULT_EXECUTOR,
}

_TYPE_NAMES = {
    _P.PARAMETER_BOOL: 'bool',
    _P.PARAMETER_INTEGER: 'integer',
    _P.PARAMETER_DOUBLE: 'double',
    _P.PARAMETER_STRING: 'string',
    _P.PARAMETER_BYTE_ARRAY: 'byte array',
    _P.PARAMETER_BOOL_ARRAY: 'bool array',
    _P.PARAMETER_INTEGER_ARRAY: 'integer array',
    _P.PARAMETER_DOUBLE_ARRAY: 'double array',
    _P.PARAMETER_STRING_ARRAY: 'string array',
}

_PLANT_KEYS = tuple(f.name for f in dataclasses.fields(ArmParams))


class SimulatorConfigError(ValueError):
    """A parameter of the simulator node is missing, of the wrong type or out of range."""


@dataclasses.dataclass
class SimulatorStats:
    """Counters of the running simulator (also logged when the node is destroyed)."""

    ticks: int = 0
    late_callbacks: int = 0
    missed_ticks: int = 0      # plant ticks a late callback ran to catch up with the clock
    skipped_ticks: int = 0     # ... and the ones beyond MAX_CATCH_UP_TICKS, not run
    commands_applied: int = 0
    commands_dropped: int = 0
    commands_clamped: int = 0
    command_timeouts: int = 0


class SimulatorDiverged(RuntimeError):
    """The integration blew up (non-finite or absurd state); the node stops."""


def _default(key: str) -> Any:
    if key in NODE_DEFAULTS:
        return NODE_DEFAULTS[key]
    v = getattr(ArmParams(), key)
    return list(v) if isinstance(v, tuple) else v


def _descriptor(key: str) -> ParameterDescriptor:
    info = PARAMETERS[key]
    src = '' if info.source == 'node' else f'; {info.source}'
    return ParameterDescriptor(
        name=key,
        type=info.type,
        description=f'{info.text}{src} [{info.unit}]',
        additional_constraints=f'unit: {info.unit}; ' + ('live' if info.live else 'read-only'),
        read_only=not info.live,
    )


def _md_value(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_md_value(x) for x in v) + ']'
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return f'{v:g}'
    return str(v)


def parameter_table_markdown(values: dict[str, Any] | None = None) -> str:
    """The parameter table of ``docs/simulator.md`` (Markdown).

    Parameters
    ----------
    values : dict, optional
        Values to show (e.g. the ``ros__parameters`` of config/simulator.yaml); a key not
        given shows the node's default.
    """
    values = values or {}
    rows = ['| parameter | value | unit | source | live | meaning |',
            '| --- | --- | --- | --- | --- | --- |']
    for key, info in PARAMETERS.items():
        v = values.get(key, _default(key))
        rows.append(f'| `{key}` | {_md_value(v)} | {info.unit} | {info.source} | '
                    f'{"yes" if info.live else "no"} | {info.text} |')
    return '\n'.join(rows)


def _payload_error(value: Any) -> str | None:
    """Return why ``value`` is not a valid payload_kg, or None if it is."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f'payload_kg: bad value {value!r}; valid range: a finite number >= 0 [kg]'
    if not math.isfinite(float(value)) or float(value) < 0.0:
        return f'payload_kg: bad value {value!r}; valid range: a finite number >= 0 [kg]'
    return None


class SimulatorNode(Node):
    """The simulated arm as a ROS 2 node (see the module docstring for the interface).

    Parameters
    ----------
    **kwargs
        Passed to `rclpy.node.Node` (e.g. ``namespace``, ``parameter_overrides``,
        ``context``).

    Raises
    ------
    SimulatorConfigError
        A parameter has the wrong type, is out of range, is unknown, or a topic name is
        invalid; the message names the key.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.stats = SimulatorStats()
        try:
            self._setup()
        except BaseException:
            # Leave nothing half-built behind (timers, publishers, services).
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        values = self._declare_all()
        try:
            params = ArmParams.from_mapping({k: values[k] for k in _PLANT_KEYS if k in values})
        except ValueError as exc:
            raise SimulatorConfigError(str(exc)) from None
        self._hold = bool(values['hold_until_first_command'])
        self.executor_kind = _executor_value(values['executor'])  # read by main()
        self._names = list(params.joint_names)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._limit = np.array(params.effort_limit)
        self._period = 1.0 / params.rate_hz

        # Numba JIT warm-up on a throwaway arm, so that the first ticks are not late.
        warm = FlexibleJointArm(params)
        warm.step(np.zeros(2))
        warm.measure()
        self._arm = FlexibleJointArm(params)
        self._arm.reset()
        self._cmd = np.zeros(2)
        self._released = not self._hold

        self._msg = JointState()
        self._msg.header.frame_id = ''
        self._msg.name = list(self._names)

        self._read_lockstep(values)
        self._read_command_timeout(values)
        qos_opts = overriding_options
        self._pub = self.create_publisher(
            JointState, STATE_TOPIC, publisher_qos(), qos_overriding_options=qos_opts()
        )
        for key, mtype, cb in (
            ('command_topic', JointState, self._on_joint_command),
            ('commands_array_topic', Float64MultiArray, self._on_array_command),
        ):
            topic = values[key]
            try:
                self.create_subscription(
                    mtype, topic, self._command_callback(cb), self._command_qos(),
                    qos_overriding_options=qos_opts()
                )
            except (InvalidTopicNameException, ValueError, TypeError) as exc:
                raise SimulatorConfigError(
                    f'{key}: bad value {topic!r}; valid range: a ROS topic name ({exc})'
                ) from None
        self._check_unknown_overrides()

        self.add_pre_set_parameters_callback(self._before_set_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._last_cb = None
        self._clock_origin = None      # perf_counter of plant tick 0 (one period before the
        self._stamp_origin_ns = 0      # first callback) and its node-clock stamp [ns]
        self._plant_ticks = 0          # plant ticks since then, run or skipped
        self._period_ns = int(round(self._period * 1e9))
        self._last_late_warn = -math.inf
        self._timer = self.create_timer(self._period, self._on_timer)
        self._setup_lockstep(values)
        self.get_logger().info(
            f'simulating {self._names} at {params.rate_hz:g} Hz, payload '
            f'{params.payload_kg:g} kg; '
            + ('holding the arm until the first command' if self._hold
               else 'no hold: zero torque until the first command')
        )

    def _declare_all(self) -> dict[str, Any]:
        values: dict[str, Any] = {}
        for key, info in PARAMETERS.items():
            ptype = info.type
            override = self._parameter_overrides.get(key)
            if override is not None:
                # rate_hz: 1000 or effort_limit: [40, 40] in a params file mean doubles.
                self._parameter_overrides[key] = coerce_to_double(override, Parameter.Type(ptype))
            try:
                p = self.declare_parameter(key, _default(key), _descriptor(key))
            except InvalidParameterTypeException as exc:
                got = self._override_type(key)
                raise SimulatorConfigError(
                    f'{key}: bad type {got}; expected a {_TYPE_NAMES[ptype]} '
                    f'[{info.unit}]'
                ) from exc
            except ParameterException as exc:
                raise SimulatorConfigError(f'{key}: {exc}') from exc
            v = p.value
            if ptype == _P.PARAMETER_DOUBLE_ARRAY or ptype == _P.PARAMETER_STRING_ARRAY:
                v = list(v)
            values[key] = v
        return values

    def _override_type(self, key: str) -> str:
        p = self._parameter_overrides.get(key)
        if p is None:
            return 'unknown'
        return f'{_TYPE_NAMES.get(p.type_.value, p.type_.name)} (value {p.value!r})'

    def _check_unknown_overrides(self) -> None:
        unknown = sorted(k for k in self._parameter_overrides if not self.has_parameter(k))
        if unknown:
            raise SimulatorConfigError(
                f'unknown simulator parameter(s): {", ".join(unknown)}; valid keys: '
                f'{", ".join(sorted(PARAMETERS))} (and qos_overrides.*)'
            )

    # ------------------------------------------------------------------ parameters
    def _before_set_parameters(self, params: list[Parameter]) -> list[Parameter]:
        # 'ros2 param set /simulator payload_kg 1' sends an integer; it means 1.0 kg.
        out = []
        for p in params:
            info = PARAMETERS.get(p.name)
            out.append(p if info is None else coerce_to_double(p, Parameter.Type(info.type)))
        return out

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == 'payload_kg':
                reason = _payload_error(p.value)
                if reason is not None:
                    return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == 'payload_kg':
                self._arm.payload_kg = float(p.value)
                self.get_logger().info(f'payload_kg set to {float(p.value):g} kg')

    # ------------------------------------------------------------------ commands
    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=WARN_THROTTLE_S)

    def _drop(self, why: str) -> None:
        self.stats.commands_dropped += 1
        self._warn(f'command dropped ({self.stats.commands_dropped} so far): {why}')

    def _accept(self, effort: np.ndarray) -> None:
        if np.any(np.abs(effort) > self._limit):
            self.stats.commands_clamped += 1
            self._warn(
                f'command {effort.tolist()} N*m beyond effort_limit {self._limit.tolist()} '
                f'N*m, clamped ({self.stats.commands_clamped} so far)'
            )
        self._cmd = effort
        self.stats.commands_applied += 1
        if self._cmd_watch is not None:
            self._cmd_watch.feed(time.monotonic())
        if not self._released:
            self._released = True
            self.get_logger().info('first command received: releasing the arm')

    def _on_joint_command(self, msg: JointState) -> None:
        names, eff = list(msg.name), list(msg.effort)
        if len(eff) != len(names):
            self._drop(f'JointState with {len(names)} names but {len(eff)} efforts')
            return
        out = np.full(2, math.nan)
        seen = set()
        for n, e in zip(names, eff, strict=True):
            i = self._index.get(n)
            if i is None:
                continue
            if n in seen:
                self._drop(f'joint {n!r} named twice')
                return
            seen.add(n)
            out[i] = e
        missing = [n for n in self._names if n not in seen]
        if missing:
            self._drop(f'JointState without joint(s) {missing}; got names {names}')
            return
        if not np.all(np.isfinite(out)):
            self._drop(f'non-finite effort {out.tolist()}')
            return
        self._accept(out)

    def _on_array_command(self, msg: Float64MultiArray) -> None:
        data = list(msg.data)
        if len(data) != 2:
            self._drop(f'Float64MultiArray with {len(data)} values, expected 2 {self._names}')
            return
        out = np.array(data, dtype=np.float64)
        if not np.all(np.isfinite(out)):
            self._drop(f'non-finite effort {data}')
            return
        self._accept(out)

    # ------------------------------------------------------------------ tick
    def _on_timer(self) -> None:
        now_s = time.perf_counter()
        if self._last_cb is not None:
            gap = now_s - self._last_cb
            if gap > LATE_FACTOR * self._period:
                self.stats.late_callbacks += 1
                if now_s - self._last_late_warn > LATE_WARN_THROTTLE_S:
                    self._last_late_warn = now_s
                    self.get_logger().warning(
                        f'timer late: {gap * 1e3:.1f} ms since the previous tick '
                        f'({self.stats.late_callbacks} late callbacks, '
                        f'{self.stats.missed_ticks} plant ticks caught up so far)'
                    )
        self._tick_gap = 0.0 if self._last_cb is None else now_s - self._last_cb
        self._last_cb = now_s

        due = self._ticks_due(now_s)
        if due == 0:
            return  # the plant is ahead of the clock after a catch-up: no new sample yet
        # Held: the plant was reset at equilibrium with the holding torque g(q0) on its
        # actuator, which measure() reports as the applied effort; time goes on.
        command = self._command_for_tick(self._tick_gap) if self._released else None
        first = self._plant_ticks - due + 1
        for k in range(first, self._plant_ticks + 1):
            if command is not None:
                self._arm.step(command)
                self._check_divergence()
            self._publish_tick(k)

    def _publish_tick(self, k: int) -> None:
        """Publish the sample of plant tick k, stamped with its time on the grid."""
        q, dq, eff = self._arm.measure()
        self.stats.ticks += 1
        msg = self._msg
        ns = self._stamp_origin_ns + k * self._period_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.position = q.tolist()
        msg.velocity = dq.tolist()
        msg.effort = eff.tolist()
        self._pub.publish(msg)

    def _ticks_due(self, now_s: float) -> int:
        """Plant ticks to run now so that simulated time is the clock's, to half a period.

        Plant tick k is due at ``origin + k * period``; the origin is one period before the
        first callback, whose own wake-up delay thus sets the phase (later callbacks may
        wake up to half a period earlier or later than it without a tick too many or too
        few).
        """
        if self._clock_origin is None:
            self._clock_origin = now_s - self._period
            self._stamp_origin_ns = self.get_clock().now().nanoseconds - self._period_ns
        due = int((now_s - self._clock_origin) / self._period + 0.5) - self._plant_ticks
        if due <= 0:
            return 0
        if due > 1:
            self.stats.missed_ticks += min(due, MAX_CATCH_UP_TICKS) - 1
        if due > MAX_CATCH_UP_TICKS:
            self.stats.skipped_ticks += due - MAX_CATCH_UP_TICKS
            self._plant_ticks += due - MAX_CATCH_UP_TICKS
            due = MAX_CATCH_UP_TICKS
        self._plant_ticks += due
        return due

    # ------------------------------------------------------------------ lockstep
    def _read_lockstep(self, values: dict[str, Any]) -> None:
        """Check the lockstep and start-gate parameters (see aitsm_control.ros.lockstep)."""
        self._lockstep_on = bool(values['lockstep'])
        timeout = values['lockstep_timeout_s']
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise SimulatorConfigError(
                f'lockstep_timeout_s: bad value {timeout!r}; valid range: a number > 0 [s]')
        for key in ('lockstep_steps', 'start_subscribers'):
            if values[key] < 0:
                raise SimulatorConfigError(
                    f'{key}: bad value {values[key]!r}; valid range: an integer >= 0')
        self._lockstep = None
        self._start_gate = None

    def _command_qos(self) -> QoSProfile:
        # Lockstep waits for every command: a best-effort subscription could lose one.
        return lockstep_command_qos() if self._lockstep_on else command_qos()

    def _command_callback(self, callback):
        """The command callback; in lockstep, an accepted command also drives the step."""
        if not self._lockstep_on:
            return callback

        def on_command(msg):
            applied = self.stats.commands_applied
            callback(msg)
            if self.stats.commands_applied != applied and self._lockstep is not None:
                header = getattr(msg, 'header', None)
                self._lockstep.on_command(None if header is None else header.stamp)

        return on_command

    def _setup_lockstep(self, values: dict[str, Any]) -> None:
        """Replace the wall timer by lockstep stepping, and/or hold it behind the gate."""
        subscribers = int(values['start_subscribers'])
        topic = values['start_topic']
        if self._lockstep_on:
            self._timer.cancel()
            # Simulated time stands still until a command comes, so a wall-clock command
            # timeout means nothing here: it would trip when the process is merely
            # descheduled between taking a command and stepping on it, and the step would get
            # zero torque. A command that does not come is lockstep_timeout_s's business.
            if getattr(self, '_cmd_watch', None) is not None:
                self._cmd_watch = None
                self.get_logger().info('lockstep: command_timeout is off (simulated time '
                                       'waits for commands; see lockstep_timeout_s)')
            self._lockstep = LockstepDriver(self, self._period, values['lockstep_timeout_s'],
                                            values['lockstep_steps'])
            self._start_gate = StartGate(
                self, self._pub, max(1, subscribers),
                [values['command_topic'], values['commands_array_topic']],
                self._lockstep.start, topic)
        elif subscribers or topic:
            self._timer.cancel()
            self._start_gate = StartGate(self, self._pub, subscribers, (), self._timer.reset,
                                         topic)

    def _publish_sample(self, stamp) -> None:
        """Publish joint_states of the current state, stamped ``stamp`` (lockstep)."""
        q, dq, eff = self._arm.measure()
        self.stats.ticks += 1
        msg = self._msg
        msg.header.stamp = stamp
        msg.position = q.tolist()
        msg.velocity = dq.tolist()
        msg.effort = eff.tolist()
        self._pub.publish(msg)

    def _step_plant(self) -> None:
        """One plant tick with the held command (lockstep); frozen while held."""
        if self._released:
            self._arm.step(self._command_for_tick())
            self._check_divergence()

    # ------------------------------------------------------------------ safety
    def _read_command_timeout(self, values: dict[str, Any]) -> None:
        timeout = values['command_timeout']
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise SimulatorConfigError(
                f'command_timeout: bad value {timeout!r}; valid range: a number >= 0 [s] '
                '(0 = off)')
        self._cmd_watch = safety.Watchdog(timeout) if timeout > 0.0 else None
        self._zero = np.zeros(2)

    def _command_for_tick(self, gap: float = 0.0) -> np.ndarray:
        """The held command, or zero torque once it is older than ``command_timeout``.

        ``gap``: time since the previous tick [s]. After a late tick (a stalled process) a
        command may be waiting behind the timer, so the trip waits one tick (once).
        """
        w = self._cmd_watch
        if w is None:
            return self._cmd
        event = w.check(time.monotonic(), late=gap > LATE_FACTOR * self._period)
        if event == 'tripped':
            self.stats.command_timeouts += 1
            self.get_logger().error(
                w.trip_text('command', 'command_timeout') + ': applying zero torque until '
                f'commands return (timeout {self.stats.command_timeouts} since start)',
                throttle_duration_sec=WARN_THROTTLE_S)
        elif event == 'recovered':
            self.get_logger().warning(
                f'commands back after {w.last_fault_duration * 1e3:.0f} ms: applying them',
                throttle_duration_sec=WARN_THROTTLE_S)
        return self._zero if w.faulted else self._cmd

    def _check_divergence(self) -> None:
        arm = self._arm
        reason = safety.divergence(np.concatenate([arm.q, arm.phi]),
                                   np.concatenate([arm.dq, arm.dphi]))
        if reason is not None:
            raise SimulatorDiverged(
                f'numerical divergence at plant tick {arm.tick} (t = {arm.t:.4f} s): '
                f'{reason}; stopping instead of publishing it (q, dq are link angles and '
                'rates, then motor angles and rates)')

    # ------------------------------------------------------------------ accessors
    @property
    def arm(self) -> FlexibleJointArm:
        """The simulated arm (read its true state; step it only through the node)."""
        return self._arm

    @property
    def released(self) -> bool:
        """False while the arm is held waiting for the first command."""
        return self._released

    def destroy_node(self) -> None:
        super().destroy_node()
        s = getattr(self, 'stats', None)
        if s is not None and s.ticks:
            # After destroy_node: the context may be shut down already (Ctrl-C), and a
            # logger without the node's rosout publisher still prints.
            rclpy.logging.get_logger(NODE_NAME).info(
                f'stopping after {s.ticks} ticks: {s.late_callbacks} late callbacks '
                f'({s.missed_ticks} plant ticks caught up, {s.skipped_ticks} skipped), '
                f'{s.commands_applied} commands applied, '
                f'{s.commands_dropped} dropped, {s.commands_clamped} clamped, '
                f'{s.command_timeouts} command timeouts'
            )
        lockstep = getattr(self, '_lockstep', None)
        if lockstep is not None and not lockstep.finished:
            rclpy.logging.get_logger(NODE_NAME).info(lockstep.summary())


def _executor_value(value: str) -> str:
    if value not in spinning.EXECUTORS:
        raise SimulatorConfigError(
            f'executor: bad value {value!r}; valid range: one of '
            f'{", ".join(spinning.EXECUTORS)}')
    return value


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C; return the exit code (0 ok, 1 bad config,
    2 bad command line or params file, 3 numerical divergence)."""
    spinning.set_timer_slack_from_env()  # before rclpy.init: the middleware threads inherit it
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rclpy raises RCLError for unreadable params files
        print(f'[{NODE_NAME}] error: cannot start: {exc}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = SimulatorNode()
        spinning.spin(node, node.executor_kind)  # parameter 'executor'
    except SimulatorConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(f'bad parameter: {exc}')
        code = 1
    except SimulatorDiverged as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        code = 3
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
