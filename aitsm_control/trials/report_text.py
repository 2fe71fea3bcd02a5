"""The text of ``report.md``: the paper's Tables 1-3 beside this trial's, findings, timing.

:func:`render_markdown` turns a results dict (:func:`~aitsm_control.trials.results.build_results`,
or a loaded ``results.json``) into the report: the paper's Tables 1-3 side by side with the
paper's values, the ratio proposed / Controller 2, a table of the extra metrics and findings
worded from the numbers, never from expectations. :func:`paper_tables_markdown` is the tables
alone (the README's and ``docs/results.md``'s results). The joints are those of the runs;
the paper's values exist for its two.

This module never imports rclpy.
"""

from aitsm_control.core import LAWS
from aitsm_control.trials.results import (
    LOST_TRACKING_AMPLITUDE_SHARE,
    LOST_TRACKING_SATURATION_SHARE,
    PAPER_RESULTS,
    TABLE_PERIODS_S,
    find_run,
)

__all__ = ['LABELS', 'MISSING', 'paper_tables_markdown', 'render_markdown', 'run_timing_lines']

#: What a missing value looks like in the report.
MISSING = '—'

LABELS = {kind: law.label for kind, law in LAWS.items()}

#: Joints of the paper's tables (the arm it reports on); more joints in the runs add rows.
PAPER_JOINTS = 2


def _joints(runs):
    """Joint indices of the tables: as many as the runs have (the paper's two if none)."""
    counts = [len(run[key]) for run in runs for key in ('rmse_deg', 'maxe_deg')
              if run and run.get(key) is not None]
    return range(max(counts, default=PAPER_JOINTS))


def _value(run, key, joint):
    if run is None or run.get(key) is None or joint >= len(run[key]):
        return None
    value = run[key][joint]
    return None if value is None else float(value)


def _fmt(value, digits=3):
    return MISSING if value is None else f'{value:.{digits}f}'


def _ratio(num, den):
    if num is None or den is None or den <= 0.0:
        return None
    return num / den


def _cell(value, paper, digits=3):
    text = _fmt(value, digits)
    return text if paper is None else f'{text} (paper {paper:.2f})'


def _paper(controller, scenario, period_s, key, joint):
    entry = PAPER_RESULTS.get((controller, scenario, float(period_s)))
    return None if entry is None or joint >= len(entry[key]) else entry[key][joint]


def _table(header, rows):
    lines = ['| ' + ' | '.join(header) + ' |', '| ' + ' | '.join(['---'] * len(header)) + ' |']
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return lines


def _kinds(runs):
    """The paper's two laws, then every other law of the registry that has a run."""
    present = {r['controller'] for r in runs}
    return ('aitsm', 'itsm') + tuple(k for k in LAWS if k not in ('aitsm', 'itsm')
                                     and k in present)


def _table_periods(runs, paper=True):
    """Columns of Tables 1 and 2 [s]: the paper's periods (with ``paper``), then the other
    periods of scenario one's runs, longest first."""
    periods = list(TABLE_PERIODS_S) if paper else []
    others = {float(r['period_s']) for r in runs if r.get('scenario') == 'one'}
    return periods + sorted(others - set(periods), reverse=True)


def _comparison_table(runs, key, paper=True):
    """Table 1 (key 'rmse_deg') or 2 ('maxe_deg'): rows law x joint, columns T; the
    paper's values beside the paper's arm's (``paper``)."""
    periods = _table_periods(runs, paper)

    def paper_value(kind, period, joint):
        return _paper(kind, 'one', period, key, joint) if paper else None

    header = ['(deg / period)'] + [f'T = {p:g} s' for p in periods]
    rows = []
    joints = _joints(runs)
    for joint in joints:
        for kind in _kinds(runs):
            row = [f'{LABELS[kind]} joint {joint + 1}']
            for period in periods:
                run = find_run(runs, kind, 'one', period)
                row.append(_cell(_value(run, key, joint), paper_value(kind, period, joint)))
            rows.append(row)
    for joint in joints:
        row = [f'Proposed / Controller 2 joint {joint + 1}']
        for period in periods:
            sim = _ratio(_value(find_run(runs, 'aitsm', 'one', period), key, joint),
                         _value(find_run(runs, 'itsm', 'one', period), key, joint))
            ratio = _ratio(paper_value('aitsm', period, joint), paper_value('itsm', period, joint))
            row.append(_cell(sim, ratio, digits=2))
        rows.append(row)
    return _table(header, rows)


