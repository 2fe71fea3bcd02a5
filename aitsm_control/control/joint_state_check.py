"""Checking JointState and JointTrajectory messages before they reach the law (ROS-free).

A driver's ``sensor_msgs/JointState`` may list more joints than the controller drives, in any
order. :class:`JointStateSelector` picks the controlled joints by name and refuses a message
that would feed the law garbage:

- it lists far more names than the controller drives (more than ``max_names``, by default
  :func:`default_max_names`): checked first, on the length alone, so that a flood of
  huge messages costs a comparison each. :func:`joint_state_name_count` reads the count
  from the serialized message, before it is deserialized (a raw subscription);
- a controlled joint is missing;
- a name appears twice;
- ``position`` does not have one entry per name, or ``velocity`` / ``effort`` are neither
  empty nor one per name (the JointState rule: all arrays the same size, or empty);
- a position of a controlled joint is NaN or infinite.

The law uses the positions only; velocity and effort values are not checked.
:meth:`JointStateSelector.effort` gives the controlled joints' efforts (the torque being
applied), which the controller uses to start the law without a bump.

>>> sel = JointStateSelector(['joint1', 'joint2'])
>>> sel.select(['joint2', 'gripper', 'joint1'], [0.2, 9.0, 0.1], [], [])
array([0.1, 0.2])
>>> sel.check(['joint1'], [0.1], [], [])
(None, "missing joint(s) 'joint2' (message has 'joint1')")

:func:`trajectory_point` does the same for the first point of a ``JointTrajectory`` sent to
``controller/reference``.
"""

import math
import struct

import numpy as np
from numba import njit


def default_max_names(n_joints):
    """Most names a JointState may list for a controller of ``n_joints`` joints.

    ``max(256, 8 n)``: a whole humanoid with hands (some 70 joints) passes, a message of
    thousands of names does not (10 000 names take about 1.1 ms to deserialize in rclpy,
    longer than the 1 ms tick).
    """
    return max(256, 8 * int(n_joints))


def joint_state_name_count(data):
    """Number of names of a CDR-serialized ``sensor_msgs/JointState``, from its first bytes.

    Reads the encapsulation header, the ``header`` (stamp, ``frame_id``) and the length of
    the ``name`` sequence: a few bytes, whatever the message's size, so a raw subscription
    can drop an oversized message before deserializing it.

    Parameters
    ----------
    data : bytes-like
        The serialized message (plain CDR, little or big endian).

    Returns
    -------
    int or None
        The count, or None if ``data`` is too short or not plain CDR.
    """
    if len(data) < 20 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = '<' if data[1] == 1 else '>'
    # After the 4-byte encapsulation: stamp (int32 sec, uint32 nanosec), frame_id (uint32
    # length with its terminating NUL, then the bytes), then name's uint32 count, aligned
    # to 4 from the start of the payload.
    (frame_len,) = struct.unpack_from(order + 'I', data, 12)
    offset = 4 + ((12 + frame_len + 3) & ~3)
    if offset + 4 > len(data):
        return None
    return struct.unpack_from(order + 'I', data, offset)[0]


class JointStateRejected(ValueError):
    """A JointState that must not reach the law; the message says why."""


@njit(cache=True)
def _gather(values, index, out):
    """``out[i] = values[index[i]]``; returns whether every gathered value is finite.

    One compiled call instead of numpy's fancy indexing and ``all(isfinite)``, which cost
    some microseconds each on two values (the check runs for every JointState).
    """
    finite = True
    for i in range(index.shape[0]):
        v = values[index[i]]
        out[i] = v
        if not math.isfinite(v):
            finite = False
    return finite


