"""Speed of one offline closed-loop run: the compiled loop against ``run_offline``.

Usage::

    python bench/bench_closed_loop.py [--runs one_aitsm_T40 one_itsm_T40] [--all]
                                      [--repeats 3] [--jobs 1 2] [--json]

For each paper-matrix run (default one per law, T = 40 s: 80 s simulated at 1 kHz; ``--all``
for the eight), each way of running it and each number of worker processes, prints the
median over ``--repeats`` of:

- the wall time of one run [s], measured inside the worker around the call (process
  start-up and numba's compilation excluded by a warm-up run in every worker),
- the real-time factor per core: simulated seconds per wall second of that one worker
  (each worker is one single-threaded process, so one core), and the same per CPU second
  of the worker (``time.process_time``), which a machine shared with other work slows
  less.

The ways: ``compiled`` is :func:`aitsm_control.simulation.run_metrics` (law, plant and
metrics in one compiled loop, no series kept), ``compiled+record`` is
:func:`aitsm_control.simulation.run_record` (the same loop filling the series) and
``offline`` is :func:`aitsm_control.trials.offline.run_offline` (Python per tick). With
``jobs`` workers, ``jobs * repeats`` runs are spread over the pool at once, so every worker
is busy while it is timed. Last comes the ratio compiled / offline per number of workers,
of the wall and of the CPU real-time factors.

Timings on a shared machine vary from run to run; nothing here asserts a threshold.
"""

import argparse
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.simulation import run_metrics, run_record  # noqa: E402
from aitsm_control.trials.offline import run_offline  # noqa: E402
from aitsm_control.trials.scenarios import PAPER_MATRIX, RunSpec  # noqa: E402
from aitsm_control.trials.trial import find_config_file  # noqa: E402

RUNNERS = {'compiled': run_metrics, 'compiled+record': run_record, 'offline': run_offline}

DEFAULT_RUNS = ('one_aitsm_T40', 'one_itsm_T40')

# Per worker process: the shipped arm and gains.
_ARM = None
_PARAMS = None


def _init_worker():
    global _ARM, _PARAMS
    _ARM = load_simulator_params(find_config_file('simulator.yaml'))
    _PARAMS = {kind: load_params_file(find_config_file(f'{kind}.yaml'))
               for kind in ('aitsm', 'itsm')}
    # Warm-up: numba loads (or compiles) every kernel of both laws and both loops now.
    for kind in ('aitsm', 'itsm'):
        spec = RunSpec(kind, 'warm_up', period_s=0.05, n_periods=1)
        for run in RUNNERS.values():
            run(spec, _PARAMS[kind], _ARM)


def _timed_run(way, spec):
    """(wall [s], CPU [s]) of one run in this worker."""
    run = RUNNERS[way]
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    run(spec, _PARAMS[spec.controller], _ARM)
    return time.perf_counter() - wall_start, time.process_time() - cpu_start


def measure(way, spec, jobs, repeats):
    """Median wall and CPU time [s] of one run with ``jobs`` busy workers."""
    context = multiprocessing.get_context('spawn')
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context,
                             initializer=_init_worker) as pool:
        # Start every worker (and its warm-up) before the timed runs.
        list(pool.map(time.sleep, [0.0] * jobs))
        times = list(pool.map(_timed_run, [way] * (jobs * repeats), [spec] * (jobs * repeats)))
    wall, cpu = np.median(np.asarray(times), axis=0)
    return float(wall), float(cpu)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', nargs='+', default=list(DEFAULT_RUNS),
                        help='paper-matrix run names (default: %(default)s)')
    parser.add_argument('--all', action='store_true', help='all eight runs of the matrix')
    parser.add_argument('--repeats', type=int, default=3, help='timed runs per worker')
    parser.add_argument('--jobs', type=int, nargs='+', default=[1, 2],
                        help='numbers of worker processes (default: %(default)s)')
    parser.add_argument('--ways', nargs='+', default=list(RUNNERS), choices=list(RUNNERS))
    parser.add_argument('--json', action='store_true', help='one JSON line instead')
    args = parser.parse_args(argv)
    by_name = {spec.name: spec for spec in PAPER_MATRIX}
    names = list(by_name) if args.all else args.runs
    unknown = [name for name in names if name not in by_name]
    if unknown:
        parser.error(f'unknown run(s) {", ".join(unknown)}: choose from '
                     f'{", ".join(by_name)}')
    if args.repeats < 1 or any(j < 1 for j in args.jobs):
        parser.error('--repeats and --jobs must be >= 1')

    rows = []
    for name in names:
        spec = by_name[name]
        for jobs in args.jobs:
            for way in args.ways:
                wall, cpu = measure(way, spec, jobs, args.repeats)
                rows.append({'run': name, 'way': way, 'jobs': jobs, 'wall_s': wall,
                             'cpu_s': cpu, 'rtf_per_core': spec.duration_s / wall,
                             'rtf_per_cpu_second': spec.duration_s / cpu})
    ratios = []
    for name in names:
        for jobs in args.jobs:
            found = {r['way']: r for r in rows if r['run'] == name and r['jobs'] == jobs}
            if 'compiled' in found and 'offline' in found:
                fast, slow = found['compiled'], found['offline']
                ratios.append({
                    'run': name, 'jobs': jobs,
                    'ratio': fast['rtf_per_core'] / slow['rtf_per_core'],
                    'ratio_cpu': fast['rtf_per_cpu_second'] / slow['rtf_per_cpu_second']})
    if args.json:
        print(json.dumps({'cpus': os.cpu_count(), 'repeats': args.repeats, 'rows': rows,
                          'ratios': ratios}))
        return 0
    print(f'medians over {args.repeats} runs per worker; {os.cpu_count()} CPUs; '
          f'load average {os.getloadavg()[0]:.2f} at the end')
    print(f'{"run":15s} {"way":16s} {"jobs":>4s} {"wall/run [s]":>12s} '
          f'{"x real time/core":>16s} {"x per CPU s":>11s}')
    for r in rows:
        print(f'{r["run"]:15s} {r["way"]:16s} {r["jobs"]:4d} {r["wall_s"]:12.3f} '
              f'{r["rtf_per_core"]:16.1f} {r["rtf_per_cpu_second"]:11.1f}')
    for r in ratios:
        print(f'ratio compiled / offline, {r["run"]}, {r["jobs"]} worker(s): '
              f'{r["ratio"]:.2f} (wall), {r["ratio_cpu"]:.2f} (CPU)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
