"""Timing of a fixed-rate loop: periods, jitter, late and missed ticks, percentiles.

ROS-free. The controller node records every tick in a :class:`TickStats` (no allocation
per tick) and publishes :meth:`TickStats.window_summary` on ``diagnostics`` about once a
second; ``bench/realtime_loop.py`` runs :func:`summarize` over a whole recording.

Definitions (all in seconds unless the key ends in ``_us``):

- *period*: time between the starts of two consecutive ticks, measured with
  ``time.perf_counter`` at the start of each tick callback;
- *jitter*: ``|period - nominal|``;
- *late tick*: ``period - nominal > late_threshold`` (0.5 ms by default);
- *missed ticks* of one period: ``max(0, round(period / nominal) - 1)``, the number of
  whole periods in which no tick ran;
- *percentile*: linear interpolation between the closest ranks (numpy's default method,
  type 7 of Hyndman and Fan): ``p`` of ``m`` sorted values ``x[0..m-1]`` is
  ``x[i] + (h - i) * (x[i+1] - x[i])`` with ``h = (m - 1) * p / 100``, ``i = floor(h)``.
"""

import math

import numpy as np

#: A tick whose period exceeds the nominal one by more than this is late [s].
LATE_THRESHOLD_S = 0.5e-3
#: Ticks kept by :class:`TickStats` for its window statistics (1 s at 1 kHz).
DEFAULT_WINDOW = 1000

__all__ = [
    'DEFAULT_WINDOW',
    'LATE_THRESHOLD_S',
    'TickStats',
    'missed_samples',
    'missed_ticks',
    'percentile',
    'summarize',
]


def percentile(values, p):
    """The ``p``-th percentile (0..100) of ``values``, linear interpolation; NaN if empty."""
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size == 0:
        return math.nan
    if not 0.0 <= p <= 100.0:
        raise ValueError(f'percentile {p!r} outside [0, 100]')
    return float(np.percentile(arr, p))


def missed_ticks(period, nominal):
    """Whole periods without a tick within one measured ``period``: ``round(period/nominal)-1``.

    >>> missed_ticks(0.001, 0.001), missed_ticks(0.0016, 0.001), missed_ticks(0.0031, 0.001)
    (0, 1, 2)
    """
    return max(0, int(round(period / nominal)) - 1)


def missed_samples(stamp_ns, previous_stamp_ns, period_ns, steps=1):
    """Sample periods the law has not stepped through, from the stamps of two samples.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` of the new sample [ns].
    previous_stamp_ns : int
        Stamp of the previous sample the law used [ns].
    period_ns : int
        Nominal sample period [ns].
    steps : int, optional
        Law steps taken with the previous sample (1; 2 if a tick found no new sample and
        stepped with it again): each one already advanced the law by a period.

    Returns
    -------
    int
        ``max(0, round((stamp - previous) / period) - steps)`` when both stamps are set
        (> 0) and the new one is later; 0 otherwise (first sample, the same sample again,
        a stamp that went back, or a driver that does not stamp).

    >>> missed_samples(3_000_000, 1_000_000, 1_000_000)  # one sample in between
    1
    >>> missed_samples(3_000_000, 1_000_000, 1_000_000, steps=2)  # a stale tick filled it
    0
    >>> missed_samples(1_000_000, 1_000_000, 1_000_000)  # the same sample again
    0
    """
    if stamp_ns <= 0 or previous_stamp_ns <= 0 or stamp_ns <= previous_stamp_ns:
        return 0
    return max(0, int(round((stamp_ns - previous_stamp_ns) / period_ns)) - int(steps))


def summarize(periods, computes, nominal, late_threshold=LATE_THRESHOLD_S):
    """Statistics of a run of ticks.

    Parameters
    ----------
    periods : array_like [s]
        Measured periods (a tick's period is the time since the previous tick started;
        leave out the first tick, which has none).
    computes : array_like [s]
        Compute time per tick (any length; may be empty).
    nominal : float
        Nominal period [s].
    late_threshold : float, optional
        [s], default :data:`LATE_THRESHOLD_S`.

    Returns
    -------
    dict
        ``ticks``; ``rate_hz`` (ticks per second over the summed periods);
        ``jitter_p50_us``, ``jitter_p99_us``, ``jitter_p999_us``, ``jitter_max_us``;
        ``late_ticks``, ``late_fraction``; ``missed_ticks``; ``period_max_us``;
        ``compute_p50_us``, ``compute_p99_us``, ``compute_max_us``. NaN where there are no
        values.
    """
    periods = np.asarray(periods, dtype=float).ravel()
    computes = np.asarray(computes, dtype=float).ravel()
    n = periods.size
    total = float(periods.sum()) if n else 0.0
    jitter = np.abs(periods - nominal)
    late = int(np.count_nonzero(periods - nominal > late_threshold)) if n else 0
    missed = int(np.maximum(np.rint(periods / nominal) - 1, 0).sum()) if n else 0
    us = 1e6
    return {
        'ticks': int(n),
        'rate_hz': n / total if total > 0 else math.nan,
        'jitter_p50_us': percentile(jitter, 50) * us,
        'jitter_p99_us': percentile(jitter, 99) * us,
        'jitter_p999_us': percentile(jitter, 99.9) * us,
        'jitter_max_us': float(jitter.max()) * us if n else math.nan,
        'late_ticks': late,
        'late_fraction': late / n if n else math.nan,
        'missed_ticks': missed,
        'period_max_us': float(periods.max()) * us if n else math.nan,
        'compute_p50_us': percentile(computes, 50) * us,
        'compute_p99_us': percentile(computes, 99) * us,
        'compute_max_us': float(computes.max()) * us if computes.size else math.nan,
    }


