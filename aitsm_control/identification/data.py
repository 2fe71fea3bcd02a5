"""Joint data for identification: read from rosbag2 bags, written for fixtures and trials.

What a bag must hold, in any namespace: ``sensor_msgs/msg/JointState`` on a topic named
``joint_states`` (or the one given), with ``position`` [rad], ``velocity`` [rad/s] and
``effort`` [N m] for the arm's joints, by name. The effort of a message is the torque
applied during the sample period that ends at its stamp, as the driver contract says and
the simulator does; so the torque that moves the arm from sample k to sample k+1 is the
effort of message k+1. That is all identification needs: a bag of ``joint_states`` alone, as
``ros2 bag record joint_states`` makes on a robot, or one of ``trial``'s bags (which record
``joint_states`` beside the controller's topics). A bag with the controller's
``controller/state`` and no ``joint_states`` (``trial --record state``) works too: its ``q``
row is the measured position and its ``tau`` row the command, applied from that tick on.
The messages are cut out of their serialized bytes
(:class:`aitsm_control.recording.joint_state_cdr.JointStateDecoder`), not decoded one by one.

Samples are taken by their ``header.stamp`` (the driver's clock), not the bag's receive
time. What is dropped, and counted: samples with a non-finite value of a used joint,
samples without the joints or with empty arrays among others that have them, and repeated
stamps. What is refused (:class:`IdentificationInputError`, exit status 2 in the CLI): a bag
that cannot be read, no such topic, the joints not in it, effort or velocity empty in
every message, stamps that go backwards, and a gap in the stamps (unless allowed: then the
stretches on either side are used as separate segments).

Bags are read and written with the pure-Python ``rosbags`` library (MCAP or SQLite3
storage), so no ROS installation is needed.

This module never imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from aitsm_control.control.state_layout import decode_state
from aitsm_control.recording import bag_io
from aitsm_control.recording.joint_state_cdr import JointStateDecoder
from aitsm_control.recording.message_types import JAZZY_TYPESTORE as _STORE

__all__ = [
    'IdentificationInputError',
    'JointData',
    'Segment',
    'JOINT_STATE_TYPE',
    'STATE_TYPE',
    'read_bag',
    'joint_states_from_record',
    'write_joint_states_bag',
    'write_run_bag',
]

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
STATE_TYPE = 'std_msgs/msg/Float64MultiArray'
#: A step between two stamps longer than this many nominal periods is a gap.
GAP_FACTOR = 1.5
#: Segments shorter than this are not used [s]: the zero-phase filters need room.
MIN_SEGMENT_S = 1.0


class IdentificationInputError(ValueError):
    """Input identification cannot use; the message names the input and the rule."""


@dataclass
class Segment:
    """One contiguous stretch of uniformly sampled joint data.

    Attributes
    ----------
    t : (m,) ndarray [s]
        Sample times (stamps), uniformly spaced by the data's period.
    q : (m, n) ndarray [rad]
        Measured joint positions at ``t``.
    tau : (m, n) ndarray [N m]
        Torque applied from ``t[k]`` to ``t[k] + dt``.
    velocity : (m, n) ndarray or None [rad/s]
        The velocity the driver reported at ``t`` (None from controller/state).
    source : str
        Bag and topic it came from.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    velocity: np.ndarray | None
    source: str

    def __len__(self):
        return int(self.t.shape[0])

    @property
    def duration_s(self):
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def part(self, start, stop):
        """Samples ``start:stop`` as a new segment."""
        v = None if self.velocity is None else self.velocity[start:stop]
        return Segment(self.t[start:stop], self.q[start:stop], self.tau[start:stop], v,
                       self.source)


