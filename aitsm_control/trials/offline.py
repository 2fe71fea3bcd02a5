"""Runs of the trial matrix on the simulated arm, without ROS.

One run is the closed loop of the paper's trials at the control period ``dt`` (1 ms): at
tick k, with t = k dt,

1. the reference ``qd, dqd, ddqd`` at t (:meth:`SinusoidReference.sample`, computed for the
   whole run up front),
2. ``tau = controller.step(q_meas[k], qd, dqd, ddqd)``: the law sees the measured,
   quantized encoder position, never the true one,
3. ``arm.step(tau)`` integrates the plant over [t, t + dt) with the torque held,
4. ``arm.measure()`` gives ``q_meas[k+1]``.

Every tick records t, the measured and the true link angles, the reference, the command,
the applied effort and the law's ``theta``, ``k_hat``, ``rho3_hat`` (A_hat for Controller 2)
and ``s`` into arrays allocated before the loop. The result is a
:class:`~aitsm_control.trials.records.RunRecord`, the plain data
:mod:`aitsm_control.trials.report` turns
into tables and plots.

The arm starts at static equilibrium at the simulator's ``initial_positions``, held by the
drive's holding torque g(q0). The law takes over bumplessly: it is reset with the first
measurement and the effort the drive reports (``q[k<0] = q_meas[0]``,
``tau[k<0] = effort[0]``), as the controller node does on its first JointState. With
the plain reset ``tau[k<0] = 0`` the first commands are almost nothing and joint 1 sags some 20°
before TDE has caught up with the 10 N m gravity load.

Runs are independent and deterministic (the plant's noise generator is seeded at reset), so
:func:`run_matrix` spreads them over processes without changing a single number.

This module never imports rclpy.
"""

import math
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import numpy as np

from aitsm_control.core import make_controller
from aitsm_control.core.laws import DIAGNOSTIC_NAMES
from aitsm_control.plant import ArmParams
from aitsm_control.trials.records import RunRecord
from aitsm_control.trials.sim_arm import make_run_plant

#: Law diagnostics recorded every tick, besides the torque.
RECORDED_DIAGNOSTICS = ('theta', 'k_hat', 'rho3_hat', 's')

#: Ticks between two progress reports of a run.
PROGRESS_TICKS = 1000


def check_consistent(spec, controller_params, arm_params):
    """Refuse a params file written for the other law or for another rate.

    Raises
    ------
    ValueError
        ``controller_type`` is not ``spec.controller``, or ``rate_hz`` is not the
        simulator's.
    """
    kind = controller_params.get('controller_type')
    if kind is not None and kind != spec.controller:
        raise ValueError(f'controller params are for controller_type {kind!r}, but the run '
                         f'{spec.name} needs {spec.controller!r}')
    rate = controller_params.get('rate_hz')
    if rate is not None and abs(float(rate) - arm_params.rate_hz) > 1e-9 * arm_params.rate_hz:
        raise ValueError(f'controller rate_hz = {rate!r} differs from the simulator rate_hz = '
                         f'{arm_params.rate_hz!r}: offline runs step both at one rate')


