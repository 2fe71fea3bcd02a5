"""Element-wise functions of the paper's notation, and the first-order low-pass filter."""

import math

import numpy as np


def sig(x, p):
    """Signed power ``sig(x)^p = |x|^p * sign(x)`` (notation below eq. 6).

    Parameters
    ----------
    x : (n,) ndarray or float
    p : float or (n,) ndarray
        Exponent, ``p > 0``.

    Returns
    -------
    (n,) ndarray
        Same shape as ``x``; ``sig(0)^p = 0``.
    """
    return np.copysign(np.abs(x) ** p, x)


def sat(x):
    """Unit saturation ``clip(x, -1, 1)``, the boundary-layer stand-in for ``sgn`` (eq. 7)."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


def lowpass_coefficient(cutoff_hz, dt):
    """Smoothing factor of the discrete first-order low-pass ``y += a*(x - y)``.

    Parameters
    ----------
    cutoff_hz : float
        Cutoff frequency [Hz]; 0 turns the filter off (``a = 1``, so ``y = x``).
    dt : float
        Sample period [s].

    Returns
    -------
    float
        ``a = dt / (dt + 1/(2*pi*fc))`` in (0, 1], or 1.0 when ``cutoff_hz == 0``.
    """
    if cutoff_hz == 0.0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
