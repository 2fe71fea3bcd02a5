"""How well an arm file predicts recorded data it was not fitted to.

Two predictions of held-out data, for the identified file and the starting one:

- **torque**: the rigid-arm torque of the file for the recorded motion (its regressor
  times its base parameters), against the measured torque, both through the fit's
  zero-phase filter (``fit_cutoff_hz``);
- **position**: the full flexible-joint model simulated over consecutive windows of
  ``horizon_s`` from the measured state, driven by the measured torque, against the
  measured position. Without feedback an open-loop simulation drifts; the error at a
  given horizon measures the model (a torque error ``e`` on an inertia ``M`` moves the
  arm by ``e h^2 / (2 M)`` in a horizon ``h``).

This module never imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import base_parameters, known_torque
from .simulate import WindowSet, simulate_windows

__all__ = ['Prediction', 'predict', 'DEFAULT_HORIZON_S']

#: Length of the open-loop position prediction windows [s].
DEFAULT_HORIZON_S = 0.5


@dataclass
class Prediction:
    """Predictions of one arm file on the validation data.

    Attributes
    ----------
    t : (k,) ndarray [s]
        Interior samples of the validation data.
    tau_measured, tau_predicted : (k, 2) ndarray [N m]
        Filtered measured and predicted torque.
    torque_rms_error : (2,) ndarray [N m]
    torque_rel_error : (2,) ndarray
        RMS error over the RMS of the measured torque.
    window_t : (h, w) ndarray [s]
        Times of the position windows.
    q_measured, q_predicted : (h, w, 2) ndarray [rad]
        None where the simulation diverged.
    position_rms_error : (2,) ndarray [rad]
        Over all windows (inf if a window diverged).
    horizon_s : float
    """

    t: np.ndarray
    tau_measured: np.ndarray
    tau_predicted: np.ndarray
    torque_rms_error: np.ndarray
    torque_rel_error: np.ndarray
    window_t: np.ndarray
    q_measured: np.ndarray
    q_predicted: np.ndarray | None
    position_rms_error: np.ndarray
    horizon_s: float


def _windows(prep, horizon_s):
    length = int(round(horizon_s / prep.dt))
    starts = []
    for seg in np.unique(prep.segment):
        idx = np.flatnonzero((prep.segment == seg) & prep.interior)
        if idx.size < length + 2:
            continue
        starts.extend(range(idx[0], idx[-1] - length - 1, length))
    if not starts:
        return None
    return WindowSet(prep.tau, prep.q_meas, prep.q, prep.dq, prep.ddq, np.array(starts), length,
                     prep.dt)


def predict(p, prep, horizon_s=DEFAULT_HORIZON_S):
    """Predict the validation data with an arm file.

    Parameters
    ----------
    p : ArmParams
    prep : Prepared
        Validation data (:func:`aitsm_control.identification.fit.prepare_segments`); its
        Coulomb columns are rebuilt for the file's velocity scale.
    horizon_s : float [s]

    Returns
    -------
    Prediction
    """
    prep = prep.with_velocity_scale(p.friction_velocity_scale)
    rows = np.flatnonzero(prep.interior)
    measured = prep.tau_f[rows]
    predicted = prep.y_f[rows] @ base_parameters(p) + known_torque(p, rows.size)
    err = np.sqrt(np.mean(np.square(predicted - measured), axis=0))
    scale = np.sqrt(np.mean(np.square(measured), axis=0))
    windows = _windows(prep, horizon_s)
    if windows is None:
        empty = np.empty((0, 0))
        return Prediction(prep.t[rows], measured, predicted, err, err / scale, empty,
                          np.empty((0, 0, 2)), None, np.full(2, np.nan), horizon_s)
    sim = simulate_windows(p, windows)
    times = prep.t[windows.starts[None, :] + np.arange(windows.length)[:, None]]
    if sim is None:
        pos = np.full(2, np.inf)
    else:
        pos = np.sqrt(np.mean(np.square(sim - windows.measured), axis=(0, 1)))
    return Prediction(prep.t[rows], measured, predicted, err, err / scale, times,
                      windows.measured, sim, pos, horizon_s)
