"""One description of every parameter: type, unit, default, valid range, live or read-only.

A :class:`ParamSpec` says what one parameter is; a tuple of them is the schema of a node or a
model (the gains in :mod:`aitsm_control.core.gains`, the arm in
:mod:`aitsm_control.plant.params`, the safety rules in :mod:`aitsm_control.control.safety`,
each node's own settings). Everything about a parameter comes from its spec, as
generate_parameter_library derives a ros2_controllers node's parameter code from one YAML
file:

- validation: :meth:`ParamSpec.parse` turns a plain value (from a params file, ``-p`` on the
  command line or ``ros2 param set``) into the checked value, or raises ``ValueError`` worded
  the same way for every parameter of every node::

      parameter 'gamma1' = 1.2 is out of range: must be in (0, 1) [-]
      parameter 'k1' = [0.1] has 1 values, expected 2 (one per joint)
      parameter 'gravity' = 'fast': expected a number >= 0 [m/s^2]

- the ROS ``ParameterDescriptor`` s (:mod:`aitsm_control.ros.parameters`) from
  :meth:`ParamSpec.describe` and :meth:`ParamSpec.constraints`;
- the parameter tables of the docs (:func:`markdown_table`);
- the warning for keys of a params file that are not parameters (:func:`unknown_keys_text`):
  every node logs it and goes on, as ROS nodes do.

Rules that tie parameters together (``mu2 > mu1``, ``eta`` a multiple of the sample period,
``link_com <= link_lengths``) are checked by the class that owns both; ``rule`` states them
in words for the descriptors and the docs.

This module never imports rclpy.

>>> spec = ParamSpec('gamma1', SCALAR, '-', 'Fractional power.', 0.8, lower=0.0,
...                  lower_open=True, upper=1.0, upper_open=True, default=0.8)
>>> spec.parse(0.5)
0.5
>>> spec.range_text()
'(0, 1)'
"""

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    'BOOL', 'INTEGER', 'INTEGERS', 'KINDS', 'NAMES', 'PER_JOINT', 'SCALAR', 'STRING', 'STRINGS',
    'ParamSpec', 'by_name', 'format_value', 'markdown_table', 'parse_mapping',
    'unknown_keys_text',
]

# Kinds of parameter value (the ROS type in brackets).
SCALAR = 'scalar'        # one float [double]
PER_JOINT = 'per_joint'  # one float per joint [double array]
NAMES = 'names'          # distinct non-empty strings, one per joint [string array]
INTEGER = 'integer'      # one int [integer]
BOOL = 'bool'            # [bool]
STRING = 'string'        # one string, one of ``choices`` if they are given [string]
STRINGS = 'strings'      # a list of strings [string array]
INTEGERS = 'integers'    # a list of ints, any length; one int means a list of one [integer array]
KINDS = (SCALAR, PER_JOINT, NAMES, INTEGER, BOOL, STRING, STRINGS, INTEGERS)

_NUMBER_KINDS = (SCALAR, PER_JOINT, INTEGER, INTEGERS)


def format_value(value):
    """A value as it appears in messages and tables: ``0.8``, ``[2.0, 2.0]``, ``'fast'``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    return repr(value)


def _fmt(value):
    """A value as it appears in a descriptor or a docs table: ``0.8``, ``[2, 2]``, ``true``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:g}'
    return str(value) if value != '' else "''"


def _is_number(value):
    # bool is an int subclass; a YAML 'true' is a typo, not 1.0.
    return not isinstance(value, bool) and isinstance(
        value, (int, float, np.integer, np.floating))


