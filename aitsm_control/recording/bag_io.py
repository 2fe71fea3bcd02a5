"""Read rosbag2 recordings of trials without ROS.

Built on the pure-Python ``rosbags`` library, so bags written by ``ros2 bag record`` or by the
package's ``recorder`` node can be read on any machine, with or without a ROS installation.

The helpers here open a bag directory, list its topics with their types and message counts,
iterate the deserialized messages of a topic together with their receive timestamps, and
reconstruct the parameter values of the controller node over the trial from the initial
snapshot written by the recorder (topic ``<recorder>/initial_parameters``) and the
``/parameter_events`` recorded alongside (see ``docs/recording.md``).

Timestamps are the bag's receive times in nanoseconds (the recorder's clock: system time, or
simulation time when the recorder ran with ``use_sim_time``).

One module of about 500 lines for a reason: reading and the parameter reconstruction share
the open bag (:class:`Bag`) and the conventions the recorder writes by (the snapshot topic,
the event type); every reader of a trial bag needs both, and nothing else here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

__all__ = [
    'DEFAULT_CONTROLLER_NODE',
    'INITIAL_PARAMETERS_TOPIC_NAME',
    'PARAMETER_EVENT_TYPE',
    'Bag',
    'BagError',
    'ParameterChange',
    'TopicSummary',
    'list_topics',
    'open_bag',
    'parameter_history',
    'parameter_value',
    'parameters_at',
    'read_messages',
]

DEFAULT_CONTROLLER_NODE = '/controller'
"""Fully qualified name of the controller node when a bag does not say otherwise."""

INITIAL_PARAMETERS_TOPIC_NAME = 'initial_parameters'
"""Last name token of the recorder's snapshot topic (``/recorder/initial_parameters``)."""

PARAMETER_EVENT_TYPE = 'rcl_interfaces/msg/ParameterEvent'

# rcl_interfaces/msg/ParameterType constants, mapped to the ParameterValue field holding the
# value of that type.
_PARAMETER_VALUE_FIELDS = {
    1: 'bool_value',
    2: 'integer_value',
    3: 'double_value',
    4: 'string_value',
    5: 'byte_array_value',
    6: 'bool_array_value',
    7: 'integer_array_value',
    8: 'double_array_value',
    9: 'string_array_value',
}

# Bags that carry their message definitions (all rosbag2 bags since Iron, all bags the
# recorder writes) need no typestore; older ones are decoded with the Jazzy definitions.
_DEFAULT_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

_READ_ERRORS = (AnyReaderError, ReaderError, SerdeError, OSError, KeyError, ValueError)


