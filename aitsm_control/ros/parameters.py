"""ROS 2 parameters of the nodes, built from the package's schema.

Every parameter of every node is a :class:`~aitsm_control.core.schema.ParamSpec` (type, unit,
default, range, read-only). This module is where a spec meets rclpy:

- :func:`descriptor`: the ``rcl_interfaces/ParameterDescriptor`` (what ``ros2 param
  describe`` shows) of a spec;
- :func:`declare_parameters`: declares a schema on a node and returns the values, with the
  one conversion rclpy lacks (:func:`coerce_to_double`: an integer given for a double) and
  declaration errors worded as the schema words them;
- :func:`coerce_to_declared`: the same conversion as a pre-set parameter callback;
- :func:`unknown_overrides` / :func:`warn_unknown`: keys of a params file (or ``-p``) that are
  not parameters of the node: warned about, naming them and the known ones, and ignored;
- the controller's own parameters (:data:`NODE_PARAMS`), its built-in reference
  (:func:`make_reference`) and the parameter tables of ``docs/controller.md`` and
  ``docs/safety.md`` (:func:`parameter_table_markdown`, :func:`safety_table_markdown`).

Which controller parameters are read-only: ``controller_type``, ``rate_hz``,
``command_format``, ``trigger``, ``joint_names`` and ``eta`` fix the law's structure (its
history buffers, its topics); every other gain and the reference parameters are live-tunable.
"""

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.parameter import Parameter

from aitsm_control.core import LAWS, SPECS, SinusoidReference
from aitsm_control.core.gains import STRUCTURAL_GAINS
from aitsm_control.core.schema import (
    BOOL,
    INTEGER,
    INTEGERS,
    NAMES,
    PER_JOINT,
    SCALAR,
    STRING,
    STRINGS,
    ParamSpec,
    by_name,
    format_value,
    markdown_table,
    unknown_keys_text,
)

__all__ = [
    'COMMAND_FORMATS', 'CONTROLLER_TYPES', 'NODE_PARAMS', 'NODE_PARAM_BY_NAME',
    'REFERENCE_PARAMS', 'STRUCTURAL_GAINS', 'TRIGGERS', 'check_node_value', 'coerce_to_declared',
    'coerce_to_double', 'declare_parameters', 'descriptor', 'gain_default', 'gain_descriptor',
    'make_reference', 'parameter_mapping', 'parameter_table_markdown',
    'python_value', 'ros_type', 'safety_table_markdown',
    'unknown_overrides', 'warn_unknown',
]

CONTROLLER_TYPES = tuple(SPECS)
COMMAND_FORMATS = ('joint_state', 'float64_multi_array')
TRIGGERS = ('timer', 'state')

#: The controller's parameters that are not gains of the law.
NODE_PARAMS = (
    ParamSpec('controller_type', STRING, '-', 'Control law: '
              + ', '.join(law.summary for law in LAWS.values()) + '.',
              default='aitsm', read_only=True, choices=CONTROLLER_TYPES),
    ParamSpec('rate_hz', SCALAR, 'Hz', 'Control rate; the law runs with the nominal period '
              '1/rate_hz (paper: 1 ms sampling).', lower=0.0, lower_open=True, default=1000.0,
              read_only=True, rule='eta must be a whole multiple of 1/rate_hz'),
    ParamSpec('command_format', STRING, '-', 'Command message: joint_state = '
              'sensor_msgs/JointState on joint_commands (effort field); float64_multi_array = '
              'std_msgs/Float64MultiArray on ~/commands (ros2_control effort_controllers).',
              default='joint_state', read_only=True, choices=COMMAND_FORMATS),
    ParamSpec('trigger', STRING, '-', 'What steps the law: timer = a timer at rate_hz '
              'with the latest JointState; state = once per received valid JointState, '
              'reference time from its stamp (lockstep simulation: one command per step).',
              default='timer', read_only=True, choices=TRIGGERS),
    ParamSpec('reference_amplitude', PER_JOINT, 'rad', 'Amplitude A of the built-in '
              'reference qd = offset + A sin(2 pi t / period) (paper Section IV-B; 30 deg '
              'assumed).', default=math.radians(30.0)),
    ParamSpec('reference_period', PER_JOINT, 's', 'Period T of the built-in reference '
              '(paper: 40, 30, 20 s).', lower=0.0, lower_open=True, default=40.0),
    ParamSpec('reference_offset', PER_JOINT, 'rad', 'Offset of the built-in reference.',
              default=0.0),
)
NODE_PARAM_BY_NAME = by_name(NODE_PARAMS)
REFERENCE_PARAMS = ('reference_amplitude', 'reference_period', 'reference_offset')

_ROS_TYPES = {
    SCALAR: Parameter.Type.DOUBLE,
    PER_JOINT: Parameter.Type.DOUBLE_ARRAY,
    NAMES: Parameter.Type.STRING_ARRAY,
    INTEGER: Parameter.Type.INTEGER,
    BOOL: Parameter.Type.BOOL,
    STRING: Parameter.Type.STRING,
    STRINGS: Parameter.Type.STRING_ARRAY,
    INTEGERS: Parameter.Type.INTEGER_ARRAY,
}


