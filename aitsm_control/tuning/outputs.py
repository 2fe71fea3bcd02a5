"""What ``tune`` writes: the tuned params files, the fronts, the report and its figures.

- :func:`pareto_front` and :func:`pick_point`: the non-dominated points of a study and the
  one chosen by a stated rule (:data:`PICK_RULES`);
- :func:`write_params_file`: ``<law>_tuned.yaml`` in the form of ``config/aitsm.yaml``,
  loadable by ``controller --params-file`` and by ``trial --aitsm-params/--itsm-params``;
- :func:`rerun_matrix`, :func:`comparison_markdown`, :func:`render_report`: the scenario
  set re-run with the paper's and the tuned gains of both laws, in the tables of the trial
  report (:mod:`aitsm_control.trials.report`);
- :func:`plot_fronts`, :func:`plot_history`, :func:`plot_errors`: the figures.

This module never imports rclpy.

Why one module of some 700 lines: the front, the pick rules, the params file, the report
and the figures are every output of one study, all read from the same trial table.
"""

import datetime
import math
from pathlib import Path

import numpy as np
import yaml

from ..core import LAWS
from ..trials.report import (
    LABELS,
    MISSING,
    decimate_envelope,
    paper_tables_markdown,
    summarize_run,
)
from .evaluation import PENALTY

#: ``--pick`` rules: ``reference`` (default), ``cells``, ``tracking``, ``smoothness``,
#: ``chattering=X`` (most accurate with chattering <= X N m), ``trial=N``.
PICK_RULES = ('reference', 'cells', 'tracking', 'smoothness', 'chattering=X', 'trial=N')
#: The gain sets of the comparison, in table order: the paper's laws, then the others
#: (``paper`` is a law's base params file: the paper's gains, or a law's start gains).
GAIN_SETS = (('aitsm', 'tuned'), ('itsm', 'paper'), ('itsm', 'tuned'), ('aitsm', 'paper')) + \
    tuple((kind, which) for kind in LAWS if kind not in ('aitsm', 'itsm')
          for which in ('tuned', 'paper'))
_COLORS = {kind: law.color or None for kind, law in LAWS.items()}


def set_label(kind, which):
    """``'Proposed, tuned'``, ``'Controller 2, paper gains'``, ``'TDC, base gains'``..."""
    if which == 'tuned':
        return f'{LABELS[kind]}, tuned'
    return f'{LABELS[kind]}, {"paper gains" if kind in ("aitsm", "itsm") else "base gains"}'


def _base_words(kind):
    """What a law's base params file holds: the paper's gains for the paper's two laws, a
    law's start gains (its spec table's defaults or a file of the user's) for the others."""
    return "paper's gains" if kind in ('aitsm', 'itsm') else 'start gains'


# ----------------------------------------------------------------------------- the front


def _ok(trial):
    return trial.values is not None and trial.values[0] < PENALTY


def pareto_front(trials):
    """The non-dominated unpenalised trials (both objectives minimised), by tracking."""
    points = [t for t in trials if _ok(t)]
    front = []
    for t in points:
        a = t.values
        dominated = any(b.values[0] <= a[0] and b.values[1] <= a[1]
                        and (b.values[0] < a[0] or b.values[1] < a[1]) for b in points)
        if not dominated:
            front.append(t)
    return sorted(front, key=lambda t: (t.values[0], t.values[1], t.number))


def parse_pick(text):
    """``(rule, argument)`` of a ``--pick`` value.

    Raises
    ------
    ValueError
        Naming the value and the rules.
    """
    text = text.strip()
    if text in ('reference', 'cells', 'tracking', 'smoothness'):
        return text, None
    rule, _, arg = text.partition('=')
    try:
        if rule == 'chattering':
            value = float(arg)
            if math.isfinite(value) and value > 0:
                return rule, value
        elif rule == 'trial':
            value = int(arg)
            if value >= 0:
                return rule, value
    except ValueError:
        pass
    raise ValueError(f'--pick {text}: expected one of {", ".join(PICK_RULES)} '
                     '(X > 0 in N m, N a trial number)')


