"""The model-file plant (aitsm_control.plant.mujoco_arm.MujocoArm) against analytic cases.

A pendulum's small-angle period and its energy without damping, the static hold, the
drive effects the simulator adds (clamp, delay, quantization, noise, disturbance), the
elastic transmission's energy, and the errors of bad model files and parameters.
"""

import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from aitsm_control.plant import Plant, make_plant, plant_from_params
from aitsm_control.plant.model_params import ModelArmParams
from aitsm_control.plant.mujoco_arm import MujocoArm

MODELS = Path(__file__).resolve().parent / 'models'
PENDULUM = MODELS / 'pendulum.xml'
PLANAR3 = MODELS / 'planar3.xml'
DT = 0.001

# test/models/pendulum.xml: mass, distance of the mass from the hinge, inertia about the hinge.
M, L, G = 1.0, 0.5, 9.81
I_PIVOT = M * L * L + 0.0002


def pendulum(**kw) -> MujocoArm:
    kw.setdefault('encoder_resolution_deg', 0.0)
    return MujocoArm(ModelArmParams(model_file=str(PENDULUM), **kw))


def swing(arm, seconds, tau=None):
    """Step with a constant command; return the true (q, dq) after each step, (K, n)."""
    tau = np.zeros(arm.n_joints) if tau is None else tau
    k = round(seconds / arm.dt)
    q = np.empty((k, arm.n_joints))
    dq = np.empty((k, arm.n_joints))
    for i in range(k):
        arm.step(tau)
        q[i], dq[i] = arm.q, arm.dq
    return q, dq


# ---------------------------------------------------------------------- analytic cases
def test_pendulum_small_angle_period():
    # From 0.01 rad off the hanging rest q = -pi/2, torque-free. The amplitude correction
    # of the period is 1 + theta0^2 / 16 = 1 + 6.25e-6; MuJoCo's semi-implicit Euler step
    # shifts the frequency by (h w)^2 / 24 ~ 1e-6 (h = 1 ms, w = 4.43 rad/s); the zero
    # crossings are interpolated linearly on a sine, exact to O(h^2 w^2) of a step.
    theta0 = 0.01
    arm = pendulum()
    arm.reset([-math.pi / 2 + theta0])
    q, _ = swing(arm, 20.0)
    x = q[:, 0] + math.pi / 2
    t = (np.arange(len(x)) + 1) * DT
    i = np.nonzero((x[:-1] > 0.0) & (x[1:] <= 0.0))[0]
    crossings = t[i] + DT * x[i] / (x[i] - x[i + 1])
    period = np.mean(np.diff(crossings))
    expected = 2 * math.pi * math.sqrt(I_PIVOT / (M * G * L)) * (1 + theta0 ** 2 / 16)
    assert len(crossings) >= 13  # T = 1.42 s
    np.testing.assert_allclose(period, expected, rtol=2e-5)


def test_pendulum_energy_without_damping_is_conserved():
    # Released from the horizontal. The semi-implicit Euler step conserves a modified
    # energy H - (h / 2) dq g(q) + O(h^2): the true energy oscillates by at most
    # h max|dq| max|g| around it and does not drift.
    arm = pendulum()
    arm.reset([0.0])
    e0 = arm.energy()
    energies = []
    q, dq = swing(arm, 5.0)
    arm.reset([0.0])
    for _ in range(len(q)):
        arm.step([0.0])
        energies.append(arm.energy())
    energies = np.array(energies)
    np.testing.assert_allclose(e0, -0.0, atol=1e-12)  # potential zero at the horizontal
    bound = DT * np.max(np.abs(dq)) * M * G * L
    assert np.max(np.abs(energies - e0)) <= bound
    # no drift: the first and the last second swing about the same mean energy
    k = round(1.0 / DT)
    np.testing.assert_allclose(np.mean(energies[-k:]), np.mean(energies[:k]), atol=0.1 * bound)
    # the swing goes down to the hanging position and back up to the horizontal
    assert np.min(q) < -math.pi + 0.01


