"""Numba kernels of the flexible-joint (Spong) 2-link arm, Wang et al. (2018) eqs. (1)-(3).

Model (vertical plane, gravity along -y, q1 from the horizontal, q2 relative to link 1)::

    I ddphi + d_m dphi = tau - tau_s                                  (1)
    M(q) ddq + C(q, dq) dq + g(q) + f(dq) = tau_s - tau_d             (2)
    tau_s = k_p (phi - q) + k_d (dphi - dq)                           (3)

(The paper prints the damping term of (3) as ``k_d (phi - dq)``; the rate difference
``dphi - dq`` is what is meant and what is used here.) A point payload m_p sits at the end
of link 2. Friction ``f = f_c tanh(dq / v_s) + f_v dq``; disturbance
``tau_d = d_0 + A sin(2 pi f t)`` per joint.

State vector x (8,): ``[q1, q2, dq1, dq2, phi1, phi2, dphi1, dphi2]`` [rad, rad/s].
Parameter vector p (NPAR,): see the ``P_*`` indices and `params_vector`.

Everything here is pure numpy + numba; no rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .params import ArmParams

__all__ = [
    'NPAR',
    'params_vector',
    'mass_matrix',
    'coriolis_vector',
    'gravity_vector',
    'friction_vector',
    'state_derivative',
    'energy',
    'tick_batch',
    'measure_batch',
]

# Parameter-vector indices (module-level ints are compile-time constants for numba).
P_L1, P_L2, P_LC1, P_LC2, P_M1, P_M2, P_I1, P_I2 = 0, 1, 2, 3, 4, 5, 6, 7
P_IM1, P_IM2, P_DM1, P_DM2, P_KP1, P_KP2, P_KD1, P_KD2 = 8, 9, 10, 11, 12, 13, 14, 15
P_FC1, P_FC2, P_FV1, P_FV2, P_VS, P_G, P_MP = 16, 17, 18, 19, 20, 21, 22
P_D01, P_D02, P_DA1, P_DA2, P_DW1, P_DW2 = 23, 24, 25, 26, 27, 28
NPAR = 29


def params_vector(p: ArmParams) -> np.ndarray:
    """Pack the physical parameters of `p` into the kernels' parameter vector.

    Parameters
    ----------
    p : ArmParams

    Returns
    -------
    (NPAR,) ndarray
        SI units; disturbance frequencies converted to angular frequency [rad/s].
    """
    v = np.empty(NPAR)
    v[P_L1], v[P_L2] = p.link_lengths
    v[P_LC1], v[P_LC2] = p.link_com
    v[P_M1], v[P_M2] = p.link_masses
    v[P_I1], v[P_I2] = p.link_inertias
    v[P_IM1], v[P_IM2] = p.motor_inertia
    v[P_DM1], v[P_DM2] = p.motor_damping
    v[P_KP1], v[P_KP2] = p.cable_stiffness
    v[P_KD1], v[P_KD2] = p.cable_damping
    v[P_FC1], v[P_FC2] = p.coulomb_friction
    v[P_FV1], v[P_FV2] = p.viscous_friction
    v[P_VS] = p.friction_velocity_scale
    v[P_G] = p.gravity
    v[P_MP] = p.payload_kg
    v[P_D01], v[P_D02] = p.disturbance_torque
    v[P_DA1], v[P_DA2] = p.disturbance_amplitude
    v[P_DW1] = 2.0 * math.pi * p.disturbance_frequency_hz[0]
    v[P_DW2] = 2.0 * math.pi * p.disturbance_frequency_hz[1]
    return v


@njit(cache=True, inline='always')
def _mass_terms(q2, p):
    """Return (M11, M12, M22, hh) with hh = (m2 lc2 + m_p l2) l1."""
    l1, l2, lc1, lc2 = p[P_L1], p[P_L2], p[P_LC1], p[P_LC2]
    m1, m2, mp = p[P_M1], p[P_M2], p[P_MP]
    hh = (m2 * lc2 + mp * l2) * l1
    m22 = m2 * lc2 * lc2 + p[P_I2] + mp * l2 * l2
    c2 = math.cos(q2)
    m12 = m22 + hh * c2
    m11 = m1 * lc1 * lc1 + p[P_I1] + (m2 + mp) * l1 * l1 + m22 + 2.0 * hh * c2
    return m11, m12, m22, hh


@njit(cache=True, inline='always')
def _gravity_terms(q1, q2, p):
    """Return (g1, g2) [N m], the gradient of the potential energy (eq. (2))."""
    l1, l2, lc1, lc2 = p[P_L1], p[P_L2], p[P_LC1], p[P_LC2]
    m1, m2, mp, g = p[P_M1], p[P_M2], p[P_MP], p[P_G]
    a2 = (m2 * lc2 + mp * l2) * g
    c12 = math.cos(q1 + q2)
    g1 = (m1 * lc1 + (m2 + mp) * l1) * g * math.cos(q1) + a2 * c12
    return g1, a2 * c12


@njit(cache=True)
def mass_matrix(q, p):
    """Link inertia matrix M(q) of eq. (2), payload included.

    Parameters
    ----------
    q : (2,) ndarray [rad]
    p : (NPAR,) ndarray
        Parameter vector (`params_vector`).

    Returns
    -------
    (2, 2) ndarray [kg m^2]
    """
    m11, m12, m22, _ = _mass_terms(q[1], p)
    out = np.empty((2, 2))
    out[0, 0] = m11
    out[0, 1] = m12
    out[1, 0] = m12
    out[1, 1] = m22
    return out


@njit(cache=True)
def coriolis_vector(q, dq, p):
    """Coriolis/centrifugal torque C(q, dq) dq of eq. (2).

    Parameters
    ----------
    q, dq : (2,) ndarray [rad], [rad/s]
    p : (NPAR,) ndarray

    Returns
    -------
    (2,) ndarray [N m]
    """
    _, _, _, hh = _mass_terms(q[1], p)
    h = hh * math.sin(q[1])
    out = np.empty(2)
    out[0] = -h * (2.0 * dq[0] * dq[1] + dq[1] * dq[1])
    out[1] = h * dq[0] * dq[0]
    return out


@njit(cache=True)
def gravity_vector(q, p):
    """Gravity torque g(q) of eq. (2), payload included.

    Parameters
    ----------
    q : (2,) ndarray [rad]
    p : (NPAR,) ndarray

    Returns
    -------
    (2,) ndarray [N m]
    """
    g1, g2 = _gravity_terms(q[0], q[1], p)
    out = np.empty(2)
    out[0] = g1
    out[1] = g2
    return out


@njit(cache=True)
def friction_vector(dq, p):
    """Link friction f(dq) = f_c tanh(dq / v_s) + f_v dq of eq. (2).

    Parameters
    ----------
    dq : (2,) ndarray [rad/s]
    p : (NPAR,) ndarray

    Returns
    -------
    (2,) ndarray [N m]
    """
    out = np.empty(2)
    vs = p[P_VS]
    out[0] = p[P_FC1] * math.tanh(dq[0] / vs) + p[P_FV1] * dq[0]
    out[1] = p[P_FC2] * math.tanh(dq[1] / vs) + p[P_FV2] * dq[1]
    return out


@njit(cache=True, inline='always')
def _rhs(x0, x1, x2, x3, x4, x5, x6, x7, t, p, u1, u2, out):
    """Write dx/dt of eqs. (1)-(3) into out (8,) for state (x0..x7), motor torque u."""
    m11, m12, m22, hh = _mass_terms(x1, p)
    h = hh * math.sin(x1)
    g1, g2 = _gravity_terms(x0, x1, p)
    vs = p[P_VS]
    # spring/cable torque, eq. (3)
    ts1 = p[P_KP1] * (x4 - x0) + p[P_KD1] * (x6 - x2)
    ts2 = p[P_KP2] * (x5 - x1) + p[P_KD2] * (x7 - x3)
    # disturbance tau_d and friction f; the sine only where it has an amplitude (adding
    # 0 * sin(...) would give the same bits, at the cost of two sines per evaluation)
    td1 = p[P_D01]
    if p[P_DA1] != 0.0:
        td1 += p[P_DA1] * math.sin(p[P_DW1] * t)
    td2 = p[P_D02]
    if p[P_DA2] != 0.0:
        td2 += p[P_DA2] * math.sin(p[P_DW2] * t)
    f1 = p[P_FC1] * math.tanh(x2 / vs) + p[P_FV1] * x2
    f2 = p[P_FC2] * math.tanh(x3 / vs) + p[P_FV2] * x3
    # link side, eq. (2): M ddq = tau_s - tau_d - C dq - g - f
    r1 = ts1 - td1 + h * (2.0 * x2 * x3 + x3 * x3) - g1 - f1
    r2 = ts2 - td2 - h * x2 * x2 - g2 - f2
    inv_det = 1.0 / (m11 * m22 - m12 * m12)
    out[0] = x2
    out[1] = x3
    out[2] = (m22 * r1 - m12 * r2) * inv_det
    out[3] = (m11 * r2 - m12 * r1) * inv_det
    # motor side, eq. (1): I ddphi = tau - tau_s - d_m dphi
    out[4] = x6
    out[5] = x7
    out[6] = (u1 - p[P_DM1] * x6 - ts1) / p[P_IM1]
    out[7] = (u2 - p[P_DM2] * x7 - ts2) / p[P_IM2]


@njit(cache=True)
def state_derivative(x, t, p, u):
    """dx/dt of eqs. (1)-(3).

    Parameters
    ----------
    x : (8,) ndarray
        ``[q1, q2, dq1, dq2, phi1, phi2, dphi1, dphi2]`` [rad, rad/s].
    t : float [s]
        Time (for the sinusoidal disturbance).
    p : (NPAR,) ndarray
    u : (2,) ndarray [N m]
        Motor torque tau (already clamped / delayed).

    Returns
    -------
    (8,) ndarray
    """
    out = np.empty(8)
    _rhs(x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], t, p, u[0], u[1], out)
    return out


@njit(cache=True)
def energy(x, p):
    """Total mechanical energy [J]: link + motor kinetic, gravity and cable potential.

    Parameters
    ----------
    x : (8,) ndarray
    p : (NPAR,) ndarray

    Returns
    -------
    float [J]
    """
    m11, m12, m22, _ = _mass_terms(x[1], p)
    dq1, dq2 = x[2], x[3]
    ke = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
    ke += 0.5 * (p[P_IM1] * x[6] * x[6] + p[P_IM2] * x[7] * x[7])
    l1, l2, lc1, lc2 = p[P_L1], p[P_L2], p[P_LC1], p[P_LC2]
    m1, m2, mp, g = p[P_M1], p[P_M2], p[P_MP], p[P_G]
    pe = g * ((m1 * lc1 + (m2 + mp) * l1) * math.sin(x[0])
              + (m2 * lc2 + mp * l2) * math.sin(x[0] + x[1]))
    e1 = x[4] - x[0]
    e2 = x[5] - x[1]
    pe += 0.5 * (p[P_KP1] * e1 * e1 + p[P_KP2] * e2 * e2)
    return ke + pe


@njit(cache=True)
def measure_batch(x, noise, res, qm, dqm, dt, first):
    """Encoder model: quantize (true q + noise) and finite-difference it.

    Parameters
    ----------
    x : (B, 8) ndarray
        True states.
    noise : (B, 2) ndarray [rad]
        Noise sample added to q before quantization (zeros when off).
    res : (B,) ndarray [rad]
        Quantization step; 0 = off.
    qm, dqm : (B, 2) ndarray [rad], [rad/s]
        Measured position / velocity, updated in place. ``dqm = (qm_new - qm_old) / dt``,
        or 0 if `first`.
    dt : float [s]
    first : bool
        True right after a reset.
    """
    for b in range(x.shape[0]):
        r = res[b]
        for j in range(2):
            v = x[b, j] + noise[b, j]
            if r > 0.0:
                v = math.floor(v / r + 0.5) * r
            if first:
                dqm[b, j] = 0.0
            else:
                dqm[b, j] = (v - qm[b, j]) / dt
            qm[b, j] = v


# error_model='numpy': no division-by-zero checks in the hot loop (the parameters are
# validated positive); the arithmetic, and so every result, is unchanged.
@njit(cache=True, error_model='numpy')
def tick_batch(x, tick, dt, nsub, cmd, buf, delay, lim, p, noise, res, qm, dqm, eff):
    """One control tick for B arms: clamp, delay, RK4-integrate, measure.

    Parameters
    ----------
    x : (B, 8) ndarray
        States, advanced in place by dt with `nsub` RK4 substeps (torque held).
    tick : int
        Index of this tick (t = tick * dt at its start).
    dt : float [s]
        Control period.
    nsub : int
        RK4 substeps per tick.
    cmd : (B, 2) ndarray [N m]
        Commanded motor torques.
    buf : (B, L, 2) ndarray [N m]
        Delay ring buffer, L > max(delay).
    delay : (B,) int64 ndarray
        Actuation delay [ticks].
    lim : (B, 2) ndarray [N m]
        Effort limits (symmetric clamp).
    p : (B, NPAR) ndarray
    noise : (B, 2) ndarray [rad]
        Position-noise samples for the measurement at the end of the tick.
    res : (B,) ndarray [rad]
    qm, dqm : (B, 2) ndarray
        Measurements, updated in place.
    eff : (B, 2) ndarray [N m]
        Out: torque actually applied during this tick.

    Returns
    -------
    int
        -1 on success; otherwise the index of the first arm whose command is not finite
        (then nothing was changed).
    """
    nb = x.shape[0]
    for b in range(nb):
        if not (math.isfinite(cmd[b, 0]) and math.isfinite(cmd[b, 1])):
            return b
    h = dt / nsub
    t0 = tick * dt
    nbuf = buf.shape[1]
    k1 = np.empty(8)
    k2 = np.empty(8)
    k3 = np.empty(8)
    k4 = np.empty(8)
    for b in range(nb):
        # clamp, push into the delay line, pop the command from `delay` ticks ago
        slot_in = (tick + delay[b]) % nbuf
        for j in range(2):
            c = cmd[b, j]
            if c > lim[b, j]:
                c = lim[b, j]
            elif c < -lim[b, j]:
                c = -lim[b, j]
            buf[b, slot_in, j] = c
        slot_out = tick % nbuf
        u1 = buf[b, slot_out, 0]
        u2 = buf[b, slot_out, 1]
        eff[b, 0] = u1
        eff[b, 1] = u2
        pb = p[b]
        s0, s1, s2, s3 = x[b, 0], x[b, 1], x[b, 2], x[b, 3]
        s4, s5, s6, s7 = x[b, 4], x[b, 5], x[b, 6], x[b, 7]
        for i in range(nsub):
            t = t0 + i * h
            _rhs(s0, s1, s2, s3, s4, s5, s6, s7, t, pb, u1, u2, k1)
            a = 0.5 * h
            _rhs(s0 + a * k1[0], s1 + a * k1[1], s2 + a * k1[2], s3 + a * k1[3],
                 s4 + a * k1[4], s5 + a * k1[5], s6 + a * k1[6], s7 + a * k1[7],
                 t + a, pb, u1, u2, k2)
            _rhs(s0 + a * k2[0], s1 + a * k2[1], s2 + a * k2[2], s3 + a * k2[3],
                 s4 + a * k2[4], s5 + a * k2[5], s6 + a * k2[6], s7 + a * k2[7],
                 t + a, pb, u1, u2, k3)
            _rhs(s0 + h * k3[0], s1 + h * k3[1], s2 + h * k3[2], s3 + h * k3[3],
                 s4 + h * k3[4], s5 + h * k3[5], s6 + h * k3[6], s7 + h * k3[7],
                 t + h, pb, u1, u2, k4)
            w = h / 6.0
            s0 += w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            s1 += w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            s2 += w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            s3 += w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            s4 += w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            s5 += w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
            s6 += w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
            s7 += w * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7])
        x[b, 0], x[b, 1], x[b, 2], x[b, 3] = s0, s1, s2, s3
        x[b, 4], x[b, 5], x[b, 6], x[b, 7] = s4, s5, s6, s7
    measure_batch(x, noise, res, qm, dqm, dt, False)
    return -1
