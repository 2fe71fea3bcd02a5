"""An exciting motion for identification: a band-limited multi-sine per joint.

Each joint follows a finite Fourier series (Swevers, Ganseman, Tukel, De Schutter and Van
Brussel, "Optimal robot excitation and identification", IEEE Trans. Robotics and
Automation 13(5), 1997): with ``omega_l = 2 pi f_l`` the harmonics of the band,

    v_i(t) = sum_l A_il cos(omega_l t) + B_il sin(omega_l t)                  velocity
    p_i(t) = c_i + sum_l (A_il sin(omega_l t) - B_il cos(omega_l t)) / omega_l   position

so the motion is periodic, band-limited, and its derivatives are exact. The coefficients
have equal magnitude per harmonic (a flat velocity spectrum) and phases chosen among random
candidates for the lowest condition number of the base-parameter regressor
(:func:`aitsm_control.identification.model.condition_number`), then scaled so that every
joint stays within its position and velocity limits.

The arm does not jump onto the series: the motion starts at rest at the current pose ``s``
and blends in and out with a smoothstep ``w(t)`` (C2, 10 x^3 - 15 x^4 + 6 x^5) over
``ramp_s`` at both ends::

    qd(t) = s + w(t) (p(t) - s)

so that it also ends at rest at ``s``. Since ``0 <= w <= 1``, ``qd`` stays between the
start and the series, within the limits; the ramp is made long enough that the velocity
stays within its limit too.

:class:`FourierExcitation` has the interface of :class:`aitsm_control.core.SinusoidReference`
(``sample(t) -> (qd, dqd, ddqd)``), so an offline closed loop runs it as a reference, and
:func:`trajectory_points` turns it into dense trajectory points for a trajectory interface.

This module never imports rclpy.

Why one module of some 600 lines: the design of the multi-sine, its limits and its ramps,
and its two outputs (a reference and trajectory points) share the same coefficients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aitsm_control.plant import ArmParams

from .model import condition_number, regressor

__all__ = [
    'DEFAULT_BAND_HZ',
    'DEFAULT_DURATION_S',
    'DEFAULT_PERIOD_S',
    'DEFAULT_RANGE_DEG',
    'DEFAULT_VELOCITY_LIMIT',
    'ExcitationRun',
    'FourierExcitation',
    'TrajectoryPoints',
    'design_excitation',
    'excitation_runs',
    'trajectory_points',
]

#: Band of the multi-sine [Hz]: its lowest and highest harmonic.
DEFAULT_BAND_HZ = (0.1, 2.0)
#: Period of the multi-sine [s]; the harmonics are its multiples within the band.
DEFAULT_PERIOD_S = 10.0
#: Length of the motion [s], ramps included.
DEFAULT_DURATION_S = 60.0
#: Half-width of the position range about the start pose, per joint [deg].
DEFAULT_RANGE_DEG = (60.0, 60.0)
#: Velocity limit per joint [rad/s].
DEFAULT_VELOCITY_LIMIT = (2.0, 2.0)
#: Random phase sets tried; the best-conditioned one is kept.
DEFAULT_CANDIDATES = 24
#: Samples per second at which limits are checked and the regressor is scored.
CHECK_RATE_HZ = 1000.0
#: Share of each limit the series is scaled to: a peak between two checked samples stays
#: within the limit itself.
LIMIT_MARGIN = 0.995
SCORE_RATE_HZ = 50.0


def _smoothstep(x):
    """w, dw/dx, d2w/dx2 of 10 x^3 - 15 x^4 + 6 x^5 on [0, 1] (clipped outside)."""
    x = np.clip(x, 0.0, 1.0)
    w = x ** 3 * (10.0 + x * (-15.0 + 6.0 * x))
    dw = 30.0 * x ** 2 * (1.0 - x) ** 2
    ddw = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return w, dw, ddw


def _row(value, n, name, positive=False):
    out = np.broadcast_to(np.asarray(value, dtype=float), (n,)).astype(float)
    if not np.all(np.isfinite(out)) or (positive and np.any(out <= 0.0)):
        rule = 'finite numbers > 0' if positive else 'finite numbers'
        raise ValueError(f'{name} = {np.asarray(value).tolist()!r}: must be {n} {rule}')
    return out


class FourierExcitation:
    """Multi-sine reference with a smooth start and stop at a pose.

    Parameters
    ----------
    start : (n,) array_like [rad]
        Pose the motion starts and ends at (at rest).
    centre : (n,) array_like [rad]
        Mean c of the periodic part.
    frequencies_hz : (H,) array_like [Hz]
        The harmonics, > 0.
    cos_coeff, sin_coeff : (n, H) array_like [rad/s]
        A and B of the velocity series.
    duration_s : float [s]
        Length of the motion, ramps included; > 2 ramp_s.
    ramp_s : float [s]
        Length of each blend, > 0.

    Examples
    --------
    >>> ref = design_excitation([0.1, -0.1])
    >>> qd, dqd, ddqd = ref.sample(0.0)        # at rest at the start pose
    >>> qd, dqd, ddqd = ref.sample(np.arange(0, 60, 1e-3))   # (60000, 2) each
    """

    def __init__(self, start, centre, frequencies_hz, cos_coeff, sin_coeff, duration_s,
                 ramp_s):
        self.start = np.atleast_1d(np.asarray(start, dtype=float)).copy()
        n = self.start.shape[0]
        self.start = _row(self.start, n, 'start')
        self.centre = _row(centre, n, 'centre')
        freq = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
        if freq.ndim != 1 or not freq.size or not np.all(np.isfinite(freq)) \
                or np.any(freq <= 0.0):
            raise ValueError(f'frequencies_hz = {freq.tolist()!r}: must be one or more finite '
                             'numbers > 0 [Hz]')
        self.frequencies_hz = freq.copy()
        self.cos_coeff = np.array(cos_coeff, dtype=float, ndmin=2)
        self.sin_coeff = np.array(sin_coeff, dtype=float, ndmin=2)
        for name in ('cos_coeff', 'sin_coeff'):
            c = getattr(self, name)
            if c.shape != (n, freq.size) or not np.all(np.isfinite(c)):
                raise ValueError(f'{name}: shape {c.shape}, expected ({n}, {freq.size}) '
                                 'finite numbers')
        self.duration_s = float(duration_s)
        self.ramp_s = float(ramp_s)
        if not (math.isfinite(self.ramp_s) and self.ramp_s > 0.0):
            raise ValueError(f'ramp_s = {ramp_s!r}: must be a finite number > 0 [s]')
        if not (math.isfinite(self.duration_s) and self.duration_s > 2.0 * self.ramp_s):
            raise ValueError(f'duration_s = {duration_s!r}: must be longer than the two ramps '
                             f'(2 x {self.ramp_s:g} s)')
        self._omega = 2.0 * np.pi * self.frequencies_hz

    @property
    def n_joints(self):
        """int: number of joints n."""
        return self.start.shape[0]

    @property
    def band_hz(self):
        """(float, float): lowest and highest harmonic [Hz]."""
        return float(self.frequencies_hz.min()), float(self.frequencies_hz.max())

    def periodic(self, t):
        """The periodic part alone (no ramps).

        Parameters
        ----------
        t : float or (m,) array_like [s]

        Returns
        -------
        p, v, a : (n,) or (m, n) ndarray [rad, rad/s, rad/s^2]
        """
        t = np.asarray(t, dtype=float)
        phase = np.multiply.outer(t, self._omega)          # (..., H)
        c, s = np.cos(phase), np.sin(phase)
        a_, b_ = self.cos_coeff.T, self.sin_coeff.T        # (H, n)
        v = c @ a_ + s @ b_
        p = self.centre + (s @ (a_ / self._omega[:, None]) - c @ (b_ / self._omega[:, None]))
        acc = (-s) @ (a_ * self._omega[:, None]) + c @ (b_ * self._omega[:, None])
        return p, v, acc

    def blend(self, t):
        """The blend weight and its time derivatives.

        Parameters
        ----------
        t : float or (m,) array_like [s]

        Returns
        -------
        w, dw, ddw : float or (m,) ndarray [-, 1/s, 1/s^2]
        """
        t = np.asarray(t, dtype=float)
        r = self.ramp_s
        w_up, dw_up, ddw_up = _smoothstep(t / r)
        w_dn, dw_dn, ddw_dn = _smoothstep((self.duration_s - t) / r)
        # Product of the two ramps: 1 in between, each ramp alone at its end.
        w = w_up * w_dn
        dw = dw_up / r * w_dn - w_up * dw_dn / r
        ddw = ddw_up / r ** 2 * w_dn - 2.0 * dw_up * dw_dn / r ** 2 + w_up * ddw_dn / r ** 2
        return w, dw, ddw

    def sample(self, t):
        """Reference at time ``t``: at rest at the start pose outside ``[0, duration_s]``.

        Parameters
        ----------
        t : float or (m,) array_like [s]

        Returns
        -------
        qd, dqd, ddqd : (n,) or (m, n) ndarray [rad, rad/s, rad/s^2]
        """
        p, v, a = self.periodic(t)
        w, dw, ddw = self.blend(t)
        w, dw, ddw = (np.asarray(x)[..., None] for x in (w, dw, ddw))
        d = p - self.start
        qd = self.start + w * d
        dqd = dw * d + w * v
        ddqd = ddw * d + 2.0 * dw * v + w * a
        return qd, dqd, ddqd

    def extremes(self, rate_hz=CHECK_RATE_HZ):
        """Largest position, velocity and acceleration per joint over the motion.

        Returns
        -------
        lower, upper : (n,) ndarray [rad]
        max_velocity, max_acceleration : (n,) ndarray [rad/s, rad/s^2]
        """
        t = np.arange(0.0, self.duration_s, 1.0 / rate_hz)
        qd, dqd, ddqd = self.sample(t)
        return (qd.min(axis=0), qd.max(axis=0), np.abs(dqd).max(axis=0),
                np.abs(ddqd).max(axis=0))

    def to_mapping(self):
        """The design as plain data (JSON / YAML), :meth:`from_mapping` reads it back."""
        return {
            'kind': 'fourier_excitation',
            'start': self.start.tolist(),
            'centre': self.centre.tolist(),
            'frequencies_hz': self.frequencies_hz.tolist(),
            'cos_coeff': self.cos_coeff.tolist(),
            'sin_coeff': self.sin_coeff.tolist(),
            'duration_s': self.duration_s,
            'ramp_s': self.ramp_s,
        }

    @classmethod
    def from_mapping(cls, mapping):
        """Rebuild from :meth:`to_mapping`'s output."""
        keys = ('start', 'centre', 'frequencies_hz', 'cos_coeff', 'sin_coeff', 'duration_s',
                'ramp_s')
        missing = [k for k in keys if k not in mapping]
        if missing:
            raise ValueError(f'excitation design lacks {", ".join(missing)}')
        return cls(*(mapping[k] for k in keys))


