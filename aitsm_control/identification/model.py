"""What joint-side data can tell about the arm: the base parameters and their regressor.

The plant is the flexible-joint (Spong) model of ``aitsm_control.plant`` (Wang et al. 2018,
eqs. (1)-(3))::

    I ddphi + d_m dphi = tau - tau_s                               (1) motor side
    M(q) ddq + C(q, dq) dq + g(q) + f(dq) = tau_s                  (2) link side
    tau_s = k_p (phi - q) + k_d (dphi - dq)                        (3) cable

Only the link angle ``q`` and the motor torque ``tau`` are measured. Below the cable modes
(some 35-50 Hz on the simulated arm) the cable deflection ``phi - q`` is small and slow, and
(1) + (2) collapse to a rigid arm whose motors add their inertia and damping to the joints::

    tau = (M(q) + diag(I)) ddq + C(q, dq) dq + g(q) + f_c tanh(dq / v_s) + (f_v + d_m) dq

which is linear in nine *base parameters* (:data:`BASE_NAMES`), given the link lengths, the
payload and gravity:

======  ============================================  =========
name    combination                                   unit
======  ============================================  =========
ZZ1R    m1 lc1^2 + I1 + (m2 + m_p) l1^2 + I_m1        kg m^2
ZZ2     m2 lc2^2 + I2 + m_p l2^2                      kg m^2
MX1R    m1 lc1 + (m2 + m_p) l1                        kg m
MX2     m2 lc2 + m_p l2                               kg m
IM2     I_m2                                          kg m^2
FC1     f_c1                                          N m
FC2     f_c2                                          N m
FV1     f_v1 + d_m1                                   N m s/rad
FV2     f_v2 + d_m2                                   N m s/rad
======  ============================================  =========

(with ``M11 = ZZ1R - I_m1 + ZZ2 + 2 l1 MX2 cos q2``, ``M12 = ZZ2 + l1 MX2 cos q2``,
``M22 = ZZ2``, ``g1 = g (MX1R cos q1 + MX2 cos(q1 + q2))``, ``g2 = g MX2 cos(q1 + q2)``).
Each combination moves the joint torques in its own way, so a motion that excites them all
determines them all. The seven physical inertial values behind the first four (m1, lc1,
I1, I_m1, m2, lc2, I2) do not: any set with the same four combinations gives the same
torques for every motion. So does any split of a total viscous coefficient FV between the
link (f_v) and the motor (d_m), to first order.

This module never imports rclpy.
"""

from __future__ import annotations

import math

import numpy as np

from aitsm_control.plant import ArmParams

__all__ = [
    'BASE_NAMES',
    'BASE_UNITS',
    'BASE_TEXT',
    'base_parameters',
    'column_scales',
    'condition_number',
    'known_torque',
    'regressor',
    'rigid_torque',
]

#: The base parameters, in the order of the regressor's columns.
BASE_NAMES = ('ZZ1R', 'ZZ2', 'MX1R', 'MX2', 'IM2', 'FC1', 'FC2', 'FV1', 'FV2')

#: Unit of each base parameter.
BASE_UNITS = {
    'ZZ1R': 'kg m^2', 'ZZ2': 'kg m^2', 'MX1R': 'kg m', 'MX2': 'kg m', 'IM2': 'kg m^2',
    'FC1': 'N m', 'FC2': 'N m', 'FV1': 'N m s/rad', 'FV2': 'N m s/rad',
}

#: What each base parameter is, in terms of the simulator file's values.
BASE_TEXT = {
    'ZZ1R': 'm1 lc1^2 + I1 + (m2 + m_p) l1^2 + I_m1 (joint 1 inertia, motor included)',
    'ZZ2': 'm2 lc2^2 + I2 + m_p l2^2 (link 2 inertia about joint 2)',
    'MX1R': 'm1 lc1 + (m2 + m_p) l1 (first moment about joint 1)',
    'MX2': 'm2 lc2 + m_p l2 (first moment of link 2 about joint 2)',
    'IM2': 'I_m2 (joint 2 motor inertia)',
    'FC1': 'f_c1 (joint 1 Coulomb friction)',
    'FC2': 'f_c2 (joint 2 Coulomb friction)',
    'FV1': 'f_v1 + d_m1 (joint 1 viscous friction, link and motor)',
    'FV2': 'f_v2 + d_m2 (joint 2 viscous friction, link and motor)',
}