@dataclass(frozen=True)
class ParamSpec:
    """What one parameter is and which values it may take.

    Parameters
    ----------
    name : str
    kind : str
        One of :data:`KINDS`.
    unit : str
        ``'-'`` for none.
    description : str
        One or two sentences: what the value does, with the paper's equation numbers.
    paper : object, optional
        The paper's value; ``None`` where the paper gives none.
    lower, upper : float, optional
        Bounds of a number (each value of a per-joint list); ``None`` = unbounded.
    lower_open, upper_open : bool
        Whether the bound itself is excluded (``lower < x`` instead of ``lower <= x``).
    note : str
        Why the default is not the paper's value (or where it comes from instead).
    default : object
        The package's default: the paper's value unless ``note`` says otherwise. For a
        per-joint parameter a list, or one number meaning every joint. A list is the
        default of an arm with that many joints (the paper's 2); any other number of joints
        takes its first value on every joint (:meth:`default_value`).
    read_only : bool
        Fixed once the node runs (it sizes the node's state or names its topics).
    choices : tuple of str
        The valid values of a ``string`` parameter (empty: any string).
    rule : str
        A rule the range does not express, in words (checked by the owner of the value).
    finite : bool
        Numbers must be finite; ``False`` allows ``-inf`` / ``inf`` (meaning "none"). NaN is
        never valid.
    """

    name: str
    kind: str
    unit: str
    description: str
    paper: object = None
    lower: float | None = None
    lower_open: bool = False
    upper: float | None = None
    upper_open: bool = False
    note: str = ''
    default: object = None
    read_only: bool = False
    choices: tuple = ()
    rule: str = ''
    finite: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f'parameter spec {self.name!r}: kind {self.kind!r} is not one of '
                             f'{", ".join(KINDS)}')

    # ------------------------------------------------------------------ words
    def range_text(self):
        """The valid range in interval notation, e.g. ``(0, 1)`` or ``>= 0``."""
        if self.kind == NAMES:
            return 'distinct non-empty names'
        if self.kind == BOOL:
            return 'true or false'
        if self.kind == STRING:
            return 'one of: ' + ', '.join(self.choices) if self.choices else 'any string'
        if self.kind == STRINGS:
            return 'a list of strings'
        lo, hi = self.lower, self.upper
        if lo is not None and hi is not None:
            return '{}{:g}, {:g}{}'.format(
                '(' if self.lower_open else '[', lo, hi, ')' if self.upper_open else ']'
            )
        if lo is not None:
            return '{} {:g}'.format('>' if self.lower_open else '>=', lo)
        if hi is not None:
            return '{} {:g}'.format('<' if self.upper_open else '<=', hi)
        return 'finite' if self.finite else 'not NaN (-inf / inf = none)'

    def _must(self):
        """What a valid number is, after "must be": ``in (0, 1)``, ``> 0``, ``finite``."""
        if self.lower is not None and self.upper is not None:
            return f'in {self.range_text()}'
        if self.lower is not None or self.upper is not None:
            return self.range_text()
        return 'finite' if self.finite else 'a number, or -inf / inf for none (NaN is not a limit)'

    def expected_text(self, n_joints=None):
        """What a value of the right type is, after "expected": ``'a number in (0, 1)'``."""
        must = self._must()
        if self.kind == SCALAR:
            return 'a number' if must == 'finite' else f'a number {must}'
        if self.kind == INTEGER:
            return f'an integer {must}'
        if self.kind == INTEGERS:
            return f'an integer or a list of integers, each {must}'
        if self.kind == PER_JOINT:
            count = f'{n_joints} numbers' if n_joints is not None else 'numbers, one per joint,'
            return f'a list of {count} (or one number for every joint), each {must}'
        if self.kind == NAMES:
            return 'a list of joint names'
        if self.kind == BOOL:
            return 'true or false'
        if self.kind == STRING:
            return 'a string'
        return 'a list of strings'

    def default_text(self):
        """``'paper: 0.8'``, ``'default 40 (not in the paper: ...)'`` or ``'default 0.05'``."""
        if self.note:
            return f'default {self._default_cell()} ({self.note})'
        if self.paper is not None:
            return f'paper: {_fmt(self.paper)}'
        return f'default {self._default_cell()}'

    def _default_cell(self):
        text = _fmt(self.default)
        if self.kind == PER_JOINT and not isinstance(self.default, (list, tuple, np.ndarray)):
            text += ' per joint'
        return text

    def describe(self):
        """The descriptor's ``description``: what it is, its default, its unit.

        E.g. ``'Fractional power of (6); paper: 0.8 [-]'``.
        """
        return f'{self.description.rstrip(".")}; {self.default_text()} [{self.unit}]'

    def constraints(self, n_joints=None):
        """The descriptor's ``additional_constraints``: the valid values in words.

        E.g. ``'2 values (one per joint) or one number for every joint, each in > 0'``,
        ``'in (0, 1)'``,
        ``'one of: aitsm, itsm; read-only'``.
        """
        rng = self.range_text()
        if self.kind in _NUMBER_KINDS and (self.lower is not None or self.upper is not None):
            rng = f'in {rng}'
        if self.kind == PER_JOINT:
            count = f'{n_joints} values' if n_joints is not None else 'values'
            text = f'{count} (one per joint) or one number for every joint, each {rng}'
        elif self.kind == INTEGERS:
            text = f'a list of integers, each {rng}'
        else:
            text = rng
        if self.rule:
            text += f'; {self.rule}'
        if self.read_only:
            text += '; read-only'
        return text

    def range_cell(self):
        """The docs table's "valid range": ``'> 0 per joint'``, ``'(0, 1)'``, ..."""
        text = self.range_text() + {PER_JOINT: ' per joint', INTEGERS: ' each'}.get(self.kind, '')
        return text + (f'; {self.rule}' if self.rule else '')

    def default_cell(self):
        """The docs table's "paper / default": the paper's value, or the default and why."""
        if self.note:
            return f'{self._default_cell()} ({self.note})'
        if self.paper is not None:
            return _fmt(self.paper)
        return self._default_cell()

    # ------------------------------------------------------------------ values
    def default_value(self, n_joints=None):
        """The default as a plain Python value: a list of ``n_joints`` floats for a per-joint
        parameter, a list of names, a float, ...

        A per-joint default given as one number means every joint. One given per joint
        (the paper's values for its 2 joints) is used as it is for that many joints, or
        with ``n_joints`` None; any other ``n_joints`` takes its first joint's value on every
        joint, so that every default is valid for any number of joints.
        """
        d = self.default
        if self.kind == PER_JOINT:
            if isinstance(d, (list, tuple, np.ndarray)):
                if n_joints is None or len(d) == n_joints:
                    return [float(v) for v in d]
                return [float(d[0])] * n_joints
            if n_joints is None:
                raise ValueError(f'parameter {self.name!r}: the number of joints is needed for '
                                 'its default')
            return [float(d)] * n_joints
        if self.kind in (NAMES, STRINGS):
            return [str(v) for v in (d or ())]
        if self.kind == INTEGERS:
            return [int(v) for v in (d or ())]
        if self.kind == SCALAR:
            return float(d)
        if self.kind == INTEGER:
            return int(d)
        if self.kind == BOOL:
            return bool(d)
        return str(d)

    def in_range(self, x):
        """Element-wise: does ``x`` lie in the range? ``x`` is a float ndarray."""
        ok = ~np.isnan(x)
        if self.finite:
            ok &= np.isfinite(x)
        if self.lower is not None:
            ok &= (x > self.lower) if self.lower_open else (x >= self.lower)
        if self.upper is not None:
            ok &= (x < self.upper) if self.upper_open else (x <= self.upper)
        return ok

    def _head(self, value):
        return f'parameter {self.name!r} = {format_value(value)}'

    def _out_of_range(self, value, x, each=''):
        must = self._must()
        if self.finite and not np.all(np.isfinite(x)) and not must.startswith('finite'):
            must = 'finite and ' + must
        return ValueError(f'{self._head(value)} is out of range: {each}must be {must} '
                          f'[{self.unit}]')

    def parse(self, value, n_joints=None):
        """Check one value and return it in the form the code uses.

        Parameters
        ----------
        value : object
            A plain value (YAML / rclpy parameter value / Python).
        n_joints : int, optional
            Number of joints: per-joint lists and name lists must have that many entries.

        Returns
        -------
        float, int, bool, str, tuple of str, tuple of int, or (n,) read-only float ndarray

        Raises
        ------
        ValueError
            Naming the parameter, the value given and the rule, e.g.
            ``parameter 'gamma1' = 1.2 is out of range: must be in (0, 1) [-]``.
        """
        kind = self.kind
        if kind == SCALAR:
            if not _is_number(value):
                raise ValueError(f'{self._head(value)}: expected {self.expected_text()} '
                                 f'[{self.unit}]')
            x = float(value)
            if not self.in_range(np.asarray(x)):
                raise self._out_of_range(value, np.asarray(x))
            return x
        if kind == INTEGER:
            integral = _is_number(value) and math.isfinite(float(value)) and \
                float(value).is_integer()
            if not integral:
                raise ValueError(f'{self._head(value)}: expected {self.expected_text()} '
                                 f'[{self.unit}]')
            if not self.in_range(np.asarray(float(value))):
                raise self._out_of_range(value, np.asarray(float(value)))
            return int(value)
        if kind == PER_JOINT:
            return self._parse_per_joint(value, n_joints)
        if kind == INTEGERS:
            return self._parse_integers(value)
        if kind == NAMES:
            return self._parse_names(value, n_joints)
        if kind == BOOL:
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f'{self._head(value)}: expected true or false')
            return bool(value)
        if kind == STRING:
            if not isinstance(value, str):
                raise ValueError(f'{self._head(value)}: expected a string')
            if self.choices and value not in self.choices:
                raise ValueError(f'{self._head(value)}: expected one of '
                                 f'{", ".join(self.choices)}')
            return value
        if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__') or \
                not all(isinstance(v, str) for v in value):
            raise ValueError(f'{self._head(value)}: expected a list of strings')
        return tuple(value)

    def _parse_per_joint(self, value, n_joints):
        expected = f'{self.expected_text(n_joints)} [{self.unit}]'
        if _is_number(value) and n_joints is not None:
            items = [value] * n_joints  # one number means every joint
        elif isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
            raise ValueError(f'{self._head(value)}: expected {expected}')
        else:
            items = list(value)
        if not all(_is_number(v) for v in items):
            raise ValueError(f'{self._head(value)}: expected {expected}')
        if n_joints is not None and len(items) != n_joints:
            raise ValueError(f'{self._head(value)} has {len(items)} values, expected '
                             f'{n_joints} (one per joint) or one number for every joint')
        x = np.array(items, dtype=float)
        if not np.all(self.in_range(x)):
            raise self._out_of_range(value, x, 'each value ')
        x.setflags(write=False)
        return x

    def _parse_integers(self, value):
        items = [value] if _is_number(value) else value
        if isinstance(items, (str, bytes)) or not hasattr(items, '__iter__'):
            raise ValueError(f'{self._head(value)}: expected {self.expected_text()} '
                             f'[{self.unit}]')
        items = list(items)
        if not all(_is_number(v) and math.isfinite(float(v)) and float(v).is_integer()
                   for v in items):
            raise ValueError(f'{self._head(value)}: expected {self.expected_text()} '
                             f'[{self.unit}]')
        x = np.array([float(v) for v in items])
        if not np.all(self.in_range(x)):
            raise self._out_of_range(value, x, 'each value ')
        return tuple(int(v) for v in items)

    def _parse_names(self, value, n_joints):
        if isinstance(value, str) or not hasattr(value, '__iter__'):
            raise ValueError(f'{self._head(value)}: expected a list of joint names')
        names = tuple(value)
        if not names or not all(isinstance(n, str) and n for n in names):
            raise ValueError(f'{self._head(value)}: expected a non-empty list of non-empty '
                             'strings')
        if len(set(names)) != len(names):
            raise ValueError(f'{self._head(value)}: joint names must be distinct')
        if n_joints is not None and len(names) != n_joints:
            raise ValueError(f'{self._head(value)} has {len(names)} values, expected '
                             f'{n_joints} (one per joint)')
        return names


