"""ROS 2 node ``simulator``: the simulated cable-driven arm behind the driver contract.

It stands where a real hardware driver stands (see ``docs/driver_contract.md``):

- publishes ``joint_states`` (sensor_msgs/JointState) at ``rate_hz`` from the first tick:
  ``header.stamp`` = the node clock's time of the sample, ``name`` = ``joint_names``,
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

Timing: one timer callback = one plant tick of 1 / ``rate_hz``. A late callback does not
catch up by stepping several ticks: simulated time then falls behind the clock, and each
late callback (gap > 1.5 periods) is counted and warned about (throttled).

Parameters are those of ``config/simulator.yaml`` (see ``docs/simulator.md``) plus
``hold_until_first_command``, ``command_topic`` and ``commands_array_topic``. Only
``payload_kg`` can be changed while running (``ros2 param set /simulator payload_kg 0.5``);
it takes effect at the next tick. Everything else is read-only.

Run: ``ros2 run aitsm_control simulator --ros-args --params-file config/simulator.yaml``
or ``python -m aitsm_control.simulator_node --ros-args --params-file config/simulator.yaml``.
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
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.plant import ArmParams, FlexibleJointArm
from aitsm_control.qos import command_qos, overriding_options, publisher_qos
from aitsm_control.ros_params import coerce_to_double

__all__ = [
    'PARAMETERS',
    'ParamInfo',
    'SimulatorConfigError',
    'SimulatorNode',
    'SimulatorStats',
    'main',
    'parameter_table_markdown',
]

NODE_NAME = 'simulator'
STATE_TOPIC = 'joint_states'

#: Late callback: the gap since the previous timer callback exceeds this many periods.
LATE_FACTOR = 1.5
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
        'simulation and joint_states rate: one timer callback = one tick (1 ms sampling)'),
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
}

NODE_DEFAULTS: dict[str, Any] = {
    'hold_until_first_command': True,
    'command_topic': 'joint_commands',
    'commands_array_topic': 'controller/commands',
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
    missed_ticks: int = 0
    commands_applied: int = 0
    commands_dropped: int = 0
    commands_clamped: int = 0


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
                    mtype, topic, cb, command_qos(), qos_overriding_options=qos_opts()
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
        self._last_late_warn = -math.inf
        self._timer = self.create_timer(self._period, self._on_timer)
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
                self.stats.missed_ticks += round(gap / self._period) - 1
                if now_s - self._last_late_warn > LATE_WARN_THROTTLE_S:
                    self._last_late_warn = now_s
                    self.get_logger().warning(
                        f'timer late: {gap * 1e3:.1f} ms since the previous tick '
                        f'({self.stats.late_callbacks} late callbacks, '
                        f'{self.stats.missed_ticks} ticks behind the clock so far)'
                    )
        self._last_cb = now_s

        if self._released:
            self._arm.step(self._cmd)
            q, dq, eff = self._arm.measure()
        else:
            # Held: the plant was reset at equilibrium with the holding torque g(q0) on
            # its actuator, which measure() reports as the applied effort.
            q, dq, eff = self._arm.measure()
        self.stats.ticks += 1
        msg = self._msg
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.position = q.tolist()
        msg.velocity = dq.tolist()
        msg.effort = eff.tolist()
        self._pub.publish(msg)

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
                f'({s.missed_ticks} ticks behind), {s.commands_applied} commands applied, '
                f'{s.commands_dropped} dropped, {s.commands_clamped} clamped'
            )


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C; return the exit code (0 ok, 1 bad config,
    2 bad command line or params file)."""
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rclpy raises RCLError for unreadable params files
        print(f'[{NODE_NAME}] error: cannot start: {exc}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = SimulatorNode()
        rclpy.spin(node)
    except SimulatorConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(f'bad parameter: {exc}')
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