@dataclass
class JointData:
    """Joint data from one or more bags.

    Attributes
    ----------
    segments : list of Segment
    joint_names : tuple of str
    dt : float [s]
        Sample period (median step of the stamps).
    dropped : dict of str to int
        Samples dropped, by reason.
    notes : list of str
        What was done to the data, in words (for the report).
    sources : list of str
    """

    segments: list
    joint_names: tuple
    dt: float
    dropped: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    sources: list = field(default_factory=list)

    @property
    def n_samples(self):
        return int(sum(len(s) for s in self.segments))

    @property
    def duration_s(self):
        return float(sum(s.duration_s for s in self.segments))

    def merged(self, other):
        """Both data sets' segments in one (same joints; periods within 1e-6)."""
        if tuple(other.joint_names) != tuple(self.joint_names):
            raise IdentificationInputError(
                f'{", ".join(other.sources)}: joints {list(other.joint_names)} differ from '
                f'{list(self.joint_names)} of {", ".join(self.sources)}')
        if abs(other.dt - self.dt) > 1e-6 * self.dt:
            raise IdentificationInputError(
                f'{", ".join(other.sources)}: sample period {other.dt * 1e3:.4g} ms differs '
                f'from {self.dt * 1e3:.4g} ms of {", ".join(self.sources)}; identify bags '
                'of one rate together')
        dropped = dict(self.dropped)
        for key, value in other.dropped.items():
            dropped[key] = dropped.get(key, 0) + value
        return JointData(self.segments + other.segments, self.joint_names, self.dt, dropped,
                         self.notes + other.notes, self.sources + other.sources)


def _topic_matches(name, wanted):
    wanted = wanted.strip()
    return name == wanted or name == '/' + wanted.lstrip('/')


def _choose_topic(bag, path, topic):
    """(topic name, kind) with kind 'joint_state' or 'state'."""
    topics = bag.topics
    listing = ', '.join(f'{name} ({t.msgtype})' for name, t in topics.items()) or 'no topics'
    if topic is not None:
        found = [name for name in topics if _topic_matches(name, topic)]
        if not found:
            raise IdentificationInputError(f'{path}: no topic {topic!r} in the bag; it has: '
                                           f'{listing}')
        name = found[0]
        kind = topics[name].msgtype
        if kind == JOINT_STATE_TYPE:
            return name, 'joint_state'
        if kind == STATE_TYPE and name.endswith('controller/state'):
            return name, 'state'
        raise IdentificationInputError(
            f'{path}: topic {name} is {kind}; identify reads {JOINT_STATE_TYPE} (or the '
            f"controller's controller/state, {STATE_TYPE})")
    joint_states = [n for n, t in topics.items()
                    if t.msgtype == JOINT_STATE_TYPE and n.rsplit('/', 1)[-1] == 'joint_states']
    if len(joint_states) > 1:
        raise IdentificationInputError(f'{path}: several joint_states topics '
                                       f'({", ".join(joint_states)}); pick one with --topic')
    if joint_states:
        if topics[joint_states[0]].message_count == 0:
            raise IdentificationInputError(f'{path}: {joint_states[0]} holds no message')
        return joint_states[0], 'joint_state'
    states = [n for n, t in topics.items()
              if t.msgtype == STATE_TYPE and n.endswith('/controller/state')]
    if len(states) > 1:
        raise IdentificationInputError(f'{path}: several controller/state topics '
                                       f'({", ".join(states)}); pick one with --topic')
    if states:
        return states[0], 'state'
    raise IdentificationInputError(
        f'{path}: no joint_states topic ({JOINT_STATE_TYPE}, any namespace) and no '
        f'controller/state in the bag; it has: {listing}. Record joint_states with position, '
        'velocity and effort, or name the topic with --topic')


