"""Trial results: ``results.json``, ``report.md`` and plots from recorded runs.

The input is a list of :class:`RunRecord`: a metadata dict and numpy time series, nothing
else, so the same code reports offline runs (:mod:`aitsm_control.trials.offline`) and runs read
back from rosbag2 files. Every number written is computed here from the series with
:func:`aitsm_control.core.trial_metrics` and plain reductions; the only numbers typed in
are the paper's, in :data:`PAPER_RESULTS`.

Three steps, usable one by one:

- :func:`summarize_run` turns one record into the ``results.json`` entry of the run,
- :func:`render_markdown` turns a results dict (or a loaded ``results.json``) into the
  report text: the paper's Tables 1-3 side by side with the paper's values, the ratio
  proposed / Controller 2, a table of the extra metrics and findings worded from the
  numbers,
- :func:`write_plots` draws the paper's kinds of figures (tracking, errors, efforts,
  adaptive gains) per scenario and period.

:func:`write_report` does all three into one directory.

This module never imports rclpy; matplotlib is used through its Agg canvas only, so no
display is needed and the global backend is left alone.
"""

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aitsm_control.core import trial_metrics

#: The paper's measured results on Polaris-I (Tables 1-3 of Wang et al. 2018), keyed by
#: (controller kind, scenario, period [s]); per joint (joint 1, joint 2) [deg]. The
#: "no load" rows of Table 3 are the proposed law's T = 40 s values of Tables 1 and 2.
PAPER_RESULTS = {
    ('aitsm', 'one', 40.0): {'rmse_deg': (0.26, 0.22), 'maxe_deg': (1.03, 0.82)},
    ('aitsm', 'one', 30.0): {'rmse_deg': (0.36, 0.29), 'maxe_deg': (1.25, 0.87)},
    ('aitsm', 'one', 20.0): {'rmse_deg': (0.53, 0.46), 'maxe_deg': (1.47, 1.20)},
    ('itsm', 'one', 40.0): {'rmse_deg': (0.47, 0.36), 'maxe_deg': (1.71, 1.18)},
    ('itsm', 'one', 30.0): {'rmse_deg': (0.67, 0.50), 'maxe_deg': (2.17, 1.53)},
    ('itsm', 'one', 20.0): {'rmse_deg': (1.08, 0.69), 'maxe_deg': (3.13, 1.94)},
    ('aitsm', 'two', 40.0): {'rmse_deg': (0.29, 0.24), 'maxe_deg': (1.16, 0.82)},
}

#: Periods of the columns of Tables 1 and 2 [s].
TABLE_PERIODS_S = (40.0, 30.0, 20.0)

#: What a missing value looks like in the report.
MISSING = '—'

LABELS = {'aitsm': 'Proposed', 'itsm': 'Controller 2'}
_COLORS = {'aitsm': 'tab:blue', 'itsm': 'tab:red'}

#: A run "lost tracking" on a joint if its MAXE exceeds this share of the amplitude ...
LOST_TRACKING_AMPLITUDE_SHARE = 0.5
#: ... or its command sat on the effort limit for more than this share of the window.
LOST_TRACKING_SATURATION_SHARE = 0.01

#: Keys of a run record's meta copied into its results.json entry when present.
RECORDED_META = ('mode', 'bag', 'namespace', 'sources', 'notes', 'timing', 'lockstep')

#: Points per plotted line after decimation (min/max envelope, so chattering stays visible).
PLOT_POINTS = 4000


