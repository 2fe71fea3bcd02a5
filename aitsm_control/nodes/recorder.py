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
"""

import argparse
import importlib
import math
import os
import queue
import signal
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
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
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype, TypesysError

from aitsm_control.recording.bag_io import INITIAL_PARAMETERS_TOPIC_NAME, PARAMETER_EVENT_TYPE

TRIAL_TOPICS = [
    'joint_states',
    'joint_commands',
    'controller/commands',
    'controller/state',
    'controller/reference',
    '/parameter_events',
    'diagnostics',
    '/clock',
]
"""Topics recorded by default (relative names resolve in the recorder's namespace)."""

DEFAULT_CONTROLLER_NODE = 'controller'

#: Values of the ``executor`` parameter, the default first. ``single``: the lost-message
#: reports are armed; ``events`` (less CPU) leaves them out, since with rmw_fastrtps they
#: can deadlock that executor (ros2/rmw_fastrtps#890). Why and the cost: docs/recording.md.
EXECUTORS = ('single', 'events')

EXIT_OK = 0
EXIT_FAILURE = 1
#: Free disk space the writer keeps for closing the bag: the pending chunk (the MCAP writer
#: flushes at 1 MiB), the summary and metadata.yaml, plus what is written between checks.
CLOSE_RESERVE_BYTES = 2**20 + 2**18
#: The free space is looked at after this many bytes written.
SPACE_CHECK_BYTES = 2**16
EXIT_USAGE = 2

BAG_VERSION = 9

DISCOVERY_PERIOD_S = 0.25
# A parameter request unanswered this long is abandoned and sent again.
PARAMETER_REQUEST_TIMEOUT_S = 5.0
# On stop, keep taking delivered messages until none arrived for DRAIN_IDLE_S (parameter
# drain_idle_s), at most DRAIN_MAX_S (drain_max_s): publishers may still be running, and a
# sample a reliable publisher has to resend comes with its next heartbeat (Fast DDS: 3 s).
DRAIN_IDLE_S = 0.2
DRAIN_MAX_S = 2.0
# Depth value of rcl_interfaces/srv/ListParameters meaning "all prefixes, any depth".
LIST_PARAMETERS_RECURSIVE = 0
SPIN_TIMEOUT_S = 0.1

# ROS 2 has a single "infinite" duration (the maximum int64 nanoseconds); rosbag2 writes it in
# metadata as sec 9223372036, nsec 854775807, which is what splitting the count gives.
_NS_PER_S = 1_000_000_000

_JAZZY_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class RecorderSetupError(Exception):
    """The recording cannot start; the message says why, the exit code says how bad."""

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code


class UnrecordableTopic(Exception):
    """A topic cannot be recorded (type not importable or definition not found)."""


def default_output_name(now=None):
    """Return the bag directory name ``ros2 bag record`` uses when none is given.

    Parameters
    ----------
    now : datetime.datetime, optional
        Local time to use; default the current time.

    Returns
    -------
    str
        ``rosbag2_YYYY_MM_DD-HH_MM_SS``.
    """
    return (now or datetime.now()).strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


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


def import_message_type(msgtype):
    """Import the Python class of a ROS message type.

    Parameters
    ----------
    msgtype : str
        E.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    type

    Raises
    ------
    UnrecordableTopic
        If the type's package is not installed.
    """
    try:
        package, interface, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{package}.{interface}'), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise UnrecordableTopic(f'message type {msgtype} is not importable: {exc}') from None


def _message_search_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(prefix) / 'share' for prefix in prefixes]


def _referenced_types(node):
    """Yield the type names a rosbags field definition refers to."""
    if isinstance(node, tuple):
        if len(node) == 2 and node[0] == Nodetype.NAME and isinstance(node[1], str):
            yield node[1]
            return
        for item in node:
            yield from _referenced_types(item)
    elif isinstance(node, list):
        for item in node:
            yield from _referenced_types(item)