class TickStats:
    """Per-tick timing of a running loop: totals since start and a rolling window.

    :meth:`record_period` (at the start of a tick) and :meth:`record_work` (at its end)
    only write into preallocated arrays; :meth:`window_summary` (about once a second, off
    the hot path) computes percentiles over the last ``window`` ticks.

    Parameters
    ----------
    nominal : float
        Nominal period [s].
    window : int, optional
        Ticks kept for the window statistics, default :data:`DEFAULT_WINDOW`.
    late_threshold : float, optional
        [s], default :data:`LATE_THRESHOLD_S`.

    Attributes
    ----------
    ticks, late_ticks, missed_ticks : int
        Totals of the recorded periods since construction (or :meth:`clear_totals`).
    """

    def __init__(self, nominal, window=DEFAULT_WINDOW, late_threshold=LATE_THRESHOLD_S):
        if not nominal > 0:
            raise ValueError(f'nominal period {nominal!r} must be > 0')
        if int(window) < 1:
            raise ValueError(f'window {window!r} must be >= 1')
        size = int(window)
        self.nominal = float(nominal)
        self.late_threshold = float(late_threshold)
        self._late_limit = self.nominal + self.late_threshold
        self._missed_limit = 1.5 * self.nominal
        self._periods = _Ring(size)
        self._computes = _Ring(size)
        self._busy = _Ring(size)
        self.ticks = 0
        self.late_ticks = 0
        self.missed_ticks = 0

    def record_period(self, period):
        """Record the period of a tick [s] (time since the previous tick started); return
        whether it was late."""
        self._periods.add(period)
        self.ticks += 1
        if period >= self._missed_limit:
            self.missed_ticks += int(round(period / self.nominal)) - 1
        if period > self._late_limit:
            self.late_ticks += 1
            return True
        return False

    def record_work(self, compute, busy):
        """Record a tick's compute time (the law) and busy time (the whole tick) [s]."""
        self._computes.add(compute)
        self._busy.add(busy)

    def record(self, period, compute, busy=0.0):
        """:meth:`record_period` and :meth:`record_work` at once; returns whether late."""
        self.record_work(compute, busy)
        return self.record_period(period)

    def clear_totals(self):
        """Zero the totals (the window is kept)."""
        self.ticks = self.late_ticks = self.missed_ticks = 0

    def window(self):
        """The periods, compute and busy times in the window, oldest first (copies)."""
        return self._periods.values(), self._computes.values(), self._busy.values()

    def window_summary(self):
        """:func:`summarize` over the window, plus ``busy_p50_us``, ``busy_p99_us`` (the
        whole tick) and the totals ``total_ticks``, ``total_late_ticks``,
        ``total_missed_ticks``."""
        periods, computes, busy = self.window()
        out = summarize(periods, computes, self.nominal, self.late_threshold)
        out['busy_p50_us'] = percentile(busy, 50) * 1e6
        out['busy_p99_us'] = percentile(busy, 99) * 1e6
        out['total_ticks'] = self.ticks
        out['total_late_ticks'] = self.late_ticks
        out['total_missed_ticks'] = self.missed_ticks
        return out


class _Ring:
    """The last ``size`` floats added, in a preallocated array."""

    __slots__ = ('_data', '_next', '_filled')

    def __init__(self, size):
        self._data = np.zeros(size)
        self._next = 0
        self._filled = 0

    def add(self, value):
        i = self._next
        self._data[i] = value
        i += 1
        size = self._data.shape[0]
        self._next = 0 if i == size else i
        if self._filled < size:
            self._filled += 1

    def values(self):
        if self._filled < self._data.shape[0]:
            return self._data[:self._filled].copy()
        return np.roll(self._data, -self._next)
