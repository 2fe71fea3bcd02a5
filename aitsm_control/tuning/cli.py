"""``tune``: search a law's gains on the simulated arm for accuracy and smoothness.

Usage::

    tune --law KIND[,KIND...] --trials N --out DIR [--sim-params PATH]
         [--aitsm-params PATH] [--itsm-params PATH] [--pid-params PATH] [--tdc-params PATH]
         [--scenario one,two] [--period T,...]
         [--space NAME=LO:HI ...] [--fix NAME=VALUE ...] [--robust P [--robust-arms K]]
         [--workers N] [--storage URL] [--study NAME] [--sampler tpe|nsga2|random]
         [--seed S] [--pick RULE] [--no-plots]

One optuna study per law, two objectives (tracking: mean RMSE [deg]; smoothness: mean
chattering index [N m]) over the scenario set (default the paper's matrix: T = 40, 30,
20 s, and 0.5 kg at T = 40 s), on the simulated arm (ROS-free, the compiled closed loop).
``--trials`` is the budget of each study: the number of complete trials it ends with, so
the same command resumes an interrupted study, and ``--law aitsm,itsm`` gives both laws
the same budget. See ``docs/tuning.md``.

Writes into DIR: ``<law>_tuned.yaml`` (a params file for ``controller --params-file`` and
``trial --<law>-params``), ``report.md``, ``tune.json``, ``fronts.png``, ``history.png``,
``errors.png``, and the study's journal ``tune.journal`` (unless ``--storage``).

Exit status: 0 done, 1 a worker failed, 2 bad arguments (nothing run), 130 interrupted
(the outputs are written from the trials done).

Examples
--------
::

    tune --law aitsm --trials 200 --out tuned
    tune --law aitsm,itsm --trials 200 --out tuned --workers 2
    tune --law aitsm --trials 50 --out t --fix m_bar=0.012 --space k3=0.1:5 --robust 0.2
    tune --law aitsm --trials 400 --out t --storage postgresql://db/tune --study arm1

Why one module of some 600 lines: the command line's checks of every option come before
any trial runs (a bad input loses nothing), and they read best next to the options.
"""

import argparse
import fcntl
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import yaml

from ..core import CONTROLLER_KINDS, SPECS, make_gains
from ..trials.offline import default_jobs
from ..trials.report import LABELS
from ..trials.scenarios import MATRIX_PERIODS_S, SCENARIOS
from ..trials.sim_arm import arm_joint_names, load_arm_params
from ..trials.trial import DEFAULT_CONFIG_FILES, find_config_file, load_controller_params
from . import outputs
from .evaluation import PENALTY, evaluate, nudged_spread, robust_arms, scenario_set
from .space import SearchSpace, SpaceError
from .study import (
    SAMPLERS,
    StudyConfig,
    StudyError,
    best_so_far,
    counts,
    create_or_resume,
    fail_stale_local_trials,
    first_complete,
    interrupt_state,
    open_storage,
    run_worker,
)

#: The reference point of the default pick rule and of the reports: this law with the
#: paper's gains (the paper's Controller 2, against which the paper measures its law).
REFERENCE_LAW = 'itsm'
#: Laws whose base gains every report shows (the paper's two), besides the laws tuned.
PAPER_LAWS = ('aitsm', 'itsm')
#: Perturbed arms of ``--robust`` by default (besides the arm itself).
DEFAULT_ROBUST_ARMS = 4
#: Lock file held by a run that uses the default (local) storage.
RUN_LOCK_NAME = 'tune.run.lock'
EXIT_USAGE, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130


class UsageError(Exception):
    """Bad input: reported with exit status 2 before anything runs."""


