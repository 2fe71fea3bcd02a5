"""One offline closed-loop run (law + plant + metrics) as one compiled loop over the ticks.

:func:`~aitsm_control.trials.offline.run_offline` steps the law and the simulated arm from
Python, 15-20 us a tick. Here the same run is one numba function: every tick calls the
law's own compiled kernel (``Law.kernel`` of the law registry, e.g. ``_aitsm_tick`` of
:mod:`aitsm_control.core.laws`, on the packed arrays of the law object,
``kernel_arguments()``; one loop is compiled per law, with its kernel built in) and the
plant's own
:func:`~aitsm_control.plant.dynamics.tick_batch`, so a change to either carries over, and
accumulates the metrics of :func:`~aitsm_control.core.trial_metrics` as it goes. Neither
the law nor the plant is written twice: the series are ``run_offline``'s numbers, and the
metrics differ from ``trial_metrics`` on them only by the order of the sums (relative
1e-13).

The run is set up as ``run_offline`` sets it up:

- the reference ``qd, dqd, ddqd`` at ``t = k dt`` is sampled for the whole run up front
  (:meth:`~aitsm_control.core.SinusoidReference.sample`),
- the law is built by :func:`~aitsm_control.core.make_controller` (which validates the
  parameters and raises their ``ValueError``) and reset bumplessly with the first
  measurement and the effort the drive reports,
- the arm is a :class:`~aitsm_control.plant.FlexibleJointArm` reset to static equilibrium,
  with the payload of the run; its delay line holds the holding torque, and its
  measurement noise is the stream of ``numpy.random.default_rng(seed)`` the arm draws (one
  ``(2,)`` sample at the reset, one before every tick), drawn here for the whole run at
  once, which gives the same numbers.

At tick k the law sees the measured (noisy, quantized) position ``q_meas[k]``, its command
is clamped, delayed and applied over ``[k dt, (k+1) dt)`` by RK4, and the encoder gives
``q_meas[k+1]``.

:func:`run_metrics` stores no series and stops early when the run diverges (the true link
angle leaves ``+-divergence_bound_rad``, the plant state is not finite, or the law
overflowed); :func:`run_record` fills the series of a
:class:`~aitsm_control.trials.records.RunRecord` like ``run_offline`` and runs to the end.

This module never imports rclpy.
"""

import hashlib
import math
import numbers
import time
from pathlib import Path

import numpy as np
from numba import njit

from aitsm_control.core import LAWS, make_controller, window_mask
from aitsm_control.core.laws import (
    _D_K_HAT,
    _D_RHO3,
    _D_S,
    _D_TAU_RAW,
    _D_THETA,
    _aitsm_tick,
)
from aitsm_control.plant import FlexibleJointArm
from aitsm_control.plant.dynamics import params_vector, tick_batch
from aitsm_control.trials.offline import RECORDED_DIAGNOSTICS, check_consistent
from aitsm_control.trials.records import RunRecord

__all__ = ['DIVERGENCE_BOUND_RAD', 'SATURATION_TOLERANCE', 'run_metrics', 'run_record']

#: Default bound on the true link angles [rad]: beyond it a run counts as diverged (the
#: arm has swung more than 1.5 turns away from a reference of a few tens of degrees).
DIVERGENCE_BOUND_RAD = 10.0

#: A tick counts as saturated when ``|tau| >= effort_limit * (1 - SATURATION_TOLERANCE)``,
#: as :func:`~aitsm_control.trials.report.summarize_run` counts ``saturation_fraction``
#: (the law's clip returns the limit itself, so the tolerance only absorbs round-off).
SATURATION_TOLERANCE = 1e-9

# Rows of the metric accumulator array A (_N_ACC, 2), per joint.
(_A_SUM_E2, _A_MAX_E, _A_SUM_ET2, _A_MAX_ET, _A_SUM_TAU2, _A_SUM_DTAU2, _A_N_SAT,
 _A_THETA_PEAK, _A_K_HAT_PEAK, _A_RHO3_PEAK, _A_THETA_LAST, _A_K_HAT_LAST,
 _A_RHO3_LAST) = range(13)
_N_ACC = 13

# Entries of the integer status array C (_N_COUNT,).
(_C_TICKS, _C_SCORED, _C_NONFINITE, _C_DIVERGED, _C_PLANT_BAD, _C_STAMP) = range(6)
_N_COUNT = 6