def _harmonics(band_hz, period_s):
    lo, hi = (float(x) for x in band_hz)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
        raise ValueError(f'band_hz = {tuple(band_hz)!r}: must be (low, high) with '
                         '0 < low <= high [Hz]')
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f'period_s = {period_s!r}: must be a finite number > 0 [s]')
    f0 = 1.0 / period_s
    first, last = math.ceil(lo / f0 - 1e-9), math.floor(hi / f0 + 1e-9)
    if last < first:
        raise ValueError(f'band_hz = ({lo:g}, {hi:g}): holds no harmonic of the period '
                         f'{period_s:g} s (multiples of {f0:g} Hz); widen the band or '
                         'lengthen the period')
    return f0 * np.arange(first, last + 1)


def design_excitation(start, range_rad=None, velocity_limit=DEFAULT_VELOCITY_LIMIT,
                      band_hz=DEFAULT_BAND_HZ, period_s=DEFAULT_PERIOD_S,
                      duration_s=DEFAULT_DURATION_S, centre=None, lower=None, upper=None,
                      acceleration_limit=None, ramp_s=None, seed=0,
                      candidates=DEFAULT_CANDIDATES, arm=None):
    """Design a multi-sine excitation within position and velocity limits.

    Parameters
    ----------
    start : (n,) array_like [rad]
        Current pose: the motion starts and ends there, at rest.
    range_rad : (n,) array_like [rad], optional
        Half-width of the position range about ``centre``; default
        :data:`DEFAULT_RANGE_DEG`. Ignored where ``lower``/``upper`` are given.
    velocity_limit : (n,) array_like [rad/s]
        Largest joint speed, > 0.
    band_hz : (float, float) [Hz]
        Lowest and highest harmonic.
    period_s : float [s]
        Period of the series; the harmonics are the multiples of ``1/period_s`` in the band.
    duration_s : float [s]
        Length of the motion, ramps included.
    centre : (n,) array_like [rad], optional
        Mean of the periodic part; default ``start`` (or the middle of lower/upper).
    lower, upper : (n,) array_like [rad], optional
        Position limits; ``start`` must lie within them.
    acceleration_limit : (n,) array_like [rad/s^2], optional
    ramp_s : float [s], optional
        Blend length; default the shortest of 1, 1.25, 1.5625, ... s that keeps the speed
        within the limit (at most a quarter of the duration).
    seed : int
        Seed of the random phases (the design is a pure function of its arguments).
    candidates : int
        Phase sets tried, >= 1.
    arm : ArmParams, optional
        For the regressor the candidates are scored with (link length l1, gravity, v_s);
        default the shipped arm.

    Returns
    -------
    FourierExcitation

    Raises
    ------
    ValueError
        Limits that are not finite, a start outside them, a band without a harmonic, or a
        duration too short for the ramps.
    """
    start = np.atleast_1d(np.asarray(start, dtype=float))
    n = start.shape[0]
    start = _row(start, n, 'start')
    vlim = _row(velocity_limit, n, 'velocity_limit', positive=True)
    alim = None if acceleration_limit is None else _row(acceleration_limit, n,
                                                        'acceleration_limit', positive=True)
    if lower is not None or upper is not None:
        if lower is None or upper is None:
            raise ValueError('give both lower and upper position limits, or neither')
        lo, hi = _row(lower, n, 'lower'), _row(upper, n, 'upper')
        if np.any(hi <= lo):
            raise ValueError(f'upper = {hi.tolist()} must exceed lower = {lo.tolist()}')
        if np.any(start < lo) or np.any(start > hi):
            raise ValueError(f'start = {start.tolist()} [rad] is outside the position limits '
                             f'[{lo.tolist()}, {hi.tolist()}]')
        c = 0.5 * (lo + hi) if centre is None else _row(centre, n, 'centre')
        half = np.minimum(c - lo, hi - c)
    else:
        c = start.copy() if centre is None else _row(centre, n, 'centre')
        half = (np.radians(DEFAULT_RANGE_DEG[:n]) if range_rad is None
                else _row(range_rad, n, 'range_rad', positive=True))
        half = np.broadcast_to(half, (n,)).astype(float)
    if np.any(half <= 0.0):
        raise ValueError(f'centre = {c.tolist()} leaves no room within the position limits')
    duration_s = float(duration_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f'duration_s = {duration_s!r}: must be a finite number > 0 [s]')
    if isinstance(candidates, bool) or int(candidates) != candidates or candidates < 1:
        raise ValueError(f'candidates = {candidates!r}: must be an integer >= 1')
    freq = _harmonics(band_hz, float(period_s))
    arm = ArmParams() if arm is None else arm

    rng = np.random.default_rng(seed)
    t_check = np.arange(0.0, float(period_s), 1.0 / CHECK_RATE_HZ)
    t_score = np.arange(0.0, float(period_s), 1.0 / SCORE_RATE_HZ)
    best = None
    for _ in range(int(candidates)):
        phase = rng.uniform(0.0, 2.0 * np.pi, size=(n, freq.size))
        a, b = np.cos(phase), np.sin(phase)
        # Scale each joint to its binding limit over one period of the series.
        trial = FourierExcitation(start, c, freq, a, b, 3.0, 1.0)
        p, v, acc = trial.periodic(t_check)
        ratio = np.maximum(np.abs(p - c).max(axis=0) / half, np.abs(v).max(axis=0) / vlim)
        if alim is not None:
            ratio = np.maximum(ratio, np.abs(acc).max(axis=0) / alim)
        a, b = LIMIT_MARGIN * a / ratio[:, None], LIMIT_MARGIN * b / ratio[:, None]
        trial = FourierExcitation(start, c, freq, a, b, 3.0, 1.0)
        if n == 2:
            p, v, acc = trial.periodic(t_score)
            score = condition_number(regressor(p, v, acc, arm.link_lengths[0], arm.gravity,
                                               arm.friction_velocity_scale))
        else:  # the regressor is the 2-link arm's; elsewhere the first candidate is kept
            score = 0.0
        if best is None or score < best[0]:
            best = (score, a, b)
    _, a, b = best

    def within(ref):
        lo_, hi_, vmax, amax = ref.extremes()
        ok = np.all(vmax <= vlim)
        ok &= np.all(lo_ >= np.minimum(start, c - half))
        ok &= np.all(hi_ <= np.maximum(start, c + half))
        if alim is not None:
            ok &= np.all(amax <= alim)
        return bool(ok)

    if ramp_s is not None:
        ref = FourierExcitation(start, c, freq, a, b, duration_s, float(ramp_s))
        if not within(ref):
            raise ValueError(f'ramp_s = {ramp_s!r}: too short to blend from the start pose '
                             'within the velocity (or acceleration) limit; leave it out to '
                             'have it chosen')
        return ref
    ramp = 1.0
    while ramp <= 0.25 * duration_s:
        ref = FourierExcitation(start, c, freq, a, b, duration_s, ramp)
        if within(ref):
            return ref
        ramp *= 1.25
    # The ramps cannot grow further: shrink the series until the blend fits.
    ramp = 0.25 * duration_s
    for _ in range(60):
        a, b = 0.9 * a, 0.9 * b
        ref = FourierExcitation(start, c, freq, a, b, duration_s, ramp)
        if within(ref):
            return ref
    raise ValueError(f'duration_s = {duration_s:g} s is too short to blend from the start '
                     'pose into the excitation within the limits')


