"""The ``controller`` node: the TDE-AITSM law (or Controller 2) at 1 kHz on ROS 2 topics.

Run::

    ros2 run aitsm_control controller --ros-args --params-file config/aitsm.yaml
    python -m aitsm_control.controller_node --ros-args --params-file config/aitsm.yaml

Interface (topic names are relative, ``~/`` is private to the node, e.g. ``/controller/x``):

- subscribes ``joint_states`` (sensor_msgs/JointState): the controlled joints are picked by
  name; a message with a missing joint, inconsistent array lengths, duplicated names or a
  non-finite position is dropped, counted and reported with a throttled warning;
- publishes ``joint_commands`` (sensor_msgs/JointState, ``effort`` [N m], ``header.stamp``
  copied from the JointState the command was computed from) or, with
  ``command_format: float64_multi_array``, ``~/commands`` (std_msgs/Float64MultiArray,
  efforts in ``joint_names`` order);
- publishes ``~/state`` (std_msgs/Float64MultiArray, see :mod:`aitsm_control.state_layout`);
- subscribes ``~/reference`` (trajectory_msgs/JointTrajectory): the first point overrides
  the built-in sinusoid until ``~/reset``;
- serves ``~/reset`` (std_srvs/Trigger).

Nothing is published before the first valid JointState; the law is reset at that q (and
the effort it reports, for a bumpless start) and the reference time starts at 0 then.
Gains are live-tunable with ``ros2 param set``; a change is validated by the core as a
whole and swapped in at the start of the next tick.
"""

import array
import math
import signal
import sys
import time

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from . import state_layout
from .core import SPECS, make_controller, make_gains
from .joint_state_check import JointStateRejected, JointStateSelector, trajectory_point
from .qos import overriding_options, publisher_qos, reference_qos, state_qos
from .ros_params import (
    NODE_PARAMS,
    REFERENCE_PARAMS,
    STRUCTURAL_GAINS,
    check_node_value,
    coerce_to_double,
    gain_default,
    gain_descriptor,
    make_reference,
    node_descriptor,
    parameter_mapping,
    python_value,
)

NODE_NAME = 'controller'
#: A tick whose measured period exceeds the nominal one by more than this is late [s].
LATE_THRESHOLD_S = 0.5e-3
#: At most one warning of a kind per this many seconds.
WARN_PERIOD_S = 2.0
#: How long shutdown waits for the zero command to be acknowledged [s].
ZERO_ACK_TIMEOUT_S = 0.5

_I = state_layout.FIELD_INDEX
_DIAG_ROWS = ('e', 'de', 's', 'theta', 'k_hat', 'rho3_hat', 'w_hat', 'tau_raw')

__all__ = ['ControllerNode', 'main']


class _Throttle:
    """True at most once per ``period`` seconds (cheap: no frame inspection per call)."""

    def __init__(self, period):
        self.period = period
        self._last = -math.inf

    def ready(self):
        now = time.monotonic()
        if now - self._last >= self.period:
            self._last = now
            return True
        return False


