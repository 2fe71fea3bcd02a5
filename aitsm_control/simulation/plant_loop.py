"""One offline closed-loop run of a law and any plant, as cheap as a Python loop can be.

:mod:`aitsm_control.simulation.closed_loop` fuses the law and the paper's 2-joint arm into
one compiled function. An arm given as a model file is stepped by MuJoCo, whose ``mj_step``
is called from Python, so here the loop over the ticks is Python calling compiled code at
every tick: the law's ``step`` (its numba kernel) and the plant's step (one kernel that
clamps, delays and writes the joint torque, ``mj_step`` over all the substeps of the
period when the transmission is rigid, one kernel that reads the encoder). Everything the
tick writes goes into arrays allocated before the loop; the metrics are computed from them
at the end, with the definitions of :func:`~aitsm_control.simulation.closed_loop.run_metrics`.

The run is set up as :func:`~aitsm_control.trials.offline.run_offline` sets it up: the
reference sampled up front at ``t = k dt``, the arm reset to static equilibrium at its
initial positions (its delay line holding the holding torque), the law reset bumplessly
with the first measurement and the effort the drive reports. At tick k the law sees the
measured position ``q_meas[k]``, its command is applied over ``[k dt, (k+1) dt)``, and the
encoder gives ``q_meas[k+1]``.

The divergence check (true joint position beyond ``+-divergence_bound_rad``, or a state or
command that is not finite: a :class:`MujocoArm` that MuJoCo finds unstable turns NaN) runs
every :data:`CHECK_TICKS` ticks; a diverged run stops there.

This module never imports rclpy.
"""

from __future__ import annotations

import functools
import math
import numbers
import time

import numpy as np

from aitsm_control.core import make_controller, window_mask
from aitsm_control.core.laws import DIAGNOSTIC_NAMES
from aitsm_control.plant.model_params import ModelArmParams
from aitsm_control.plant.mujoco_arm import MujocoArm

__all__ = ['CHECK_TICKS', 'DIVERGENCE_BOUND_RAD', 'SATURATION_TOLERANCE', 'mujoco_arm',
           'run_plant', 'run_plant_metrics']

#: Default bound on the true joint positions [rad], as the fused loop's.
DIVERGENCE_BOUND_RAD = 10.0

#: A tick counts as saturated when ``|tau| >= effort_limit * (1 - SATURATION_TOLERANCE)``.
SATURATION_TOLERANCE = 1e-9

#: Ticks between two divergence checks.
CHECK_TICKS = 250

#: Law diagnostics recorded every tick (those the law has), as ``run_offline`` records.
RECORDED_DIAGNOSTICS = ('theta', 'k_hat', 'rho3_hat', 's')


@functools.lru_cache(maxsize=8)
def mujoco_arm(params: ModelArmParams) -> MujocoArm:
    """The :class:`MujocoArm` of ``params``, built once per process and reused.

    Loading a model (a URDF is parsed and compiled) costs milliseconds; a run resets the
    arm, which makes it the same arm as a new one. Not for use by two threads at once.
    """
    return MujocoArm(params)


def _checked_bound(bound):
    if not (isinstance(bound, numbers.Real) and not isinstance(bound, bool)
            and math.isfinite(bound) and bound > 0.0):
        raise ValueError(f'divergence_bound_rad = {bound!r}: must be a finite number > 0 '
                         '[rad]')
    return float(bound)


