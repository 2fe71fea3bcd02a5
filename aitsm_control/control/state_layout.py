"""Layout of the ``controller/state`` topic: a fields x joints matrix in a Float64MultiArray.

The controller publishes one ``std_msgs/Float64MultiArray`` per tick. Its ``data`` is a
``len(FIELDS) x n_joints`` matrix stored row-major, and its ``layout.dim`` says so::

    dim[0]: label 'fields=t,stamp,qd,...'  size F  stride F*n
    dim[1]: label 'joints=joint1,joint2'   size n  stride n

so that a recording can be read back without this package (the labels name every row and
column). Rows that are not per joint (``t``, ``stamp``, ``period``, ``compute``,
``late_ticks``) repeat the same value in every joint column.

This module is ROS-free: :func:`decode_state` takes the ``data`` array and either the dim
labels or any layout object with ``.dim[i].label`` (an rclpy message, or one read from a bag
with ``rosbags``).

>>> data, dims = encode({'t': 0.5, 'q': [0.1, 0.2]}, ['joint1', 'joint2'])
>>> decode_state(data, [label for label, _, _ in dims])['q']
array([0.1, 0.2])
"""

import numpy as np

#: Rows of the state matrix, in order, with their units.
FIELD_UNITS = (
    ('t', 's', 'controller time since the law started (restarts at 0 on reset)'),
    ('stamp', 's', 'header.stamp of the JointState the tick used'),
    ('qd', 'rad', 'reference position'),
    ('dqd', 'rad/s', 'reference velocity'),
    ('ddqd', 'rad/s^2', 'reference acceleration'),
    ('q', 'rad', 'measured position'),
    ('e', 'rad', 'position error qd - q'),
    ('de', 'rad/s', 'velocity error dqd - dq'),
    ('s', 'rad/s', 'sliding variable (0 for a law without one: each law declares its rows)'),
    ('theta', '-', 'adaptive variable (0 for a law without one)'),
    ('k_hat', '1/s', 'manifold gain (the constant k1 for itsm; 0 for a law without one)'),
    ('rho3_hat', 'rad/s^2', 'switching gain (A_hat for itsm; 0 for a law without one)'),
    ('w_hat', 'N m', 'time-delay estimate of the lumped dynamics (0 for a law without one)'),
    ('tau_raw', 'N m', 'torque before the effort_limit clip'),
    ('tau', 'N m', 'torque commanded'),
    ('period', 's', 'measured tick period'),
    ('compute', 's', 'compute time of the control law'),
    ('late_ticks', '-', 'ticks later than 0.5 ms, counted since the law started'),
    ('fault', '-', 'fault code of this tick: 0 ok, 1 joint_states timeout (zero effort), '
     '2 non-finite torque (zero effort), 3 implausible or suspended joint_states (zero '
     'effort), 4 law state absurd (zero effort, law reset), 5 implausible reference '
     '(held); see aitsm_control.control.safety.FAULT_NAMES'),
    ('faults', '-', 'joint_states timeouts since the node started'),
    ('dropped', '-', 'JointStates dropped (invalid, or stamp not increasing) since start'),
    ('limited', '-', 'safety stage that changed the effort of this joint: 1 rate limit, '
     '2 position limit, 3 both'),
    ('tick', '-', 'index of this state message since the node started (gaps = lost messages)'),
)
FIELDS = tuple(name for name, _, _ in FIELD_UNITS)
FIELD_INDEX = {name: i for i, name in enumerate(FIELDS)}
#: Rows that hold one value for all joints.
SCALAR_FIELDS = ('t', 'stamp', 'period', 'compute', 'late_ticks', 'fault', 'faults',
                 'dropped', 'tick')

_FIELDS_PREFIX = 'fields='
_JOINTS_PREFIX = 'joints='