def build_parser():
    """The argument parser of ``tune``."""
    p = argparse.ArgumentParser(
        prog='tune',
        description="Search the gains of the proposed TDE-AITSM law, Controller 2, JTC's "
                    'effort PID or plain TDC on the '
                    'simulated arm, two objectives: tracking (mean RMSE) and smoothness '
                    '(mean chattering index). One optuna study per law, the same budget each.')
    p.add_argument('--law', default='aitsm', metavar='KIND[,KIND]',
                   help=f'law(s) to tune: {", ".join(CONTROLLER_KINDS)}, comma list (default '
                        'aitsm)')
    p.add_argument('--trials', type=int, required=True, metavar='N',
                   help='budget: complete trials per study (a resumed study runs up to N)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR',
                   help='output directory (created if missing)')
    p.add_argument('--sim-params', type=Path, metavar='PATH',
                   help="simulated arm (default: the package's config/simulator.yaml)")
    for kind in CONTROLLER_KINDS:
        p.add_argument(f'--{kind}-params', type=Path, metavar='PATH',
                       help=f'{LABELS[kind]} base params file: the centre of the search, the '
                            'values of the gains not searched, and the reference point '
                            f"(default: the package's config/{DEFAULT_CONFIG_FILES[kind]}, the "
                            "paper's gains)")
    p.add_argument('--scenario', action='append', metavar='NAME',
                   help=f'scenario(s) of the matrix: {", ".join(SCENARIOS)} (default both)')
    p.add_argument('--period', action='append', metavar='T',
                   help='period(s) [s]: ' + ', '.join(f'{x:g}' for x in MATRIX_PERIODS_S)
                        + ' (default all)')
    p.add_argument('--space', action='append', default=[], metavar='NAME=LO:HI',
                   help='search NAME in [LO, HI] (every joint), or LO:HI,LO:HI per joint; '
                        'LAW.NAME for one law only; repeatable')
    p.add_argument('--fix', action='append', default=[], metavar='NAME=VALUE',
                   help='pin NAME at VALUE (a number, or [v1, v2] per joint); LAW.NAME for '
                        'one law only; repeatable')
    p.add_argument('--robust', type=float, default=0.0, metavar='P',
                   help='also score on arms with masses, friction, cable stiffness and motor '
                        'inertia scaled by seeded factors in [1-P, 1+P]; the worst case counts')
    p.add_argument('--robust-arms', type=int, default=DEFAULT_ROBUST_ARMS, metavar='K',
                   help=f'perturbed arms with --robust (default {DEFAULT_ROBUST_ARMS})')
    p.add_argument('--robust-seed', type=int, default=0, metavar='S',
                   help='seed of the perturbed arms (default 0)')
    p.add_argument('--replicas', type=int, default=1, metavar='K',
                   help='score each run on K replicas of the gain set (every gain times one '
                        'common 1 +- 1e-10) and take the mean: a chattering index that does '
                        'not hang on the last bits of the gains (default 1)')
    p.add_argument('--workers', type=int, default=None, metavar='N',
                   help=f'processes sharing each study (default: the CPU count, '
                        f'{default_jobs()} here)')
    p.add_argument('--storage', metavar='URL',
                   help='optuna RDB storage shared by many machines (sqlite:///f.db, '
                        'postgresql://...); default: a journal file in --out')
    p.add_argument('--study', default='tune', metavar='NAME',
                   help="study name; each law's study is NAME-<law> (default tune)")
    p.add_argument('--sampler', choices=SAMPLERS, default='tpe',
                   help='optuna sampler: tpe (multi-objective TPE, default), nsga2, random')
    p.add_argument('--seed', type=int, default=0, help='sampler seed (default 0)')
    p.add_argument('--pick', default='reference', metavar='RULE',
                   help='point of the front to write: reference (default: the most accurate '
                        "with a chattering index no higher than the paper-gain Controller 2's), "
                        'cells (the trial beating it in the most joint-cells), tracking, '
                        'smoothness, chattering=X, trial=N')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    # Short runs for tests: every period times this factor (not the paper's runs).
    p.add_argument('--run-scale', type=float, default=None, help=argparse.SUPPRESS)
    return p


# ----------------------------------------------------------------------------- input


def _split(values, cast=str, what=''):
    out = []
    for value in values or ():
        for item in value.split(','):
            if item.strip():
                try:
                    out.append(cast(item.strip()))
                except ValueError:
                    raise UsageError(f'{what} {item.strip()!r}: not a number') from None
    return out


def _assignments(entries, option):
    """``NAME=TEXT`` entries into ``{(law or None, name): text}``."""
    out = {}
    for entry in entries:
        name, sep, text = entry.partition('=')
        name = name.strip()
        if not sep or not name or not text.strip():
            raise UsageError(f'{option} {entry!r}: expected NAME=VALUE')
        law, dot, gain = name.partition('.')
        key = (law, gain) if dot else (None, name)
        if dot and law not in CONTROLLER_KINDS:
            raise UsageError(f'{option} {entry}: unknown law {law!r} (one of '
                             f'{", ".join(CONTROLLER_KINDS)})')
        out[key] = text.strip()
    return out


