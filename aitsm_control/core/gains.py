"""Validated gain sets of the paper's two control laws, and what every law's gains share.

One table, :data:`AITSM_SPECS` / :data:`ITSM_SPECS`, says for every parameter what it is, its
unit, the paper's value and its valid range. The gain classes validate against it, the ROS
node builds its ``ParameterDescriptor`` s from it and the README's parameter table is
generated from it, so the three cannot drift apart. Every law's table is in the law registry
(:data:`aitsm_control.core.registry.LAWS`); :class:`SpecGains` is the gain class of a law
whose fields are its spec table (``pid``, ``tdc``), with nothing written twice.

A violated rule raises ``ValueError`` whose message names the parameter, the value given and
the valid range, e.g.::

    ValueError: parameter 'gamma1' = 1.2 is out of range: must be in (0, 1)
"""

import math
from dataclasses import dataclass, fields

import numpy as np

# The spec class and the value kinds are the package's one parameter schema.
from .schema import NAMES, PER_JOINT, SCALAR, ParamSpec

__all__ = ['AITSM_SPECS', 'ITSM_SPECS', 'NAMES', 'PER_JOINT', 'SCALAR', 'STRUCTURAL_GAINS',
           'AitsmGains', 'ItsmGains', 'ParamSpec', 'SpecGains', 'check_common',
           'parse_parameters']

#: Gains that fix the size of the law's state (its history buffers): read-only in the node.
STRUCTURAL_GAINS = ('joint_names', 'eta')


def _spec(name, kind, unit, description, paper=None, lower=None, lower_open=False,
          upper=None, upper_open=False, note='', default=None, **more):
    return ParamSpec(name, kind, unit, description, paper, lower, lower_open, upper,
                     upper_open, note, paper if default is None else default,
                     read_only=name in STRUCTURAL_GAINS, **more)


_POSITIVE = {'lower': 0.0, 'lower_open': True}
_NON_NEGATIVE = {'lower': 0.0}
# Upper bounds: each description says why a larger value is meaningless; where a bound
# holds for an arm like the paper's only (40 N m drives, a 0.045 deg encoder, a 49 Hz cable
# mode, 1 kHz), the range is wider and the text names the paper arm's limit, so that a
# params file for another arm passes. docs/law.md, "Gain bounds", has what a 200 ms burst
# at and beyond each bound does to the simulated arm. They refuse absurd values (1e300);
# the law's health check (laws.py) catches what a set of bounded gains can still do.
_UNIT_OPEN = {'lower': 0.0, 'lower_open': True, 'upper': 1.0, 'upper_open': True}

_JOINT_NAMES = _spec('joint_names', NAMES, '-', 'Joints the law controls, in this order.',
                     ['joint1', 'joint2'])