@dataclass(frozen=True)
class TrajectoryPoints:
    """Dense trajectory points of a reference, as a trajectory interface takes them.

    Attributes
    ----------
    time_from_start : (m,) ndarray [s]
    positions, velocities, accelerations : (m, n) ndarray [rad, rad/s, rad/s^2]
    joint_names : tuple of str
    """

    time_from_start: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    joint_names: tuple = field(default=())

    def sec_nanosec(self):
        """``time_from_start`` as integer (sec, nanosec) arrays (builtin_interfaces/Duration).

        Returns
        -------
        sec, nanosec : (m,) int64 ndarray
        """
        ns = np.round(self.time_from_start * 1e9).astype(np.int64)
        return ns // 1_000_000_000, ns % 1_000_000_000

    def __len__(self):
        return int(self.time_from_start.shape[0])

    def write_points_file(self, path):
        """Write the points as a ``goto --file`` points file (YAML, radians).

        The controller's trajectory interface then follows them, quintic between points
        (``goto --file PATH``, docs/controller.md). The point at ``time_from_start = 0``
        is left out: it is the start pose, where the arm already is.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path
        """
        import yaml

        points = [{'time': float(t), 'positions': q.tolist(), 'velocities': v.tolist(),
                   'accelerations': a.tolist()}
                  for t, q, v, a in zip(self.time_from_start, self.positions, self.velocities,
                                        self.accelerations, strict=True) if t > 0.0]
        data = {'joint_names': list(self.joint_names) or None, 'degrees': False,
                'points': points}
        if data['joint_names'] is None:
            del data['joint_names']
        path = Path(path)
        path.write_text(yaml.safe_dump(data, default_flow_style=None, sort_keys=False,
                                       width=1000))
        return path


