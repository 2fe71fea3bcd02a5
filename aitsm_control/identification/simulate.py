"""Short simulations of the flexible-joint model from measured states (output error).

A window starts at a measured sample with the state estimated from the data and runs the
plant's own RK4 kernel (:func:`aitsm_control.plant.dynamics.tick_batch`, eqs. (1)-(3))
driven by the measured torque, all windows of a data set at once as one batch of arms.
Its link angles are then compared with the measured ones: the output error.

The state at a window's start: ``q`` and ``dq`` from the zero-phase filtered position;
the cable deflection ``phi - q = tau_s / k_p`` with ``tau_s`` the link-side torque of the
rigid-arm model (the measured torque less the motor's inertia and damping terms), and its
rate from the rate of ``tau_s``. The sensor is left out: the simulated angle is the true
one, the measurement its quantized reading.

This module never imports rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from aitsm_control.plant import ArmParams
from aitsm_control.plant import dynamics as dyn

from .model import rigid_torque

__all__ = ['WindowSet', 'simulate_windows', 'window_states', 'model_vector']


@njit(cache=True)
def _simulate(x0, p, tau, starts, length, dt, nsub, out):
    nb = x0.shape[0]
    x = x0.copy()
    buf = np.zeros((nb, 1, 2))
    delay = np.zeros(nb, np.int64)
    lim = np.full((nb, 2), 1e12)        # the torque is the measured one, already clamped
    noise = np.zeros((nb, 2))
    res = np.zeros(nb)
    qm = np.zeros((nb, 2))
    dqm = np.zeros((nb, 2))
    eff = np.zeros((nb, 2))
    cmd = np.empty((nb, 2))
    for i in range(length):
        for b in range(nb):
            out[i, b, 0] = x[b, 0]
            out[i, b, 1] = x[b, 1]
            cmd[b, 0] = tau[starts[b] + i, 0]
            cmd[b, 1] = tau[starts[b] + i, 1]
        if dyn.tick_batch(x, 0, dt, nsub, cmd, buf, delay, lim, p, noise, res, qm, dqm,
                          eff) >= 0:
            return False
        for b in range(nb):
            for j in range(8):
                if not math.isfinite(x[b, j]) or abs(x[b, j]) > 1e6:
                    return False
    return True


def model_vector(p: ArmParams) -> np.ndarray:
    """The kernel's parameter vector of an arm file, without the sinusoidal disturbance.

    The disturbance's phase is unknown in recorded data; its constant part is kept.
    """
    v = dyn.params_vector(p)
    v[dyn.P_DA1] = v[dyn.P_DA2] = 0.0
    return v


class WindowSet:
    """Where the windows of a data set start and what they are compared with.

    Parameters
    ----------
    tau : (m, 2) ndarray [N m]
        Torque applied after each sample (the concatenation of the segments used).
    q_meas : (m, 2) ndarray [rad]
        Measured positions.
    q, dq, ddq : (m, 2) ndarray
        Filtered position and its derivatives (for the initial states).
    starts : (w,) int ndarray
        First sample of each window; ``starts + length <= m`` within one segment.
    length : int
        Samples per window.
    dt : float [s]
    """

    def __init__(self, tau, q_meas, q, dq, ddq, starts, length, dt):
        self.tau = np.ascontiguousarray(tau, dtype=float)
        self.q_meas = np.asarray(q_meas, dtype=float)
        self.q = np.asarray(q, dtype=float)
        self.dq = np.asarray(dq, dtype=float)
        self.ddq = np.asarray(ddq, dtype=float)
        self.starts = np.ascontiguousarray(starts, dtype=np.int64)
        self.length = int(length)
        self.dt = float(dt)
        idx = self.starts[None, :] + np.arange(self.length)[:, None]
        #: (length, w, 2) measured positions over the windows
        self.measured = self.q_meas[idx]

    def __len__(self):
        return int(self.starts.size)


def window_states(p: ArmParams, windows: WindowSet) -> np.ndarray:
    """Estimated plant states at the start of each window.

    Returns
    -------
    (w, 8) ndarray
        ``[q1, q2, dq1, dq2, phi1, phi2, dphi1, dphi2]``.
    """
    s = windows.starts
    # link-side torque tau_s at and just after each start (its rate by a difference)
    idx = np.concatenate([s, s + 1])
    q, dq, ddq = windows.q[idx], windows.dq[idx], windows.ddq[idx]
    im, dm = np.asarray(p.motor_inertia), np.asarray(p.motor_damping)
    tau_s = rigid_torque(p, q, dq, ddq) - im * ddq - dm * dq
    kp = np.asarray(p.cable_stiffness)
    w = s.size
    deflection = tau_s[:w] / kp
    rate = (tau_s[w:] - tau_s[:w]) / windows.dt / kp
    q0, dq0 = q[:w], dq[:w]
    return np.ascontiguousarray(np.concatenate([q0, dq0, q0 + deflection, dq0 + rate], axis=1))


def simulate_windows(p: ArmParams, windows: WindowSet, states=None, vector=None, out=None):
    """Simulate every window with the arm file's model.

    Parameters
    ----------
    p : ArmParams
    windows : WindowSet
    states : (w, 8) ndarray, optional
        Start states; default :func:`window_states`.
    vector : (NPAR,) ndarray, optional
        Kernel parameters; default :func:`model_vector` of ``p``.
    out : (length, w, 2) ndarray, optional
        Buffer for the result.

    Returns
    -------
    (length, w, 2) ndarray [rad] or None
        Link angles at the window's samples (the first row is the start state); None if the
        integration diverged (parameters far off).
    """
    if states is None:
        states = window_states(p, windows)
    if vector is None:
        vector = model_vector(p)
    w = len(windows)
    if out is None:
        out = np.empty((windows.length, w, 2))
    pv = np.ascontiguousarray(np.broadcast_to(vector, (w, vector.shape[0])))
    nsub = max(1, int(round(windows.dt / p.integration_dt)))
    ok = _simulate(np.ascontiguousarray(states), pv, windows.tau, windows.starts,
                   windows.length, windows.dt, nsub, out)
    return out if ok else None