def register_from_share(typestore, msgtype):
    """Register a message type (and what it uses) from installed ``.msg`` files.

    For types the Jazzy typestore of ``rosbags`` does not know (a robot's own messages),
    reads ``share/<package>/msg/<Name>.msg`` under ``AMENT_PREFIX_PATH`` (and this Python
    prefix), as rosbag2 reads the installed definitions.

    Parameters
    ----------
    typestore : rosbags.typesys.store.Typestore
        Store to register into.
    msgtype : str
        E.g. ``my_robot_msgs/msg/Status``.

    Raises
    ------
    UnrecordableTopic
        If a definition file is not found.
    """
    pending = [msgtype]
    found = {}
    while pending:
        name = pending.pop()
        if name in found or name in typestore.fielddefs:
            continue
        package, interface, base = name.split('/')
        for share in _message_search_dirs():
            path = share / package / interface / f'{base}.msg'
            if path.is_file():
                found.update(get_types_from_msg(path.read_text(encoding='utf-8'), name))
                break
        else:
            raise UnrecordableTopic(
                f'no definition of {name} found (looked for {package}/{interface}/{base}.msg '
                f'under {", ".join(str(d) for d in _message_search_dirs())})'
            )
        pending.extend(_referenced_types(found[name][1]))
    typestore.register(found)


