"""The range of every value ``identify`` writes, and clamping to it.

The simulator's own schema (:data:`aitsm_control.plant.params.ARM_PARAMS`) says what range
each value of an arm file has: ``> 0`` for masses, inertias and stiffnesses, ``>= 0`` for
damping and friction, ``0 <= link_com <= link_lengths``. Some values ``identify`` sets are
differences (the link's viscous friction is the identified total less the motor's damping,
link 1's inertia the identified total less the motor's), and a difference of two equal
numbers can come out as a round-off below zero. Every value is therefore clamped to its
range before it is set: the written file always loads with
:func:`aitsm_control.plant.load_simulator_params`. A clamp that moves a value by more than
round-off is recorded (:class:`Clamp`), and ``identify`` reports it as a warning and a row
of ``report.md``.

This module never imports rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aitsm_control.plant.params import ARM_PARAMS

__all__ = ['ROUND_OFF', 'Clamp', 'clamp', 'value_range']

_SPECS = {spec.name: spec for spec in ARM_PARAMS}

#: A clamp that moves a value by at most this share of its magnitude (the larger of the
#: computed value and the value it replaces) is round-off, and is not reported.
ROUND_OFF = 1e-9

#: Where a range is open at its lower bound (``> 0``), a clamped value is put this share of
#: the replaced value's magnitude above it.
OPEN_MARGIN = 1e-6


@dataclass(frozen=True)
class Clamp:
    """A value moved into its range.

    Attributes
    ----------
    name : str
        ``'field[i]'`` (per joint) or ``'field'``.
    computed : float
        The value before the clamp.
    written : float
        The value set.
    rule : str
        The range, e.g. ``'>= 0'``.
    reason : str
        What the value was computed from.
    """

    name: str
    computed: float
    written: float
    rule: str
    reason: str = ''

    def text(self, unit=''):
        """One line for the warnings."""
        unit = f' {unit}' if unit else ''
        why = f' ({self.reason})' if self.reason else ''
        return (f'{self.name} came out as {self.computed:.6g}{unit}{why}, outside its range '
                f'{self.rule}; written as {self.written:.6g}{unit}')


def _split(name):
    field, _, rest = name.partition('[')
    return field, (int(rest[:-1]) if rest else None)


def value_range(name, arm):
    """The range of one value in the simulator's schema.

    Parameters
    ----------
    name : str
        ``'field[i]'`` or ``'field'`` of :class:`~aitsm_control.plant.ArmParams`.
    arm : ArmParams
        For the rules between values (``link_com <= link_lengths``).

    Returns
    -------
    lower, upper : float
        ``-inf`` / ``inf`` where unbounded.
    lower_open, upper_open : bool
    rule : str
        The range in words.
    """
    field, joint = _split(name)
    spec = _SPECS[field]
    lower = -math.inf if spec.lower is None else float(spec.lower)
    upper = math.inf if spec.upper is None else float(spec.upper)
    rule = spec.range_text()
    if field == 'link_com':
        upper = float(arm.link_lengths[joint])
        rule = f'[0, link_lengths[{joint}] = {upper:g}]'
    return lower, upper, spec.lower_open, spec.upper_open, rule


def clamp(name, value, arm, previous=None, reason='', clamps=None):
    """``value`` inside the range of ``name``; a clamp beyond round-off is recorded.

    Parameters
    ----------
    name : str
        ``'field[i]'`` or ``'field'``.
    value : float
    arm : ArmParams
        For the rules between values.
    previous : float, optional
        The value it replaces: with ``value`` it sets the magnitude that round-off is
        measured against, and the margin above an open lower bound.
    reason : str
        What the value was computed from (for the record).
    clamps : list of Clamp, optional
        Appended to when the clamp moves the value by more than round-off.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``value`` is NaN (no range holds it).
    """
    value = float(value)
    if math.isnan(value):
        raise ValueError(f'{name}: the fit gave NaN')
    lower, upper, lower_open, upper_open, rule = value_range(name, arm)
    scale = max(abs(value), abs(previous) if previous is not None else 0.0)
    out = value
    if value < lower or (lower_open and value <= lower):
        out = lower + (OPEN_MARGIN * max(scale, 1e-9) if lower_open else 0.0)
    elif value > upper or (upper_open and value >= upper):
        out = upper - (OPEN_MARGIN * max(scale, 1e-9) if upper_open else 0.0)
    if out != value and clamps is not None and abs(out - value) > ROUND_OFF * max(scale, 1e-12):
        clamps.append(Clamp(name, value, out, rule, reason))
    return out