def _run_key(entry):
    """``(scenario, 'T<period>', arm)`` of a per-run entry, whichever the law."""
    parts = entry['run'].split('_')
    return parts[0], parts[-1], entry.get('arm', 0)


def _by_cell(runs):
    """``{(scenario, 'T<period>', arm): (rmse, chattering)}``, means over replicas."""
    groups = {}
    for entry in runs:
        groups.setdefault(_run_key(entry), []).append(entry)
    return {key: (np.mean([e['rmse_deg'] for e in group], axis=0),
                  np.mean([e['chattering'] for e in group], axis=0))
            for key, group in groups.items()}


def cell_wins(runs, reference_runs):
    """Joint-cells where a trial beats the reference: ``(both, rmse, chattering, total)``.

    ``rmse``: RMSE lower than the reference's; ``chattering``: chattering index no higher;
    ``both``: both at once. Runs are matched by scenario, period and arm (replicas: their
    mean).
    """
    ref = _by_cell(reference_runs)
    both = rmse = chat = total = 0
    for key, (r_a, c_a) in _by_cell(runs).items():
        if key not in ref:
            continue
        r_b, c_b = ref[key]
        for a, b, c, d in zip(r_a, r_b, c_a, c_b, strict=True):
            total += 1
            rmse += bool(a < b)
            chat += bool(c <= d)
            both += bool(a < b and c <= d)
    return both, rmse, chat, total


def pick_point(trials, rule, reference_smoothness=None, reference_runs=None):
    """The trial a rule picks, and a sentence saying why.

    Parameters
    ----------
    trials : list of FrozenTrial
        The study's result (complete trials).
    rule : (str, object)
        From :func:`parse_pick`.
    reference_smoothness : float, optional
        Chattering index of the reference (paper-gain Controller 2) on the same scenario
        and arm set [N m]; rule ``reference``.
    reference_runs : list of dict, optional
        The reference's per-run metrics (``Evaluation.runs``); rule ``cells``: of all
        unpenalised trials, the one with the most joint-cells (run x joint) that have both
        a lower RMSE and a chattering index no higher than the reference's, then the most
        accurate.

    Returns
    -------
    (FrozenTrial or None, str)
        None if no unpenalised trial exists.
    """
    name, arg = rule
    front = pareto_front(trials)
    if name == 'trial':
        chosen = [t for t in trials if t.number == arg]
        if not chosen:
            return None, f'trial {arg} is not a complete trial of the study'
        return chosen[0], f'trial {arg}, as asked (--pick trial={arg})'
    if not front:
        return None, 'no trial scored without a penalty'
    if name == 'tracking':
        return front[0], 'the most accurate point of the front (--pick tracking)'
    if name == 'cells':
        if not reference_runs:
            return None, 'no reference runs to compare with (--pick cells)'
        scored = [(cell_wins(t.user_attrs.get('runs', []), reference_runs), t)
                  for t in trials if _ok(t)]
        (both, rmse, chat, total), best = max(
            scored, key=lambda x: (x[0][0], -x[1].values[0], -x[1].number))
        return best, (f'of all trials, the one with the most joint-cells that beat the '
                      f'paper-gain Controller 2 in RMSE with a chattering index no higher '
                      f'({both} of {total}; lower RMSE in {rmse}, chattering no higher in '
                      f'{chat}), then the most accurate (--pick cells)')
    if name == 'smoothness':
        best = min(front, key=lambda t: (t.values[1], t.values[0]))
        return best, 'the smoothest point of the front (--pick smoothness)'
    limit = arg if name == 'chattering' else reference_smoothness
    if limit is None:  # the reference failed on these runs (e.g. another arm's base gains)
        return None, 'no reference chattering index to compare with (--pick reference)'
    what = (f'chattering index <= {limit:.4g} N m (--pick chattering={limit:g})'
            if name == 'chattering' else
            f"chattering index no higher than the paper-gain Controller 2's, "
            f'{limit:.4g} N m, on the same scenarios and arms')
    within = [t for t in front if t.values[1] <= limit]
    if within:
        return within[0], f'the most accurate point of the front with a {what}'
    best = min(front, key=lambda t: (t.values[1], t.values[0]))
    return best, (f'no point of the front has a {what}: the smoothest point instead '
                  f'({best.values[1]:.4g} N m)')