def test_gravity_torque_is_m_g_l_cos_q_and_holds_the_arm():
    arm = pendulum()
    for q in (-1.0, 0.0, 0.7):
        np.testing.assert_allclose(arm.gravity_torque([q]), [M * G * L * math.cos(q)],
                                   rtol=1e-12, atol=1e-12)
    arm.reset([0.7])
    q, dq = swing(arm, 2.0, tau=arm.gravity_torque([0.7]))
    np.testing.assert_allclose(q, 0.7, atol=1e-9)
    np.testing.assert_allclose(dq, 0.0, atol=1e-9)


def test_planar3_gravity_torque_against_the_centres_of_mass():
    arm = MujocoArm(ModelArmParams(model_file=str(PLANAR3)))
    lengths, com, masses = [0.30, 0.25, 0.20], [0.15, 0.125, 0.10], [2.0, 1.5, 1.0]
    q = np.array([0.3, -0.8, 1.1])
    angles = np.cumsum(q)
    joints_x = np.concatenate([[0.0], np.cumsum(lengths * np.cos(angles))])
    com_x = joints_x[:3] + np.array(com) * np.cos(angles)
    # g_i = sum over the links k >= i of m_k g (x_com_k - x_joint_i)
    expected = [sum(masses[k] * G * (com_x[k] - joints_x[i]) for k in range(i, 3))
                for i in range(3)]
    np.testing.assert_allclose(arm.gravity_torque(q), expected, rtol=1e-10)
    assert arm.joint_names == ('joint1', 'joint2', 'joint3')
    np.testing.assert_array_equal(arm.effort_limit, [30.0, 20.0, 10.0])
    assert arm.n_substeps == 2
    assert isinstance(arm, Plant)


def test_planar3_holds_its_initial_positions_with_friction_and_armature():
    arm = MujocoArm(ModelArmParams(model_file=str(PLANAR3), initial_positions=[0.2, -0.3, 0.1]))
    _, _, effort = arm.measure()
    np.testing.assert_allclose(effort, arm.gravity_torque([0.2, -0.3, 0.1]), rtol=1e-12)
    q, _ = swing(arm, 1.0, tau=effort)
    np.testing.assert_allclose(q[-1], [0.2, -0.3, 0.1], atol=1e-7)


# ---------------------------------------------------------------------- what the drive adds
def test_clamp_and_reported_effort():
    arm = pendulum()
    arm.step([35.0])
    np.testing.assert_array_equal(arm.measure()[2], [20.0])
    arm.step([-35.0])
    np.testing.assert_array_equal(arm.measure()[2], [-20.0])
    arm.step([3.5])
    np.testing.assert_array_equal(arm.measure()[2], [3.5])


def test_actuation_delay_applies_the_command_of_two_ticks_ago():
    arm = pendulum(actuation_delay_ticks=2)
    hold = arm.gravity_torque()
    arm.step([1.0])
    arm.step([2.0])
    np.testing.assert_array_equal(arm.measure()[2], hold)  # the holding torque still
    arm.step([3.0])
    np.testing.assert_array_equal(arm.measure()[2], [1.0])
    arm.step([0.0])
    np.testing.assert_array_equal(arm.measure()[2], [2.0])


def test_delayed_arm_moves_as_the_undelayed_one_two_ticks_later():
    fast, slow = pendulum(), pendulum(actuation_delay_ticks=2)
    fast.reset([0.3])
    slow.reset([0.3])
    hold = fast.gravity_torque([0.3])
    commands = [hold + 2.0 * math.sin(0.01 * k) for k in range(200)]
    q_fast = []
    q_slow = []
    for c in commands:
        fast.step(c)
        q_fast.append(fast.q[0])
    for c in commands:
        slow.step(c)
        q_slow.append(slow.q[0])
    # the delayed arm holds for two ticks, then follows the same commands: a pure shift
    np.testing.assert_allclose(q_slow[:2], 0.3, atol=1e-12)
    np.testing.assert_allclose(q_slow[2:], q_fast[:-2], rtol=0, atol=1e-12)