class ControllerNode(Node):
    """The control law on a 1 kHz timer, fed by ``joint_states``.

    Parameters
    ----------
    node_name : str, optional
        Default ``'controller'``.
    cli_args : list of str, optional
        The command line rclpy was initialised with; used only to warn when a
        ``--params-file`` was given but none of its entries applies to this node.
    **kwargs
        Passed to ``rclpy.node.Node`` (e.g. ``parameter_overrides``, ``namespace``).

    Raises
    ------
    ValueError
        An invalid parameter at start-up; the message names it, its value and the rule.
    """

    def __init__(self, node_name=NODE_NAME, cli_args=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._params_file_given = '--params-file' in (cli_args or ())
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ construction
    def _declare(self, name, default, descriptor):
        """Declare one parameter; an integer override of a double parameter is converted."""
        # rclpy keeps the --ros-args / params-file values in _parameter_overrides and takes
        # them at declaration. 'rate_hz: 1000' or 'effort_limit: [30, 30]' are integers in
        # YAML, which rclpy would refuse for a double parameter.
        overrides = getattr(self, '_parameter_overrides', None)
        if isinstance(overrides, dict) and name in overrides:
            expected = Parameter.Type.from_parameter_value(default)
            overrides[name] = coerce_to_double(overrides[name], expected)
        try:
            return python_value(self.declare_parameter(name, default, descriptor).value)
        except InvalidParameterValueException:
            # Outside the descriptor's floating_point_range: say it the core's way.
            value = python_value(overrides[name].value) if name in (overrides or {}) else None
            raise ValueError(f'parameter {name!r} = {value!r} is out of range: must be '
                             f'{descriptor.additional_constraints}') from None
        except InvalidParameterTypeException as exc:
            raise ValueError(f'parameter {name!r}: {exc}') from None

    def _setup(self):
        log = self.get_logger()
        node_params = {p.name: p for p in NODE_PARAMS}
        # controller_type first: it decides which gains exist (rclpy reads the params-file
        # value at declaration).
        kind = check_node_value('controller_type', self._declare(
            'controller_type', 'aitsm', node_descriptor(node_params['controller_type'])))
        rate_hz = check_node_value('rate_hz', self._declare(
            'rate_hz', 1000.0, node_descriptor(node_params['rate_hz'])))
        command_format = check_node_value('command_format', self._declare(
            'command_format', 'joint_state', node_descriptor(node_params['command_format'])))
        specs = SPECS[kind]
        names_spec = next(s for s in specs if s.name == 'joint_names')
        joint_names = self._declare('joint_names', gain_default(names_spec),
                                    gain_descriptor(names_spec, len(names_spec.default)))
        n = len(joint_names)
        for spec in specs:
            if spec.name != 'joint_names':
                self._declare(spec.name, gain_default(spec), gain_descriptor(spec, n))
        for name in REFERENCE_PARAMS:
            p = node_params[name]
            self._declare(name, p.default_value(n), node_descriptor(p))

        self._kind = kind
        self._dt = 1.0 / rate_hz
        self._n = n
        self._gain_names = tuple(s.name for s in specs)
        self._tunable = frozenset(
            name for name in self._gain_names + REFERENCE_PARAMS
            if name not in STRUCTURAL_GAINS)
        values = self._current_values()
        try:
            self._law = make_controller(kind, values, self._dt)
            self._sinusoid = make_reference(values, n)
        except ValueError as exc:
            raise ValueError(f"{exc} (parameters not given take the paper's values for "
                             f'{len(names_spec.default)} joints)') from None
        self._joint_names = tuple(self._law.gains.joint_names)
        self._selector = JointStateSelector(self._joint_names)
        # Compile (or load from numba's cache) before the first tick, not during it.
        zeros = np.zeros(n)
        self._law.step(zeros, zeros, zeros, zeros)
        self._law.reset(zeros)

        # Run-time state. Callbacks run one at a time (single-threaded executor); anything
        # a callback hands to the tick goes through one attribute, read and cleared at the
        # start of the tick, so a change is never half-applied.
        self._sample = None            # (q, stamp, msg) of the latest valid JointState
        self._samples_received = 0
        self._samples_used = 0
        self._stale_ticks = 0
        self._dropped = 0
        self._running = False
        self._t0 = None
        self._staged = None            # (gains, sinusoid) validated by the parameter callback
        self._reset_requested = False
        self._override = None          # (qd, dqd, ddqd) from ~/reference
        self._last_tick = None
        self._late_ticks = 0
        self._nonfinite = 0
        self._commands_sent = 0
        self._last_tau = np.zeros(n)
        self._warn_drop = _Throttle(WARN_PERIOD_S)
        self._warn_reference = _Throttle(WARN_PERIOD_S)
        self._warn_nonfinite = _Throttle(WARN_PERIOD_S)
        self._state_buf = np.zeros((len(state_layout.FIELDS), n))

        qos_opts = overriding_options
        self._command_format = command_format
        if command_format == 'joint_state':
            self._cmd_pub = self.create_publisher(JointState, 'joint_commands', publisher_qos(),
                                                  qos_overriding_options=qos_opts())
            self._cmd_msg = JointState()
            self._cmd_msg.name = list(self._joint_names)
        else:
            self._cmd_pub = self.create_publisher(Float64MultiArray, '~/commands',
                                                  publisher_qos(),
                                                  qos_overriding_options=qos_opts())
            self._cmd_msg = Float64MultiArray()
        self._state_pub = self.create_publisher(Float64MultiArray, '~/state', publisher_qos(),
                                                qos_overriding_options=qos_opts())
        self._state_msg = Float64MultiArray()
        self._state_msg.layout.dim = [
            MultiArrayDimension(label=label, size=size, stride=stride)
            for label, size, stride in state_layout.layout_dims(self._joint_names)]
        self.create_subscription(JointState, 'joint_states', self._on_joint_state, state_qos(),
                                 qos_overriding_options=qos_opts())
        self.create_subscription(JointTrajectory, '~/reference', self._on_reference,
                                 reference_qos(), qos_overriding_options=qos_opts())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        overrides = getattr(self, '_parameter_overrides', None) or {}
        unknown = sorted(k for k in overrides if not self.has_parameter(k))
        if unknown:
            log.warning(f'ignoring parameter(s) {", ".join(map(repr, unknown))}: not '
                        f'parameters of controller_type {kind!r}')
        ours = self._gain_names + REFERENCE_PARAMS + tuple(p.name for p in NODE_PARAMS)
        if self._params_file_given and not any(name in overrides for name in ours):
            log.warning(f'no entry of the params file applies to node '
                        f"{self.get_fully_qualified_name()}: running with the paper's "
                        'defaults. Its top-level key must match the node, e.g. '
                        '"/**/controller:" for any namespace')
        self._timer = self.create_timer(self._dt, self._on_timer)
        cmd_topic = (self.resolve_topic_name('joint_commands') if command_format == 'joint_state'
                     else self.resolve_topic_name('~/commands'))
        log.info(f'{kind} law on joints {list(self._joint_names)} at {rate_hz:g} Hz; waiting '
                 f'for {self.resolve_topic_name("joint_states")}, commands on {cmd_topic}')

    def _current_values(self):
        names = self._gain_names + REFERENCE_PARAMS
        return parameter_mapping(self.get_parameters(names))

    # ------------------------------------------------------------------ callbacks
    def _on_joint_state(self, msg):
        try:
            q = self._selector.select(msg.name, msg.position, msg.velocity, msg.effort)
        except JointStateRejected as exc:
            self._dropped += 1
            if self._warn_drop.ready():
                self.get_logger().warning(f'dropped a JointState ({self._dropped} so far): '
                                          f'{exc}')
            return
        self._sample = (q, msg.header.stamp, msg)
        self._samples_received += 1

    def _on_reference(self, msg):
        try:
            if not msg.points:
                raise JointStateRejected('no points')
            p = msg.points[0]
            ref = trajectory_point(self._joint_names, msg.joint_names, p.positions,
                                   p.velocities, p.accelerations)
        except JointStateRejected as exc:
            if self._warn_reference.ready():
                self.get_logger().warning(f'rejected a reference JointTrajectory: {exc}')
            return
        if self._override is None:
            self.get_logger().info('reference from ~/reference in force until ~/reset')
        self._override = ref

    def _on_reset(self, request, response):
        del request
        if not self._running:
            response.success = False
            response.message = 'not running yet: no valid joint_states received'
            return response
        self._reset_requested = True
        response.success = True
        response.message = ('reset at the next tick: integral, adaptive state and TDE '
                            'history cleared, reference time restarts at 0, built-in '
                            'reference back in force')
        return response

    def _coerce_parameters(self, parameters):
        """Pre-set callback: integer values for double parameters become doubles."""
        out = []
        for p in parameters:
            if self.has_parameter(p.name):
                p = coerce_to_double(p, self.get_parameter(p.name).type_)
            out.append(p)
        return out

    def _on_set_parameters(self, parameters):
        """Validate a proposed set as a whole; stage it for the next tick if valid.

        rclpy has already refused read-only parameters and wrong types. ``SetParameters``
        (what ``ros2 param set`` calls) brings one parameter per call, judged on its own;
        ``SetParametersAtomically`` brings the whole list, accepted or refused together.
        """
        ours = [p for p in parameters if p.name in self._tunable]
        if not ours:
            return SetParametersResult(successful=True)
        values = self._current_values()
        values.update(parameter_mapping(ours))
        try:
            gains = make_gains(self._kind, values, self._dt)
            sinusoid = make_reference(values, self._n)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._staged = (gains, sinusoid)
        self.get_logger().info(
            'set ' + ', '.join(f'{p.name}={python_value(p.value)!r}' for p in ours)
            + '; in force from the next tick')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ the tick
    def _apply_pending(self):
        staged, self._staged = self._staged, None
        if staged is not None:
            gains, sinusoid = staged
            self._law.set_gains(gains)
            self._sinusoid = sinusoid

    def _measurement_for_tick(self):
        """The JointState this tick uses: the latest valid one.

        Hook for the watchdog (a later issue): ``self._samples_received`` not advancing
        since the last tick means no new measurement; today the tick steps with the last
        one anyway and only counts it in ``self._stale_ticks``.
        """
        if self._samples_received == self._samples_used and self._running:
            self._stale_ticks += 1
        self._samples_used = self._samples_received
        return self._sample

    def _start(self, q, msg):
        """Reset the law at q and restart reference time at 0.

        The TDE torque history starts at the torque being applied, so that the law takes
        over without a bump (a holding torque against gravity is not dropped to 0): the
        JointState's ``effort``, or if it has none, the last command (0 before the first).
        """
        tau0 = self._selector.effort(msg.name, msg.effort)
        if tau0 is None:
            tau0 = self._last_tau
        self._law.reset(q, tau0)
        self._t0 = self.get_clock().now()
        self._override = None
        self._running = True

    def _on_timer(self):
        now = time.perf_counter()
        period = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self._apply_pending()
        sample = self._measurement_for_tick()
        if sample is None:
            return  # nothing is published before the first valid JointState
        q, stamp, msg = sample
        if not self._running or self._reset_requested:
            self._reset_requested = False
            self._start(q, msg)
        elif period - self._dt > LATE_THRESHOLD_S:
            self._late_ticks += 1
        t = (self.get_clock().now() - self._t0).nanoseconds * 1e-9
        if self._override is not None:
            qd, dqd, ddqd = self._override
        else:
            qd, dqd, ddqd = self._sinusoid.sample(t)
        c0 = time.perf_counter()
        tau = self._law.step(q, qd, dqd, ddqd)
        compute = time.perf_counter() - c0
        tau = self._safe(tau)
        self._publish_command(tau, stamp)
        self._last_tau = tau

        buf = self._state_buf
        diag = self._law.diagnostics()
        buf[_I['t']] = t
        buf[_I['stamp']] = stamp.sec + stamp.nanosec * 1e-9
        buf[_I['qd']] = qd
        buf[_I['dqd']] = dqd
        buf[_I['ddqd']] = ddqd
        buf[_I['q']] = q
        for name in _DIAG_ROWS:
            buf[_I[name]] = diag[name]
        buf[_I['tau']] = tau
        buf[_I['period']] = period
        buf[_I['compute']] = compute
        buf[_I['late_ticks']] = self._late_ticks
        self._state_msg.data = array.array('d', buf.tobytes())
        self._state_pub.publish(self._state_msg)

    def _safe(self, tau):
        """The last line before the motor: finite and within +-effort_limit, always."""
        limit = self._law.gains.effort_limit
        if not np.all(np.isfinite(tau)):
            self._nonfinite += 1
            if self._warn_nonfinite.ready():
                self.get_logger().error(f'non-finite torque {tau.tolist()!r} '
                                        f'({self._nonfinite} so far): commanding zero')
            tau = np.zeros(self._n)
        tau = np.clip(tau, -limit, limit)
        if not (np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)):
            raise RuntimeError(f'torque {tau.tolist()!r} outside +-{limit.tolist()!r}')
        return tau

    def _publish_command(self, tau, stamp):
        msg = self._cmd_msg
        if self._command_format == 'joint_state':
            msg.header.stamp = stamp
            msg.effort = array.array('d', tau.tobytes())
        else:
            msg.data = array.array('d', tau.tobytes())
        self._cmd_pub.publish(msg)
        self._commands_sent += 1

    # ------------------------------------------------------------------ shutdown
    def publish_zero_command(self):
        """Publish zero effort once, if any command was sent; wait briefly for delivery.

        Returns
        -------
        bool
            Whether a zero command was published.
        """
        if not self._commands_sent:
            return False
        self._timer.cancel()
        self._publish_command(np.zeros(self._n), self.get_clock().now().to_msg())
        self._cmd_pub.wait_for_all_acked(Duration(seconds=ZERO_ACK_TIMEOUT_S))
        self.get_logger().info('published zero effort')
        return True


