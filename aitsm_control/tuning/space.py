"""The search space of ``tune``: every gain of a law's spec table, within its valid range.

The space is built from the law's spec table (:data:`aitsm_control.core.LAWS`), so a gain
added there is searched without a change here; a law's ``tune_held`` gains are held like the
filters below, and its ``tune_ranges`` replace the default range of a gain. Each per-joint
gain is searched per joint (one search dimension per joint), each scalar gain as one
dimension.

Left out, and held at the value of the base params file:

- ``joint_names`` and ``eta``: structural (read-only in the node; ``eta`` fixes the TDE
  delay ``d = eta/dt`` and the length of the law's history);
- ``effort_limit``: a safety limit of the drive, not a gain (``--fix`` may pin another);
- ``velocity_cutoff_hz`` and ``acceleration_cutoff_hz``: the measurement chain. Both laws
  see the arm through the same filters, so a comparison of the laws holds them fixed;
  ``--space`` opens them.

Default ranges, around the paper's value ``p`` of each gain (:data:`RANGE_FACTOR`):

- a fractional power (``gamma1``, ``lambda``, valid range (0, 1)): the valid interval less
  5 % of its width at each end, uniform;
- every other gain: ``[p/10, 10 p]``, log-uniform, cut to the spec table's bounds where it
  has them (upper bounds included).

Cross-parameter rules are built into the parametrisation, so that every sample is valid:

- ``mu2 > mu1``: ``mu2`` is searched as its log-position ``u`` in ``(mu1, hi]``:
  ``log mu2 = log max(lo, mu1 (1 + MIN_GAP)) + u (log hi - log max(...))``, ``u`` in [0, 1];
- ``theta0 <= theta_max``: ``theta0`` is searched as a share ``u`` in [0, 1] of the part
  of its range below ``theta_max``: ``theta0 = lo + u (min(hi, theta_max) - lo)``; the
  paper's ``theta0 = 0`` is ``u = 0``;
- ``m_bar k3 (1 + k4 theta) <= effort_limit`` (``theta`` = ``theta_max`` for the proposed
  law, ``theta0`` for Controller 2: a switching term larger than the drive would only
  saturate it): ``k3`` is searched as its log-position ``u`` in ``[lo, min(hi, cap)]``
  with ``cap = effort_limit (1 - 1e-6) / (m_bar (1 + k4 theta))``; where the cap is below
  ``lo``, ``k3`` is the cap.

This module never imports rclpy.

Why one module of some 500 lines: the search space of both laws, with the
parametrisation that keeps every sample valid, is one table of rules.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..core import get_law
from ..core.schema import NAMES, PER_JOINT, SCALAR, STRING

#: Parameters never searched: the structure of the law and of its node.
STRUCTURAL = ('joint_names', 'eta')
#: Held at the base file's value unless ``--space`` opens them (see the module docstring).
FIXED_BY_DEFAULT = ('effort_limit', 'velocity_cutoff_hz', 'acceleration_cutoff_hz')
#: Refused by ``--space``: a safety limit is not a gain to optimise.
NOT_SEARCHABLE = STRUCTURAL + ('effort_limit',)
#: Default search range of a one-sided gain: ``[p / RANGE_FACTOR, p * RANGE_FACTOR]``.
RANGE_FACTOR = 10.0
#: Share of a two-sided valid interval left out at each end of its default range.
EDGE_MARGIN = 0.05
#: Smallest relative gap ``mu2 / mu1 - 1`` a sample may have (the rule is strict).
MIN_GAP = 1e-3
#: Relative distance below which a sampled gain is taken to be the base file's value.
SNAP = 1e-12
#: Relative margin below the effort limit kept by the switching rule's cap on k3.
SWITCHING_MARGIN = 1e-6
#: Ordered pairs (smaller, larger, strict) the parametrisation keeps in order.
ORDERED_PAIRS = (('mu1', 'mu2', True), ('theta0', 'theta_max', False))


@dataclass(frozen=True)
class Range:
    """A search range of one gain (all joints alike, or one per joint)."""

    lo: float
    hi: float
    log: bool

    def __post_init__(self):
        object.__setattr__(self, 'lo', float(self.lo))
        object.__setattr__(self, 'hi', float(self.hi))


@dataclass(frozen=True)
class Dimension:
    """One search dimension: a gain on one joint (``joint`` 0-based) or a scalar gain.

    ``share`` dimensions sample ``u`` in [0, 1], mapped onto a range that depends on the
    partner gain of an :data:`ORDERED_PAIRS` entry; the others sample the gain itself.
    """

    gain: str
    joint: int | None
    lo: float
    hi: float
    log: bool
    share: bool = False

    @property
    def param_name(self):
        """The name optuna stores: ``k3[1]`` (1-based joint), ``gamma1``, ``mu2[1]:u``."""
        name = self.gain if self.joint is None else f'{self.gain}[{self.joint + 1}]'
        return f'{name}:u' if self.share else name


class SpaceError(ValueError):
    """A ``--space`` or ``--fix`` entry that cannot be used; the message names it."""


def _spec_map(kind):
    return {s.name: s for s in get_law(kind).specs}


def _paper_array(spec, base, n_joints):
    value = base.get(spec.name, spec.default) if base is not None else spec.default
    return np.broadcast_to(np.asarray(value, dtype=float), (n_joints,)).copy() \
        if spec.kind == PER_JOINT else float(value)


def _valid_interval(spec):
    """(lo, hi) of the spec's closed-up valid range, open ends moved inwards a hair."""
    lo = -math.inf if spec.lower is None else spec.lower
    hi = math.inf if spec.upper is None else spec.upper
    if spec.lower is not None and spec.lower_open:
        lo = math.nextafter(lo, math.inf)
    if spec.upper is not None and spec.upper_open:
        hi = math.nextafter(hi, -math.inf)
    return lo, hi