def test_encoder_quantization_and_finite_difference_rate():
    res_deg = 0.045
    arm = pendulum(encoder_resolution_deg=res_deg)
    res = math.radians(res_deg)
    arm.reset([0.3])
    q_meas, dq_meas, _ = arm.measure()
    np.testing.assert_allclose(q_meas, [round(0.3 / res) * res], rtol=1e-15)
    np.testing.assert_array_equal(dq_meas, [0.0])
    previous = q_meas
    for _ in range(50):
        arm.step([0.0])
        q_meas, dq_meas, _ = arm.measure()
        np.testing.assert_allclose(q_meas, np.round(arm.q / res) * res, rtol=1e-15)
        np.testing.assert_allclose(dq_meas, (q_meas - previous) / DT, rtol=1e-12)
        previous = q_meas


def test_noise_is_seeded_and_restarts_at_reset():
    def run(seed):
        arm = pendulum(position_noise_std=1e-3, seed=seed)
        out = []
        for _ in range(2):
            arm.reset([0.3])
            samples = [arm.measure()[0][0]]
            for _ in range(20):
                arm.step(arm.gravity_torque([0.3]))
                samples.append(arm.measure()[0][0])
            out.append(samples)
        return np.array(out)

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[0], a[1])  # re-seeded at the reset
    assert not np.array_equal(a, c)
    # the arm holds still, so the noise is what moves the measurement: its std is 1e-3
    rng = np.random.default_rng(1)
    expected = 0.3 + 1e-3 * rng.standard_normal(21)
    np.testing.assert_allclose(a[0], expected, atol=1e-9)


def test_constant_disturbance_moves_the_equilibrium_by_it():
    # tau_d = 0.5 N m is subtracted on the link side: the hold needs g(q) + 0.5.
    arm = pendulum(disturbance_torque=0.5)
    arm.reset([0.4])
    q, _ = swing(arm, 0.5, tau=arm.gravity_torque([0.4]) + 0.5)
    np.testing.assert_allclose(q[-1], [0.4], atol=1e-9)


def test_sinusoidal_disturbance_acts_within_the_period():
    # A 50 Hz, 1 N m disturbance on a held pendulum: the arm's deflection is that of the
    # inertia driven by -A sin(w t), the gravity change is negligible over 40 ms:
    # q(t) - q0 ~ -(A / (I w^2)) (w t - sin(w t)) for small deflection.
    amp, f = 1.0, 50.0
    arm = pendulum(disturbance_amplitude=amp, disturbance_frequency_hz=f, timestep=0.0001)
    arm.reset([0.0])
    q, _ = swing(arm, 0.04, tau=arm.gravity_torque([0.0]))
    w = 2 * math.pi * f
    t = (np.arange(len(q)) + 1) * DT
    expected = -(amp / (I_PIVOT * w * w)) * (w * t - np.sin(w * t))
    np.testing.assert_allclose(q[:, 0], expected, rtol=0, atol=0.02 * np.max(np.abs(expected)))


# ---------------------------------------------------------------------- Coulomb friction
def weightless_pendulum(tmp_path, **kw) -> MujocoArm:
    """The test pendulum with gravity off: a free rotor of inertia I_PIVOT about its hinge."""
    model_file = tmp_path / 'rotor.xml'
    model_file.write_text(PENDULUM.read_text().replace('gravity="0 -9.81 0"',
                                                       'gravity="0 0 0"'))
    kw.setdefault('encoder_resolution_deg', 0.0)
    return MujocoArm(ModelArmParams(model_file=str(model_file), **kw))


