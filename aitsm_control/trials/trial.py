"""``trial``: run the paper's comparison (Section IV-B) and write its tables and plots.

Usage::

    trial --mode offline|lockstep|realtime --out DIR [--controller aitsm|itsm]
          [--period T] [--scenario one|two|excitation] [--aitsm-params PATH]
          [--itsm-params PATH] [--sim-params PATH] [--jobs N] [--no-plots]
          [--excitation-duration S] [--excitation-band LOW,HIGH]

``--controller``, ``--period`` and ``--scenario`` may be repeated or given as comma lists;
together they pick part of the eight-run matrix
(:data:`aitsm_control.trials.scenarios.PAPER_MATRIX`),
by default all of it. A ``--period`` outside the matrix (any T > 0) adds runs of scenario
one at that period (of scenario two too, if it is named).

``--sim-params`` may describe the paper's arm or, with ``model_file``, an arm given as an
MJCF or URDF model (:mod:`aitsm_control.trials.sim_arm`): every run then simulates that arm
through the plant interface (offline) or through the simulator node, the reference is the
sinusoid about the arm's ``initial_positions`` on every joint, and scenario two's payload
sits at the model's ``payload`` site. The law's params file must name the model's joints
(``joint_names``).

``--scenario excitation`` (not part of the matrix) records an exciting motion for
``identify``: each law tracks a band-limited multi-sine from the arm's start pose
(:mod:`aitsm_control.identification.excitation`; length and band from
``--excitation-duration`` and ``--excitation-band``), and the run's joint_states go into
``DIR/bags/excitation_<law>``, offline as the simulator would publish them; through the
nodes (lockstep, realtime) the controller holds its start pose and ``goto --file`` sends
the motion on its trajectory interface, as on a robot. ``DIR/excitation_points.yaml`` is
the motion as a points file.

- ``--mode offline`` simulates the arm in this process (and ``--jobs`` worker processes), no
  ROS involved.
- ``--mode lockstep`` runs every run through the real nodes (simulator, controller,
  recorder: three processes per run, in a ROS domain of its own) on simulation time that
  advances command by command: deterministic, as fast as the round trips allow.
- ``--mode realtime`` runs them on wall time at 1 kHz, as on a robot: a run lasts its two
  periods in real time.

Both node modes record one rosbag2 bag per run into ``DIR/bags/<run>`` (logs in
``DIR/logs/<run>``) and compute every number from the bags (:mod:`aitsm_control.trials.bag_runs`),
so ``report DIR/bags`` gives the same tables. See ``docs/trials.md``.

Writes into DIR (created if missing; the outputs of an earlier trial there are
overwritten): ``results.json``, ``report.md`` and PNG figures. DIR is checked before the
first run: it must be writable and have room for the outputs (about 16 MiB, plus some
1 MiB per simulated second of bags in the node modes, 3 MiB with ``--record all``).
Exit status: 0 done, 1 a run failed, 2 bad arguments, parameter files or output
directory.

Examples
--------
::

    trial --mode offline --out /tmp/trial                     # the whole matrix
    trial --out /tmp/t20 --period 20 --controller aitsm       # one run
    trial --mode lockstep --out /tmp/ls --jobs 2              # the matrix through the nodes
    trial --mode realtime --out /tmp/rt --period 20 --scenario one
    python -m aitsm_control.trials.trial --out /tmp/trial --jobs 1   # from a source tree
"""

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from aitsm_control.core import CONTROLLER_KINDS, LAWS, load_params_file, trial_metrics
from aitsm_control.plant import ArmParams
from aitsm_control.trials.offline import check_consistent, default_jobs, run_matrix
from aitsm_control.trials.report import LABELS, write_report
from aitsm_control.trials.scenarios import (
    EXCITATION_SCENARIO,
    MATRIX_PERIODS_S,
    SCENARIOS,
    RunSpec,
    select_runs,
)
from aitsm_control.trials.sim_arm import load_arm_params, runs_for_arm

