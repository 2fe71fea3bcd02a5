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
- subscribes ``~/joint_trajectory`` (trajectory_msgs/JointTrajectory): followed as
  ros2_controllers' joint_trajectory_controller does, from its ``header.stamp`` (0 = now),
  sampled to second order each tick; a bad one is refused whole with its reason
  (:mod:`aitsm_control.nodes.controller_trajectory`, docs/controller.md "Trajectories");
- subscribes ``~/reference`` (trajectory_msgs/JointTrajectory): the first point is a fixed
  set-point until ``~/reset``;
- serves ``~/reset`` (std_srvs/Trigger).

Nothing is published before the first valid JointState; the law is reset at that q (and
the effort it reports, for a bumpless start) and the reference time starts at 0 then. Until
a trajectory comes the arm holds that position (``reference: hold``, the default) or follows
the paper's sinusoid (``reference: sinusoid``, what the trials use).
Gains are live-tunable with ``ros2 param set``; a change is validated by the core as a
whole and swapped in at the start of the next tick.
"""

import array
import copy
import gc
import logging
import sys
import time

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from aitsm_control.control import realtime, safety, state_layout
from aitsm_control.control.control_loop import WARN_PERIOD_S, ControlLoop
from aitsm_control.control.joint_state_check import JointStateRejected, trajectory_point
from aitsm_control.control.plausibility import PlausibilityChecker
from aitsm_control.control.reference_sources import HoldSource, SetPoint, SinusoidSource
from aitsm_control.control.throttle import Throttle
from aitsm_control.nodes.controller_diagnostics import ControllerDiagnostics
from aitsm_control.nodes.controller_parameters import ControllerParameters
from aitsm_control.nodes.controller_trajectory import TrajectoryInput
from aitsm_control.ros import spinning
from aitsm_control.ros.qos import overriding_options, publisher_qos, reference_qos, state_qos

NODE_NAME = 'controller'
#: Period of the check of the publishers on joint_states [s] (steady clock).
PUBLISHER_CHECK_PERIOD_S = 0.1
#: Publisher checks in a row without a conflicting sample that end a publisher fault.
CONFLICT_CLEAR_CHECKS = 5
#: How long shutdown waits for the last state messages to be acknowledged [s]: longer than
#: one heartbeat period of the middleware (Fast DDS: 3 s).
STATE_ACK_TIMEOUT_S = 3.5
#: How long shutdown waits for the zero command to be acknowledged [s].
ZERO_ACK_TIMEOUT_S = 0.5
#: Ticks the start-up rehearses on a spare loop before the first real one (see _warm_up).
WARM_UP_TICKS = 300

__all__ = ['ControllerNode', 'main']


def _bind_array(msg, field, shape):
    """Give ``msg.<field>`` (a float64 sequence) an array of ``shape`` and a numpy view of it.

    Writing into the view writes the message's own data: the loop fills it in place and the
    node publishes, with no copy and no allocation. Returns ``(array.array, ndarray view)``.
    """
    arr = array.array('d', bytes(8 * int(np.prod(shape))))
    setattr(msg, field, arr)
    return arr, np.frombuffer(arr, dtype=np.float64).reshape(shape)


class ControllerNode(Node):
    """The control loop on a 1 kHz timer, fed by ``joint_states``: wiring only.

    The parts: :class:`~aitsm_control.nodes.controller_parameters.ControllerParameters`
    (``params``: declare, validate, hand changes to the loop),
    :class:`~aitsm_control.control.control_loop.ControlLoop` (``loop``: law, reference,
    limits, watchdog, stamp order; ROS-free) and
    :class:`~aitsm_control.nodes.controller_diagnostics.ControllerDiagnostics`
    (``diagnostics``). This class moves messages and clocks between them and ROS.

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
        try:
            self._setup('--params-file' in (cli_args or ()))
        except BaseException:
            self.destroy_node()
            raise

    def _setup(self, params_file_given):
        self.params = params = ControllerParameters(self, params_file_given)
        #: Read by main(): which executor spins this node.
        self.executor_kind = params.executor_kind
        self.timer_kind = params.timer_kind
        self._stamp_time = params.trigger == 'state'
        names = params.joint_names
        n = len(names)

        qos_opts = overriding_options
        self._command_format = params.command_format
        if params.command_format == 'joint_state':
            self._cmd_pub = self.create_publisher(JointState, 'joint_commands', publisher_qos(),
                                                  qos_overriding_options=qos_opts())
            self._cmd_msg = JointState()
            self._cmd_msg.name = list(names)
            self._cmd_field = 'effort'
        else:
            self._cmd_pub = self.create_publisher(Float64MultiArray, '~/commands',
                                                  publisher_qos(),
                                                  qos_overriding_options=qos_opts())
            self._cmd_msg = Float64MultiArray()
            self._cmd_field = 'data'
        self._cmd_arr, cmd_view = _bind_array(self._cmd_msg, self._cmd_field, (n,))
        self._state_pub = self.create_publisher(Float64MultiArray, '~/state', publisher_qos(),
                                                qos_overriding_options=qos_opts())
        self._state_msg = Float64MultiArray()
        self._state_arr, state_view = _bind_array(self._state_msg, 'data',
                                                  (len(state_layout.FIELDS), n))
        self._state_msg.layout.dim = [
            MultiArrayDimension(label=label, size=size, stride=stride)
            for label, size, stride in state_layout.layout_dims(names)]

        # The loop writes the command and the state row straight into the messages' memory.
        builtin = (HoldSource(n) if params.reference_kind == 'hold'
                   else SinusoidSource(params.sinusoid))
        inputs = params.input_values
        self._allow_multiple = inputs['allow_multiple_publishers']
        self.joint_states_publishers = 0   # publishers on joint_states at the last check
        self._conflicting_publishers = False
        self._dropped_at_check = 0   # drops by the other checks, at the last publisher check
        self._own_drops = 0          # drops by _check_publishers itself
        self._quiet_checks = 0       # publisher checks in a row with no other drop

        def make_loop(law, reference, **wiring):
            return ControlLoop(
                law, reference, params.safety_values, stamp_time=self._stamp_time,
                plausibility=PlausibilityChecker(params.plausibility_limits, names),
                reference_plausibility=PlausibilityChecker(params.plausibility_limits, names,
                                                           jumps=False),
                stamp_tolerance=inputs['stamp_tolerance'], tde_torque=inputs['tde_torque'],
                **wiring)

        self.loop = make_loop(params.law, builtin, logger=self.get_logger(),
                              state_out=state_view, command_out=cmd_view,
                              sample_checks=(self._check_publishers,),
                              on_drop=self._on_sample_dropped)
        self.trajectory = TrajectoryInput(self.loop, self.get_logger(), params.velocity_limit)
        self._error_row = state_view[state_layout.FIELD_INDEX['e']]
        params.attach(self.loop, self.trajectory)
        self._watchdog_on_sim_time = None   # which clock the watchdog runs on: _watch_now
        self._sample_stamp = None           # header.stamp of the newest accepted JointState
        self._last_tick = None              # time.perf_counter() at the last tick's start
        self._commands_sent = 0
        self._warn_reference = Throttle(WARN_PERIOD_S)
        self.diagnostics = ControllerDiagnostics(
            self, self.loop, self._watch_now, self.executor_kind,
            extra=(self._trajectory_status,),
            safety_values=lambda: {'joint_states_publishers': self.joint_states_publishers,
                                   'conflicting_publishers': self._conflicting_publishers})

        # Raw: a message with far more names than joints is dropped before it is
        # deserialized (1 us instead of about 1 ms for 10 000 names).
        self.create_subscription(JointState, 'joint_states', self._on_joint_state_raw,
                                 state_qos(), qos_overriding_options=qos_opts(), raw=True)
        self._joint_states_topic = self.resolve_topic_name('joint_states')
        self.create_timer(PUBLISHER_CHECK_PERIOD_S, self._on_publisher_check,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(JointTrajectory, '~/reference', self._on_reference,
                                 reference_qos(), qos_overriding_options=qos_opts())
        self.create_subscription(JointTrajectory, '~/joint_trajectory',
                                 self.trajectory.on_message, reference_qos(),
                                 qos_overriding_options=qos_opts())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._timer = self.create_timer(self.loop.dt, self._on_timer)
        if self._stamp_time:
            self._timer.cancel()  # the law steps in _on_joint_state instead,
            # and this timer lets the watchdog trip when no JointState comes.
            self._watch_timer = self.create_timer(
                self.loop.dt, self._on_watch_timer,
                clock=Clock(clock_type=ClockType.STEADY_TIME))
        elif self.loop_tick() is not None:
            self._timer.cancel()  # main() calls _on_timer at deadlines (timer: loop)
        cmd_topic = self.resolve_topic_name('joint_commands' if params.command_format
                                            == 'joint_state' else '~/commands')
        #: What the start-up warm-up measured (``_warm_up``), also on diagnostics.
        self.warm_up = self._warm_up(make_loop(copy.deepcopy(params.law), HoldSource(n),
                                               logger=logging.getLogger('warm-up')))
        self.get_logger().info(
            f'{params.kind} law on joints {list(names)} at {params.rate_hz:g} Hz; waiting '
            f'for {self.resolve_topic_name("joint_states")}, commands on {cmd_topic}')

    def _warm_up(self, spare):
        """Run the tick's whole code path before the first real sample is taken.

        The first ticks of a cold process are slow (measured: the first tick 2-14 ms, the
        first publish of a message type about 1 ms, a full garbage collection of the
        start-up's objects 5-20 ms): late enough, right after the first command, for the
        state watchdog to trip. So the node rehearses :data:`WARM_UP_TICKS` ticks on a
        spare loop (a copy of the law, the same checks) with a JointState that goes
        through serialization as a real one does, publishes one message of each type on a
        hidden topic, and collects and freezes the garbage collector's start-up objects
        (``gc.freeze``: later collections do not walk them). Subscriptions are served only
        once the node spins, after this.

        Returns
        -------
        dict
            ``first_tick_us``, ``median_tick_us``, ``publish_us``, ``gc_ms``, ``total_ms``.
        """
        t_start = time.perf_counter()
        names = list(self.loop.joint_names)
        n = len(names)
        msg = JointState(name=names, position=[0.0] * n, velocity=[0.0] * n,
                         effort=[0.0] * n)
        dt_ns = round(self.loop.dt * 1e9)
        ticks = []
        for k in range(WARM_UP_TICKS):
            c0 = time.perf_counter()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod((k + 1) * dt_ns,
                                                                    1_000_000_000)
            data = serialize_message(msg)
            if spare.selector.check_serialized(data) is None:
                m = deserialize_message(data, JointState)
                stamp = m.header.stamp
                spare.receive(m.name, m.position, m.velocity, m.effort,
                              stamp.sec * 1_000_000_000 + stamp.nanosec, k * self.loop.dt,
                              clock_ns=(k + 1) * dt_ns)
            spare.tick((k + 1) * dt_ns, k * self.loop.dt, self.loop.dt if k else 0.0)
            spare.timing.record_work(spare.last_compute, time.perf_counter() - c0)
            ticks.append(time.perf_counter() - c0)
        # One publish of each message type, on hidden topics nobody subscribes to.
        c0 = time.perf_counter()
        for msg_type, message in ((type(self._cmd_msg), self._cmd_msg),
                                  (Float64MultiArray, self._state_msg)):
            pub = self.create_publisher(msg_type, f'~/_warm_up/{msg_type.__name__.lower()}',
                                        1)
            pub.publish(message)
            self.destroy_publisher(pub)
        publish_us = (time.perf_counter() - c0) * 1e6
        c0 = time.perf_counter()
        gc.collect()
        gc.freeze()
        gc_ms = (time.perf_counter() - c0) * 1e3
        result = {'first_tick_us': ticks[0] * 1e6,
                  'median_tick_us': float(np.median(ticks)) * 1e6,
                  'publish_us': publish_us, 'gc_ms': gc_ms,
                  'total_ms': (time.perf_counter() - t_start) * 1e3}
        self.get_logger().info(
            'warm-up: {} ticks rehearsed (first {first_tick_us:.0f} us, median '
            '{median_tick_us:.0f} us), first publish {publish_us:.0f} us, gc {gc_ms:.1f} ms, '
            '{total_ms:.0f} ms in all'.format(WARM_UP_TICKS, **result))
        return result

    def loop_tick(self):
        """``(callback, period, spin)`` for :func:`spinning.spin` when ``timer: loop``
        applies (trigger timer, steady time), else None: the rclpy timer runs the tick."""
        if (self.timer_kind != 'loop' or self._stamp_time
                or self.get_parameter('use_sim_time').value):
            return None
        return self._on_timer, self.loop.dt, self.params.loop_spin

    # ------------------------------------------------------------------ clocks
    def _watch_now(self):
        """Now on the watchdog's clock [s]: steady time, or ROS time while it is simulated.

        With ``use_sim_time`` the simulation owns time: a paused or slowed simulation is not
        a fault, and the tick timer (on the same clock) stops with it.
        """
        clock = self.get_clock()
        sim = clock.ros_time_is_active
        now = clock.now().nanoseconds * 1e-9 if sim else time.monotonic()
        if sim != self._watchdog_on_sim_time:
            # The clock changed (use_sim_time set or /clock started): start counting anew.
            self._watchdog_on_sim_time = sim
            self.loop.watchdog_clock_changed(now)
        return now

    def _loop_now_ns(self):
        """The loop's clock [ns]: the node clock (simulation time with ``use_sim_time``).

        Integer nanoseconds, not rclpy ``Time`` objects: their arithmetic cost about 9 us
        of a 64 us tick. With ``trigger: state`` the loop takes the stamp of the JointState
        instead (in lockstep the simulation time of the step): ``/clock`` and
        ``joint_states`` are separate topics whose arrival order is not guaranteed, so the
        clock may still read the previous step, which would make qd(t) differ run to run.
        """
        return 0 if self._stamp_time else self.get_clock().now().nanoseconds

    def _trajectory_status(self):
        """Diagnostics provider: the trajectory interface (``<node>: trajectory``)."""
        return self.trajectory.status(self._trajectory_now_ns(), self.get_name(),
                                      self.get_fully_qualified_name())

    def _trajectory_now_ns(self):
        """The loop's clock between ticks: the node clock, or the newest sample's stamp."""
        if not self._stamp_time:
            return self.get_clock().now().nanoseconds
        stamp = self._sample_stamp
        return 0 if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec

    # ------------------------------------------------------------------ callbacks
    def _on_joint_state_raw(self, data):
        reason = self.loop.selector.check_serialized(data)
        if reason is not None:
            self.loop.reject(reason)
            return
        self._on_joint_state(deserialize_message(data, JointState))

    def _on_joint_state(self, msg):
        stamp = msg.header.stamp
        if not self.loop.receive(msg.name, msg.position, msg.velocity, msg.effort,
                                 stamp.sec * 1_000_000_000 + stamp.nanosec, self._watch_now(),
                                 clock_ns=self.get_clock().now().nanoseconds):
            return
        self._sample_stamp = stamp
        if self._stamp_time:
            self._on_timer()

    def _check_publishers(self, q, stamp_ns):
        """Sample check: None, or why every sample is dropped (conflicting publishers)."""
        if self._conflicting_publishers:
            self._own_drops += 1
            return (f'{self.joint_states_publishers} publishers on {self._joint_states_topic} '
                    'with conflicting samples (allow_multiple_publishers is false): dropping '
                    'every JointState until one publisher is left')
        return None

    def _enter_conflict(self, count):
        """Publishers on joint_states conflict: drop every JointState from now on and
        command zero at once (the loop's input is suspended until a sample is accepted)."""
        self._conflicting_publishers = True
        self.loop.suspend(f'{count} publishers on {self._joint_states_topic} with conflicting '
                          'samples')

    def _on_sample_dropped(self, reason):
        """A JointState was dropped: with more than one publisher on joint_states their
        samples conflict from this sample on, not from the next periodic check (by then a
        5 kHz second publisher has sent hundreds)."""
        if self._allow_multiple or self._conflicting_publishers:
            return
        count = self.count_publishers(self._joint_states_topic)
        if count <= 1:
            return
        self.joint_states_publishers = count
        self._quiet_checks = 0
        self._enter_conflict(count)
        self.get_logger().error(
            f'{count} publishers on {self._joint_states_topic} with conflicting samples (a '
            f'JointState dropped: {reason}): every JointState dropped until one publisher is '
            'left (allow_multiple_publishers is false)')

    def _on_publisher_check(self):
        """Count the publishers on joint_states; conflicting ones are a fault.

        More than one publisher is a fault only once their samples conflict (dropped for
        their stamps, their content or as implausible since the last check): a driver killed
        and restarted leaves its old endpoint in the graph until the middleware's lease
        ends, and that alone must not keep the new one out. The fault ends when one
        publisher is left, or after :data:`CONFLICT_CLEAR_CHECKS` checks in a row without
        a conflicting sample.
        """
        count = self.count_publishers(self._joint_states_topic)
        dropped = self.loop.dropped - self._own_drops
        conflict = dropped > self._dropped_at_check
        self._dropped_at_check = dropped
        self._quiet_checks = 0 if conflict else self._quiet_checks + 1
        if count > 1 and count != self.joint_states_publishers:
            self.get_logger().warning(f'{count} publishers on {self._joint_states_topic}'
                                      + ('' if not self._allow_multiple
                                         else ' (allowed: allow_multiple_publishers)'))
        self.joint_states_publishers = count
        if count <= 1 or self._quiet_checks >= CONFLICT_CLEAR_CHECKS:
            self._conflicting_publishers = False
        elif conflict and not self._allow_multiple and not self._conflicting_publishers:
            self._enter_conflict(count)

    def _on_reference(self, msg):
        try:
            if not msg.points:
                raise JointStateRejected('no points')
            p = msg.points[0]
            ref = trajectory_point(self.loop.joint_names, msg.joint_names, p.positions,
                                   p.velocities, p.accelerations)
        except JointStateRejected as exc:
            if self._warn_reference.ready():
                self.get_logger().warning(f'rejected a reference JointTrajectory: {exc}')
            return
        if self.loop.reference_override is None:
            self.get_logger().info('reference from ~/reference in force until ~/reset')
        self.loop.set_reference(SetPoint(*ref))

    def _on_reset(self, request, response):
        del request
        if not self.loop.request_reset():
            response.success = False
            response.message = 'not running yet: no valid joint_states received'
            return response
        response.success = True
        response.message = ('reset at the next tick: integral, adaptive state and TDE '
                            'history cleared, reference time restarts at 0, built-in '
                            'reference back in force')
        return response

    def _on_timer(self):
        start = time.perf_counter()
        period = 0.0 if self._last_tick is None else start - self._last_tick
        self._last_tick = start
        now_ns = self._loop_now_ns()
        out = self.loop.tick(now_ns, self._watch_now(), period)
        if out is None:
            return  # nothing is published before the first valid JointState
        if out[2] == safety.FAULT_STATE_TIMEOUT:
            self._publish(self.get_clock().now().to_msg())
            return
        self._publish(self._sample_stamp)  # the stamp of the JointState it was computed from
        self.trajectory.after_tick(now_ns if not self._stamp_time
                                   else self._trajectory_now_ns(), self._error_row)
        self.loop.timing.record_work(self.loop.last_compute, time.perf_counter() - start)

    def _on_watch_timer(self):
        """``trigger: state`` has no tick timer: this one lets the watchdog trip."""
        if self.loop.watch(self._loop_now_ns(), self._watch_now()) is not None:
            self._publish(self.get_clock().now().to_msg())

    # ------------------------------------------------------------------ publishing
    def _publish_command(self, stamp):
        """Publish the loop's command (already in the message's memory)."""
        msg = self._cmd_msg
        if self._command_format == 'joint_state':
            msg.header.stamp = stamp
        setattr(msg, self._cmd_field, self._cmd_arr)
        self._cmd_pub.publish(msg)
        self._commands_sent += 1

    def _publish(self, stamp):
        """The command of a tick, then its state row."""
        self._publish_command(stamp)
        self._state_msg.data = self._state_arr
        self._state_pub.publish(self._state_msg)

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
        self.loop.command.fill(0.0)
        self._publish_command(self.get_clock().now().to_msg())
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
        # thread_priority, lock_memory, cpu_affinity: on this thread, which spins and ticks
        node.diagnostics.realtime = realtime.apply(node.params.realtime, node.get_logger())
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
