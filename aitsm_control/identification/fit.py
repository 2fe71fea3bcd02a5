"""Fit the simulated arm's parameters to joint data: the method of ``identify``.

Four steps (see ``docs/identification.md``):

1. **Base parameters by weighted linear least squares.** The position is low-passed with a
   zero-phase filter (``state_cutoff_hz``) and differentiated; the rigid-arm regressor
   (:func:`aitsm_control.identification.model.regressor`) and the torque are then both
   low-passed by the same zero-phase filter (``fit_cutoff_hz``, *parallel filtering*: the
   equation ``Y pi = tau`` still holds for the filtered signals, and the sharp Coulomb term
   keeps its true shape) and decimated. Each joint's rows are weighted by its residual's
   standard deviation. Standard errors come from a moving-block bootstrap (the filtered
   residuals are correlated in time, which the plain least-squares formula ignores).
   A parameter the motion did not excite (a near-zero singular value of the scaled
   regressor), or whose standard error exceeds ``max_rel_se`` times the larger of its
   estimate and its starting value, keeps its starting value, with a warning.
2. **Physical values from the base parameters.** The base parameters fix four
   combinations of the seven inertial values and the sum of link and motor damping; among
   all sets that reproduce them exactly within the physical bounds (masses and inertias
   > 0, 0 <= lc <= l), the one with the smallest relative change from the starting file is
   written, and every value so set is labelled as such. Every value is clamped to its
   range in the simulator's schema (:mod:`aitsm_control.identification.ranges`).
3. **The velocity scale of the Coulomb friction** (``friction_velocity_scale``, nonlinear
   in the regressor), by output error on windows centred on the reversals, the friction
   terms at their least-squares values for each trial value
   (:mod:`aitsm_control.identification.friction`). Steps 1 and 2 run again with the value
   found.
4. **Output error for the elastic terms.** Short windows of the recorded motion are
   simulated with the full flexible-joint model from the estimated states, driven by the
   measured torque; the cable stiffness and damping, the split of joint 1's inertia
   between link and motor, and the split of damping between link and motor are fitted
   (``scipy.optimize.least_squares``) to the measured positions, with a slow polynomial
   trend removed per window (it carries the drift of the rigid-arm errors, which step 1
   has settled). The covariance of that fit says which combinations the data determines:
   its eigenvectors with a relative standard deviation up to ``max_rel_se`` are kept, the
   others stay at their starting values.

This module never imports rclpy.

Why one module of some 1300 lines: the steps of the fit (least squares on the regressor,
the consistent physical set, the velocity scale's profile over the least squares, the
output-error refinement) hand each other their intermediate results and uncertainties;
split, each would need the others' private structures. The step functions are separate and
tested one by one; the velocity scale's search itself is in its own module.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, optimize, signal

from aitsm_control.plant import ArmParams

from .data import IdentificationInputError, JointData
from .friction import MIN_REVERSALS, VelocityScaleFit, fit_velocity_scale, min_velocity_scale
from .model import BASE_NAMES, BASE_TEXT, BASE_UNITS, base_parameters, regressor
from .ranges import clamp
from .simulate import WindowSet, simulate_windows

__all__ = [
    'ALWAYS_KEPT',
    'FITTABLE',
    'FitOptions',
    'IdentificationResult',
    'identify',
    'parse_fix',
    'prepare_segments',
]

#: Arm-file values the fit may change (each per joint).
FITTABLE = ('link_masses', 'link_com', 'link_inertias', 'motor_inertia', 'motor_damping',
            'cable_stiffness', 'cable_damping', 'coulomb_friction', 'viscous_friction')

#: Arm-file values the fit may change that are one number for the arm.
FITTABLE_SCALARS = ('friction_velocity_scale',)

#: Values always kept from the starting file: known (link lengths, gravity, the encoder),
#: set by the user (payload, limits, the start pose) or not identified from joint data.
ALWAYS_KEPT = tuple(f.name for f in dataclasses.fields(ArmParams)
                    if f.name not in FITTABLE + FITTABLE_SCALARS)

#: The physical values behind each base parameter ('field[i]').
BASE_INGREDIENTS = {
    'ZZ1R': ('link_masses[0]', 'link_com[0]', 'link_inertias[0]', 'link_masses[1]',
             'motor_inertia[0]'),
    'ZZ2': ('link_masses[1]', 'link_com[1]', 'link_inertias[1]'),
    'MX1R': ('link_masses[0]', 'link_com[0]', 'link_masses[1]'),
    'MX2': ('link_masses[1]', 'link_com[1]'),
    'IM2': ('motor_inertia[1]',),
    'FC1': ('coulomb_friction[0]',),
    'FC2': ('coulomb_friction[1]',),
    'FV1': ('viscous_friction[0]', 'motor_damping[0]'),
    'FV2': ('viscous_friction[1]', 'motor_damping[1]'),
}

#: Units of the fittable values.
UNITS = {
    'link_masses': 'kg', 'link_com': 'm', 'link_inertias': 'kg m^2', 'motor_inertia': 'kg m^2',
    'motor_damping': 'N m s/rad', 'cable_stiffness': 'N m/rad', 'cable_damping': 'N m s/rad',
    'coulomb_friction': 'N m', 'viscous_friction': 'N m s/rad',
    'friction_velocity_scale': 'rad/s',
}

#: The velocity scale of the Coulomb friction (one for both joints).
VS = 'friction_velocity_scale'


@dataclass(frozen=True)
class FitOptions:
    """Settings of the fit; the defaults suit 1 kHz data of a motion of a few Hz.

    Attributes
    ----------
    state_cutoff_hz : float [Hz]
        Zero-phase low-pass (4th-order Butterworth) of the position before differentiation.
    fit_cutoff_hz : float [Hz]
        Zero-phase low-pass applied to both the regressor and the torque.
    max_rel_se : float
        Largest relative standard error of a value the fit reports as identified.
    bootstrap : int
        Resamples of the moving-block bootstrap.
    block_s : float [s]
        Block length of the bootstrap.
    elastic : bool
        Run step 4 (the elastic terms by output error).
    window_s, burn_in_s : float [s]
        Length of an output-error window and its start left out of the residual.
    max_windows : int
        Output-error windows at most, spread over the data.
    trend_degree : int
        Degree of the polynomial removed per window from the output error.
    validation_fraction : float
        Share of the data (its end) held out for validation when no validation bag is
        given.
    low_speed_rad_s, low_speed_margin_s : float [rad/s], [s]
        A joint's rows are left out of the least squares where it moves slower than
        ``low_speed_rad_s``, and ``low_speed_margin_s`` around: near a reversal the closed
        loop dithers below the encoder's resolution, and the friction the torque shows is
        not the friction of the filtered velocity (it biased the Coulomb and viscous terms
        by 2 % on a fast excitation, 10-20 % on the paper's slow sinusoids).
    edge_s : float [s]
        Left out at both ends of a segment (filter transients).
    velocity_scale : bool
        Search the Coulomb friction's velocity scale ``v_s`` (output error on the reversals,
        :mod:`aitsm_control.identification.friction`).
    reversal_window_s : float [s]
        Length of a reversal window, centred on the reversal.
    reversal_speed_rad_s : float [rad/s]
        A reversal counts where the joint moves faster than this before and after it.
    max_reversal_windows : int
        Reversal windows per joint at most.
    velocity_scale_max : float [rad/s]
        Upper end of the search; the lower end is the smallest value the plant integrates
        stably (:func:`aitsm_control.identification.friction.min_velocity_scale`).
    velocity_scale_grid_per_decade : int
        Grid points per decade of ``v_s`` before the refinement.
    velocity_scale_xatol : float
        Tolerance of the refinement in ``ln v_s``.
    velocity_scale_max_se : float
        Largest standard error of ``ln v_s`` for a value the fit reports as identified (a
        factor ``exp`` of it either way; the closed loop hardly changes within a factor 2,
        docs/identification.md). A value sharper than the data resolve (its interval
        reaching the lower end of the search) is identified as an upper bound where the
        starting value lies above it.
    seed : int
        Seed of the bootstraps.
    """

    state_cutoff_hz: float = 15.0
    fit_cutoff_hz: float = 5.0
    max_rel_se: float = 0.10
    bootstrap: int = 200
    block_s: float = 2.0
    elastic: bool = True
    window_s: float = 0.25
    burn_in_s: float = 0.02
    max_windows: int = 160
    trend_degree: int = 2
    validation_fraction: float = 0.2
    low_speed_rad_s: float = 0.05
    low_speed_margin_s: float = 0.05
    edge_s: float = 0.25
    velocity_scale: bool = True
    reversal_window_s: float = 0.3
    reversal_speed_rad_s: float = 0.02
    max_reversal_windows: int = 120
    velocity_scale_max: float = 1.0
    velocity_scale_grid_per_decade: int = 5
    velocity_scale_xatol: float = 0.02
    velocity_scale_max_se: float = 0.5
    seed: int = 0


# --------------------------------------------------------------------------- fix list
def _scalar(name, joint):
    return f'{name}[{joint}]'


def parse_fix(items):
    """The set of ``'field[i]'`` values named by ``--fix`` items.

    Parameters
    ----------
    items : iterable of str
        Field names of the arm file (``link_masses``: both joints) or one joint
        (``link_masses[1]``); comma lists allowed.

    Returns
    -------
    set of str
        ``'field[i]'``, or ``'field'`` for a value of the whole arm
        (:data:`FITTABLE_SCALARS`).

    Raises
    ------
    IdentificationInputError
        An unknown name; the message lists the valid ones.
    """
    out = set()
    names = {f.name for f in dataclasses.fields(ArmParams)}
    for item in items or ():
        for token in (x.strip() for x in str(item).split(',')):
            if not token:
                continue
            base, _, rest = token.partition('[')
            if base not in names:
                raise IdentificationInputError(
                    f'--fix {token}: not a simulator parameter; the fitted ones are '
                    f'{", ".join(FITTABLE)} (per joint: name[0], name[1]) and '
                    f'{", ".join(FITTABLE_SCALARS)}; {", ".join(ALWAYS_KEPT)} are always kept')
            if base in FITTABLE_SCALARS:
                if rest:
                    raise IdentificationInputError(f'--fix {token}: {base} is one value for '
                                                   'the arm, without a joint index')
                out.add(base)
                continue
            if base not in FITTABLE:
                continue  # always kept anyway
            if rest:
                if rest not in ('0]', '1]'):
                    raise IdentificationInputError(f'--fix {token}: the joint index must be '
                                                   '[0] or [1]')
                out.add(_scalar(base, int(rest[0])))
            else:
                out.update(_scalar(base, j) for j in (0, 1))
    return out


def _get(p, scalar):
    if scalar in FITTABLE_SCALARS:
        return float(getattr(p, scalar))
    name, j = scalar[:-3], int(scalar[-2])
    return float(getattr(p, name)[j])


def _set(values, scalar, value):
    if scalar in FITTABLE_SCALARS:
        values[scalar] = float(value)
        return
    name, j = scalar[:-3], int(scalar[-2])
    pair = list(values[name])
    pair[j] = float(value)
    values[name] = tuple(pair)


def _with(p, changes, clamps=None, reasons=None):
    """``p`` with some 'field[i]' values changed, each clamped to its range.

    Parameters
    ----------
    p : ArmParams
    changes : dict of str to float
        Per 'field[i]' (or 'field' of :data:`FITTABLE_SCALARS`), the new value.
    clamps : list of Clamp, optional
        Appended to for each value the clamp moves by more than round-off
        (:func:`aitsm_control.identification.ranges.clamp`).
    reasons : dict of str to str, optional
        What a value was computed from, for its record.

    Returns
    -------
    ArmParams
    """
    values = {name: getattr(p, name) for name in FITTABLE + FITTABLE_SCALARS}
    for scalar, value in changes.items():
        value = clamp(scalar, value, p, _get(p, scalar), (reasons or {}).get(scalar, ''),
                      clamps)
        _set(values, scalar, value)
    return p.replace(**values)


# --------------------------------------------------------------------------- preparation
@dataclass
class Prepared:
    """Filtered and differentiated data of one or more segments, concatenated.

    Attributes
    ----------
    t, q_meas, tau : (m,) / (m, 2)
        Sample times [s], measured positions and applied torque (the raw data).
    q, dq, ddq : (m, 2)
        Zero-phase filtered position and its derivatives.
    y_f : (m, 2, 9)
        Regressor, filtered as the torque.
    tau_f : (m, 2)
        Torque at the sample instants, filtered.
    interior : (m,) bool
        Away from the segment edges.
    segment : (m,) int
        Index of the segment of each sample.
    dt : float [s]
    velocity_scale : float [rad/s]
        The ``v_s`` of the Coulomb columns of ``y_f``.
    sos_fit : ndarray
        The filter applied to the regressor and the torque (second-order sections).
    """

    t: np.ndarray
    q_meas: np.ndarray
    tau: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    y_f: np.ndarray
    tau_f: np.ndarray
    interior: np.ndarray
    segment: np.ndarray
    dt: float
    velocity_scale: float = math.nan
    sos_fit: np.ndarray | None = None

    def __len__(self):
        return int(self.t.shape[0])

    def with_velocity_scale(self, velocity_scale):
        """The same data with the Coulomb columns of ``y_f`` for another ``v_s``.

        Parameters
        ----------
        velocity_scale : float [rad/s]

        Returns
        -------
        Prepared
            ``self`` if ``velocity_scale`` is already its own.
        """
        if velocity_scale == self.velocity_scale:
            return self
        y_f = self.y_f.copy()
        for seg in np.unique(self.segment):
            idx = np.flatnonzero(self.segment == seg)
            coulomb = np.tanh(self.dq[idx] / velocity_scale)
            filtered = signal.sosfiltfilt(self.sos_fit, coulomb, axis=0)
            for j, name in enumerate(('FC1', 'FC2')):
                y_f[idx, j, BASE_NAMES.index(name)] = filtered[:, j]
        return dataclasses.replace(self, y_f=y_f, velocity_scale=float(velocity_scale))


def prepare_segments(segments, dt, arm, options):
    """Filter, differentiate and build the filtered regressor of each segment.

    Parameters
    ----------
    segments : list of Segment
    dt : float [s]
    arm : ArmParams
        For the known values in the regressor (l1, gravity, v_s).
    options : FitOptions

    Returns
    -------
    Prepared
    """
    fs = 1.0 / dt
    for name in ('state_cutoff_hz', 'fit_cutoff_hz'):
        fc = getattr(options, name)
        if not 0.0 < fc < 0.5 * fs:
            raise IdentificationInputError(f'{name} = {fc:g} Hz: must be within (0, '
                                           f'{0.5 * fs:g}) Hz for data sampled at {fs:g} Hz')
    sos_state = signal.butter(4, options.state_cutoff_hz, fs=fs, output='sos')
    sos_fit = signal.butter(4, options.fit_cutoff_hz, fs=fs, output='sos')
    edge = int(round(options.edge_s * fs))
    parts = []
    for index, seg in enumerate(segments):
        q = signal.sosfiltfilt(sos_state, seg.q, axis=0)
        dq = np.gradient(q, dt, axis=0)
        ddq = np.gradient(dq, dt, axis=0)
        # The torque is held over each period: at a sample instant it is the mean of the
        # one before and the one after.
        tau_c = seg.tau.copy()
        tau_c[1:] = 0.5 * (seg.tau[1:] + seg.tau[:-1])
        y = regressor(q, dq, ddq, arm.link_lengths[0], arm.gravity,
                      arm.friction_velocity_scale)
        y_f = signal.sosfiltfilt(sos_fit, y, axis=0)
        tau_f = signal.sosfiltfilt(sos_fit, tau_c, axis=0)
        interior = np.zeros(len(seg), dtype=bool)
        interior[edge:len(seg) - edge] = True
        parts.append((seg.t, seg.q, seg.tau, q, dq, ddq, y_f, tau_f, interior,
                      np.full(len(seg), index)))
    cat = [np.concatenate([p[i] for p in parts]) for i in range(10)]
    return Prepared(*cat, dt=dt, velocity_scale=float(arm.friction_velocity_scale),
                    sos_fit=sos_fit)


#: Rest kept before the first and after the last motion of a segment [s].
REST_KEPT_S = 1.0


def trim_rest(segments, dt, speed, notes):
    """The segments without the rest at their start and end (a recording often has some).

    A sample moves when some joint's position changes faster than ``speed`` over 50 ms;
    ``REST_KEPT_S`` of rest is kept on either side, for the filters. A segment that never
    moves is kept whole (the fit then says there is too little motion).
    """
    out = []
    lag = max(1, int(round(0.05 / dt)))
    keep = int(round(REST_KEPT_S / dt))
    for seg in segments:
        n = len(seg)
        if n <= 2 * lag:
            out.append(seg)
            continue
        rate = np.max(np.abs(seg.q[lag:] - seg.q[:-lag]), axis=1) / (lag * dt)
        moving = np.flatnonzero(rate > speed)
        if moving.size == 0:
            out.append(seg)
            continue
        start = max(0, int(moving[0]) - keep)
        stop = min(n, int(moving[-1]) + lag + keep)
        if start > 0 or stop < n:
            notes.append(f'{seg.source}: {start * dt:.1f} s of rest at the start and '
                         f'{(n - stop) * dt:.1f} s at the end left out')
        out.append(seg.part(start, stop))
    return out


def split_validation(data: JointData, fraction):
    """The segments for the fit and the held-out end of the data for validation.

    Returns
    -------
    fit, validation : list of Segment
    """
    total = sum(len(s) for s in data.segments)
    cut = int(round((1.0 - fraction) * total))
    fit, validation, seen = [], [], 0
    for seg in data.segments:
        n = len(seg)
        if seen + n <= cut:
            fit.append(seg)
        elif seen >= cut:
            validation.append(seg)
        else:
            k = cut - seen
            fit.append(seg.part(0, k))
            validation.append(seg.part(k, n))
        seen += n
    return ([s for s in fit if s.duration_s > 0.0],
            [s for s in validation if s.duration_s > 0.0])


# --------------------------------------------------------------------------- step 1
@dataclass
class BaseFit:
    """Result of step 1: per base parameter, the estimate and what became of it."""

    names: tuple
    start: np.ndarray
    estimate: np.ndarray
    se: np.ndarray
    status: list
    residual_rms: np.ndarray
    torque_rms: np.ndarray
    r2: np.ndarray
    samples: int
    condition: float
    still: tuple = ()
    joint_names: tuple = ('joint1', 'joint2')
    weights: np.ndarray | None = None

    @property
    def identified(self):
        """set of str: the base parameters the data determined."""
        return {n for n, st in zip(self.names, self.status, strict=True) if st == 'identified'}


def _excited(a_scaled, free, names, warnings):
    """Drop from ``free`` the parameters in near-null directions of the regressor."""
    free = list(free)
    unexcited = []
    while free:
        s, vt = np.linalg.svd(a_scaled[:, free], full_matrices=False)[1:]
        if s[0] <= 0.0:
            unexcited += free
            free = []
            break
        ratio = s[-1] / s[0]
        if ratio > 1e-3:
            break
        worst = free[int(np.argmax(np.abs(vt[-1])))]
        unexcited.append(worst)
        free.remove(worst)
    for i in unexcited:
        warnings.append(f'{names[i]} ({BASE_TEXT[names[i]]}): not excited by this motion; '
                        'kept at its starting value')
    return free, unexcited


def _moving_rows(prep, rows, options, warnings, joint_names):
    """Where each joint moves fast enough for its friction to show (FitOptions).

    Returns
    -------
    keep : (k, 2) ndarray
        1.0 where a joint's row is used, 0.0 where it moves too slowly.
    still : list of int
        Joints that move too slowly most of the time: all their rows are used (they still
        carry gravity and coupling), but their friction is not fitted.
    """
    slow = np.abs(prep.dq) < options.low_speed_rad_s
    margin = int(round(options.low_speed_margin_s / prep.dt))
    if margin > 0:
        slow = ndimage.binary_dilation(slow, structure=np.ones((2 * margin + 1, 1), bool))
    keep = ~slow[rows]
    still = []
    for j in range(keep.shape[1]):
        if keep[:, j].mean() < 0.2:
            warnings.append(
                f'{joint_names[j]} moves slower than {options.low_speed_rad_s:g} rad/s most of '
                'the time: its friction is not determined (its Coulomb and viscous terms keep '
                'their starting values; docs/identification.md)')
            keep[:, j] = True
            still.append(j)
    return keep.astype(float), still


def _wls(a, b, free, weights):
    aw = (a[:, :, free] * weights[None, :, None]).reshape(-1, len(free))
    bw = (b * weights[None, :]).reshape(-1)
    sol, *_ = np.linalg.lstsq(aw, bw, rcond=None)
    return sol


def fit_base(prep, start, fixed_base, options, warnings, joint_names=('joint1', 'joint2')):
    """Step 1: the base parameters by weighted least squares (module docstring).

    Parameters
    ----------
    prep : Prepared
    start : (9,) ndarray
        Base parameters of the starting file.
    fixed_base : set of int
        Base parameters whose physical values are all kept (not fitted).
    options : FitOptions
    warnings : list of str
        Appended to.

    Returns
    -------
    BaseFit
    """
    fs = 1.0 / prep.dt
    step = max(1, int(fs / (8.0 * options.fit_cutoff_hz)))
    rows = np.flatnonzero(prep.interior)[::step]
    keep, still = _moving_rows(prep, rows, options, warnings, joint_names)
    # A row left out is a row of zeros: it adds nothing to the normal equations.
    a = prep.y_f[rows] * keep[:, :, None]
    b = prep.tau_f[rows] * keep
    n_kept = np.maximum(keep.sum(axis=0), 1.0)
    n_par = len(BASE_NAMES)
    status = ['identified'] * n_par
    for i in fixed_base:
        status[i] = 'kept (--fix)'
    free = [i for i in range(n_par) if i not in fixed_base]
    for j in still:
        for name in (f'FC{j + 1}', f'FV{j + 1}'):
            i = BASE_NAMES.index(name)
            if i in free:
                free.remove(i)
                status[i] = 'not excited: kept'
    scales = np.sqrt(np.mean(np.square(a), axis=(0, 1)))
    scales = np.where(scales > 0.0, scales, 1.0)
    free, unexcited = _excited((a / scales).reshape(-1, n_par), free, BASE_NAMES, warnings)
    for i in unexcited:
        status[i] = 'not excited: kept'
    if not free:
        raise IdentificationInputError(
            'too little motion to identify anything: no base parameter is excited by the '
            'recorded motion (record an excitation: trial --scenario excitation, or '
            'docs/identification.md)')
    estimate = start.copy()
    se = np.full(n_par, np.nan)
    rng = np.random.default_rng(options.seed)
    block = max(1, int(round(options.block_s * fs / step)))
    torque_rms = np.sqrt(np.sum(np.square(b), axis=0) / n_kept)
    sol = np.empty(0)
    while True:
        known = [i for i in range(n_par) if i not in free]
        b_free = b - a[:, :, known] @ estimate[known]
        weights = np.ones(2)
        for _ in range(2):  # ordinary, then weighted by each joint's residual
            sol = _wls(a, b_free, free, weights)
            res = b_free - a[:, :, free] @ sol
            sd = np.sqrt(np.sum(np.square(res), axis=0) / n_kept)
            weights = 1.0 / np.where(sd > 0.0, sd, 1.0)
        boot = _block_bootstrap(a, b_free, free, weights, block, options.bootstrap, rng)
        se_free = np.std(boot, axis=0, ddof=1) if boot.shape[0] > 1 else np.zeros(len(free))
        # Relative to the larger of the estimate and the starting value: a value near 0
        # (no Coulomb friction) is determined when its error is small on the file's scale.
        rel = np.abs(se_free) / np.maximum(np.maximum(np.abs(sol), np.abs(start[free])),
                                           1e-300)
        poor = [(rel[k], free[k]) for k in range(len(free)) if rel[k] > options.max_rel_se]
        if not poor or len(free) == 1:
            break
        worst = max(poor)[1]
        warnings.append(f'{BASE_NAMES[worst]} ({BASE_TEXT[BASE_NAMES[worst]]}): poorly excited '
                        f'(relative standard error {100 * max(poor)[0]:.0f} %); kept at its '
                        'starting value')
        status[worst] = 'poorly excited: kept'
        free.remove(worst)
    estimate[free] = sol
    se[free] = se_free
    negative = [i for i in free if estimate[i] < 0.0]
    for i in negative:
        warnings.append(f'{BASE_NAMES[i]} = {estimate[i]:.4g} {BASE_UNITS[BASE_NAMES[i]]}: '
                        'negative, which no physical arm has; set to 0')
        estimate[i] = 0.0
    full = b - a @ estimate
    residual_rms = np.sqrt(np.sum(np.square(full), axis=0) / n_kept)
    mean = np.sum(b, axis=0) / n_kept
    var = np.sum(np.square(b - mean) * keep, axis=0) / n_kept
    r2 = 1.0 - np.square(residual_rms) / np.where(var > 0, var, 1.0)
    a_free = (a[:, :, free] / scales[free]).reshape(-1, len(free))
    s = np.linalg.svd(a_free, compute_uv=False)
    return BaseFit(BASE_NAMES, start, estimate, se, status, residual_rms, torque_rms, r2,
                   int(keep.sum()), float(s[0] / s[-1]) if s[-1] > 0 else math.inf,
                   tuple(still), tuple(joint_names), weights)


def refit_base(prep, base, options):
    """The base parameters of step 1 for another regressor, without the bootstrap.

    The same rows, free parameters and joint weights as ``base``; for the profile over the
    friction's velocity scale (``prep`` with other Coulomb columns).

    Parameters
    ----------
    prep : Prepared
    base : BaseFit
        From :func:`fit_base` on the same samples.
    options : FitOptions

    Returns
    -------
    (9,) ndarray
        The estimate (a negative one set to 0, as in :func:`fit_base`).
    """
    fs = 1.0 / prep.dt
    step = max(1, int(fs / (8.0 * options.fit_cutoff_hz)))
    rows = np.flatnonzero(prep.interior)[::step]
    keep = _moving_rows(prep, rows, options, [], base.joint_names)[0]
    a = prep.y_f[rows] * keep[:, :, None]
    b = prep.tau_f[rows] * keep
    free = [i for i, st in enumerate(base.status) if st == 'identified']
    known = [i for i in range(len(BASE_NAMES)) if i not in free]
    estimate = base.estimate.copy()
    b_free = b - a[:, :, known] @ estimate[known]
    estimate[free] = _wls(a, b_free, free, base.weights)
    return np.maximum(estimate, 0.0)


def _block_bootstrap(a, b, free, weights, block, count, rng):
    """Moving-block bootstrap of the weighted least-squares estimate, (count, k)."""
    m = a.shape[0]
    if count < 2 or m < 2 * block:
        return np.empty((0, len(free)))
    n_blocks = int(math.ceil(m / block))
    out = np.empty((count, len(free)))
    offsets = np.arange(block)
    for r in range(count):
        first = rng.integers(0, m - block + 1, size=n_blocks)
        idx = (first[:, None] + offsets[None, :]).reshape(-1)[:m]
        out[r] = _wls(a[idx], b[idx], free, weights)
    return out


# --------------------------------------------------------------------------- step 2
def min_motor_inertia(p, joint):
    """Smallest motor inertia the plant integrates well [kg m^2].

    The motor mode's frequency ``sqrt(k_p / I)`` times the RK4 step stays within 0.5 (the
    method is stable up to about 2.8), so that the written file runs in the simulator.
    """
    return 4.0 * p.cable_stiffness[joint] * p.integration_dt ** 2


def _inertial_base(x, keys, start, l1, l2, mp):
    """Base parameters ZZ1R, ZZ2, MX1R, MX2 of the values in ``x`` (others from start)."""
    v = dict(start)
    v.update(zip(keys, x, strict=True))
    m1, m2 = v['link_masses[0]'], v['link_masses[1]']
    lc1, lc2 = v['link_com[0]'], v['link_com[1]']
    i1, i2 = v['link_inertias[0]'], v['link_inertias[1]']
    im1 = v['motor_inertia[0]']
    return np.array([m1 * lc1 ** 2 + i1 + (m2 + mp) * l1 ** 2 + im1,
                     m2 * lc2 ** 2 + i2 + mp * l2 ** 2,
                     m1 * lc1 + (m2 + mp) * l1,
                     m2 * lc2 + mp * l2])


INERTIAL = ('link_masses[0]', 'link_masses[1]', 'link_com[0]', 'link_com[1]',
            'link_inertias[0]', 'link_inertias[1]', 'motor_inertia[0]')


def physical_values(base_fit, init, fixed, warnings, clamps=None, friction_only=False):
    """Step 2: one consistent set of physical values (module docstring).

    Parameters
    ----------
    base_fit : BaseFit
    init : ArmParams
    fixed : set of str
        'field[i]' values kept.
    warnings : list of str
    clamps : list of Clamp, optional
        Appended to for each value clamped to its range by more than round-off.
    friction_only : bool
        Set the Coulomb and viscous friction only; every other value stays as in ``init``.

    Returns
    -------
    ArmParams
    """
    est = dict(zip(BASE_NAMES, base_fit.estimate, strict=True))
    fitted = base_fit.identified
    changes, reasons = {}, {}
    # Direct ones: the motor inertia of joint 2, the Coulomb friction.
    for name, scalar in (('IM2', 'motor_inertia[1]'), ('FC1', 'coulomb_friction[0]'),
                         ('FC2', 'coulomb_friction[1]')):
        if name in fitted and scalar not in fixed and not (friction_only and name == 'IM2'):
            changes[scalar] = max(est[name], min_motor_inertia(init, 1) if name == 'IM2'
                                  else 0.0)
    # Viscous: link + motor, split in the starting proportion (closest in relative terms).
    for j in (0, 1):
        name = f'FV{j + 1}'
        fv_key, dm_key = f'viscous_friction[{j}]', f'motor_damping[{j}]'
        if name not in fitted:
            continue
        total = est[name]
        free = [k for k in (fv_key, dm_key) if k not in fixed]
        kept = [k for k in (fv_key, dm_key) if k in fixed]
        # The free part is the total less the kept one: below 0 if the kept one is larger,
        # and then clamped to 0 (a warning and a row of the report).
        rest = total - sum(_get(init, k) for k in kept)
        share = sum(_get(init, k) for k in free)
        for k in free:
            changes[k] = rest * (_get(init, k) / share if share > 0 else 1.0 / len(free))
            reasons[k] = (f'{name} = {total:.4g} less the kept {", ".join(kept)}' if kept
                          else f'{name} = {total:.4g} in the starting proportion')
    # Inertial: the smallest relative change that reproduces ZZ1R, ZZ2, MX1R, MX2.
    targets = [i for i, name in enumerate(('ZZ1R', 'ZZ2', 'MX1R', 'MX2')) if name in fitted]
    keys = [k for k in INERTIAL if k not in fixed]
    if targets and keys and not friction_only:
        start = {k: _get(init, k) for k in INERTIAL}
        l1, l2 = init.link_lengths
        mp = init.payload_kg
        goal = np.array([est['ZZ1R'], est['ZZ2'], est['MX1R'], est['MX2']])
        x0 = np.array([start[k] for k in keys])
        scale = np.array([max(abs(start[k]), 1e-6) for k in keys])
        lower = np.array([0.0 if k.startswith('link_com') else
                          min_motor_inertia(init, 0) if k == 'motor_inertia[0]' else 1e-9
                          for k in keys])
        upper = np.array([init.link_lengths[int(k[-2])] if k.startswith('link_com') else np.inf
                          for k in keys])
        weight = 1e4

        def residual(z):
            x = z * scale
            got = _inertial_base(x, keys, start, l1, l2, mp)
            r_goal = weight * (got[targets] - goal[targets]) / np.abs(goal[targets])
            return np.concatenate([r_goal, z - x0 / scale])

        z0 = np.clip(x0 / scale, lower / scale, upper / scale)
        sol = optimize.least_squares(residual, z0, bounds=(lower / scale, upper / scale),
                                     xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
        x = sol.x * scale
        got = _inertial_base(x, keys, start, l1, l2, mp)
        miss = np.abs(got[targets] - goal[targets]) / np.abs(goal[targets])
        if np.max(miss) > 1e-3:
            names = [('ZZ1R', 'ZZ2', 'MX1R', 'MX2')[i] for i in targets]
            off = ', '.join(f'{n} (off by {100 * m:.1f} %)'
                            for n, m in zip(names, miss, strict=True) if m > 1e-3)
            warnings.append('no set of masses, centres of mass and inertias within the '
                            f'physical bounds reproduces the identified {off} exactly; the '
                            'closest set is written')
        changes.update(zip(keys, x, strict=True))
    return _with(init, changes, clamps, reasons)


# --------------------------------------------------------------------------- step 3
#: The joints' reversals alone give velocity scales further apart than this factor (and
#: their intervals do not overlap): a warning that one scale for both does not describe the
#: arm's friction.
SCALE_DISAGREEMENT = 3.0


def fit_scale(params, prep, base, fixed, options, warnings):
    """Step 3: the Coulomb friction's velocity scale ``v_s`` (module docstring).

    Parameters
    ----------
    params : ArmParams
        Physical values after step 2.
    prep : Prepared
        The fit data, its Coulomb columns for ``params``' velocity scale.
    base : BaseFit
    fixed : set of str
    options : FitOptions
    warnings : list of str

    Returns
    -------
    value : float [rad/s]
        The value to write.
    fit : VelocityScaleFit or None
        None where the search did not run.
    status : str
    """
    start = params.friction_velocity_scale
    text = f'{VS}: kept at {start:.4g} rad/s'
    if VS in fixed:
        return start, None, 'kept (--fix)'
    if not options.velocity_scale:
        return start, None, 'not identified: kept'
    joints = [j for j in (0, 1) if j not in base.still and f'FC{j + 1}' in base.identified
              and base.estimate[BASE_NAMES.index(f'FC{j + 1}')] > 0.0]
    if not joints:
        warnings.append(f'{text}: no joint has its Coulomb friction identified, which the '
                        'velocity scale shapes')
        return start, None, 'not identified: kept'
    bounds = (min_velocity_scale(params), options.velocity_scale_max)
    if not bounds[0] < bounds[1]:
        warnings.append(f'{text}: the plant integrates no velocity scale below '
                        f'{options.velocity_scale_max:g} rad/s stably (integration_dt '
                        f'{params.integration_dt:g} s)')
        return start, None, 'not identified: kept'

    def arm_at(value):
        estimate = refit_base(prep.with_velocity_scale(value), base, options)
        arm = physical_values(dataclasses.replace(base, estimate=estimate), params, fixed, [],
                              friction_only=True)
        return arm.replace(friction_velocity_scale=value)

    rng = np.random.default_rng(options.seed + 1)
    found = fit_velocity_scale(arm_at, prep, joints, start, bounds, options, rng)
    if found is None:
        warnings.append(f'{text}: fewer than {MIN_REVERSALS} reversals of a moving joint in '
                        'the data, which the velocity scale shapes')
        return start, None, 'not identified: kept'
    lo, hi = found.interval
    interval = f'95 % interval {lo:.3g}-{hi:.3g} rad/s'
    if found.one_sided:
        interval = (f'at most {hi:.3g} rad/s (95 %; down to {bounds[0]:.3g} rad/s, the '
                    'smallest value the plant integrates stably, the data cannot tell '
                    'sharper friction apart)')
    # Determined: within a factor exp(velocity_scale_max_se) at one standard error, or
    # sharper than the data resolve and so sharper than the starting value (below that
    # scale the closed loop hardly changes, docs/identification.md).
    if found.one_sided and not lo <= start <= hi:
        found.status = f'identified (at most {hi:.3g} rad/s)'
    elif found.se_log <= options.velocity_scale_max_se and not found.one_sided:
        found.status = 'identified'
    else:
        found.status = 'not identified: kept'
        found.written = start
        warnings.append(f'{text}: not determined by the reversals (estimate '
                        f'{found.estimate:.3g} rad/s, standard error of ln v_s '
                        f'{found.se_log:.2g}, {interval})')
    if len(found.per_joint) == 2:
        (e0, lo0, hi0), (e1, lo1, hi1) = found.per_joint[0], found.per_joint[1]
        # On the simulated arm, with one scale, the joints alone gave estimates up to a
        # factor 1.8 apart, each interval (noise only) excluding the other's.
        if (hi0 < lo1 or hi1 < lo0) and max(e0 / e1, e1 / e0) > SCALE_DISAGREEMENT:
            names = base.joint_names
            warnings.append(
                f'{VS}: the reversals of the joints give different velocity scales '
                f'({names[0]} {e0:.3g} rad/s, {lo0:.3g}-{hi0:.3g}; {names[1]} {e1:.3g} '
                f'rad/s, {lo1:.3g}-{hi1:.3g}); the simulated arm has one for both, and the '
                'value written fits them together (docs/identification.md, "Limits")')
    return found.written, found, found.status


# --------------------------------------------------------------------------- step 4
@dataclass
class ElasticFit:
    """Result of step 4."""

    names: list
    start: np.ndarray
    estimate: np.ndarray
    rel_se: np.ndarray
    final: np.ndarray
    directions: list
    residual_rms_start: np.ndarray
    residual_rms_final: np.ndarray
    noise_floor: float
    windows: int
    nfev: int
    status: list


def _elastic_candidates(p, fixed, base_fit):
    """The elastic values to fit: (scalar, how it is applied)."""
    names = []
    for j in (0, 1):
        for field_ in ('cable_stiffness', 'cable_damping'):
            scalar = _scalar(field_, j)
            if scalar not in fixed and _get(p, scalar) > 0.0:
                names.append(scalar)
    fitted = base_fit.identified
    # joint 1's inertia split: the motor's share, the link's inertia taking the rest
    if ('motor_inertia[0]' not in fixed and 'link_inertias[0]' not in fixed
            and 'ZZ1R' in fitted):
        names.append('motor_inertia[0]')
    for j in (0, 1):
        if (_scalar('motor_damping', j) not in fixed
                and _scalar('viscous_friction', j) not in fixed
                and f'FV{j + 1}' in fitted and _get(p, _scalar('motor_damping', j)) > 0.0):
            names.append(_scalar('motor_damping', j))
    return names


def _apply_elastic(p, names, values, clamps=None):
    """``p`` with the elastic values set, the compensating link values adjusted.

    The link values are differences (link 1's inertia is the total less the motor's, the
    link's viscous friction the total less the motor's damping); like every value, they are
    clamped to their range, and ``clamps`` records a clamp beyond round-off.
    """
    changes, reasons = {}, {}
    for scalar, value in zip(names, values, strict=True):
        changes[scalar] = value
        if scalar == 'motor_inertia[0]':
            changes['link_inertias[0]'] = (_get(p, 'link_inertias[0]')
                                           + _get(p, 'motor_inertia[0]') - value)
            reasons['link_inertias[0]'] = ('link and motor inertia of joint 1 less the '
                                           'motor_inertia[0] the output error found')
        elif scalar.startswith('motor_damping'):
            j = int(scalar[-2])
            key = _scalar('viscous_friction', j)
            changes[key] = _get(p, key) + _get(p, scalar) - value
            reasons[key] = f'FV{j + 1} less the {scalar} the output error found'
    return _with(p, changes, clamps, reasons)


def _log_bounds(p, names):
    lower, upper = [], []
    for scalar in names:
        v = _get(p, scalar)
        lo, hi = math.log(1e-3), math.log(1e3)
        if scalar == 'motor_inertia[0]':
            room = _get(p, 'link_inertias[0]') + v
            hi = math.log(0.999 * room / v)
            lo = max(lo, math.log(2.0 * min_motor_inertia(p, 0) / v))
        elif scalar.startswith('motor_damping'):
            j = int(scalar[-2])
            room = _get(p, _scalar('viscous_friction', j)) + v
            hi = math.log(room / v) if room > v else 1e-9
        lower.append(lo)
        upper.append(max(hi, lo + 1e-6))
    return np.array(lower), np.array(upper)


#: Output-error windows at least, or the step is skipped.
MIN_WINDOWS = 20


def make_windows(prep, options, max_windows=None):
    """Output-error windows, apart, spread over the interior of the segments.

    They start anywhere: the reversals, where the friction steps, are what excites the
    cable most (windows started only while every joint moved lost joint 2's stiffness on
    the paper's sinusoid).
    """
    length = int(round(options.window_s / prep.dt))
    max_windows = options.max_windows if max_windows is None else max_windows
    candidates = []
    for seg in np.unique(prep.segment):
        idx = np.flatnonzero((prep.segment == seg) & prep.interior)
        if idx.size < length + 2:
            continue
        first, last = idx[0], idx[-1] - length - 1
        candidates.extend(range(first, last + 1, length))
    if len(candidates) < MIN_WINDOWS:
        return None
    candidates = np.array(candidates)
    if candidates.size > max_windows:
        pick = np.unique(np.round(np.linspace(0, candidates.size - 1, max_windows)).astype(int))
        candidates = candidates[pick]
    return WindowSet(prep.tau, prep.q_meas, prep.q, prep.dq, prep.ddq, candidates, length,
                     prep.dt)


def _detrend_basis(length, skip, degree):
    t = np.linspace(-1.0, 1.0, length - skip)
    basis, _ = np.linalg.qr(np.vander(t, degree + 1))
    return basis


def fit_elastic(p, prep, fixed, base_fit, options, warnings, encoder_step, clamps=None):
    """Step 4: the elastic terms by output error (module docstring).

    Parameters
    ----------
    p : ArmParams
        Physical values after steps 2 and 3 (the starting point).
    prep : Prepared
    fixed : set of str
    base_fit : BaseFit
    options : FitOptions
    warnings : list of str
    encoder_step : float [rad]
        Quantization of the position (0 if none): sets the residual's noise floor.
    clamps : list of Clamp, optional
        Appended to for each written value clamped to its range by more than round-off.

    Returns
    -------
    (ArmParams, ElasticFit or None)
    """
    names = _elastic_candidates(p, fixed, base_fit)
    if base_fit.still and names:
        # A joint held by its friction most of the time: its cable deflection at a window's
        # start is anything its Coulomb level allows, and the fit would fit that instead.
        warnings.append('the output-error step needs every joint moving: '
                        + ', '.join(base_fit.joint_names[j] for j in base_fit.still)
                        + ' hardly moved; the elastic terms keep their starting values')
        return p, None
    windows = make_windows(prep, options)
    if not names or windows is None:
        if windows is None and names:
            warnings.append(f'too little data for the output-error step (fewer than '
                            f'{MIN_WINDOWS} windows of {options.window_s:g} s); the elastic '
                            'terms keep their starting values')
        return p, None
    start = np.array([_get(p, k) for k in names])
    skip = int(round(options.burn_in_s / prep.dt))
    basis = _detrend_basis(windows.length, skip, options.trend_degree)
    floor = encoder_step / math.sqrt(12.0) if encoder_step > 0 else 0.0
    out = np.empty((windows.length, len(windows), 2))
    n_data = (windows.length - skip) * len(windows) * 2
    prior_sd = 1.0   # in log units: a factor e either way is within one prior sd
    sigma = [max(floor, 1e-6)]

    def data_residual(x):
        arm = _apply_elastic(p, names, start * np.exp(x))
        sim = simulate_windows(arm, windows, out=out)
        if sim is None:
            return np.full(n_data, 1e3)
        e = (sim - windows.measured)[skip:].reshape(windows.length - skip, -1)
        e = e - basis @ (basis.T @ e)
        return e.ravel()

    def residual(x):
        return np.concatenate([data_residual(x) / sigma[0], x / prior_sd])

    r_start = data_residual(np.zeros(len(names)))
    sigma[0] = max(float(np.sqrt(np.mean(np.square(r_start)))) * 0.5, floor, 1e-7)
    lower, upper = _log_bounds(p, names)
    x0 = np.clip(np.zeros(len(names)), lower, upper)
    sol = optimize.least_squares(residual, x0, bounds=(lower, upper), method='trf',
                                 diff_step=1e-4, x_scale=1.0, max_nfev=60)
    r_data = data_residual(sol.x)
    s2 = float(np.mean(np.square(r_data))) / sigma[0] ** 2 * n_data / max(n_data - len(names), 1)
    jac = sol.jac
    j_data, j_prior = jac[:n_data], jac[n_data:]
    info = j_data.T @ j_data / s2 + j_prior.T @ j_prior
    cov = np.linalg.pinv(info)
    rel_se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    eigval, eigvec = np.linalg.eigh(cov)
    sd = np.sqrt(np.clip(eigval, 0.0, None))
    lead = np.argmax(np.abs(eigvec), axis=0)
    # A direction's relative error, per unit of its leading value's exponent.
    sd_lead = sd / np.abs(eigvec[lead, np.arange(len(sd))])
    keep = sd_lead <= options.max_rel_se
    basis_id = eigvec[:, keep]
    weight_in = np.sum(np.square(basis_id), axis=1)
    status = []
    for i, scalar in enumerate(names):
        if weight_in[i] > 0.9:
            status.append('identified')
        elif weight_in[i] > 0.1:
            status.append('set from an identified combination')
        else:
            status.append('not identified: kept')
            warnings.append(f'{scalar}: not determined by the output error (relative '
                            f'standard error {100 * rel_se[i]:.0f} %); left at '
                            f'{start[i]:.4g} {UNITS[scalar[:-3]]}')
    # The identified combinations at their fitted values, the values they do not involve at
    # their starting ones, and no more change than that (the minimum-norm solution).
    x_final = np.zeros(len(names))
    moved = np.flatnonzero(weight_in > 0.1)
    if moved.size:
        x_final[moved] = np.linalg.pinv(basis_id[moved].T) @ (basis_id.T @ sol.x)
    x_final = np.clip(x_final, lower, upper)
    final = start * np.exp(x_final)
    directions = []
    for k in np.flatnonzero(keep):
        v = eigvec[:, k] / eigvec[lead[k], k]
        directions.append({'combination': _combination_text(names, v),
                           'exponents': dict(zip(names, v.tolist(), strict=True)),
                           'ratio_to_start': float(np.exp(v @ sol.x)),
                           'rel_se': float(sd_lead[k])})
    arm = _apply_elastic(p, names, final, clamps)
    res_start = np.sqrt(np.mean(np.square(r_start.reshape(-1, 2)), axis=0))
    res_final = np.sqrt(np.mean(np.square(data_residual(x_final).reshape(-1, 2)), axis=0))
    return arm, ElasticFit(names, start, start * np.exp(sol.x), rel_se, final, directions,
                           res_start, res_final, floor, len(windows), int(sol.nfev), status)


def _combination_text(names, exponents):
    parts = []
    for name, e in zip(names, exponents, strict=True):
        if abs(e) < 0.15:
            continue
        if abs(e - 1.0) < 0.05:
            parts.append(name)
        else:
            parts.append(f'{name}^{e:.2f}')
    return ' * '.join(parts) if parts else names[int(np.argmax(np.abs(exponents)))]


# --------------------------------------------------------------------------- all steps
@dataclass
class IdentificationResult:
    """Everything ``identify`` found; :mod:`aitsm_control.identification.report` writes it.

    Attributes
    ----------
    init : ArmParams
        The starting file.
    params : ArmParams
        The identified arm (one consistent set of physical values).
    base : BaseFit
    elastic : ElasticFit or None
    status : dict of str to str
        Per 'field[i]' (and ``'friction_velocity_scale'``): what the value is (identified,
        set from a combination, kept).
    warnings : list of str
    fixed : set of str
    options : FitOptions
    timing : dict of str to float [s]
    fit_prepared, validation_prepared : Prepared or None
    clamps : list of Clamp
        Values moved into their range by more than round-off (each also a warning).
    velocity_scale : VelocityScaleFit or None
        Step 3, where it ran.
    """

    init: ArmParams
    params: ArmParams
    base: BaseFit
    elastic: ElasticFit | None
    status: dict
    warnings: list
    fixed: set
    options: FitOptions
    timing: dict = field(default_factory=dict)
    fit_prepared: Prepared | None = None
    validation_prepared: Prepared | None = None
    clamps: list = field(default_factory=list)
    velocity_scale: VelocityScaleFit | None = None


def _status_table(init, params, base, elastic, fixed, scale_status='not identified: kept'):
    """What each fittable value is, in words."""
    status = {VS: scale_status}
    fitted = base.identified
    for name in FITTABLE:
        for j in (0, 1):
            scalar = _scalar(name, j)
            if scalar in fixed:
                status[scalar] = 'kept (--fix)'
                continue
            users = [b for b, ing in BASE_INGREDIENTS.items() if scalar in ing]
            used = [b for b in users if b in fitted]
            if scalar in ('motor_inertia[1]', 'coulomb_friction[0]', 'coulomb_friction[1]'):
                status[scalar] = 'identified' if used else 'not excited: kept'
            elif used:
                status[scalar] = f'set from {", ".join(used)} (not determined alone)'
            elif users:
                status[scalar] = 'not excited: kept'
            else:
                status[scalar] = 'kept'
    if elastic is not None:
        for scalar, st in zip(elastic.names, elastic.status, strict=True):
            if st == 'identified':
                status[scalar] = 'identified (output error)'
            elif st == 'set from an identified combination':
                status[scalar] = 'set from an identified elastic combination'
            elif scalar.startswith(('cable_', 'motor_damping')) or scalar == 'motor_inertia[0]':
                if not status[scalar].startswith('set from'):
                    status[scalar] = 'not identified: kept'
    for j in (0, 1):
        for name in ('cable_stiffness', 'cable_damping'):
            scalar = _scalar(name, j)
            if scalar not in fixed and (elastic is None or scalar not in elastic.names):
                status[scalar] = 'not identified: kept'
    return status


def identify(data, init, fixed=(), options=FitOptions(), validation=None, progress=None):
    """Fit the arm file ``init`` to joint data (the four steps of the module docstring).

    Parameters
    ----------
    data : JointData
    init : ArmParams
        Starting file: its known values are kept, the others are the starting point.
    fixed : iterable of str
        'field[i]' values to keep as well (:func:`parse_fix`).
    options : FitOptions
    validation : JointData, optional
        Held-out data; default the last ``options.validation_fraction`` of ``data``.
    progress : callable, optional
        Called with a line of text as each step starts.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationInputError
        Too little data or motion, or data that does not fit the arm file.
    """
    say = progress or (lambda text: None)
    fixed = set(fixed)
    warnings = []
    timing = {}
    if tuple(data.joint_names) != tuple(init.joint_names):
        raise IdentificationInputError(f'data joints {list(data.joint_names)} differ from the '
                                       f'arm file joint_names {list(init.joint_names)}')
    if abs(data.dt - init.control_dt) > 1e-3 * init.control_dt:
        warnings.append(f'the data is sampled every {data.dt * 1e3:.4g} ms, the arm file '
                        f'says rate_hz {init.rate_hz:g}; the file rate is kept')
    if any(init.disturbance_amplitude):
        warnings.append('the arm file has a sinusoidal disturbance; its phase is unknown in '
                        'recorded data, so the fit leaves it out')
    data = dataclasses.replace(data, segments=trim_rest(data.segments, data.dt,
                                                        options.low_speed_rad_s, data.notes))
    if validation is None:
        fit_segments, val_segments = split_validation(data, options.validation_fraction)
    else:
        validation = dataclasses.replace(validation, segments=trim_rest(
            validation.segments, validation.dt, options.low_speed_rad_s, validation.notes))
        fit_segments, val_segments = data.segments, validation.segments
    t0 = time.perf_counter()
    say('filtering and differentiating')
    prep = prepare_segments(fit_segments, data.dt, init, options)
    val_prep = (prepare_segments(val_segments, data.dt, init, options)
                if val_segments and sum(len(s) for s in val_segments) * data.dt >= 2.0
                else None)
    if val_prep is None:
        warnings.append('no validation data (held-out part shorter than 2 s)')
    speed = np.sqrt(np.mean(np.square(prep.dq[prep.interior]), axis=0))
    if np.all(speed < 1e-3):
        raise IdentificationInputError(
            f'too little motion to identify anything: the joints moved at '
            f'{", ".join(f"{v:.2g}" for v in speed)} rad/s RMS (record an excitation: '
            'trial --scenario excitation, or docs/identification.md)')
    if not np.any(np.abs(prep.tau) > 0.0):
        raise IdentificationInputError('the effort is zero throughout: it must be the torque '
                                       'the drive applied')
    for j in np.flatnonzero(speed < 1e-3):
        warnings.append(f'{init.joint_names[j]} hardly moved ({speed[j]:.2g} rad/s RMS)')
    timing['prepare_s'] = time.perf_counter() - t0

    t0 = time.perf_counter()
    say('step 1: base parameters (least squares)')
    start = base_parameters(init)
    fixed_base = {i for i, name in enumerate(BASE_NAMES)
                  if all(k in fixed for k in BASE_INGREDIENTS[name])}
    # Steps 1 and 2 run again if step 3 moves the velocity scale: their warnings and clamps
    # are those of the last run.
    said = []
    base = fit_base(prep, start, fixed_base, options, said, init.joint_names)
    timing['least_squares_s'] = time.perf_counter() - t0

    say('step 2: physical values')
    clamps = []
    params = physical_values(base, init, fixed, said, clamps)

    t0 = time.perf_counter()
    say('step 3: velocity scale of the Coulomb friction (output error on the reversals)')
    scale_warnings = []
    value, scale, scale_status = fit_scale(params, prep, base, fixed, options, scale_warnings)
    if value != init.friction_velocity_scale:
        say(f'steps 1 and 2 again with friction_velocity_scale = {value:.4g} rad/s')
        prep = prep.with_velocity_scale(value)
        said, clamps = [], []
        base = fit_base(prep, start, fixed_base, options, said, init.joint_names)
        start_v = init.replace(friction_velocity_scale=value)
        params = physical_values(base, start_v, fixed, said, clamps)
    params = _with(params, {VS: value}, clamps,
                   {VS: 'the minimum of the output error on the reversals'})
    warnings += said + scale_warnings
    timing['velocity_scale_s'] = time.perf_counter() - t0

    elastic = None
    if options.elastic:
        t0 = time.perf_counter()
        say('step 4: elastic terms (output error)')
        encoder = math.radians(init.encoder_resolution_deg)
        params, elastic = fit_elastic(params, prep, fixed, base, options, warnings, encoder,
                                      clamps)
        timing['output_error_s'] = time.perf_counter() - t0
    status = _status_table(init, params, base, elastic, fixed, scale_status)
    warnings.extend(c.text(UNITS.get(c.name.partition('[')[0], '')) for c in clamps)
    return IdentificationResult(init, params, base, elastic, status, warnings, fixed, options,
                                timing, prep, val_prep, clamps, scale)