def _per_law(assignments, kind, laws, option, parse):
    """The entries of one law; a name no chosen law has is an error."""
    mine = {}
    for (law, name), text in assignments.items():
        if law is not None and law != kind:
            continue
        known = [k for k in laws if any(s.name == name for s in SPECS[k])]
        if not known:
            gains = sorted({s.name for k in laws for s in SPECS[k] if s.name != 'joint_names'})
            raise UsageError(f'{option} {name}: not a gain of {" or ".join(laws)} '
                             f'(gains: {", ".join(gains)})')
        if kind in known or law == kind:
            mine[name] = parse(name, text)
    return mine


def _fix_value(name, text):
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        raise UsageError(f'--fix {name}={text}: not a number or a list of numbers') from None


def _check_out(out):
    """Create ``out`` and prove it writable, or raise UsageError."""
    if out.exists() and not out.is_dir():
        raise UsageError(f'--out {out}: exists and is not a directory')
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix='.tune-write-test-'):
            pass
    except OSError as exc:
        raise UsageError(f'--out {out}: not writable ({exc.strerror or exc})') from None


def _prepare(args):
    """Everything checked and loaded before anything runs; returns a plain namespace."""
    laws = _split([args.law])
    bad = [k for k in laws if k not in CONTROLLER_KINDS]
    if not laws or bad:
        raise UsageError(f'--law {args.law}: expected one of {", ".join(CONTROLLER_KINDS)}, '
                         'or several as a comma list')
    laws = list(dict.fromkeys(laws))
    if args.trials < 1:
        raise UsageError(f'--trials {args.trials}: must be at least 1')
    workers = default_jobs() if args.workers is None else args.workers
    if workers < 1:
        raise UsageError(f'--workers {workers}: must be at least 1')
    if not (math.isfinite(args.robust) and 0.0 <= args.robust < 1.0):
        raise UsageError(f'--robust {args.robust:g}: must be in [0, 1)')
    if args.replicas < 1:
        raise UsageError(f'--replicas {args.replicas}: must be at least 1')
    if args.robust_arms < 1:
        raise UsageError(f'--robust-arms {args.robust_arms}: must be at least 1')
    if args.run_scale is not None and not (math.isfinite(args.run_scale)
                                           and args.run_scale > 0):
        raise UsageError(f'--run-scale {args.run_scale}: must be > 0')
    if not args.study.strip():
        raise UsageError('--study: must not be empty')
    try:
        pick = outputs.parse_pick(args.pick)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    periods = _split(args.period, float, '--period') or None
    scenarios = _split(args.scenario) or None
    paths = {}
    try:
        paths['simulator'] = args.sim_params or find_config_file('simulator.yaml')
        arm = load_arm_params(paths['simulator'])
        joints = arm_joint_names(arm)
        specs = {kind: scenario_set(kind, periods, scenarios, args.run_scale, arm)
                 for kind in CONTROLLER_KINDS}
        base = {}
        for kind in CONTROLLER_KINDS:
            paths[kind] = getattr(args, f'{kind}_params') or \
                find_config_file(DEFAULT_CONFIG_FILES[kind])
            base[kind] = load_controller_params(paths[kind], kind)
            base[kind].setdefault('controller_type', kind)
            gains = make_gains(kind, base[kind], arm.control_dt)
            if kind in laws and len(gains.joint_names) != len(joints):
                raise ValueError(f'--{kind}-params {paths[kind]}: joint_names '
                                 f'{list(gains.joint_names)}, but the arm of '
                                 f'{paths["simulator"]} has {len(joints)} joints '
                                 f'{list(joints)}')
    except (FileNotFoundError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    space_args = _assignments(args.space, '--space')
    fix_args = _assignments(args.fix, '--fix')
    spaces = {}
    for kind in CONTROLLER_KINDS:
        space = _per_law(space_args, kind, laws, '--space', lambda n, t: t)
        fix = _per_law(fix_args, kind, laws, '--fix', _fix_value)
        if kind not in laws:
            space, fix = {}, {}
        try:
            spaces[kind] = (SearchSpace(kind, base[kind], space, fix), space, fix)
        except SpaceError as exc:
            raise UsageError(str(exc)) from None
    try:
        arms = robust_arms(arm, args.robust, args.robust_arms if args.robust > 0 else 0,
                           args.robust_seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    _check_out(args.out)
    return argparse.Namespace(laws=laws, workers=workers, pick=pick, specs=specs, arm=arm,
                              arms=arms, base=base, spaces=spaces, paths=paths,
                              n_joints=len(joints))


def _scenario_text(specs):
    return ', '.join(f'{s.scenario} T = {s.period_s:g} s'
                     + (f' {s.payload_kg:g} kg' if s.payload_kg else '') for s in specs)


def _arms_text(arms, spread, replicas=1):
    model_file = getattr(arms[0][0], 'model_file', None)
    if model_file:
        text = f'the simulated arm of {model_file}'
    elif len(arms) == 1:
        text = 'the simulated arm'
    else:
        text = (f'the simulated arm and {len(arms) - 1} arms with masses, friction, cable '
                f'stiffness and motor inertia scaled within +-{100 * spread:g}% (seeded); '
                'worst case')
    if replicas > 1:
        text += (f'; each run the mean of {replicas} replicas of the gains (every gain times '
                 'one common 1 +- 1e-10)')
    return text


def _signature(setup, kind, replicas):
    signature = {
        'space': setup.spaces[kind][0].signature(),
        'scenarios': [s.metadata() for s in setup.specs[kind]],
        'arms': [a.to_mapping() for a, _ in setup.arms],
    }
    if replicas > 1:  # a study made before --replicas has none: it had 1
        signature['replicas'] = replicas
    return signature


# ----------------------------------------------------------------------------- running


class _Progress:
    """A bar of trials done with the best values so far (plain lines off a terminal)."""

    def __init__(self, kind, budget, done):
        self.kind, self.budget = kind, budget
        self.tty = sys.stderr.isatty()
        self.step = max(1, budget // 10)
        self.last = done
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=budget, initial=min(done, budget), unit='trial',
                            desc=f'{kind}', file=sys.stderr, dynamic_ncols=True)

    def update(self, done, best_tracking, best_smoothness):
        text = (f'best RMSE {best_tracking:.4f} deg, best chattering {best_smoothness:.4f} N·m'
                if best_tracking is not None else 'no unpenalised trial yet')
        done = min(done, self.budget)
        if self.bar is not None:
            self.bar.n = done
            self.bar.set_postfix_str(text)
            self.bar.refresh()
        elif done >= self.last + self.step or (done == self.budget and done > self.last):
            print(f'{self.kind}: {done}/{self.budget} trials; {text}', flush=True)
            self.last = done

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _run_study(config, workers, storage, progress):
    """Run one study's workers; returns (interrupted, error message or None)."""
    state = interrupt_state()
    if workers == 1:
        def on_trial(_):
            progress.update(*best_so_far(study))

        import optuna

        study = optuna.load_study(study_name=config.study_name, storage=storage)
        progress.update(*best_so_far(study))
        try:
            run_worker(config, 0, on_trial, storage)
        except Exception as exc:  # a bug in a worker: report it, keep what is done
            if state.seen:
                return True, None
            return False, f'{type(exc).__name__}: {exc}'
        return state.seen, None
    import multiprocessing

    import optuna

    from .study import _worker_process

    context = multiprocessing.get_context('spawn')
    status = context.Queue()
    procs = [context.Process(target=_worker_process, args=(config, i, status), daemon=False)
             for i in range(workers)]
    for proc in procs:
        proc.start()
    state.forward_to = [proc.pid for proc in procs]
    study = optuna.load_study(study_name=config.study_name, storage=storage)
    while any(proc.is_alive() for proc in procs):
        for proc in procs:
            proc.join(timeout=1.0 / len(procs))
        progress.update(*best_so_far(study))
    state.forward_to = []
    progress.update(*best_so_far(study))
    errors = []
    while not status.empty():
        errors.append(status.get())
    failed = [p.exitcode for p in procs if p.exitcode not in (0, EXIT_INTERRUPTED)]
    if failed and not errors:
        errors.append(f'worker exit status(es) {failed}')
    interrupted = state.seen or any(p.exitcode == EXIT_INTERRUPTED for p in procs)
    return interrupted, '; '.join(errors) or None


def _acquire_run_lock(out):
    handle = open(out / RUN_LOCK_NAME, 'a')  # noqa: SIM115 - held until the process exits
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise UsageError(f'--out {out}: another tune is running there (its study is in '
                         f'{out / "tune.journal"}); wait for it, or use --storage to share '
                         'a study between runs') from None
    return handle


# ----------------------------------------------------------------------------- outputs


def _command_text(argv):
    """The command line, with paths as given (for the header of a params file)."""
    import shlex

    return 'tune ' + ' '.join(shlex.quote(a) for a in argv)


def _write_outputs(args, setup, studies, info_studies, argv_used=()):
    """Pick, write the params files, re-run the matrix, write the report and figures."""
    out = args.out
    reference = evaluate(setup.base[REFERENCE_LAW], setup.specs[REFERENCE_LAW], setup.arms,
                         replicas=args.replicas)
    paper_points = {}
    shown = [k for k in CONTROLLER_KINDS if k in PAPER_LAWS or k in setup.laws]
    for kind in shown:
        ev = reference if kind == REFERENCE_LAW else evaluate(
            setup.base[kind], setup.specs[kind], setup.arms, replicas=args.replicas)
        if not ev.penalized:
            paper_points[kind] = ev.values
    ref_values = None if reference.penalized else reference.values
    trials_by_kind, fronts, picks, why, written = {}, {}, {}, {}, {}
    # The base of a law not tuned may be for another arm (the shipped 2-joint files beside
    # a model-file arm): it is then left out of the re-runs (its evaluation was refused).
    gain_sets = {(kind, 'paper'): setup.base[kind] for kind in shown
                 if len(setup.base[kind].get('joint_names') or ()) in (0, setup.n_joints)}
    for kind, study in studies.items():
        trials = first_complete(study, args.trials)
        trials_by_kind[kind] = trials
        fronts[kind] = outputs.pareto_front(trials)
        trial, reason = outputs.pick_point(trials, setup.pick,
                                           None if ref_values is None else ref_values[1],
                                           None if reference.penalized else reference.runs)
        if trial is None and setup.pick[0] == 'reference' and ref_values is None:
            reason = 'the paper-gain Controller 2 failed on these runs: no reference'
        why[kind] = reason
        if trial is None or trial.values[0] >= PENALTY:
            picks[kind] = None
            continue
        picks[kind] = trial
        params = outputs.tuned_params(setup.base[kind], trial.user_attrs['gains'])
        storage_text = args.storage or str(out / 'tune.journal')
        header = outputs.header_lines(
            kind, trial, reason,
            f'{study.study_name} in {storage_text}, {len(trials)} complete trials, sampler '
            f'{args.sampler}, seed {args.seed}',
            _scenario_text(setup.specs[kind]), _arms_text(setup.arms, args.robust, args.replicas),
            ref_values if kind == 'aitsm' else None, _command_text(argv_used))
        path = out / f'{kind}_tuned.yaml'
        outputs.write_params_file(path, params, header)
        # The file must mean what the study scored: read it back as the tools do.
        make_gains(kind, load_controller_params(path, kind), setup.arm.control_dt)
        written[kind] = path
        gain_sets[(kind, 'tuned')] = load_controller_params(path, kind)
    # How much of each score is luck: the picks and the reference with their gains nudged.
    nudges = {}
    for (kind, which), params in gain_sets.items():
        if which == 'tuned' or kind == REFERENCE_LAW:
            nudges[(kind, which)] = nudged_spread(kind, params, setup.specs[kind], setup.arms)
    records = outputs.rerun_matrix(gain_sets, setup.specs, setup.arm, jobs=setup.workers)
    runs_by_set = outputs.summaries(records)
    figures = []
    if not args.no_plots:
        outputs.plot_fronts(out / 'fronts.png', trials_by_kind, fronts, paper_points, picks,
                            ref_values)
        outputs.plot_history(out / 'history.png', trials_by_kind)
        outputs.plot_errors(out / 'errors.png', records)
        figures = ['fronts.png', 'history.png', 'errors.png']
    info = {
        'studies': info_studies,
        'scenarios': _scenario_text(setup.specs[setup.laws[0]]),
        'arms': _arms_text(setup.arms, args.robust, args.replicas),
        'space': {kind: setup.spaces[kind][0].describe() for kind in studies},
        'fronts': fronts, 'picks': picks, 'why': why, 'paper_points': paper_points,
        'reference': ref_values, 'runs_by_set': runs_by_set, 'figures': figures,
        'paths': {k: str(p) for k, p in written.items()},
        'nudges': nudges,
        'scores': {**{(k, 'tuned'): picks[k].values for k in picks if picks[k] is not None},
                   **({(REFERENCE_LAW, 'paper'): ref_values} if ref_values else {})},
    }
    (out / 'report.md').write_text(outputs.render_report(info), encoding='utf-8')
    summary = {
        'studies': info_studies,
        'reference': ref_values, 'paper_points': paper_points,
        'fronts': {kind: [_trial_json(t) for t in front] for kind, front in fronts.items()},
        'picks': {kind: None if t is None else _trial_json(t) for kind, t in picks.items()},
        'why': why, 'params_files': info['paths'],
        'nudged': [{'controller': k, 'gains': w, 'values': v} for (k, w), v in nudges.items()],
        'runs': [{'controller': kind, 'gains': which, 'runs': runs}
                 for (kind, which), runs in runs_by_set.items()],
    }
    (out / 'tune.json').write_text(json.dumps(summary, indent=2, allow_nan=False) + '\n')
    return written


def _trial_json(trial):
    return {'number': trial.number, 'tracking_deg': trial.values[0],
            'smoothness_n_m': trial.values[1], 'maxe_deg': trial.user_attrs.get('maxe_deg'),
            'gains': trial.user_attrs.get('gains'),
            'base_point': bool(trial.user_attrs.get('base_point'))}


# ----------------------------------------------------------------------------- main


def main(argv=None):
    """Entry point of the ``tune`` console script; returns the exit status."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        setup = _prepare(args)
        storage = open_storage(args.storage, args.out)
        run_lock = None if args.storage else _acquire_run_lock(args.out)
        configs, studies = {}, {}
        for kind in setup.laws:
            space, space_args, fix_args = setup.spaces[kind]
            configs[kind] = StudyConfig(
                kind=kind, study_name=f'{args.study}-{kind}', storage_url=args.storage,
                out_dir=args.out, base=setup.base[kind], space=space_args, fix=fix_args,
                specs=setup.specs[kind], arms=[a for a, _ in setup.arms],
                signature=_signature(setup, kind, args.replicas), budget=args.trials,
                sampler=args.sampler, seed=args.seed, replicas=args.replicas,
                attrs={'paths': {k: str(v) for k, v in setup.paths.items()},
                       'robust': args.robust})
            studies[kind] = create_or_resume(configs[kind], storage)
            if run_lock is not None:
                fail_stale_local_trials(studies[kind])
    except (UsageError, StudyError) as exc:
        parser.print_usage(sys.stderr)
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return EXIT_USAGE

    state = interrupt_state()
    state.install()
    info_studies, interrupted, error = {}, False, None
    for kind in setup.laws:
        study = studies[kind]
        done, _ = counts(study)
        print(f'{kind}: study {study.study_name}, {done}/{args.trials} trials done, '
              f'{setup.workers} worker(s), {len(setup.specs[kind])} run(s) x '
              f'{len(setup.arms)} arm(s) per trial', flush=True)
        start = time.perf_counter()
        progress = _Progress(kind, args.trials, done)
        if not interrupted and done < args.trials:
            interrupted, error = _run_study(configs[kind], setup.workers, storage, progress)
        progress.close()
        complete, _ = counts(study)
        penalized = sum(1 for t in first_complete(study, args.trials)
                        if t.values[0] >= PENALTY)
        info_studies[kind] = {'name': study.study_name,
                              'storage': args.storage or 'journal file in --out',
                              'sampler': args.sampler, 'budget': args.trials,
                              'complete': complete, 'penalized': penalized,
                              'wall_s': time.perf_counter() - start,
                              'interrupted': interrupted}
        print(f'{kind}: {complete} complete trial(s), {penalized} penalised, '
              f'{info_studies[kind]["wall_s"]:.1f} s', flush=True)
        if error:
            break
    # A second Ctrl-C now stops the outputs too.
    state.restore()
    if interrupted:
        print('interrupted: writing the outputs from the trials done (Ctrl-C again to stop)',
              file=sys.stderr, flush=True)
    try:
        written = _write_outputs(args, setup, studies, info_studies,
                                 sys.argv[1:] if argv is None else argv)
    except KeyboardInterrupt:
        print(f'{parser.prog}: stopped before the outputs were complete', file=sys.stderr)
        return EXIT_INTERRUPTED
    for path in written.values():
        print(f'wrote {path}')
    print(f'wrote {args.out / "report.md"}, {args.out / "tune.json"}')
    if run_lock is not None:
        run_lock.close()
    if error:
        print(f'{parser.prog}: error: {error}', file=sys.stderr)
        return EXIT_FAILED
    return EXIT_INTERRUPTED if interrupted else 0


if __name__ == '__main__':
    sys.exit(main())