def base_parameters(p: ArmParams) -> np.ndarray:
    """The base parameters of an arm file.

    Parameters
    ----------
    p : ArmParams

    Returns
    -------
    (9,) ndarray
        In the order of :data:`BASE_NAMES`, units :data:`BASE_UNITS`.
    """
    l1, l2 = p.link_lengths
    lc1, lc2 = p.link_com
    m1, m2 = p.link_masses
    i1, i2 = p.link_inertias
    im1, im2 = p.motor_inertia
    mp = p.payload_kg
    return np.array([
        m1 * lc1 ** 2 + i1 + (m2 + mp) * l1 ** 2 + im1,
        m2 * lc2 ** 2 + i2 + mp * l2 ** 2,
        m1 * lc1 + (m2 + mp) * l1,
        m2 * lc2 + mp * l2,
        im2,
        p.coulomb_friction[0],
        p.coulomb_friction[1],
        p.viscous_friction[0] + p.motor_damping[0],
        p.viscous_friction[1] + p.motor_damping[1],
    ])


def regressor(q, dq, ddq, l1, gravity, velocity_scale):
    """The rigid-arm regressor: ``tau = regressor(q, dq, ddq) @ base_parameters``.

    Parameters
    ----------
    q, dq, ddq : (m, 2) ndarray [rad, rad/s, rad/s^2]
        Joint angles (q1 from the horizontal, q2 relative to link 1) and their derivatives.
    l1 : float [m]
        Length of link 1 (known: it is not identified).
    gravity : float [m/s^2]
    velocity_scale : float [rad/s]
        v_s of the Coulomb friction ``f_c tanh(dq / v_s)``.

    Returns
    -------
    (m, 2, 9) ndarray
        Row ``[k, j]`` maps the base parameters to joint j's torque at sample k [N m].
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    ddq = np.asarray(ddq, dtype=float)
    m = q.shape[0]
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    a1, a2 = ddq[:, 0], ddq[:, 1]
    v1, v2 = dq[:, 0], dq[:, 1]
    y = np.zeros((m, 2, len(BASE_NAMES)))
    # joint 1
    y[:, 0, 0] = a1
    y[:, 0, 1] = a1 + a2
    y[:, 0, 2] = gravity * c1
    y[:, 0, 3] = l1 * (c2 * (2.0 * a1 + a2) - s2 * (2.0 * v1 * v2 + v2 * v2)) + gravity * c12
    y[:, 0, 5] = np.tanh(v1 / velocity_scale)
    y[:, 0, 7] = v1
    # joint 2
    y[:, 1, 1] = a1 + a2
    y[:, 1, 3] = l1 * (c2 * a1 + s2 * v1 * v1) + gravity * c12
    y[:, 1, 4] = a2
    y[:, 1, 6] = np.tanh(v2 / velocity_scale)
    y[:, 1, 8] = v2
    return y


def known_torque(p: ArmParams, m: int) -> np.ndarray:
    """Torque of the terms an arm file fixes and the regressor leaves out.

    The constant disturbance torque ``tau_d`` of eq. (2) acts against the drive: the drive
    supplies it on top of the rigid-arm torque.

    Parameters
    ----------
    p : ArmParams
    m : int
        Number of samples.

    Returns
    -------
    (m, 2) ndarray [N m]
    """
    return np.broadcast_to(np.asarray(p.disturbance_torque, dtype=float), (m, 2)).copy()


def rigid_torque(p: ArmParams, q, dq, ddq) -> np.ndarray:
    """Joint torques of the rigid-arm approximation of an arm file.

    Parameters
    ----------
    p : ArmParams
    q, dq, ddq : (m, 2) ndarray [rad, rad/s, rad/s^2]

    Returns
    -------
    (m, 2) ndarray [N m]
    """
    y = regressor(q, dq, ddq, p.link_lengths[0], p.gravity, p.friction_velocity_scale)
    return y @ base_parameters(p) + known_torque(p, len(q))


def column_scales(y: np.ndarray) -> np.ndarray:
    """RMS of each regressor column over samples and joints (1 where a column is all 0).

    Parameters
    ----------
    y : (m, 2, k) ndarray

    Returns
    -------
    (k,) ndarray
    """
    scale = np.sqrt(np.mean(np.square(y), axis=(0, 1)))
    return np.where(scale > 0.0, scale, 1.0)


def condition_number(y: np.ndarray) -> float:
    """Condition number of the stacked regressor with its columns scaled to unit RMS.

    The figure of merit of an excitation (Swevers et al. 1997): the lower, the more evenly
    every base parameter is excited.

    Parameters
    ----------
    y : (m, 2, k) ndarray

    Returns
    -------
    float
        ``inf`` if a column is all zero or two are dependent.
    """
    a = (y / column_scales(y)).reshape(-1, y.shape[-1])
    if not np.all(np.any(a != 0.0, axis=0)):
        return math.inf
    s = np.linalg.svd(a, compute_uv=False)
    # Below this ratio the smallest singular value is round-off: the columns are dependent.
    return float(s[0] / s[-1]) if s[-1] > 1e-12 * s[0] else math.inf
