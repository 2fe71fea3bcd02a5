"""The paper's run matrix (Section IV-B) as data; docs/results.md describes it.

Scenario one tracks a sinusoid of period T = 40, 30 and 20 s with no payload; scenario two
tracks T = 40 s with a 0.5 kg payload at the tip (the plant carries it, the controller is
not told). Each is run with the proposed law (``aitsm``) and Controller 2 (``itsm``): eight
runs, :data:`PAPER_MATRIX`. :data:`MATRIX` holds the same runs for every law of the
registry (``pid``, ``tdc`` beside the paper's two), for ``trial --controller``. Every run
lasts two periods and is scored over the second, ``[T, 2T)``, as the paper does, so that
the start-up transient from the non-zero initial position (the simulator's
``initial_positions``, (5 deg, -5 deg) by default) is not part of the metrics.

The reference amplitude is not given in the paper; 30 deg per joint about 0 is the
package's assumption.

This module never imports rclpy.

Examples
--------
>>> from aitsm_control.trials.scenarios import PAPER_MATRIX, select_runs
>>> len(PAPER_MATRIX)
8
>>> [r.name for r in select_runs(controllers=['aitsm'], periods=[20])]
['one_aitsm_T20']
"""

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from aitsm_control.core import CONTROLLER_KINDS, LAWS, SinusoidReference

#: Reference amplitude per joint [deg] (an assumption: the paper does not state it).
DEFAULT_AMPLITUDE_DEG = (30.0, 30.0)

#: Periods of scenario one [s], in the order of the paper's tables.
SCENARIO_ONE_PERIODS_S = (40.0, 30.0, 20.0)

#: Period [s] and tip payload [kg] of scenario two.
SCENARIO_TWO_PERIOD_S = 40.0
SCENARIO_TWO_PAYLOAD_KG = 0.5

#: Scenario names of the matrix, in the paper's order.
SCENARIOS = ('one', 'two')

#: Not part of the matrix: a multi-sine that excites the arm for ``identify``
#: (:mod:`aitsm_control.identification.excitation`), ``trial --scenario excitation``.
EXCITATION_SCENARIO = 'excitation'

#: Display names of the laws, as the paper's tables call them.
CONTROLLER_LABELS = {kind: law.label for kind, law in LAWS.items()}


def _per_joint(value, name):
    out = tuple(float(v) for v in np.atleast_1d(np.asarray(value, dtype=float)).ravel())
    if not out or not all(math.isfinite(v) for v in out):
        raise ValueError(f'{name} = {value!r}: must be one finite number or a list of them')
    return out


def _for_joints(values, n_joints, name):
    """``values`` for n joints: as they are if there are n, else one value repeated."""
    if len(values) == n_joints:
        return tuple(values)
    if len(set(values)) == 1:
        return (values[0],) * n_joints
    raise ValueError(f'{name} = {list(values)!r} has {len(values)} values for an arm of '
                     f'{n_joints} joints: give one value for every joint or {n_joints}')