# ----------------------------------------------------------------------------- params file


def tuned_params(base, gains):
    """The full ``ros__parameters`` of a tuned file: the base file with the tuned gains.

    The gains are kept to the last bit (YAML writes a float's shortest exact form): the
    closed loop with a 0.045 deg encoder is sensitive to them, and rounding to 10 digits
    moves the chattering index of a run by tens of percent.
    """
    params = dict(base)
    params.update({k: list(v) if isinstance(v, (list, tuple, np.ndarray)) else v
                   for k, v in gains.items()})
    return params


def write_params_file(path, params, header_lines):
    """Write a params file in the form of ``config/aitsm.yaml``.

    Parameters
    ----------
    path : Path
    params : mapping
        Every ``ros__parameters`` entry, in the order to write them.
    header_lines : list of str
        Comment lines (without ``#``) at the top of the file.
    """
    lines = [f'# {line}'.rstrip() for line in header_lines]
    lines += ["# '/**/controller' = the node named controller in any namespace.",
              '/**/controller:', '  ros__parameters:']
    for key, value in params.items():
        text = yaml.safe_dump(value, default_flow_style=True, width=1000).strip()
        if text.endswith('\n...') or text.endswith('...'):
            text = text.rsplit('...', 1)[0].strip()
        lines.append(f'    {key}: {text}')
    Path(path).write_text('\n'.join(lines) + '\n')


def header_lines(kind, trial, why, study_text, scenario_text, arms_text, reference=None,
                 command=None):
    """The header comment of a tuned params file."""
    tracking, smoothness = trial.values
    lines = [
        f'{LABELS[kind]} ({kind}) gains tuned by `tune` on the simulated arm, '
        f'{datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")}.',
    ]
    if command:
        lines.append(f'Command: {command}')
    lines += [
        f'Study: {study_text}; trial {trial.number}.',
        f'Scenarios: {scenario_text}. Arms: {arms_text}.',
        f'Objectives over them: tracking (mean RMSE over runs and joints) {tracking:.4f} deg, '
        f'mean MAXE {trial.user_attrs.get("maxe_deg", float("nan")):.4f} deg, chattering '
        f'index (mean) {smoothness:.4f} N m.',
        f'Chosen: {why}.',
    ]
    if reference is not None:
        lines.append(f'Reference, the paper-gain Controller 2 on the same runs: tracking '
                     f'{reference[0]:.4f} deg, chattering index {reference[1]:.4f} N m.')
    lines.append('Gains exactly as the study scored them (their last digits matter); '
                 'everything else is the base params file.')
    lines.append('Use: controller --ros-args --params-file <this file>; '
                 f'trial --{kind}-params <this file>')
    return lines


# ----------------------------------------------------------------------------- re-runs


def _run_record(arm_params=None):
    """The full-record run for the kind of arm: the compiled closed loop for the paper's,
    the per-tick offline run (the same loop ``trial`` runs) for a model file's."""
    from ..plant import ArmParams

    if arm_params is not None and not isinstance(arm_params, ArmParams):
        from ..trials.offline import run_offline
        return run_offline
    from ..simulation.closed_loop import run_record
    return run_record


def _record_job(job):
    spec, params, arm = job
    return _run_record(arm)(spec, params, arm)


