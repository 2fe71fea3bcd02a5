"""control.joint_state_check: oversized JointStates are dropped on their length alone."""

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from aitsm_control.control.joint_state_check import (
    JointStateRejected,
    JointStateSelector,
    default_max_names,
    joint_state_name_count,
)


def _serialized(n_names, frame_id='base'):
    msg = JointState()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec = 12
    msg.name = [f'j{i}' for i in range(n_names)]
    msg.position = [0.0] * n_names
    return serialize_message(msg)


def test_default_max_names():
    assert default_max_names(2) == 256
    assert default_max_names(100) == 800


@pytest.mark.parametrize('frame_id', ['', 'a', 'ab', 'abc', 'abcd', 'base_link'])
@pytest.mark.parametrize('n_names', [0, 1, 2, 7, 10_000])
def test_name_count_is_read_from_the_serialized_message(frame_id, n_names):
    # The frame_id lengths cover every padding of the name sequence's length field.
    assert joint_state_name_count(_serialized(n_names, frame_id)) == n_names


def test_name_count_of_what_is_not_cdr():
    data = _serialized(3)
    assert joint_state_name_count(data[:10]) is None
    assert joint_state_name_count(b'\x00\x05' + data[2:]) is None   # not plain CDR
    assert joint_state_name_count(data[:16]) is None                # truncated


def test_selector_drops_far_too_many_names_first():
    sel = JointStateSelector(['joint1', 'joint2'])
    names = ['joint1', 'joint2'] + [f'x{i}' for i in range(9998)]
    # Checked before anything else: even arrays of the wrong length give this reason.
    with pytest.raises(JointStateRejected, match='10000 names, more than max_names 256 for 2 '
                                                 'controlled joints: dropped unread'):
        sel.select(names, [])
    # Up to max_names is fine, in any order.
    names = [f'x{i}' for i in range(254)] + ['joint2', 'joint1']
    q = sel.select(names, [0.0] * 254 + [2.0, 1.0])
    assert q.tolist() == [1.0, 2.0]


def test_check_serialized():
    sel = JointStateSelector(['j0', 'j1'], max_names=10)
    assert sel.check_serialized(_serialized(10)) is None
    assert sel.check_serialized(_serialized(11)) == ('11 names, more than max_names 10 for 2 '
                                                      'controlled joints: dropped unread')
    assert sel.check_serialized(b'\x01\x02') == 'not a CDR JointState (2 bytes)'
    with pytest.raises(ValueError, match='at least the number of controlled joints'):
        JointStateSelector(['a', 'b', 'c'], max_names=2)