def _read_joint_states(bag, path, topic, joint_names):
    """Arrays of stamps [ns], position, velocity, effort (m, n) and the drop counts."""
    stamps, pos, vel, eff = [], [], [], []
    dropped = {'no_joints': 0, 'empty_velocity': 0, 'empty_effort': 0, 'non_finite': 0}
    seen_names, index, last_names = None, None, []
    n = len(joint_names)
    decoder = JointStateDecoder(bag.deserialize)
    for _, raw in bag.raw_messages(topic):
        stamp_ns, names, position, velocity, effort = decoder.decode(raw)
        names = list(names)
        if names != seen_names:
            seen_names = names
            lookup = {name: i for i, name in enumerate(names)}
            index = ([lookup[j] for j in joint_names]
                     if all(j in lookup for j in joint_names) else None)
        if index is None:
            dropped['no_joints'] += 1
            last_names = names
            continue
        p, v, e = position, velocity, effort
        if v.shape[0] != len(names):
            dropped['empty_velocity'] += 1
            continue
        if e.shape[0] != len(names) or p.shape[0] != len(names):
            dropped['empty_effort'] += 1
            continue
        stamps.append(stamp_ns)
        pos.append(p[index])
        vel.append(v[index])
        eff.append(e[index])
    total = len(stamps) + sum(dropped.values())
    if not stamps:
        if dropped['no_joints'] == total:
            raise IdentificationInputError(
                f'{path}: {topic}: joints {list(joint_names)} are not in its messages (they '
                f"name {last_names!r}); give the arm's joint names in the --init file "
                '(joint_names)')
        if dropped['empty_velocity']:
            raise IdentificationInputError(
                f'{path}: {topic}: velocity is empty in every message with the joints; '
                'identify needs position, velocity and effort per joint (driver contract)')
        raise IdentificationInputError(
            f'{path}: {topic}: effort is empty in every message with the joints; identify '
            'needs the torque applied (effort) per joint')
    arrays = (np.asarray(stamps, dtype=np.int64), np.array(pos).reshape(-1, n),
              np.array(vel).reshape(-1, n), np.array(eff).reshape(-1, n))
    return arrays, dropped


def _read_states(bag, path, topic, joint_names):
    """Stamps [ns], q, tau (m, n) from controller/state."""
    rows, labels = [], None
    for _, msg in bag.messages(topic):
        these = [d.label for d in msg.layout.dim]
        if labels is None:
            labels = these
        elif these != labels:
            raise IdentificationInputError(f'{path}: {topic}: the state layout changes within '
                                           'the bag')
        rows.append(np.asarray(msg.data, dtype=float))
    if not rows:
        raise IdentificationInputError(f'{path}: {topic} holds no message')
    try:
        state = decode_state(np.stack(rows), labels)
    except ValueError as exc:
        raise IdentificationInputError(f'{path}: {topic}: {exc}') from None
    joints = labels[1].split('=', 1)[1].split(',')
    missing = [j for j in joint_names if j not in joints]
    if missing:
        raise IdentificationInputError(f'{path}: {topic}: joints {missing} are not in it '
                                       f'(it has {joints})')
    for name in ('stamp', 'q', 'tau'):
        if name not in state:
            raise IdentificationInputError(f'{path}: {topic}: no {name!r} row')
    index = [joints.index(j) for j in joint_names]
    stamps = np.round(state['stamp'][:, 0] * 1e9).astype(np.int64)
    return stamps, state['q'][:, index], state['tau'][:, index]


def read_bag(path, joint_names, topic=None, allow_gaps=False):
    """Read the joint data of one bag.

    Parameters
    ----------
    path : str or Path
        Bag directory (``metadata.yaml`` and an MCAP or SQLite3 file).
    joint_names : sequence of str
        The arm's joints, in the model's order.
    topic : str, optional
        The JointState (or controller/state) topic; default: the one topic named
        ``joint_states``, else the one ``controller/state``.
    allow_gaps : bool
        Use the stretches on either side of a gap in the stamps as separate segments,
        instead of refusing the bag.

    Returns
    -------
    JointData

    Raises
    ------
    IdentificationInputError
        See the module docstring; the message names the bag, the topic and the rule.
    """
    path = Path(path)
    joint_names = tuple(joint_names)
    try:
        with bag_io.open_bag(path) as bag:
            name, kind = _choose_topic(bag, path, topic)
            if kind == 'joint_state':
                (stamps, q, velocity, effort), dropped = _read_joint_states(
                    bag, path, name, joint_names)
            else:
                stamps, q, effort = _read_states(bag, path, name, joint_names)
                velocity, dropped = None, {}
    except IdentificationInputError:
        raise
    except bag_io.BagError as exc:
        raise IdentificationInputError(f'{path}: unreadable bag: {exc}') from None
    except Exception as exc:  # noqa: BLE001 - any failure inside the storage reader
        raise IdentificationInputError(
            f'{path}: unreadable bag (truncated or corrupt?): {type(exc).__name__}: '
            f'{exc}') from None
    source = f'{path} {name}'
    return _segments(source, kind, stamps, q, velocity, effort, joint_names, dropped,
                     allow_gaps)