def run_offline(spec, controller_params, arm_params, progress=None):
    """Simulate one run of the matrix and record it.

    Parameters
    ----------
    spec : RunSpec
        Law, reference, payload and length of the run.
    controller_params : mapping
        ``ros__parameters`` of the law's params file (``config/aitsm.yaml`` or
        ``config/itsm.yaml``). If it names a ``controller_type``, it must be
        ``spec.controller``; if it names a ``rate_hz``, it must equal the simulator's.
    arm_params : ArmParams or ModelArmParams
        The simulated arm (:func:`aitsm_control.trials.sim_arm.load_arm_params`): the
        paper's, whose ``payload_kg`` is replaced by ``spec.payload_kg``, or a model file's,
        stepped through the :class:`~aitsm_control.plant.Plant` interface. The control
        period is ``arm_params.control_dt``.
    progress : callable, optional
        Called as ``progress(seconds)`` with the simulated time [s] done since the last
        call, every :data:`PROGRESS_TICKS` ticks and at the end.

    Returns
    -------
    RunRecord
        ``meta``: ``spec.metadata()`` plus ``dt`` [s], ``joint_names``, ``effort_limit``
        [N m] (the law's clip), ``q0`` [rad] (true initial angles), ``nonfinite_ticks``,
        ``wall_time_s`` and ``source = 'offline'``. ``series`` (m = duration / dt samples,
        n = the arm's joints): ``t`` (m,) [s]; ``q`` measured and ``q_true`` true link angles,
        ``qd`` reference (m, n) [rad]; ``tau`` command and ``effort`` applied torque (m, n)
        [N m]; ``theta``, ``k_hat`` [1/s], ``rho3_hat`` [rad/s^2], ``s`` [rad/s] (m, n).
        Row k holds the values at t = k dt: the measurement the law saw and the command it
        gave.

    Raises
    ------
    ValueError
        Invalid or inconsistent parameters (the message names the parameter).
    """
    check_consistent(spec, controller_params, arm_params)
    dt = arm_params.control_dt
    controller = make_controller(spec.controller, controller_params, dt)
    arm = make_run_plant(arm_params, spec.payload_kg, dt)
    n = arm.n_joints
    if controller.n_joints != n:
        raise ValueError(f'joint_names has {controller.n_joints} joints; the simulated arm '
                         f'has {n} {list(arm.joint_names)}')
    if not isinstance(arm_params, ArmParams) and \
            tuple(controller.gains.joint_names) != tuple(arm.joint_names):
        raise ValueError(f'joint_names {list(controller.gains.joint_names)} are not the '
                         f'joints of {arm_params.model_file}, {list(arm.joint_names)}, in '
                         'that order')
    if len(spec.amplitude_deg) != n:  # one amplitude for every joint
        spec = spec.for_joints(n)

    n_ticks = int(round(spec.duration_s / dt))
    t = np.arange(n_ticks) * dt
    qd, dqd, ddqd = (np.ascontiguousarray(x) for x in spec.reference().sample(t))
    q_meas = np.empty((n_ticks, n))
    q_true = np.empty((n_ticks, n))
    tau = np.empty((n_ticks, n))
    effort = np.empty((n_ticks, n))
    diag = {name: np.empty((n_ticks, n)) for name in RECORDED_DIAGNOSTICS}
    theta, k_hat, rho3_hat, s = (diag[name] for name in RECORDED_DIAGNOSTICS)

    q_true_0 = arm.q
    q_meas[0], _, effort_0 = arm.measure()
    controller.reset(q_meas[0], tau0=effort_0)
    nonfinite_ticks = 0
    step = controller.step
    # The live diagnostics array (no per-tick dict of copies: a third of the tick's cost).
    d = controller.diagnostic_array()
    i_theta, i_k_hat, i_rho3, i_s, i_raw = (DIAGNOSTIC_NAMES.index(name) for name in (
        'theta', 'k_hat', 'rho3_hat', 's', 'tau_raw'))
    isfinite = math.isfinite
    arm_step, arm_measure = arm.step, arm.measure
    wall_start = time.perf_counter()
    for k in range(n_ticks):
        q_true[k] = arm.q
        tau[k] = command = step(q_meas[k], qd[k], dqd[k], ddqd[k])
        theta[k] = d[i_theta]
        k_hat[k] = d[i_k_hat]
        rho3_hat[k] = d[i_rho3]
        s[k] = d[i_s]
        if not all(map(isfinite, d[i_raw].tolist())):
            nonfinite_ticks += 1
        arm_step(command)
        measured, _, effort[k] = arm_measure()
        if k + 1 < n_ticks:
            q_meas[k + 1] = measured
        if progress is not None and (k + 1) % PROGRESS_TICKS == 0:
            progress(PROGRESS_TICKS * dt)
    wall = time.perf_counter() - wall_start
    if progress is not None and n_ticks % PROGRESS_TICKS:
        progress((n_ticks % PROGRESS_TICKS) * dt)

    meta = spec.metadata()
    meta.update({
        'dt': dt,
        'joint_names': list(controller.gains.joint_names),
        'effort_limit': [float(x) for x in controller.gains.effort_limit],
        'q0': q_true_0.tolist(),
        'nonfinite_ticks': nonfinite_ticks,
        'wall_time_s': wall,
        'source': 'offline',
    })
    series = {'t': t, 'q': q_meas, 'q_true': q_true, 'qd': qd, 'tau': tau, 'effort': effort}
    series.update(diag)
    return RunRecord(meta, series)


