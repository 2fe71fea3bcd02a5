"""How fast the command changes: the grounds of the default ``effort_rate_limit``.

Usage::

    python bench/effort_rate.py [--realtime SECONDS] [--skip-offline]

Offline (no ROS): every run of the trial matrix, both laws, with the paper's and the tuned
gains (``config/<law>.yaml``, ``config/<law>_tuned.yaml``); prints the largest change of
the command from one tick to the next, per joint [N m/s].

With ``--realtime S``: the controller and the simulator as processes in real time
(``bench/realtime_loop.py --save``), once with the rate limit off (``effort_rate_limit``
0) and once with the default, both with the shipped files; prints, over the S seconds, the
largest step per joint, the ticks on which the rate limit changed the effort, and max |e|
per joint [deg].
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.control.safety import DEFAULT_EFFORT_RATE_LIMIT  # noqa: E402
from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.trials.offline import run_offline  # noqa: E402
from aitsm_control.trials.scenarios import select_runs  # noqa: E402


def offline_steps():
    """{(law, gains): (n,) largest |d tau / dt| over the matrix [N m/s]}."""
    arm = load_simulator_params(REPO / 'config' / 'simulator.yaml')
    worst = {}
    for spec in select_runs():
        for gains in ('paper', 'tuned'):
            name = spec.controller + ('' if gains == 'paper' else '_tuned')
            rec = run_offline(spec, load_params_file(REPO / 'config' / f'{name}.yaml'), arm)
            tau = rec.series['tau']
            step = np.abs(np.diff(tau, axis=0)).max(axis=0) / rec.meta['dt']
            key = (spec.controller, gains)
            worst[key] = np.maximum(worst.get(key, 0.0), step)
    return worst


def realtime_run(seconds, rate_limit, out):
    """One ``bench/realtime_loop.py`` run; returns its saved state rows."""
    cmd = [sys.executable, str(REPO / 'bench' / 'realtime_loop.py'), '--duration',
           str(seconds), '--save', str(out)]
    if rate_limit is not None:
        cmd += ['--ctl-param', f'effort_rate_limit:=[{rate_limit}, {rate_limit}]']
    subprocess.run(cmd, check=True, cwd=REPO, capture_output=True, text=True)
    data = np.load(out)
    fields = [str(f) for f in data['fields']]
    return {name: data['state_joints'][:, i, :] for i, name in enumerate(fields)}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--realtime', type=float, default=0.0, metavar='SECONDS',
                        help='also through the nodes in real time, this long per run')
    parser.add_argument('--skip-offline', action='store_true')
    args = parser.parse_args(argv)
    if not args.skip_offline:
        print('offline, the trial matrix: largest |d tau / dt| per joint [N m/s]')
        worst = offline_steps()
        for (law, gains), step in sorted(worst.items()):
            print(f'  {law:6s} {gains:6s} {step.round(0).tolist()}')
        overall = max(float(v.max()) for v in worst.values())
        print(f'  largest {overall:.0f} N m/s; default effort_rate_limit '
              f'{DEFAULT_EFFORT_RATE_LIMIT:g} = {DEFAULT_EFFORT_RATE_LIMIT / overall:.1f} x that')
    if args.realtime > 0.0:
        print(f'real time, controller + simulator processes, {args.realtime:g} s each')
        with tempfile.TemporaryDirectory() as tmp:
            for label, limit in (('off (0)', 0.0), (f'default ({DEFAULT_EFFORT_RATE_LIMIT:g})',
                                                    None)):
                rows = realtime_run(args.realtime, limit, Path(tmp) / 'run.npz')
                tau, limited = rows['tau'], rows['limited']
                ok = rows['fault'][:, 0] == 0
                step = np.abs(np.diff(tau[ok], axis=0)).max(axis=0) * 1000.0
                rate_ticks = int(np.sum(np.any(limited % 2.0 == 1.0, axis=1)))
                err = np.degrees(np.abs(rows['e']).max(axis=0))
                print(f'  rate limit {label:16s}: largest step {step.round(0).tolist()} '
                      f'N m/s, rate-limited ticks {rate_ticks} of {len(tau)}, max |e| '
                      f'{err.round(3).tolist()} deg')


if __name__ == '__main__':
    main()
