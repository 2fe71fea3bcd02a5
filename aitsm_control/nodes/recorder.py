"""Record trial topics into a rosbag2 bag, as ``ros2 bag record`` would.

Usage::

    recorder [OUTPUT] [--ros-args -p output:=DIR -p topics:=[...] -p controller_node:=NAME]

Subscribes to the trial topics (parameter ``topics``, names resolved in the node's namespace)
as serialized messages, and writes each one with its receive time (the node clock, so
``use_sim_time`` gives simulation time) into a new rosbag2 bag: metadata version 9, MCAP
storage, CDR serialization, message definitions, type hashes and the publishers' offered QoS
profiles in the topic metadata. Topics whose first publisher appears later are picked up by
periodic discovery. The controller node's parameter values are written once, when it answers,
as a ``rcl_interfaces/msg/ParameterEvent`` on ``~/initial_parameters``; later changes are in
the recorded ``/parameter_events``; the nodes of ``parameter_nodes`` (e.g. ``[simulator]``)
are snapshotted after it, the same way. ``aitsm_control.recording.bag_io`` reads all of it back.

SIGINT (Ctrl-C) and SIGTERM stop the recording cleanly: messages already delivered are
written, the bag is closed with its ``metadata.yaml``, and a summary of messages received and
written per topic is logged. Exit status: 0 when every received message was written and the
middleware reported no loss, 1 on any loss or write error, 2 on a usage error (for example an
output directory that already exists; nothing in it is touched).

This module is the node: topics, subscriptions, the stop and the summary. Its parts:
:mod:`aitsm_control.recording.bag_writer` writes the bag on its own thread,
:mod:`aitsm_control.recording.message_types` finds definitions and type hashes,
:mod:`.recorder_snapshots` takes the parameter snapshots and :mod:`.recorder_parameters` is
the schema of its parameters. A key of a params file that is not a parameter is warned about
and ignored.
"""

import argparse
import math
import sys
import time
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from aitsm_control.control.throttle import Throttle
from aitsm_control.nodes.recorder_parameters import (
    DRAIN_IDLE_S,
    RECORDER_PARAMS,
    TRIAL_TOPICS,
    check_parameters,
)
from aitsm_control.nodes.recorder_snapshots import ParameterSnapshots
from aitsm_control.recording.bag_io import INITIAL_PARAMETERS_TOPIC_NAME, PARAMETER_EVENT_TYPE
from aitsm_control.recording.bag_writer import (
    BagCreateError,
    BagWriterThread,
    default_output_name,
    serialize_parameter_snapshot,
)
from aitsm_control.recording.message_types import (
    UnrecordableTopic,
    import_message_type,
    message_definition,
    register_from_share,
)
from aitsm_control.ros.parameters import declare_parameters, warn_unknown
from aitsm_control.ros.spinning import SPIN_TIMEOUT_S, StopRequest, make_executor

__all__ = ['TRIAL_TOPICS', 'Recorder', 'RecorderSetupError', 'UnrecordableTopic', 'main',
           'offered_qos', 'register_from_share', 'serialize_parameter_snapshot',
           'subscription_qos']

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

DISCOVERY_PERIOD_S = 0.25
#: Longest stretch of taking messages in one batch (``take_period_s``) [s].
TAKE_MAX_S = 0.5
#: Minimum interval between two lost-message reports [s].
LOSS_WARN_THROTTLE_S = 1.0

# ROS 2 has a single "infinite" duration (the maximum int64 nanoseconds); rosbag2 writes it in
# metadata as sec 9223372036, nsec 854775807, which is what splitting the count gives.
_NS_PER_S = 1_000_000_000


class RecorderSetupError(Exception):
    """The recording cannot start; the message says why, the exit code says how bad."""

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code


def _qos_time(duration):
    nanoseconds = duration.nanoseconds
    return QosTime(nanoseconds // _NS_PER_S, nanoseconds % _NS_PER_S)


def offered_qos(profile):
    """Convert a publisher's rclpy QoS profile to the form stored in rosbag2 metadata.

    Parameters
    ----------
    profile : rclpy.qos.QoSProfile
        As reported by ``Node.get_publishers_info_by_topic``.

    Returns
    -------
    rosbags.interfaces.Qos
        The same profile (the middleware reports history as unknown and depth 0, as in
        bags written by ``ros2 bag record``).
    """
    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered_profiles):
    """Return the QoS to subscribe with, compatible with every publisher offered.

    As ``ros2 bag record`` does: RELIABLE only when all publishers are reliable (a reliable
    subscription gets nothing from a best-effort publisher), TRANSIENT_LOCAL only when all
    publishers are transient local. History is KEEP_ALL: a KEEP_LAST reader that falls
    behind overwrites messages it has already acknowledged, silently (measured in
    docs/recording.md); a KEEP_ALL reader holds back acknowledgements instead,
    so reliable publishers keep and resend, and a message can only be lost from a
    publisher's own history, which the middleware reports as lost and the recorder counts.

    Parameters
    ----------
    offered_profiles : list of rclpy.qos.QoSProfile
        Profiles of the topic's publishers.

    Returns
    -------
    rclpy.qos.QoSProfile
    """
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered_profiles)
    transient = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered_profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