def _segments(source, kind, stamps, q, velocity, effort, joint_names, dropped, allow_gaps):
    notes = []
    if stamps.size < 3:
        raise IdentificationInputError(f'{source}: {stamps.size} usable sample(s); too few '
                                       'to identify anything')
    steps = np.diff(stamps)
    back = np.flatnonzero(steps < 0)
    if back.size:
        k = int(back[0]) + 1
        raise IdentificationInputError(
            f'{source}: stamps go backwards at sample {k} ({stamps[k - 1] * 1e-9:.6f} s then '
            f'{stamps[k] * 1e-9:.6f} s); samples must be in stamp order')
    repeated = np.concatenate([[False], steps == 0])
    if np.any(repeated):
        dropped['repeated_stamp'] = int(repeated.sum())
    keep = ~repeated
    stamps, q, effort = stamps[keep], q[keep], effort[keep]
    velocity = None if velocity is None else velocity[keep]
    steps = np.diff(stamps)
    period_ns = float(np.median(steps))
    if not period_ns > 0:
        raise IdentificationInputError(f'{source}: cannot tell the sample period from the '
                                       'stamps')
    gaps = np.flatnonzero(steps > GAP_FACTOR * period_ns)
    if gaps.size and not allow_gaps:
        k = int(gaps[0])
        raise IdentificationInputError(
            f'{source}: a gap in the stamps of {steps[k] * 1e-6:.3f} ms after '
            f'{(stamps[k] - stamps[0]) * 1e-9:.3f} s (period {period_ns * 1e-6:.3f} ms; '
            f'{gaps.size} gap(s) in all): samples are missing. Pass --allow-gaps to fit the '
            'stretches between gaps separately')
    if gaps.size:
        notes.append(f'{source}: {gaps.size} gap(s) in the stamps: the stretches between '
                     'them are used as separate segments')
    # Non-finite values of the used joints: the sample is dropped and the data split there.
    finite = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(effort), axis=1)
    if velocity is not None:
        finite &= np.all(np.isfinite(velocity), axis=1)
    if not np.all(finite):
        dropped['non_finite'] = dropped.get('non_finite', 0) + int((~finite).sum())
    breaks = np.zeros(stamps.size, dtype=bool)
    breaks[gaps + 1] = True
    segments, start = [], None
    for i in range(stamps.size):
        if not finite[i]:
            if start is not None:
                segments.append((start, i))
            start = None
        elif start is None:
            start = i
        elif breaks[i]:
            segments.append((start, i))
            start = i
    if start is not None:
        segments.append((start, stamps.size))
    t_all = (stamps - stamps[0]) * 1e-9
    out = []
    short = 0
    for a, b in segments:
        if kind == 'joint_state':
            # The torque applied after sample k is the effort of message k + 1.
            if b - a < 2:
                continue
            t, qq, tau = t_all[a:b - 1], q[a:b - 1], effort[a + 1:b]
            vv = velocity[a:b - 1]
        else:
            t, qq, tau, vv = t_all[a:b], q[a:b], effort[a:b], None
        if t.size * period_ns * 1e-9 < MIN_SEGMENT_S:
            short += t.size
            continue
        out.append(Segment(t, qq.copy(), tau.copy(), None if vv is None else vv.copy(),
                           source))
    if short:
        dropped['short_segment'] = dropped.get('short_segment', 0) + short
        notes.append(f'{source}: {short} sample(s) in stretches shorter than '
                     f'{MIN_SEGMENT_S:g} s not used')
    if not out:
        raise IdentificationInputError(
            f'{source}: no stretch of at least {MIN_SEGMENT_S:g} s of valid samples; too '
            'little data to identify anything')
    counted = {k: v for k, v in dropped.items() if v}
    if counted:
        notes.append(f'{source}: dropped ' + ', '.join(f'{v} ({k.replace("_", " ")})'
                                                       for k, v in counted.items()))
    return JointData(out, tuple(joint_names), period_ns * 1e-9, counted, notes, [source])


