"""Speed of the control laws and of the offline trial matrix.

Usage::

    python bench/bench_core.py [--steps N] [--skip-matrix] [--json]

Prints, as a plain-text table (or with ``--json`` as one JSON line):

- microseconds per ``controller.step`` (median and p99 over ``--steps`` timed steps,
  default 20000, after a warm-up that also excludes numba's compilation) for the proposed
  law (``aitsm``) and Controller 2 (``itsm``), with 2 joints (the shipped gains) and with 6
  joints (the shipped gains repeated);
- wall time of the paper's eight-run offline matrix (520 s simulated at 1 kHz, no plots)
  with 1 and with 2 worker processes, and its multiple of real time (simulated seconds
  per wall second).

Timings on a shared machine vary from run to run; nothing here asserts a threshold.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

try:
    import aitsm_control  # noqa: F401
except ModuleNotFoundError:  # run from a source checkout without installing
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from aitsm_control.core import SPECS, load_params_file, make_controller  # noqa: E402
from aitsm_control.core.gains import PER_JOINT  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.trials.offline import run_matrix  # noqa: E402
from aitsm_control.trials.scenarios import PAPER_MATRIX  # noqa: E402
from aitsm_control.trials.trial import find_config_file  # noqa: E402

DT = 0.001
WARM_UP_STEPS = 2000


def widened_params(kind, n_joints):
    """The shipped gains of ``kind`` with every per-joint list repeated to n_joints."""
    params = load_params_file(find_config_file(f'{kind}.yaml'))
    for spec in SPECS[kind]:
        if spec.kind == PER_JOINT and spec.name in params:
            values = list(params[spec.name])
            params[spec.name] = [values[i % len(values)] for i in range(n_joints)]
    params['joint_names'] = [f'joint{i + 1}' for i in range(n_joints)]
    return params


def time_steps(kind, n_joints, n_steps):
    """Per-step wall times [us] of one law following a 30 deg, 20 s sinusoid."""
    controller = make_controller(kind, widened_params(kind, n_joints), DT)
    total = WARM_UP_STEPS + n_steps
    t = np.arange(total) * DT
    omega = 2 * np.pi / 20.0
    amplitude = np.radians(30.0)
    qd = (amplitude * np.sin(omega * t))[:, None] * np.ones(n_joints)
    dqd = (amplitude * omega * np.cos(omega * t))[:, None] * np.ones(n_joints)
    ddqd = -omega ** 2 * qd
    q = qd - np.radians(0.1) * np.cos(3 * omega * t)[:, None]  # a small, moving error
    controller.reset(q[0])
    step = controller.step
    for k in range(WARM_UP_STEPS):
        step(q[k], qd[k], dqd[k], ddqd[k])
    clock = time.perf_counter_ns
    out = np.empty(n_steps)
    for i, k in enumerate(range(WARM_UP_STEPS, total)):
        start = clock()
        step(q[k], qd[k], dqd[k], ddqd[k])
        out[i] = clock() - start
    return out * 1e-3


def time_matrix(jobs):
    """Wall time [s] of the eight-run offline matrix with ``jobs`` processes."""
    params = {kind: load_params_file(find_config_file(f'{kind}.yaml'))
              for kind in ('aitsm', 'itsm')}
    arm = load_simulator_params(find_config_file('simulator.yaml'))
    start = time.perf_counter()
    run_matrix(PAPER_MATRIX, params, arm, jobs=jobs)
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=20000,
                        help='timed steps per law (default 20000, at least 20000 recommended)')
    parser.add_argument('--skip-matrix', action='store_true',
                        help='time the laws only, not the offline matrix')
    parser.add_argument('--json', action='store_true', help='print one JSON line')
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error('--steps must be >= 1')

    steps = []
    for kind in ('aitsm', 'itsm'):
        for n_joints in (2, 6):
            us = time_steps(kind, n_joints, args.steps)
            steps.append({'controller': kind, 'joints': n_joints, 'steps': args.steps,
                          'median_us': float(np.median(us)),
                          'p99_us': float(np.percentile(us, 99))})
    matrix = []
    if not args.skip_matrix:
        simulated = sum(r.duration_s for r in PAPER_MATRIX)
        time_matrix(1)  # warm-up: numba caches loaded, imports done
        for jobs in (1, 2):
            wall = time_matrix(jobs)
            matrix.append({'jobs': jobs, 'runs': len(PAPER_MATRIX), 'simulated_s': simulated,
                           'wall_s': wall, 'x_real_time': simulated / wall})

    if args.json:
        print(json.dumps({'controller_step': steps, 'offline_matrix': matrix}))
        return 0
    print(f'controller.step at dt = {DT * 1e3:g} ms ({args.steps} timed steps, '
          f'{WARM_UP_STEPS} warm-up)')
    print(f'{"law":8s} {"joints":>6s} {"median us":>10s} {"p99 us":>8s}')
    for row in steps:
        print(f'{row["controller"]:8s} {row["joints"]:6d} {row["median_us"]:10.2f} '
              f'{row["p99_us"]:8.2f}')
    if matrix:
        print()
        print(f'offline matrix: {matrix[0]["runs"]} runs, {matrix[0]["simulated_s"]:g} s '
              'simulated, no plots')
        print(f'{"jobs":>4s} {"wall s":>8s} {"x real time":>12s}')
        for row in matrix:
            print(f'{row["jobs"]:4d} {row["wall_s"]:8.2f} {row["x_real_time"]:12.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