def _payload_table(runs):
    """Table 3: the proposed law with 0.5 kg and with no load, T = 40 s."""
    loaded = find_run(runs, 'aitsm', 'two', 40.0)
    unloaded = find_run(runs, 'aitsm', 'one', 40.0)
    rows = []
    joints = _joints(runs)
    for joint in joints:
        for label, run, scenario in (('0.5 kg load', loaded, 'two'),
                                     ('No load', unloaded, 'one')):
            rows.append([f'{label} joint {joint + 1}'] + [
                _cell(_value(run, key, joint), _paper('aitsm', scenario, 40.0, key, joint))
                for key in ('rmse_deg', 'maxe_deg')])
    for joint in joints:
        row = [f'0.5 kg / no load joint {joint + 1}']
        for key in ('rmse_deg', 'maxe_deg'):
            sim = _ratio(_value(loaded, key, joint), _value(unloaded, key, joint))
            paper = _ratio(_paper('aitsm', 'two', 40.0, key, joint),
                           _paper('aitsm', 'one', 40.0, key, joint))
            row.append(_cell(sim, paper, digits=2))
        rows.append(row)
    return _table(['(deg)', 'RMSE', 'MAXE'], rows)


def _pair_text(run, key, digits=3, scale=1.0):
    if run.get(key) is None:
        return MISSING
    return ' / '.join(MISSING if v is None else f'{scale * v:.{digits}f}' for v in run[key])


def _extra_table(runs, wall_time=True):
    header = ['run', 'RMSE (deg)', 'MAXE (deg)', 'effort RMS (N·m)', 'chattering (N·m)',
              'at limit (%)', 'theta peak', 'theta final', 'k_hat peak (1/s)',
              'k_hat final (1/s)', 'rho3_hat / A_hat peak (rad/s²)',
              'rho3_hat / A_hat final (rad/s²)'] + (['wall (s)'] if wall_time else [])
    rows = []
    for run in runs:
        wall = [_fmt(run.get('wall_time_s'), 2)] if wall_time else []
        rows.append([
            run.get('name') or f'{run["scenario"]}_{run["controller"]}_T{run["period_s"]:g}',
            _pair_text(run, 'rmse_deg'), _pair_text(run, 'maxe_deg'),
            _pair_text(run, 'effort_rms'), _pair_text(run, 'chattering'),
            _pair_text(run, 'saturation_fraction', digits=1, scale=100.0),
            _pair_text(run, 'theta_peak'), _pair_text(run, 'theta_final'),
            _pair_text(run, 'k_hat_peak'), _pair_text(run, 'k_hat_final'),
            _pair_text(run, 'rho3_hat_peak'), _pair_text(run, 'rho3_hat_final'),
        ] + wall)
    return _table(header, rows)


def _lost_tracking(run):
    """Joints (0-based) on which a run did not track, with the reason."""
    out = []
    for joint in _joints([run]):
        reasons = []
        maxe = _value(run, 'maxe_deg', joint)
        amplitude = _value(run, 'amplitude_deg', joint)
        if maxe is not None and amplitude and maxe > LOST_TRACKING_AMPLITUDE_SHARE * amplitude:
            reasons.append(f'MAXE {maxe:.1f} deg against a {amplitude:g} deg amplitude')
        sat = _value(run, 'saturation_fraction', joint)
        if sat is not None and sat > LOST_TRACKING_SATURATION_SHARE:
            reasons.append(f'command at the effort limit {100 * sat:.1f}% of the window')
        if maxe is None:
            reasons.append('no finite error')
        if reasons:
            out.append((joint, '; '.join(reasons)))
    return out