def test_coulomb_friction_balances_a_constant_torque_at_the_tanh_speed(tmp_path):
    # A constant torque tau < f_c on a free rotor: it speeds up until f_c tanh(v / v_s) =
    # tau, v = v_s artanh(tau / f_c). The step's fixed point is the exact balance. With
    # v_s = 0.2 mrad/s the slope there, (f_c / v_s)(1 - (tau / f_c)^2) / I = 4500 1/s, is
    # stable only when the friction is re-evaluated at every 0.1 ms MuJoCo step (0.45),
    # not once per 1 ms control period (4.5).
    f_c, v_s, tau = 0.3, 0.0002, 0.15
    arm = weightless_pendulum(tmp_path, coulomb_friction=f_c, friction_velocity_scale=v_s,
                              timestep=0.0001)
    assert arm.n_substeps == 10
    arm.reset([0.0])
    _, dq = swing(arm, 0.5, tau=[tau])
    v = v_s * math.atanh(tau / f_c)
    np.testing.assert_allclose(dq[-100:, 0], v, rtol=1e-9)
    np.testing.assert_allclose(arm.measure()[2], [tau], rtol=0)


def test_coulomb_friction_drains_energy_at_f_c_tanh_v_over_v_s_times_v(tmp_path):
    # A free rotor spun up by 1 N m for 0.5 s, then coasting: the friction is its only
    # force, dE/dt = -f_c tanh(v / v_s) v. Per period, the semi-implicit Euler step's loss
    # differs from h * f_c tanh(v / v_s) v by h^2 f_c^2 / (2 I) per step, a relative
    # h f_c / (2 I v) < 1e-3 at v > 0.6 rad/s. Above v_s the deceleration is f_c / I.
    f_c, v_s, h = 0.3, 0.01, 0.0005
    arm = weightless_pendulum(tmp_path, coulomb_friction=f_c, friction_velocity_scale=v_s,
                              timestep=h)
    arm.reset([0.0])
    swing(arm, 0.5, tau=[1.0])
    v0 = float(arm.dq[0])
    # (1 - f_c) * 0.5 s / I = 1.399 rad/s, plus what the tanh spares below v_s at the start
    assert 1.399 < v0 < 1.41
    energies, speeds = [arm.energy()], [v0]
    for _ in range(2000):
        arm.step([0.0])
        energies.append(arm.energy())
        speeds.append(float(arm.dq[0]))
    energies, speeds = np.array(energies), np.array(speeds)
    np.testing.assert_allclose(energies, 0.5 * I_PIVOT * speeds ** 2, rtol=1e-12)
    fast = speeds[1:] > 0.6
    assert fast.sum() > 600
    mid = 0.5 * (speeds[:-1] + speeds[1:])
    rate = -np.diff(energies) / DT
    np.testing.assert_allclose(rate[fast], (f_c * np.tanh(mid / v_s) * mid)[fast], rtol=1e-3)
    np.testing.assert_allclose(-np.diff(speeds)[fast] / DT, f_c / I_PIVOT, rtol=1e-9)
    # the rotor stops (v0 I / f_c = 1.17 s) and stays at rest: no creep back
    assert abs(arm.dq[0]) < 1e-6


def test_coulomb_friction_keys_are_checked():
    with pytest.raises(ValueError, match=r"'coulomb_friction' = -0.1 is out of range"):
        ModelArmParams(model_file=str(PLANAR3), coulomb_friction=-0.1)
    with pytest.raises(ValueError, match=r"'friction_velocity_scale' = 0.0 is out of range"):
        ModelArmParams(model_file=str(PLANAR3), friction_velocity_scale=0.0)
    bad = ModelArmParams(model_file=str(PLANAR3), coulomb_friction=[0.1, 0.2])
    with pytest.raises(ValueError, match=r"'coulomb_friction' = \[0.1, 0.2\] has 2 values"):
        MujocoArm(bad)