_COMMON_HEAD = [
    _JOINT_NAMES,
    _spec('alpha', PER_JOINT, '-', 'Gain on sig(de)^gamma1 in the manifold integrand (6). At '
          'most 100 (50 x the paper): k_hat alpha sig(de) feeds encoder velocity noise '
          'straight into the acceleration demand.', [2.0, 2.0], **_POSITIVE, upper=100.0),
    _spec('beta', PER_JOINT, '-', 'Gain on sig(e)^gamma2 in the manifold integrand (6). At '
          'most 100 (50 x the paper), as alpha.', [1.0, 2.0], **_POSITIVE, upper=100.0),
    _spec('gamma1', SCALAR, '-', 'Fractional power of (6); gamma2 = gamma1/(2 - gamma1).',
          0.8, **_UNIT_OPEN),
    _spec('rho1', PER_JOINT, '1/s', 'Linear reaching-law gain rho1*s (8). At most 1000, one '
          "per sample at 1 kHz; on the paper's arm keep it below 100, a third of its 49 Hz "
          'cable mode (308 rad/s): a faster reaching law excites it.',
          [1.8, 1.2], **_NON_NEGATIVE, upper=1000.0),
]
_COMMON_TAIL = [
    _spec('m_bar', PER_JOINT, 'kg m^2', 'Constant inertia estimate of TDE (4), (14); '
          'needs 0 < m_bar < 2 M(q), the joint-side inertia of the arm. At most 1000; on the '
          "paper's arm at most 0.1: beyond, that fails on its joint 2 (M = 0.036 on the "
          'simulated arm).', [0.012, 0.012], **_POSITIVE, upper=1000.0),
    _spec('eta', SCALAR, 's', 'TDE delay (13); a whole number of sample periods, d = eta/dt. '
          'At most 0.1 s: five periods of the 49 Hz cable mode, far past where w(t - eta) '
          'estimates w(t).', 0.002, **_POSITIVE, upper=0.1),
    _spec('boundary', PER_JOINT, 'rad/s', 'Boundary layer of sat(s/boundary), which replaces '
          "sgn(s) as in the paper's experiments. At most 100: wider, sat stays linear for "
          'every |s| of a moving arm.', [0.06, 0.06], **_POSITIVE, upper=100.0),
    _spec('effort_limit', PER_JOINT, 'N m', 'Output clip |tau| <= effort_limit; the clipped '
          "torque is what TDE remembers. At most 1e4 (250 x the paper arm's 42 N m).", None,
          **_POSITIVE, upper=1e4, default=40.0,
          note='not in the paper: 1.27 N m x 33 reduction, less losses'),
    _spec('velocity_cutoff_hz', SCALAR, 'Hz', 'First-order low-pass on the differenced joint '
          'velocity; 0 = off.', None, **_NON_NEGATIVE, default=10.0,
          note='not in the paper, which mentions filters but gives no cutoff; see README '
          '"Filters"'),
    _spec('acceleration_cutoff_hz', SCALAR, 'Hz', 'First-order low-pass on the TDE '
          'acceleration (14); 0 = off.', None, **_NON_NEGATIVE, default=10.0,
          note='not in the paper, which mentions filters but gives no cutoff; see README '
          '"Filters"'),
]

AITSM_SPECS = _COMMON_HEAD + [
    _spec('rho2', PER_JOINT, '1/s', 'Fast-TSM reaching-law gain rho2*sig(s)^lambda (8). At '
          "most 1000, as rho1 (on the paper's arm below 100).", [0.35, 0.25], **_NON_NEGATIVE,
          upper=1000.0),
    _spec('lambda', SCALAR, '-', 'Power of the fast-TSM reaching term (8).', 0.8,
          **_UNIT_OPEN),
    _spec('mu1', PER_JOINT, '1/rad', 'Growth rate of theta when |s| > delta (9). At most '
          '1000: at |s| = 0.2 rad/s theta would cross 0..0.2 in one sample, switching instead '
          'of adapting.', [4.5, 9.0], **_POSITIVE, upper=1000.0),
    _spec('mu2', PER_JOINT, '1/rad', 'Decay rate of theta when |s| <= delta (9); mu2 > mu1. '
          'At most 1000, as mu1.', [9.0, 12.0], **_POSITIVE, upper=1000.0),
    _spec('theta_max', PER_JOINT, '-', 'Upper bound of the adaptive variable theta (9). At '
          'most 10 (50 x the paper): with k2, k4 <= 100 the adaptive gains span at most '
          'x1000.', [0.2, 0.2], **_POSITIVE, upper=10.0),
    _spec('delta', PER_JOINT, 'rad/s', 'Dead band Delta of the adaptive law (9) on |s|. At '
          'most 10 (50 x the largest |s| of the paper runs): wider, theta never grows.',
          [0.025, 0.03], **_POSITIVE, upper=10.0),
    _spec('theta0', PER_JOINT, '-', 'Initial theta; 0 <= theta0 <= theta_max.', [0.0, 0.0],
          **_NON_NEGATIVE, upper=10.0),
    _spec('k1', PER_JOINT, '1/s', 'Base manifold gain, k_hat = k1 (1 + k2 theta) (10). At '
          'most 10 (25 x the paper): k_hat g feeds the integrand, and with it encoder noise, '
          'straight into the acceleration demand.', [0.2, 0.4], **_POSITIVE, upper=10.0),
    _spec('k2', PER_JOINT, '-', 'Adaptive share of the manifold gain (10). At most 100.',
          [5.0, 2.5], **_NON_NEGATIVE, upper=100.0),
    _spec('k3', PER_JOINT, 'rad/s^2', 'Base switching gain, rho3_hat = k3 (1 + k4 theta) '
          '(10). At most 10 (20 x the paper): its gain in the boundary layer, k3/boundary, '
          'then nears the cable mode. Also m_bar k3 (1 + k4 theta_max) <= effort_limit.',
          [0.5, 0.5], **_NON_NEGATIVE, upper=10.0),
    _spec('k4', PER_JOINT, '-', 'Adaptive share of the switching gain (10). At most 100.',
          [1.0, 1.0], **_NON_NEGATIVE, upper=100.0),
] + _COMMON_TAIL

