"""The velocity scale of the Coulomb friction, by output error on the reversals.

The link friction of the plant is ``f_c tanh(dq / v_s) + f_v dq``. The velocity scale
``v_s`` shapes the friction only where a joint moves slower than a few ``v_s``: at a
reversal. Below some 0.05 rad/s the filtered velocity of a quantized encoder does not
resolve it (the least squares leave those rows out, ``FitOptions.low_speed_rad_s``), so
the regressor cannot tell 0.001 from 0.01 rad/s; the motion through a reversal can. With a
small ``v_s`` the friction holds the joint near zero speed like a damper of ``f_c / v_s``
(420 N m s/rad for 0.42 N m at 0.001 rad/s), and the arm turns round sharply; with a
large one it creeps through.

So each reversal of a joint (its filtered velocity changing sign, the joint moving faster
than ``reversal_speed_rad_s`` on both sides) gets a window of ``reversal_window_s`` centred
on it. The flexible-joint model is simulated over every window from the state estimated
from the data, driven by the measured torque, and compared with the measured position of
the reversing joint (:func:`aitsm_control.identification.simulate.simulate_windows`).
Unlike the output error of the elastic terms, no trend is removed: a reversal's shape is
slow, and a trend would take it away.

For each trial value of ``v_s`` the rigid-arm friction terms are those of the least
squares for that value (a profile over the linear parameters); the search
(:func:`fit_velocity_scale`) evaluates a grid over ``ln v_s`` between the smallest value
the plant's RK4 step integrates stably (:func:`min_velocity_scale`) and
``velocity_scale_max``, then refines the minimum with ``scipy.optimize.minimize_scalar``
(bounded, in ``ln v_s``). Its uncertainty comes from a bootstrap over the windows (the
windows are independent; the samples within one are not): each resample's minimum of the
profile, interpolated on the grid. The standard error is the spread of ``ln v_s`` over the
resamples, the interval their 2.5-97.5 % range. Where the friction is sharper than the
sampling resolves, the profile is flat below some value and the interval reaches the lower
end of the search: the data bound ``v_s`` from above only.

This module never imports rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from aitsm_control.plant import dynamics as dyn

from .simulate import WindowSet, simulate_windows

__all__ = ['VelocityScaleFit', 'fit_velocity_scale', 'min_velocity_scale', 'reversal_windows']

#: Reversal windows at least (over both joints), or ``v_s`` keeps its starting value.
MIN_REVERSALS = 10
#: Largest step of the plant's RK4 integration times the friction's rate ``f_c / (v_s M)``
#: at zero speed: within 2.78 the method is stable; 2 keeps it decaying monotonically.
RK4_RATE_LIMIT = 2.0


def min_velocity_scale(p):
    """Smallest velocity scale the plant's RK4 step integrates stably [rad/s].

    Near zero speed the Coulomb term is a damper ``f_c / v_s`` on the link; its rate on the
    link-side inertia, times the integration step, stays within :data:`RK4_RATE_LIMIT` for
    every elbow angle.

    Parameters
    ----------
    p : ArmParams

    Returns
    -------
    float [rad/s]
        0 when the arm has no Coulomb friction.
    """
    v = dyn.params_vector(p)
    friction = np.diag(np.asarray(p.coulomb_friction, dtype=float))
    worst = 0.0
    for q2 in np.linspace(0.0, math.pi, 13):
        m_inv = np.linalg.inv(dyn.mass_matrix(np.array([0.0, q2]), v))
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(m_inv @ friction)))))
    return worst * p.integration_dt / RK4_RATE_LIMIT


def reversal_windows(prep, joints, length, speed, max_per_joint):
    """Windows centred on the reversals of some joints.

    Parameters
    ----------
    prep : Prepared
        The fit data (:func:`aitsm_control.identification.fit.prepare_segments`).
    joints : iterable of int
        The joints whose reversals are used.
    length : int
        Samples per window.
    speed : float [rad/s]
        The joint moves faster than this somewhere in the window before the reversal and
        somewhere after it (a joint held still dithers through zero speed too).
    max_per_joint : int
        Windows per joint at most, spread over the data.

    Returns
    -------
    starts : (w,) int ndarray
        First sample of each window; windows of one joint do not overlap.
    joint : (w,) int ndarray
        The reversing joint of each window.
    """
    half = length // 2
    n = len(prep)
    starts, which = [], []
    for j in joints:
        v = prep.dq[:, j]
        flips = np.flatnonzero(np.signbit(v[1:]) != np.signbit(v[:-1])) + 1
        chosen, end = [], -1
        for k in flips:
            first, last = k - half, k - half + length - 1
            if first <= end or first < 0 or last >= n:
                continue
            # interior samples are contiguous within a segment
            if not (prep.interior[first] and prep.interior[last]
                    and prep.segment[first] == prep.segment[last]):
                continue
            if min(np.max(np.abs(v[first:k])), np.max(np.abs(v[k:last + 1]))) < speed:
                continue
            chosen.append(first)
            end = last
        if len(chosen) > max_per_joint:
            pick = np.round(np.linspace(0, len(chosen) - 1, max_per_joint)).astype(int)
            chosen = [chosen[i] for i in np.unique(pick)]
        starts += chosen
        which += [j] * len(chosen)
    return np.array(starts, dtype=np.int64), np.array(which, dtype=np.int64)


@dataclass
class VelocityScaleFit:
    """What the output error on the reversals found about ``v_s``.

    Attributes
    ----------
    start : float [rad/s]
        The value before the search (the starting file's).
    estimate : float [rad/s]
        The minimum of the profile.
    se_log : float
        Standard error of ``ln v_s`` (bootstrap over the windows); ``se_log * estimate`` is
        the standard error in rad/s to first order.
    interval : (float, float) [rad/s]
        2.5-97.5 % of the bootstrap's estimates.
    bounds : (float, float) [rad/s]
        The range searched: the smallest value the plant integrates stably, and the
        largest.
    per_joint : dict of int to (float, float, float)
        Per joint with reversal windows: estimate and interval from its windows alone.
    windows : (2,) tuple of int
        Reversal windows per joint.
    grid, profile : (g,) ndarray
        The values evaluated [rad/s] and the position residual sum of squares there
        [rad^2] (``inf`` where the simulation diverged).
    samples : int
        Residual samples in the sum.
    residual_rms_start, residual_rms_final : (2,) ndarray [rad]
        RMS position residual of each joint's windows at the starting value and at the
        estimate (``nan`` without windows).
    evaluations : int
    status : str
        ``'identified'``, ``'identified (at most ...)'`` or why it is kept.
    written : float [rad/s]
        The value in the identified file.
    """

    start: float
    estimate: float
    se_log: float
    interval: tuple
    bounds: tuple
    per_joint: dict
    windows: tuple
    grid: np.ndarray
    profile: np.ndarray
    samples: int
    residual_rms_start: np.ndarray
    residual_rms_final: np.ndarray
    evaluations: int
    status: str
    written: float

    @property
    def one_sided(self):
        """bool: the interval reaches the lower end of the search (an upper bound only)."""
        return self.interval[0] <= self.bounds[0] * (1.0 + 1e-9)


def _interpolated_minimum(x, y):
    """Minimum of samples ``y`` at increasing ``x``: the vertex of the parabola through the
    lowest sample and its neighbours (the lowest sample itself at an end)."""
    finite = np.isfinite(y)
    if not np.any(finite):
        return math.nan
    i = int(np.argmin(np.where(finite, y, np.inf)))
    if i == 0 or i == len(x) - 1 or not (finite[i - 1] and finite[i + 1]):
        return float(x[i])
    (x0, x1, x2), (y0, y1, y2) = x[i - 1:i + 2], y[i - 1:i + 2]
    num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    if den == 0.0:
        return float(x1)
    return float(min(max(x1 - 0.5 * num / den, x0), x2))


def _bootstrap(x, sums, count, rng):
    """Minimum of the profile over resampled windows: (count,) values of ``x``."""
    w = sums.shape[0]
    if w < 2 or count < 2:
        return np.empty(0)
    picks = rng.integers(0, w, size=(count, w))
    weights = np.zeros((count, w))
    np.add.at(weights, (np.repeat(np.arange(count), w), picks.ravel()), 1.0)
    profiles = weights @ np.where(np.isfinite(sums), sums, 1e300)
    return np.array([_interpolated_minimum(x, prof) for prof in profiles])


def fit_velocity_scale(arm_at, prep, joints, start, bounds, options, rng):
    """Search ``v_s`` by output error on the reversal windows (module docstring).

    Parameters
    ----------
    arm_at : callable
        ``arm_at(v_s) -> ArmParams``: the arm with that velocity scale and the friction
        terms of the least squares for it.
    prep : Prepared
        The fit data.
    joints : sequence of int
        Joints whose reversals are used (those moving, with their Coulomb friction fitted).
    start : float [rad/s]
        The starting value.
    bounds : (float, float) [rad/s]
        Range of the search.
    options : FitOptions
    rng : numpy.random.Generator
        For the bootstrap.

    Returns
    -------
    VelocityScaleFit or None
        None with fewer than :data:`MIN_REVERSALS` reversal windows.
    """
    length = int(round(options.reversal_window_s / prep.dt))
    starts, which = reversal_windows(prep, joints, length, options.reversal_speed_rad_s,
                                     options.max_reversal_windows)
    if starts.size < MIN_REVERSALS:
        return None
    windows = WindowSet(prep.tau, prep.q_meas, prep.q, prep.dq, prep.ddq, starts, length,
                        prep.dt)
    skip = int(round(options.burn_in_s / prep.dt))
    columns = np.arange(starts.size)
    out = np.empty((length, starts.size, 2))
    seen = {}       # every evaluation: ln v_s -> per-window sums of squares

    def sums(log_v):
        log_v = float(log_v)
        if log_v not in seen:
            sim = simulate_windows(arm_at(math.exp(log_v)), windows, out=out)
            if sim is None:
                seen[log_v] = np.full(starts.size, np.inf)
            else:
                e = (sim - windows.measured)[skip:, columns, which]
                seen[log_v] = np.sum(np.square(e), axis=0)
        return seen[log_v]

    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    points = max(3, int(math.ceil((hi - lo) / math.log(10.0)
                                  * options.velocity_scale_grid_per_decade)) + 1)
    x = np.linspace(lo, hi, points)
    table = np.column_stack([sums(v) for v in x])          # (windows, grid)
    profile = np.sum(table, axis=0)
    if not np.any(np.isfinite(profile)):
        return None
    i = int(np.argmin(np.where(np.isfinite(profile), profile, np.inf)))
    a, b = x[max(i - 1, 0)], x[min(i + 1, points - 1)]
    sol = optimize.minimize_scalar(lambda v: float(np.sum(sums(v))), bounds=(a, b),
                                   method='bounded',
                                   options={'xatol': options.velocity_scale_xatol})
    best = float(sol.x) if sol.fun <= profile[i] else float(x[i])
    # The bootstrap interpolates between every value evaluated: the refinement's values lie
    # close round the minimum.
    xs = np.array(sorted(seen))
    table_all = np.column_stack([seen[v] for v in xs])
    boot = _bootstrap(xs, table_all, options.bootstrap, rng)
    se_log = float(np.std(boot, ddof=1)) if boot.size > 1 else math.nan
    interval = ((math.exp(float(np.percentile(boot, 2.5))),
                 math.exp(float(np.percentile(boot, 97.5)))) if boot.size > 1
                else (math.nan, math.nan))
    per_joint = {}
    for j in joints:
        mine = which == j
        if np.sum(mine) < 2:
            continue
        part = np.sum(table_all[mine], axis=0)
        jboot = _bootstrap(xs, table_all[mine], options.bootstrap, rng)
        per_joint[int(j)] = (math.exp(_interpolated_minimum(xs, part)),
                             math.exp(float(np.percentile(jboot, 2.5))),
                             math.exp(float(np.percentile(jboot, 97.5))))

    def rms(values):
        out_ = np.full(2, math.nan)
        for j in joints:
            mine = which == j
            if np.any(mine):
                out_[j] = math.sqrt(np.sum(values[mine]) / (np.sum(mine) * (length - skip)))
        return out_

    at_start = sums(math.log(min(max(start, bounds[0]), bounds[1])))
    at_best = sums(best)
    windows_per_joint = tuple(int(np.sum(which == j)) for j in (0, 1))
    return VelocityScaleFit(start, math.exp(best), se_log, interval, tuple(bounds), per_joint,
                            windows_per_joint, np.exp(x), profile, starts.size * (length - skip),
                            rms(at_start), rms(at_best), len(seen), '', math.exp(best))