def _source_stamp(paths):
    """An integer fingerprint (< 2**62) of the contents of the files ``paths``."""
    digest = hashlib.sha256()
    for path in sorted(str(p) for p in paths):
        digest.update(path.encode())
        digest.update(Path(path).read_bytes())
    return int.from_bytes(digest.digest()[:8], 'big') >> 2


def _kernel_sources(*kernels):
    """Every ``.py`` file of the packages that define the compiled ``kernels``."""
    folders = {Path(k.py_func.__code__.co_filename).parent for k in kernels}
    return sorted(p for folder in folders for p in folder.glob('*.py'))


def _make_closed_loop(stamp, law_tick):
    """Compile the loop of one law, with ``stamp`` and its kernel as closure constants.

    numba's cache of a function holds the code of the compiled functions it calls, but
    only notices changes to its own file; the key of a closure's cache entry includes the
    closure's values. With the fingerprint of the laws' and the plant's source files in the
    closure, a change there (a new term in a law kernel) compiles the loop anew instead
    of loading the old kernels from the cache. ``law_tick`` is the law's compiled tick
    (``Law.kernel``): each law gets its own loop, with its kernel called directly.
    """

    @njit(cache=True)
    def closed_loop(qd, dqd, ddqd, G, S, D, q_hist, tau_hist, k_law, first, a_vel, a_acc, dt,
                     d, gamma1, gamma2, lam, x, nsub, buf, delay, lim, p, noise_seq, noisy, res,
                     qm, dqm, eff, sat_level, i_start, i_stop, bound, stop_early, record,
                     rec_q, rec_q_true, rec_tau, rec_effort, rec_theta, rec_k_hat, rec_rho3,
                     rec_s, A, C):
        """Run ticks 0 .. m-1 of one closed loop; state arrays are advanced in place.

        The law arrays (``G`` .. ``tau_hist``, ``k_law`` and the scalars after it) are those of
        a reset law object; the plant arrays (``x`` .. ``eff``, batches of one) are those
        :func:`~aitsm_control.plant.dynamics.tick_batch` takes. ``noise_seq`` (m + 1, 2) [rad]
        holds the noise of every measurement when ``noisy``. Metrics accumulate over ticks
        ``[i_start, i_stop)``, or, when the loop stops before ``i_start``, over the ticks run.
        With ``record`` the series rows are written.
        """
        C[_C_STAMP] = stamp
        m = qd.shape[0]
        tau2 = np.zeros((1, 2))
        noise = np.zeros((1, 2))
        q = qm[0]
        cmd = tau2[0]
        prev = np.zeros(2)  # the command of the tick before
        for j in range(2):
            A[_A_THETA_PEAK, j] = -np.inf
            A[_A_K_HAT_PEAK, j] = -np.inf
            A[_A_RHO3_PEAK, j] = -np.inf
        for k in range(m):
            if k == i_start:
                # The window starts: what was accumulated before it is not scored.
                for r in range(_A_THETA_PEAK):
                    A[r, 0] = 0.0
                    A[r, 1] = 0.0
                C[_C_SCORED] = 0
            if record:
                for j in range(2):
                    rec_q[k, j] = q[j]
                    rec_q_true[k, j] = x[0, j]
            law_tick(q, qd[k], dqd[k], ddqd[k], G, S, D, q_hist, tau_hist, k_law + k,
                     first and k == 0, a_vel, a_acc, dt, d, gamma1, gamma2, lam, cmd)
            law_ok = math.isfinite(D[_D_TAU_RAW, 0]) and math.isfinite(D[_D_TAU_RAW, 1])
            if not law_ok:
                C[_C_NONFINITE] += 1
            # Metrics of this tick: the measurement the law saw and the command it gave.
            if k < i_stop:
                scored = C[_C_SCORED]
                for j in range(2):
                    e = qd[k, j] - q[j]
                    et = qd[k, j] - x[0, j]
                    tau = cmd[j]
                    A[_A_SUM_E2, j] += e * e
                    A[_A_MAX_E, j] = max(A[_A_MAX_E, j], abs(e))
                    A[_A_SUM_ET2, j] += et * et
                    A[_A_MAX_ET, j] = max(A[_A_MAX_ET, j], abs(et))
                    A[_A_SUM_TAU2, j] += tau * tau
                    if scored > 0:
                        dtau = tau - prev[j]
                        A[_A_SUM_DTAU2, j] += dtau * dtau
                    if abs(tau) >= sat_level[j]:
                        A[_A_N_SAT, j] += 1.0
                C[_C_SCORED] = scored + 1
            for j in range(2):
                theta, k_hat, rho3 = D[_D_THETA, j], D[_D_K_HAT, j], D[_D_RHO3, j]
                A[_A_THETA_PEAK, j] = max(A[_A_THETA_PEAK, j], theta)
                A[_A_K_HAT_PEAK, j] = max(A[_A_K_HAT_PEAK, j], k_hat)
                A[_A_RHO3_PEAK, j] = max(A[_A_RHO3_PEAK, j], rho3)
                A[_A_THETA_LAST, j] = theta
                A[_A_K_HAT_LAST, j] = k_hat
                A[_A_RHO3_LAST, j] = rho3
            if record:
                for j in range(2):
                    rec_tau[k, j] = cmd[j]
                    rec_theta[k, j] = D[_D_THETA, j]
                    rec_k_hat[k, j] = D[_D_K_HAT, j]
                    rec_rho3[k, j] = D[_D_RHO3, j]
                    rec_s[k, j] = D[_D_S, j]
            prev[0] = cmd[0]
            prev[1] = cmd[1]
            if noisy:
                noise[0, 0] = noise_seq[k + 1, 0]
                noise[0, 1] = noise_seq[k + 1, 1]
            bad = tick_batch(x, k, dt, nsub, tau2, buf, delay, lim, p, noise, res, qm, dqm, eff)
            if record:
                rec_effort[k, 0] = eff[0, 0]
                rec_effort[k, 1] = eff[0, 1]
            C[_C_TICKS] = k + 1
            plant_ok = bad < 0
            for i in range(8):
                if not math.isfinite(x[0, i]):
                    plant_ok = False
            if not plant_ok:
                C[_C_PLANT_BAD] = 1
            if not (plant_ok and law_ok and abs(x[0, 0]) <= bound and abs(x[0, 1]) <= bound):
                if C[_C_DIVERGED] == 0:
                    C[_C_DIVERGED] = k + 1
                if stop_early:
                    return

    return closed_loop