def _findings(runs, paper=True):
    """Bullet points worded from the numbers, never from expectations."""
    lines = []
    for run in runs:
        for joint, reason in _lost_tracking(run):
            lines.append(f'- **{run.get("name")} did not track joint {joint + 1}** ({reason}): '
                         'its numbers measure a failure, not accuracy.')
    joints = _joints(runs)
    cells, wins = [], 0
    for period in _table_periods(runs, paper):
        a, c = find_run(runs, 'aitsm', 'one', period), find_run(runs, 'itsm', 'one', period)
        for joint in joints:
            ra, rc = _value(a, 'rmse_deg', joint), _value(c, 'rmse_deg', joint)
            ma, mc = _value(a, 'maxe_deg', joint), _value(c, 'maxe_deg', joint)
            if ra is None or rc is None:
                continue
            better = 'Proposed' if ra < rc else 'Controller 2' if rc < ra else 'neither'
            wins += ra < rc
            maxe = '' if ma is None or mc is None else f', MAXE {ma:.3f} vs {mc:.3f}'
            cells.append(f'T = {period:g} s joint {joint + 1}: {better} '
                         f'(RMSE {ra:.3f} vs {rc:.3f} deg{maxe})')
    if cells:
        lines.append(f'- Tracking, scenario one (proposed vs Controller 2): the proposed law had '
                     f'the lower RMSE in {wins} of {len(cells)} joint-period cells'
                     + (' (on the real arm the paper reports it lower in all 6)' if paper else '')
                     + '. ' + '; '.join(cells) + '.')
    chat, more = [], 0
    for run_a in runs:
        if run_a['controller'] != 'aitsm':
            continue
        run_c = find_run(runs, 'itsm', run_a['scenario'], run_a['period_s'])
        for joint in joints:
            ca, cc = _value(run_a, 'chattering', joint), _value(run_c, 'chattering', joint)
            if ca is None or cc is None:
                continue
            who = 'Proposed' if ca > cc else 'Controller 2' if cc > ca else 'neither'
            more += ca > cc
            chat.append(f'scenario {run_a["scenario"]} T = {run_a["period_s"]:g} s joint '
                        f'{joint + 1}: {who} ({ca:.3f} vs {cc:.3f} N·m)')
    if chat:
        lines.append('- Chattering index (RMS of the tick-to-tick change of the command, '
                     f'proposed vs Controller 2): the proposed law chattered more in {more} of '
                     f'{len(chat)} cells'
                     + (' (the paper argues it chatters less)' if paper else '') + '. '
                     + '; '.join(chat) + '.')
    loaded, unloaded = find_run(runs, 'aitsm', 'two', 40.0), find_run(runs, 'aitsm', 'one', 40.0)
    changes = []
    for joint in joints:
        r = _ratio(_value(loaded, 'rmse_deg', joint), _value(unloaded, 'rmse_deg', joint))
        if r is not None:
            p = _ratio(_paper('aitsm', 'two', 40.0, 'rmse_deg', joint),
                       _paper('aitsm', 'one', 40.0, 'rmse_deg', joint))
            paper = '' if p is None else f' (paper {100 * (p - 1):+.1f}%)'
            changes.append(f'joint {joint + 1} {100 * (r - 1):+.1f}%{paper}')
    if changes:
        lines.append('- Payload, proposed law, T = 40 s: RMSE with 0.5 kg against no load: '
                     + ', '.join(changes) + '.')
    if not lines:
        lines.append(f'- {MISSING} (no pair of runs to compare)')
    return lines