PACKAGE = 'aitsm_control'
MODES = ('offline', 'lockstep', 'realtime')
DEFAULT_CONFIG_FILES = {**{kind: law.config_file for kind, law in LAWS.items()},
                        'simulator': 'simulator.yaml'}


#: Room the outputs need besides bags [bytes]: results.json, report.md and the figures
#: take about 2 MB for the whole matrix.
OUTPUT_BYTES = 16 * 2**20
#: Bag bytes per simulated second of one run, by --record, with a margin (the lockstep
#: matrix records 310 MB of controller/state for 520 s; joint_states and joint_commands add
#: about half as much again).
BAG_BYTES_PER_S = {'state': 2**20, 'all': 2**20 + 2**19}


def check_output_dir(path, needed_bytes):
    """Make sure ``path`` is a directory ``trial`` can write ``needed_bytes`` into.

    Creates it (and its parents) if missing, writes and removes a probe file, and compares
    the free space with ``needed_bytes``: all before any run starts, so that a bad
    ``--out`` costs nothing.

    Returns
    -------
    str or None
        Why not (naming the path and the problem), or None.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        return f'--out {path}: exists and is not a directory'
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix='.trial-probe-') as probe:
            probe.write(b'trial')
            probe.flush()
            os.fsync(probe.fileno())
        free = shutil.disk_usage(path).free
    except OSError as exc:
        return f'--out {path}: cannot write there: {exc.strerror or exc}'
    if free < needed_bytes:
        return (f'--out {path}: {free / 2**20:.1f} MiB free, the outputs need about '
                f'{needed_bytes / 2**20:.0f} MiB')
    return None


def find_config_file(name):
    """Path of one of the package's parameter files.

    Looks in the source tree first (``config/`` next to the ``aitsm_control`` package
    directory), then in the installed share directory: ``ament_index_python`` if available,
    else ``<prefix>/share/aitsm_control/config`` for every prefix of ``AMENT_PREFIX_PATH``
    and for ``sys.prefix``.

    Parameters
    ----------
    name : str
        File name, e.g. ``'aitsm.yaml'``.

    Returns
    -------
    Path

    Raises
    ------
    FileNotFoundError
        Naming every place looked at.
    """
    tried = []
    for path in _config_candidates(name):
        if path.is_file():
            return path
        tried.append(str(path))
    raise FileNotFoundError(f'parameter file {name} not found; looked at: '
                            + ', '.join(dict.fromkeys(tried)))


def _config_candidates(name):
    """Where :func:`find_config_file` looks, in order (lazily: the first hit wins)."""
    yield Path(__file__).resolve().parents[2] / 'config' / name
    try:
        from ament_index_python.packages import get_package_share_directory
        yield Path(get_package_share_directory(PACKAGE)) / 'config' / name
    except (ImportError, LookupError, OSError):
        # Not installed with ament, or AMENT_PREFIX_PATH unset: PackageNotFoundError is a
        # KeyError (a LookupError), the unset variable an OSError.
        pass
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes + [sys.prefix]:
        yield Path(prefix) / 'share' / PACKAGE / 'config' / name


def load_controller_params(path, kind):
    """``ros__parameters`` of a controller params file, checked against ``kind``.

    The node is the file's only top-level key, or ``controller`` if it holds several.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing or malformed file, or one written for the other law (``controller_type``).
    """
    try:
        params = load_params_file(path)
    except ValueError as exc:
        if 'name the one to read' not in str(exc):
            raise
        params = load_params_file(path, 'controller')
    declared = params.get('controller_type', kind)
    if declared != kind:
        raise ValueError(f'{path}: controller_type is {declared!r}, but it was given as the '
                         f'{kind} parameter file')
    return params


def _split_list(values, cast=str):
    out = []
    for value in values or ():
        out += [cast(v.strip()) for v in value.split(',') if v.strip()]
    return out


def _period(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    return value


def build_parser():
    """The argument parser of ``trial``."""
    parser = argparse.ArgumentParser(
        prog='trial',
        description="Run the paper's comparison of the proposed TDE-AITSM law and Controller 2 "
                    'on the run matrix (scenario one: T = 40, 30, 20 s; scenario two: 0.5 kg '
                    'payload, T = 40 s) and write results.json, report.md and plots.')
    parser.add_argument('--mode', choices=MODES, default='offline',
                        help='offline: simulate without ROS (default); lockstep: through the '
                             'ROS nodes on deterministic simulation time; realtime: through '
                             'the nodes on wall time (a run lasts two periods)')
    parser.add_argument('--out', required=True, type=Path,
                        help='output directory (created if missing; earlier outputs '
                             'overwritten)')
    parser.add_argument('--controller', action='append', metavar='KIND',
                        help=f'law(s) to run: {", ".join(CONTROLLER_KINDS)}; repeatable or '
                             "comma list (default the paper's two, aitsm and itsm)")
    parser.add_argument('--period', action='append', metavar='T',
                        help='reference period(s) [s], any > 0; repeatable or comma list '
                             "(default the matrix's: "
                             f'{", ".join(f"{p:g}" for p in MATRIX_PERIODS_S)})')
    parser.add_argument('--scenario', action='append', metavar='NAME',
                        help=f'scenario(s): {", ".join(SCENARIOS)}; repeatable or comma list '
                             f'(default both); {EXCITATION_SCENARIO}: a multi-sine for '
                             'identify, recorded as a bag')
    parser.add_argument('--excitation-duration', type=float, default=60.0, metavar='S',
                        help='length of the excitation [s] (default 60)')
    parser.add_argument('--excitation-band', default='0.1,2', metavar='LOW,HIGH',
                        help='band of the excitation [Hz] (default 0.1,2)')
    for kind in CONTROLLER_KINDS:
        parser.add_argument(f'--{kind}-params', type=Path, metavar='PATH',
                            help=f"{LABELS[kind]} params file (default: the package's "
                                 f'config/{DEFAULT_CONFIG_FILES[kind]})')
    parser.add_argument('--sim-params', type=Path, metavar='PATH',
                        help="simulated arm params file (default: the package's "
                             'config/simulator.yaml)')
    parser.add_argument('--jobs', type=int, default=None, metavar='N',
                        help='runs at the same time (default: offline the CPU count, '
                             f'{default_jobs()} here; realtime 1, since runs in parallel '
                             "disturb each other's timing)")
    parser.add_argument('--record', choices=('all', 'state'), default='all',
                        help='lockstep, realtime: what each bag holds besides parameters and '
                             'diagnostics: all (default) = joint_states, joint_commands and '
                             "controller/state, as a robot's bag would; state = "
                             'controller/state only (smaller bags, a little less of the '
                             "recorder's work per tick)")
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    # Short runs for tests: replaces the period of every selected run (not a paper run).
    parser.add_argument('--run-period', type=float, default=None, help=argparse.SUPPRESS)
    return parser


def _summary_line(record):
    m = record.meta
    entry_rmse = _quick_rmse(record)
    wall = m.get('run_wall_s', m.get('wall_time_s'))
    rmse = ' / '.join(f'{x:8.3f}' for x in entry_rmse)
    line = (f'{record.name:18s} {LABELS[m["controller"]]:12s} RMSE {rmse} deg  '
            f'({m["duration_s"]:g} s simulated in {wall:.1f} s')
    timing, counters = m.get('timing'), m.get('lockstep')
    if counters:
        line += (f'; {counters.get("steps_per_s", 0):.0f} steps/s, '
                 f'{counters.get("missed_commands")} missed commands')
    elif timing and m.get('mode') == 'realtime':
        line += (f'; {timing["achieved_rate_hz"]:.1f} Hz, period p99 '
                 f'{timing.get("period_p99_ms", float("nan")):.2f} ms, '
                 f'{timing["late_ticks"]} late ticks')
    return line + ')'


def _quick_rmse(record):
    s = record.series
    start, stop = record.meta['window_s']
    return trial_metrics(s['t'], s['q'], s['qd'], s['tau'], start, stop)['rmse_deg']


def _progress(total_s):
    """Callbacks (on_done, on_progress, close): a tqdm bar over simulated seconds on a
    terminal, plain summary lines otherwise."""
    if sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=total_s, unit='s', desc='simulated', file=sys.stderr,
                   bar_format='{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]')

        def on_done(record):
            bar.write(_summary_line(record), file=sys.stderr)
        return on_done, bar.update, bar.close

    def on_done(record):
        print(_summary_line(record), flush=True)
    return on_done, None, lambda: None


def _config(paths, controller_params, arm_params, specs):
    config = {kind: dict(params) for kind, params in controller_params.items()}
    config['simulator'] = arm_params.to_mapping()
    config['paths'] = {key: str(path) for key, path in paths.items()}
    amplitudes = sorted({tuple(s.amplitude_deg) for s in specs})
    config['reference'] = {'amplitude_deg': [list(a) for a in amplitudes],
                           'offset_deg': [list(o) for o in sorted({s.offset_deg for s in specs})],
                           'n_periods': sorted({s.n_periods for s in specs})}
    return config


def _select(args, parser):
    try:
        controllers = _split_list(args.controller) or None
        scenarios = _split_list(args.scenario) or None
        try:
            periods = _split_list(args.period, _period) or None
        except argparse.ArgumentTypeError as exc:
            raise ValueError(f'--period: {exc}') from None
        # The excitation is added once the arm's start pose is known (main).
        args.excitation = scenarios is not None and EXCITATION_SCENARIO in scenarios
        args.excitation_kinds = ()
        if args.excitation:
            scenarios = [s for s in scenarios if s != EXCITATION_SCENARIO]
            args.excitation_kinds = tuple(controllers or ('aitsm', 'itsm'))
        specs = (select_runs(controllers, periods, scenarios)
                 if scenarios or not args.excitation else ())
        if args.run_period is not None:
            specs = tuple(dataclasses.replace(s, period_s=args.run_period) for s in specs)
    except ValueError as exc:
        parser.error(str(exc))
    return specs


def _for_model_arm(specs, args, arm_params, path):
    """The runs for a model-file arm: the sinusoid about its start pose."""
    if args.excitation:
        raise ValueError(f'--scenario {EXCITATION_SCENARIO}: identify works on the paper arm '
                         f'only, not on {arm_params.model_file}')
    try:
        return runs_for_arm(specs, arm_params)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from None


def _node_timing(records, wall):
    """Matrix-wide timing of a node mode, from the runs' bags."""
    out = {}
    steps = [r.meta.get('timing', {}).get('ticks') for r in records if r.meta.get('timing')]
    if steps:
        out['ticks'] = int(sum(steps))
        out['ticks_per_s'] = sum(steps) / wall if wall > 0 else None
    counters = [r.meta.get('lockstep') for r in records]
    if any(c is not None for c in counters):
        out['missed_commands'] = int(sum((c or {}).get('missed_commands', 0)
                                         for c in counters))
        out['stale_commands'] = int(sum((c or {}).get('stale_commands', 0) for c in counters))
    return out