class BagError(Exception):
    """A bag cannot be opened or does not contain what was asked for."""


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag.

    Attributes
    ----------
    name : str
        Fully qualified topic name, e.g. ``/joint_states``.
    msgtype : str
        Message type, e.g. ``sensor_msgs/msg/JointState``.
    message_count : int
        Number of messages recorded on the topic.
    """

    name: str
    msgtype: str
    message_count: int


@dataclass(frozen=True)
class ParameterChange:
    """One parameter value of a node as recorded in a bag.

    Attributes
    ----------
    timestamp : int
        Receive time of the event in the bag, in nanoseconds.
    node : str
        Fully qualified name of the node owning the parameter, e.g. ``/controller``.
    name : str
        Parameter name.
    value : object
        Value after the change as a plain Python object (bool, int, float, str, or a list of
        those; bytes for a byte array); ``None`` when the parameter was deleted or is unset.
    kind : str
        ``'initial'`` (from the recorder's snapshot), ``'new'``, ``'changed'`` or ``'deleted'``
        (from ``/parameter_events``).
    """

    timestamp: int
    node: str
    name: str
    value: object
    kind: str


class Bag:
    """An open rosbag2 bag (a directory with ``metadata.yaml``).

    Use as a context manager, or call :meth:`close` when done.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag directory.

    Raises
    ------
    BagError
        If the path does not exist or is not a readable bag.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'bag {str(self.path)!r} does not exist')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise BagError(
                f'{str(self.path)!r} is not a rosbag2 bag: it has no metadata.yaml (a recording '
                'that was killed before it closed the bag leaves none)'
            )
        try:
            self._reader = AnyReader([self.path], default_typestore=_DEFAULT_TYPESTORE)
            self._reader.open()
        except _READ_ERRORS as exc:
            raise BagError(f'cannot open bag {str(self.path)!r}: {exc}') from None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc_value, traceback):
        self.close()

    def close(self):
        """Close the bag; further reads raise :class:`BagError`."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _open_reader(self):
        if self._reader is None:
            raise BagError(f'bag {str(self.path)!r} is closed')
        return self._reader

    @property
    def topics(self):
        """dict of str to TopicSummary: the bag's topics, by name, in name order."""
        reader = self._open_reader()
        summaries = {}
        for name, info in sorted(reader.topics.items()):
            msgtypes = sorted({connection.msgtype for connection in info.connections})
            summaries[name] = TopicSummary(name, ','.join(msgtypes), info.msgcount)
        return summaries

    @property
    def start_time(self):
        """int: receive time of the first message, in nanoseconds."""
        return self._open_reader().start_time

    @property
    def end_time(self):
        """int: receive time just after the last message, in nanoseconds."""
        return self._open_reader().end_time

    @property
    def message_count(self):
        """int: number of messages on all topics."""
        return self._open_reader().message_count

    def _connections(self, topics):
        reader = self._open_reader()
        known = {connection.topic for connection in reader.connections}
        missing = [topic for topic in topics if topic not in known]
        if missing:
            raise BagError(
                f'topic(s) {", ".join(missing)} not in bag {str(self.path)!r}; '
                f'it has: {", ".join(sorted(known)) or "no topics"}'
            )
        return [connection for connection in reader.connections if connection.topic in topics]

    def raw_messages(self, topic, start=None, stop=None):
        """Iterate over the serialized messages of a topic in receive order.

        Parameters
        ----------
        topic : str
            Fully qualified topic name, e.g. ``/joint_states``.
        start, stop : int, optional
            Only messages received at or after ``start`` and before ``stop`` (nanoseconds).

        Yields
        ------
        tuple of (int, bytes)
            Receive timestamp in nanoseconds and the CDR-serialized message.

        Raises
        ------
        BagError
            If the topic is not in the bag.
        """
        connections = self._connections([topic])
        for _, timestamp, data in self._reader.messages(connections, start=start, stop=stop):
            yield timestamp, data

    def raw_messages_of(self, topics):
        """Serialized messages of several topics in one pass over the bag, in receive order.

        Each topic costs a pass over the whole file with the pure-Python MCAP reader; read
        together, they cost one.

        Yields
        ------
        tuple of (str, str, int, bytes)
            Topic, message type, receive timestamp [ns] and the CDR-serialized message.

        Raises
        ------
        BagError
            If a topic is not in the bag.
        """
        connections = self._connections(list(topics))
        for connection, timestamp, data in self._reader.messages(connections):
            yield connection.topic, connection.msgtype, timestamp, data

    def deserialize(self, data, msgtype):
        """Decode one serialized message of ``msgtype`` (as :meth:`raw_messages` yields).

        Raises
        ------
        BagError
            If it cannot be decoded.
        """
        try:
            return self._open_reader().deserialize(data, msgtype)
        except _READ_ERRORS as exc:
            raise BagError(f'cannot decode a {msgtype} message in {str(self.path)!r}: '
                           f'{exc}') from None

    def messages(self, topic, start=None, stop=None):
        """Iterate over the deserialized messages of a topic in receive order.

        Parameters
        ----------
        topic : str
            Fully qualified topic name, e.g. ``/joint_states``.
        start, stop : int, optional
            Only messages received at or after ``start`` and before ``stop`` (nanoseconds).

        Yields
        ------
        tuple of (int, object)
            Receive timestamp in nanoseconds and the message (a ``rosbags`` message object
            with the fields of the ROS message; arrays of numbers are numpy arrays).

        Raises
        ------
        BagError
            If the topic is not in the bag or a message cannot be decoded.
        """
        connections = self._connections([topic])
        reader = self._reader
        for connection, timestamp, data in reader.messages(connections, start=start, stop=stop):
            try:
                message = reader.deserialize(data, connection.msgtype)
            except _READ_ERRORS as exc:
                raise BagError(
                    f'cannot decode a {connection.msgtype} message on {topic} at {timestamp} ns '
                    f'in {str(self.path)!r}: {exc}'
                ) from None
            yield timestamp, message

    def topics_of_type(self, msgtype):
        """Return the names of the topics carrying a message type.

        Parameters
        ----------
        msgtype : str
            Message type, e.g. ``rcl_interfaces/msg/ParameterEvent``.

        Returns
        -------
        list of str
            Topic names, sorted.
        """
        return sorted({c.topic for c in self._open_reader().connections if c.msgtype == msgtype})


def open_bag(path):
    """Open a bag directory for reading.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag directory (with ``metadata.yaml``).

    Returns
    -------
    Bag
        The open bag; use it as a context manager.

    Raises
    ------
    BagError
        If the path does not exist or is not a readable bag.
    """
    return Bag(path)


class _Opened:
    """Context manager yielding a Bag, opening (and later closing) it if given a path."""

    def __init__(self, bag):
        self._given = bag
        self._owned = None

    def __enter__(self):
        if isinstance(self._given, Bag):
            return self._given
        self._owned = Bag(self._given)
        return self._owned

    def __exit__(self, exc_type, exc_value, traceback):
        if self._owned is not None:
            self._owned.close()


def list_topics(bag):
    """Return the topics of a bag with their types and message counts.

    Parameters
    ----------
    bag : Bag or str or pathlib.Path
        An open bag or a bag directory.

    Returns
    -------
    dict of str to TopicSummary
        By topic name, in name order.
    """
    with _Opened(bag) as opened:
        return opened.topics


