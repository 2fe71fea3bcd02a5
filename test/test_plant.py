"""Physics and interface tests of aitsm_control.plant (Wang et al. 2018, eqs. (1)-(3))."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from aitsm_control.plant import ArmBatch, ArmParams, FlexibleJointArm, load_simulator_params
from aitsm_control.plant import dynamics as dyn
from aitsm_control.plant.params import IGNORED_KEYS

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'simulator.yaml'
DT = 0.001

# All dissipation, disturbance and sensor effects off: a conservative mechanical system.
LOSSLESS = dict(
    motor_damping=(0.0, 0.0),
    cable_damping=(0.0, 0.0),
    coulomb_friction=(0.0, 0.0),
    viscous_friction=(0.0, 0.0),
    encoder_resolution_deg=0.0,
    position_noise_std=0.0,
)


# ---------------------------------------------------------------------- numpy reference
def ref_mass_matrix(q, p):
    """M(q) from link Jacobians: sum m J_v^T J_v + J_w^T I J_w (incl. tip payload)."""
    l1, l2 = p.link_lengths
    lc1, lc2 = p.link_com
    m1, m2 = p.link_masses
    i1, i2 = p.link_inertias
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    jv1 = np.array([[-lc1 * s1, 0.0], [lc1 * c1, 0.0]])
    jv2 = np.array([[-l1 * s1 - lc2 * s12, -lc2 * s12], [l1 * c1 + lc2 * c12, lc2 * c12]])
    jvp = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    jw1 = np.array([[1.0, 0.0]])
    jw2 = np.array([[1.0, 1.0]])
    return (
        m1 * jv1.T @ jv1 + m2 * jv2.T @ jv2 + p.payload_kg * jvp.T @ jvp
        + i1 * jw1.T @ jw1 + i2 * jw2.T @ jw2
    )


def ref_potential(q, p):
    """Gravity potential from the heights of the centres of mass and the payload [J]."""
    l1, l2 = p.link_lengths
    lc1, lc2 = p.link_com
    m1, m2 = p.link_masses
    y1 = lc1 * np.sin(q[0])
    y2 = l1 * np.sin(q[0]) + lc2 * np.sin(q[0] + q[1])
    yp = l1 * np.sin(q[0]) + l2 * np.sin(q[0] + q[1])
    return p.gravity * (m1 * y1 + m2 * y2 + p.payload_kg * yp)


def ref_derivative(x, t, p, u, eps=1e-6):
    """dx/dt of eqs. (1)-(3): Christoffel symbols and g(q) by central differences."""
    q, dq, phi, dphi = x[0:2], x[2:4], x[4:6], x[6:8]
    dm = np.zeros((2, 2, 2))  # dm[k] = dM/dq_k
    g = np.zeros(2)
    for k in range(2):
        e = np.zeros(2)
        e[k] = eps
        dm[k] = (ref_mass_matrix(q + e, p) - ref_mass_matrix(q - e, p)) / (2 * eps)
        g[k] = (ref_potential(q + e, p) - ref_potential(q - e, p)) / (2 * eps)
    cdq = np.zeros(2)
    for i in range(2):
        for j in range(2):
            for k in range(2):
                cdq[i] += 0.5 * (dm[k][i, j] + dm[j][i, k] - dm[i][j, k]) * dq[j] * dq[k]
    fric = np.array(p.coulomb_friction) * np.tanh(dq / p.friction_velocity_scale)
    fric += np.array(p.viscous_friction) * dq
    w = 2 * np.pi * np.array(p.disturbance_frequency_hz)
    tau_d = np.array(p.disturbance_torque) + np.array(p.disturbance_amplitude) * np.sin(w * t)
    tau_s = np.array(p.cable_stiffness) * (phi - q) + np.array(p.cable_damping) * (dphi - dq)
    ddq = np.linalg.solve(ref_mass_matrix(q, p), tau_s - tau_d - cdq - g - fric)
    ddphi = (u - np.array(p.motor_damping) * dphi - tau_s) / np.array(p.motor_inertia)
    return np.concatenate([dq, ddq, dphi, ddphi])


def random_params(rng):
    return ArmParams(
        payload_kg=float(rng.uniform(0.0, 1.0)),
        disturbance_torque=tuple(rng.uniform(-1, 1, 2)),
        disturbance_amplitude=tuple(rng.uniform(-1, 1, 2)),
        disturbance_frequency_hz=tuple(rng.uniform(0, 5, 2)),
        link_masses=tuple(rng.uniform(0.5, 3.0, 2)),
        cable_stiffness=tuple(rng.uniform(300, 5000, 2)),
    )


def random_state(rng):
    q = rng.uniform(-np.pi, np.pi, 2)
    return np.concatenate([q, rng.uniform(-3, 3, 2), q + rng.uniform(-0.05, 0.05, 2),
                           rng.uniform(-3, 3, 2)])


# ---------------------------------------------------------------------- dynamics
def test_jitted_dynamics_match_numpy_reference():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p = random_params(rng)
        x = random_state(rng)
        u = rng.uniform(-40, 40, 2)
        t = float(rng.uniform(0, 10))
        got = dyn.state_derivative(x, t, dyn.params_vector(p), u)
        want = ref_derivative(x, t, p, u)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_mass_matrix_symmetric_positive_definite_and_matches_jacobians():
    rng = np.random.default_rng(2)
    for _ in range(100):
        p = random_params(rng)
        q = rng.uniform(-np.pi, np.pi, 2)
        m = dyn.mass_matrix(q, dyn.params_vector(p))
        np.testing.assert_array_equal(m, m.T)
        assert np.all(np.linalg.eigvalsh(m) > 0.0)
        np.testing.assert_allclose(m, ref_mass_matrix(q, p), rtol=1e-12, atol=1e-14)


def test_payload_adds_exact_static_torque_and_inertia():
    p0 = ArmParams()
    mp = 0.5
    a0 = FlexibleJointArm(p0, dt=DT)
    a1 = FlexibleJointArm(p0.replace(payload_kg=mp), dt=DT)
    l1, l2 = p0.link_lengths
    g = p0.gravity
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, (20, 2)):
        want = mp * g * np.array([l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]),
                                  l2 * np.cos(q[0] + q[1])])
        np.testing.assert_allclose(a1.gravity_torque(q) - a0.gravity_torque(q), want,
                                   rtol=1e-12, atol=1e-12)
        # tip Jacobian of the point mass
        j = np.array([[-l1 * np.sin(q[0]) - l2 * np.sin(q[0] + q[1]), -l2 * np.sin(q[0] + q[1])],
                      [l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]), l2 * np.cos(q[0] + q[1])]])
        np.testing.assert_allclose(a1.mass_matrix(q) - a0.mass_matrix(q), mp * j.T @ j,
                                   rtol=1e-12, atol=1e-12)


def test_energy_conserved_without_losses():
    """Lossless arm, zero input, far from equilibrium: RK4 (h = 0.1 ms) keeps E to 1e-6."""
    arm = FlexibleJointArm(ArmParams(**LOSSLESS), dt=DT)
    q = np.array([0.4, -0.7])
    arm.set_state(q, dq=[1.5, -2.0], phi=q + np.array([0.02, -0.03]), dphi=[0.5, 0.0])
    e0 = arm.energy()
    es, kes = [], []
    for _ in range(2000):  # 2 s
        arm.step(np.zeros(2))
        es.append(arm.energy())
        kes.append(np.abs(arm.dq).max())
    # the motion is large (a swinging arm), so the check is not trivial
    assert max(kes) > 3.0
    np.testing.assert_allclose(es, e0, rtol=1e-6)


def test_energy_never_increases_with_losses():
    """Friction, damping and zero input: E is non-increasing tick by tick (passivity)."""
    arm = FlexibleJointArm(ArmParams(encoder_resolution_deg=0.0), dt=DT)
    q = np.array([0.4, -0.7])
    arm.set_state(q, dq=[1.5, -2.0], phi=q + np.array([0.02, -0.03]), dphi=[0.5, 0.0])
    es = [arm.energy()]
    for _ in range(1000):
        arm.step(np.zeros(2))
        es.append(arm.energy())
    assert np.all(np.diff(es) <= 1e-9)
    assert es[-1] < es[0] - 1.0


def test_rk4_fourth_order():
    """Halving integration_dt cuts the one-second error by about 16 (RK4, lossless arm)."""
    p = ArmParams(**LOSSLESS)
    q = np.array([0.4, -0.7])
    finals = []
    for h in (2.5e-4, 1.25e-4, 1e-5):
        arm = FlexibleJointArm(p.replace(integration_dt=h), dt=DT)
        arm.set_state(q, dq=[1.5, -2.0], phi=q + np.array([0.02, -0.03]), dphi=[0.5, 0.0])
        for k in range(1000):
            arm.step([5.0 * np.sin(10 * k * DT), -2.0])
        finals.append(arm.state)
    e1 = np.abs(finals[0] - finals[2]).max()
    e2 = np.abs(finals[1] - finals[2]).max()
    assert 14.0 < e1 / e2 < 18.0


@pytest.mark.parametrize('payload', [0.0, 0.5])
def test_gravity_preloaded_arm_stays_at_rest(payload):
    p = ArmParams(payload_kg=payload)
    rng = np.random.default_rng(4)
    for q0 in [np.array([0.0872665, -0.0872665]), np.zeros(2), np.array([1.2, 0.9]),
               *rng.uniform(-np.pi, np.pi, (2, 2))]:
        arm = FlexibleJointArm(p, dt=DT)
        arm.reset(q0)
        np.testing.assert_allclose(arm.phi, q0 + arm.gravity_torque(q0)
                                   / np.array(p.cable_stiffness), rtol=0, atol=1e-15)
        tau = arm.gravity_torque(q0)
        for _ in range(2000):  # 2 s
            arm.step(tau)
        np.testing.assert_allclose(arm.q, q0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.dq, 0.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.dphi, 0.0, rtol=0, atol=1e-12)
        assert arm.t == pytest.approx(2.0, abs=1e-12)


def test_payload_setter_live():
    arm = FlexibleJointArm(ArmParams(), dt=DT)
    q0 = arm.q
    tau = arm.gravity_torque()
    arm.payload_kg = 0.5
    assert arm.payload_kg == 0.5 and arm.params.payload_kg == 0.5
    for _ in range(300):
        arm.step(tau)  # the old holding torque no longer holds: the arm sags
    assert arm.q[0] < q0[0] - 1e-3
    with pytest.raises(ValueError, match='payload_kg'):
        arm.payload_kg = -1.0


def test_batch_matches_single_arms():
    ps = [ArmParams(), ArmParams(payload_kg=0.5, position_noise_std=1e-4, seed=7),
          ArmParams(actuation_delay_ticks=2, disturbance_amplitude=(0.5, 0.2),
                    disturbance_frequency_hz=(1.0, 2.0))]
    batch = ArmBatch(ps, dt=DT)
    singles = [FlexibleJointArm(p, dt=DT) for p in ps]
    rng = np.random.default_rng(5)
    for _ in range(300):
        tau = rng.uniform(-15, 15, (3, 2))
        batch.step(tau)
        for b, arm in enumerate(singles):
            arm.step(tau[b])
    meas = batch.measure()
    for b, arm in enumerate(singles):
        np.testing.assert_array_equal(batch.state[b], arm.state)
        for got, want in zip(meas, arm.measure(), strict=True):
            np.testing.assert_array_equal(got[b], want)
    assert batch.q.shape == batch.dq.shape == batch.phi.shape == batch.dphi.shape == (3, 2)
    assert batch.energy().shape == (3,)


# ---------------------------------------------------------------------- sensors, actuator
def test_quantization_multiples_and_half_count():
    p = ArmParams()
    res = np.radians(p.encoder_resolution_deg)
    arm = FlexibleJointArm(p, dt=DT)
    tau0 = arm.gravity_torque()
    prev = None
    q_m, dq_m, _ = arm.measure()
    np.testing.assert_array_equal(dq_m, 0.0)
    for k in range(1000):
        arm.step(tau0 + np.array([3.0, 1.0]) * np.sin(2 * np.pi * 2 * k * DT))
        q_m, dq_m, _ = arm.measure()
        counts = q_m / res
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
        assert np.all(np.abs(q_m - arm.q) <= res / 2 + 1e-12)
        if prev is not None:
            np.testing.assert_allclose(dq_m, (q_m - prev) / DT, rtol=1e-12, atol=1e-9)
        prev = q_m
    assert np.abs(arm.q - p.initial_positions).max() > 10 * res  # it really moved


def test_actuation_delay_one_tick_and_clamp():
    p = ArmParams(actuation_delay_ticks=1, effort_limit=(20.0, 10.0))
    arm = FlexibleJointArm(p, dt=DT)
    hold = arm.gravity_torque()
    np.testing.assert_array_equal(arm.measure()[2], hold)
    rng = np.random.default_rng(6)
    cmds = rng.uniform(-30, 30, (200, 2))
    prev = hold
    for c in cmds:
        arm.step(c)
        np.testing.assert_array_equal(arm.measure()[2], prev)
        prev = np.clip(c, [-20.0, -10.0], [20.0, 10.0])
    assert np.abs(cmds).max() > 20.0  # the clamp was exercised

    # the delayed arm is the undelayed arm fed the commands one tick late
    a_del = FlexibleJointArm(p, dt=DT)
    a_now = FlexibleJointArm(p.replace(actuation_delay_ticks=0), dt=DT)
    a_now.step(hold)
    for c in cmds[:100]:
        a_del.step(c)
    for c in cmds[:99]:
        a_now.step(c)
    np.testing.assert_array_equal(a_del.state, a_now.state)


def test_no_delay_applies_clamped_command():
    arm = FlexibleJointArm(ArmParams(), dt=DT)
    arm.step([100.0, -3.0])
    np.testing.assert_array_equal(arm.measure()[2], [40.0, -3.0])
    with pytest.raises(ValueError, match='tau'):
        arm.step([np.nan, 0.0])
    with pytest.raises(ValueError, match='tau'):
        arm.step([1.0, 2.0, 3.0])


def test_noise_reproducible_and_scaled():
    p = ArmParams(position_noise_std=1e-3, encoder_resolution_deg=0.0, seed=42)

    def run(params):
        arm = FlexibleJointArm(params, dt=DT)
        tau = arm.gravity_torque()
        out = []
        for _ in range(500):
            arm.step(tau)
            out.append(arm.measure()[0] - arm.q)
        return np.array(out), arm

    n1, arm = run(p)
    n2, _ = run(p)
    n3, _ = run(p.replace(seed=43))
    np.testing.assert_array_equal(n1, n2)
    assert not np.allclose(n1, n3)
    np.testing.assert_allclose(n1.std(), 1e-3, rtol=0.1)
    np.testing.assert_allclose(n1.mean(), 0.0, atol=2e-4)
    # reset re-seeds: the same run again
    arm.reset()
    tau = arm.gravity_torque()
    again = []
    for _ in range(500):
        arm.step(tau)
        again.append(arm.measure()[0] - arm.q)
    np.testing.assert_array_equal(np.array(again), n1)


# ---------------------------------------------------------------------- parameters
def test_yaml_matches_defaults_and_is_commented():
    assert load_simulator_params(CONFIG) == ArmParams()
    lines = CONFIG.read_text().splitlines()
    node = yaml.safe_load(CONFIG.read_text())['/**/simulator']['ros__parameters']
    assert set(node) == {f.name for f in dataclasses.fields(ArmParams)} | (
        IGNORED_KEYS - {'use_sim_time'})
    for i, line in enumerate(lines):
        if line.startswith('    ') and ':' in line and not line.strip().startswith('#'):
            comment = lines[i - 1].strip()
            assert comment.startswith('#') and '[' in comment, line
            assert 'assumed' in comment or 'paper' in comment or 'node' in comment, line


def test_from_mapping_defaults_and_replace():
    assert ArmParams.from_mapping({}) == ArmParams()
    p = ArmParams.from_mapping({'link_masses': [3, 1], 'payload_kg': 1, 'use_sim_time': True})
    assert p.link_masses == (3.0, 1.0) and isinstance(p.link_masses[0], float)
    assert p.replace(payload_kg=0.5).payload_kg == 0.5
    assert dataclasses.replace(p, seed=3).seed == 3
    assert ArmParams.from_mapping(ArmParams().to_mapping()) == ArmParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.payload_kg = 2.0


@pytest.mark.parametrize(
    'mapping, key, fragment',
    [
        ({'link_masses': [2.5]}, 'link_masses', 'expected 2 (one per joint)'),
        ({'link_masses': [2.5, -1.2]}, 'link_masses', '> 0'),
        ({'cable_stiffness': ['stiff', 800]}, 'cable_stiffness', "'stiff'"),
        ({'gravity': 'abc'}, 'gravity', "'abc'"),
        ({'cable_damping': [0.7, -0.1]}, 'cable_damping', '>= 0'),
        ({'motor_inertia': [0.0, 0.033]}, 'motor_inertia', '> 0'),
        ({'integration_dt': 0.00015}, 'integration_dt', 'dividing'),
        ({'integration_dt': 0.0}, 'integration_dt', '> 0'),
        ({'actuation_delay_ticks': 1.5}, 'actuation_delay_ticks', 'integer'),
        ({'effort_limit': [40.0, float('nan')]}, 'effort_limit', 'finite'),
        ({'joint_names': ['a', 'a']}, 'joint_names', 'distinct'),
        ({'link_com': [0.5, 0.15]}, 'link_com', 'link_lengths'),
        ({'bogus': 1, 'other': 2}, 'bogus', 'other'),
    ],
)
def test_bad_parameters_raise(mapping, key, fragment):
    with pytest.raises(ValueError) as exc:
        ArmParams.from_mapping(mapping)
    msg = str(exc.value)
    assert key in msg and fragment in msg, msg


def test_bad_value_named_with_value():
    with pytest.raises(ValueError, match=r"'link_masses' = \[2\.5, -1\.2\] is out of range: "
                       r'each value must be > 0 \[kg\]'):
        ArmParams.from_mapping({'link_masses': [2.5, -1.2]})
    with pytest.raises(ValueError, match='payload_kg'):
        ArmParams().replace(payload_kg=-0.1)


def test_integration_dt_must_divide_control_period():
    with pytest.raises(ValueError, match='integration_dt'):
        FlexibleJointArm(ArmParams(), dt=0.00125)
    arm = FlexibleJointArm(ArmParams(), dt=0.002)
    assert arm.n_substeps == 20
    with pytest.raises(ValueError, match='integration_dt'):
        ArmBatch([ArmParams(), ArmParams(integration_dt=0.0005)], dt=DT)


def test_load_errors_name_the_path(tmp_path):
    missing = tmp_path / 'nope.yaml'
    with pytest.raises(FileNotFoundError, match='nope.yaml'):
        load_simulator_params(missing)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('simulator:\n  ros__parameters:\n    link_masses: [1.0]\n')
    with pytest.raises(ValueError, match=r'bad\.yaml.*link_masses'):
        load_simulator_params(bad)
    nokey = tmp_path / 'nokey.yaml'
    nokey.write_text('controller:\n  ros__parameters: {}\n')
    with pytest.raises(ValueError, match=r'nokey\.yaml'):
        load_simulator_params(nokey)


def test_unknown_key_of_a_params_file_is_warned_about_and_ignored(tmp_path):
    # As the simulator node does: the key and the known ones are named, the rest applies.
    path = tmp_path / 'typo.yaml'
    path.write_text('simulator:\n  ros__parameters:\n    payload_kgg: 0.5\n    gravity: 9.0\n')
    with pytest.warns(UserWarning, match=r"typo\.yaml: ignoring parameter\(s\) 'payload_kgg': "
                      r'unknown to the simulated arm; its parameters are: .*payload_kg'):
        params = load_simulator_params(path)
    assert params.gravity == 9.0 and params.payload_kg == 0.0


def test_import_does_not_load_rclpy():
    code = (
        'import sys\n'
        'import aitsm_control.plant\n'
        "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    res = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


def test_flexible_joint_arm_is_a_plant():
    from aitsm_control.plant import Plant
    arm = FlexibleJointArm(ArmParams(joint_names=('a', 'b'), effort_limit=(30.0, 20.0)))
    assert isinstance(arm, Plant)
    assert arm.joint_names == ('a', 'b')
    assert arm.n_joints == 2
    np.testing.assert_array_equal(arm.effort_limit, [30.0, 20.0])
