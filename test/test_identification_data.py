"""Joint data from real rosbag2 bags (MCAP and SQLite3): what is read, dropped and refused."""

import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from aitsm_control.control.state_layout import encode
from aitsm_control.identification.data import (
    IdentificationInputError,
    read_bag,
    write_joint_states_bag,
)
from aitsm_control.recording.message_types import JAZZY_TYPESTORE as STORE

JOINTS = ('joint1', 'joint2')
DT_NS = 1_000_000


def _signals(m, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(m) * 1e-3
    position = np.column_stack([0.3 * np.sin(2 * np.pi * 0.5 * t), 0.2 * np.cos(t)])
    velocity = np.gradient(position, 1e-3, axis=0)
    effort = rng.normal(size=(m, 2))
    return np.arange(m, dtype=np.int64) * DT_NS, position, velocity, effort


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_is_read_back_with_the_torque_of_the_next_message(tmp_path, storage):
    stamps, pos, vel, eff = _signals(3000)
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff, storage=storage,
                           start_ns=1_700_000_000_000_000_000)
    data = read_bag(tmp_path / 'b', JOINTS)
    assert data.dt == pytest.approx(1e-3) and len(data.segments) == 1 and not data.dropped
    seg = data.segments[0]
    # the effort of message k+1 is the torque applied after sample k
    np.testing.assert_array_equal(seg.q, pos[:-1])
    np.testing.assert_array_equal(seg.tau, eff[1:])
    np.testing.assert_array_equal(seg.velocity, vel[:-1])
    np.testing.assert_allclose(seg.t, np.arange(2999) * 1e-3, atol=1e-9)


def test_joints_are_matched_by_name_in_any_namespace(tmp_path):
    stamps, pos, vel, eff = _signals(2000)
    names = ('gripper', 'joint2', 'joint1')
    three = lambda a: np.column_stack([np.full(len(a), 9.0), a[:, 1], a[:, 0]])  # noqa: E731
    write_joint_states_bag(tmp_path / 'b', stamps, names, three(pos), three(vel), three(eff),
                           topic='/arm1/joint_states')
    seg = read_bag(tmp_path / 'b', JOINTS).segments[0]
    np.testing.assert_array_equal(seg.q, pos[:-1])
    np.testing.assert_array_equal(seg.tau, eff[1:])


def _two_topic_bag(path):
    stamps, pos, vel, eff = _signals(1500)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        types = STORE.types
        for topic, offset in (('/a/joint_states', 0.0), ('/b/joint_states', 1.0)):
            conn = writer.add_connection(topic, 'sensor_msgs/msg/JointState', typestore=STORE)
            for k, ns in enumerate(stamps):
                msg = types['sensor_msgs/msg/JointState'](
                    header=types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=int(ns)),
                        frame_id=''),
                    name=list(JOINTS), position=pos[k] + offset, velocity=vel[k],
                    effort=eff[k])
                writer.write(conn, int(ns), STORE.serialize_cdr(msg,
                                                                'sensor_msgs/msg/JointState'))
    return pos


def test_several_joint_states_topics_need_topic(tmp_path):
    pos = _two_topic_bag(tmp_path / 'b')
    with pytest.raises(IdentificationInputError, match='several joint_states.*--topic'):
        read_bag(tmp_path / 'b', JOINTS)
    seg = read_bag(tmp_path / 'b', JOINTS, topic='/b/joint_states').segments[0]
    np.testing.assert_array_equal(seg.q, pos[:-1] + 1.0)
    with pytest.raises(IdentificationInputError, match="no topic 'nope'.*/a/joint_states"):
        read_bag(tmp_path / 'b', JOINTS, topic='nope')


def test_a_bag_without_joint_states_is_refused_naming_what_it_has(tmp_path):
    stamps, pos, vel, eff = _signals(1500)
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff, topic='/commands')
    with pytest.raises(IdentificationInputError, match=r'no joint_states topic.*/commands'):
        read_bag(tmp_path / 'b', JOINTS)


def test_missing_joints_are_refused_naming_them(tmp_path):
    stamps, pos, vel, eff = _signals(1500)
    write_joint_states_bag(tmp_path / 'b', stamps, ('shoulder', 'elbow'), pos, vel, eff)
    with pytest.raises(IdentificationInputError, match=r"joint1.*not in.*'shoulder'"):
        read_bag(tmp_path / 'b', JOINTS)


@pytest.mark.parametrize('field, words', [('effort', 'effort is empty'),
                                          ('velocity', 'velocity is empty')])
def test_empty_effort_or_velocity_is_refused(tmp_path, field, words):
    stamps, pos, vel, eff = _signals(1500)
    arrays = {'velocity': vel, 'effort': eff}
    arrays[field] = np.empty((1500, 0))
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, arrays['velocity'],
                           arrays['effort'])
    with pytest.raises(IdentificationInputError, match=words):
        read_bag(tmp_path / 'b', JOINTS)