def trajectory_points(reference, spacing_s=0.01, duration_s=None, joint_names=()):
    """Sample a reference into dense points (position, velocity, acceleration).

    With quintic interpolation between them (a JointTrajectoryController given positions,
    velocities and accelerations), 10 ms points reproduce the multi-sine to well under a
    micro-radian (``test/test_identification_excitation.py`` checks the bound).

    Parameters
    ----------
    reference : object with ``sample(t)`` and, unless ``duration_s`` is given, ``duration_s``
    spacing_s : float [s]
        Time between points, > 0; the last point is at the end exactly.
    duration_s : float [s], optional
    joint_names : sequence of str, optional
        Carried along for the message.

    Returns
    -------
    TrajectoryPoints
        The first point at ``time_from_start = 0`` is the start pose.
    """
    spacing_s = float(spacing_s)
    if not (math.isfinite(spacing_s) and spacing_s > 0.0):
        raise ValueError(f'spacing_s = {spacing_s!r}: must be a finite number > 0 [s]')
    end = float(reference.duration_s if duration_s is None else duration_s)
    if not (math.isfinite(end) and end > 0.0):
        raise ValueError(f'duration_s = {end!r}: must be a finite number > 0 [s]')
    count = int(math.floor(end / spacing_s + 1e-9))
    t = np.arange(count + 1) * spacing_s
    if end - t[-1] > 1e-9:
        t = np.append(t, end)
    q, dq, ddq = (np.atleast_2d(x) for x in reference.sample(t))
    return TrajectoryPoints(t, q, dq, ddq, tuple(joint_names))