def rerun_matrix(gain_sets, specs_by_kind, arm_params, jobs=1):
    """Re-run the scenario set with each gain set on the arm; full records.

    Parameters
    ----------
    gain_sets : mapping of (kind, which) to params mapping
    specs_by_kind : mapping of kind to sequence of RunSpec
    arm_params : ArmParams or ModelArmParams
    jobs : int
        Worker processes.

    Returns
    -------
    dict of (kind, which) to list of RunRecord
    """
    jobs_list = [(key, spec, params) for key, params in gain_sets.items()
                 for spec in specs_by_kind[key[0]]]
    work = [(spec, params, arm_params) for _, spec, params in jobs_list]
    if jobs > 1 and len(work) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(jobs, len(work)),
                                 mp_context=multiprocessing.get_context('spawn')) as pool:
            records = list(pool.map(_record_job, work))
    else:
        records = [_record_job(job) for job in work]
    out = {key: [] for key in gain_sets}
    for (key, _, _), record in zip(jobs_list, records, strict=True):
        out[key].append(record)
    return out


def metrics_entry(spec, metrics):
    """A results entry (the keys :func:`comparison_markdown` reads) from ``run_metrics``."""
    entry = {'name': spec.name, 'controller': spec.controller, 'scenario': spec.scenario,
             'period_s': spec.period_s, 'payload_kg': spec.payload_kg}
    for key in ('rmse_deg', 'maxe_deg', 'chattering'):
        entry[key] = [float(v) for v in np.asarray(metrics[key], dtype=float)]
    return entry


def shipped_comparison(config_dir, sets=GAIN_SETS):
    """The paper's matrix with the package's paper-gain and tuned params files.

    Reads each law's ``config_file`` (``<kind>.yaml``, the paper's gains) for ``paper`` and
    its ``tuned_config_file`` (``<kind>_tuned.yaml``; ``pid.yaml``, ``tdc.yaml``) for
    ``tuned``, and ``simulator.yaml``
    from ``config_dir`` and runs each gain set of ``sets`` over the matrix in the compiled
    loop: what the README's table of tuned gains shows.

    Returns
    -------
    dict of (kind, which) to list of results entries
    """
    from ..plant import load_simulator_params
    from ..simulation.closed_loop import run_metrics
    from ..trials.trial import load_controller_params
    from .evaluation import scenario_set

    config_dir = Path(config_dir)
    arm = load_simulator_params(config_dir / 'simulator.yaml')
    out = {}
    for kind, which in sets:
        law = LAWS[kind]
        name = law.config_file if which == 'paper' else law.tuned_config_file
        params = load_controller_params(config_dir / name, kind)
        out[(kind, which)] = [metrics_entry(spec, run_metrics(spec, params, arm))
                              for spec in scenario_set(kind)]
    return out


def summaries(records_by_set):
    """``{(kind, which): [results.json run entries]}`` of :func:`rerun_matrix`."""
    return {key: [summarize_run(r) for r in records] for key, records in records_by_set.items()}


def _cells(runs_by_set):
    """The (scenario, period, payload) cells of the comparison, in the matrix order."""
    seen = []
    for runs in runs_by_set.values():
        for run in runs:
            cell = (run['scenario'], run['period_s'], run['payload_kg'])
            if cell not in seen:
                seen.append(cell)
    return seen


def _cell_title(cell):
    scenario, period, payload = cell
    return f'T = {period:g} s' + (f', {payload:g} kg' if payload else '')


def _find(runs, cell):
    for run in runs or ():
        if (run['scenario'], run['period_s'], run['payload_kg']) == cell:
            return run
    return None


#: The metrics of the comparison tables: key, title, unit.
COMPARISON_METRICS = (('rmse_deg', 'RMSE', 'deg'), ('maxe_deg', 'MAXE', 'deg'),
                      ('chattering', 'Chattering index', 'N·m'))


