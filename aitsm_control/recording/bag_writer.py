"""Writing a rosbag2 bag (metadata version 9, MCAP, CDR) from a thread of its own (ROS-free).

The recorder's subscription callbacks only queue ``(topic index, receive time, CDR bytes)``;
:class:`BagWriterThread` owns the ``rosbags`` writer and writes what is queued, in order, so
that a chunk flush or a slow disk never holds up the middleware's delivery. It stops writing
while the bag can still be closed when the disk fills up, and reports a failure instead of
dying with it. :func:`serialize_parameter_snapshot` makes a node's parameter values one
``rcl_interfaces/msg/ParameterEvent`` message (what ``aitsm_control.recording.bag_io`` reads
back as the snapshot).

Nothing here imports rclpy; the logger is anything with an ``error(str)`` method.
"""

import os
import queue
import threading
from datetime import datetime

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from aitsm_control.recording.bag_io import PARAMETER_EVENT_TYPE
from aitsm_control.recording.message_types import JAZZY_TYPESTORE

__all__ = ['BAG_VERSION', 'CLOSE_RESERVE_BYTES', 'SPACE_CHECK_BYTES', 'BagCreateError',
           'BagWriterThread', 'default_output_name', 'serialize_parameter_snapshot']

BAG_VERSION = 9
#: Free disk space the writer keeps for closing the bag: the pending chunk (the MCAP writer
#: flushes at 1 MiB), the summary and metadata.yaml, plus what is written between checks.
CLOSE_RESERVE_BYTES = 2**20 + 2**18
#: The free space is looked at after this many bytes written.
SPACE_CHECK_BYTES = 2**16

_NS_PER_S = 1_000_000_000


class BagCreateError(Exception):
    """The bag cannot be created; ``usage`` says whether the given output is at fault (it
    exists, or is not a valid bag path) rather than the system (an ``OSError``)."""

    def __init__(self, message, usage):
        super().__init__(message)
        self.usage = usage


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
    store = JAZZY_TYPESTORE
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
    BagCreateError
        If the directory exists or the writer refuses it (``usage``), or it cannot be
        created (an ``OSError``).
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
            raise BagCreateError(
                f'output {str(path)!r} already exists; not overwriting it '
                '(give a new directory name, or remove the old bag first)', usage=True)
        try:
            self._writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except WriterError as exc:
            raise BagCreateError(f'cannot create bag {str(path)!r}: {exc}', usage=True) from None
        except OSError as exc:
            raise BagCreateError(
                f'cannot create bag directory {str(path)!r}: {exc.strerror or exc}',
                usage=False) from None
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

    def put_batch(self, items):
        """Queue a list of ``(topic index, receive time, bytes)`` items, written in order.

        One queue operation, so the writer wakes once for all of them.
        """
        self._queue.put(items)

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
            if type(item) is list:   # a batch (put_batch): its length is the backlog
                self.peak_backlog = max(self.peak_backlog, len(item) + qsize())
                batch = item
            else:
                if items % 256 == 0:
                    # How far writing lags behind reception; sampled, as qsize is not free.
                    self.peak_backlog = max(self.peak_backlog, qsize())
                if len(item) != 3:
                    self._add_connection(*item[1:])
                    continue
                batch = (item,)
            for index, timestamp, data in batch:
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