#: Fingerprint of the source files of the kernels the loop calls (core and plant).
KERNEL_SOURCE_STAMP = _source_stamp(_kernel_sources(
    _aitsm_tick, *(law.kernel for law in LAWS.values()), tick_batch))
# The compiled loop of each law kernel, made on first use.
_LOOPS = {}


def _loop_for(kernel):
    if kernel not in _LOOPS:
        _LOOPS[kernel] = _make_closed_loop(KERNEL_SOURCE_STAMP, kernel)
    return _LOOPS[kernel]


def _setup(spec, controller_params, arm_params):
    """Law, arm, reference and window of one run, as ``run_offline`` builds them."""
    check_consistent(spec, controller_params, arm_params)
    dt = arm_params.control_dt
    controller = make_controller(spec.controller, controller_params, dt)
    if controller.n_joints != 2:
        raise ValueError(f'joint_names has {controller.n_joints} joints; the simulated arm '
                         'has 2')
    kernel = controller.kernel
    params = arm_params.replace(payload_kg=spec.payload_kg)
    arm = FlexibleJointArm(params, dt=dt)
    arm.reset()

    n_ticks = int(round(spec.duration_s / dt))
    t = np.arange(n_ticks) * dt
    qd, dqd, ddqd = (np.ascontiguousarray(x) for x in spec.reference().sample(t))
    start, stop = spec.window_s
    in_window = np.flatnonzero(window_mask(t, start, stop))  # contiguous: t increases

    q_meas_0, dq_meas_0, effort_0 = arm.measure()
    controller.reset(q_meas_0, tau0=effort_0)
    # The arm's noise stream: default_rng(seed) re-seeded at the reset, one standard
    # normal (2,) sample for the reset's measurement and one before every tick.
    noisy = params.position_noise_std > 0.0
    if noisy:
        noise_seq = np.random.default_rng(params.seed).standard_normal((n_ticks + 1, 2))
        noise_seq *= params.position_noise_std
    else:
        noise_seq = np.zeros((1, 2))
    delay = params.actuation_delay_ticks
    plant = {
        'x': arm.state.reshape(1, 8),
        'nsub': arm.n_substeps,
        # The delay line after a reset holds the holding torque, which the drive reports.
        'buf': np.tile(effort_0, (1, delay + 1, 1)),
        'delay': np.array([delay], dtype=np.int64),
        'lim': np.array([params.effort_limit], dtype=np.float64),
        'p': params_vector(params).reshape(1, -1),
        'noise_seq': noise_seq,
        'noisy': noisy,
        'res': np.array([math.radians(params.encoder_resolution_deg)]),
        'qm': q_meas_0.reshape(1, 2).copy(),
        'dqm': dq_meas_0.reshape(1, 2).copy(),
        'eff': effort_0.reshape(1, 2).copy(),
    }
    return {
        'dt': dt, 'controller': controller, 'kernel': kernel, 'arm': arm, 'plant': plant,
        't': t, 'qd': qd, 'dqd': dqd, 'ddqd': ddqd, 'n_ticks': n_ticks,
        'i_start': int(in_window[0]), 'i_stop': int(in_window[-1]) + 1,
    }