def comparison_markdown(runs_by_set, level=3, sets=GAIN_SETS, metrics=COMPARISON_METRICS):
    """Tables of RMSE, MAXE and chattering per joint and cell, for each gain set.

    Parameters
    ----------
    runs_by_set : mapping of (kind, which) to list of results entries
        From :func:`summaries` or :func:`shipped_comparison`.
    level : int
        Heading level of the table titles.
    sets : sequence of (kind, which)
        The gain sets shown, in row order (those missing from ``runs_by_set`` are left out).
    metrics : sequence of (key, title, unit)
        One table each (default :data:`COMPARISON_METRICS`).

    Returns
    -------
    str
        Markdown: three tables (rows: gain set and joint; columns: cells), then a line on
        the target (the tuned proposed law against the paper-gain Controller 2).
    """
    h = '#' * level
    cells = _cells(runs_by_set)
    sets = [key for key in sets if key in runs_by_set]
    joints = range(_n_joints(runs_by_set))
    lines = []
    for key, title, unit in metrics:
        lines += [f'{h} {title} ({unit}), metric window', '',
                  '| gains | joint | ' + ' | '.join(_cell_title(c) for c in cells) + ' |',
                  '| --- | --- |' + ' --- |' * len(cells)]
        for joint in joints:
            for s in sets:
                row = [set_label(*s), str(joint + 1)]
                for cell in cells:
                    run = _find(runs_by_set[s], cell)
                    value = None if run is None or run.get(key) is None else run[key][joint]
                    row.append(MISSING if value is None else f'{value:.3f}')
                lines.append('| ' + ' | '.join(row) + ' |')
        lines.append('')
    lines += target_lines(runs_by_set)
    return '\n'.join(lines) + '\n'


def _n_joints(runs_by_set):
    """Joints of the runs' per-joint metrics (2, the paper's arm's, if there are none)."""
    counts = [len(run['rmse_deg']) for runs in runs_by_set.values() for run in runs
              if run.get('rmse_deg') is not None]
    return max(counts, default=2)


def target_lines(runs_by_set):
    """Does the tuned proposed law beat the paper-gain Controller 2 in RMSE in every cell
    and joint, with a chattering index no higher? Worded from the numbers."""
    tuned, ref = runs_by_set.get(('aitsm', 'tuned')), runs_by_set.get(('itsm', 'paper'))
    if not tuned or not ref:
        return []
    wins, smoother, total, misses = 0, 0, 0, []
    for cell in _cells({('a', 't'): tuned}):
        a, c = _find(tuned, cell), _find(ref, cell)
        if a is None or c is None:
            continue
        for j in range(min(len(a['rmse_deg']), len(c['rmse_deg']))):
            total += 1
            ra, rc = a['rmse_deg'][j], c['rmse_deg'][j]
            ca, cc = a['chattering'][j], c['chattering'][j]
            wins += ra < rc
            smoother += ca <= cc
            if not (ra < rc and ca <= cc):
                misses.append(f'{_cell_title(cell)} joint {j + 1}: RMSE {ra:.3f} vs {rc:.3f} '
                              f'deg ({100 * (ra / rc - 1):+.0f}%), chattering {ca:.3f} vs '
                              f'{cc:.3f} N·m')
    text = (f'Tuned proposed law against the paper-gain Controller 2: lower RMSE in {wins} of '
            f'{total} joint-cells, chattering index no higher in {smoother} of {total}.')
    if misses:
        text += ' Not both in: ' + '; '.join(misses) + '.'
    return [text]


