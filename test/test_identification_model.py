"""The base parameters and the rigid-arm regressor of identification (model.py)."""

import math

import numpy as np
import pytest

from aitsm_control.identification.model import (
    BASE_NAMES,
    base_parameters,
    column_scales,
    condition_number,
    regressor,
    rigid_torque,
)
from aitsm_control.plant import ArmParams
from aitsm_control.plant import dynamics as dyn

ARM = ArmParams(payload_kg=0.3, link_masses=(2.9, 1.1), link_com=(0.16, 0.13),
                motor_inertia=(0.04, 0.02), motor_damping=(0.25, 0.15),
                coulomb_friction=(0.35, 0.12), viscous_friction=(0.11, 0.06),
                disturbance_torque=(0.2, -0.1))


def test_regressor_times_base_parameters_is_the_plants_rigid_torque():
    # tau = (M(q) + diag(I_m)) ddq + C(q, dq) dq + g(q) + f(dq) + d_m dq + tau_d, from the
    # plant's own kernels, at random states.
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (50, 2))
    dq = rng.uniform(-3, 3, (50, 2))
    ddq = rng.uniform(-20, 20, (50, 2))
    p = dyn.params_vector(ARM)
    expected = np.empty((50, 2))
    for k in range(50):
        expected[k] = (dyn.mass_matrix(q[k], p) @ ddq[k] + np.array(ARM.motor_inertia) * ddq[k]
                       + dyn.coriolis_vector(q[k], dq[k], p) + dyn.gravity_vector(q[k], p)
                       + dyn.friction_vector(dq[k], p) + np.array(ARM.motor_damping) * dq[k]
                       + np.array(ARM.disturbance_torque))
    np.testing.assert_allclose(rigid_torque(ARM, q, dq, ddq), expected, rtol=1e-12, atol=1e-12)


def test_base_parameters_by_hand():
    p = ArmParams()  # shipped: l = (0.35, 0.3), lc = (0.175, 0.15), m = (2.5, 1.2)
    zz1r = 2.5 * 0.175 ** 2 + 0.0255 + 1.2 * 0.35 ** 2 + 0.033
    expected = [zz1r, 1.2 * 0.15 ** 2 + 0.009, 2.5 * 0.175 + 1.2 * 0.35, 1.2 * 0.15, 0.033,
                0.3, 0.15, 0.1 + 0.3, 0.05 + 0.3]
    np.testing.assert_allclose(base_parameters(p), expected, rtol=1e-15)
    assert len(BASE_NAMES) == 9


def test_at_rest_horizontal_the_torque_is_the_gravity_by_hand():
    p = ArmParams(coulomb_friction=(0.0, 0.0))
    tau = rigid_torque(p, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))[0]
    g = 9.81
    np.testing.assert_allclose(tau, [g * (2.5 * 0.175 + 1.2 * 0.35 + 1.2 * 0.15),
                                     g * 1.2 * 0.15], rtol=1e-14)


def test_physical_sets_with_the_same_base_parameters_give_the_same_torque():
    # What joint data cannot tell apart: move mass between m2 and its centre of mass
    # keeping m2 lc2 and m2 lc2^2 + I2, and share joint 1's inertia between link and motor.
    a = ArmParams()
    m2 = 1.5
    lc2 = a.link_masses[1] * a.link_com[1] / m2
    i2 = a.link_masses[1] * a.link_com[1] ** 2 + a.link_inertias[1] - m2 * lc2 ** 2
    m1 = (a.link_masses[0] * a.link_com[0] + (a.link_masses[1] - m2) * a.link_lengths[0]) / 0.15
    # m1 lc1 + m2 l1 fixed with lc1 = 0.15; then I1 takes the rest of ZZ1R, with I_m1 + 0.01
    i1 = (base_parameters(a)[0] - m1 * 0.15 ** 2 - m2 * a.link_lengths[0] ** 2
          - (a.motor_inertia[0] + 0.01))
    b = a.replace(link_masses=(m1, m2), link_com=(0.15, lc2), link_inertias=(i1, i2),
                  motor_inertia=(a.motor_inertia[0] + 0.01, a.motor_inertia[1]),
                  motor_damping=(0.1, 0.3), viscous_friction=(0.3, 0.05))
    np.testing.assert_allclose(base_parameters(b), base_parameters(a), rtol=1e-12)
    rng = np.random.default_rng(0)
    q, dq, ddq = (rng.normal(size=(20, 2)) for _ in range(3))
    np.testing.assert_allclose(rigid_torque(b, q, dq, ddq), rigid_torque(a, q, dq, ddq),
                               rtol=1e-11, atol=1e-12)


def test_condition_number_of_hand_made_regressors():
    y = np.zeros((4, 2, 2))
    y[:, 0, 0] = [1, -1, 1, -1]
    y[:, 1, 1] = [2, 2, -2, -2]
    # orthogonal columns of any scale: 1 once scaled
    assert condition_number(y) == pytest.approx(1.0)
    np.testing.assert_allclose(column_scales(y), [math.sqrt(0.5), math.sqrt(2.0)])
    y[:, 1, 1] = 0.0
    assert condition_number(y) == math.inf   # a column that nothing excites
    y[:, :, 1] = 2.0 * y[:, :, 0] + 1e-3 * np.sign(y[:, :, 0])
    assert condition_number(y) == math.inf   # dependent columns
    y[0, 1, 1] = 1.0
    assert math.isfinite(condition_number(y))


def test_regressor_shapes():
    y = regressor(np.zeros((7, 2)), np.zeros((7, 2)), np.zeros((7, 2)), 0.35, 9.81, 0.01)
    assert y.shape == (7, 2, len(BASE_NAMES))


def test_the_identification_package_never_imports_rclpy():
    import subprocess
    import sys
    from pathlib import Path

    code = ('import sys\n'
            'import aitsm_control.identification, aitsm_control.identification.cli\n'
            'import aitsm_control.identification.trial_runs\n'
            "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
            "print('clean')")
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == 'clean', proc.stderr