_TYPE_NAMES = {
    Parameter.Type.DOUBLE: 'double', Parameter.Type.DOUBLE_ARRAY: 'double array',
    Parameter.Type.STRING_ARRAY: 'string array', Parameter.Type.INTEGER: 'integer',
    Parameter.Type.BOOL: 'bool', Parameter.Type.STRING: 'string',
    Parameter.Type.INTEGER_ARRAY: 'integer array',
}


def ros_type(spec):
    """The rclpy ``Parameter.Type`` of a spec's kind (a per-joint list is a double array)."""
    return _ROS_TYPES[spec.kind]


def descriptor(spec, n_joints=None):
    """``ParameterDescriptor`` of one spec.

    Parameters
    ----------
    spec : aitsm_control.core.schema.ParamSpec
    n_joints : int, optional
        Number of joints, for the wording of a per-joint parameter's constraints.

    Returns
    -------
    rcl_interfaces.msg.ParameterDescriptor
        ``description`` with the paper's value or the default and the unit,
        ``additional_constraints`` with the valid values, ``read_only``, and a
        ``floating_point_range`` for a double with both bounds (rclpy checks its end points
        as closed; :meth:`ParamSpec.parse` refuses an open end point with its own message),
        or an ``integer_range`` (step 1) for an integer with both bounds.
    """
    d = ParameterDescriptor()
    d.name = spec.name
    d.type = ros_type(spec).value
    d.description = spec.describe()
    d.additional_constraints = spec.constraints(n_joints)
    d.read_only = spec.read_only
    if spec.kind == SCALAR and spec.lower is not None and spec.upper is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lower), to_value=float(spec.upper), step=0.0)]
    if spec.kind == INTEGER and spec.lower is not None and spec.upper is not None:
        lower = int(spec.lower) + (1 if spec.lower_open else 0)
        upper = int(spec.upper) - (1 if spec.upper_open else 0)
        d.integer_range = [IntegerRange(from_value=lower, to_value=upper, step=1)]
    return d