def front_lines(fronts, paper_points):
    """Which law's front is more accurate at which chattering level, in words.

    Parameters
    ----------
    fronts : mapping of kind to list of FrozenTrial
    paper_points : mapping of kind to (tracking, smoothness)
    """
    lines = []
    for kind, front in fronts.items():
        if not front:
            lines.append(f'- {LABELS[kind]}: no unpenalised trial.')
            continue
        smooth = min(front, key=lambda t: t.values[1])
        paper = paper_points.get(kind)
        dominated = '' if paper is None else (
            f'; {sum(_dominates(t.values, paper) for t in front)} of them dominate the '
            f'{_base_words(kind)} ({paper[0]:.4f} deg, {paper[1]:.4f} N·m)')
        lines.append(f'- {LABELS[kind]}: {len(front)} points on the front, from '
                     f'{front[0].values[0]:.4f} deg at {front[0].values[1]:.4f} N·m (most '
                     f'accurate, trial {front[0].number}) to {smooth.values[0]:.4f} deg at '
                     f'{smooth.values[1]:.4f} N·m (smoothest, trial {smooth.number})'
                     f'{dominated}.')
    if len(fronts) == 2 and all(fronts.values()):
        kinds = list(fronts)
        levels = sorted({t.values[1] for f in fronts.values() for t in f})

        def best(kind, level):
            ok = [t.values[0] for t in fronts[kind] if t.values[1] <= level]
            return min(ok) if ok else math.inf

        spans = []
        for level in levels:
            a, b = best(kinds[0], level), best(kinds[1], level)
            winner = kinds[0] if a < b else kinds[1]
            if spans and spans[-1][0] == winner:
                spans[-1][2] = level
            else:
                spans.append([winner, level, level, a, b])
        parts = []
        for winner, lo, hi, a, b in spans:
            other = kinds[1] if winner == kinds[0] else kinds[0]
            at = a if winner == kinds[0] else b
            vs = b if winner == kinds[0] else a
            vs_text = (f'{LABELS[other]} has no point this smooth' if not math.isfinite(vs)
                       else f'{at:.4f} vs {vs:.4f} deg at {lo:.4f} N·m')
            parts.append(f'chattering index {lo:.4f}-{hi:.4f} N·m: {LABELS[winner]} '
                         f'({vs_text})')
        lines.append('- Which law wins where (the more accurate front point at or below each '
                     'chattering level): ' + '; '.join(parts) + '.')
    return lines


def nudge_lines(nudges, scores):
    """How much of each score is luck: the objectives with the gains nudged by 1e-10."""
    lines = []
    for (kind, which), values in nudges.items():
        if not values or (kind, which) not in scores:
            continue
        v = np.asarray(values)
        t, c = scores[(kind, which)]
        lines.append(f'- {set_label(kind, which)}, gains nudged by 1e-10 ({len(values)} '
                     f'samples): tracking {v[:, 0].min():.4f}-{v[:, 0].max():.4f} deg (scored '
                     f'{t:.4f}), chattering index {v[:, 1].min():.4f}-{v[:, 1].max():.4f} N·m '
                     f'(scored {c:.4f}).')
    if lines:
        lines.insert(0, '- The chattering index is sensitive to the last digits of the gains '
                        '(the encoder counts a run sees decide the even/odd alternation of the '
                        'command); the tracking objective is not:')
        lines[1:] = ['  ' + line for line in lines[1:]]
    return lines


def _dominates(a, b):
    return a[0] <= b[0] and a[1] <= b[1] and (a[0] < b[0] or a[1] < b[1])


# ----------------------------------------------------------------------------- figures


def _figure(n_rows, n_cols, title, width=6.0, height=3.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_cols, height * n_rows + 0.6), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    fig.suptitle(title)
    return fig, axes


def plot_fronts(path, trials_by_kind, fronts, paper_points, picks, reference=None):
    """Both laws' trials and Pareto fronts in one plot, paper gains and picks marked."""
    fig, axes = _figure(1, 1, 'Pareto fronts: tracking against chattering', 7.5, 5.0)
    ax = axes[0, 0]
    for kind, trials in trials_by_kind.items():
        ok = [t.values for t in trials if _ok(t)]
        if ok:
            v = np.array(ok)
            ax.scatter(v[:, 1], v[:, 0], s=8, color=_COLORS[kind], alpha=0.25,
                       label=f'{LABELS[kind]}, trials')
        front = fronts.get(kind) or []
        if front:
            v = np.array([t.values for t in sorted(front, key=lambda t: t.values[1])])
            ax.step(v[:, 1], v[:, 0], where='post', color=_COLORS[kind], linewidth=1.2)
            ax.plot(v[:, 1], v[:, 0], 'o', color=_COLORS[kind], markersize=4,
                    label=f'{LABELS[kind]}, front')
        if kind in paper_points:
            p = paper_points[kind]
            ax.plot(p[1], p[0], marker='*', markersize=14, color=_COLORS[kind],
                    markeredgecolor='k', linestyle='none',
                    label=f'{LABELS[kind]}, {_base_words(kind)}')
        if picks.get(kind) is not None:
            p = picks[kind].values
            ax.plot(p[1], p[0], marker='D', markersize=9, markerfacecolor='none',
                    markeredgecolor=_COLORS[kind], markeredgewidth=2, linestyle='none',
                    label=f'{LABELS[kind]}, picked (trial {picks[kind].number})')
    if reference is not None:
        ax.axvline(reference[1], color='0.5', linestyle=':', linewidth=1,
                   label='chattering of the paper-gain Controller 2')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('chattering index, mean over runs and joints (N·m)')
    ax.set_ylabel('tracking: RMSE, mean over runs and joints (deg)')
    ax.legend(fontsize='small', loc='best')
    ax.grid(True, which='both', alpha=0.3)
    fig.savefig(path, dpi=100)


