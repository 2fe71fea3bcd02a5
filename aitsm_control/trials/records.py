"""The record of one run: its metadata and its time series, wherever it came from.

A :class:`RunRecord` is what a run of the trial matrix produces (offline,
:mod:`aitsm_control.trials.offline` and :mod:`aitsm_control.simulation.closed_loop`) and what a
recorded bag is read back into (:mod:`aitsm_control.trials.bag_runs`); the reports
(:mod:`aitsm_control.trials.report`) take nothing else. Plain data, no rendering here.

This module never imports rclpy.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ['RunRecord']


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
