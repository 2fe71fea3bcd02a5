"""What a trial of ``tune`` costs, and how long a whole study takes.

Prints the wall time of scoring one gain set (the paper's gains of each law) over the
default scenario set (the paper's matrix, 260 s simulated per law) with the compiled closed
loop and with the per-tick offline run, then, with ``--study``, runs the real command and
prints its wall time::

    .venv/bin/python bench/bench_tune.py                      # the cost of one trial
    .venv/bin/python bench/bench_tune.py --study --trials 200 --law aitsm --workers 2

Numbers depend on the machine and its load; nothing here is asserted.
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.tuning.evaluation import (  # noqa: E402
    _run_metrics,
    evaluate,
    offline_metrics,
    scenario_set,
)


def _time(fn, repeat):
    best = float('inf')
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3, help='best of N (default 3)')
    parser.add_argument('--study', action='store_true', help='also run a whole study')
    parser.add_argument('--law', default='aitsm')
    parser.add_argument('--trials', type=int, default=200)
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args()

    arm = load_simulator_params(REPO / 'config' / 'simulator.yaml')
    fused = _run_metrics()
    for kind in ('aitsm', 'itsm'):
        params = load_params_file(REPO / 'config' / f'{kind}.yaml')
        specs = scenario_set(kind)
        simulated = sum(s.duration_s for s in specs)
        evaluate(params, specs[:1], [arm], fused)  # compile outside the timing
        t_fused = _time(lambda p=params, s=specs: evaluate(p, s, [arm], fused), args.repeat)
        t_slow = _time(lambda p=params, s=specs: evaluate(p, s, [arm], offline_metrics), 1)
        print(f'{kind}: one trial ({len(specs)} runs, {simulated:g} s simulated): compiled '
              f'loop {t_fused:.2f} s ({simulated / t_fused:.0f}k ticks/s), per-tick offline run '
              f'{t_slow:.2f} s ({t_slow / t_fused:.1f}x)')
    if args.study:
        out = Path(tempfile.mkdtemp(prefix='bench_tune_'))
        cmd = [sys.executable, '-m', 'aitsm_control.tuning.cli', '--law', args.law,
               '--trials', str(args.trials), '--out', str(out), '--workers',
               str(args.workers), '--no-plots']
        start = time.perf_counter()
        run = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        wall = time.perf_counter() - start
        print(run.stdout.strip())
        if run.returncode:
            print(run.stderr, file=sys.stderr)
        print(f'tune --law {args.law} --trials {args.trials} --workers {args.workers}: '
              f'{wall:.0f} s wall (exit {run.returncode}), outputs included')
        shutil.rmtree(out, ignore_errors=True)


if __name__ == '__main__':
    main()