ITSM_SPECS = _COMMON_HEAD + [
    _spec('mu', PER_JOINT, '1/rad', 'Growth rate of theta when |s| > delta; theta never '
          'decreases (17). At most 1000: at |s| = 0.2 rad/s theta would grow 0.2 per sample.',
          [0.02, 0.1], **_POSITIVE, upper=1000.0),
    _spec('delta', PER_JOINT, 'rad/s', 'Dead band on |s| below which theta holds. At most 10 '
          '(50 x the largest |s| of the paper runs): wider, theta never grows.',
          [0.035, 0.04], **_POSITIVE, upper=10.0),
    _spec('theta0', PER_JOINT, '-', 'Initial theta. At most 1000; also m_bar k3 '
          '(1 + k4 theta0) <= effort_limit.', [4.0, 3.0], **_NON_NEGATIVE, upper=1000.0),
    _spec('k1', PER_JOINT, '1/s', 'Constant manifold gain of (18). At most 10, as for the '
          'proposed law.', [0.2, 0.4], **_POSITIVE, upper=10.0),
    _spec('k3', PER_JOINT, 'rad/s^2', 'Base switching gain, A_hat = k3 (1 + k4 theta). At '
          'most 10, as for the proposed law. Also m_bar k3 (1 + k4 theta0) <= '
          'effort_limit.', [0.5, 0.5], **_NON_NEGATIVE, upper=10.0),
    _spec('k4', PER_JOINT, '-', 'Adaptive share of the switching gain. At most 10: with '
          'theta0 = 4 it multiplies A_hat by up to 41.', [1.0, 1.0], **_NON_NEGATIVE,
          upper=10.0),
] + _COMMON_TAIL

# Kept for callers written before ParamSpec.parse existed; use spec.parse(value, n_joints).
def _parse_number(spec, value):
    return spec.parse(value)


def _parse_per_joint(spec, value, n_joints):
    return spec.parse(value, n_joints)


def parse_parameters(kind, params, kind_name=None):
    """Check a parameter mapping against the spec table of ``kind``.

    Parameters
    ----------
    kind : str or sequence of ParamSpec
        A ``controller_type`` of the law registry, or a law's spec table itself.
    params : mapping
        Must hold every key of the spec table; other keys are ignored (a params file also
        holds the node's own settings such as ``rate_hz``).

    Returns
    -------
    dict
        Parsed values: tuples of names, floats, read-only ``(n,)`` float ndarrays.

    Raises
    ------
    ValueError
        Naming the first missing or invalid key, its value and the valid range.
    """
    if isinstance(kind, str):
        from .registry import get_law

        specs = get_law(kind).specs
    else:
        specs, kind = kind, kind_name
    missing = [s.name for s in specs if s.name not in params]
    if missing:
        raise ValueError(f'missing parameter(s) {", ".join(map(repr, missing))} for '
                         f'controller kind {kind!r}')
    names = _JOINT_NAMES.parse(params['joint_names'])
    return {spec.name: spec.parse(params[spec.name], len(names)) for spec in specs}