@dataclass(frozen=True)
class RunSpec:
    """One run of a trial: which law, which reference, which payload, how long.

    Parameters
    ----------
    controller : {'aitsm', 'itsm'}
        The proposed law or Controller 2.
    scenario : str
        ``'one'`` or ``'two'`` for the paper's matrix; any other non-empty name for a
        custom run (tests, studies).
    period_s : float
        Period T of the sinusoidal reference [s], > 0.
    payload_kg : float
        Tip payload carried by the simulated arm [kg], >= 0. It replaces the simulator
        file's ``payload_kg`` for this run.
    amplitude_deg : float or tuple of float
        Reference amplitude per joint [deg]; one value (or equal values) means every joint
        (:meth:`for_joints`).
    offset_deg : float or tuple of float
        Reference offset per joint [deg], likewise.
    n_periods : int
        Length of the run in periods, >= 1. The metrics cover the last period.

    Raises
    ------
    ValueError
        A field out of range; the message names it.
    """

    controller: str
    scenario: str
    period_s: float
    payload_kg: float = 0.0
    amplitude_deg: tuple = field(default=DEFAULT_AMPLITUDE_DEG)
    offset_deg: tuple = field(default=(0.0, 0.0))
    n_periods: int = 2

    def __post_init__(self):
        if self.controller not in CONTROLLER_KINDS:
            raise ValueError(f'controller = {self.controller!r}: must be one of '
                             f'{", ".join(CONTROLLER_KINDS)}')
        if not isinstance(self.scenario, str) or not self.scenario:
            raise ValueError(f'scenario = {self.scenario!r}: must be a non-empty string')
        period = float(self.period_s)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f'period_s = {self.period_s!r}: must be a finite number > 0 [s]')
        payload = float(self.payload_kg)
        if not (math.isfinite(payload) and payload >= 0.0):
            raise ValueError(f'payload_kg = {self.payload_kg!r}: must be a finite number >= 0')
        if isinstance(self.n_periods, bool) or int(self.n_periods) != self.n_periods \
                or self.n_periods < 1:
            raise ValueError(f'n_periods = {self.n_periods!r}: must be an integer >= 1')
        object.__setattr__(self, 'period_s', period)
        object.__setattr__(self, 'payload_kg', payload)
        object.__setattr__(self, 'n_periods', int(self.n_periods))
        object.__setattr__(self, 'amplitude_deg',
                           _per_joint(self.amplitude_deg, 'amplitude_deg'))
        object.__setattr__(self, 'offset_deg', _per_joint(self.offset_deg, 'offset_deg'))

    def for_joints(self, n_joints, offset_deg=None):
        """This run for an arm of ``n_joints`` joints.

        Parameters
        ----------
        n_joints : int
        offset_deg : sequence of float, optional
            Replaces the offset (e.g. an arm's start pose, so that the sinusoid starts
            where the arm is held) [deg].

        Returns
        -------
        RunSpec
            Amplitude and offset with one value per joint.

        Raises
        ------
        ValueError
            Neither one value for every joint nor ``n_joints`` of them.
        """
        offset = self.offset_deg if offset_deg is None else _per_joint(offset_deg, 'offset_deg')
        return dataclasses.replace(
            self, amplitude_deg=_for_joints(self.amplitude_deg, n_joints, 'amplitude_deg'),
            offset_deg=_for_joints(offset, n_joints, 'offset_deg'))

    @property
    def name(self):
        """Short identifier, e.g. ``'one_aitsm_T40'`` (used in file names and logs)."""
        return f'{self.scenario}_{self.controller}_T{self.period_s:g}'

    @property
    def label(self):
        """Human-readable description, e.g. ``'Proposed, scenario one, T = 40 s'``."""
        load = f', {self.payload_kg:g} kg payload' if self.payload_kg else ''
        return (f'{CONTROLLER_LABELS[self.controller]}, scenario {self.scenario}, '
                f'T = {self.period_s:g} s{load}')

    @property
    def duration_s(self):
        """Length of the run [s]: ``n_periods * period_s``."""
        return self.n_periods * self.period_s

    @property
    def window_s(self):
        """Metric window ``(start, stop)`` [s]: the last period, ``[(n-1) T, n T)``."""
        return ((self.n_periods - 1) * self.period_s, self.n_periods * self.period_s)

    def reference(self):
        """The sinusoidal reference of this run (rad units).

        Returns
        -------
        SinusoidReference
            ``qd_i(t) = offset_i + amplitude_i sin(2 pi t / T)``.
        """
        return SinusoidReference(np.radians(self.amplitude_deg), self.period_s,
                                 np.radians(self.offset_deg))

    def metadata(self):
        """The run's description as a plain dict (goes into every run record)."""
        return {
            'name': self.name,
            'controller': self.controller,
            'scenario': self.scenario,
            'period_s': self.period_s,
            'payload_kg': self.payload_kg,
            'amplitude_deg': list(self.amplitude_deg),
            'offset_deg': list(self.offset_deg),
            'n_periods': self.n_periods,
            'duration_s': self.duration_s,
            'window_s': list(self.window_s),
        }