def is_uniform(spec):
    """Whether a gain is searched uniformly: a fractional power, valid range (0, 1)."""
    return spec.lower == 0.0 and spec.upper == 1.0


def default_range(spec, paper):
    """The default search range of one gain of paper value ``paper`` (scalar).

    Raises
    ------
    SpaceError
        If the gain has no default range (a paper value of 0 on a gain that is not part
        of an ordered pair): give one with ``--space``.
    """
    lo_valid, hi_valid = _valid_interval(spec)
    if is_uniform(spec):
        width = spec.upper - spec.lower
        return Range(max(lo_valid, spec.lower + EDGE_MARGIN * width),
                     min(hi_valid, spec.upper - EDGE_MARGIN * width), log=False)
    if not paper > 0.0:
        raise SpaceError(f'gain {spec.name!r} has the value {paper:g}, which gives no '
                         'log-uniform range around it: give one with --space '
                         f'{spec.name}=LO:HI')
    lo = max(paper / RANGE_FACTOR, lo_valid)
    hi = min(paper * RANGE_FACTOR, hi_valid)
    if not lo < hi:
        raise SpaceError(f'gain {spec.name!r}: the spec table leaves no room around '
                         f'{paper:g} (valid range {spec.range_text()})')
    return Range(lo, hi, log=True)


