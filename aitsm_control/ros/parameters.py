"""ROS 2 parameters of the controller node, built from the core's spec table.

The core's :data:`aitsm_control.core.SPECS` says for every gain its unit, the paper's value
and its valid range. This module turns that into ``rcl_interfaces/ParameterDescriptor`` s (what
``ros2 param describe`` shows), adds the node's own parameters (:data:`NODE_PARAMS`),
converts between rclpy parameter values and the plain mapping the core validates, and
renders the parameter table of ``docs/controller.md`` (:func:`parameter_table_markdown`).

Which parameters are read-only: ``controller_type``, ``rate_hz``, ``command_format``,
``joint_names`` and ``eta`` fix the law's structure (its history buffers, its topics); every
other gain and the reference parameters are live-tunable.
"""

import math
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.parameter import Parameter

from aitsm_control.core import SPECS, SinusoidReference

#: Gains that fix the size of the law's state; rclpy refuses to change them at run time.
STRUCTURAL_GAINS = ('joint_names', 'eta')

CONTROLLER_TYPES = tuple(SPECS)
COMMAND_FORMATS = ('joint_state', 'float64_multi_array')
TRIGGERS = ('timer', 'state')


@dataclass(frozen=True)
class NodeParam:
    """A parameter of the node that is not a gain of the law.

    ``kind`` is ``'string'``, ``'scalar'`` or ``'per_joint'``; ``default`` is the value, or for
    ``'per_joint'`` the value of every joint.
    """

    name: str
    kind: str
    unit: str
    description: str
    default: object
    read_only: bool
    constraints: str

    def default_value(self, n_joints):
        """The default, a list of ``n_joints`` values for a per-joint parameter."""
        if self.kind == 'per_joint':
            return [float(self.default)] * n_joints
        return self.default


NODE_PARAMS = (
    NodeParam('controller_type', 'string', '-', 'Control law: aitsm = the proposed TDE-AITSM '
              "law, itsm = the paper's Controller 2 (ITSM of [52] with TDE).", 'aitsm', True,
              'one of: ' + ', '.join(CONTROLLER_TYPES)),
    NodeParam('rate_hz', 'scalar', 'Hz', 'Control rate; the law runs with the nominal period '
              '1/rate_hz (paper: 1 ms sampling).', 1000.0, True,
              '> 0; eta must be a whole multiple of 1/rate_hz'),
    NodeParam('command_format', 'string', '-', 'Command message: joint_state = '
              'sensor_msgs/JointState on joint_commands (effort field); float64_multi_array = '
              'std_msgs/Float64MultiArray on ~/commands (ros2_control effort_controllers).',
              'joint_state', True, 'one of: ' + ', '.join(COMMAND_FORMATS)),
    NodeParam('trigger', 'string', '-', 'What steps the law: timer = a timer at rate_hz '
              'with the latest JointState; state = once per received valid JointState, '
              'reference time from its stamp (lockstep simulation: one command per step).',
              'timer', True, 'one of: ' + ', '.join(TRIGGERS)),
    NodeParam('reference_amplitude', 'per_joint', 'rad', 'Amplitude A of the built-in '
              'reference qd = offset + A sin(2 pi t / period) (paper Section IV-B; 30 deg '
              'assumed).', math.radians(30.0), False, 'one finite value per joint'),
    NodeParam('reference_period', 'per_joint', 's', 'Period T of the built-in reference '
              '(paper: 40, 30, 20 s).', 40.0, False, 'one value > 0 per joint'),
    NodeParam('reference_offset', 'per_joint', 'rad', 'Offset of the built-in reference.', 0.0,
              False, 'one finite value per joint'),
)
NODE_PARAM_BY_NAME = {p.name: p for p in NODE_PARAMS}
REFERENCE_PARAMS = ('reference_amplitude', 'reference_period', 'reference_offset')


def _fmt(value):
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if isinstance(value, float):
        return f'{value:g}'
    return str(value)


def _default_text(spec):
    """'paper: 0.8', or 'default 40 (not in the paper: ...)' for a value the paper lacks."""
    if spec.note:
        return f'default {_fmt(spec.default)} ({spec.note})'
    return f'paper: {_fmt(spec.paper)}'


