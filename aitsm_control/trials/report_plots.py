"""The report's figures: the paper's kinds of plots of every scenario and period.

Tracking, control errors, efforts and the adaptive gains per joint (as many rows as the runs
have joints), with long series reduced to their min/max envelope so chattering stays visible.
matplotlib is used through its Agg canvas only, so no display is needed and the global backend
is left alone.

This module never imports rclpy.
"""

import math
from pathlib import Path

import numpy as np

from aitsm_control.core import LAWS
from aitsm_control.trials.report_text import LABELS

__all__ = ['PLOT_POINTS', 'decimate_envelope', 'write_plots']

#: Points per plotted line after decimation (min/max envelope, so chattering stays visible).
PLOT_POINTS = 4000

_COLORS = {kind: law.color or None for kind, law in LAWS.items()}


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
    n_joints = np.shape(records[0].series['q'])[1]   # one row of plots per joint
    joints = range(n_joints)

    fig, axes = _figure(n_joints, 1, f'Tracking, {title}')
    for joint in joints:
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
        fig, axes = _figure(n_joints, 2, f'Control {kind_of_plot}, {title}', sharex='col')
        for joint in joints:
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
        fig, axes = _figure(n_joints, 2, f'Adaptive gains, {title}')
        for col, (key, ylabel) in enumerate((('k_hat', 'k_hat (1/s)'),
                                             ('rho3_hat', 'rho3_hat / A_hat (rad/s²)'))):
            for joint in joints:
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
