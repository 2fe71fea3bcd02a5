"""``report``: tables and plots from recorded bags, one bag per run.

Usage::

    report BAG_OR_DIR... [--out DIR] [--controller KIND] [--period T] [--payload KG]
           [--amplitude DEG[,DEG]] [--offset DEG[,DEG]] [--scenario NAME]
           [--namespace NS] [--no-plots]

Each argument is a rosbag2 bag (a directory with ``metadata.yaml``) or a directory holding
bags (searched recursively, e.g. ``trial --mode lockstep``'s ``DIR/bags``). Every bag is one
run, read with :func:`aitsm_control.trials.bag_runs.run_from_bag`: the controller's
``controller/state`` gives the series, the recorded parameters the law
(``controller_type``), the period (``reference_period``) and, from the simulator's recorded
parameters, the payload. A bag without ``controller/state`` is read from ``joint_states`` and
``joint_commands`` (or ``controller/commands``), the reference computed from the period,
amplitude and offset. The flags replace what a bag says, for every bag given (a robot's
payload, a bag recorded without parameters).

Prints the paper's tables (RMSE and MAXE per joint, Controller 2 vs the proposed law, the
payload table) with the loop timing of each run, and writes ``results.json``, ``report.md``
and the plots into ``--out`` (default ``./report``). The same code makes the tables of
``trial``, so ``report DIR/bags`` reproduces a trial's numbers.

Exit status: 0 done; 2 a bag cannot be read or lacks what the report needs (the message
names the bag and the missing topic or parameter), or bad arguments.

Examples
--------
::

    report /tmp/trial/bags                                 # every run of a trial
    report trial_01 --payload 0.5                          # a robot's bag (ros2 bag record)
    python -m aitsm_control.trials.report_cli bags/one_aitsm_T40 --out /tmp/r
"""

import argparse
import math
import sys
from pathlib import Path

from aitsm_control.core import CONTROLLER_KINDS
from aitsm_control.recording import bag_io
from aitsm_control.trials.bag_runs import BagRunError, run_from_bag
from aitsm_control.trials.report import paper_tables_markdown, run_timing_lines, write_report

__all__ = ['find_bags', 'main']


def find_bags(paths):
    """The bag directories named by ``paths``, each a bag or a directory of bags.

    Raises
    ------
    BagRunError
        A path that does not exist or holds no bag.
    """
    bags = []
    for path in map(Path, paths):
        if not path.exists():
            raise BagRunError(f'{path}: no such file or directory')
        if (path / 'metadata.yaml').is_file():
            bags.append(path)
            continue
        found = sorted(p.parent for p in path.rglob('metadata.yaml'))
        if not found:
            raise BagRunError(f'{path}: not a rosbag2 bag (no metadata.yaml) and no bag in it')
        bags += found
    return list(dict.fromkeys(bags))


def _degrees(text):
    """One value or two, comma-separated, each finite [deg]."""
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number or a pair of numbers: {text!r}') \
            from None
    if len(values) not in (1, 2) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'{text!r}: one or two finite values (deg)')
    return values * (3 - len(values)) if len(values) == 1 else values


def build_parser():
    """The argument parser of ``report``."""
    parser = argparse.ArgumentParser(
        prog='report',
        description='Tables and plots of trial runs from rosbag2 bags (one bag per run), '
                    'recorded by trial, by the recorder node or by ros2 bag record.')
    parser.add_argument('paths', nargs='+', metavar='BAG_OR_DIR',
                        help='a bag directory, or a directory of bags')
    parser.add_argument('--out', type=Path, default=Path('report'),
                        help='where results.json, report.md and the plots go (default ./report)')
    parser.add_argument('--controller', choices=CONTROLLER_KINDS,
                        help='the law, if the bag has no recorded controller_type')
    parser.add_argument('--period', type=float, metavar='T',
                        help='reference period [s], if the bag has no recorded '
                             'reference_period')
    parser.add_argument('--payload', type=float, metavar='KG',
                        help="tip payload [kg] (a robot's; default: the simulator's recorded "
                             'payload_kg, else 0)')
    parser.add_argument('--scenario', help="scenario name (default: 'two' with a payload, "
                                           "else 'one')")
    parser.add_argument('--amplitude', type=_degrees, metavar='DEG[,DEG]',
                        help='reference amplitude per joint [deg], for a bag of joint_states '
                             'and commands without recorded parameters (default 30)')
    parser.add_argument('--offset', type=_degrees, metavar='DEG[,DEG]',
                        help='reference offset per joint [deg], likewise (default 0)')
    parser.add_argument('--namespace', metavar='NS',
                        help="the controller's namespace, if a bag holds several")
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    return parser


def main(argv=None):
    """Entry point of the ``report`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.period is not None and not args.period > 0:
        parser.error(f'--period {args.period:g}: must be > 0')
    if args.payload is not None and not args.payload >= 0:
        parser.error(f'--payload {args.payload:g}: must be >= 0')
    records = []
    try:
        for bag in find_bags(args.paths):
            records.append(run_from_bag(bag, controller=args.controller, period_s=args.period,
                                        payload_kg=args.payload, scenario=args.scenario,
                                        namespace=args.namespace, amplitude_deg=args.amplitude,
                                        offset_deg=args.offset))
    except (BagRunError, bag_io.BagError) as exc:
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return 2
    names = [r.name for r in records]
    for record in records:  # distinct run names, so no plot overwrites another
        if names.count(record.name) > 1:
            record.meta['name'] = f'{record.name}_{Path(record.meta["bag"]).name}'
    written = write_report(records, args.out, 'bag', {'bags': [str(r.meta['bag'])
                                                               for r in records]},
                           plots=not args.no_plots)
    results = written['results']
    print(paper_tables_markdown(results['runs']))
    timing = run_timing_lines(results['runs'])
    if timing:
        print('\n'.join(timing[1:]))
    for run in results['runs']:
        for note in run.get('notes') or ():
            print(f'note: {run["name"]}: {note}')
    paths = written['paths']
    print(f'{len(records)} run(s); wrote {paths["results"]}, {paths["report"]} and '
          f'{len(paths["plots"])} plot(s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
