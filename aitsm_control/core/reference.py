"""The paper's sinusoidal reference trajectory (Section IV-B; amplitude: docs/results.md)."""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _sample_scalar(t, offset, amplitude, omega):
    # One time: a (3, n) array of qd, dqd, ddqd, without numpy's per-call overhead (the
    # controller samples once per tick; the numpy form costs some 4 us on 2 joints).
    n = offset.shape[0]
    out = np.empty((3, n))
    for j in range(n):
        w = omega[j]
        s = math.sin(t * w)
        a = amplitude[j]
        out[0, j] = offset[j] + a * s
        out[1, j] = a * w * math.cos(t * w)
        out[2, j] = -a * w * w * s
    return out


class SinusoidReference:
    """``qd_i(t) = offset_i + amplitude_i * sin(2*pi*t / period_i)`` and its derivatives.

    Parameters
    ----------
    amplitude : (n,) array_like [rad]
    period : float or (n,) array_like [s]
        Positive.
    offset : (n,) array_like [rad], optional
        Default 0.

    Examples
    --------
    >>> ref = SinusoidReference([0.5, 0.5], 40.0)
    >>> qd, dqd, ddqd = ref.sample(10.0)   # a quarter period: qd = amplitude
    """

    def __init__(self, amplitude, period, offset=None):
        self.amplitude = np.atleast_1d(np.asarray(amplitude, dtype=float))
        n = self.amplitude.shape[0]
        self.period = np.broadcast_to(np.asarray(period, dtype=float), (n,)).copy()
        self.offset = (np.zeros(n) if offset is None
                       else np.broadcast_to(np.asarray(offset, dtype=float), (n,)).copy())
        for name in ('amplitude', 'period', 'offset'):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f'reference {name} = {getattr(self, name).tolist()!r}: '
                                 'must be finite')
        if np.any(self.period <= 0.0):
            raise ValueError(f'reference period = {self.period.tolist()!r}: must be > 0 [s]')
        self._omega = 2.0 * np.pi / self.period
        self.sample(0.0)  # compile (or load from numba's cache) the scalar form now

    def sample(self, t):
        """Reference at time ``t``.

        Parameters
        ----------
        t : float or (m,) ndarray [s]

        Returns
        -------
        qd, dqd, ddqd : (n,) or (m, n) ndarray [rad, rad/s, rad/s^2]
        """
        if isinstance(t, float):
            out = _sample_scalar(t, self.offset, self.amplitude, self._omega)
            return out[0], out[1], out[2]
        t = np.asarray(t, dtype=float)
        phase = np.multiply.outer(t, self._omega)
        sin, cos = np.sin(phase), np.cos(phase)
        qd = self.offset + self.amplitude * sin
        dqd = self.amplitude * self._omega * cos
        ddqd = -self.amplitude * self._omega ** 2 * sin
        return qd, dqd, ddqd