class _RecordedTopic:
    """Book-keeping of one recorded topic."""

    def __init__(self, name, msgtype, index):
        self.name = name
        self.msgtype = msgtype
        self.index = index
        self.received = 0
        self.lost_in_middleware = 0
        self.subscription = None


class Recorder(Node):
    """Record the trial topics and the controller's parameters into a rosbag2 bag.

    Parameters
    ----------
    output : str, optional
        Bag directory given on the command line. The ``output`` parameter gives it too; when
        both are given they must agree. Default: ``rosbag2_<date>-<time>``, as ``ros2 bag``.

    Raises
    ------
    RecorderSetupError
        If a parameter is invalid or the bag cannot be created.
    """

    def __init__(self, output=None):
        super().__init__('recorder')
        try:
            values = check_parameters(declare_parameters(self, RECORDER_PARAMS))
        except ValueError as exc:
            hint = ' (a list: -p "topics:=[joint_states, /clock]")' if 'topics' in str(exc) else ''
            raise RecorderSetupError(f'{exc}{hint}', EXIT_USAGE) from None

        parameter_output = values['output']
        if output and parameter_output and Path(output) != Path(parameter_output):
            raise RecorderSetupError(
                f'two outputs given: {output!r} on the command line and {parameter_output!r} '
                'as parameter output; give one',
                EXIT_USAGE,
            )
        self.output = Path(output or parameter_output or default_output_name())

        wanted = values['topics']
        try:
            self._wanted = list(dict.fromkeys(self.resolve_topic_name(t) for t in wanted))
        except Exception as exc:  # rclpy raises several name error types
            raise RecorderSetupError(
                f'invalid topic name in {list(wanted)!r}: {exc}', EXIT_USAGE
            ) from None

        try:
            self._writer = BagWriterThread(self.output, self.get_logger())
        except BagCreateError as exc:
            raise RecorderSetupError(str(exc), EXIT_USAGE if exc.usage else EXIT_FAILURE) \
                from None
        self._writer.start()
        self._topics = {}
        self._unrecordable = {}
        self._warn_loss = Throttle(LOSS_WARN_THROTTLE_S)
        self.failed = False

        self._drain_max_s = values['drain_max_s']
        self._drain_idle_s = values['drain_idle_s']
        #: Read by main(): take messages in batches this often [s] (0 = as they arrive).
        self.take_period_s = values['take_period_s']
        # In batches the callbacks only append here, and one put hands the whole batch to
        # the writer thread: one wake-up of it per batch instead of one per message.
        self._pending = [] if self.take_period_s > 0 else None
        #: Read by main(): which executor spins the recorder.
        self.executor_kind = values['executor']
        if self.executor_kind == 'events':
            self.get_logger().warn(
                "executor events: the middleware's lost-message reports are not armed (with "
                'rmw_fastrtps they can deadlock this executor); a loss before reception is '
                'not counted, so check the recording by its content')
        self._parameter_events_topic = self.resolve_topic_name('/parameter_events')
        self._snapshot_topic = self.resolve_topic_name(f'~/{INITIAL_PARAMETERS_TOPIC_NAME}')
        # The controller first, then parameter_nodes, one at a time: the first snapshot in
        # the bag is the controller's, which bag_io takes as the default node.
        namespace = self.get_namespace().rstrip('/')
        targets = [n if n.startswith('/') else f'{namespace}/{n}'
                   for n in [values['controller_node'], *values['parameter_nodes']] if n]
        self._snapshots = ParameterSnapshots(self, targets, self._write_snapshot,
                                             self._snapshot_topic)
        # Steady time: with use_sim_time a node-clock timer would stop with the simulation,
        # and topics appearing meanwhile would not be picked up.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(
            DISCOVERY_PERIOD_S, self._on_discovery_timer, clock=steady
        )
        warn_unknown(self, 'the recorder')
        self.get_logger().info(
            f'recording to {self.output}: {", ".join(self._wanted)} '
            '(topics are added when their first publisher appears)'
        )
        self._discover()

    # --- topics -------------------------------------------------------------------------

    def _on_discovery_timer(self):
        if self._writer.error is not None:
            self.failed = True
            return
        self._discover()
        self._snapshots.advance()

    def _discover(self):
        for topic in self._wanted:
            if topic in self._topics or topic in self._unrecordable:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:
                self._start_recording(topic, publishers)

    def _start_recording(self, topic, publishers):
        msgtypes = sorted({p.topic_type for p in publishers})
        msgtype = publishers[0].topic_type
        if len(msgtypes) > 1:
            self.get_logger().warn(
                f'{topic} has publishers of several types ({", ".join(msgtypes)}); '
                f'recording {msgtype} only'
            )
        publishers = [p for p in publishers if p.topic_type == msgtype]
        try:
            message_class = import_message_type(msgtype)
            msgdef, rihs01 = message_definition(msgtype)
        except UnrecordableTopic as exc:
            self._unrecordable[topic] = str(exc)
            self.get_logger().error(f'cannot record {topic}: {exc}')
            return
        offered_hashes = {str(p.topic_type_hash) for p in publishers} - {rihs01}
        if offered_hashes:
            self.get_logger().warn(
                f'{topic}: publishers offer type hash {", ".join(sorted(offered_hashes))} but '
                f'the definition of {msgtype} found here hashes to {rihs01}; the recorded '
                'definition may not match the data'
            )
        profiles = [p.qos_profile for p in publishers]
        recorded = self._add_topic(topic, msgtype, msgdef, rihs01,
                                   [offered_qos(p) for p in profiles])
        recorded.subscription = self._subscribe(
            message_class, recorded, subscription_qos(profiles)
        )
        self.get_logger().info(f'recording {topic} ({msgtype})')

    def _add_topic(self, topic, msgtype, msgdef, rihs01, qos_profiles):
        index = self._writer.add_topic(topic, msgtype, msgdef, rihs01, qos_profiles)
        recorded = _RecordedTopic(topic, msgtype, index)
        self._topics[topic] = recorded
        return recorded

    def _subscribe(self, message_class, recorded, qos):
        callback = self._message_callback(recorded)

        def on_message_lost(info):
            recorded.lost_in_middleware += info.total_count_change
            if self._warn_loss.ready():
                self.get_logger().error(
                    f'{recorded.name}: the middleware reports {recorded.lost_in_middleware} '
                    'message(s) lost so far before reaching the recorder (the publisher '
                    'dropped them from its history, or the topic is best effort)')

        if self.executor_kind == 'events':
            return self.create_subscription(message_class, recorded.name, callback, qos, raw=True)
        events = SubscriptionEventCallbacks(message_lost=on_message_lost)
        try:
            return self.create_subscription(
                message_class, recorded.name, callback, qos, event_callbacks=events, raw=True
            )
        except UnsupportedEventTypeError:
            self.get_logger().warn(
                f'{recorded.name}: this middleware does not report lost messages; only losses '
                'inside the recorder can be counted'
            )
            return self.create_subscription(message_class, recorded.name, callback, qos, raw=True)

    def _message_callback(self, recorded):
        # The hot path at 1 kHz per topic: one clock read, one queue put (or list append,
        # in batches), one increment.
        put = self._writer.put if self._pending is None else self._pending.append
        now = self.get_clock().now
        index = recorded.index
        snapshots = self._snapshots

        def on_message(data):
            put((index, now().nanoseconds, data))
            recorded.received += 1

        if recorded.name != self._parameter_events_topic:
            return on_message

        def on_parameter_event(data):
            on_message(data)
            if snapshots.in_flight:
                snapshots.note_event(data)

        return on_parameter_event

    def _write_snapshot(self, data, stamp_ns):
        """Record one parameter snapshot on ``~/initial_parameters``."""
        recorded = self._topics.get(self._snapshot_topic)
        if recorded is None:
            msgdef, rihs01 = message_definition(PARAMETER_EVENT_TYPE)
            recorded = self._add_topic(self._snapshot_topic, PARAMETER_EVENT_TYPE, msgdef,
                                       rihs01, [])
        self._writer.put((recorded.index, stamp_ns, data))
        recorded.received += 1

    # --- shutdown -----------------------------------------------------------------------

    def finish(self, executor):
        """Take what was delivered, close the bag, log the summary.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor the node spins in, used to take messages still queued in the
            middleware.

        Returns
        -------
        int
            Exit status: ``EXIT_OK`` or ``EXIT_FAILURE``.
        """
        self._discovery_timer.cancel()
        if rclpy.ok(context=self.context) and self._writer.error is None:
            self._drain(executor)
        self._flush_pending()
        self._writer.stop()
        return self._summarize()

    def take_ready(self, executor):
        """Take every message delivered so far, then hand them to the writer at once.

        Spins ``executor.spin_once(0)`` until two spins in a row took no message (a spin
        may serve a timer or a service answer instead), at most :data:`TAKE_MAX_S`.
        """
        start = time.monotonic()
        count, empty = self._received_total(), 0
        while empty < 2 and time.monotonic() - start < TAKE_MAX_S:
            executor.spin_once(timeout_sec=0.0)
            if (new_count := self._received_total()) != count:
                count, empty = new_count, 0
            else:
                empty += 1
        self._flush_pending()

    def _flush_pending(self):
        if self._pending:
            batch = self._pending[:]
            self._pending.clear()   # the callbacks hold this list's append
            self._writer.put_batch(batch)

    def _received_total(self):
        return sum(recorded.received for recorded in self._topics.values())

    def _drain(self, executor):
        # Idle = consecutive spins that took nothing, not wall time since the last message:
        # a process descheduled on a loaded machine would otherwise stop with messages
        # waiting in its reader caches.
        start = time.monotonic()
        count = self._received_total()
        spin_s = min(DRAIN_IDLE_S, self._drain_idle_s) / 4
        empty, needed = 0, max(1, math.ceil(self._drain_idle_s / spin_s))
        while empty < needed and time.monotonic() - start < self._drain_max_s:
            executor.spin_once(timeout_sec=spin_s)
            if (new_count := self._received_total()) != count:
                count, empty = new_count, 0
            else:
                empty += 1
            self._flush_pending()

    def _summarize(self):
        logger = self.get_logger()
        written = self._writer.written
        lines = [f'bag {self.output}:']
        width = max((len(name) for name in self._topics), default=0)
        not_written = 0
        lost_in_middleware = 0
        for name in sorted(self._topics):
            recorded = self._topics[name]
            count = written[recorded.index]
            difference = recorded.received - count
            not_written += difference
            lost_in_middleware += recorded.lost_in_middleware
            line = f'  {name:<{width}}  {count:>8} written of {recorded.received:>8} received'
            if difference:
                line += f'  NOT WRITTEN: {difference}'
            if recorded.lost_in_middleware:
                line += f'  LOST BEFORE RECEPTION: {recorded.lost_in_middleware}'
            lines.append(f'{line}  ({recorded.msgtype})')
        unseen = [t for t in self._wanted if t not in self._topics and t not in self._unrecordable]
        if unseen:
            lines.append(f'  no publisher seen, not recorded: {", ".join(unseen)}')
        for topic, reason in self._unrecordable.items():
            lines.append(f'  not recorded: {topic}: {reason}')
        if not self._snapshots.finished:
            lines.append(
                f'  no parameter snapshot: no node {self._snapshots.target} answered its '
                'parameter services'
            )
        lines.append(f'  peak writer backlog: {self._writer.peak_backlog} messages')
        if self.executor_kind == 'events':
            lines.append('  losses before reception: not reported (executor events)')
        logger.info('\n'.join(lines))

        total_written = sum(written)
        total = f'{total_written} messages on {len(self._topics)} topics'
        if self._writer.error is not None:
            logger.error(f'bag {self.output}: {self._writer.error}')
        if not self._writer.closed:
            logger.error(f'bag {self.output} was not closed properly: it may not be readable')
        if not_written or lost_in_middleware or not self._writer.closed:
            logger.error(
                f'recorded {total} to {self.output}; LOST {not_written} received but not '
                f'written, {lost_in_middleware} reported lost by the middleware'
            )
            return EXIT_FAILURE
        logger.info(f'recorded {total} to {self.output}; none lost')
        return EXIT_OK