def run_plant(kind, controller_params, plant, reference, duration_s, window_s=None,
              divergence_bound_rad=DIVERGENCE_BOUND_RAD, stop_early=True, payload_kg=None):
    """Run one closed loop of a law and a plant and return its series and metrics.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}
        The law (:func:`~aitsm_control.core.make_controller`).
    controller_params : mapping
        The law's ``ros__parameters``; its ``joint_names`` must be the plant's.
    plant : MujocoArm or Plant or ModelArmParams
        The arm; a :class:`ModelArmParams` stands for :func:`mujoco_arm` of it. It is reset
        to its initial positions first. Any :class:`~aitsm_control.plant.Plant` runs; a
        :class:`MujocoArm` takes the fast path (no per-tick argument checks).
    reference : SinusoidReference or callable
        ``reference.sample(t)`` -> ``(qd, dqd, ddqd)``, each (m, n), for ``t`` (m,) [s].
    duration_s : float [s]
        Length of the run; ``m = round(duration_s / dt)`` ticks.
    window_s : (float, float), optional
        Metric window ``[start, stop)`` [s]; default the whole run.
    divergence_bound_rad : float, optional
        The run counts as diverged when a true joint position leaves ``+-bound`` [rad].
    stop_early : bool
        Stop at the first check that finds the run diverged.
    payload_kg : float, optional
        Set as the plant's ``payload_kg`` before the reset [kg]; default: leave it.

    Returns
    -------
    (dict, dict)
        The series (``t`` (m,) [s]; ``q`` measured, ``q_true``, ``qd`` (m, n) [rad];
        ``tau`` command and ``effort`` applied (m, n) [N m]; the law's ``theta``,
        ``k_hat``, ``rho3_hat``, ``s`` (m, n) where it has them; rows past the ticks run of
        a run stopped early are NaN) and the metrics of :func:`run_plant_metrics`.

    Raises
    ------
    ValueError
        Invalid parameters, or a law whose joints are not the plant's.
    """
    bound = _checked_bound(divergence_bound_rad)
    if isinstance(plant, ModelArmParams):
        plant = mujoco_arm(plant)
    dt = plant.dt
    law = make_controller(kind, controller_params, dt)
    names = tuple(law.gains.joint_names)
    if names != tuple(plant.joint_names):
        raise ValueError(f'the law joint_names {list(names)!r} are not the plant joints '
                         f'{list(plant.joint_names)!r}')
    n = plant.n_joints
    m = int(round(duration_s / dt))
    if m < 1:
        raise ValueError(f'duration_s = {duration_s!r}: must be at least one period {dt} s')
    t = np.arange(m) * dt
    qd, dqd, ddqd = (np.ascontiguousarray(x) for x in reference.sample(t))
    if qd.shape != (m, n):
        raise ValueError(f'the reference has {qd.shape[-1]} joints; the plant has {n}')
    if payload_kg is not None:
        plant.payload_kg = payload_kg
    plant.reset()
    q_meas_0, _, effort_0 = plant.measure()
    law.reset(q_meas_0, tau0=effort_0)

    nan = np.full((m, n), np.nan)
    series = {'t': t, 'q': nan.copy(), 'q_true': nan.copy(), 'qd': qd, 'tau': nan.copy(),
              'effort': nan.copy()}
    diag = law.diagnostic_array()
    rows = {name: DIAGNOSTIC_NAMES.index(name) for name in RECORDED_DIAGNOSTICS
            if name in DIAGNOSTIC_NAMES}
    for name in rows:
        series[name] = nan.copy()
    rec_q, rec_q_true, rec_tau, rec_eff = (series[k] for k in ('q', 'q_true', 'tau', 'effort'))
    rec_diag = [(series[name], diag[row]) for name, row in rows.items()]
    fast = isinstance(plant, MujocoArm)
    if fast:
        qm, u = plant._qm, plant._u
        qpos, qadr = plant._qpos, plant._qadr
        advance = plant._advance
    step = law.step

    diverged_at = None
    ticks = m
    wall_start = time.perf_counter()
    k0 = 0
    while k0 < m:
        k1 = min(k0 + CHECK_TICKS, m)
        if fast:
            for k in range(k0, k1):
                rec_q[k] = qm
                rec_q_true[k] = qpos[qadr]
                rec_tau[k] = command = step(qm, qd[k], dqd[k], ddqd[k])
                for out, live in rec_diag:
                    out[k] = live
                advance(command)
                rec_eff[k] = u
        else:
            q = q_meas_0
            for k in range(k0, k1):
                rec_q[k] = q
                rec_q_true[k] = plant.q
                rec_tau[k] = command = step(q, qd[k], dqd[k], ddqd[k])
                for out, live in rec_diag:
                    out[k] = live
                plant.step(command)
                q, _, rec_eff[k] = plant.measure()
            q_meas_0 = q
        block = rec_q_true[k0:k1]
        bad = not np.all(np.isfinite(block)) or np.max(np.abs(block)) > bound \
            or not np.all(np.isfinite(rec_tau[k0:k1]))
        if bad and diverged_at is None:
            diverged_at = k1
            if stop_early:
                ticks = k1
                break
        k0 = k1
    wall = time.perf_counter() - wall_start
    if ticks < m:
        for key in series:
            if key not in ('t', 'qd'):
                series[key][ticks:] = np.nan
    metrics = _metrics(series, ticks, dt, window_s, law.gains.effort_limit, diverged_at,
                       wall)
    return series, metrics