def _constraints(spec, n_joints):
    rng = spec.range_text()
    if spec.kind == 'names':
        return f'{rng}; read-only'
    text = f'{n_joints} values (one per joint), each in {rng}' if spec.kind == 'per_joint' \
        else f'in {rng}'
    if spec.name in STRUCTURAL_GAINS:
        text += '; read-only'
    return text


def gain_descriptor(spec, n_joints):
    """``ParameterDescriptor`` of one gain of the core's spec table.

    Parameters
    ----------
    spec : aitsm_control.core.ParamSpec
    n_joints : int

    Returns
    -------
    rcl_interfaces.msg.ParameterDescriptor
        ``description`` with the unit and the paper's value, ``additional_constraints`` with
        the valid range, ``read_only`` for :data:`STRUCTURAL_GAINS`, and a
        ``floating_point_range`` for a scalar with both bounds (its end points are checked
        by rclpy as closed; the core refuses an open end point with its own message).
    """
    d = ParameterDescriptor()
    d.description = f'{spec.description} [{spec.unit}]; {_default_text(spec)}'
    d.additional_constraints = _constraints(spec, n_joints)
    d.read_only = spec.name in STRUCTURAL_GAINS
    if spec.kind == 'scalar' and spec.lower is not None and spec.upper is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lower), to_value=float(spec.upper), step=0.0)]
    return d


def node_descriptor(param):
    """``ParameterDescriptor`` of one of :data:`NODE_PARAMS`."""
    d = ParameterDescriptor()
    d.description = f'{param.description} [{param.unit}]; default {_fmt(param.default)}'
    if param.kind == 'per_joint':
        d.description += ' per joint'
    d.additional_constraints = param.constraints + ('; read-only' if param.read_only else '')
    d.read_only = param.read_only
    return d


def gain_default(spec):
    """The default of a gain: the paper's value unless the spec's note says otherwise.

    Lists for per-joint gains and names.
    """
    if spec.kind == 'names':
        return [str(n) for n in spec.default]
    if spec.kind == 'per_joint':
        return [float(v) for v in spec.default]
    return float(spec.default)