# ---------------------------------------------------------------------- elastic transmission
def test_elastic_transmission_holds_and_preloads_the_cable():
    arm = pendulum(elastic_transmission=True, motor_inertia=0.03, motor_damping=0.3,
                   cable_stiffness=1000.0, cable_damping=0.5, timestep=0.0001)
    arm.reset([0.5])
    g = M * G * L * math.cos(0.5)
    np.testing.assert_allclose(arm.phi, [0.5 + g / 1000.0], rtol=1e-12)
    q, _ = swing(arm, 1.0, tau=[g])
    np.testing.assert_allclose(q, 0.5, atol=1e-9)
    np.testing.assert_allclose(arm.phi, [0.5 + g / 1000.0], atol=1e-9)


def test_elastic_transmission_energy_without_losses_is_conserved():
    # Torque-free, no damping: link energy + motor kinetic + cable potential is conserved
    # by the symplectic Euler step up to its bounded oscillation, of order h times the
    # power flowing through the forces: h max(|dq| |g| + |tau_s| (|dq| + |dphi|)).
    h = 0.0001
    arm = pendulum(elastic_transmission=True, motor_inertia=0.03, motor_damping=0.0,
                   cable_stiffness=500.0, cable_damping=0.0, timestep=h)
    arm.reset([0.0])
    e0 = arm.energy()
    energies, power = [], []
    for _ in range(3000):
        arm.step([0.0])
        energies.append(arm.energy())
        q, dq, dphi = arm.q[0], arm.dq[0], arm.dphi[0]
        tau_s = 500.0 * (arm.phi[0] - q)
        power.append(abs(dq) * M * G * L + abs(tau_s) * (abs(dq) + abs(dphi)))
    bound = h * max(power)
    assert np.max(np.abs(np.array(energies) - e0)) <= bound
    assert arm.q[0] < -0.5  # it has fallen, pulling the motor with it


def test_elastic_transmission_needs_its_four_keys():
    with pytest.raises(ValueError, match='cable_stiffness, cable_damping missing'):
        ModelArmParams(model_file=str(PENDULUM), elastic_transmission=True, motor_inertia=0.1,
                       motor_damping=0.1)


# ---------------------------------------------------------------------- params and factory
def test_make_plant_resolves_the_model_file_against_the_params_file():
    arm = make_plant(MODELS / 'simulator_planar3.yaml')
    assert isinstance(arm, MujocoArm)
    assert arm.n_joints == 3
    np.testing.assert_allclose(arm.q, [0.2, -0.3, 0.1], rtol=1e-15)


def test_make_plant_without_model_file_is_the_paper_arm():
    from aitsm_control.plant import FlexibleJointArm

    config = Path(__file__).resolve().parents[1] / 'config' / 'simulator.yaml'
    arm = make_plant(config)
    assert type(arm) is FlexibleJointArm
    assert arm.n_joints == 2


def test_plant_from_params_relative_model_file_and_base_dir():
    arm = plant_from_params({'model_file': 'pendulum.xml', 'lockstep': True}, base_dir=MODELS)
    assert arm.joint_names == ('joint1',)
    with pytest.raises(ValueError, match='no such file'):
        plant_from_params({'model_file': 'pendulum.xml'}, base_dir=MODELS / 'nowhere')
    with pytest.raises(ValueError, match=r'unknown simulator parameter\(s\).*link_masses'):
        plant_from_params({'model_file': 'pendulum.xml', 'link_masses': [1.0]}, MODELS)