@dataclass(frozen=True)
class ExcitationRun:
    """One excitation run on the simulated arm, shaped like a trial's ``RunSpec``.

    ``trial --scenario excitation`` runs it with the law's closed loop: the reference is
    the multi-sine, designed from the arm file's start pose.

    Parameters
    ----------
    controller : {'aitsm', 'itsm'}
    start : (2,) tuple [rad]
        The arm's start pose (the simulator's ``initial_positions``).
    duration_s : float [s]
    band_hz : (float, float) [Hz]
    period_s : float [s]
        Period of the multi-sine.
    range_deg : (2,) tuple [deg]
    velocity_limit : (2,) tuple [rad/s]
    payload_kg : float [kg]
    seed : int
    """

    controller: str
    start: tuple
    duration_s: float = DEFAULT_DURATION_S
    band_hz: tuple = DEFAULT_BAND_HZ
    period_s: float = DEFAULT_PERIOD_S
    range_deg: tuple = DEFAULT_RANGE_DEG
    velocity_limit: tuple = DEFAULT_VELOCITY_LIMIT
    payload_kg: float = 0.0
    seed: int = 0
    scenario: str = 'excitation'

    def __post_init__(self):
        from aitsm_control.core import CONTROLLER_KINDS
        if self.controller not in CONTROLLER_KINDS:
            raise ValueError(f'controller = {self.controller!r}: must be one of '
                             f'{", ".join(CONTROLLER_KINDS)}')
        for name in ('start', 'band_hz', 'range_deg', 'velocity_limit'):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        object.__setattr__(self, '_design', self._make_design())

    def _make_design(self):
        return design_excitation(self.start, np.radians(self.range_deg), self.velocity_limit,
                                 self.band_hz, self.period_s, self.duration_s, seed=self.seed)

    @property
    def name(self):
        """``'excitation_<controller>'``."""
        return f'excitation_{self.controller}'

    @property
    def label(self):
        return (f'excitation ({self.band_hz[0]:g}-{self.band_hz[1]:g} Hz, '
                f'{self.duration_s:g} s), {self.controller}')

    @property
    def amplitude_deg(self):
        """Half-width of the position range per joint [deg] (as RunSpec's amplitude)."""
        return self.range_deg

    @property
    def offset_deg(self):
        """Start pose per joint [deg] (as RunSpec's offset)."""
        return tuple(math.degrees(v) for v in self.start)

    @property
    def window_s(self):
        """The whole motion: an excitation is scored as a whole."""
        return (0.0, self.duration_s)

    @property
    def n_periods(self):
        return 1

    def reference(self):
        """The designed :class:`FourierExcitation`."""
        return self._design

    def metadata(self):
        """The run's description as a plain dict, the design included."""
        return {
            'name': self.name,
            'controller': self.controller,
            'scenario': self.scenario,
            'period_s': self.period_s,
            'payload_kg': self.payload_kg,
            'amplitude_deg': list(self.range_deg),
            'offset_deg': list(self.offset_deg),
            'n_periods': 1,
            'duration_s': self.duration_s,
            'window_s': list(self.window_s),
            'band_hz': list(self.band_hz),
            'velocity_limit': list(self.velocity_limit),
            'excitation': self._design.to_mapping(),
        }


def excitation_runs(controllers, arm_params, duration_s=DEFAULT_DURATION_S,
                    band_hz=DEFAULT_BAND_HZ):
    """The excitation runs of ``trial --scenario excitation``, one per law.

    Parameters
    ----------
    controllers : iterable of str
        Law kinds.
    arm_params : ArmParams
        The simulated arm: the motion starts at its ``initial_positions`` and the run
        carries its ``payload_kg``.
    duration_s : float [s]
    band_hz : (float, float) [Hz]

    Returns
    -------
    tuple of ExcitationRun
    """
    return tuple(ExcitationRun(kind, arm_params.initial_positions, duration_s=duration_s,
                               band_hz=tuple(band_hz), payload_kg=arm_params.payload_kg)
                 for kind in controllers)