def plot_history(path, trials_by_kind):
    """Best value so far against trial number, both objectives, each law."""
    fig, axes = _figure(1, 2, 'Best value so far against trial number', 6.0, 3.6)
    for col, (index, label) in enumerate(((0, 'tracking: mean RMSE (deg)'),
                                          (1, 'chattering index, mean (N·m)'))):
        ax = axes[0, col]
        for kind, trials in trials_by_kind.items():
            trials = sorted(trials, key=lambda t: t.number)
            xs, ys, best = [], [], math.inf
            for t in trials:
                if _ok(t):
                    best = min(best, t.values[index])
                if math.isfinite(best):
                    xs.append(t.number)
                    ys.append(best)
            if xs:
                ax.step(xs, ys, where='post', color=_COLORS[kind], label=LABELS[kind])
        ax.set_yscale('log')
        ax.set_xlabel('trial number')
        ax.set_ylabel(label)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize='small')
    fig.savefig(path, dpi=100)


def plot_errors(path, records_by_set):
    """Tracking errors over the metric window, paper against tuned gains, per cell."""
    cells = []
    for records in records_by_set.values():
        for r in records:
            cell = (r.meta['scenario'], float(r.meta['period_s']), float(r.meta['payload_kg']))
            if cell not in cells:
                cells.append(cell)
    n_joints = max((r.series['q'].shape[1] for records in records_by_set.values()
                    for r in records), default=2)
    fig, axes = _figure(len(cells), n_joints, 'Tracking errors over the metric window, paper '
                        'against tuned gains', 6.0, 2.4)
    styles = {'paper': dict(linestyle='--', alpha=0.7), 'tuned': dict(linestyle='-')}
    for row, cell in enumerate(cells):
        for joint in range(n_joints):
            ax = axes[row, joint]
            for (kind, which), records in records_by_set.items():
                for r in records:
                    here = (r.meta['scenario'], float(r.meta['period_s']),
                            float(r.meta['payload_kg']))
                    if here != cell:
                        continue
                    t = r.series['t']
                    start, stop = r.meta['window_s']
                    mask = (t >= start) & (t < stop)
                    err = np.degrees(r.series['qd'][mask, joint] - r.series['q'][mask, joint])
                    td, yd = decimate_envelope(t[mask], err)
                    ax.plot(td, yd, color=_COLORS[kind], linewidth=0.7,
                            label=set_label(kind, which), **styles[which])
            ax.set_ylabel(f'{_cell_title(cell)}\njoint {joint + 1} error (deg)')
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.legend(fontsize='x-small', loc='upper right')
    for joint in range(n_joints):
        axes[-1, joint].set_xlabel('time (s)')
    fig.savefig(path, dpi=100)


# ----------------------------------------------------------------------------- report


def _front_table(kind, front, pick):
    lines = ['| trial | tracking: mean RMSE (deg) | mean MAXE (deg) | chattering (N·m) | |',
             '| --- | --- | --- | --- | --- |']
    for t in front:
        mark = 'picked' if pick is not None and t.number == pick.number else ''
        if t.user_attrs.get('base_point'):
            mark = (mark + ', ' if mark else '') + _base_words(kind)
        lines.append(f'| {t.number} | {t.values[0]:.4f} | '
                     f'{t.user_attrs.get("maxe_deg", float("nan")):.4f} | {t.values[1]:.4f} '
                     f'| {mark} |')
    return [f'**{LABELS[kind]}** ({kind})', ''] + lines + ['']