def _checked_bound(bound):
    if not (isinstance(bound, numbers.Real) and not isinstance(bound, bool)
            and math.isfinite(bound) and bound > 0.0):
        raise ValueError(f'divergence_bound_rad = {bound!r}: must be a finite number > 0 '
                         '[rad]')
    return float(bound)


def _run(setup, record, stop_early, bound):
    """Call the compiled loop on a set-up run; returns (A, C, series or None, wall [s])."""
    law = setup['controller']
    plant = setup['plant']
    limit = np.asarray(law.gains.effort_limit, dtype=np.float64)
    m = setup['n_ticks'] if record else 0
    names = ('q', 'q_true', 'tau', 'effort') + RECORDED_DIAGNOSTICS
    series = {name: np.empty((m, 2)) for name in names}
    A = np.zeros((_N_ACC, 2))
    C = np.zeros(_N_COUNT, dtype=np.int64)
    loop = _loop_for(setup['kernel'])
    wall_start = time.perf_counter()
    # The law object's own packed arrays (core.laws._TdeLaw.kernel_arguments).
    loop(
        setup['qd'], setup['dqd'], setup['ddqd'], *law.kernel_arguments(), plant['x'],
        plant['nsub'], plant['buf'],
        plant['delay'], plant['lim'], plant['p'], plant['noise_seq'], plant['noisy'],
        plant['res'], plant['qm'], plant['dqm'], plant['eff'],
        limit * (1.0 - SATURATION_TOLERANCE), setup['i_start'], setup['i_stop'],
        bound, stop_early, record, series['q'], series['q_true'], series['tau'],
        series['effort'], series['theta'], series['k_hat'], series['rho3_hat'],
        series['s'], A, C)
    wall = time.perf_counter() - wall_start
    return A, C, (series if record else None), wall