class JointStateSelector:
    """Pick the controlled joints' positions out of JointState arrays.

    Parameters
    ----------
    joint_names : sequence of str
        Controlled joints, in the law's order.
    max_names : int, optional
        Most names a message may have; default :func:`default_max_names`.

    Notes
    -----
    The name-to-index map of the last accepted ``name`` list is cached: a driver sends the
    same names every time, so the per-message cost is a comparison and a gather.
    """

    def __init__(self, joint_names, max_names=None):
        self.joint_names = tuple(joint_names)
        if not self.joint_names or len(set(self.joint_names)) != len(self.joint_names):
            raise ValueError(f'joint_names {list(self.joint_names)!r}: expected distinct names')
        n = len(self.joint_names)
        self.max_names = default_max_names(n) if max_names is None else int(max_names)
        if self.max_names < n:
            raise ValueError(f'max_names = {max_names!r}: must be at least the number of '
                             f'controlled joints ({n})')
        self._cached_names = None
        self._cached_index = None

    def _index(self, names):
        names = tuple(names)
        if names == self._cached_names:
            return self._cached_index
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise JointStateRejected(f'duplicated joint name(s) {_quoted(dup)}')
        where = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.joint_names if n not in where]
        if missing:
            raise JointStateRejected(f'missing joint(s) {_quoted(missing)} (message has '
                                     f'{_quoted(names) or "no names"})')
        index = np.array([where[n] for n in self.joint_names], dtype=np.intp)
        self._cached_names, self._cached_index = names, index
        return index

    def select(self, names, position, velocity=(), effort=()):
        """Positions of the controlled joints, in ``joint_names`` order.

        Parameters
        ----------
        names : sequence of str
        position, velocity, effort : sequence of float
            The JointState arrays (``velocity`` and ``effort`` may be empty).

        Returns
        -------
        (n,) ndarray [rad]

        Raises
        ------
        JointStateRejected
            Saying which rule the message breaks.
        """
        n_names = len(names)
        if n_names > self.max_names:
            raise JointStateRejected(self._too_many(n_names))
        if len(position) != n_names:
            raise JointStateRejected(f'position has {len(position)} entries for {n_names} '
                                     'names')
        for label, arr in (('velocity', velocity), ('effort', effort)):
            if len(arr) not in (0, n_names):
                raise JointStateRejected(f'{label} has {len(arr)} entries for {n_names} names '
                                         '(must be empty or one per name)')
        index = self._index(names)
        q = np.empty(index.shape[0])
        if not _gather(np.asarray(position, dtype=np.float64), index, q):
            bad = [f'{n}={v!r}' for n, v in zip(self.joint_names, q.tolist(), strict=True)
                   if not math.isfinite(v)]
            raise JointStateRejected(f'non-finite position {", ".join(bad)}')
        return q

    def _too_many(self, n_names):
        return (f'{n_names} names, more than max_names {self.max_names} for '
                f'{len(self.joint_names)} controlled joints: dropped unread')

    def check_serialized(self, data):
        """Why a serialized JointState must be dropped before it is deserialized, or None.

        Parameters
        ----------
        data : bytes-like
            The CDR bytes of a ``sensor_msgs/JointState`` (a raw subscription's message).

        Returns
        -------
        str or None
            A reason for a message with more than ``max_names`` names or one that is not
            plain CDR; None if it may be deserialized.
        """
        count = joint_state_name_count(data)
        if count is None:
            return f'not a CDR JointState ({len(data)} bytes)'
        if count > self.max_names:
            return self._too_many(count)
        return None

    def effort(self, names, effort):
        """Efforts of the controlled joints from a message :meth:`select` accepted.

        Parameters
        ----------
        names, effort : sequence
            The JointState's ``name`` and ``effort``.

        Returns
        -------
        (n,) ndarray [N m] or None
            ``None`` if ``effort`` is empty or a controlled joint's value is not finite.
        """
        if len(effort) == 0:
            return None
        index = self._index(names)
        tau = np.empty(index.shape[0])
        return tau if _gather(np.asarray(effort, dtype=np.float64), index, tau) else None

    def check(self, names, position, velocity=(), effort=()):
        """Like :meth:`select`, but returns ``(q, None)`` or ``(None, reason)``."""
        try:
            return self.select(names, position, velocity, effort), None
        except JointStateRejected as exc:
            return None, str(exc)


def trajectory_point(joint_names, names, positions, velocities=(), accelerations=()):
    """Reference of the controlled joints from one ``JointTrajectoryPoint``.

    Parameters
    ----------
    joint_names : sequence of str
        Controlled joints, in the law's order.
    names : sequence of str
        ``JointTrajectory.joint_names``.
    positions, velocities, accelerations : sequence of float
        The point's arrays; ``velocities`` and ``accelerations`` may be empty (then 0).

    Returns
    -------
    qd, dqd, ddqd : (n,) ndarray [rad, rad/s, rad/s^2]

    Raises
    ------
    JointStateRejected
        For a missing or duplicated joint, arrays of the wrong length or non-finite values.
    """
    names = tuple(names)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise JointStateRejected(f'duplicated joint name(s) {_quoted(dup)}')
    where = {n: i for i, n in enumerate(names)}
    missing = [n for n in joint_names if n not in where]
    if missing:
        raise JointStateRejected(f'missing joint(s) {_quoted(missing)} (message has '
                                 f'{_quoted(names) or "no names"})')
    index = np.array([where[n] for n in joint_names], dtype=np.intp)
    out = []
    for label, arr, optional in (('positions', positions, False),
                                 ('velocities', velocities, True),
                                 ('accelerations', accelerations, True)):
        if optional and len(arr) == 0:
            out.append(np.zeros(len(index)))
            continue
        if len(arr) != len(names):
            raise JointStateRejected(f'{label} has {len(arr)} entries for {len(names)} joint '
                                     'names' + (' (must be empty or one per name)'
                                                if optional else ''))
        x = np.asarray(arr, dtype=float)[index]
        if not np.all(np.isfinite(x)):
            raise JointStateRejected(f'non-finite {label} {x.tolist()!r}')
        out.append(x)
    return tuple(out)


def _quoted(names):
    return ', '.join(repr(n) for n in names)