def _check_switching(g, theta, theta_name):
    """``m_bar k3 (1 + k4 theta) <= effort_limit``: the switching term fits the drive.

    A switching term whose amplitude alone exceeds the effort limit makes the law bang-bang
    at full torque; the law's health check faults on it every tick, so such gains are
    refused here instead (``theta`` is ``theta_max`` for the proposed law, ``theta0`` for
    Controller 2, whose theta grows from there).
    """
    amplitude = g.m_bar * g.k3 * (1.0 + g.k4 * theta)
    if np.any(amplitude > g.effort_limit):
        raise ValueError(f"parameter 'k3' = {g.k3.tolist()!r} is out of range: must satisfy "
                         f'm_bar k3 (1 + k4 {theta_name}) <= effort_limit per joint (that '
                         f'is {amplitude.tolist()!r} N m, effort_limit = '
                         f'{g.effort_limit.tolist()!r})')


def check_common(g, dt, eta=True, cutoffs=('velocity_cutoff_hz', 'acceleration_cutoff_hz')):
    """The rules every law's gains share: ``dt > 0``; ``eta`` (if the law has a time-delay
    estimate) a whole multiple of ``dt``; every filter cutoff below the Nyquist frequency.

    Raises
    ------
    ValueError
        Naming the parameter, its value and the rule.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'sample period dt = {dt!r}: must be a positive number [s]')
    d = round(g.eta / dt) if eta else 1
    if eta and (d < 1 or abs(d * dt - g.eta) > 1e-9 * max(1.0, g.eta / dt) * dt):
        raise ValueError(f"parameter 'eta' = {g.eta!r} is out of range: must be a "
                         f'positive whole multiple of the sample period dt = {dt!r} s')
    nyquist = 0.5 / dt
    for name in cutoffs:
        fc = getattr(g, name)
        if fc >= nyquist:
            raise ValueError(f'parameter {name!r} = {fc!r} is out of range: must be 0 (off) '
                             f'or below the Nyquist frequency {nyquist:g} Hz')


class _GainsBase:
    """Behaviour shared by both gain classes (a mixin of frozen dataclasses)."""

    kind = ''
    specs = ()

    @classmethod
    def from_mapping(cls, params, dt):
        """Build validated gains from a ``ros__parameters`` mapping.

        Parameters
        ----------
        params : mapping
            Keys of the law's spec table ``cls.specs``; others are ignored.
        dt : float
            Sample period [s] the law runs at (``eta`` must be a multiple of it).

        Raises
        ------
        ValueError
            Naming the offending parameter, its value and the valid range.
        """
        parsed = parse_parameters(cls.specs, params, cls.kind)
        gains = cls(dt=float(dt), **parsed)
        gains.check()
        return gains

    @property
    def n_joints(self):
        """Number of joints."""
        return len(self.joint_names)

    @property
    def gamma2(self):
        """``gamma2 = gamma1 / (2 - gamma1)`` (6)."""
        return self.gamma1 / (2.0 - self.gamma1)

    @property
    def delay_ticks(self):
        """TDE delay in samples, ``d = round(eta / dt)``."""
        return round(self.eta / self.dt)

    def to_mapping(self):
        """The gains as plain Python values (lists, floats), keyed like a params file."""
        out = {}
        for f in fields(self):
            if f.name == 'dt':
                continue
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else (
                v.tolist() if isinstance(v, np.ndarray) else v)
        return out

    def replace(self, **changes):
        """A validated copy with some parameters changed (same rules as :meth:`from_mapping`)."""
        params = self.to_mapping()
        params.update(changes)
        return type(self).from_mapping(params, self.dt)


@dataclass(frozen=True, eq=False)
class AitsmGains(_GainsBase):
    """Gains of the TDE-AITSM law, eqs. (6)-(15); see :data:`AITSM_SPECS` for each field.

    Per-joint fields are read-only ``(n,)`` float ndarrays. Build with :meth:`from_mapping`.
    """

    kind = 'aitsm'
    specs = AITSM_SPECS
    dt: float
    joint_names: tuple
    alpha: np.ndarray
    beta: np.ndarray
    gamma1: float
    rho1: np.ndarray
    rho2: np.ndarray
    mu1: np.ndarray
    mu2: np.ndarray
    theta_max: np.ndarray
    delta: np.ndarray
    theta0: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    m_bar: np.ndarray
    eta: float
    boundary: np.ndarray
    effort_limit: np.ndarray
    velocity_cutoff_hz: float
    acceleration_cutoff_hz: float
    # 'lambda' is a Python keyword: the field is lam, the parameter name stays 'lambda'.
    lam: float = 0.8

    def __init__(self, dt, joint_names, **values):
        object.__setattr__(self, 'dt', dt)
        object.__setattr__(self, 'joint_names', joint_names)
        object.__setattr__(self, 'lam', values.pop('lambda', values.pop('lam', None)))
        for k, v in values.items():
            object.__setattr__(self, k, v)

    def check(self):
        """Cross-parameter rules of (9): mu2 > mu1, 0 <= theta0 <= theta_max; eta, cutoffs;
        the switching term within the effort limit."""
        check_common(self, self.dt)
        if np.any(self.mu2 <= self.mu1):
            raise ValueError(f"parameter 'mu2' = {self.mu2.tolist()!r} is out of range: "
                             f'must satisfy mu2 > mu1 > 0 per joint (mu1 = '
                             f'{self.mu1.tolist()!r})')
        if np.any(self.theta0 > self.theta_max):
            raise ValueError(f"parameter 'theta0' = {self.theta0.tolist()!r} is out of "
                             f'range: must satisfy 0 <= theta0 <= theta_max per joint '
                             f'(theta_max = {self.theta_max.tolist()!r})')
        _check_switching(self, self.theta_max, 'theta_max')

    def to_mapping(self):
        out = super().to_mapping()
        out['lambda'] = out.pop('lam')
        return out


@dataclass(frozen=True, eq=False)
class ItsmGains(_GainsBase):
    """Gains of Controller 2, the package's reading of [52] with TDE (docs/law.md).

    See :data:`ITSM_SPECS` for each field. Build with :meth:`from_mapping`.
    """

    kind = 'itsm'
    specs = ITSM_SPECS
    dt: float
    joint_names: tuple
    alpha: np.ndarray
    beta: np.ndarray
    gamma1: float
    rho1: np.ndarray
    mu: np.ndarray
    delta: np.ndarray
    theta0: np.ndarray
    k1: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    m_bar: np.ndarray
    eta: float
    boundary: np.ndarray
    effort_limit: np.ndarray
    velocity_cutoff_hz: float
    acceleration_cutoff_hz: float

    def check(self):
        """Cross-parameter rules: eta a multiple of dt, cutoffs below Nyquist, the switching
        term at theta0 within the effort limit."""
        check_common(self, self.dt)
        _check_switching(self, self.theta0, 'theta0')


class SpecGains(_GainsBase):
    """Gains whose fields are the parameters of the class's spec table, nothing repeated.

    A subclass sets ``kind``, ``specs`` (its spec table, ``joint_names`` first) and
    :meth:`check` (its cross-parameter rules); per-joint fields are read-only ``(n,)`` float
    ndarrays, names a tuple, scalars floats, strings str. Immutable: change them with
    :meth:`~_GainsBase.replace`.
    """

    def __init__(self, dt, joint_names, **values):
        object.__setattr__(self, 'dt', dt)
        object.__setattr__(self, 'joint_names', joint_names)
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError(f'{type(self).__name__} is immutable: use replace()')

    def to_mapping(self):
        """The gains as plain Python values (lists, floats), keyed like a params file."""
        out = {}
        for spec in self.specs:
            v = getattr(self, spec.name)
            out[spec.name] = list(v) if isinstance(v, tuple) else (
                v.tolist() if isinstance(v, np.ndarray) else v)
        return out

    def check(self):
        """Cross-parameter rules (none by default beyond the spec table)."""
