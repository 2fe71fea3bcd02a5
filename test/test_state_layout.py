"""The controller/state layout: encode and decode_state are inverse; labels describe it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aitsm_control.control.state_layout import (
    FIELD_INDEX,
    FIELD_UNITS,
    FIELDS,
    SCALAR_FIELDS,
    decode_state,
    encode,
    layout_dims,
    parse_labels,
)

# The order is the published contract (issue: "The controller and the simulator as ROS 2
# nodes"); changing it breaks recordings. Fields are only ever appended (issue 6 added
# fault .. tick): decode_state follows a recording's own labels, so older bags still decode.
CONTRACT = ('t', 'stamp', 'qd', 'dqd', 'ddqd', 'q', 'e', 'de', 's', 'theta', 'k_hat',
            'rho3_hat', 'w_hat', 'tau_raw', 'tau', 'period', 'compute', 'late_ticks',
            'fault', 'faults', 'dropped', 'limited', 'tick')

joint_lists = st.lists(st.text(alphabet='abcdefghijklmnopqrstuvwxyz_0123456789/', min_size=1,
                               max_size=8), min_size=1, max_size=6, unique=True)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def test_fields_are_the_contract():
    assert FIELDS == CONTRACT
    assert len(FIELD_UNITS) == len(FIELDS)
    assert [FIELD_INDEX[f] for f in FIELDS] == list(range(len(FIELDS)))
    assert set(SCALAR_FIELDS) <= set(FIELDS)


def test_dims():
    (f_label, f_size, f_stride), (j_label, j_size, j_stride) = layout_dims(['j1', 'j2'])
    assert f_label == 'fields=' + ','.join(CONTRACT)
    assert (f_size, f_stride) == (len(CONTRACT), 2 * len(CONTRACT))
    assert (j_label, j_size, j_stride) == ('joints=j1,j2', 2, 2)


@settings(max_examples=60, deadline=None)
@given(joints=joint_lists, data=st.data())
def test_round_trip(joints, data):
    n = len(joints)
    values = {}
    for name in FIELDS:
        if name in SCALAR_FIELDS:
            values[name] = data.draw(finite)
        else:
            values[name] = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    flat, dims = encode(values, joints)
    assert flat.shape == (len(FIELDS) * n,)
    # Row-major: field i, joint j at i*n + j, as the dims' strides say.
    assert flat[FIELD_INDEX['q'] * n + n - 1] == values['q'][-1]
    labels = [label for label, _, _ in dims]
    out = decode_state(list(flat), labels)
    assert set(out) == set(FIELDS)
    for name in FIELDS:
        expected = np.broadcast_to(values[name], (n,))
        np.testing.assert_array_equal(out[name], expected)
    assert parse_labels(labels) == (FIELDS, tuple(joints))


def test_missing_fields_are_zero_and_unknown_ones_refused():
    flat, dims = encode({'t': 1.5}, ['a'])
    out = decode_state(flat, [d[0] for d in dims])
    assert out['t'][0] == 1.5 and out['tau'][0] == 0.0
    with pytest.raises(KeyError):
        encode({'torque': 1.0}, ['a'])


def test_encode_reuses_a_buffer():
    buf = np.full((len(FIELDS), 2), 7.0)
    flat, _ = encode({'q': [1.0, 2.0]}, ['a', 'b'], out=buf)
    assert np.shares_memory(flat, buf)
    assert buf[FIELD_INDEX['q']].tolist() == [1.0, 2.0] and buf[0].tolist() == [0.0, 0.0]


def test_decode_a_stack_of_messages():
    joints = ['j1', 'j2']
    rows = [encode({'t': float(k), 'q': [k, -k]}, joints)[0] for k in range(5)]
    labels = [d[0] for d in layout_dims(joints)]
    out = decode_state(np.stack(rows), labels)
    assert out['t'].shape == (5, 2)
    np.testing.assert_array_equal(out['t'][:, 0], np.arange(5.0))
    np.testing.assert_array_equal(out['q'][:, 1], -np.arange(5.0))


class _Dim:
    def __init__(self, label):
        self.label = label


class _Layout:
    def __init__(self, labels):
        self.dim = [_Dim(label) for label in labels]


def test_decode_from_layout_objects():
    # An rclpy or rosbags MultiArrayLayout, or its dim list, is read through .label.
    joints = ['a', 'b']
    flat, dims = encode({'theta': [0.1, 0.2]}, joints)
    labels = [d[0] for d in dims]
    for layout in (_Layout(labels), _Layout(labels).dim):
        np.testing.assert_array_equal(decode_state(flat, layout)['theta'], [0.1, 0.2])


def test_decode_follows_the_labels_not_the_module():
    # A recording with another field list still decodes by its own labels.
    labels = ['fields=x,y', 'joints=j']
    out = decode_state([1.0, 2.0], labels)
    assert sorted(out) == ['x', 'y']
    assert out['x'].tolist() == [1.0] and out['y'].tolist() == [2.0]


@pytest.mark.parametrize('labels, data, phrase', [
    (['joints=a', 'fields=t'], [0.0], 'not a controller/state layout'),
    (['fields=t'], [0.0], 'not a controller/state layout'),
    (['fields=t,q', 'joints=a,b'], [0.0] * 3, 'expected (4,) or (m, 4)'),
])
def test_decode_errors(labels, data, phrase):
    with pytest.raises(ValueError) as info:
        decode_state(data, labels)
    assert phrase in str(info.value)


def test_names_with_commas_are_refused():
    with pytest.raises(ValueError, match='commas'):
        layout_dims(['a,b'])
    with pytest.raises(ValueError, match='empty'):
        layout_dims([])