def paper_tables_markdown(runs, level=2, wall_time=True, paper=True):
    """The paper's Tables 1-3 and the extra metrics per run, as markdown.

    Parameters
    ----------
    runs : list of dict
        ``results['runs']``.
    level : int
        Heading level of the table titles (2 in ``report.md``; the README uses 3).
    wall_time : bool
        Include each run's wall time (the README leaves it out: it is not reproducible).
    paper : bool
        The runs are of the paper's arm: its periods as columns, its values beside, and
        Table 3 (the payload). False (an arm of a model file): the runs' periods and
        numbers alone, Table 3 only if a run carries a payload.
    """
    h = '#' * level
    lines = [f'{h} Table 1. RMSE of the steady control errors', '']
    lines += _comparison_table(runs, 'rmse_deg', paper)
    lines += ['', f'{h} Table 2. MAXE of the steady control errors', '']
    lines += _comparison_table(runs, 'maxe_deg', paper)
    if paper or any(r.get('scenario') == 'two' for r in runs):
        lines += ['', f'{h} Table 3. Proposed law with 0.5 kg load and with no load '
                  '(T = 40 s)', '']
        lines += _payload_table(runs)
    joints = list(_joints(runs))
    per_joint = ('"joint 1 / joint 2"' if len(joints) == PAPER_JOINTS else
                 '"' + ' / '.join(f'joint {j + 1}' for j in joints) + '"')
    lines += ['', f'{h} Extra metrics per run', '',
              f'Per joint {per_joint}. Effort RMS, chattering index (RMS of the '
              'tick-to-tick change of the command) and share of ticks at the effort limit over '
              'the window; adaptive values over the whole run (peak) and at its end (final). '
              'For Controller 2, k_hat is the constant k1 and rho3_hat is A_hat.', '']
    lines += _extra_table(runs, wall_time)
    return '\n'.join(lines) + '\n'


def run_timing_lines(runs):
    """Per-run timing of runs through the nodes (from their bags), as a table."""
    rows = []
    for run in runs:
        timing, counters = run.get('timing'), run.get('lockstep')
        if not timing and not counters:
            continue
        timing = timing or {}
        counters = counters or {}

        def num(value, digits=2):
            return MISSING if value is None else f'{value:.{digits}f}'

        rows.append([
            run.get('name') or MISSING, str(timing.get('ticks', MISSING)),
            num(timing.get('wall_s'), 1), num(timing.get('achieved_rate_hz'), 1),
            num(timing.get('jitter_p50_ms'), 3), num(timing.get('jitter_p99_ms'), 3),
            num(timing.get('jitter_max_ms'), 3), str(timing.get('late_ticks', MISSING)),
            str(counters.get('missed_commands', MISSING)),
            str(counters.get('stale_commands', MISSING)),
            f'`{run["bag"]}`' if run.get('bag') else MISSING])
    if not rows:
        return []
    header = ['run', 'ticks', 'loop wall (s)', 'ticks/s', 'jitter p50 (ms)', 'jitter p99 (ms)',
              'jitter max (ms)', 'late ticks', 'missed commands', 'stale commands', 'bag']
    return (['', '## Loop timing per run', '',
             "From each run's controller/state: the wall time between ticks (`period`), its "
             'deviation from 1/rate_hz (jitter), and ticks later than 0.5 ms. In lockstep, '
             'ticks/s is the stepping rate (wall time is not simulated time there) and '
             "missed/stale commands are the simulator's counters recorded on diagnostics.",
             ''] + _table(header, rows))


