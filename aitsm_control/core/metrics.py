"""The paper's tracking metrics (Tables 1-3) and the package's chattering metrics.

Why the metrics beyond RMSE and MAXE: docs/results.md, "Metrics beyond the paper's".

Every function takes time series with time along axis 0 and joints along axis 1.
"""

import numpy as np


def window_mask(t, start, stop):
    """Boolean mask of ``start <= t < stop``.

    Parameters
    ----------
    t : (m,) ndarray [s]
    start, stop : float [s]

    Raises
    ------
    ValueError
        If no sample falls inside the window.
    """
    t = np.asarray(t, dtype=float)
    mask = (t >= start) & (t < stop)
    if not np.any(mask):
        raise ValueError(f'no samples in the window [{start:g}, {stop:g}) s '
                         f'(data spans [{t.min():g}, {t.max():g}] s)')
    return mask


def rmse_deg(error):
    """Root-mean-square error per joint [deg] of an error series ``(m, n)`` in [rad]."""
    return np.degrees(np.sqrt(np.mean(np.square(error), axis=0)))


def maxe_deg(error):
    """Maximum absolute error per joint [deg] of an error series ``(m, n)`` in [rad]."""
    return np.degrees(np.max(np.abs(error), axis=0))


def effort_rms(effort):
    """RMS of the effort per joint [N m] of a series ``(m, n)`` [N m]."""
    return np.sqrt(np.mean(np.square(effort), axis=0))


def chattering_index(effort):
    """RMS of the tick-to-tick change of effort per joint [N m].

    A smooth command sampled at 1 kHz changes little between ticks; a switching term that
    flips sign from tick to tick makes this index of the order of its amplitude.
    """
    effort = np.asarray(effort, dtype=float)
    if effort.shape[0] < 2:
        raise ValueError('chattering index needs at least two samples')
    return np.sqrt(np.mean(np.square(np.diff(effort, axis=0)), axis=0))


def trial_metrics(t, q, qd, effort, start, stop):
    """Every metric of one run over the window ``[start, stop)``.

    Parameters
    ----------
    t : (m,) ndarray [s]
    q, qd : (m, n) ndarray [rad]
        Measured and reference joint positions.
    effort : (m, n) ndarray [N m]
    start, stop : float [s]
        The paper uses the second period: ``start = T``, ``stop = 2*T``.

    Returns
    -------
    dict
        ``rmse_deg``, ``maxe_deg``, ``effort_rms``, ``chattering``: lists of n floats.
    """
    mask = window_mask(t, start, stop)
    error = np.asarray(qd, dtype=float)[mask] - np.asarray(q, dtype=float)[mask]
    effort = np.asarray(effort, dtype=float)[mask]
    return {
        'rmse_deg': rmse_deg(error).tolist(),
        'maxe_deg': maxe_deg(error).tolist(),
        'effort_rms': effort_rms(effort).tolist(),
        'chattering': chattering_index(effort).tolist(),
    }