def by_name(specs):
    """``{name: spec}`` of a schema, in its order."""
    return {s.name: s for s in specs}


def parse_mapping(specs, values, n_joints=None):
    """:meth:`ParamSpec.parse` of every spec whose name is in ``values``.

    Parameters
    ----------
    specs : iterable of ParamSpec
    values : mapping
        Plain values; keys without a spec are left out (see :func:`unknown_keys_text`).
    n_joints : int, optional

    Returns
    -------
    dict
        Parsed values, in the schema's order.

    Raises
    ------
    ValueError
        For the first invalid value, in the schema's order.
    """
    return {s.name: s.parse(values[s.name], n_joints) for s in specs if s.name in values}


def unknown_keys_text(unknown, known, owner):
    """The warning for parameters given that ``owner`` does not have.

    Parameters
    ----------
    unknown : iterable of str
        The keys, e.g. of a params file.
    known : iterable of str
        The parameters ``owner`` has.
    owner : str
        E.g. ``'the simulator node'``.

    Returns
    -------
    str
        ``"ignoring parameter(s) 'k_1': unknown to <owner>; its parameters are: ..."``.
    """
    return (f'ignoring parameter(s) {", ".join(repr(k) for k in sorted(unknown))}: unknown to '
            f'{owner}; its parameters are: {", ".join(known)}')


