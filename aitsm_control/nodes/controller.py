"""The ``controller`` node: the TDE-AITSM law (or Controller 2) at 1 kHz on ROS 2 topics.

Run::

    ros2 run aitsm_control controller --ros-args --params-file config/aitsm.yaml
    python -m aitsm_control.nodes.controller --ros-args --params-file config/aitsm.yaml

Interface (topic names are relative, ``~/`` is private to the node, e.g. ``/controller/x``):

- subscribes ``joint_states`` (sensor_msgs/JointState): the controlled joints are picked by
  name; a message with a missing joint, inconsistent array lengths, duplicated names or a
  non-finite position is dropped, counted and reported with a throttled warning;
- publishes ``joint_commands`` (sensor_msgs/JointState, ``effort`` [N m], ``header.stamp``
  copied from the JointState the command was computed from) or, with
  ``command_format: float64_multi_array``, ``~/commands`` (std_msgs/Float64MultiArray,
  efforts in ``joint_names`` order);
- publishes ``~/state`` (std_msgs/Float64MultiArray, see
  :mod:`aitsm_control.control.state_layout`);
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
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from aitsm_control.control import safety, state_layout, timing
from aitsm_control.control.joint_state_check import (
    JointStateRejected,
    JointStateSelector,
    trajectory_point,
)
from aitsm_control.core import SPECS, make_controller, make_gains
from aitsm_control.core.laws import DIAGNOSTIC_NAMES
from aitsm_control.ros import spinning
from aitsm_control.ros.parameters import (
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
    safety_descriptor,
)
from aitsm_control.ros.qos import overriding_options, publisher_qos, reference_qos, state_qos

NODE_NAME = 'controller'
#: A tick whose measured period exceeds the nominal one by more than this is late [s].
LATE_THRESHOLD_S = 0.5e-3
#: At most one warning of a kind per this many seconds.
WARN_PERIOD_S = 2.0
#: How long shutdown waits for the last state messages to be acknowledged [s]: longer than
#: one heartbeat period of the middleware (Fast DDS: 3 s).
STATE_ACK_TIMEOUT_S = 3.5
#: How long shutdown waits for the zero command to be acknowledged [s].
ZERO_ACK_TIMEOUT_S = 0.5

_I = state_layout.FIELD_INDEX
_DIAG_ROWS = ('e', 'de', 's', 'theta', 'k_hat', 'rho3_hat', 'w_hat', 'tau_raw')
# The same rows as index arrays: state rows <- rows of the law's diagnostic_array().
_STATE_DIAG_ROWS = np.array([_I[name] for name in _DIAG_ROWS], dtype=np.intp)
_LAW_DIAG_ROWS = np.array([DIAGNOSTIC_NAMES.index(name) for name in _DIAG_ROWS],
                          dtype=np.intp)
#: Values of the ``timer`` parameter (what calls the tick); docs/performance.md.
TIMERS = ('loop', 'ros')
DEFAULT_TIMER = 'loop'
#: Default of ``loop_spin_us`` [us].
DEFAULT_LOOP_SPIN_US = 0.0
#: Period of the ``diagnostics`` messages [s] (steady time).
DIAGNOSTICS_PERIOD_S = 1.0
#: ``diagnostics`` warns when more than this fraction of the last second's ticks were late.
LATE_WARN_FRACTION = 0.001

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


def _bind_array(msg, field, shape):
    """Give ``msg.<field>`` (a float64 sequence) an array of ``shape`` and a numpy view of it.

    Writing into the view writes the message's own data: the tick fills it in place and
    publishes, with no copy and no allocation. Returns ``(array.array, ndarray view)``.
    """
    arr = array.array('d', bytes(8 * int(np.prod(shape))))
    setattr(msg, field, arr)
    return arr, np.frombuffer(arr, dtype=np.float64).reshape(shape)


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
        self._trigger = check_node_value('trigger', self._declare(
            'trigger', 'timer', node_descriptor(node_params['trigger'])))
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
        for p in safety.SAFETY_PARAMS:   # watchdog and limits (docs/safety.md), live
            self._declare(p.name, p.default_value(n), safety_descriptor(p))
        self._setup_timing(1.0 / rate_hz)  # executor, timer, tick statistics, diagnostics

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
            self._safety = safety.check_safety_values(self._safety_values(), n, self._dt)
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
        # Safety (aitsm_control.control.safety, docs/safety.md): the joint_states watchdog,
        # the stamp order, and what the limits did.
        timeout = self._safety.state_timeout
        self._watchdog = safety.Watchdog(timeout, recovery_time=timeout)
        self._watch_sim = None         # which clock the watchdog runs on (see _watch_now)
        self._stamps = safety.StampOrder()
        self._staged_safety = None     # SafetyValues validated by the parameter callback
        self._backwards = 0            # of _dropped: stamps not later than the last one
        self._rate_limited = 0         # ticks on which the rate limit changed the effort
        self._position_limited = 0     # ticks on which a position limit zeroed an effort
        self._rate_prev = np.zeros(n)  # the effort applied at the previous tick
        self._zeros = np.zeros(n)
        self._limits_of = None         # the SafetyValues _max_step was derived from
        # Compile the limits kernel now, not on the first tick.
        safety.limit_command(self._zeros, self._zeros, np.full(n, np.inf), self._zeros,
                             self._zeros, np.full(n, -np.inf), np.full(n, np.inf),
                             np.ones(n), np.empty(n), np.empty(n))
        self._ticks = 0                # state messages published
        self._warn_fault = _Throttle(WARN_PERIOD_S)
        self._warn_recover = _Throttle(WARN_PERIOD_S)
        self._warn_limit = _Throttle(WARN_PERIOD_S)
        self._recovered = False
        if getattr(self, '_trigger', 'timer') == 'state':  # no tick timer to watch on
            self._watch_timer = self.create_timer(
                self._dt, self._on_watch_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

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
        self._state_arr, self._state_buf = _bind_array(self._state_msg, 'data',
                                                       self._state_buf.shape)
        self._cmd_field = 'effort' if command_format == 'joint_state' else 'data'
        self._cmd_arr, self._cmd_view = _bind_array(self._cmd_msg, self._cmd_field, (n,))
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
        if self._trigger == 'state':
            self._timer.cancel()  # the law steps in _on_joint_state instead
        elif self.loop_tick() is not None:
            self._timer.cancel()  # main() calls _on_timer at deadlines (timer: loop)
        cmd_topic = (self.resolve_topic_name('joint_commands') if command_format == 'joint_state'
                     else self.resolve_topic_name('~/commands'))
        log.info(f'{kind} law on joints {list(self._joint_names)} at {rate_hz:g} Hz; waiting '
                 f'for {self.resolve_topic_name("joint_states")}, commands on {cmd_topic}')

    def _current_values(self):
        names = self._gain_names + REFERENCE_PARAMS
        return parameter_mapping(self.get_parameters(names))

    def _safety_values(self, changes=()):
        values = parameter_mapping(self.get_parameters(safety.SAFETY_PARAM_NAMES))
        values.update(parameter_mapping(changes))
        return values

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
        stamp = msg.header.stamp
        if not self._stamps.accept(stamp.sec * 1_000_000_000 + stamp.nanosec):
            self._dropped += 1
            self._backwards += 1
            if self._warn_drop.ready():
                self.get_logger().warning(
                    f'dropped a JointState ({self._dropped} so far, {self._backwards} of them '
                    f'for their stamp): stamp {stamp.sec}.{stamp.nanosec:09d} is not later '
                    'than the last accepted one')
            return
        self._watchdog.feed(self._watch_now())
        self._sample = (q, msg.header.stamp, msg)
        self._samples_received += 1
        if self._trigger == 'state':
            self._on_timer()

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
        mine, checked = [p for p in parameters if p.name in safety.SAFETY_PARAM_NAMES], None
        if mine:
            try:
                checked = safety.check_safety_values(self._safety_values(mine), self._n,
                                                     self._dt)
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        ours = [p for p in parameters if p.name in self._tunable]
        if not ours:
            self._stage_safety(checked, mine)
            return SetParametersResult(successful=True)
        values = self._current_values()
        values.update(parameter_mapping(ours))
        try:
            gains = make_gains(self._kind, values, self._dt)
            sinusoid = make_reference(values, self._n)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._staged = (gains, sinusoid)
        self._stage_safety(checked, mine)
        self.get_logger().info(
            'set ' + ', '.join(f'{p.name}={python_value(p.value)!r}' for p in ours)
            + '; in force from the next tick')
        return SetParametersResult(successful=True)

    def _stage_safety(self, checked, changes):
        if checked is not None:
            self._staged_safety = checked
            self.get_logger().info(
                'set ' + ', '.join(f'{p.name}={python_value(p.value)!r}' for p in changes)
                + '; in force from the next tick')

    # ------------------------------------------------------------------ the tick
    def _apply_pending(self):
        staged, self._staged = self._staged, None
        if staged is not None:
            gains, sinusoid = staged
            self._law.set_gains(gains)
            self._sinusoid = sinusoid
        checked, self._staged_safety = self._staged_safety, None
        if checked is not None:
            self._safety = checked
            self._watchdog.timeout = self._watchdog.recovery_time = checked.state_timeout

    def _measurement_for_tick(self):
        """The JointState this tick uses: the latest valid one.

        ``self._samples_received`` not advancing since the last tick means no new
        measurement: the tick steps with the last one and counts it in
        ``self._stale_ticks``, until the watchdog (:meth:`_watch`) trips.
        """
        if self._samples_received == self._samples_used and self._running:
            self._stale_ticks += 1
        self._samples_used = self._samples_received
        return self._sample

    def _start(self, q, msg, keep_reference=False):
        """Reset the law at q and restart reference time at 0.

        Also the recovery from a joint_states timeout, with ``keep_reference``: a set-point
        from ``~/reference`` then stays in force.

        The TDE torque history starts at the torque being applied, so that the law takes
        over without a bump (a holding torque against gravity is not dropped to 0): the
        JointState's ``effort``, or if it has none, the last command (0 before the first).
        """
        tau0 = self._selector.effort(msg.name, msg.effort)
        if tau0 is None:
            tau0 = self._last_tau
        self._law.reset(q, tau0)
        self._rate_prev = np.clip(tau0, -self._law.gains.effort_limit,
                                  self._law.gains.effort_limit)
        self._t0 = self._reference_now(msg.header.stamp)
        if not keep_reference:
            self._override = None
        self._running = True

    def _reference_time(self, stamp):
        """Reference time t [s] of the tick that uses the JointState stamped ``stamp``.

        ``trigger: timer``: the node clock since the start. ``trigger: state``: the stamp's
        offset from the first JointState in whole control periods, ``k * dt`` (the law's own
        discrete time; the offline loop's ``t = k * dt``, to the bit), so that jitter in the
        stamps does not reach qd and a lockstep run samples exactly the offline reference.
        """
        elapsed = self._reference_now(stamp) - self._t0
        if self._trigger == 'state':
            dt_ns = round(self._dt * 1e9)
            return ((elapsed + dt_ns // 2) // dt_ns) * self._dt
        return elapsed * 1e-9

    def _reference_now(self, stamp):
        """The time the reference is sampled at [ns] (``t`` = this minus its value at start).

        Integer nanoseconds, not rclpy ``Time`` objects: their arithmetic cost about 9 us
        of a 64 us tick.

        ``trigger: timer``: the node clock (simulation time with ``use_sim_time``).
        ``trigger: state``: the stamp of the JointState being used, which in lockstep is the
        simulation time of the step. The node clock would do in principle, but ``/clock``
        and ``joint_states`` are separate topics whose arrival order is not guaranteed: the
        clock may still read the previous step, which would make qd(t) differ run to run.
        """
        if self._trigger == 'state':
            return stamp.sec * 1_000_000_000 + stamp.nanosec
        return self.get_clock().now().nanoseconds

    def _on_timer(self):
        now = time.perf_counter()
        period = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self._note_period(period)
        self._apply_pending()
        sample = self._measurement_for_tick()
        if sample is None:
            return  # nothing is published before the first valid JointState
        q, stamp, msg = sample
        if self._watch(period) == 'faulted':
            return  # zero effort and the fault state are published
        recovered, self._recovered = self._recovered, False
        if not self._running or self._reset_requested or recovered:
            self._reset_requested = False
            self._start(q, msg, keep_reference=recovered)
        elif period - self._dt > LATE_THRESHOLD_S:
            self._late_ticks += 1
        t = self._reference_time(stamp)
        if self._override is not None:
            qd, dqd, ddqd = self._override
        else:
            qd, dqd, ddqd = self._sinusoid.sample(t)
        self._count_missed_samples(stamp)
        c0 = time.perf_counter()
        tau = self._law.step(q, qd, dqd, ddqd)
        compute = time.perf_counter() - c0
        tau, fault, limited = self._apply_limits(tau, q, msg)
        self._publish_command(tau, stamp)
        self._last_tau = tau

        buf = self._state_buf
        diag = self._law.diagnostic_array()
        buf[_I['t']] = t
        buf[_I['stamp']] = stamp.sec + stamp.nanosec * 1e-9
        buf[_I['qd']] = qd
        buf[_I['dqd']] = dqd
        buf[_I['ddqd']] = ddqd
        buf[_I['q']] = q
        buf[_STATE_DIAG_ROWS] = diag[_LAW_DIAG_ROWS]
        buf[_I['tau']] = tau
        buf[_I['period']] = period
        buf[_I['compute']] = compute
        buf[_I['late_ticks']] = self._late_ticks
        self._fill_safety_rows(buf, fault, limited)
        self._state_msg.data = self._state_arr  # buf's memory (_bind_array): no copy
        self._state_pub.publish(self._state_msg)
        self._tick_stats.record_work(compute, time.perf_counter() - now)

    # ------------------------------------------------------------------ safety
    def _watch_now(self):
        """Now on the watchdog's clock [s]: steady time, or ROS time while it is simulated.

        With ``use_sim_time`` the simulation owns time: a paused or slowed simulation is not
        a fault, and the tick timer (on the same clock) stops with it.
        """
        clock = self.get_clock()
        sim = clock.ros_time_is_active
        now = clock.now().nanoseconds * 1e-9 if sim else time.monotonic()
        if sim != self._watch_sim:
            # The clock changed (use_sim_time set or /clock started): start counting anew.
            self._watch_sim = sim
            if self._watchdog.last_rx is not None:
                self._watchdog.last_rx = now
        return now

    def _on_watch_timer(self):
        """``trigger: state`` has no tick timer: this one lets the watchdog trip."""
        if self._running:
            self._watch(0.0)

    def _watch(self, period):
        """The joint_states watchdog, once per tick: 'faulted' (zero effort published) or
        None; a recovery sets ``self._recovered`` for the tick to restart the law."""
        if not self._running:
            return None
        wd = self._watchdog
        event = wd.check(self._watch_now(), late=period - self._dt > LATE_THRESHOLD_S)
        if event == 'tripped':
            self._stamps.forget()  # a restarted driver's clock may start over
            if self._warn_fault.ready():
                self.get_logger().error(
                    wd.trip_text('JointState', 'state_timeout') + ': commanding zero effort '
                    f'every tick until joint_states is back (timeout {wd.trips} since start)')
        elif event == 'recovered':
            self._recovered = True  # the tick restarts the law
            if self._warn_recover.ready():
                self.get_logger().warning(
                    f'joint_states back after {wd.last_fault_duration * 1e3:.0f} ms without: '
                    'law restarted at the measured q (integral, adaptive state and TDE '
                    'history fresh, reference time from 0)')
            return None
        if not wd.faulted:
            return None
        zero, _ = safety.safe_command(np.zeros(self._n), self._law.gains.effort_limit)
        self._publish_command(zero, self.get_clock().now().to_msg())
        self._last_tau = self._rate_prev = zero
        buf = self._state_buf
        buf[_I['t']] = (self._reference_now(self._sample[1]) - self._t0) * 1e-9
        buf[_I['tau_raw']] = zero
        buf[_I['tau']] = zero
        buf[_I['period']] = period
        buf[_I['compute']] = 0.0
        self._fill_safety_rows(buf, safety.FAULT_STATE_TIMEOUT, 0)
        self._state_msg.data = array.array('d', buf.tobytes())
        self._state_pub.publish(self._state_msg)
        return 'faulted'

    def _apply_limits(self, tau, q, msg):
        """After the law: rate limit, position limits, the final check; TDE is told.

        One compiled call (:func:`safety.limit_command`). Returns ``(tau, fault, limited)``:
        the effort to publish (finite, within ``+-effort_limit``), the fault code of the
        tick and per joint 1 (rate limit) + 2 (position limit) where a stage changed it.
        """
        s = self._safety
        if s is not self._limits_of:
            # Derived once per accepted parameter set, not per tick.
            self._limits_of = s
            self._max_step = s.max_step(self._dt)
            self._has_position_limits = bool(np.any(np.isfinite(s.position_lower))
                                             or np.any(np.isfinite(s.position_upper)))
        dq = self._zeros
        if self._has_position_limits:
            velocity = self._selector.effort(msg.name, msg.velocity)  # the same gather
            if velocity is not None:
                dq = velocity
        out = np.empty(self._n)
        limited = np.empty(self._n)
        limit = self._law.gains.effort_limit
        finite = safety.limit_command(tau, self._rate_prev, self._max_step, q, dq,
                                      s.position_lower, s.position_upper, limit, out, limited)
        fault = safety.FAULT_NONE
        if not finite:
            fault = safety.FAULT_NONFINITE
            self._nonfinite += 1
            if self._warn_nonfinite.ready():
                self.get_logger().error(f'non-finite torque {tau.tolist()!r} '
                                        f'({self._nonfinite} so far): commanding zero')
        if limited.any():
            self._rate_limited += bool(np.any(limited % 2.0 == 1.0))
            if np.any(limited >= 2.0):
                self._position_limited += 1
                if self._warn_limit.ready():
                    self.get_logger().warning(
                        f'position limit: q = {q.tolist()!r}, limits '
                        f'{s.position_lower.tolist()!r} .. {s.position_upper.tolist()!r}: '
                        f'effort pushing further set to 0 ({self._position_limited} ticks so '
                        'far)')
        if not np.array_equal(out, tau):
            self._law.record_applied(out)  # TDE must see the torque actually applied
        self._rate_prev = out
        return out, fault, limited

    def _fill_safety_rows(self, buf, fault, limited):
        buf[_I['fault']] = fault
        buf[_I['faults']] = self._watchdog.trips
        buf[_I['dropped']] = self._dropped
        buf[_I['limited']] = limited
        buf[_I['tick']] = self._ticks
        self._ticks += 1

    def _safety_diagnostics(self):
        """Diagnostics provider: the watchdog, dropped messages and the limits.

        Returns
        -------
        diagnostic_msgs.msg.DiagnosticStatus
            ``<node>: safety``; ERROR while joint_states has timed out, WARN after dropped
            messages, limits that acted or a non-finite torque, else OK.
        """
        wd = self._watchdog
        now = self._watch_now()
        age = wd.age(now)
        if wd.faulted:
            level, text = DiagnosticStatus.ERROR, (
                f'joint_states timeout: no valid JointState for {age * 1e3:.0f} ms, '
                'commanding zero effort')
        elif wd.state == 'waiting':
            level, text = DiagnosticStatus.OK, 'waiting for the first valid JointState'
        elif self._dropped or wd.trips or self._nonfinite or self._position_limited:
            level, text = DiagnosticStatus.WARN, 'running; faults seen since start'
        else:
            level, text = DiagnosticStatus.OK, 'running'
        values = {
            'state': wd.state,
            'state_timeout_ms': f'{wd.timeout * 1e3:g}',
            'joint_states_age_ms': 'none' if age is None else f'{age * 1e3:.1f}',
            'timeouts': wd.trips,
            'last_detection_ms': ('none' if wd.detection_age is None
                                  else f'{wd.detection_age * 1e3:.1f}'),
            'last_fault_duration_ms': ('none' if wd.last_fault_duration is None
                                       else f'{wd.last_fault_duration * 1e3:.0f}'),
            'dropped_joint_states': self._dropped,
            'dropped_stamp_not_increasing': self._backwards,
            'stale_ticks': self._stale_ticks,
            'nonfinite_torques': self._nonfinite,
            'rate_limited_ticks': self._rate_limited,
            'position_limited_ticks': self._position_limited,
        }
        return DiagnosticStatus(
            level=level, name=f'{self.get_name()}: safety', message=text,
            hardware_id=self.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])

    def _publish_command(self, tau, stamp):
        msg = self._cmd_msg
        if self._command_format == 'joint_state':
            msg.header.stamp = stamp
        self._cmd_view[:] = tau  # the memory of self._cmd_arr (_bind_array): no copy
        setattr(msg, self._cmd_field, self._cmd_arr)
        self._cmd_pub.publish(msg)
        self._commands_sent += 1

    # ------------------------------------------------------------------ timing, diagnostics
    def _setup_timing(self, dt):
        """The ``executor`` parameter, tick statistics, the gap policy and ``diagnostics``.

        Everything about loop timing (docs/performance.md) is set up here; the tick calls
        :meth:`_note_period`, :meth:`_count_missed_samples` and ``self._tick_stats.record_work``.
        """
        #: Read by main(): which executor spins this node.
        self.executor_kind = self._declare_choice(
            'executor', spinning.DEFAULT_EXECUTOR, spinning.EXECUTORS,
            'Executor main() spins the node with: events = rclpy.experimental.EventsExecutor '
            '(C++ dispatch, the lower jitter and CPU), single = rclpy SingleThreadedExecutor '
            '(docs/performance.md).')
        self.timer_kind = self._declare_choice(
            'timer', DEFAULT_TIMER, TIMERS,
            'What calls the tick with trigger: timer: loop = main() calls it at absolute '
            'time.perf_counter deadlines between the executor callbacks, in the same '
            'thread (steady time only; with use_sim_time the rclpy timer is used); ros = an '
            'rclpy timer on the node clock (docs/performance.md).')
        spin_us = self._declare('loop_spin_us', DEFAULT_LOOP_SPIN_US, ParameterDescriptor(
            description='timer: loop: busy-poll the executor this long before each tick '
            'instead of sleeping [us] (a tick on a CPU just woken from idle runs slower); '
            f'0 = sleep to the deadline; default {DEFAULT_LOOP_SPIN_US:g}',
            read_only=True, additional_constraints='0 <= loop_spin_us < 1e6 / rate_hz'))
        if not 0.0 <= spin_us < dt * 1e6:
            raise ValueError(f"parameter 'loop_spin_us' = {spin_us!r} is out of range: must "
                             f'be in [0, {dt * 1e6:g}) (the period)')
        self._loop_spin = spin_us * 1e-6
        self._tick_stats = timing.TickStats(dt)
        self._period_ns = int(round(dt * 1e9))
        self._prev_stamp_ns = 0        # stamp of the sample the law stepped with last
        self._steps_on_sample = 0      # law steps taken with that sample
        self._samples_missed = 0       # driver samples the law did not step with
        self._late_warned = 0          # late ticks already reported in a warning
        self._worst_period = 0.0       # longest late period since the last warning
        self._warn_late = _Throttle(WARN_PERIOD_S)
        self._warn_diag = _Throttle(WARN_PERIOD_S)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self._diag_timer = self.create_timer(
            DIAGNOSTICS_PERIOD_S, self._publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def loop_tick(self):
        """``(callback, period)`` for :func:`spinning.spin` when ``timer: loop`` applies
        (trigger timer, steady time), else None: the rclpy timer runs the tick."""
        if (self.timer_kind != 'loop' or getattr(self, '_trigger', 'timer') != 'timer'
                or self.get_parameter('use_sim_time').value):
            return None
        return self._on_timer, self._dt, self._loop_spin

    def _declare_choice(self, name, default, choices, description):
        """Declare a read-only string parameter that must be one of ``choices``."""
        value = self._declare(name, default, ParameterDescriptor(
            description=description, read_only=True,
            additional_constraints='one of: ' + ', '.join(choices)))
        if value not in choices:
            raise ValueError(f'parameter {name!r} = {value!r} is out of range: must be one '
                             f'of: {", ".join(choices)}')
        return value

    def _note_period(self, period):
        """Record a tick's period; warn (throttled) while ticks run late. No log otherwise."""
        if period <= 0.0 or not self._running:
            return  # the first tick has no period; nothing is timed before the law runs
        if not self._tick_stats.record_period(period):
            return
        self._worst_period = max(self._worst_period, period)
        if self._warn_late.ready():
            st = self._tick_stats
            self.get_logger().warning(
                f'{st.late_ticks - self._late_warned} tick(s) more than '
                f'{timing.LATE_THRESHOLD_S * 1e3:g} ms late since the last warning, longest '
                f'period {self._worst_period * 1e3:.2f} ms ({st.late_ticks} late, '
                f'{st.missed_ticks} missed of {st.ticks} ticks since start; the law keeps the '
                'nominal period)')
            self._late_warned = st.late_ticks
            self._worst_period = 0.0

    def _count_missed_samples(self, stamp):
        """Count the driver samples the law did not step with, from the stamps.

        The late-tick policy is to hold: the law steps once on the newest sample with the
        nominal period and its history as it is (``docs/performance.md``, "Late and missed
        ticks", says why not ``law.bridge_gap``)."""
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if ns == self._prev_stamp_ns:
            self._steps_on_sample += 1  # no new sample: this step re-uses the last one
            return
        missed = timing.missed_samples(ns, self._prev_stamp_ns, self._period_ns,
                                       self._steps_on_sample)
        self._prev_stamp_ns = ns
        self._steps_on_sample = 1
        self._samples_missed += missed

    def _timing_diagnostics(self):
        """Diagnostics provider: loop timing over the last second.

        Returns
        -------
        diagnostic_msgs.msg.DiagnosticStatus
            ``<node>: loop timing``; WARN when, over the last :data:`timing.DEFAULT_WINDOW`
            ticks, more than 0.1 % were late, the rate was below 99 % of ``rate_hz``, or the
            tick's own p99 exceeded half the period; else OK.
        """
        st = self._tick_stats
        w = st.window_summary()
        nominal_hz = 1.0 / self._dt
        problems = []
        if w['ticks'] == 0:
            text = 'no ticks yet' if not self._running else 'no ticks in the window'
        else:
            if w['late_fraction'] > LATE_WARN_FRACTION:
                problems.append(f'{w["late_ticks"]} late ticks in the last {w["ticks"]}')
            if w['ticks'] >= 100 and w['rate_hz'] < 0.99 * nominal_hz:
                problems.append(f'rate {w["rate_hz"]:.1f} Hz < 99 % of {nominal_hz:g} Hz')
            if w['busy_p99_us'] > 0.5e6 * self._dt:
                problems.append(f'tick p99 {w["busy_p99_us"]:.0f} us > half the period')
            text = '; '.join(problems) if problems else 'on time'
        values = {
            'rate_hz': f'{w["rate_hz"]:.2f}',
            'nominal_rate_hz': f'{nominal_hz:g}',
            'window_ticks': w['ticks'],
            'jitter_p50_us': f'{w["jitter_p50_us"]:.1f}',
            'jitter_p99_us': f'{w["jitter_p99_us"]:.1f}',
            'jitter_max_us': f'{w["jitter_max_us"]:.1f}',
            'late_ticks': w['late_ticks'],
            'late_ticks_total': st.late_ticks,
            'missed_ticks_total': st.missed_ticks,
            'compute_p50_us': f'{w["compute_p50_us"]:.1f}',
            'compute_p99_us': f'{w["compute_p99_us"]:.1f}',
            'tick_p50_us': f'{w["busy_p50_us"]:.1f}',
            'tick_p99_us': f'{w["busy_p99_us"]:.1f}',
            'stale_ticks_total': self._stale_ticks,
            'samples_missed_total': self._samples_missed,
            'ticks_total': st.ticks,
            'executor': self.executor_kind,
        }
        level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        return DiagnosticStatus(
            level=level, name=f'{self.get_name()}: loop timing', message=text,
            hardware_id=self.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])

    def _diagnostic_providers(self):
        """What ``diagnostics`` reports, in order: methods returning a DiagnosticStatus."""
        return (self._timing_diagnostics, self._safety_diagnostics)

    def _publish_diagnostics(self):
        """One DiagnosticArray from every provider (about 1 Hz, steady time)."""
        statuses = []
        for provider in self._diagnostic_providers():
            try:
                statuses.append(provider())
            except Exception as exc:  # noqa: BLE001 - one broken provider must not stop us
                if self._warn_diag.ready():
                    self.get_logger().error(f'diagnostics provider {provider.__name__} '
                                            f'failed: {exc!r}')
                statuses.append(DiagnosticStatus(
                    level=DiagnosticStatus.ERROR, name=f'{self.get_name()}: diagnostics',
                    message=f'{provider.__name__} failed: {exc!r}',
                    hardware_id=self.get_fully_qualified_name()))
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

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
        self._wait_for_state_delivery()
        return True

    def _wait_for_state_delivery(self):
        """Let a recorder that fell behind fetch the last ``~/state`` messages.

        A reliable reader that missed a sample gets it resent after the publisher's next
        heartbeat (every 3 s with Fast DDS); once this node is gone, it never does. Waits only
        for reliable subscribers, at most :data:`STATE_ACK_TIMEOUT_S`.
        """
        if not self._state_pub.wait_for_all_acked(Duration(seconds=STATE_ACK_TIMEOUT_S)):
            self.get_logger().warning(
                f'a reliable subscriber of {self._state_pub.topic_name} did not acknowledge '
                f'the last messages within {STATE_ACK_TIMEOUT_S:g} s (a recording may lack '
                'its end)')


def main(args=None):
    """Entry point of ``ros2 run aitsm_control controller``.

    Returns
    -------
    int
        0 after a normal stop (Ctrl-C / SIGTERM), 1 if a parameter is invalid, 2 if the
        command line or the params file cannot be read.
    """
    # rclpy's own signal handler would shut the context down on Ctrl-C, before the zero
    # command could be sent: SIGINT and SIGTERM end the spin loop instead (also when the
    # parent left SIGINT ignored, as a non-interactive shell does for '&' jobs); a second
    # one raises KeyboardInterrupt.
    spinning.set_timer_slack_from_env()  # before rclpy.init: the middleware threads inherit it
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rclpy raises RCLError for a missing or unparsable params file
        print(f'[{NODE_NAME}] cannot start: {exc}', file=sys.stderr)
        return 2
    stop = spinning.StopRequest()
    node = None
    try:
        node = ControllerNode(cli_args=sys.argv if args is None else args)
        spinning.spin(node, node.executor_kind, stop, node.loop_tick())  # 'executor', 'timer'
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