def check_range(spec, lo, hi, share=False):
    """A ``--space`` range for ``spec``, checked against its valid range.

    Raises
    ------
    SpaceError
        ``lo >= hi``, an end outside the valid range, or ``lo <= 0`` on a gain searched
        log-uniformly.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise SpaceError(f'--space {spec.name}={lo:g}:{hi:g}: need finite LO < HI '
                         f'(to pin a gain use --fix {spec.name}=VALUE)')
    for end in (lo, hi):
        if not bool(spec.in_range(np.asarray(end))):
            raise SpaceError(f'--space {spec.name}={lo:g}:{hi:g} is outside the valid range: '
                             f'{spec.name} must be in {spec.range_text()} [{spec.unit}]')
    log = not is_uniform(spec) and not share
    if log and not lo > 0.0:
        raise SpaceError(f'--space {spec.name}={lo:g}:{hi:g}: {spec.name} is searched '
                         f'log-uniformly, so LO must be > 0 (to pin it at 0 use --fix '
                         f'{spec.name}=0)')
    return Range(float(lo), float(hi), log)


def parse_range_text(name, text):
    """``'LO:HI'`` (every joint) or ``'LO:HI,LO:HI'`` (one per joint) into pairs."""
    out = []
    for part in text.split(','):
        pieces = part.split(':')
        if len(pieces) != 2:
            raise SpaceError(f'--space {name}={text}: expected LO:HI, or LO:HI,LO:HI per joint')
        try:
            out.append((float(pieces[0]), float(pieces[1])))
        except ValueError:
            raise SpaceError(f'--space {name}={text}: LO and HI must be numbers') from None
    return out


class SearchSpace:
    """The search space of one law, from its spec table and a base params mapping.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}
    base : mapping
        ``ros__parameters`` of the base params file (the paper's gains by default); the
        centre of the default ranges and the values of every gain not searched.
    space : mapping of str to str, optional
        ``--space`` entries, gain name to ``'LO:HI'`` or ``'LO:HI,LO:HI'``.
    fix : mapping of str to object, optional
        ``--fix`` entries, gain name to a value (scalar, or one per joint for a per-joint
        gain; a scalar is used on every joint).

    Raises
    ------
    SpaceError
        An unknown or structural gain, a gain both in ``space`` and ``fix``, a range
        outside the valid one, or fixed values that break a rule of the law.
    """

    def __init__(self, kind, base, space=None, fix=None):
        from ..core import make_gains

        self.kind = kind
        self.specs = _spec_map(kind)
        law = get_law(kind)
        held = FIXED_BY_DEFAULT + tuple(law.tune_held)
        self.base = dict(base)
        self.n_joints = len(self.base.get('joint_names', self.specs['joint_names'].default))
        self.dt = 1.0 / float(self.base.get('rate_hz', 1000.0))
        space, fix = dict(space or {}), dict(fix or {})
        for entry, names in (('--space', space), ('--fix', fix)):
            for name in names:
                if name not in self.specs or self.specs[name].kind in (NAMES, STRING):
                    raise SpaceError(f'{entry} {name}: not a gain of controller_type {kind!r} '
                                     f'(gains: {", ".join(self.gain_names())})')
                if name in STRUCTURAL:
                    raise SpaceError(f'{entry} {name}: structural (read-only in the node), '
                                     'not searched; change it in the base params file')
        both = sorted(set(space) & set(fix))
        if both:
            raise SpaceError(f'{", ".join(both)}: given to both --space and --fix')
        for name in space:
            if name in NOT_SEARCHABLE:
                raise SpaceError(f'--space {name}: a safety limit, not a gain: it is held '
                                 'fixed (pin another value with --fix)')
        self.fixed = dict(self.base)
        for name, value in fix.items():
            self.fixed[name] = self._fixed_value(name, value)
        self.searched = [n for n in self.specs if n not in STRUCTURAL and n not in fix
                         and self.specs[n].kind not in (NAMES, STRING)
                         and (n not in held or n in space)]
        self.ranges = {}
        for name in self.searched:
            spec = self.specs[name]
            paper = _paper_array(spec, self.base, self.n_joints)
            per_joint = np.atleast_1d(paper)
            share = self._is_share(name)
            if name in space:
                pairs = parse_range_text(name, space[name])
                if spec.kind == SCALAR and len(pairs) != 1:
                    raise SpaceError(f'--space {name}: a scalar gain takes one LO:HI')
                if len(pairs) not in (1, len(per_joint)):
                    raise SpaceError(f'--space {name}: give one LO:HI, or {len(per_joint)} '
                                     '(one per joint)')
                pairs = pairs * len(per_joint) if len(pairs) == 1 else pairs
                linear = share and name == 'theta0'
                self.ranges[name] = [check_range(spec, lo, hi, linear) for lo, hi in pairs]
                nyquist = 0.5 / self.dt
                if name.endswith('_cutoff_hz') and max(hi for _, hi in pairs) >= nyquist:
                    raise SpaceError(f'--space {name}={space[name]}: a cutoff must stay below '
                                     f'the Nyquist frequency {nyquist:g} Hz')
            elif share and name == 'theta0':
                lo_valid, _ = _valid_interval(spec)
                self.ranges[name] = [Range(max(lo_valid, 0.0), math.inf, False)
                                     for _ in per_joint]
            elif share:  # mu2, k3: within their own default range
                self.ranges[name] = [Range(default_range(spec, p).lo, default_range(spec, p).hi,
                                           True) for p in per_joint]
            elif name in law.tune_ranges:
                lo, hi, log = law.tune_ranges[name]
                self.ranges[name] = [Range(lo, hi, log) for _ in per_joint]
            else:
                self.ranges[name] = [default_range(spec, p) for p in per_joint]
        self._tighten_pairs()
        self.dimensions = self._dimensions()
        # The fixed values must leave every sample valid: try the centre of the space.
        centre = {d.param_name: (math.sqrt(d.lo * d.hi) if d.log else 0.5 * (d.lo + d.hi))
                  for d in self.dimensions}
        try:
            make_gains(kind, self.to_params(self.gains_from(centre), check=False), self.dt)
        except ValueError as exc:
            raise SpaceError(f'the fixed gains are not a valid {kind} gain set: {exc}') from None

    # ------------------------------------------------------------------ building
    def gain_names(self):
        """Names of the law's gains (every spec entry but the joint names and choices)."""
        return [n for n, s in self.specs.items() if s.kind not in (NAMES, STRING)]

    def _fixed_value(self, name, value):
        spec = self.specs[name]
        if spec.kind == PER_JOINT:
            values = list(value) if isinstance(value, (list, tuple)) else [value] * self.n_joints
        else:
            values = value
        try:
            if spec.kind == PER_JOINT:
                return spec.parse(values, self.n_joints).tolist()
            return spec.parse(values)
        except ValueError as exc:
            raise SpaceError(f'--fix {name}: {exc}') from None

    def _is_share(self, name):
        """Whether ``name`` is sampled as a share of what the other gains leave it: ``mu2``
        above ``mu1``, ``theta0`` below ``theta_max``, ``k3`` within the switching rule."""
        return (name == 'mu2' and 'mu1' in self.specs) or \
            (name == 'theta0' and 'theta_max' in self.specs) or \
            (name == 'k3' and {'k4', 'm_bar', 'effort_limit'} <= set(self.specs))

    def _switching_theta(self):
        """The theta of the switching rule: ``theta_max`` (proposed law), else ``theta0``."""
        return 'theta_max' if 'theta_max' in self.specs else 'theta0'

    def _share_bounds(self, name, gains, joint):
        """``(lo, hi, log)`` of a share gain on one joint, given the gains it depends on."""
        r = self.ranges[name][joint]
        if name == 'mu2':
            return max(r.lo, self._value(gains, 'mu1', joint) * (1.0 + MIN_GAP)), r.hi, True
        if name == 'theta0':
            return r.lo, min(r.hi, self._value(gains, 'theta_max', joint)), False
        # k3: m_bar k3 (1 + k4 theta) <= effort_limit, the switching term within the drive.
        theta = self._value(gains, self._switching_theta(), joint)
        cap = self._value(gains, 'effort_limit', joint) * (1.0 - SWITCHING_MARGIN) / (
            self._value(gains, 'm_bar', joint) * (1.0 + self._value(gains, 'k4', joint) * theta))
        hi = min(r.hi, cap)
        return min(r.lo, hi), hi, True

    def _tighten_pairs(self):
        """Keep the independent end of each ordered pair where the dependent one fits."""
        for small, large, _strict in ORDERED_PAIRS:
            if small not in self.specs or large not in self.specs:
                continue
            if small == 'mu1':
                if 'mu1' in self.ranges:
                    top = [r.hi for r in self.ranges['mu2']] if 'mu2' in self.ranges else \
                        list(np.atleast_1d(self.fixed['mu2']))
                    new = []
                    for r, hi2 in zip(self.ranges['mu1'], top, strict=True):
                        hi = min(r.hi, hi2 / (1.0 + MIN_GAP) ** 2)
                        if not r.lo < hi:
                            raise SpaceError(f'mu1 range [{r.lo:g}, {r.hi:g}] leaves no room '
                                             f'below mu2 <= {hi2:g} (mu2 > mu1 per joint)')
                        new.append(Range(r.lo, hi, r.log))
                    self.ranges['mu1'] = new
                elif 'mu2' in self.ranges:
                    mu1 = np.atleast_1d(self.fixed['mu1'])
                    for r, m in zip(self.ranges['mu2'], mu1, strict=True):
                        if not r.hi > m * (1.0 + MIN_GAP):
                            raise SpaceError(f'mu2 range [{r.lo:g}, {r.hi:g}] has no value '
                                             f'above the fixed mu1 = {m:g} (mu2 > mu1)')
            elif 'theta0' in self.ranges:
                lows = [r.lo for r in self.ranges['theta0']]
                if 'theta_max' in self.ranges:
                    self.ranges['theta_max'] = [
                        Range(max(r.lo, lo0), r.hi, r.log) if max(r.lo, lo0) < r.hi else
                        _raise(f'theta0 >= {lo0:g} leaves no room for theta_max in '
                               f'[{r.lo:g}, {r.hi:g}] (theta0 <= theta_max)')
                        for r, lo0 in zip(self.ranges['theta_max'], lows, strict=True)]
                else:
                    for lo0, tm in zip(lows, np.atleast_1d(self.fixed['theta_max']),
                                       strict=True):
                        if lo0 > tm:
                            raise SpaceError(f'theta0 >= {lo0:g} is above the fixed '
                                             f'theta_max = {tm:g} (theta0 <= theta_max)')
            elif 'theta_max' in self.ranges:
                theta0 = np.atleast_1d(self.fixed['theta0'])
                self.ranges['theta_max'] = [
                    Range(max(r.lo, t0), r.hi, r.log) if max(r.lo, t0) < r.hi else
                    _raise(f'the fixed theta0 = {t0:g} is above the theta_max range '
                           f'[{r.lo:g}, {r.hi:g}] (theta0 <= theta_max)')
                    for r, t0 in zip(self.ranges['theta_max'], theta0, strict=True)]

    def _dimensions(self):
        dims = []
        for name in self.searched:
            spec = self.specs[name]
            share = self._is_share(name)
            for j, r in enumerate(self.ranges[name]):
                joint = j if spec.kind == PER_JOINT else None
                if share:
                    dims.append(Dimension(name, joint, 0.0, 1.0, False, share=True))
                else:
                    dims.append(Dimension(name, joint, r.lo, r.hi, r.log))
        return dims

    # ------------------------------------------------------------------ sampling
    def distributions(self):
        """``{param_name: optuna FloatDistribution}`` of every dimension."""
        from optuna.distributions import FloatDistribution

        return {d.param_name: FloatDistribution(d.lo, d.hi, log=d.log) for d in self.dimensions}

    def suggest(self, trial):
        """Sample a point with an optuna trial; returns the gains searched (plain values)."""
        values = {d.param_name: trial.suggest_float(d.param_name, d.lo, d.hi, log=d.log)
                  for d in self.dimensions}
        return self.gains_from(values)

    def gains_from(self, values):
        """The searched gains, ``{name: float or list}``, from optuna parameter values."""
        raw = {}
        for d in self.dimensions:
            raw.setdefault(d.gain, {})[d.joint] = values[d.param_name]
        gains = {}
        # Independent gains first, then the shares that depend on them.
        order = [n for n in self.searched if not self._is_share(n)] + \
            [n for n in self.searched if self._is_share(n)]
        for name in order:
            spec = self.specs[name]
            got = raw[name]
            if spec.kind == SCALAR:
                gains[name] = float(got[None])
                continue
            out = []
            for j in range(self.n_joints):
                u = got[j]
                if not self._is_share(name):
                    out.append(float(u))
                    continue
                lo, hi, log = self._share_bounds(name, gains, j)
                if log:
                    out.append(float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))))
                else:
                    out.append(float(lo + u * (hi - lo)))
            gains[name] = out
        # A value within SNAP of the base file's is the base file's: the log/exp round trip
        # of the base point is not exact, and the loop is sensitive to the last bit.
        for name, value in gains.items():
            base = self.fixed.get(name)
            if base is None:
                continue
            if self.specs[name].kind == SCALAR:
                if math.isclose(value, float(base), rel_tol=SNAP, abs_tol=0.0):
                    gains[name] = float(base)
            else:
                ref = np.atleast_1d(np.asarray(base, dtype=float))
                gains[name] = [float(b) if math.isclose(v, b, rel_tol=SNAP, abs_tol=0.0)
                               else v for v, b in zip(value, ref, strict=True)]
        return gains

    def encode(self, gains):
        """Optuna parameter values of a gain mapping (the inverse of :meth:`gains_from`).

        Used to put the base point (the paper's gains) into a study as its first trial.

        Raises
        ------
        SpaceError
            A value outside its search range.
        """
        values = {}
        full = self.to_params(gains, check=False)
        for d in self.dimensions:
            x = full[d.gain] if d.joint is None else full[d.gain][d.joint]
            x = float(x)
            if d.share:
                lo, hi, log = self._share_bounds(d.gain, full, d.joint)
                if hi <= lo:
                    u = 0.0
                elif log:
                    u = (math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo))
                else:
                    u = (x - lo) / (hi - lo)
                if not -1e-12 <= u <= 1.0 + 1e-12:
                    raise SpaceError(f'{d.param_name[:-2]} = {x:g} is outside its search range')
                values[d.param_name] = min(max(u, 0.0), 1.0)
            else:
                if not d.lo * (1 - 1e-12) <= x <= d.hi * (1 + 1e-12):
                    raise SpaceError(f'{d.param_name} = {x:g} is outside its search range '
                                     f'[{d.lo:g}, {d.hi:g}]')
                values[d.param_name] = min(max(x, d.lo), d.hi)
        return values

    def _value(self, gains, name, joint):
        if name in gains:
            return float(np.atleast_1d(gains[name])[joint])
        return float(np.atleast_1d(self.fixed[name])[joint])

    def to_params(self, gains, check=True):
        """The full ``ros__parameters`` mapping: the base file, fixed and searched gains.

        Raises
        ------
        ValueError
            With ``check``: the law refuses the set (a bug of the parametrisation).
        """
        params = dict(self.fixed)
        for name, value in gains.items():
            params[name] = list(value) if isinstance(value, (list, tuple, np.ndarray)) \
                else value
        if check:
            from ..core import make_gains

            make_gains(self.kind, params, self.dt)
        return params

    def describe(self):
        """Rows ``(gain, joint, lo, hi, scale)`` of the space, for reports and docs."""
        rows = []
        for d in self.dimensions:
            joint = '-' if d.joint is None else str(d.joint + 1)
            if d.share:
                r = self.ranges[d.gain][d.joint]
                rule = {'mu2': 'log, above mu1', 'theta0': 'linear, up to theta_max',
                        'k3': f'log, m_bar k3 (1 + k4 {self._switching_theta()}) <= '
                              'effort_limit'}[d.gain]
                rows.append((d.gain, joint, r.lo, r.hi if math.isfinite(r.hi) else None, rule))
            else:
                rows.append((d.gain, joint, d.lo, d.hi, 'log' if d.log else 'uniform'))
        return rows

    def signature(self):
        """A plain description of the space, stored with a study to refuse a changed one."""
        # The ranges, not only the dimensions: a share samples [0, 1] whatever its range.
        return {'kind': self.kind,
                'dimensions': [[d.param_name, d.lo, d.hi, d.log] for d in self.dimensions],
                'ranges': {name: [[r.lo, r.hi if math.isfinite(r.hi) else None, r.log]
                                  for r in self.ranges[name]] for name in self.searched},
                'fixed': {k: self.fixed[k] for k in sorted(self.fixed)
                          if k not in self.searched and k in self.specs
                          and self.specs[k].kind != NAMES}}


def _raise(message):
    raise SpaceError(message)