class _StopRequest:
    """SIGINT / SIGTERM handler that only sets a flag; the spin loop checks it.

    Raising KeyboardInterrupt from the handler would surface inside whatever C++ call the
    main thread is in (rclpy's message take, for one), as a pybind11 RuntimeError instead
    of a clean stop.
    """

    def __init__(self):
        self.requested = False
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum, frame):
        del signum, frame
        self.requested = True


def _spin_until_stopped(node, stop):
    # The wait returns at every 1 kHz tick, so a signal is seen within a millisecond.
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop.requested and node.context.ok():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)


def main(args=None):
    """Entry point of ``ros2 run aitsm_control controller``.

    Returns
    -------
    int
        0 after a normal stop (Ctrl-C / SIGTERM), 1 if a parameter is invalid, 2 if the
        command line or the params file cannot be read.
    """
    # rclpy's own signal handler would shut the context down on Ctrl-C, before the zero
    # command could be sent: SIGINT and SIGTERM end the spin loop instead (also when
    # the parent left SIGINT ignored, as a non-interactive shell does for '&' jobs).
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy raises RCLError for a missing or unparsable params file
        print(f'[{NODE_NAME}] cannot start: {exc}', file=sys.stderr)
        return 2
    stop = _StopRequest()
    node = None
    try:
        node = ControllerNode(cli_args=sys.argv if args is None else args)
        # SingleThreadedExecutor; the EventsExecutor is measured in a later issue.
        _spin_until_stopped(node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        if node is not None:
            raise
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid parameters: {exc}')
        rclpy.try_shutdown()
        return 1
    finally:
        if node is not None:
            if node.context.ok():
                node.publish_zero_command()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