def markdown_table(specs, n_joints=None, values=None):
    """The parameter table of a schema for the docs, one row per parameter.

    Parameters
    ----------
    specs : iterable of ParamSpec
    n_joints : int, optional
        Unused in the cells (per-joint ranges say "per joint"); kept for symmetry with the
        descriptors.
    values : mapping, optional
        Values to show in an extra ``value`` column (e.g. a shipped params file); a key not
        given shows the default.

    Returns
    -------
    str
        Markdown: parameter, [value,] unit, paper value or default (and why), valid range,
        live or read-only, meaning. ``|`` inside a cell is escaped.
    """
    del n_joints

    def cell(text):
        return str(text).replace('|', '\\|')

    value_col = values is not None
    head = ['parameter'] + (['value'] if value_col else []) + [
        'unit', 'paper / default', 'valid range', 'live', 'meaning']
    rows = ['| ' + ' | '.join(head) + ' |', '| ' + ' | '.join(['---'] * len(head)) + ' |']
    for s in specs:
        cells = [f'`{s.name}`']
        if value_col:
            cells.append(cell(_fmt(values.get(s.name, s.default))))
        cells += [cell(s.unit), cell(s.default_cell()), cell(s.range_cell()),
                  'read-only' if s.read_only else 'yes', cell(s.description)]
        rows.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(rows) + '\n'
