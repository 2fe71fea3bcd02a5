"""The ``results.json`` of a trial: each run's metrics, computed from its series.

:func:`summarize_run` turns one :class:`~aitsm_control.trials.records.RunRecord` into its
entry, :func:`build_results` makes the whole file's content. Every number is computed here
from the series with :func:`aitsm_control.core.trial_metrics` and plain reductions; the only
numbers typed in are the paper's, in :data:`PAPER_RESULTS`.

This module never imports rclpy.
"""

import math

import numpy as np

from aitsm_control.core import trial_metrics

__all__ = ['LOST_TRACKING_AMPLITUDE_SHARE', 'LOST_TRACKING_SATURATION_SHARE', 'PAPER_RESULTS',
           'RECORDED_META', 'TABLE_PERIODS_S', 'build_results', 'find_run', 'summarize_run']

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

#: A run "lost tracking" on a joint if its MAXE exceeds this share of the amplitude ...
LOST_TRACKING_AMPLITUDE_SHARE = 0.5
#: ... or its command sat on the effort limit for more than this share of the window.
LOST_TRACKING_SATURATION_SHARE = 0.01

#: Keys of a run record's meta copied into its results.json entry when present.
RECORDED_META = ('mode', 'bag', 'namespace', 'sources', 'notes', 'timing', 'lockstep')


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


def find_run(runs, controller, scenario, period_s):
    """The first entry of ``runs`` with this controller, scenario and period, or None."""
    for run in runs:
        if (run['controller'] == controller and run['scenario'] == scenario
                and math.isclose(run['period_s'], period_s)):
            return run
    return None