def layout_dims(joint_names, fields=FIELDS):
    """The two ``MultiArrayDimension`` s as ``(label, size, stride)`` tuples.

    Parameters
    ----------
    joint_names : sequence of str
    fields : sequence of str, optional
        Default :data:`FIELDS`.

    Returns
    -------
    list of (str, int, int)
    """
    names = [str(n) for n in joint_names]
    if not names:
        raise ValueError('joint_names is empty')
    for label, items in (('joint', names), ('field', list(fields))):
        if any(',' in x or not x for x in items):
            raise ValueError(f'{label} names must be non-empty and free of commas: {items!r}')
    n, f = len(names), len(fields)
    return [(_FIELDS_PREFIX + ','.join(fields), f, f * n),
            (_JOINTS_PREFIX + ','.join(names), n, n)]


def encode(values, joint_names, out=None):
    """Pack per-field values into the flat row-major state array.

    Parameters
    ----------
    values : mapping of str to float or (n,) array_like
        Keys of :data:`FIELDS`; a scalar fills its row, a missing field is 0.
    joint_names : sequence of str
    out : (len(FIELDS), n) ndarray, optional
        Buffer to fill (the node reuses one); a new one is made if omitted.

    Returns
    -------
    data : (len(FIELDS) * n,) ndarray
        A view of ``out``, flattened row-major.
    dims : list of (str, int, int)
        As :func:`layout_dims`.

    Raises
    ------
    KeyError
        For a key that is not a field.
    """
    n = len(joint_names)
    if out is None:
        out = np.zeros((len(FIELDS), n))
    else:
        out[:] = 0.0
    for name, value in values.items():
        out[FIELD_INDEX[name]] = value
    return out.reshape(-1), layout_dims(joint_names)


def _labels(layout):
    if hasattr(layout, 'dim'):
        return [d.label for d in layout.dim]
    return [d.label if hasattr(d, 'label') else d for d in layout]


def parse_labels(layout):
    """Field and joint names from the dim labels.

    Parameters
    ----------
    layout : sequence of str, or an object with ``.dim[i].label``
        ``['fields=...', 'joints=...']``, a ``MultiArrayLayout`` or its ``dim`` list.

    Returns
    -------
    fields, joints : tuple of str

    Raises
    ------
    ValueError
        If the labels are not of this layout.
    """
    labels = _labels(layout)
    if (len(labels) != 2 or not labels[0].startswith(_FIELDS_PREFIX)
            or not labels[1].startswith(_JOINTS_PREFIX)):
        raise ValueError(f'not a controller/state layout: dim labels {labels!r}, expected '
                         "['fields=<f1>,<f2>,...', 'joints=<j1>,...']")
    fields = tuple(labels[0][len(_FIELDS_PREFIX):].split(','))
    joints = tuple(labels[1][len(_JOINTS_PREFIX):].split(','))
    return fields, joints


def decode_state(data, layout):
    """Unpack a state array into one array per field.

    Parameters
    ----------
    data : (F*n,) or (m, F*n) array_like
        One message's ``data``, or the ``data`` of m messages stacked (e.g. from a bag).
    layout : sequence of str, or an object with ``.dim[i].label``
        See :func:`parse_labels`. The field names come from the labels, so a recording made
        with another field list still decodes.

    Returns
    -------
    dict of str to ndarray
        ``field -> (n,)`` for one message, ``field -> (m, n)`` for a stack.

    Raises
    ------
    ValueError
        If the labels are not of this layout or the size does not match them.
    """
    fields, joints = parse_labels(layout)
    arr = np.asarray(data, dtype=float)
    size = len(fields) * len(joints)
    if arr.shape[-1:] != (size,) or arr.ndim not in (1, 2):
        raise ValueError(f'state data has shape {arr.shape}, expected ({size},) or (m, {size}) '
                         f'for {len(fields)} fields x {len(joints)} joints')
    mat = arr.reshape(arr.shape[:-1] + (len(fields), len(joints)))
    return {name: mat[..., i, :].copy() for i, name in enumerate(fields)}