def run_metrics(spec, controller_params, arm_params, divergence_bound_rad=DIVERGENCE_BOUND_RAD):
    """Simulate one run in the compiled loop and return its metrics; no series are kept.

    Parameters
    ----------
    spec : RunSpec
        Law, reference, payload and length of the run.
    controller_params : mapping
        ``ros__parameters`` of the law (as for ``run_offline``).
    arm_params : ArmParams
        The simulated arm; ``payload_kg`` is replaced by ``spec.payload_kg``.
    divergence_bound_rad : float, optional
        The loop stops when a true link angle leaves ``+-divergence_bound_rad`` [rad],
        the plant state is not finite, or the law's torque before the clip is not finite.

    Returns
    -------
    dict
        Per joint, (2,) float ndarrays, over the metric window ``spec.window_s``: with the
        same definitions as :func:`~aitsm_control.core.trial_metrics` and
        :func:`~aitsm_control.trials.report.summarize_run`, ``rmse_deg``, ``maxe_deg``
        [deg] (measured q), ``rmse_true_deg``, ``maxe_true_deg`` [deg] (true q),
        ``chattering`` [N m] (RMS of the tick-to-tick change of the command),
        ``effort_rms`` [N m] (of the command), ``saturated_fraction`` (share of ticks with
        ``|tau| >= effort_limit``); over the whole run: ``theta_peak``, ``theta_final``,
        ``k_hat_peak``, ``k_hat_final`` [1/s], ``rho3_hat_peak``, ``rho3_hat_final``
        [rad/s^2]. Scalars: ``ticks`` (int, ticks run), ``scored_ticks`` (int, ticks the
        metrics cover), ``nonfinite_ticks`` (int, ticks whose torque before the clip was
        not finite), ``finite`` (bool: every command and plant state of the ticks run was
        finite), ``diverged`` (bool: the loop stopped early), ``diverged_at_s`` (float
        [s], simulated time at which it stopped, or None), ``duration_s`` [s] (simulated)
        and ``wall_time_s`` [s] (of the loop; a process's first call also loads or
        compiles it).

        A diverged run still has finite metrics: the loop stops before a non-finite
        state reaches them, and they cover the ticks of the window that ran, or, when it
        stopped before the window, all ticks that ran (``chattering`` is 0 with one
        tick).

    Raises
    ------
    ValueError
        Invalid or inconsistent parameters: the error ``run_offline`` raises.
    """
    bound = _checked_bound(divergence_bound_rad)
    setup = _setup(spec, controller_params, arm_params)
    A, C, _, wall = _run(setup, False, True, bound)
    scored = int(C[_C_SCORED])
    diffs = max(scored - 1, 1)

    def rms(row, count):
        return np.sqrt(A[row] / count)

    diverged = bool(C[_C_DIVERGED])
    ticks = int(C[_C_TICKS])
    return {
        'rmse_deg': np.degrees(rms(_A_SUM_E2, scored)),
        'maxe_deg': np.degrees(A[_A_MAX_E]),
        'rmse_true_deg': np.degrees(rms(_A_SUM_ET2, scored)),
        'maxe_true_deg': np.degrees(A[_A_MAX_ET]),
        'chattering': rms(_A_SUM_DTAU2, diffs),
        'effort_rms': rms(_A_SUM_TAU2, scored),
        'saturated_fraction': A[_A_N_SAT] / scored,
        'theta_peak': A[_A_THETA_PEAK].copy(),
        'theta_final': A[_A_THETA_LAST].copy(),
        'k_hat_peak': A[_A_K_HAT_PEAK].copy(),
        'k_hat_final': A[_A_K_HAT_LAST].copy(),
        'rho3_hat_peak': A[_A_RHO3_PEAK].copy(),
        'rho3_hat_final': A[_A_RHO3_LAST].copy(),
        'ticks': ticks,
        'scored_ticks': scored,
        'nonfinite_ticks': int(C[_C_NONFINITE]),
        'finite': not (C[_C_NONFINITE] or C[_C_PLANT_BAD]),
        'diverged': diverged,
        'diverged_at_s': ticks * setup['dt'] if diverged else None,
        'duration_s': ticks * setup['dt'],
        'wall_time_s': wall,
    }


def run_record(spec, controller_params, arm_params):
    """Simulate one run in the compiled loop and record it, as ``run_offline`` does.

    Parameters
    ----------
    spec : RunSpec
    controller_params : mapping
    arm_params : ArmParams
        As for :func:`run_metrics`.

    Returns
    -------
    RunRecord
        The record of :func:`~aitsm_control.trials.offline.run_offline`: the same meta
        (``source = 'offline_compiled'``, and ``diverged_at_s``: simulated time [s] after
        which the arm first left +-:data:`DIVERGENCE_BOUND_RAD`, the plant state or the
        law's torque was not finite, or None) and the same series ``t``, ``q``,
        ``q_true``, ``qd``, ``tau``, ``effort``, ``theta``, ``k_hat``, ``rho3_hat``, ``s``
        (m, 2). The run always goes to the end, as ``run_offline``'s does.

    Raises
    ------
    ValueError
        Invalid or inconsistent parameters: the error ``run_offline`` raises.
    """
    setup = _setup(spec, controller_params, arm_params)
    q_true_0 = setup['arm'].q
    _, C, recorded, wall = _run(setup, True, False, DIVERGENCE_BOUND_RAD)
    law = setup['controller']
    meta = spec.metadata()
    meta.update({
        'dt': setup['dt'],
        'joint_names': list(law.gains.joint_names),
        'effort_limit': [float(x) for x in law.gains.effort_limit],
        'q0': q_true_0.tolist(),
        'nonfinite_ticks': int(C[_C_NONFINITE]),
        'wall_time_s': wall,
        'source': 'offline_compiled',
        'diverged_at_s': int(C[_C_DIVERGED]) * setup['dt'] if C[_C_DIVERGED] else None,
    })
    series = {'t': setup['t'], 'q': recorded['q'], 'q_true': recorded['q_true'],
              'qd': setup['qd'], 'tau': recorded['tau'], 'effort': recorded['effort']}
    series.update({name: recorded[name] for name in RECORDED_DIAGNOSTICS})
    return RunRecord(meta, series)