def _parse_command_line(args):
    parser = argparse.ArgumentParser(
        prog='recorder',
        description='Record the aitsm_control trial topics into a rosbag2 bag (MCAP).',
        epilog='ROS parameters: output (bag directory), topics (list of names), '
        'controller_node (node whose parameters are snapshotted, "" for none). '
        'See docs/recording.md.',
    )
    parser.add_argument(
        'output', nargs='?', help='bag directory to create (default: rosbag2_<date>-<time>)'
    )
    try:
        non_ros_args = remove_ros_args(args)
    except _rclpy.RCLInvalidROSArgsError as exc:
        parser.error(f'invalid ROS arguments: {exc}')
    return parser.parse_args(non_ros_args[1:])


def main(args=None):
    """Run the recorder until SIGINT or SIGTERM; return the exit status."""
    options = _parse_command_line(sys.argv if args is None else args)
    # rclpy's own handlers would shut the context down at once, before the messages
    # still queued in the middleware are taken; StopRequest lets finish() take them, and
    # a second signal must not cut that short.
    stop = StopRequest(repeat_raises=False)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        recorder = Recorder(options.output)
    except RecorderSetupError as exc:
        rclpy.logging.get_logger('recorder').error(str(exc))
        rclpy.try_shutdown()
        return exc.exit_code

    executor = make_executor(recorder.executor_kind)
    executor.add_node(recorder)
    exit_code = EXIT_FAILURE
    try:
        while not stop.requested and not recorder.failed:
            if recorder.take_period_s > 0:
                time.sleep(recorder.take_period_s)
                recorder.take_ready(executor)
            else:
                executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        exit_code = recorder.finish(executor)
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
