"""Trial results: ``results.json``, ``report.md`` and plots from recorded runs.

The input is a list of :class:`~aitsm_control.trials.records.RunRecord`: a metadata dict and
numpy time series, nothing else, so the same code reports offline runs
(:mod:`aitsm_control.trials.offline`) and runs read back from rosbag2 files. Three steps,
each in a module of its own and usable one by one:

- :func:`~aitsm_control.trials.results.summarize_run` (:mod:`.results`): one record into the
  ``results.json`` entry of the run, every number computed from the series;
- :func:`~aitsm_control.trials.report_text.render_markdown` (:mod:`.report_text`): a results
  dict (or a loaded ``results.json``) into the text of ``report.md``;
- :func:`~aitsm_control.trials.report_plots.write_plots` (:mod:`.report_plots`): the paper's
  kinds of figures per scenario and period.

:func:`write_report` does all three into one directory; the names of the three modules are
re-exported here.

This module never imports rclpy.
"""

import json
from pathlib import Path

from aitsm_control.trials.records import RunRecord
from aitsm_control.trials.report_plots import PLOT_POINTS, decimate_envelope, write_plots
from aitsm_control.trials.report_text import (
    LABELS,
    MISSING,
    paper_tables_markdown,
    render_markdown,
    run_timing_lines,
)
from aitsm_control.trials.results import (
    LOST_TRACKING_AMPLITUDE_SHARE,
    LOST_TRACKING_SATURATION_SHARE,
    PAPER_RESULTS,
    RECORDED_META,
    TABLE_PERIODS_S,
    build_results,
    find_run,
    summarize_run,
)

__all__ = [
    'LABELS', 'LOST_TRACKING_AMPLITUDE_SHARE', 'LOST_TRACKING_SATURATION_SHARE', 'MISSING',
    'PAPER_RESULTS', 'PLOT_POINTS', 'RECORDED_META', 'TABLE_PERIODS_S', 'RunRecord',
    'build_results', 'decimate_envelope', 'find_run', 'paper_tables_markdown',
    'render_markdown', 'run_timing_lines', 'summarize_run', 'write_plots', 'write_report',
]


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