def _metrics(series, ticks, dt, window_s, limit, diverged_at, wall):
    """The metrics of ``run_metrics`` from the recorded series of the ticks run."""
    t = series['t'][:ticks]
    start, stop = (0.0, math.inf) if window_s is None else window_s
    mask = window_mask(t, start, stop)
    if not np.any(mask):
        mask = np.ones(ticks, dtype=bool)  # stopped before the window: all ticks run
    q, q_true, qd, tau = (series[k][:ticks][mask] for k in ('q', 'q_true', 'qd', 'tau'))
    e = qd - q
    et = qd - q_true
    scored = int(mask.sum())
    dtau = np.diff(tau, axis=0)
    sat = np.abs(tau) >= np.asarray(limit) * (1.0 - SATURATION_TOLERANCE)
    out = {
        'rmse_deg': np.degrees(np.sqrt(np.mean(e * e, axis=0))),
        'maxe_deg': np.degrees(np.max(np.abs(e), axis=0)),
        'rmse_true_deg': np.degrees(np.sqrt(np.mean(et * et, axis=0))),
        'maxe_true_deg': np.degrees(np.max(np.abs(et), axis=0)),
        'chattering': (np.sqrt(np.mean(dtau * dtau, axis=0)) if len(dtau)
                       else np.zeros(tau.shape[1])),
        'effort_rms': np.sqrt(np.mean(tau * tau, axis=0)),
        'saturated_fraction': sat.mean(axis=0),
    }
    for name in ('theta', 'k_hat', 'rho3_hat'):
        if name in series:
            x = series[name][:ticks]
            out[f'{name}_peak'] = np.max(x, axis=0)
            out[f'{name}_final'] = x[-1].copy()
    finite = bool(np.all(np.isfinite(series['q_true'][:ticks]))
                  and np.all(np.isfinite(series['tau'][:ticks])))
    out.update({
        'ticks': ticks,
        'scored_ticks': scored,
        'finite': finite,
        'diverged': diverged_at is not None,
        'diverged_at_s': diverged_at * dt if diverged_at is not None else None,
        'duration_s': ticks * dt,
        'wall_time_s': wall,
    })
    return out


def run_plant_metrics(spec, controller_params, arm_params,
                      divergence_bound_rad=DIVERGENCE_BOUND_RAD):
    """:func:`~aitsm_control.simulation.closed_loop.run_metrics` of a run on a model-file
    arm: the same run (law, reference, window of ``spec``) and the same metric keys.

    Parameters
    ----------
    spec : RunSpec
        Law, reference, payload and length of the run; its reference must have the
        plant's joint count. The payload replaces the arm's ``payload_kg`` for the run.
    controller_params : mapping
        ``ros__parameters`` of the law.
    arm_params : ModelArmParams
        The simulated arm (built once per process, :func:`mujoco_arm`).
    divergence_bound_rad : float, optional

    Returns
    -------
    dict
        ``rmse_deg``, ``maxe_deg``, ``rmse_true_deg``, ``maxe_true_deg`` [deg],
        ``chattering``, ``effort_rms`` [N m], ``saturated_fraction``, ``theta_peak`` ..
        ``rho3_hat_final`` (per joint, (n,)); ``ticks``, ``scored_ticks``, ``finite``,
        ``diverged``, ``diverged_at_s``, ``duration_s``, ``wall_time_s``.
    """
    rate = controller_params.get('rate_hz')
    if rate is not None and abs(float(rate) - arm_params.rate_hz) > 1e-9 * arm_params.rate_hz:
        raise ValueError(f'controller rate_hz = {rate!r} differs from the simulator rate_hz = '
                         f'{arm_params.rate_hz!r}: offline runs step both at one rate')
    _, metrics = run_plant(spec.controller, controller_params, arm_params, spec.reference(),
                           spec.duration_s, spec.window_s, divergence_bound_rad,
                           payload_kg=spec.payload_kg)
    return metrics
