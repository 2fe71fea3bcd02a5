"""ROS 2 node ``simulator``: a simulated arm behind the driver contract.

The arm is the paper's 2-joint cable-driven arm, or, with ``model_file``, any arm given as
an MJCF or URDF model and simulated with MuJoCo; the node holds it as a
:class:`~aitsm_control.plant.Plant` and knows no joint count of its own.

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
``command_timeout``; their schema is :mod:`aitsm_control.nodes.simulator_parameters`. A
relative ``model_file`` is relative to the params file that sets it (the node reads the
``--params-file`` arguments of its command line), otherwise to the working directory; a
missing or broken model file is an error naming the file (and MuJoCo's message), exit code
2, before anything is published. Only ``payload_kg`` (of a plant that has one, as both
kinds do) can be changed while running (``ros2 param set /simulator payload_kg 0.5``); it
takes effect at the next tick.
Everything else is read-only. A key of a params file that is not a parameter is warned
about and ignored.

This module is the wiring: topics, timer, parameters and lockstep. What the drive does with
commands and time is :mod:`aitsm_control.nodes.simulator_drive` (ROS-free), the arm is
:mod:`aitsm_control.plant`.

Run: ``ros2 run aitsm_control simulator --ros-args --params-file config/simulator.yaml``
or ``python -m aitsm_control.nodes.simulator --ros-args --params-file config/simulator.yaml``.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.control import realtime, safety
from aitsm_control.control.throttle import Throttle
from aitsm_control.core.schema import PER_JOINT, SCALAR, by_name
from aitsm_control.nodes.simulator_drive import (
    LATE_FACTOR,
    MAX_CATCH_UP_TICKS,
    EffortCommands,
    HeldCommand,
    PlantClock,
    SimulatorDiverged,
    SimulatorStats,
    divergence_text,
)
from aitsm_control.nodes.simulator_parameters import (
    MODEL_FILE,
    PARAMETERS,
    SETTINGS,
    ModelFileError,
    SimulatorConfigError,
    make_plant,
    model_file_base_dir,
    parameter_table_markdown,
    plant_schema,
    read_settings,
)
from aitsm_control.plant import Plant
from aitsm_control.ros import spinning
from aitsm_control.ros.lockstep import LockstepDriver, StartGate, lockstep_command_qos
from aitsm_control.ros.parameters import (
    coerce_to_declared,
    declare_parameters,
    descriptor,
    parameter_overrides,
    python_value,
    warn_unknown,
)
from aitsm_control.ros.qos import command_qos, overriding_options, publisher_qos

__all__ = [
    'MAX_CATCH_UP_TICKS',
    'PARAMETERS',
    'ModelFileError',
    'SimulatorConfigError',
    'SimulatorDiverged',
    'SimulatorNode',
    'SimulatorStats',
    'main',
    'parameter_table_markdown',
]

NODE_NAME = 'simulator'
STATE_TOPIC = 'joint_states'

#: Minimum interval between two warnings of the same kind [s].
WARN_THROTTLE_S = 2.0
#: Minimum interval between two "timer late" warnings [s].
LATE_WARN_THROTTLE_S = 10.0


class SimulatorNode(Node):
    """The simulated arm as a ROS 2 node (see the module docstring for the interface).

    Parameters
    ----------
    model_base_dir : str or Path, optional
        Directory a relative ``model_file`` is relative to (default: the working directory;
        :func:`main` gives the directory of the params file that set it).
    **kwargs
        Passed to `rclpy.node.Node` (e.g. ``namespace``, ``parameter_overrides``,
        ``context``).

    Raises
    ------
    ModelFileError
        ``model_file`` names no file or one MuJoCo cannot load.
    SimulatorConfigError
        A parameter has the wrong type or is out of range, or a topic name is invalid; the
        message names the key.
    """

    def __init__(self, model_base_dir=None, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._model_base_dir = model_base_dir
        self.stats = SimulatorStats()
        try:
            self._setup()
        except BaseException:
            # Leave nothing half-built behind (timers, publishers, services).
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        try:
            model_file = MODEL_FILE.parse(
                declare_parameters(self, (MODEL_FILE,))[MODEL_FILE.name])
            if model_file:
                # The joints are known once the model is loaded: build the plant from the
                # values given, then declare what it runs with.
                self._arm, values = self._declare_model_arm(model_file)
                values.update(declare_parameters(self, SETTINGS))
            else:
                values = declare_parameters(self, plant_schema() + SETTINGS)
                self._arm = make_plant('', values)
        except ModelFileError:
            raise
        except ValueError as exc:
            raise SimulatorConfigError(str(exc)) from None
        settings = read_settings(values)
        self._specs = by_name(plant_schema(model_file) + SETTINGS)  # for live changes
        self.executor_kind = settings['executor']  # read by main()
        self.realtime_settings = settings['realtime']  # applied by main()
        self._hold = settings['hold_until_first_command']
        self._names = list(self._arm.joint_names)
        self._period = self._arm.dt
        self._period_ns = int(round(self._period * 1e9))
        # The live payload of a plant that carries one.
        self._has_payload = 'payload_kg' in values and hasattr(self._arm, 'payload_kg')

        # Warm-up (Numba's JIT, MuJoCo's first step), so that the first ticks are not late;
        # the reset restarts time, delay line and noise generators.
        self._arm.step(self._arm.gravity_torque())
        self._arm.measure()
        self._arm.reset()
        self._commands = EffortCommands(self._names)
        self._held = HeldCommand(self._arm.effort_limit, settings['command_timeout'],
                                 not self._hold, self.stats)
        self._plant_clock = PlantClock(self._period, self.stats)
        self._stamp_origin_ns = 0      # node-clock stamp of plant tick 0 [ns]
        self._warn_command = Throttle(WARN_THROTTLE_S)
        self._warn_fault = Throttle(WARN_THROTTLE_S)
        self._warn_recover = Throttle(WARN_THROTTLE_S)
        self._warn_late = Throttle(LATE_WARN_THROTTLE_S)

        self._msg = JointState()
        self._msg.header.frame_id = ''
        self._msg.name = list(self._names)

        self._lockstep_on = settings['lockstep']
        self._lockstep = None
        self._start_gate = None
        self._pub = self.create_publisher(
            JointState, STATE_TOPIC, publisher_qos(), qos_overriding_options=overriding_options()
        )
        for key, mtype, cb in (
            ('command_topic', JointState, self._on_joint_command),
            ('commands_array_topic', Float64MultiArray, self._on_array_command),
        ):
            topic = settings[key]
            try:
                self.create_subscription(
                    mtype, topic, self._command_callback(cb), self._command_qos(),
                    qos_overriding_options=overriding_options()
                )
            except (InvalidTopicNameException, ValueError, TypeError) as exc:
                raise SimulatorConfigError(
                    f'parameter {key!r} = {topic!r} is out of range: must be a ROS topic name '
                    f'({exc})'
                ) from None
        warn_unknown(self, 'the simulator node')

        self.add_pre_set_parameters_callback(lambda ps: coerce_to_declared(self, ps))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._timer = self.create_timer(self._period, self._on_timer)
        self._setup_lockstep(settings)
        what = f'model {model_file!r}' if model_file else "the paper's arm"
        payload = f', payload {self._arm.payload_kg:g} kg' if self._has_payload else ''
        self.get_logger().info(
            f'simulating {what}, joints {self._names} at {1.0 / self._period:g} Hz{payload}; '
            + ('holding the arm until the first command' if self._hold
               else 'no hold: zero torque until the first command')
        )

    def _declare_model_arm(self, model_file: str):
        """Build the model-file plant from the given values, then declare its parameters
        with the values it runs with (a per-joint value as one number per joint, an unset
        effort limit as the model's); a per-joint key left to the model and not given is
        not declared.

        Returns
        -------
        plant : Plant
        values : dict
            ``{name: plain value}`` of the declared parameters.
        """
        overrides = parameter_overrides(self)
        specs = [spec for spec in plant_schema(model_file) if spec.name != MODEL_FILE.name]
        given = {spec.name: python_value(overrides[spec.name].value) for spec in specs
                 if spec.name in overrides}
        plant = make_plant(model_file, given, self._model_base_dir)
        n = plant.n_joints
        from_plant = {'effort_limit': plant.effort_limit,
                      'initial_positions': getattr(plant, 'initial_positions', None)}
        values = {}
        for spec in specs:
            value = given.get(spec.name, spec.default)
            if spec.kind == PER_JOINT:
                if value is None or (np.ndim(value) and not len(value)):  # from the model
                    value = from_plant.get(spec.name)
                    if value is None:
                        continue
                value = [float(v) for v in np.broadcast_to(np.asarray(value, float), (n,))]
            elif spec.kind == SCALAR:
                value = float(value)
            self.declare_parameter(spec.name, value, descriptor(spec, n), ignore_override=True)
            values[spec.name] = value
        return plant, values

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # rclpy has refused read-only parameters and wrong types; the live ones get the
        # schema's check (payload_kg >= 0).
        for p in params:
            spec = self._specs.get(p.name)
            if spec is not None and not spec.read_only:
                try:
                    spec.parse(python_value(p.value))
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == 'payload_kg' and self._has_payload:
                self._arm.payload_kg = float(p.value)
                self.get_logger().info(f'payload_kg set to {float(p.value):g} kg')

    # ------------------------------------------------------------------ commands
    def _warn(self, text: str) -> None:
        if self._warn_command.ready():
            self.get_logger().warning(text)

    def _drop(self, why: str) -> None:
        self.stats.commands_dropped += 1
        self._warn(f'command dropped ({self.stats.commands_dropped} so far): {why}')

    def _accept(self, effort: np.ndarray | None, why: str | None) -> None:
        if effort is None:
            self._drop(why)
            return
        clamped, first = self._held.accept(effort, time.monotonic())
        if clamped:
            self._warn(
                f'command {effort.tolist()} N*m beyond effort_limit '
                f'{self._held.limit.tolist()} N*m, clamped ({self.stats.commands_clamped} so far)'
            )
        if first:
            self.get_logger().info('first command received: releasing the arm')

    def _on_joint_command(self, msg: JointState) -> None:
        self._accept(*self._commands.from_joint_state(msg.name, msg.effort))

    def _on_array_command(self, msg: Float64MultiArray) -> None:
        self._accept(*self._commands.from_array(msg.data))

    def _command_for_tick(self, gap: float = 0.0) -> np.ndarray:
        """The held command, or zero torque once it is older than ``command_timeout``.

        ``gap``: time since the previous tick [s]; after a late tick the trip waits one tick.
        """
        late = gap > LATE_FACTOR * self._period
        effort, event = self._held.for_tick(time.monotonic(), late)
        w = self._held.watchdog
        if event == safety.TRIPPED and self._warn_fault.ready():
            self.get_logger().error(
                w.trip_text('command', 'command_timeout') + ': applying zero torque until '
                f'commands return (timeout {self.stats.command_timeouts} since start)')
        elif event == safety.RECOVERED and self._warn_recover.ready():
            self.get_logger().warning(
                f'commands back after {w.last_fault_duration * 1e3:.0f} ms: applying them')
        return effort

    # ------------------------------------------------------------------ tick
    def _on_timer(self) -> None:
        now_s = time.perf_counter()
        if not self._plant_clock.started:
            self._stamp_origin_ns = self.get_clock().now().nanoseconds - self._period_ns
        due, gap, late = self._plant_clock.callback(now_s)
        if late and self._warn_late.ready():
            self.get_logger().warning(
                f'timer late: {gap * 1e3:.1f} ms since the previous tick '
                f'({self.stats.late_callbacks} late callbacks, '
                f'{self.stats.missed_ticks} plant ticks caught up so far)'
            )
        if due == 0:
            return  # the plant is ahead of the clock after a catch-up: no new sample yet
        # Held: the plant was reset at equilibrium with the holding torque g(q0) on its
        # actuator, which measure() reports as the applied effort; time goes on.
        command = self._command_for_tick(gap) if self._held.released else None
        last = self._plant_clock.ticks
        for k in range(last - due + 1, last + 1):
            if command is not None:
                self._arm.step(command)
                self._check_divergence()
            self._publish_tick(k)

    def _publish_tick(self, k: int) -> None:
        """Publish the sample of plant tick k, stamped with its time on the grid."""
        stamp = self._msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._stamp_origin_ns + k * self._period_ns,
                                          1_000_000_000)
        self._publish_sample()

    def _publish_sample(self, stamp=None) -> None:
        """Publish joint_states of the current state, stamped ``stamp`` (lockstep) or with
        the stamp already in the message."""
        q, dq, eff = self._arm.measure()
        self.stats.ticks += 1
        msg = self._msg
        if stamp is not None:
            msg.header.stamp = stamp
        msg.position = q.tolist()
        msg.velocity = dq.tolist()
        msg.effort = eff.tolist()
        self._pub.publish(msg)

    def _check_divergence(self) -> None:
        reason = divergence_text(self._arm)
        if reason is not None:
            raise SimulatorDiverged(reason)

    # ------------------------------------------------------------------ lockstep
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

    def _setup_lockstep(self, settings: dict[str, Any]) -> None:
        """Replace the wall timer by lockstep stepping, and/or hold it behind the gate."""
        subscribers = settings['start_subscribers']
        topic = settings['start_topic']
        if self._lockstep_on:
            self._timer.cancel()
            # Simulated time stands still until a command comes, so a wall-clock command
            # timeout means nothing here: it would trip when the process is merely
            # descheduled between taking a command and stepping on it, and the step would get
            # zero torque. A command that does not come is lockstep_timeout_s's business.
            if self._held.watchdog is not None:
                self._held.watchdog = None
                self.get_logger().info('lockstep: command_timeout is off (simulated time '
                                       'waits for commands; see lockstep_timeout_s)')
            self._lockstep = LockstepDriver(self, self._period, settings['lockstep_timeout_s'],
                                            settings['lockstep_steps'])
            self._start_gate = StartGate(
                self, self._pub, max(1, subscribers),
                [settings['command_topic'], settings['commands_array_topic']],
                self._lockstep.start, topic)
        elif subscribers or topic:
            self._timer.cancel()
            self._start_gate = StartGate(self, self._pub, subscribers, (), self._timer.reset,
                                         topic)

    def _step_plant(self) -> None:
        """One plant tick with the held command (lockstep); frozen while held."""
        if self._held.released:
            self._arm.step(self._command_for_tick())
            self._check_divergence()

    # ------------------------------------------------------------------ accessors
    @property
    def arm(self) -> Plant:
        """The simulated arm (read its true state; step it only through the node)."""
        return self._arm

    @property
    def released(self) -> bool:
        """False while the arm is held waiting for the first command."""
        return self._held.released

    @property
    def command(self) -> np.ndarray:
        """(n,) ndarray [N m]: the last valid command (applied, clamped, while released)."""
        return self._held.effort

    @property
    def plant_ticks(self) -> int:
        """Plant ticks since the first timer callback, run or skipped."""
        return self._plant_clock.ticks

    def destroy_node(self) -> None:
        super().destroy_node()
        s = getattr(self, 'stats', None)
        if s is not None and s.ticks:
            # After destroy_node: the context may be shut down already (Ctrl-C), and a
            # logger without the node's rosout publisher still prints.
            rclpy.logging.get_logger(NODE_NAME).info(s.summary())
        lockstep = getattr(self, '_lockstep', None)
        if lockstep is not None and not lockstep.finished:
            rclpy.logging.get_logger(NODE_NAME).info(lockstep.summary())


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C; return the exit code (0 ok, 1 bad config,
    2 bad command line, params file or model file, 3 numerical divergence)."""
    spinning.set_timer_slack_from_env()  # before rclpy.init: the middleware threads inherit it
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rclpy raises RCLError for unreadable params files
        print(f'[{NODE_NAME}] error: cannot start: {exc}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = SimulatorNode(
            model_base_dir=model_file_base_dir(sys.argv if args is None else args, NODE_NAME))
        # thread_priority, lock_memory, cpu_affinity: on this thread, which spins the node
        realtime.apply(node.realtime_settings, node.get_logger())
        spinning.spin(node, node.executor_kind)  # parameter 'executor'
    except ModelFileError as exc:
        rclpy.logging.get_logger(NODE_NAME).error(f'bad model file: {exc}')
        code = 2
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
