"""A/B comparison of real-time loop configurations, interleaved to share the machine's load.

Usage::

    python bench/compare_loops.py --rounds 3 --duration 20 \\
        --config 'single=--executor single' --config 'events=--executor events' \\
        [--config 'old=@/path/to/other/checkout/bench/realtime_loop.py --executor single']

Each ``--config NAME=ARGS`` is a set of ``bench/realtime_loop.py`` arguments (a leading
``@PATH`` runs another copy of the script, e.g. an older checkout). Round r runs every
configuration once, in turn, so another test run that loads the machine for a while
hits all of them alike. Prints the median over the rounds of each number, the load
average seen, and with ``--json`` one JSON line of all the runs.
"""

import argparse
import json
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
KEYS = ('rate_hz', 'jitter_p50_us', 'jitter_p99_us', 'jitter_p999_us', 'jitter_max_us',
        'late_fraction', 'compute_p50_us', 'compute_p99_us', 'tick_p99_us', 'latency_p50_us',
        'latency_p99_us', 'stale_fraction', 'window_samples_missed', 'sim_late_fraction',
        'cpu_controller_pct', 'cpu_simulator_pct', 'probe_lost')


def cpu_idle_fraction(seconds=3.0):
    """Fraction of all CPUs idle over ``seconds`` (from /proc/stat)."""
    def read():
        with open('/proc/stat') as f:
            v = [int(x) for x in f.readline().split()[1:]]
        return v[3] + v[4], sum(v)
    i0, t0 = read()
    time.sleep(seconds)
    i1, t1 = read()
    return (i1 - i0) / max(1, t1 - t0)


def wait_quiet(min_idle, timeout):
    """Wait until the machine is at least ``min_idle`` idle; return the idle fraction."""
    deadline = time.monotonic() + timeout
    while True:
        idle = cpu_idle_fraction()
        if idle >= min_idle or time.monotonic() > deadline:
            return idle
        time.sleep(5.0)


def run_one(spec, duration):
    args = shlex.split(spec)
    script = HERE / 'realtime_loop.py'
    if args and args[0].startswith('@'):
        script = Path(args.pop(0)[1:])
    cmd = [sys.executable, str(script), '--duration', str(duration), '--json', *args]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=script.parents[1],
                         env=_env(script), timeout=duration + 180)
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        raise RuntimeError(f'{cmd} failed ({out.returncode}):\n{out.stdout}\n{out.stderr}')
    return json.loads(lines[-1])


def _env(script):
    import os

    env = dict(os.environ)
    env['PYTHONPATH'] = str(script.parents[1])
    return env


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', action='append', required=True, metavar='NAME=ARGS')
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--min-idle', type=float, default=0.0,
                        help='before each run wait (up to --max-wait s) until this fraction '
                        'of the CPUs is idle, e.g. 0.8 (other users of the machine)')
    parser.add_argument('--max-wait', type=float, default=600.0)
    args = parser.parse_args(argv)
    configs = [c.split('=', 1) if '=' in c else (c, '') for c in args.config]
    runs = {name: [] for name, _ in configs}
    for r in range(args.rounds):
        for name, spec in configs:
            idle = wait_quiet(args.min_idle, args.max_wait) if args.min_idle > 0 else None
            result = run_one(spec, args.duration)
            result['idle_before'] = idle
            runs[name].append(result)
            print(f'round {r + 1} {name}: rate {result["rate_hz"]:.1f} Hz, jitter p99 '
                  f'{result["jitter_p99_us"]:.0f} us, late {100 * result["late_fraction"]:.2f} '
                  f'%, latency p99 {result["latency_p99_us"]:.0f} us, load '
                  f'{result["load_before"][0]:.2f}, idle before '
                  f'{"-" if idle is None else f"{100 * idle:.0f} %"}', flush=True)
    print(f'\nmedian of {args.rounds} rounds x {args.duration:g} s')
    header = f'{"config":14s}' + ''.join(f'{k[:14]:>15s}' for k in KEYS) + '    load(1 min)'
    print(header)
    for name, _ in configs:
        cells = []
        for k in KEYS:
            values = [r[k] for r in runs[name] if k in r]
            cells.append(f'{statistics.median(values):15.4g}' if values else f'{"-":>15s}')
        loads = [r['load_before'][0] for r in runs[name]]
        print(f'{name:14s}' + ''.join(cells) + f'    {min(loads):.2f}-{max(loads):.2f}')
    if args.json:
        print(json.dumps(runs))
    return 0


if __name__ == '__main__':
    sys.exit(main())
