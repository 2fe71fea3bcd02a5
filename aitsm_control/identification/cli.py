"""``identify``: fit the simulated arm to a recorded bag of joint_states.

Usage::

    identify BAG... --out DIR [--init FILE] [--fix NAME,...] [--topic TOPIC]
             [--validate BAG] [--allow-gaps] [--no-elastic] [--max-rel-se X]
             [--state-cutoff HZ] [--fit-cutoff HZ] [--validation-fraction F] [--no-plots]

Each BAG is a rosbag2 bag (MCAP or SQLite3; a directory of bags is searched) with
``sensor_msgs/JointState`` on ``joint_states`` in any namespace (position, velocity and
effort for the arm's joints), or the controller's ``controller/state`` (what
``trial --mode lockstep`` records). ``--init`` is the starting arm file (default the
package's ``config/simulator.yaml``): its link lengths, gravity, payload, encoder, limits
and rates are kept, everything else is fitted from its values, except what ``--fix``
names (field names of the file, or one joint: ``link_masses[1]``).

Writes into DIR: ``simulator_identified.yaml`` (loads in ``simulator --params-file``,
``trial --sim-params``, ``tune --sim-params``), ``report.md`` and the validation figures.
The validation is the last 20 % of the data, or ``--validate BAG``.

Exit status: 0 done; 2 bad arguments or input that cannot be identified from (the message
names the bag or option and the rule; nothing is written); 1 the outputs could not be
written. See ``docs/identification.md``.

Examples
--------
::

    identify runs/excitation/bags/excitation_aitsm --out runs/identified
    identify arm_01 --init my_arm.yaml --fix link_masses --out arm_01_identified
    python -m aitsm_control.identification.cli bag --out /tmp/id
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path

from aitsm_control.plant import load_simulator_params

from .data import IdentificationInputError, read_bag
from .fit import FitOptions, identify, parse_fix
from .report import write_outputs
from .validate import predict

__all__ = ['build_parser', 'main', 'run']


def build_parser():
    """The argument parser of ``identify``."""
    parser = argparse.ArgumentParser(
        prog='identify',
        description='Fit the simulated arm (config/simulator.yaml form) to recorded '
                    'joint_states: base parameters by least squares, elastic terms by '
                    'output error; writes simulator_identified.yaml, report.md and figures.')
    parser.add_argument('bags', nargs='+', metavar='BAG',
                        help='rosbag2 bag directories (MCAP or SQLite3), or directories of '
                             'bags')
    parser.add_argument('--out', required=True, type=Path, help='output directory')
    parser.add_argument('--init', type=Path, metavar='FILE',
                        help="starting simulator params file (default: the package's "
                             'config/simulator.yaml)')
    parser.add_argument('--fix', action='append', metavar='NAME,...',
                        help='values to keep from --init as well (e.g. link_masses, '
                             'cable_stiffness[1]); repeatable or a comma list')
    parser.add_argument('--topic', help='the JointState topic (default: the one named '
                                        'joint_states, else controller/state)')
    parser.add_argument('--validate', type=Path, metavar='BAG',
                        help='validate on this bag instead of the end of the data')
    parser.add_argument('--allow-gaps', action='store_true',
                        help='fit the stretches between gaps in the stamps separately '
                             'instead of refusing the bag')
    parser.add_argument('--no-elastic', action='store_true',
                        help='skip the output-error step (elastic terms keep their starting '
                             'values)')
    defaults = FitOptions()
    parser.add_argument('--max-rel-se', type=float, default=defaults.max_rel_se, metavar='X',
                        help='largest relative standard error of an identified value '
                             f'(default {defaults.max_rel_se:g})')
    parser.add_argument('--state-cutoff', type=float, default=defaults.state_cutoff_hz,
                        metavar='HZ', help='low-pass of the position before differentiation '
                                           f'(default {defaults.state_cutoff_hz:g} Hz)')
    parser.add_argument('--fit-cutoff', type=float, default=defaults.fit_cutoff_hz,
                        metavar='HZ', help='low-pass of regressor and torque (default '
                                           f'{defaults.fit_cutoff_hz:g} Hz)')
    parser.add_argument('--validation-fraction', type=float,
                        default=defaults.validation_fraction, metavar='F',
                        help='share of the data held out at its end (default '
                             f'{defaults.validation_fraction:g})')
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    return parser


def _bag_paths(paths):
    out = []
    for path in map(Path, paths):
        if not path.exists():
            raise IdentificationInputError(f'{path}: no such file or directory')
        if (path / 'metadata.yaml').is_file():
            out.append(path)
            continue
        found = sorted(p.parent for p in path.rglob('metadata.yaml')) if path.is_dir() else []
        if not found:
            raise IdentificationInputError(
                f'{path}: not a rosbag2 bag (no metadata.yaml; a recording killed before it '
                'closed the bag leaves none) and no bag in it')
        out.extend(found)
    return out


def _load(args):
    from aitsm_control.trials.trial import find_config_file

    init_path = args.init or find_config_file('simulator.yaml')
    try:
        init = load_simulator_params(init_path)
    except (FileNotFoundError, ValueError) as exc:
        raise IdentificationInputError(f'--init: {exc}') from None
    fixed = parse_fix(args.fix)
    if not 0.0 < args.max_rel_se < 10.0:
        raise IdentificationInputError(f'--max-rel-se {args.max_rel_se:g}: must be in (0, 10)')
    if not 0.0 <= args.validation_fraction < 0.9:
        raise IdentificationInputError(f'--validation-fraction {args.validation_fraction:g}: '
                                       'must be in [0, 0.9)')
    bags = _bag_paths(args.bags)
    data = None
    for bag in bags:
        part = read_bag(bag, init.joint_names, args.topic, args.allow_gaps)
        data = part if data is None else data.merged(part)
    validation = None
    if args.validate is not None:
        validation = None
        for bag in _bag_paths([args.validate]):
            part = read_bag(bag, init.joint_names, args.topic, args.allow_gaps)
            validation = part if validation is None else validation.merged(part)
    return init_path, init, fixed, data, validation


def run(args, argv=None):
    """Identify from parsed arguments and write the outputs.

    Parameters
    ----------
    args : argparse.Namespace
        From :func:`build_parser`.
    argv : list of str, optional
        The command line, for the report.

    Returns
    -------
    dict
        ``result`` (IdentificationResult), ``predictions`` (dict of Prediction),
        ``written`` (paths), ``data`` (JointData).

    Raises
    ------
    IdentificationInputError
        Bad input; nothing is written.
    """
    wall = time.perf_counter()
    init_path, init, fixed, data, validation = _load(args)
    print(f'{data.n_samples} samples ({data.duration_s:.1f} s at {1.0 / data.dt:.0f} Hz) '
          f'from {len(data.sources)} bag(s)', flush=True)
    options = FitOptions(state_cutoff_hz=args.state_cutoff, fit_cutoff_hz=args.fit_cutoff,
                         max_rel_se=args.max_rel_se, elastic=not args.no_elastic,
                         validation_fraction=(0.0 if validation is not None
                                              else args.validation_fraction))
    result = identify(data, init, fixed, options, validation,
                      progress=lambda text: print(text, flush=True))
    predictions = {}
    if result.validation_prepared is not None:
        predictions = {'start': predict(init, result.validation_prepared),
                       'identified': predict(result.params, result.validation_prepared)}
    if validation is not None:
        where = ', '.join(validation.sources)
    elif result.validation_prepared is not None:
        where = f'the last {100 * options.validation_fraction:g} % of the data'
    else:
        where = 'none'
    sources = {'fit': list(data.sources), 'validation': where,
               'notes': data.notes + (validation.notes if validation is not None else []),
               'init': str(init_path)}
    result.timing['total_s'] = time.perf_counter() - wall
    command = None
    if argv is not None:
        command = 'identify ' + ' '.join(shlex.quote(a) for a in argv)
    written = write_outputs(result, args.out, sources, predictions, command,
                            plots=not args.no_plots)
    for w in result.warnings:
        print(f'warning: {w}')
    if predictions:
        s, i = predictions['start'], predictions['identified']
        for j, joint in enumerate(init.joint_names):
            print(f'validation {joint}: torque RMS error {s.torque_rms_error[j]:.4g} -> '
                  f'{i.torque_rms_error[j]:.4g} N m, position RMS error '
                  f'{math.degrees(s.position_rms_error[j]):.4g} -> '
                  f'{math.degrees(i.position_rms_error[j]):.4g} deg '
                  '(starting file -> identified)')
    print(f'wrote {written["params"]}, {written["report"]} and {len(written["figures"])} '
          f'figure(s) in {time.perf_counter() - wall:.1f} s')
    return {'result': result, 'predictions': predictions, 'written': written, 'data': data}


def main(argv=None):
    """Entry point of the ``identify`` console script; returns the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        parser.error(f'--out {args.out}: exists and is not a directory')
    try:
        run(args, argv)
    except IdentificationInputError as exc:
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:  # writing the outputs failed (a full disk, no permission)
        print(f'{parser.prog}: error: writing into {args.out} failed: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