@dataclass
class RunRecord:
    """One recorded run: metadata and time series, wherever they came from.

    Parameters
    ----------
    meta : dict
        Required: ``controller`` ('aitsm' or 'itsm'), ``scenario`` (str), ``period_s``
        [s], ``payload_kg`` [kg], ``window_s`` (start, stop) [s] of the metrics. Used if
        present: ``name``, ``amplitude_deg``, ``effort_limit`` [N m] (for the share of the
        window at the limit), ``joint_names``, ``duration_s``, ``wall_time_s``, ``dt``,
        ``source``; anything else is carried into ``results.json`` untouched only via
        these keys.
    series : dict of str to ndarray
        Required: ``t`` (m,) [s]; ``q`` measured joint angle, ``qd`` reference (m, n)
        [rad]; ``tau`` joint torque command (m, n) [N m], on which the effort metrics are
        computed. Optional (m, n): ``q_true`` [rad] (a simulator's true angle), ``theta``,
        ``k_hat`` [1/s], ``rho3_hat`` [rad/s^2] (A_hat for Controller 2), ``s`` [rad/s],
        ``effort`` [N m] (the applied torque).

    Raises
    ------
    ValueError
        A required key is missing or the shapes do not agree (the message names it).
    """

    meta: dict
    series: dict

    REQUIRED_META = ('controller', 'scenario', 'period_s', 'payload_kg', 'window_s')
    REQUIRED_SERIES = ('t', 'q', 'qd', 'tau')

    def __post_init__(self):
        missing = [k for k in self.REQUIRED_META if k not in self.meta]
        if missing:
            raise ValueError(f'run record meta lacks {", ".join(missing)}')
        missing = [k for k in self.REQUIRED_SERIES if k not in self.series]
        if missing:
            raise ValueError(f'run record series lacks {", ".join(missing)}')
        t = np.asarray(self.series['t'])
        if t.ndim != 1:
            raise ValueError(f'series t has shape {t.shape}, expected (m,)')
        shape = np.shape(self.series['q'])
        if len(shape) != 2 or shape[0] != t.shape[0]:
            raise ValueError(f'series q has shape {shape}, expected ({t.shape[0]}, n)')
        for key, value in self.series.items():
            if key != 't' and np.shape(value) != shape:
                raise ValueError(f'series {key} has shape {np.shape(value)}, expected {shape}')

    @property
    def name(self):
        """``meta['name']``, or one made of scenario, controller and period."""
        m = self.meta
        return m.get('name') or f'{m["scenario"]}_{m["controller"]}_T{float(m["period_s"]):g}'