def test_per_joint_values_take_one_number_or_a_list_of_n():
    p = ModelArmParams(model_file=str(PLANAR3), disturbance_torque=0.5,
                       initial_positions=[0.1, 0.2, 0.3])
    np.testing.assert_array_equal(p.per_joint('disturbance_torque', 3), [0.5, 0.5, 0.5])
    arm = MujocoArm(p)
    np.testing.assert_array_equal(arm.initial_positions, [0.1, 0.2, 0.3])
    bad = ModelArmParams(model_file=str(PLANAR3), initial_positions=[0.1, 0.2])
    with pytest.raises(ValueError, match=r"'initial_positions' = \[0.1, 0.2\] has 2 values, "
                                         r'expected one number for every joint or 3'):
        MujocoArm(bad)
    with pytest.raises(ValueError, match=r"'cable_stiffness' = -1.0 is out of range"):
        ModelArmParams(model_file=str(PLANAR3), cable_stiffness=-1.0)


def test_effort_limit_key_overrides_the_model():
    arm = MujocoArm(ModelArmParams(model_file=str(PLANAR3), effort_limit=[5.0, 4.0, 3.0]))
    np.testing.assert_array_equal(arm.effort_limit, [5.0, 4.0, 3.0])


# ---------------------------------------------------------------------- bad model files
def test_missing_model_file():
    with pytest.raises(ValueError, match=r"model_file '.*nothing.xml': no such file"):
        MujocoArm(ModelArmParams(model_file=str(MODELS / 'nothing.xml')))


def test_broken_xml_names_the_file_and_quotes_mujoco(tmp_path):
    bad = tmp_path / 'broken.xml'
    bad.write_text('<mujoco><worldbody><body></mujoco>')
    with pytest.raises(ValueError, match=r'broken.xml: MuJoCo cannot load the model: .*XML'):
        MujocoArm(ModelArmParams(model_file=str(bad)))
    urdf = tmp_path / 'broken.urdf'
    urdf.write_text('<robot name="r"><link name="a">')
    with pytest.raises(ValueError, match=r'broken.urdf: not a valid URDF'):
        MujocoArm(ModelArmParams(model_file=str(urdf)))


def test_wrong_suffix(tmp_path):
    other = tmp_path / 'arm.sdf'
    other.write_text('<sdf/>')
    with pytest.raises(ValueError, match=r"expected an MJCF '.xml' or a URDF '.urdf' file"):
        MujocoArm(ModelArmParams(model_file=str(other)))


def test_model_without_actuated_joints(tmp_path):
    path = tmp_path / 'passive.xml'
    path.write_text(PENDULUM.read_text().split('<actuator>')[0] + '</mujoco>\n')
    with pytest.raises(ValueError, match=r'passive.xml: no actuated joints'):
        MujocoArm(ModelArmParams(model_file=str(path)))


def test_position_actuator_is_refused(tmp_path):
    path = tmp_path / 'servo.xml'
    path.write_text(PENDULUM.read_text().replace(
        '<motor name="motor1" joint="joint1" ctrlrange="-20 20"/>',
        '<position name="servo1" joint="joint1" kp="10"/>'))
    with pytest.raises(ValueError, match=r"actuator 'servo1' is not a motor on a joint"):
        MujocoArm(ModelArmParams(model_file=str(path)))


def test_timestep_that_does_not_divide_the_period(tmp_path):
    with pytest.raises(ValueError, match=r'pendulum.xml: timestep 0.0003 s does not divide '
                                         r'the control period 0.001 s'):
        pendulum(timestep=0.0003)
    with pytest.raises(ValueError, match=r'timestep 0.001 s does not divide the control '
                                         r'period 0.0005 s'):
        pendulum(rate_hz=2000.0)


def test_motor_without_limits_needs_effort_limit(tmp_path):
    path = tmp_path / 'free.xml'
    path.write_text(PENDULUM.read_text().replace(' ctrlrange="-20 20"', ''))
    with pytest.raises(ValueError,
                       match=r"joint\(s\) joint1 have no effort limit.*'effort_limit'"):
        MujocoArm(ModelArmParams(model_file=str(path)))
    arm = MujocoArm(ModelArmParams(model_file=str(path), effort_limit=7.0))
    np.testing.assert_array_equal(arm.effort_limit, [7.0])