def serialize_parameter_snapshot(node, stamp_ns, names, values):
    """Serialize a node's parameter values as a ``rcl_interfaces/msg/ParameterEvent``.

    The event lists every parameter as new, so replaying it onto an empty set gives the
    node's values, and any bag tool can read it as an ordinary message. Serialized with
    ``rosbags`` rather than ``rclpy.serialization``, whose output for this type carries
    trailing bytes that strict CDR readers (``rosbags`` among them) reject.

    Parameters
    ----------
    node : str
        Fully qualified node name.
    stamp_ns : int
        Time of the snapshot (nanoseconds), written as the event's stamp.
    names : list of str
    values : list of rcl_interfaces.msg.ParameterValue
        As returned by the node's ``get_parameters`` service, in the order of ``names``.

    Returns
    -------
    bytes
        CDR (little endian) message.
    """
    store = _JAZZY_TYPESTORE
    value_type = store.types['rcl_interfaces/msg/ParameterValue']
    parameter_type = store.types['rcl_interfaces/msg/Parameter']
    event_type = store.types[PARAMETER_EVENT_TYPE]
    time_type = store.types['builtin_interfaces/msg/Time']
    parameters = [
        parameter_type(
            name=name,
            value=value_type(
                type=value.type,
                bool_value=value.bool_value,
                integer_value=value.integer_value,
                double_value=value.double_value,
                string_value=value.string_value,
                byte_array_value=np.frombuffer(b''.join(value.byte_array_value), np.uint8),
                bool_array_value=np.array(value.bool_array_value, dtype=np.bool_),
                integer_array_value=np.array(value.integer_array_value, dtype=np.int64),
                double_array_value=np.array(value.double_array_value, dtype=np.float64),
                string_array_value=list(value.string_array_value),
            ),
        )
        for name, value in zip(names, values, strict=True)
    ]
    event = event_type(
        stamp=time_type(sec=stamp_ns // _NS_PER_S, nanosec=stamp_ns % _NS_PER_S),
        node=node,
        new_parameters=parameters,
        changed_parameters=[],
        deleted_parameters=[],
    )
    return bytes(store.serialize_cdr(event, PARAMETER_EVENT_TYPE))


class BagWriterThread(threading.Thread):
    """Own the rosbags writer and write everything queued to it, in order.

    The rosbags writer is pure Python: a few microseconds per message, but a chunk flush or a
    slow disk may take much longer, so subscription callbacks only queue (timestamp, bytes)
    and this thread writes. All writer calls happen on this thread.

    Parameters
    ----------
    path : pathlib.Path
        Bag directory to create.
    logger : rclpy.impl.rcutils_logger.RcutilsLogger
        Where write errors are reported.

    Raises
    ------
    RecorderSetupError
        If the directory exists (exit code 2) or cannot be created (exit code 1).
    """

    def __init__(self, path, logger):
        super().__init__(name='bag_writer', daemon=True)
        self.path = path
        self._logger = logger
        self._queue = queue.SimpleQueue()
        self.put = self._queue.put
        self.error = None
        self.written = []
        self.closed = False
        self.peak_backlog = 0
        if path.exists() or path.is_symlink():
            raise RecorderSetupError(
                f'output {str(path)!r} already exists; not overwriting it '
                '(give a new directory name, or remove the old bag first)',
                EXIT_USAGE,
            )
        try:
            self._writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except WriterError as exc:
            raise RecorderSetupError(
                f'cannot create bag {str(path)!r}: {exc}', EXIT_USAGE
            ) from None
        except OSError as exc:
            raise RecorderSetupError(
                f'cannot create bag directory {str(path)!r}: {exc.strerror or exc}',
                EXIT_FAILURE,
            ) from None
        self._connections = []

    def add_topic(self, topic, msgtype, msgdef, rihs01, qos_profiles):
        """Queue a new topic; returns the index that :meth:`put` items must carry.

        Parameters
        ----------
        topic, msgtype : str
        msgdef, rihs01 : str
            Message definition text and type hash, as rosbags generates them.
        qos_profiles : list of rosbags.interfaces.Qos
            Offered QoS profiles of the topic's publishers.

        Returns
        -------
        int
        """
        index = len(self.written)
        self.written.append(0)
        self._queue.put(('add', index, topic, msgtype, msgdef, rihs01, qos_profiles))
        return index

    def stop(self):
        """Write what is queued, close the bag and wait for it."""
        self._queue.put(None)
        self.join()

    def run(self):
        get = self._queue.get
        written = self.written
        connections = self._connections
        qsize = self._queue.qsize
        items = 0
        since_check = SPACE_CHECK_BYTES  # look at the free space before the first write
        while (item := get()) is not None:
            items += 1
            if items % 256 == 0:
                # How far writing lags behind reception; sampled, as qsize is not free.
                self.peak_backlog = max(self.peak_backlog, qsize())
            if len(item) == 3:
                index, timestamp, data = item
                since_check += len(data)
                if self.error is None and since_check >= SPACE_CHECK_BYTES:
                    since_check = 0
                    self._check_space()
                if self.error is None:
                    try:
                        self._writer.write(connections[index], timestamp, data)
                        written[index] += 1
                    except Exception as exc:  # any failure must be reported, not kill the thread
                        self._fail('writing a message', exc)
            else:
                self._add_connection(*item[1:])
        self._close()

    def _add_connection(self, index, topic, msgtype, msgdef, rihs01, qos_profiles):
        try:
            connection = self._writer.add_connection(
                topic,
                msgtype,
                msgdef=msgdef,
                rihs01=rihs01,
                serialization_format='cdr',
                offered_qos_profiles=qos_profiles,
            )
        except Exception as exc:  # any failure must be reported, not kill the thread
            connection = None
            self._fail(f'adding topic {topic}', exc)
        # Indexes are handed out in queue order, so the list stays aligned with them; a failed
        # topic keeps its slot (None) and its messages are counted as not written.
        self._connections.append(connection)

    def _check_space(self):
        """Stop writing while the bag can still be closed (a readable bag on a full disk)."""
        try:
            st = os.statvfs(self.path)
        except OSError:
            return
        free = st.f_bavail * st.f_frsize
        if free < CLOSE_RESERVE_BYTES + SPACE_CHECK_BYTES:
            self._fail('writing a message', OSError(
                28, f'No space left on device: {free / 2**20:.2f} MiB free, stopped writing '
                'so that what was written can still be closed into a readable bag'))

    def _fail(self, what, exc):
        if self.error is None:
            self.error = f'{what} failed: {type(exc).__name__}: {exc}'
            self._logger.error(f'bag {self.path}: {self.error}; nothing more will be written')

    def _close(self):
        try:
            self._writer.close()
            self.closed = True
        except Exception as exc:  # any failure must be reported, not kill the thread
            self._fail('closing the bag', exc)


class StopRequest:
    """Signal handler for SIGINT and SIGTERM that only records the request.

    The handler runs between bytecodes of the main thread, possibly inside a subscription
    callback or the executor; raising there (as the default SIGINT handler does) could drop a
    message already taken from the middleware, so it just sets a flag that the spin loop checks
    (the executor wakes at least every ``SPIN_TIMEOUT_S``).
    """

    def __init__(self):
        self.signal_number = None

    @property
    def requested(self):
        """bool: a stop signal arrived."""
        return self.signal_number is not None

    def __call__(self, signal_number, frame):
        if self.signal_number is None:
            self.signal_number = signal_number

    def install(self):
        """Handle SIGINT and SIGTERM with this object."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)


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
            self.declare_parameter('output', '')
            self.declare_parameter('topics', list(TRIAL_TOPICS))
            self.declare_parameter('controller_node', DEFAULT_CONTROLLER_NODE)
            self.declare_parameter('parameter_nodes', Parameter.Type.STRING_ARRAY)
            self.declare_parameter('drain_max_s', DRAIN_MAX_S)
            self.declare_parameter('drain_idle_s', DRAIN_IDLE_S)
            self.declare_parameter('executor', EXECUTORS[0])
            values = {
                name: self.get_parameter(name).value
                for name in ('output', 'topics', 'controller_node', 'drain_max_s',
                             'drain_idle_s', 'executor')
            }
            values['parameter_nodes'] = self._optional_list('parameter_nodes')
        except (InvalidParameterTypeException, ParameterUninitializedException) as exc:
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
        if not wanted or not all(isinstance(t, str) and t for t in wanted):
            raise RecorderSetupError(
                f'parameter topics must be a non-empty list of topic names, got {wanted!r}',
                EXIT_USAGE,
            )
        try:
            self._wanted = list(dict.fromkeys(self.resolve_topic_name(t) for t in wanted))
        except Exception as exc:  # rclpy raises several name error types
            raise RecorderSetupError(
                f'invalid topic name in {wanted!r}: {exc}', EXIT_USAGE
            ) from None

        self._writer = BagWriterThread(self.output, self.get_logger())
        self._writer.start()
        self._clock = self.get_clock()
        self._topics = {}
        self._unrecordable = {}
        self.failed = False

        self._drain_max_s = float(values['drain_max_s'])
        self._drain_idle_s = float(values['drain_idle_s'])
        if values['executor'] not in EXECUTORS:
            raise RecorderSetupError(
                f'parameter executor = {values["executor"]!r}: expected one of '
                f'{", ".join(EXECUTORS)}', EXIT_USAGE)
        #: Read by main(): which executor spins the recorder.
        self.executor_kind = values['executor']
        if self.executor_kind == 'events':
            self.get_logger().warn(
                "executor events: the middleware's lost-message reports are not armed (with "
                'rmw_fastrtps they can deadlock this executor); a loss before reception is '
                'not counted, so check the recording by its content')
        self._setup_parameter_snapshot(values['controller_node'], values['parameter_nodes'])
        # Steady time: with use_sim_time a node-clock timer would stop with the simulation,
        # and topics appearing meanwhile would not be picked up.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(
            DISCOVERY_PERIOD_S, self._on_discovery_timer, clock=steady
        )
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
        self._advance_parameter_snapshot()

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
            msgdef, rihs01 = self._definition(msgtype)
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
        index = self._writer.add_topic(
            topic, msgtype, msgdef, rihs01, [offered_qos(p) for p in profiles]
        )
        recorded = _RecordedTopic(topic, msgtype, index)
        self._topics[topic] = recorded
        recorded.subscription = self._subscribe(
            message_class, recorded, subscription_qos(profiles)
        )
        self.get_logger().info(f'recording {topic} ({msgtype})')

    def _definition(self, msgtype):
        typestore = _JAZZY_TYPESTORE
        if msgtype not in typestore.fielddefs:
            register_from_share(typestore, msgtype)
        try:
            msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
            return msgdef, typestore.hash_rihs01(msgtype)
        except TypesysError as exc:
            raise UnrecordableTopic(f'definition of {msgtype} is incomplete: {exc}') from None

    def _subscribe(self, message_class, recorded, qos):
        callback = self._message_callback(recorded)

        def on_message_lost(info):
            recorded.lost_in_middleware += info.total_count_change
            self.get_logger().error(
                f'{recorded.name}: the middleware reports {recorded.lost_in_middleware} '
                'message(s) lost so far before reaching the recorder (the publisher dropped '
                'them from its history, or the topic is best effort)',
                throttle_duration_sec=1.0,
            )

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
        # The hot path at 1 kHz per topic: one clock read, one queue put, one increment.
        put = self._writer.put
        now = self._clock.now
        index = recorded.index
        watch_events = recorded.name == self._parameter_events_topic

        def on_message(data):
            put((index, now().nanoseconds, data))
            recorded.received += 1
            if watch_events and self._snapshot_state in ('listing', 'getting'):
                self._note_parameter_event(data)

        return on_message

    # --- controller parameters ----------------------------------------------------------

    def _optional_list(self, name):
        """A string-array parameter that may be left unset (then [])."""
        try:
            return [v for v in self.get_parameter(name).value if v]
        except ParameterUninitializedException:
            return []

    def _setup_parameter_snapshot(self, controller_node, more_nodes=()):
        self._parameter_events_topic = self.resolve_topic_name('/parameter_events')
        self._snapshot_state = 'off'
        self._snapshot_topic = self.resolve_topic_name(f'~/{INITIAL_PARAMETERS_TOPIC_NAME}')
        # The controller first, then parameter_nodes, one at a time: the first snapshot in
        # the bag is the controller's, which bag_io takes as the default node.
        namespace = self.get_namespace().rstrip('/')
        targets = [n if n.startswith('/') else f'{namespace}/{n}'
                   for n in [controller_node, *more_nodes] if n]
        self._snapshot_queue = targets[1:]
        if not targets:
            self._controller = None
            return
        self._snapshot_target(targets[0])

    def _snapshot_target(self, controller_node):
        """Start the snapshot of one node (``self._controller`` is the node in progress)."""
        self._controller = controller_node
        self._list_client = self.create_client(
            ListParameters, f'{controller_node}/list_parameters'
        )
        self._get_client = self.create_client(GetParameters, f'{controller_node}/get_parameters')
        self._snapshot_state = 'waiting'
        self._pending_future = None
        self._pending_since = 0.0
        self._controller_events = 0
        self._events_at_request = 0
        self.get_logger().info(
            f'parameters of {controller_node} will be recorded when it answers'
        )

    def _note_parameter_event(self, data):
        event = deserialize_message(data, ParameterEvent)
        if event.node == self._controller:
            self._controller_events += 1

    def _advance_parameter_snapshot(self):
        state = self._snapshot_state
        if state in ('off', 'done'):
            return
        if state != 'waiting':
            if time.monotonic() - self._pending_since < PARAMETER_REQUEST_TIMEOUT_S:
                return
            client = self._list_client if state == 'listing' else self._get_client
            client.remove_pending_request(self._pending_future)
            self.get_logger().warn(
                f'{self._controller} did not answer a parameter request in '
                f'{PARAMETER_REQUEST_TIMEOUT_S:.0f} s; asking again'
            )
            self._snapshot_state = 'waiting'
        if not (self._list_client.service_is_ready() and self._get_client.service_is_ready()):
            return
        self._events_at_request = self._controller_events
        request = ListParameters.Request(depth=LIST_PARAMETERS_RECURSIVE)
        self._send(self._list_client, request, 'listing', self._on_parameter_names)

    def _send(self, client, request, state, callback):
        self._snapshot_state = state
        self._pending_since = time.monotonic()
        self._pending_future = client.call_async(request)
        self._pending_future.add_done_callback(callback)

    def _on_parameter_names(self, future):
        if future is not self._pending_future or self._snapshot_state != 'listing':
            return
        names = list(future.result().result.names)
        request = GetParameters.Request(names=names)
        self._pending_names = names
        self._send(self._get_client, request, 'getting', self._on_parameter_values)

    def _on_parameter_values(self, future):
        if future is not self._pending_future or self._snapshot_state != 'getting':
            return
        if self._controller_events != self._events_at_request:
            # A change arrived while the request was in flight: the answer may predate it,
            # and written after it, it would undo the change on playback. Ask again.
            self._snapshot_state = 'waiting'
            self._advance_parameter_snapshot()
            return
        values = future.result().values
        now = self._clock.now()
        data = serialize_parameter_snapshot(
            self._controller, now.nanoseconds, self._pending_names, values
        )
        recorded = self._topics.get(self._snapshot_topic)
        if recorded is None:
            msgdef, rihs01 = self._definition(PARAMETER_EVENT_TYPE)
            index = self._writer.add_topic(
                self._snapshot_topic, PARAMETER_EVENT_TYPE, msgdef, rihs01, []
            )
            recorded = _RecordedTopic(self._snapshot_topic, PARAMETER_EVENT_TYPE, index)
            self._topics[self._snapshot_topic] = recorded
        self._writer.put((recorded.index, now.nanoseconds, data))
        recorded.received += 1
        self._snapshot_state = 'done'
        self.get_logger().info(
            f'recorded {len(values)} parameter values of {self._controller} '
            f'on {self._snapshot_topic}'
        )
        if self._snapshot_queue:
            self._snapshot_target(self._snapshot_queue.pop(0))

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
        self._writer.stop()
        return self._summarize()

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
        if self._snapshot_state not in ('off', 'done'):
            lines.append(
                f'  no parameter snapshot: no node {self._controller} answered its parameter '
                'services'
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
    stop = StopRequest()
    stop.install()
    # rclpy's own handlers would shut the context down at once, before the messages
    # still queued in the middleware are taken; StopRequest lets finish() take them.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        recorder = Recorder(options.output)
    except RecorderSetupError as exc:
        rclpy.logging.get_logger('recorder').error(str(exc))
        rclpy.try_shutdown()
        return exc.exit_code

    if recorder.executor_kind == 'events':
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    exit_code = EXIT_FAILURE
    try:
        while not stop.requested and not recorder.failed:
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