def joint_states_from_record(record, hold_effort):
    """The JointState messages a driver would have published during an offline run.

    Follows the simulator's conventions: message k carries the measured position at tick
    k, the finite-difference velocity (0 in the first message) and, as effort, the torque
    applied during the tick before it (the drive's holding torque in the first message).

    Parameters
    ----------
    record : RunRecord
        From :func:`aitsm_control.trials.offline.run_offline` (series ``t``, ``q``,
        ``effort``; ``meta['dt']``).
    hold_effort : (n,) array_like [N m]
        Torque the drive applied before the first command.

    Returns
    -------
    stamps_ns : (m,) int64 ndarray
    position, velocity, effort : (m, n) ndarray
    """
    s = record.series
    dt = float(record.meta['dt'])
    q = np.asarray(s['q'], dtype=float)
    velocity = np.zeros_like(q)
    velocity[1:] = np.diff(q, axis=0) / dt
    effort = np.empty_like(q)
    effort[0] = np.asarray(hold_effort, dtype=float)
    effort[1:] = np.asarray(s['effort'], dtype=float)[:-1]
    stamps = np.round(np.asarray(s['t'], dtype=float) * 1e9).astype(np.int64)
    return stamps, q, velocity, effort


def write_joint_states_bag(path, stamps_ns, joint_names, position, velocity, effort,
                           topic='/joint_states', storage='mcap', start_ns=0, receive_ns=None):
    """Write JointState messages into a new rosbag2 bag.

    The package's conventions: metadata version 9, CDR, the Jazzy message definitions;
    each message stored with its stamp as the receive time.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; must not exist.
    stamps_ns : (m,) array_like of int [ns]
    joint_names : sequence of str
    position, velocity, effort : (m, n) array_like
        A row of NaN is written as such (to make bad input); ``velocity`` or ``effort`` of
        shape (m, 0) writes empty arrays.
    topic : str
    storage : {'mcap', 'sqlite3'}
    start_ns : int
        Added to every stamp (a clock that does not start at 0).
    receive_ns : (m,) array_like of int [ns], optional
        Receive times the bag stores (its order); default the stamps.

    Returns
    -------
    Path
    """
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}.get(storage)
    if plugin is None:
        raise ValueError(f'storage = {storage!r}: must be mcap or sqlite3')
    path = Path(path)
    types = _STORE.types
    joint_state, header, time_ = (types['sensor_msgs/msg/JointState'],
                                  types['std_msgs/msg/Header'],
                                  types['builtin_interfaces/msg/Time'])
    position, velocity, effort = (np.asarray(x, dtype=float) for x in (position, velocity,
                                                                        effort))
    names = [str(n) for n in joint_names]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connection = writer.add_connection(topic, JOINT_STATE_TYPE, typestore=_STORE)
        stamps = np.asarray(stamps_ns, dtype=np.int64) + int(start_ns)
        received = stamps if receive_ns is None else (np.asarray(receive_ns, dtype=np.int64)
                                                      + int(start_ns))
        for k, ns in enumerate(stamps.tolist()):
            sec, nanosec = divmod(ns, 1_000_000_000)
            msg = joint_state(header=header(stamp=time_(sec=sec, nanosec=nanosec), frame_id=''),
                              name=names, position=position[k], velocity=velocity[k],
                              effort=effort[k])
            writer.write(connection, int(received[k]),
                         _STORE.serialize_cdr(msg, JOINT_STATE_TYPE))
    return path


def write_run_bag(record, arm_params, path, storage='mcap'):
    """Write an offline run's joint_states into a new bag, as the simulator publishes them.

    Parameters
    ----------
    record : RunRecord
        Of :func:`aitsm_control.trials.offline.run_offline` on ``arm_params``.
    arm_params : ArmParams
        The simulated arm of the run (for the drive's holding torque before the first
        command).
    path : str or Path
        Bag directory to create; must not exist.
    storage : {'mcap', 'sqlite3'}

    Returns
    -------
    Path
    """
    from aitsm_control.plant import FlexibleJointArm

    arm = FlexibleJointArm(arm_params.replace(payload_kg=record.meta['payload_kg']))
    arm.reset()
    hold = arm.measure()[2]
    stamps, position, velocity, effort = joint_states_from_record(record, hold)
    return write_joint_states_bag(path, stamps, arm_params.joint_names, position, velocity,
                                  effort, storage=storage)