def python_value(value):
    """A parameter value as plain Python: numeric arrays become lists of float or int."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def parameter_mapping(parameters):
    """``{name: plain value}`` of rclpy ``Parameter`` s (what the core validates)."""
    return {p.name: python_value(p.value) for p in parameters}


_INT_TO_DOUBLE = {
    Parameter.Type.INTEGER: (Parameter.Type.DOUBLE, float),
    Parameter.Type.INTEGER_ARRAY: (Parameter.Type.DOUBLE_ARRAY,
                                   lambda v: [float(x) for x in v]),
}


def coerce_to_double(parameter, expected_type):
    """An integer (array) given for a double (array) parameter, as a double (array).

    ``ros2 param set /controller effort_limit "[30, 30]"`` and ``rate_hz: 1000`` in a params
    file are integer-typed; rclpy would refuse them as the wrong type.

    Parameters
    ----------
    parameter : rclpy.parameter.Parameter
    expected_type : rclpy.parameter.Parameter.Type
        The declared type.

    Returns
    -------
    rclpy.parameter.Parameter
        Converted, or ``parameter`` itself if no conversion applies.
    """
    conv = _INT_TO_DOUBLE.get(parameter.type_)
    if conv is None or conv[0] != expected_type:
        return parameter
    return Parameter(parameter.name, conv[0], conv[1](parameter.value))


def make_reference(values, n_joints):
    """The built-in sinusoid from the ``reference_*`` parameters.

    Parameters
    ----------
    values : mapping
        Holds :data:`REFERENCE_PARAMS`.
    n_joints : int

    Returns
    -------
    aitsm_control.core.SinusoidReference

    Raises
    ------
    ValueError
        Naming the parameter, its value and the rule.
    """
    arrays = {}
    for name in REFERENCE_PARAMS:
        value = values[name]
        unit = NODE_PARAM_BY_NAME[name].unit
        if (isinstance(value, (str, bytes)) or not hasattr(value, '__len__')
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ValueError(f'parameter {name!r} = {value!r}: expected a list of {n_joints} '
                             f'numbers [{unit}]')
        if len(value) != n_joints:
            raise ValueError(f'parameter {name!r} = {list(value)!r} has {len(value)} values, '
                             f'expected {n_joints} (one per joint)')
        if not all(math.isfinite(v) for v in value):
            raise ValueError(f'parameter {name!r} = {list(value)!r} is out of range: each '
                             f'value must be finite [{unit}]')
        arrays[name] = [float(v) for v in value]
    if any(v <= 0.0 for v in arrays['reference_period']):
        raise ValueError(f"parameter 'reference_period' = {arrays['reference_period']!r} is "
                         'out of range: each value must be > 0 [s]')
    return SinusoidReference(arrays['reference_amplitude'], arrays['reference_period'],
                             arrays['reference_offset'])


def check_node_value(name, value):
    """Validate a read-only node parameter at start-up; raises ``ValueError`` naming it."""
    if name == 'controller_type' and value not in CONTROLLER_TYPES:
        raise ValueError(f'parameter {name!r} = {value!r}: expected one of '
                         f'{", ".join(CONTROLLER_TYPES)}')
    if name == 'command_format' and value not in COMMAND_FORMATS:
        raise ValueError(f'parameter {name!r} = {value!r}: expected one of '
                         f'{", ".join(COMMAND_FORMATS)}')
    if name == 'trigger' and value not in TRIGGERS:
        raise ValueError(f'parameter {name!r} = {value!r}: expected one of '
                         f'{", ".join(TRIGGERS)}')
    if name == 'rate_hz' and not (isinstance(value, float) and math.isfinite(value)
                                  and value > 0.0):
        raise ValueError(f'parameter {name!r} = {value!r} is out of range: must be > 0 [Hz]')
    return value


def parameter_table_markdown(kind):
    """The parameter table of ``docs/controller.md`` for controller ``kind``.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}

    Returns
    -------
    str
        A Markdown table: name, unit, paper value or default, valid range, live or
        read-only, meaning.
    """
    rows = ['| parameter | unit | paper / default | valid range | live | meaning |',
            '| --- | --- | --- | --- | --- | --- |']

    def cell(text):
        return str(text).replace('|', '\\|')

    for p in NODE_PARAMS:
        default = _fmt(p.default) + (' per joint' if p.kind == 'per_joint' else '')
        rows.append(f'| `{p.name}` | {cell(p.unit)} | {cell(default)} | {cell(p.constraints)} '
                    f'| {"read-only" if p.read_only else "yes"} | {cell(p.description)} |')
    for s in SPECS[kind]:
        default = f'{_fmt(s.default)} ({s.note})' if s.note else _fmt(s.paper)
        rng = s.range_text() + (' per joint' if s.kind == 'per_joint' else '')
        live = 'read-only' if s.name in STRUCTURAL_GAINS else 'yes'
        rows.append(f'| `{s.name}` | {cell(s.unit)} | {cell(default)} | {cell(rng)} | {live} '
                    f'| {cell(s.description)} |')
    return '\n'.join(rows) + '\n'


def safety_descriptor(param):
    """``ParameterDescriptor`` of one of :data:`aitsm_control.control.safety.SAFETY_PARAMS`
    (live)."""
    d = ParameterDescriptor()
    default = _fmt(param.default) + (' per joint' if param.kind == 'per_joint' else '')
    d.description = f'{param.description} [{param.unit}]; default {default}'
    d.additional_constraints = param.constraints
    return d


def safety_table_markdown():
    """The table of the controller's safety parameters in ``docs/safety.md``."""
    from aitsm_control.control.safety import SAFETY_PARAMS

    rows = ['| parameter | unit | default | valid range | live | meaning |',
            '| --- | --- | --- | --- | --- | --- |']
    for p in SAFETY_PARAMS:
        default = _fmt(p.default) + (' per joint' if p.kind == 'per_joint' else '')
        rows.append(f'| `{p.name}` | {p.unit} | {default} | {p.constraints} | yes | '
                    f'{p.description} |')
    return '\n'.join(rows) + '\n'