def test_missing_meshes_do_not_stop_loading(tmp_path):
    mjcf = tmp_path / 'meshy.xml'
    mjcf.write_text(PENDULUM.read_text()
                    .replace('<worldbody>', '<asset><mesh name="shell" file="gone.stl"/></asset>'
                             '<worldbody>')
                    .replace('<joint name="joint1"', '<geom type="mesh" mesh="shell"/>'
                             '<joint name="joint1"'))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        arm = MujocoArm(ModelArmParams(model_file=str(mjcf)))
    assert any('without its mesh geoms' in str(w.message) for w in caught)
    np.testing.assert_allclose(arm.gravity_torque([0.0]), [M * G * L], rtol=1e-12)
    urdf = tmp_path / 'meshy.urdf'
    urdf.write_text(
        '<robot name="p"><link name="base"/><link name="l1">'
        '<visual><geometry><mesh filename="package://gone/l1.dae"/></geometry></visual>'
        '<collision><geometry><mesh filename="package://gone/l1.stl"/></geometry></collision>'
        '<inertial><origin xyz="0.5 0 0"/><mass value="1"/>'
        '<inertia ixx="2e-4" iyy="2e-4" izz="2e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
        '<axis xyz="0 -1 0"/><limit effort="15" lower="-3" upper="3" velocity="2"/></joint>'
        '<mujoco><option timestep="0.0005"/></mujoco></robot>')
    arm = MujocoArm(ModelArmParams(model_file=str(urdf)))
    assert arm.joint_names == ('j1',)
    np.testing.assert_array_equal(arm.effort_limit, [15.0])
    assert arm.n_substeps == 2
    # URDF gravity is along -z; the hinge about -y lifts the +x arm: g(0) = m g l
    np.testing.assert_allclose(arm.gravity_torque([0.0]), [M * G * L], rtol=1e-12)


def test_shipped_test_models_load(tmp_path):
    # the relative model_file of a params file copied elsewhere with its model still works
    for name in ('pendulum', 'planar3'):
        shutil.copy(MODELS / f'{name}.xml', tmp_path)
        shutil.copy(MODELS / f'simulator_{name}.yaml', tmp_path)
        arm = make_plant(tmp_path / f'simulator_{name}.yaml')
        assert arm.n_joints == {'pendulum': 1, 'planar3': 3}[name]


def test_docs_table_of_the_model_arm_keys_is_generated():
    from aitsm_control.plant.model_params import model_arm_table_markdown

    text = (Path(__file__).resolve().parents[1] / 'docs' / 'simulator.md').read_text()
    start = '<!-- model arm parameter table: generated by ' \
            'aitsm_control.plant.model_params.model_arm_table_markdown -->\n'
    section = text[text.index(start) + len(start):
                   text.index('<!-- end of model arm parameter table -->')]
    assert section == model_arm_table_markdown()


def test_mass_matrix_of_the_pendulum_and_the_planar_arm():
    np.testing.assert_allclose(pendulum().mass_matrix([0.3]), [[I_PIVOT]], rtol=1e-12)
    arm = MujocoArm(ModelArmParams(model_file=str(PLANAR3)))
    m = arm.mass_matrix([0.0, 0.0, 0.0])
    # stretched out: joint 3 sees link 3 about its joint plus the armature
    np.testing.assert_allclose(m[2, 2], 1.0 * 0.10 ** 2 + 0.0033333 + 0.01, rtol=1e-12)
    np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(m) > 0.0)


def test_an_unstable_step_makes_the_state_nan(tmp_path, monkeypatch):
    # A cable far too stiff for the step (h sqrt(k_p / I) = 100): MuJoCo finds the
    # accelerations huge and resets its data; the arm reports NaN instead of a restart.
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT here
    arm = pendulum(elastic_transmission=True, motor_inertia=1e-3, motor_damping=0.0,
                   cable_stiffness=1e7, cable_damping=0.0)
    arm.reset([0.5])
    for _ in range(50):
        arm.step([0.0])
    assert np.all(np.isnan(arm.q)) and np.all(np.isnan(arm.measure()[0]))
    arm.reset([0.5])  # a reset starts it afresh
    np.testing.assert_array_equal(arm.q, [0.5])
    arm.step(arm.gravity_torque([0.5]))
    assert np.all(np.isfinite(arm.q))


