"""Throughput beyond real time: an offline sweep of N gain sets on every core.

Usage::

    python bench/sweep.py [--trials 64] [--jobs J] [--seconds 10] [--kind aitsm] [--json]

Draws ``--trials`` gain sets around the shipped ones (``config/<kind>.yaml``; k1, rho1,
rho3-scale k3 and m_bar each scaled by a factor in [0.5, 2], log-uniform, seeded), runs
each as one offline trial (``aitsm_control.trials.offline.run_matrix`` with one parameter set per
run, ``jobs`` worker processes, default every core) of ``--seconds`` simulated seconds at
1 kHz (a T = 20 s sinusoid), and prints:

- wall time of one trial alone (N = 1, in this process) and of the N-trial sweep;
- cost per trial (wall / N) at N and at 1, the speed-up, and simulated seconds per wall
  second (the multiple of real time) for both;
- the best gain set by RMSE over the run's last half (not a tuning result: a check that
  the sweep did real work).

Nothing here asserts a threshold; numbers vary on a shared machine.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.trials.offline import default_jobs, run_matrix  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402
from aitsm_control.trials.trial import find_config_file  # noqa: E402

SCALED = ('k1', 'rho1', 'k3', 'm_bar')


def gain_sets(kind, n, seed=1):
    """n parameter mappings: the shipped gains with SCALED scaled by 2**U(-1, 1)."""
    base = load_params_file(find_config_file(f'{kind}.yaml'))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = dict(base)
        for name in SCALED:
            p[name] = [float(v) * 2.0 ** rng.uniform(-1.0, 1.0) for v in base[name]]
        out.append(p)
    return out


def rmse_deg(record):
    s = record.series
    half = s['t'] >= s['t'][-1] / 2
    return float(np.degrees(np.sqrt(np.mean((s['qd'][half] - s['q_true'][half]) ** 2))))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--trials', type=int, default=64)
    parser.add_argument('--jobs', type=int, default=default_jobs())
    parser.add_argument('--seconds', type=float, default=10.0, help='simulated s per trial')
    parser.add_argument('--kind', choices=('aitsm', 'itsm'), default='aitsm')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    arm = load_simulator_params(find_config_file('simulator.yaml'))
    spec = RunSpec(args.kind, 'sweep', period_s=args.seconds, n_periods=1)
    sets = gain_sets(args.kind, args.trials)
    with open('/proc/loadavg') as f:
        load = float(f.read().split()[0])

    run_matrix([spec], [sets[0]], arm, jobs=1)  # numba cache / imports warm in this process
    t0 = time.perf_counter()
    single = run_matrix([spec], [sets[0]], arm, jobs=1)[0]
    one = time.perf_counter() - t0

    t0 = time.perf_counter()
    records = run_matrix([spec] * args.trials, sets, arm, jobs=args.jobs)
    wall = time.perf_counter() - t0
    errors = [rmse_deg(r) for r in records]
    best = int(np.argmin(errors))
    result = {
        'trials': args.trials, 'jobs': args.jobs, 'cpus': os.cpu_count(),
        'sim_seconds_per_trial': args.seconds, 'load_before': load,
        'one_trial_wall_s': one, 'sweep_wall_s': wall,
        'cost_per_trial_s_at_1': one, 'cost_per_trial_s_at_n': wall / args.trials,
        'speedup': one * args.trials / wall,
        'realtime_factor_at_1': args.seconds / one,
        'realtime_factor_at_n': args.seconds * args.trials / wall,
        'one_trial_loop_s': single.meta['wall_time_s'],
        'best_trial': best, 'best_rmse_deg': errors[best],
        'median_rmse_deg': float(np.median(errors)),
    }
    print(f'{args.kind}: {args.trials} trials x {args.seconds:g} s simulated, {args.jobs} '
          f'jobs on {os.cpu_count()} CPUs, load {load:.2f}')
    print(f'  N = 1:  {one:7.2f} s wall  ({result["realtime_factor_at_1"]:6.1f} x real time; '
          f'the tick loop alone {single.meta["wall_time_s"]:.2f} s)')
    print(f'  N = {args.trials}: {wall:7.2f} s wall, {wall / args.trials:.3f} s per trial '
          f'({result["realtime_factor_at_n"]:6.1f} x real time, speed-up '
          f'{result["speedup"]:.2f} over N x one)')
    print(f'  RMSE over the last half: best {errors[best]:.3f} deg (trial {best}), median '
          f'{result["median_rmse_deg"]:.3f} deg')
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