def test_non_finite_samples_are_dropped_counted_and_split_the_data(tmp_path):
    stamps, pos, vel, eff = _signals(5000)
    pos[2000, 1] = math.nan
    eff[2001, 0] = math.inf
    vel[3500, 0] = -math.inf
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff)
    data = read_bag(tmp_path / 'b', JOINTS)
    assert data.dropped == {'non_finite': 3}
    assert any('3 (non finite)' in note for note in data.notes)
    # three stretches: [0, 2000), [2002, 3500), [3501, 5000), each losing its last sample
    assert [len(s) for s in data.segments] == [1999, 1497, 1498]
    for seg in data.segments:
        assert np.all(np.isfinite(seg.q)) and np.all(np.isfinite(seg.tau))
    np.testing.assert_array_equal(data.segments[1].q[0], pos[2002])


def test_a_gap_in_the_stamps_is_refused_unless_allowed(tmp_path):
    stamps, pos, vel, eff = _signals(4000)
    stamps[2500:] += 7 * DT_NS          # seven samples missing after 2.5 s: an 8 ms step
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff)
    with pytest.raises(IdentificationInputError, match=r'gap.*8\.000 ms after 2\.499 s.*'
                                                      r'--allow-gaps'):
        read_bag(tmp_path / 'b', JOINTS)
    data = read_bag(tmp_path / 'b', JOINTS, allow_gaps=True)
    assert [len(s) for s in data.segments] == [2499, 1499]


def test_stamps_that_go_backwards_are_refused_and_repeated_ones_dropped(tmp_path):
    stamps, pos, vel, eff = _signals(3000)
    # message 999 sent twice: the second is dropped and counted
    twice = [np.insert(a, 1000, a[999], axis=0) for a in (stamps, pos, vel, eff)]
    write_joint_states_bag(tmp_path / 'rep', *twice[:1], JOINTS, *twice[1:])
    data = read_bag(tmp_path / 'rep', JOINTS)
    assert data.dropped == {'repeated_stamp': 1} and len(data.segments) == 1
    np.testing.assert_array_equal(data.segments[0].q, pos[:-1])
    received = stamps.copy()
    stamps[2000] = stamps[10]           # received in order, stamped 1.99 s too early
    write_joint_states_bag(tmp_path / 'back', stamps, JOINTS, pos, vel, eff,
                           receive_ns=received)
    with pytest.raises(IdentificationInputError, match='stamps go backwards at sample 2000'):
        read_bag(tmp_path / 'back', JOINTS)


def test_too_little_data_is_refused(tmp_path):
    stamps, pos, vel, eff = _signals(600)
    write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff)
    with pytest.raises(IdentificationInputError, match='too little data'):
        read_bag(tmp_path / 'b', JOINTS)


def test_unreadable_and_truncated_bags_are_refused(tmp_path):
    with pytest.raises(IdentificationInputError, match='no metadata.yaml'):
        read_bag(tmp_path, JOINTS)
    stamps, pos, vel, eff = _signals(20000)
    bag = write_joint_states_bag(tmp_path / 'b', stamps, JOINTS, pos, vel, eff)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])   # the file cut in the middle
    with pytest.raises(IdentificationInputError, match='unreadable bag'):
        read_bag(bag, JOINTS)
    (bag / 'metadata.yaml').write_text('not: [a, bag')
    with pytest.raises(IdentificationInputError, match='unreadable bag'):
        read_bag(bag, JOINTS)


def test_controller_state_bags_give_q_and_the_command_of_the_same_tick(tmp_path):
    # What trial --mode lockstep records by default: controller/state, no joint_states.
    m = 2000
    q = np.column_stack([np.sin(np.arange(m) * 1e-3), np.cos(np.arange(m) * 1e-3)])
    tau = np.column_stack([np.arange(m) * 0.01, -np.arange(m) * 0.02])
    types = STORE.types
    with Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/run_1/controller/state', 'std_msgs/msg/Float64MultiArray',
                                     typestore=STORE)
        for k in range(m):
            data, dims = encode({'t': k * 1e-3, 'stamp': 5.0 + k * 1e-3, 'q': q[k],
                                 'tau': tau[k]}, JOINTS)
            msg = types['std_msgs/msg/Float64MultiArray'](
                layout=types['std_msgs/msg/MultiArrayLayout'](
                    dim=[types['std_msgs/msg/MultiArrayDimension'](label=label, size=size,
                                                                   stride=stride)
                         for label, size, stride in dims], data_offset=0),
                data=data.copy())
            writer.write(conn, k, STORE.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray'))
    data = read_bag(tmp_path / 'b', JOINTS)
    seg = data.segments[0]
    assert seg.velocity is None and data.dt == pytest.approx(1e-3)
    np.testing.assert_array_equal(seg.q, q)
    np.testing.assert_array_equal(seg.tau, tau)
    with pytest.raises(IdentificationInputError, match=r"joints \['joint3'\] are not in it"):
        read_bag(tmp_path / 'b', ('joint1', 'joint3'))