def main(argv=None):
    """Entry point of the ``trial`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    specs = _select(args, parser)
    if args.jobs is None:
        jobs = 1 if args.mode == 'realtime' else default_jobs()
    else:
        jobs = args.jobs
    if jobs < 1:
        parser.error(f'--jobs {jobs}: must be >= 1')

    kinds = sorted({s.controller for s in specs} | set(args.excitation_kinds),
                   key=CONTROLLER_KINDS.index)
    paths = {}
    try:
        for kind in kinds:
            given = getattr(args, f'{kind}_params')
            paths[kind] = given or find_config_file(DEFAULT_CONFIG_FILES[kind])
        paths['simulator'] = args.sim_params or find_config_file('simulator.yaml')
        controller_params = {kind: load_controller_params(paths[kind], kind) for kind in kinds}
        arm_params = load_arm_params(paths['simulator'])
        if not isinstance(arm_params, ArmParams):
            specs = _for_model_arm(specs, args, arm_params, paths['simulator'])
        if args.excitation:
            from aitsm_control.identification.trial_runs import add_excitation_runs

            specs = add_excitation_runs(specs, args, arm_params)
        if args.mode != 'offline':
            for kind in kinds:
                check_consistent(RunSpec(kind, 'one', 1.0), controller_params[kind],
                                  arm_params)
    except (FileNotFoundError, ValueError) as exc:
        parser.error(str(exc))

    total_s = sum(s.duration_s for s in specs)
    # The output directory last: every other argument is checked before it is created.
    needed = OUTPUT_BYTES
    if args.excitation:  # its joint_states bag: 160 kB per simulated second
        needed += 2**18 * sum(s.duration_s for s in specs if s.scenario == EXCITATION_SCENARIO)
    if args.mode != 'offline':
        needed += BAG_BYTES_PER_S[args.record] * total_s
    problem = check_output_dir(args.out, needed)
    if problem:
        parser.error(problem)
    jobs = min(jobs, len(specs))
    print(f'{len(specs)} run(s), {total_s:g} s simulated, {jobs} job(s), mode {args.mode}; '
          f'output in {args.out}', flush=True)
    on_done, on_progress, close = _progress(total_s)
    wall_start = time.perf_counter()
    try:
        if args.mode == 'offline':
            records = run_matrix(specs, controller_params, arm_params, jobs=jobs,
                                 on_done=on_done, on_progress=on_progress)
        else:
            from aitsm_control.trials.trial_nodes import (
                STATE_RECORD_TOPICS,
                TRIAL_RECORD_TOPICS,
                run_matrix_nodes,
            )

            matrix = [s for s in specs if s.scenario != EXCITATION_SCENARIO]
            records = run_matrix_nodes(
                matrix, args.mode, paths['simulator'], {k: paths[k] for k in kinds}, args.out,
                arm_params.control_dt, jobs=jobs, on_done=on_done, on_progress=on_progress,
                topics=STATE_RECORD_TOPICS if args.record == 'state' else TRIAL_RECORD_TOPICS
            ) if matrix else []
        if args.excitation:
            from aitsm_control.identification import trial_runs

            if args.mode == 'offline':
                trial_runs.write_excitation_bags(records, arm_params, args.out)
            else:  # through the controller's trajectory interface, with goto
                records += trial_runs.run_excitation_nodes(
                    specs, args.mode, paths['simulator'], {k: paths[k] for k in kinds},
                    args.out, arm_params.control_dt, on_done=on_done)
    except (ValueError, RuntimeError) as exc:  # NodeRunError and BagRunError among them
        close()
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return 1
    close()
    wall = time.perf_counter() - wall_start
    timing = {'wall_s': wall, 'simulated_s': total_s, 'x_real_time': total_s / wall,
              'jobs': jobs}
    if args.mode != 'offline':
        timing.update(_node_timing(records, wall))
    try:
        written = write_report(records, args.out, args.mode,
                               _config(paths, controller_params, arm_params, specs), timing,
                               plots=not args.no_plots)
    except OSError as exc:  # the disk filled up or went away during the runs
        print(f'{parser.prog}: error: writing the outputs into {args.out} failed: '
              f'{exc.strerror or exc} ({exc.filename or args.out})', file=sys.stderr)
        return 1
    out_paths = written['paths']
    print(f'wrote {out_paths["results"]}, {out_paths["report"]} and '
          f'{len(out_paths["plots"])} plot(s)')
    extra = ''
    if 'ticks_per_s' in timing:
        extra = f', {timing["ticks_per_s"]:.0f} ticks/s'
    if 'missed_commands' in timing:
        extra += f', {timing["missed_commands"]} missed commands'
    print(f'matrix: {len(specs)} run(s), {total_s:g} s simulated in {wall:.1f} s wall '
          f'({total_s / wall:.1f}x real time, {timing["jobs"]} job(s){extra})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