#: The paper's two laws, the default of :func:`select_runs`.
PAPER_LAWS = ('aitsm', 'itsm')


def _build_matrix(kinds):
    runs = []
    for period in SCENARIO_ONE_PERIODS_S:
        for kind in kinds:
            runs.append(RunSpec(kind, 'one', period, 0.0))
    for kind in kinds:
        runs.append(RunSpec(kind, 'two', SCENARIO_TWO_PERIOD_S, SCENARIO_TWO_PAYLOAD_KG))
    return tuple(runs)


#: The eight runs of the paper's Section IV-B, in the order of its tables.
PAPER_MATRIX = _build_matrix(PAPER_LAWS)
#: The same runs for every law of the registry.
MATRIX = _build_matrix(CONTROLLER_KINDS)

#: Every period that occurs in the matrix [s].
MATRIX_PERIODS_S = tuple(sorted({r.period_s for r in PAPER_MATRIX}, reverse=True))


def select_runs(controllers=None, periods=None, scenarios=None):
    """The part of :data:`PAPER_MATRIX` that matches every given filter, and runs at other
    periods.

    Parameters
    ----------
    controllers : iterable of str, optional
        Laws of the registry (``aitsm``, ``itsm``, ``pid``, ``tdc``); default the paper's
        two.
    periods : iterable of float, optional
        Periods [s], any > 0; default those of the matrix (:data:`MATRIX_PERIODS_S`). A
        period of the matrix selects its runs; any other adds a run of each selected
        scenario at that period (scenario one if none is named), after the matrix's.
    scenarios : iterable of str, optional
        Subset of ``('one', 'two')``; default both.

    Returns
    -------
    tuple of RunSpec
        In matrix order, then the other periods' runs in the order given.

    Raises
    ------
    ValueError
        An unknown controller or scenario, a period that is not a finite number > 0, or
        filters that leave no run (e.g. scenario two, which has only T = 40 s in the
        matrix, with T = 20 s).
    """
    if controllers is not None:
        controllers = set(controllers)
        bad = sorted(controllers - set(CONTROLLER_KINDS))
        if bad:
            raise ValueError(f'unknown controller(s) {", ".join(bad)}: choose from '
                             f'{", ".join(CONTROLLER_KINDS)}')
    named_scenarios = scenarios is not None
    if scenarios is not None:
        scenarios = set(scenarios)
        bad = sorted(scenarios - set(SCENARIOS))
        if bad:
            raise ValueError(f'unknown scenario(s) {", ".join(bad)}: choose from '
                             f'{", ".join(SCENARIOS)}')
    other_periods = []
    if periods is not None:
        periods = [float(p) for p in periods]
        bad = [p for p in periods if not (math.isfinite(p) and p > 0.0)]
        if bad:
            raise ValueError(f'period(s) {", ".join(f"{p:g}" for p in bad)}: must be finite '
                             'numbers > 0 [s]')
        other_periods = list(dict.fromkeys(p for p in periods if p not in MATRIX_PERIODS_S))
        periods = {p for p in periods if p in MATRIX_PERIODS_S}
    runs = tuple(r for r in (PAPER_MATRIX if controllers is None else MATRIX)
                 if (controllers is None or r.controller in controllers)
                 and (periods is None or r.period_s in periods)
                 and (scenarios is None or r.scenario in scenarios))
    wanted = PAPER_LAWS if controllers is None else controllers
    kinds = [k for k in CONTROLLER_KINDS if k in wanted]
    for period in other_periods:
        for scenario in SCENARIOS:
            if (scenario in scenarios) if named_scenarios else scenario == 'one':
                payload = SCENARIO_TWO_PAYLOAD_KG if scenario == 'two' else 0.0
                runs += tuple(RunSpec(kind, scenario, period, payload) for kind in kinds)
    if not runs:
        raise ValueError('no run of the matrix matches: scenario one has T = '
                         f'{", ".join(f"{p:g}" for p in SCENARIO_ONE_PERIODS_S)} s, scenario '
                         f'two only T = {SCENARIO_TWO_PERIOD_S:g} s')
    return runs