def read_messages(bag, topic, start=None, stop=None):
    """Iterate over the deserialized messages of a topic with their receive timestamps.

    Parameters
    ----------
    bag : Bag or str or pathlib.Path
        An open bag or a bag directory (opened for the iteration, then closed).
    topic : str
        Fully qualified topic name, e.g. ``/joint_states``.
    start, stop : int, optional
        Only messages received at or after ``start`` and before ``stop`` (nanoseconds).

    Yields
    ------
    tuple of (int, object)
        Receive timestamp in nanoseconds and the message.

    Raises
    ------
    BagError
        If the bag cannot be opened or the topic is not in it.
    """
    with _Opened(bag) as opened:
        yield from opened.messages(topic, start=start, stop=stop)


def parameter_value(value):
    """Convert a recorded ``rcl_interfaces/msg/ParameterValue`` to a plain Python value.

    Parameters
    ----------
    value : object
        A deserialized ParameterValue.

    Returns
    -------
    object
        bool, int, float, str, bytes, or a list of bool, int, float or str; ``None`` for an
        unset parameter (type ``PARAMETER_NOT_SET``).
    """
    field = _PARAMETER_VALUE_FIELDS.get(int(value.type))
    if field is None:
        return None
    raw = getattr(value, field)
    if field == 'byte_array_value':
        return bytes(np.asarray(raw, dtype=np.uint8))
    if isinstance(raw, np.ndarray):
        return raw.tolist()
    if isinstance(raw, list):
        return [item.item() if isinstance(item, np.generic) else item for item in raw]
    if isinstance(raw, np.generic):
        return raw.item()
    return raw


def _is_snapshot_topic(topic):
    return topic.rsplit('/', 1)[-1] == INITIAL_PARAMETERS_TOPIC_NAME


def _snapshot_node(opened):
    """Return the node named by the first parameter snapshot in the bag, or None."""
    for topic in opened.topics_of_type(PARAMETER_EVENT_TYPE):
        if _is_snapshot_topic(topic):
            for _, event in opened.messages(topic):
                return event.node
    return None


def parameter_history(bag, node=None):
    """Return the recorded parameter values of a node over a trial, in receive order.

    The recorder writes the node's values once, when it first reaches the node, as a
    ``rcl_interfaces/msg/ParameterEvent`` on ``<recorder>/initial_parameters`` (each entry of
    the result has kind ``'initial'``); every later declaration, change or deletion comes from
    the recorded ``/parameter_events`` (kinds ``'new'``, ``'changed'``, ``'deleted'``). Any
    topic of type ParameterEvent in the bag is used, so bags from ``ros2 bag record`` (which
    have no snapshot) give the changes that happened while recording.

    Parameters
    ----------
    bag : Bag or str or pathlib.Path
        An open bag or a bag directory.
    node : str, optional
        Fully qualified node name, e.g. ``/controller``. Default: the node of the recorder's
        snapshot if the bag has one, else ``/controller``.

    Returns
    -------
    list of ParameterChange
        Ordered by receive time; within one event, new, then changed, then deleted
        parameters in the order of the event.
    """
    with _Opened(bag) as opened:
        if node is None:
            node = _snapshot_node(opened) or DEFAULT_CONTROLLER_NODE
        topics = opened.topics_of_type(PARAMETER_EVENT_TYPE)
        if not topics:
            return []
        reader = opened._open_reader()
        connections = opened._connections(topics)
        changes = []
        for connection, timestamp, data in reader.messages(connections):
            event = reader.deserialize(data, connection.msgtype)
            if event.node != node:
                continue
            snapshot = _is_snapshot_topic(connection.topic)
            groups = (
                ('initial' if snapshot else 'new', event.new_parameters),
                ('changed', event.changed_parameters),
                ('deleted', event.deleted_parameters),
            )
            for kind, parameters in groups:
                for parameter in parameters:
                    value = None if kind == 'deleted' else parameter_value(parameter.value)
                    changes.append(ParameterChange(timestamp, node, parameter.name, value, kind))
        return changes


def parameters_at(bag, timestamp=None, node=None):
    """Return the parameter values of a node at a time of the recording.

    Parameters
    ----------
    bag : Bag or str or pathlib.Path
        An open bag or a bag directory.
    timestamp : int, optional
        Receive time in nanoseconds; events received at or before it are applied. Default:
        the end of the recording.
    node : str, optional
        Fully qualified node name; see :func:`parameter_history`.

    Returns
    -------
    dict of str to object
        Parameter name to value; parameters deleted by then are absent. Empty if the bag
        holds neither a snapshot nor events of the node up to ``timestamp``.
    """
    values = {}
    for change in parameter_history(bag, node=node):
        if timestamp is not None and change.timestamp > timestamp:
            break
        if change.kind == 'deleted':
            values.pop(change.name, None)
        else:
            values[change.name] = change.value
    return values