def render_markdown(results, figures=()):
    """The text of ``report.md``.

    Parameters
    ----------
    results : dict
        As :func:`build_results` returns (or ``json.load`` of ``results.json``).
    figures : sequence of str, optional
        File names of plots next to the report, linked at the end.

    Returns
    -------
    str
        Markdown: Tables 1-3 laid out as the paper's, each cell "this run (paper value)",
        ratio rows, the extra metrics per run, findings and the configuration summary.
        Missing runs show as '—'.
    """
    runs = results.get('runs', [])
    mode = results.get('mode', MISSING)
    config = results.get('config') or {}
    model_file = (config.get('simulator') or {}).get('model_file')
    lines = [f'# Trial report ({mode})', '']
    if model_file:
        lines += [
            'RMSE and MAXE are computed over the second period [T, 2T) of each run from the '
            f'measured (encoder) joint angle. The arm is the model {model_file}; the '
            "paper's numbers, for its 2-joint arm, are not shown. "
            f'{MISSING} = run not in this trial.', '']
    else:
        lines += [
            'RMSE and MAXE are computed over the second period [T, 2T) of each run from the '
            "measured (encoder) joint angle, as in the paper. Each cell: this trial (the "
            f"paper's value on Polaris-I). {MISSING} = run not in this trial. The paper's "
            'numbers are for comparison of shape, not to match.', '']
    lines += paper_tables_markdown(runs, paper=not model_file).splitlines()
    lines += ['', '## Findings', '']
    lines += _findings(runs, paper=not model_file)
    timing = results.get('timing')
    if timing:
        lines += ['', '## Timing', '',
                  f'{len(runs)} runs, {timing.get("simulated_s", 0.0):.1f} s simulated in '
                  f'{timing.get("wall_s", 0.0):.1f} s wall '
                  f'({timing.get("x_real_time", 0.0):.1f}x real time, '
                  f'{timing.get("jobs", MISSING)} jobs).']
    lines += run_timing_lines(runs)
    notes = [(run.get('name'), note) for run in runs for note in run.get('notes') or ()]
    if notes:
        lines += ['', '## Notes', '']
        lines += [f'- {name}: {note}' for name, note in notes]
    if config:
        lines += ['', '## Configuration', '']
        for key in LAWS:
            gains = config.get(key)
            if gains:
                lines.append(f'- {LABELS[key]} ({key}): velocity_cutoff_hz '
                             f'{gains.get("velocity_cutoff_hz", MISSING)}, acceleration_cutoff_hz '
                             f'{gains.get("acceleration_cutoff_hz", MISSING)}'
                             f', m_bar {gains.get("m_bar", MISSING)}'
                             + (f', from {config["paths"][key]}' if key in
                                config.get('paths', {}) else ''))
        sim = config.get('simulator')
        if sim and model_file:
            lines.append(f'- Simulated arm: model {model_file}, encoder_resolution_deg '
                         f'{sim.get("encoder_resolution_deg", MISSING)}, position_noise_std '
                         f'{sim.get("position_noise_std", MISSING)}, actuation_delay_ticks '
                         f'{sim.get("actuation_delay_ticks", MISSING)}, elastic_transmission '
                         f'{sim.get("elastic_transmission", MISSING)}'
                         + (f', from {config["paths"]["simulator"]}' if 'simulator' in
                            config.get('paths', {}) else ''))
        elif sim:
            lines.append(f'- Simulated arm: encoder_resolution_deg '
                         f'{sim.get("encoder_resolution_deg", MISSING)}, position_noise_std '
                         f'{sim.get("position_noise_std", MISSING)}, actuation_delay_ticks '
                         f'{sim.get("actuation_delay_ticks", MISSING)}, cable_stiffness '
                         f'{sim.get("cable_stiffness", MISSING)}, cable_damping '
                         f'{sim.get("cable_damping", MISSING)}'
                         + (f', from {config["paths"]["simulator"]}' if 'simulator' in
                            config.get('paths', {}) else ''))
        reference = config.get('reference')
        if reference:
            lines.append(f'- Reference: {reference}')
    if figures:
        lines += ['', '## Figures', '']
        lines += [f'![{name}]({name})' for name in figures]
    return '\n'.join(lines) + '\n'