def python_value(value):
    """A parameter value as plain Python: numeric arrays become lists of float or int."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return list(value)


def parameter_mapping(parameters):
    """``{name: plain value}`` of rclpy ``Parameter`` s (what the schema validates)."""
    return {p.name: python_value(p.value) for p in parameters}


_INT_TO_DOUBLE = {
    Parameter.Type.INTEGER: (Parameter.Type.DOUBLE, float),
    Parameter.Type.INTEGER_ARRAY: (Parameter.Type.DOUBLE_ARRAY,
                                   lambda v: [float(x) for x in v]),
}


def _coerce_to_array(parameter, expected_type):
    """One integer given for an integer array parameter, as a list of one
    (``cpu_affinity:=0`` means ``[0]``, as for ros2_control_node)."""
    if parameter.type_ == Parameter.Type.INTEGER and \
            expected_type == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, expected_type, [parameter.value])
    return parameter


def _spread_per_joint(parameter, expected_type, n_joints):
    """One number given for a per-joint (double array) parameter: that number on every
    joint, as :meth:`ParamSpec.parse` reads it (``k1: 0.3`` in a params file,
    ``ros2 param set /controller k1 0.3``)."""
    if n_joints and expected_type == Parameter.Type.DOUBLE_ARRAY and parameter.type_ in (
            Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
        return Parameter(parameter.name, expected_type, [float(parameter.value)] * n_joints)
    return parameter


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


def parameter_overrides(node):
    """``{name: rclpy.parameter.Parameter}``: the values the params files and ``-p`` give
    ``node``, declared or not.

    rclpy keeps the --ros-args / params-file values in this dict and takes them at
    declaration; there is no public way to read or convert one before it is taken.
    """
    overrides = getattr(node, '_parameter_overrides', None)
    return overrides if isinstance(overrides, dict) else {}


_overrides = parameter_overrides


def declare_parameters(node, specs, n_joints=None):
    """Declare every spec of a schema on ``node`` and return the values it starts with.

    An override (params file, ``-p``) that is an integer for a double parameter is
    converted first (:func:`coerce_to_double`), and one integer for a list of integers
    becomes a list of one. The values are not validated beyond their ROS type (and a
    descriptor's range): the caller parses them with the schema, as a whole.

    Parameters
    ----------
    node : rclpy.node.Node
    specs : iterable of ParamSpec
    n_joints : int, optional
        Number of joints, for the defaults and the descriptors of per-joint parameters.

    Returns
    -------
    dict
        ``{name: plain value}`` (lists for arrays; ``[]`` for a list of strings or
        integers not given).

    Raises
    ------
    ValueError
        A value of the wrong ROS type, or outside a descriptor's range; the message names the
        parameter, as :meth:`ParamSpec.parse` does.
    """
    overrides = _overrides(node)
    values = {}
    for spec in specs:
        name, expected = spec.name, ros_type(spec)
        if name in overrides:
            overrides[name] = _spread_per_joint(_coerce_to_array(
                coerce_to_double(overrides[name], expected), expected), expected,
                n_joints if spec.kind == PER_JOINT else None)
        default = spec.default_value(n_joints)
        desc = descriptor(spec, n_joints)
        empty_list = spec.kind in (STRINGS, INTEGERS) and not default
        if empty_list:
            # rclpy cannot declare an empty list (it has no type): declare by type, writable,
            # set it to [] if no override gave it a value, then make it read-only. Left
            # unset, the node's get_parameters service would answer no value at all.
            default, desc.read_only = expected, False
        try:
            value = node.declare_parameter(name, default, desc).value
            if empty_list:
                _fill_empty_list(node, spec, value, n_joints)
        except InvalidParameterTypeException as exc:
            raise ValueError(f'parameter {name!r}: {exc} (a {_TYPE_NAMES[expected]}: '
                             f'{spec.expected_text(n_joints)} [{spec.unit}])') from None
        except InvalidParameterValueException:
            # Outside the descriptor's floating_point_range: say it the schema's way.
            given = python_value(overrides[name].value) if name in overrides else None
            try:
                spec.parse(given, n_joints)
            except ValueError as exc:
                raise ValueError(str(exc)) from None
            raise ValueError(f'parameter {name!r} = {format_value(given)} is out of range: '
                             f'must be {spec.constraints(n_joints)}') from None
        except ParameterException as exc:
            raise ValueError(f'parameter {name!r}: {exc}') from None
        values[name] = [] if empty_list and value is None else python_value(value)
    return values


def _fill_empty_list(node, spec, value, n_joints):
    """A list parameter just declared by type and writable: the value [] if it has none,
    then the descriptor of ``spec`` (read-only if the spec is)."""
    if value is None:
        (result,) = node.set_parameters([Parameter(spec.name, ros_type(spec), [])])
        if not result.successful:
            raise ParameterException(result.reason, spec.name)
    if spec.read_only:
        node.set_descriptor(spec.name, descriptor(spec, n_joints))


def coerce_to_declared(node, parameters, n_joints=None):
    """Pre-set parameter callback: integer values for double parameters become doubles.

    ``ros2 param set /simulator payload_kg 1`` sends an integer; it means 1.0 kg. With
    ``n_joints``, one number for a double-array parameter becomes that number on every joint
    (the per-joint parameters of the controller).
    """
    out = []
    for p in parameters:
        if node.has_parameter(p.name):
            expected = Parameter.Type(node.describe_parameter(p.name).type)
            p = _spread_per_joint(coerce_to_double(p, expected), expected, n_joints)
        out.append(p)
    return out


def unknown_overrides(node):
    """Names given to ``node`` (params file, ``-p``) that it has not declared, sorted."""
    return sorted(k for k in _overrides(node) if not node.has_parameter(k))


def warn_unknown(node, owner=None):
    """Log a warning naming the overrides ``node`` does not have (and the ones it has).

    Call after everything is declared (rclpy declares ``qos_overrides.*`` with the
    publishers and subscriptions). Returns the unknown names.
    """
    unknown = unknown_overrides(node)
    if unknown:
        known = sorted(k for k in node.list_parameters([], 0).names
                       if not k.startswith('qos_overrides.'))
        node.get_logger().warning(unknown_keys_text(
            unknown, known, owner or f'node {node.get_fully_qualified_name()}'))
    return unknown


# ---------------------------------------------------------------------- the controller's
def gain_descriptor(spec, n_joints):
    """``ParameterDescriptor`` of one gain of the core's spec table (see :func:`descriptor`)."""
    return descriptor(spec, n_joints)


def gain_default(spec, n_joints=None):
    """The default of a gain (:meth:`ParamSpec.default_value`): lists for per-joint gains and
    names, a float for a scalar."""
    return spec.default_value(n_joints)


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
    amplitude, period, offset = (NODE_PARAM_BY_NAME[name].parse(values[name], n_joints)
                                 for name in REFERENCE_PARAMS)
    return SinusoidReference(amplitude.tolist(), period.tolist(), offset.tolist())


def check_node_value(name, value):
    """Validate one of :data:`NODE_PARAMS` at start-up; returns it, or raises ``ValueError``
    naming it."""
    return NODE_PARAM_BY_NAME[name].parse(value)


def parameter_table_markdown(kind):
    """The parameter table of ``docs/controller.md`` for controller ``kind``.

    Parameters
    ----------
    kind : str
        A ``controller_type`` of the law registry.

    Returns
    -------
    str
        A Markdown table: name, unit, paper value or default, valid range, live or
        read-only, meaning.
    """
    return markdown_table(NODE_PARAMS + tuple(SPECS[kind]))


def safety_table_markdown():
    """The table of the controller's safety parameters in ``docs/safety.md``."""
    from aitsm_control.control.safety import SAFETY_PARAMS

    return markdown_table(SAFETY_PARAMS)
