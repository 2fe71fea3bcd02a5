"""Lockstep through the real nodes: steps per second and CPU per step of each process.

Usage::

    python bench/lockstep_steps.py [--period T] [--jobs N] [--runs N] [--record state|all]
        [--param NAME:=VALUE ...]

Runs ``--runs`` lockstep runs (two periods of T each, the proposed law and Controller 2 in
turn, no payload), ``--jobs`` at a time, exactly as ``trial --mode lockstep`` does, and prints
per run: steps per second (the simulator's counter, from the bag), and the CPU time per step
of the simulator, the controller and the recorder (from /proc, between the first tick and
the last). Where a step's time goes: a step is two hops (joint_states to the controller, the
command back), each a publish, a wake-up of the other process and a callback, plus
``/clock`` and ``controller/state``; the CPU per step of the three processes over the machine's
cores bounds the rate of ``--jobs`` runs together. ``--param`` adds a parameter of both the
simulator and the controller to copies of the shipped params files (e.g.
``thread_priority:=50``).
"""

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from aitsm_control.trials import trial_nodes  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402
from aitsm_control.trials.trial import find_config_file  # noqa: E402


def _with_params(path, params, out):
    """A copy of params file ``path`` in ``out`` with ``NAME:=VALUE`` entries appended to
    its (only) node's ``ros__parameters``."""
    if not params:
        return path
    lines = [f'    {name}: {value}' for name, value in (p.split(':=', 1) for p in params)]
    copy = out / path.name
    copy.write_text(path.read_text().rstrip('\n') + '\n' + '\n'.join(lines) + '\n')
    return copy


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--period', type=float, default=5.0, help='T [s] (default 5)')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--runs', type=int, default=None, help='default: --jobs')
    parser.add_argument('--record', choices=('state', 'all'), default='state')
    parser.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='parameter of both nodes, e.g. thread_priority:=50; repeatable')
    args = parser.parse_args(argv)
    runs = args.runs or args.jobs
    specs = [RunSpec(('aitsm', 'itsm')[i % 2], f'bench{i}', args.period) for i in range(runs)]
    topics = (trial_nodes.STATE_RECORD_TOPICS if args.record == 'state'
              else trial_nodes.TRIAL_RECORD_TOPICS)
    out = Path(tempfile.mkdtemp(prefix='lockstep_bench_'))
    try:
        (out / 'params').mkdir()
        sim_params = _with_params(find_config_file('simulator.yaml'), args.param,
                                  out / 'params')
        ctl_params = {k: _with_params(find_config_file(f'{k}.yaml'), args.param, out / 'params')
                      for k in ('aitsm', 'itsm')}
        started = time.perf_counter()
        records = trial_nodes.run_matrix_nodes(
            specs, 'lockstep', sim_params, ctl_params, out, 0.001, jobs=args.jobs,
            topics=topics)
        wall = time.perf_counter() - started
    finally:
        shutil.rmtree(out, ignore_errors=True)
    steps = 0
    for record in records:
        counters, cpu = record.meta['lockstep'], record.meta['cpu_s']
        steps += counters['steps']
        per_step = ', '.join(f'{name} {1e3 * value / counters["steps"]:.3f}'
                             for name, value in cpu.items() if value is not None)
        print(f'{record.name}: {counters["steps"]} steps, {counters["steps_per_s"]:.0f} '
              f'steps/s, {counters["missed_commands"]} missed; CPU ms/step: {per_step}')
    print(f'{len(records)} run(s), {args.jobs} job(s): {steps} steps in {wall:.1f} s wall '
          f'with start-up and shut-down ({steps / wall:.0f} steps/s)')


if __name__ == '__main__':
    main()
