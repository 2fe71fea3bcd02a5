"""``sensor_msgs/msg/JointState`` straight from its CDR bytes, for reading long bags (ROS-free).

A bag of a 1 kHz run holds tens of thousands of JointState messages; decoding each one into
a message object costs far more than the few fields a report or a fit needs. A
:class:`JointStateDecoder` reads the stamp, the names and the three float64 arrays from the
serialized bytes (little-endian CDR, as every ROS 2 middleware writes it here) with one
slice per array. Messages of one publisher share a layout: the names are decoded once per
layout and compared as bytes after that. Anything else (big-endian data, a truncated or
malformed message) is decoded by the bag's own deserializer, and the first message of each
layout is decoded both ways and compared, so a wrong cut cannot go unnoticed.

This module never imports rclpy.
"""

import numpy as np

__all__ = ['JointStateDecoder', 'JointStateSample']

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'


class JointStateSample(tuple):
    """``(stamp_ns, names, position, velocity, effort)`` of one JointState.

    ``names`` is a tuple of str; the arrays are float64 (read-only views of the message
    bytes where they could be cut out, so copy before changing them).
    """

    __slots__ = ()

    def __new__(cls, stamp_ns, names, position, velocity, effort):
        return super().__new__(cls, (stamp_ns, names, position, velocity, effort))


def _u32(raw, pos):
    return int.from_bytes(raw[pos:pos + 4], 'little')


def _align(pos, n):
    """CDR alignment, relative to the end of the 4-byte encapsulation header."""
    return 4 + -(-(pos - 4) // n) * n


def _layout(raw):
    """Offsets of a little-endian JointState: (names_end, names, [(offset, count)] * 3).

    Returns None for anything this does not read.
    """
    if len(raw) < 16 or raw[:2] != b'\x00\x01':
        return None
    try:
        pos = 12                                   # stamp.sec, stamp.nanosec
        pos = _align(pos + 4 + _u32(raw, pos), 4)  # frame_id
        count = _u32(raw, pos)
        pos += 4
        names = []
        for _ in range(count):
            size = _u32(raw, pos)
            if size < 1 or pos + 4 + size > len(raw):
                return None
            names.append(raw[pos + 4:pos + 3 + size].decode())
            pos = _align(pos + 4 + size, 4)
        names_end = pos
        arrays = []
        for _ in range(3):
            pos = _align(pos, 4)
            count = _u32(raw, pos)
            pos += 4
            if count:
                pos = _align(pos, 8)
            if pos + 8 * count > len(raw):
                return None
            arrays.append((pos, count))
            pos += 8 * count
    except (IndexError, UnicodeDecodeError):
        return None
    return names_end, tuple(names), arrays


class JointStateDecoder:
    """Decode serialized JointState messages of one bag quickly (see the module docstring).

    Parameters
    ----------
    deserialize : callable
        ``deserialize(raw, msgtype)``: the bag's own decoder (e.g.
        :meth:`aitsm_control.recording.bag_io.Bag.deserialize`), used for the first message of
        each layout and for whatever the fast path does not read.
    """

    def __init__(self, deserialize):
        self._deserialize = deserialize
        self._layouts = {}   # message size -> list of (names bytes, names, arrays)

    def decode(self, raw):
        """One message's stamp, names and arrays.

        Parameters
        ----------
        raw : bytes or memoryview
            The CDR-serialized message.

        Returns
        -------
        JointStateSample
        """
        for prefix, names, arrays in self._layouts.get(len(raw), ()):
            if raw[12:12 + len(prefix)] == prefix:
                return self._cut(raw, names, arrays)
        layout = _layout(raw)
        msg = self._deserialize(raw, JOINT_STATE_TYPE)
        slow = JointStateSample(
            int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec),
            tuple(msg.name), *(np.asarray(a, dtype=float)
                               for a in (msg.position, msg.velocity, msg.effort)))
        if layout is None:
            return slow
        names_end, names, arrays = layout
        fast = self._cut(raw, names, arrays)
        if fast[:2] == slow[:2] and all(np.array_equal(a, b, equal_nan=True)
                                        for a, b in zip(fast[2:], slow[2:], strict=True)):
            self._layouts.setdefault(len(raw), []).append(
                (bytes(raw[12:names_end]), names, arrays))
        return slow

    @staticmethod
    def _cut(raw, names, arrays):
        stamp = (int.from_bytes(raw[4:8], 'little', signed=True) * 1_000_000_000
                 + _u32(raw, 8))
        return JointStateSample(stamp, names, *(np.frombuffer(raw, '<f8', count, offset)
                                                for offset, count in arrays))