def test_urdf_joint_without_effort_limit_needs_effort_limit(tmp_path):
    urdf = tmp_path / 'free.urdf'
    urdf.write_text(
        '<robot name="p"><link name="base"/><link name="l1">'
        '<inertial><origin xyz="0.5 0 0"/><mass value="1"/>'
        '<inertia ixx="2e-4" iyy="2e-4" izz="2e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="spin" type="continuous"><parent link="base"/><child link="l1"/>'
        '<axis xyz="0 -1 0"/></joint>'
        '<mujoco><option timestep="0.001"/></mujoco></robot>')
    with pytest.raises(ValueError, match=r'free.urdf: joint\(s\) spin have no effort limit'):
        MujocoArm(ModelArmParams(model_file=str(urdf)))
    arm = MujocoArm(ModelArmParams(model_file=str(urdf), effort_limit=[9.0]))
    np.testing.assert_array_equal(arm.effort_limit, [9.0])


def test_mjcf_joints_come_in_the_order_of_their_motors(tmp_path):
    path = tmp_path / 'reversed.xml'
    text = PLANAR3.read_text()
    motors = text[text.index('<actuator>') + len('<actuator>'):text.index('</actuator>')]
    lines = [line for line in motors.splitlines() if line.strip()]
    path.write_text(text.replace(motors, '\n' + '\n'.join(reversed(lines)) + '\n'))
    arm = MujocoArm(ModelArmParams(model_file=str(path), initial_positions=[0.1, -0.3, 0.2]))
    assert arm.joint_names == ('joint3', 'joint2', 'joint1')
    np.testing.assert_array_equal(arm.effort_limit, [10.0, 20.0, 30.0])
    forward = MujocoArm(ModelArmParams(model_file=str(PLANAR3),
                                       initial_positions=[0.2, -0.3, 0.1]))
    np.testing.assert_allclose(arm.gravity_torque(), forward.gravity_torque()[::-1],
                               rtol=1e-12)


def test_start_outside_the_joint_range_is_refused(tmp_path):
    path = tmp_path / 'limited.xml'
    path.write_text(PENDULUM.read_text().replace(
        '<joint name="joint1" type="hinge" axis="0 0 1"/>',
        '<joint name="joint1" type="hinge" axis="0 0 1" range="-1 1"/>').replace(
        '<option ', '<compiler angle="radian"/><option '))
    with pytest.raises(ValueError, match=r"'initial_positions' = \[1.5\] puts joint 'joint1' "
                                         r'at 1.5 rad, outside its range \[-1.0, 1.0\]'):
        MujocoArm(ModelArmParams(model_file=str(path), initial_positions=1.5))
    arm = MujocoArm(ModelArmParams(model_file=str(path), initial_positions=0.5))
    with pytest.raises(ValueError, match=r'q0 = \[-2.0\] puts joint'):
        arm.reset([-2.0])
    arm.reset([1.0])  # on the limit is inside
    np.testing.assert_array_equal(arm.q, [1.0])


def test_panda_without_initial_positions_names_the_fix(tmp_path):
    # A URDF's qpos0 is 0 on every joint, outside the Panda's joint 4 range.
    urdf = Path(__file__).resolve().parents[1] / 'config' / 'models' / 'panda' / 'panda.urdf'
    with pytest.raises(ValueError, match=r"the model's qpos0 \(set 'initial_positions'\).*"
                                         r"'panda_joint4'"):
        MujocoArm(ModelArmParams(model_file=str(urdf), timestep=0.001))