def render_report(info):
    """The text of ``report.md`` from the summary ``info`` that ``tune`` collects.

    ``info`` holds: ``studies`` (per kind: ``name``, ``storage``, ``sampler``, ``budget``,
    ``complete``, ``penalized``, ``wall_s``, ``interrupted``), ``scenarios`` (text),
    ``arms`` (text), ``space`` (per kind: rows of :meth:`SearchSpace.describe`),
    ``fronts``, ``picks``, ``why`` (per kind), ``paper_points``, ``reference``,
    ``runs_by_set`` (for :func:`comparison_markdown`), ``figures`` (file names),
    ``paths`` (written params files per kind).
    """
    lines = ['# Tuning report', '']
    lines += [f'Scenarios: {info["scenarios"]}. Arms: {info["arms"]}.', '',
              'Objectives, both minimised: tracking, the mean over runs and joints of the '
              'RMSE over the metric window (the last period) [deg]; smoothness, the mean '
              'chattering index (RMS of the tick-to-tick change of the command) [N·m]. With '
              'an arm set, each is its worst case over the arms. A run that diverges, loses '
              'tracking, sits at the effort limit on more than 1% of its ticks or gives a '
              f'non-finite value scores {PENALTY:g} on both.', '']
    lines += ['## Studies', '', '| law | study | storage | sampler | budget | complete | '
              'penalised | wall (s) | |', '|' + ' --- |' * 9]
    for kind, s in info['studies'].items():
        lines.append(f'| {LABELS[kind]} | {s["name"]} | {s["storage"]} | {s["sampler"]} | '
                     f'{s["budget"]} | {s["complete"]} | {s["penalized"]} | '
                     f'{s["wall_s"]:.0f} | {"interrupted" if s.get("interrupted") else ""} |')
    lines += ['', '## Fronts', '']
    lines += front_lines(info['fronts'], info['paper_points'])
    if info.get('reference') is not None:
        ref = info['reference']
        lines.append(f'- Reference, the paper-gain Controller 2 on the same runs: '
                     f'{ref[0]:.4f} deg, {ref[1]:.4f} N·m.')
    lines += nudge_lines(info.get('nudges') or {}, info.get('scores') or {})
    lines.append('')
    for kind, front in info['fronts'].items():
        pick = info['picks'].get(kind)
        lines += _front_table(kind, front, pick)
        if pick is not None:
            lines += [f'Picked: trial {pick.number}, {info["why"][kind]}; written to '
                      f'`{info["paths"].get(kind, MISSING)}`.', '']
        else:
            lines += [f'Nothing picked: {info["why"][kind]}.', '']
    if info.get('runs_by_set'):
        lines += ["## The runs re-run with the paper's and the tuned gains", '',
                  'Each run of the scenario set on the simulated arm (no perturbation), '
                  'scored as in the trial report, per joint.', '']
        lines += comparison_markdown(info['runs_by_set'], level=3).splitlines()
        tuned = [run for kind in LABELS
                 for run in info['runs_by_set'].get((kind, 'tuned'), [])]
        if tuned:
            lines += ['', "## The trial report's tables, tuned gains", '',
                      'The tuned gains of each law tuned here, in the tables of `trial` '
                      "(each cell: this run (the paper's value on Polaris-I)).", '']
            lines += paper_tables_markdown(tuned, level=3, wall_time=False).splitlines()
    lines += ['', '## Search space', '']
    for kind, rows in info['space'].items():
        lines += [f'**{LABELS[kind]}**: ' + '; '.join(
            f'{g}{"" if j == "-" else f"[{j}]"} {lo:.4g}-{"…" if hi is None else f"{hi:.4g}"}'
            f' {scale}' for g, j, lo, hi, scale in rows), '']
    if info.get('figures'):
        lines += ['## Figures', ''] + [f'![{n}]({n})' for n in info['figures']]
    return '\n'.join(lines) + '\n'