# Simulated seconds done by all workers of a pool, shared with the parent process.
_worker_counter = None


def _init_worker(counter):
    global _worker_counter
    _worker_counter = counter


def _count_progress(seconds):
    with _worker_counter.get_lock():
        _worker_counter.value += seconds


def _run_job(job, progress=None):
    index, spec, controller_params, arm_params = job
    if progress is None and _worker_counter is not None:
        progress = _count_progress
    return index, run_offline(spec, controller_params, arm_params, progress)


def default_jobs():
    """Number of CPUs this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def run_matrix(specs, controller_params, arm_params, jobs=1, on_done=None, on_progress=None):
    """Simulate several runs, in parallel processes if ``jobs > 1``.

    Parameters
    ----------
    specs : sequence of RunSpec
    controller_params : mapping of str to mapping, or sequence of mapping
        ``ros__parameters`` per law kind (``'aitsm'``, ``'itsm'``); every kind used by
        ``specs`` must be present. Or one mapping per run, in the order of ``specs`` (a
        sweep over gain sets, ``bench/sweep.py``).
    arm_params : ArmParams
    jobs : int
        Worker processes, >= 1. With 1 the runs go one after the other in this process.
    on_done : callable, optional
        Called as ``on_done(record)`` in this process as each run finishes (in completion
        order); for progress display.
    on_progress : callable, optional
        Called as ``on_progress(seconds)`` in this process with the simulated time [s]
        done by all runs since the last call, a few times a second.

    Returns
    -------
    list of RunRecord
        In the order of ``specs``, whatever the completion order.

    Raises
    ------
    ValueError
        ``jobs < 1``, a law without parameters, or any error of :func:`run_offline`.
    """
    specs = list(specs)
    if isinstance(jobs, bool) or int(jobs) != jobs or jobs < 1:
        raise ValueError(f'jobs = {jobs!r}: must be an integer >= 1')
    if isinstance(controller_params, (list, tuple)):  # one mapping per run (a gain sweep)
        if len(controller_params) != len(specs):
            raise ValueError(f'{len(controller_params)} controller parameter sets for '
                             f'{len(specs)} runs: give one per run, or a mapping by law')
        per_run = list(controller_params)
    else:
        missing = sorted({s.controller for s in specs} - set(controller_params))
        if missing:
            raise ValueError(f'no controller parameters given for {", ".join(missing)}')
        per_run = [controller_params[s.controller] for s in specs]
    job_list = [(i, s, per_run[i], arm_params) for i, s in enumerate(specs)]
    records = [None] * len(specs)
    if jobs == 1 or len(specs) <= 1:
        for job in job_list:
            i, record = _run_job(job, on_progress)
            records[i] = record
            if on_done is not None:
                on_done(record)
        return records
    context = multiprocessing.get_context()
    counter = context.Value('d', 0.0)
    reported = 0.0
    # Longest runs first keeps both workers busy until the end.
    job_list.sort(key=lambda job: -job[1].duration_s)
    with ProcessPoolExecutor(max_workers=min(int(jobs), len(specs)), mp_context=context,
                             initializer=_init_worker, initargs=(counter,)) as pool:
        pending = {pool.submit(_run_job, job) for job in job_list}
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            if on_progress is not None:
                total = counter.value
                if total > reported:
                    on_progress(total - reported)
                    reported = total
            for future in done:
                i, record = future.result()
                records[i] = record
                if on_done is not None:
                    on_done(record)
    return records