def _finite_list(values):
    """A list of floats for JSON, with non-finite values as None."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, float).ravel()]


def summarize_run(record):
    """The ``results.json`` entry of one run, computed from its series.

    Parameters
    ----------
    record : RunRecord

    Returns
    -------
    dict
        ``controller``, ``scenario``, ``period_s``, ``payload_kg``, ``name``,
        ``window_s``; over the window: ``rmse_deg``, ``maxe_deg`` (from the measured q,
        as the paper's tables), ``effort_rms``, ``chattering`` (RMS of the tick-to-tick
        change of the command) and, when known, ``rmse_true_deg``, ``maxe_true_deg`` (from
        ``q_true``) and ``saturation_fraction`` (share of ticks with the command at the
        effort limit); over the whole run: ``theta_peak``, ``theta_final``,
        ``k_hat_peak``, ``k_hat_final``, ``rho3_hat_peak``, ``rho3_hat_final`` (None if not
        recorded); ``duration_s``, ``wall_time_s`` (None if unknown), ``amplitude_deg``
        (None if unknown). Per-joint values are lists, joint 1 first.
    """
    meta, series = record.meta, record.series
    start, stop = (float(x) for x in meta['window_s'])
    t = np.asarray(series['t'], dtype=float)
    metrics = trial_metrics(t, series['q'], series['qd'], series['tau'], start, stop)
    entry = {
        'name': record.name,
        'controller': meta['controller'],
        'scenario': meta['scenario'],
        'period_s': float(meta['period_s']),
        'payload_kg': float(meta['payload_kg']),
        'window_s': [start, stop],
    }
    entry.update({key: _finite_list(value) for key, value in metrics.items()})
    if 'q_true' in series:
        true = trial_metrics(t, series['q_true'], series['qd'], series['tau'], start, stop)
        entry['rmse_true_deg'] = _finite_list(true['rmse_deg'])
        entry['maxe_true_deg'] = _finite_list(true['maxe_deg'])
    if meta.get('effort_limit') is not None:
        mask = (t >= start) & (t < stop)
        limit = np.asarray(meta['effort_limit'], dtype=float)
        at_limit = np.abs(np.asarray(series['tau'], dtype=float)[mask]) >= limit * (1 - 1e-9)
        entry['saturation_fraction'] = _finite_list(np.mean(at_limit, axis=0))
    for name in ('theta', 'k_hat', 'rho3_hat'):
        values = series.get(name)
        if values is None:
            entry[f'{name}_peak'] = entry[f'{name}_final'] = None
        else:
            values = np.asarray(values, dtype=float)
            entry[f'{name}_peak'] = _finite_list(np.max(values, axis=0))
            entry[f'{name}_final'] = _finite_list(values[-1])
    dt = float(meta.get('dt', t[1] - t[0] if t.size > 1 else 0.0))
    entry['duration_s'] = float(meta.get('duration_s', t[-1] - t[0] + dt))
    wall = meta.get('wall_time_s')
    entry['wall_time_s'] = None if wall is None else float(wall)
    amplitude = meta.get('amplitude_deg')
    entry['amplitude_deg'] = None if amplitude is None else _finite_list(amplitude)
    # Runs read from a bag (aitsm_control.trials.bag_runs) say where they came from and how the
    # loop kept time; plain JSON values, carried over as they are.
    for key in RECORDED_META:
        if meta.get(key) is not None:
            entry[key] = meta[key]
    return entry


def build_results(records, mode, config=None, timing=None):
    """The ``results.json`` content.

    Parameters
    ----------
    records : sequence of RunRecord
    mode : str
        How the runs were made: ``'offline'``, ``'lockstep'``, ``'realtime'``, ``'bag'``.
    config : dict, optional
        Gains and simulator parameters used (plain JSON types).
    timing : dict, optional
        E.g. ``wall_s``, ``simulated_s``, ``x_real_time``, ``jobs`` of the whole matrix.

    Returns
    -------
    dict
        ``{'runs': [summarize_run(r) ...], 'mode': mode, 'config': config}`` plus
        ``'timing'`` if given.
    """
    results = {'runs': [summarize_run(r) for r in records], 'mode': mode,
               'config': config or {}}
    if timing is not None:
        results['timing'] = timing
    return results


# ----------------------------------------------------------------------------- markdown


def find_run(runs, controller, scenario, period_s):
    """The first entry of ``runs`` with this controller, scenario and period, or None."""
    for run in runs:
        if (run['controller'] == controller and run['scenario'] == scenario
                and math.isclose(run['period_s'], period_s)):
            return run
    return None


def _value(run, key, joint):
    if run is None or run.get(key) is None:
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
    return None if entry is None else entry[key][joint]


def _table(header, rows):
    lines = ['| ' + ' | '.join(header) + ' |', '| ' + ' | '.join(['---'] * len(header)) + ' |']
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return lines


def _comparison_table(runs, key):
    """Table 1 (key 'rmse_deg') or 2 ('maxe_deg'): rows law x joint, columns T."""
    header = ['(deg / period)'] + [f'T = {p:g} s' for p in TABLE_PERIODS_S]
    rows = []
    for joint in (0, 1):
        for kind in ('aitsm', 'itsm'):
            row = [f'{LABELS[kind]} joint {joint + 1}']
            for period in TABLE_PERIODS_S:
                run = find_run(runs, kind, 'one', period)
                row.append(_cell(_value(run, key, joint),
                                 _paper(kind, 'one', period, key, joint)))
            rows.append(row)
    for joint in (0, 1):
        row = [f'Proposed / Controller 2 joint {joint + 1}']
        for period in TABLE_PERIODS_S:
            sim = _ratio(_value(find_run(runs, 'aitsm', 'one', period), key, joint),
                         _value(find_run(runs, 'itsm', 'one', period), key, joint))
            paper = _ratio(_paper('aitsm', 'one', period, key, joint),
                           _paper('itsm', 'one', period, key, joint))
            row.append(_cell(sim, paper, digits=2))
        rows.append(row)
    return _table(header, rows)


def _payload_table(runs):
    """Table 3: the proposed law with 0.5 kg and with no load, T = 40 s."""
    loaded = find_run(runs, 'aitsm', 'two', 40.0)
    unloaded = find_run(runs, 'aitsm', 'one', 40.0)
    rows = []
    for joint in (0, 1):
        for label, run, scenario in (('0.5 kg load', loaded, 'two'),
                                     ('No load', unloaded, 'one')):
            rows.append([f'{label} joint {joint + 1}'] + [
                _cell(_value(run, key, joint), _paper('aitsm', scenario, 40.0, key, joint))
                for key in ('rmse_deg', 'maxe_deg')])
    for joint in (0, 1):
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
    for joint in (0, 1):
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


def _findings(runs):
    """Bullet points worded from the numbers, never from expectations."""
    lines = []
    for run in runs:
        for joint, reason in _lost_tracking(run):
            lines.append(f'- **{run.get("name")} did not track joint {joint + 1}** ({reason}): '
                         'its numbers measure a failure, not accuracy.')
    cells, wins = [], 0
    for period in TABLE_PERIODS_S:
        a, c = find_run(runs, 'aitsm', 'one', period), find_run(runs, 'itsm', 'one', period)
        for joint in (0, 1):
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
                     f'the lower RMSE in {wins} of {len(cells)} joint-period cells (on the real '
                     'arm the paper reports it lower in all 6). ' + '; '.join(cells) + '.')
    chat, more = [], 0
    for run_a in runs:
        if run_a['controller'] != 'aitsm':
            continue
        run_c = find_run(runs, 'itsm', run_a['scenario'], run_a['period_s'])
        for joint in (0, 1):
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
                     f'{len(chat)} cells (the paper argues it chatters less). '
                     + '; '.join(chat) + '.')
    loaded, unloaded = find_run(runs, 'aitsm', 'two', 40.0), find_run(runs, 'aitsm', 'one', 40.0)
    changes = []
    for joint in (0, 1):
        r = _ratio(_value(loaded, 'rmse_deg', joint), _value(unloaded, 'rmse_deg', joint))
        if r is not None:
            p = _ratio(_paper('aitsm', 'two', 40.0, 'rmse_deg', joint),
                       _paper('aitsm', 'one', 40.0, 'rmse_deg', joint))
            changes.append(f'joint {joint + 1} {100 * (r - 1):+.1f}% '
                           f'(paper {100 * (p - 1):+.1f}%)')
    if changes:
        lines.append('- Payload, proposed law, T = 40 s: RMSE with 0.5 kg against no load: '
                     + ', '.join(changes) + '.')
    if not lines:
        lines.append(f'- {MISSING} (no pair of runs to compare)')
    return lines


def paper_tables_markdown(runs, level=2, wall_time=True):
    """The paper's Tables 1-3 and the extra metrics per run, as markdown.

    Parameters
    ----------
    runs : list of dict
        ``results['runs']``.
    level : int
        Heading level of the table titles (2 in ``report.md``; the README uses 3).
    wall_time : bool
        Include each run's wall time (the README leaves it out: it is not reproducible).
    """
    h = '#' * level
    lines = [f'{h} Table 1. RMSE of the steady control errors', '']
    lines += _comparison_table(runs, 'rmse_deg')
    lines += ['', f'{h} Table 2. MAXE of the steady control errors', '']
    lines += _comparison_table(runs, 'maxe_deg')
    lines += ['', f'{h} Table 3. Proposed law with 0.5 kg load and with no load (T = 40 s)',
              '']
    lines += _payload_table(runs)
    lines += ['', f'{h} Extra metrics per run', '',
              'Per joint "joint 1 / joint 2". Effort RMS, chattering index (RMS of the '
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
    lines = [f'# Trial report ({mode})', '']
    lines += [
        'RMSE and MAXE are computed over the second period [T, 2T) of each run from the '
        "measured (encoder) joint angle, as in the paper. Each cell: this trial (the paper's "
        f"value on Polaris-I). {MISSING} = run not in this trial. The paper's numbers are "
        'for comparison of shape, not to match.', '',
    ]
    lines += paper_tables_markdown(runs).splitlines()
    lines += ['', '## Findings', '']
    lines += _findings(runs)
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
    config = results.get('config') or {}
    if config:
        lines += ['', '## Configuration', '']
        for key in ('aitsm', 'itsm'):
            gains = config.get(key)
            if gains:
                lines.append(f'- {LABELS[key]} ({key}): velocity_cutoff_hz '
                             f'{gains.get("velocity_cutoff_hz", MISSING)}, acceleration_cutoff_hz '
                             f'{gains.get("acceleration_cutoff_hz", MISSING)}'
                             f', m_bar {gains.get("m_bar", MISSING)}'
                             + (f', from {config["paths"][key]}' if key in
                                config.get('paths', {}) else ''))
        sim = config.get('simulator')
        if sim:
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


# ----------------------------------------------------------------------------- plots


def decimate_envelope(t, y, max_points=PLOT_POINTS):
    """Shorten a series for plotting, keeping its min/max envelope.

    Parameters
    ----------
    t : (m,) ndarray
    y : (m,) ndarray
    max_points : int
        Upper bound of the output length (>= 2).

    Returns
    -------
    t_out, y_out : (k,) ndarray, k <= max_points
        Unchanged if m <= max_points; otherwise per bucket of samples its minimum and
        maximum (at the bucket's first time), so a chattering band keeps its width.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.size <= max_points:
        return t, y
    bucket = int(math.ceil(t.size / (max_points // 2)))
    n_buckets = t.size // bucket
    blocks = y[:n_buckets * bucket].reshape(n_buckets, bucket)
    t_out = np.repeat(t[:n_buckets * bucket:bucket], 2)
    y_out = np.column_stack([blocks.min(axis=1), blocks.max(axis=1)]).ravel()
    return t_out, y_out


def _group_records(records):
    groups = {}
    for record in records:
        key = (str(record.meta['scenario']), float(record.meta['period_s']))
        groups.setdefault(key, []).append(record)
    return groups


def _figure(n_rows, n_cols, title, sharex=True):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0 * n_cols, 2.8 * n_rows + 0.6), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False, sharex=sharex)
    fig.suptitle(title)
    return fig, axes


def _plot_lines(ax, record, values, label=None, **style):
    t = record.series['t']
    t_dec, y_dec = decimate_envelope(t, values)
    ax.plot(t_dec, y_dec, label=label, linewidth=0.8, **style)


def _group_title(scenario, period, records):
    payload = max(float(r.meta['payload_kg']) for r in records)
    load = f', {payload:g} kg payload' if payload else ''
    return f'scenario {scenario}, T = {period:g} s{load}'


def _draw_group(scenario, period, records, out_dir):
    """The four figures of one scenario and period; returns their file names."""
    records = sorted(records, key=lambda r: r.meta['controller'])
    title = _group_title(scenario, period, records)
    stem = f'{scenario}_T{period:g}'
    names = []

    fig, axes = _figure(2, 1, f'Tracking, {title}')
    for joint in (0, 1):
        ax = axes[joint, 0]
        qd = records[0].series['qd'][:, joint]
        _plot_lines(ax, records[0], np.degrees(qd), 'reference', color='k', linestyle='--')
        for r in records:
            kind = r.meta['controller']
            _plot_lines(ax, r, np.degrees(r.series['q'][:, joint]), LABELS.get(kind, kind),
                        color=_COLORS.get(kind))
        ax.set_ylabel(f'joint {joint + 1} (deg)')
        ax.legend(loc='upper right', fontsize='small')
    axes[-1, 0].set_xlabel('time (s)')
    names.append(_save(fig, out_dir, f'{stem}_tracking.png'))

    def error_deg(r, j):
        return np.degrees(r.series['qd'][:, j] - r.series['q'][:, j])

    def effort(r, j):
        return r.series['tau'][:, j]

    for kind_of_plot, ylabel, getter in (('errors', 'error (deg)', error_deg),
                                         ('efforts', 'effort (N·m)', effort)):
        # Left: the whole run; right: the metric window alone, where the start-up
        # transient does not set the scale (the paper's "peak phase" figures).
        fig, axes = _figure(2, 2, f'Control {kind_of_plot}, {title}', sharex='col')
        for joint in (0, 1):
            for col in (0, 1):
                ax = axes[joint, col]
                for r in records:
                    kind = r.meta['controller']
                    values = getter(r, joint)
                    if col == 0:
                        _plot_lines(ax, r, values, LABELS.get(kind, kind),
                                    color=_COLORS.get(kind), alpha=0.7)
                        continue
                    start, stop = r.meta['window_s']
                    t = r.series['t']
                    mask = (t >= start) & (t < stop)
                    t_dec, y_dec = decimate_envelope(t[mask], values[mask])
                    ax.plot(t_dec, y_dec, label=LABELS.get(kind, kind), linewidth=0.8,
                            color=_COLORS.get(kind), alpha=0.7)
                if col == 0:
                    ax.axvspan(*records[0].meta['window_s'], color='0.92', zorder=0)
                ax.set_ylabel(f'joint {joint + 1} {ylabel}')
                ax.legend(loc='upper right', fontsize='small')
        axes[-1, 0].set_xlabel('time (s), shaded: metric window')
        axes[-1, 1].set_xlabel('time (s), metric window only')
        names.append(_save(fig, out_dir, f'{stem}_{kind_of_plot}.png'))

    if any('k_hat' in r.series for r in records):
        fig, axes = _figure(2, 2, f'Adaptive gains, {title}')
        for col, (key, ylabel) in enumerate((('k_hat', 'k_hat (1/s)'),
                                             ('rho3_hat', 'rho3_hat / A_hat (rad/s²)'))):
            for joint in (0, 1):
                ax = axes[joint, col]
                for r in records:
                    if key in r.series:
                        kind = r.meta['controller']
                        _plot_lines(ax, r, r.series[key][:, joint], LABELS.get(kind, kind),
                                    color=_COLORS.get(kind))
                ax.set_ylabel(f'joint {joint + 1} {ylabel}')
                ax.legend(loc='upper right', fontsize='small')
            axes[-1, col].set_xlabel('time (s)')
        names.append(_save(fig, out_dir, f'{stem}_gains.png'))
    return names


def _save(fig, out_dir, name):
    fig.savefig(Path(out_dir) / name, dpi=100)
    return name


def write_plots(records, out_dir):
    """Draw the paper's kinds of figures for every scenario and period present.

    Per (scenario, period): ``<scenario>_T<period>_tracking.png`` (reference and q per
    joint), ``_errors.png`` (deg) and ``_efforts.png`` (N m) of every law in the records,
    and ``_gains.png`` (k_hat and rho3_hat / A_hat) if recorded. Long series are reduced to
    a min/max envelope of :data:`PLOT_POINTS` points.

    Parameters
    ----------
    records : sequence of RunRecord
    out_dir : str or Path
        Existing directory; files in it with the same names are overwritten.

    Returns
    -------
    list of str
        File names written, in the order of the paper's figures.
    """
    names = []
    for (scenario, period), group in _group_records(records).items():
        names += _draw_group(scenario, period, group, out_dir)
    return names


def write_report(records, out_dir, mode, config=None, timing=None, plots=True):
    """Write ``results.json``, ``report.md`` and the plots into ``out_dir``.

    Parameters
    ----------
    records : sequence of RunRecord
    out_dir : str or Path
        Created if missing; existing outputs of the same names are overwritten, other
        files are left alone.
    mode : str
    config : dict, optional
    timing : dict, optional
        See :func:`build_results`.
    plots : bool
        Draw the figures (the slowest part).

    Returns
    -------
    dict
        ``results`` (the dict written), ``paths``: ``results``, ``report`` and ``plots``
        (list of Path).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = build_results(records, mode, config, timing)
    figures = write_plots(records, out_dir) if plots else []
    results_path = out_dir / 'results.json'
    results_path.write_text(json.dumps(results, indent=2, allow_nan=False) + '\n')
    report_path = out_dir / 'report.md'
    report_path.write_text(render_markdown(results, figures), encoding='utf-8')
    return {'results': results,
            'paths': {'results': results_path, 'report': report_path,
                      'plots': [out_dir / name for name in figures]}}
