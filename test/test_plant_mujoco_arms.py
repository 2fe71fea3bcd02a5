"""The shipped model-file arms against independent references.

The paper's arm as MJCF (config/models/paper_arm.xml with the cable transmission of
config/simulator_paper_mjcf.yaml) against :class:`FlexibleJointArm`: the gravity torque,
the static hold, the free fall (first order in the timestep), and the closed loop of the
shipped laws. The Franka Panda URDF (config/models/panda/) against its own file: the
inertials MuJoCo compiled, the gravity torque of an independent forward-kinematics sum
over the URDF's links, and an MJCF export of the same arm.
"""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from aitsm_control.core import load_params_file, make_controller
from aitsm_control.plant import FlexibleJointArm, load_simulator_params, make_plant
from aitsm_control.plant.model_params import ModelArmParams
from aitsm_control.plant.mujoco_arm import MujocoArm
from aitsm_control.simulation.plant_loop import run_plant
from aitsm_control.trials.offline import run_offline
from aitsm_control.trials.scenarios import RunSpec

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
PAPER_MJCF = CONFIG / 'models' / 'paper_arm.xml'
PANDA_URDF = CONFIG / 'models' / 'panda' / 'panda.urdf'


def paper_pair(friction=True, **changes):
    """(FlexibleJointArm, MujocoArm) of the paper's arm, with the same changes to both."""
    arm_params = load_simulator_params(CONFIG / 'simulator.yaml')
    model_params = make_plant(CONFIG / 'simulator_paper_mjcf.yaml').params.to_mapping()
    if not friction:
        arm_params = arm_params.replace(coulomb_friction=(0.0, 0.0))
        model_params.update(coulomb_friction=0.0)
    fj_changes = {k: v for k, v in changes.items() if k != 'timestep'}
    model_params.update(changes)
    return (FlexibleJointArm(arm_params.replace(**fj_changes)),
            MujocoArm(ModelArmParams(**model_params)))


# ---------------------------------------------------------------------- the paper's arm
def test_paper_mjcf_is_the_2_joint_arm():
    fj, mj = paper_pair()
    assert mj.joint_names == fj.joint_names == ('joint1', 'joint2')
    np.testing.assert_array_equal(mj.effort_limit, fj.effort_limit)
    np.testing.assert_array_equal(mj.initial_positions, fj.params.initial_positions)
    assert mj.elastic
    rng = np.random.default_rng(0)
    for q in rng.uniform(-math.pi, math.pi, (20, 2)):
        np.testing.assert_allclose(mj.gravity_torque(q), fj.gravity_torque(q), rtol=1e-12,
                                   atol=1e-12)
    # the cable preload of the static equilibrium, phi = q0 + g(q0) / k_p
    np.testing.assert_allclose(mj.phi, fj.phi, rtol=1e-12)


def test_paper_mjcf_holds_as_flexible_joint_arm():
    fj, mj = paper_pair()
    hold = fj.gravity_torque()
    np.testing.assert_allclose(mj.measure()[2], fj.measure()[2], rtol=1e-14)
    for _ in range(1000):
        fj.step(hold)
        mj.step(hold)
    np.testing.assert_allclose(mj.q, fj.q, atol=1e-9)
    np.testing.assert_allclose(mj.phi, fj.phi, atol=1e-9)
    np.testing.assert_array_equal(mj.measure()[0], fj.measure()[0])


def test_paper_mjcf_free_fall_converges_to_flexible_joint_arm_at_first_order():
    # Torque-free fall for 0.3 s without Coulomb friction (its stiff tanh is tested on its
    # own, test_plant_mujoco.py), so that the step's first-order error shows alone.
    # FlexibleJointArm's RK4 at 0.1 ms is the reference; MuJoCo's semi-implicit Euler is a
    # first-order method, so its deviation halves with the timestep.
    def deviation(h):
        fj, mj = paper_pair(friction=False, timestep=h, encoder_resolution_deg=0.0)
        fj.reset([0.3, 0.2])
        mj.reset([0.3, 0.2])
        worst = 0.0
        for _ in range(300):
            fj.step([0.0, 0.0])
            mj.step([0.0, 0.0])
            worst = max(worst, float(np.max(np.abs(mj.q - fj.q))))
        return worst

    coarse, fine = deviation(0.0005), deviation(0.00025)
    assert coarse < 2e-3  # [rad], over a fall of some 0.9 rad
    assert 1.8 < coarse / fine < 2.2


def _closed_loop_pair(kind, period, friction):
    fj, mj = paper_pair(friction=friction)
    params = load_params_file(CONFIG / f'{kind}.yaml', 'controller')
    spec = RunSpec(kind, 'one', period)
    return [run_plant(kind, params, arm, spec.reference(), spec.duration_s, spec.window_s)[1]
            for arm in (fj, mj)]


def _assert_within_5_percent(reference, model):
    assert not reference['diverged'] and not model['diverged']
    np.testing.assert_allclose(model['rmse_deg'], reference['rmse_deg'], rtol=0.05)
    np.testing.assert_allclose(model['effort_rms'], reference['effort_rms'], rtol=0.05)


@pytest.mark.parametrize('kind, period', [
    ('aitsm', 20.0), pytest.param('aitsm', 40.0, marks=pytest.mark.slow), ('itsm', 20.0)])
def test_paper_mjcf_closed_loop_matches_flexible_joint_arm(kind, period):
    # The shipped files, with the tanh Coulomb friction of eq. (2) the simulator adds to
    # the MJCF arm: within 5 % at the fast and the slow period, where the arm creeps
    # through the velocity reversals (measured by bench/paper_mjcf_match.py: at most
    # 1.6 % in RMS error, 2.8 % in RMS torque; docs/simulator.md).
    reference, model = _closed_loop_pair(kind, period, friction=True)
    _assert_within_5_percent(reference, model)


@pytest.mark.slow
@pytest.mark.parametrize('kind, period', [('aitsm', 40.0), ('itsm', 20.0)])
def test_paper_mjcf_closed_loop_without_coulomb_friction(kind, period):
    # Without Coulomb friction the runs agree to well within 5 % at the slowest period too
    # (measured: 0.5 %, the encoder's quantization steps).
    reference, model = _closed_loop_pair(kind, period, friction=False)
    _assert_within_5_percent(reference, model)
    np.testing.assert_allclose(model['rmse_deg'], reference['rmse_deg'], rtol=0.02)


def test_plant_loop_on_flexible_joint_arm_is_run_offline():
    # The loop of a law and any plant gives run_offline's numbers on the paper's arm.
    params = load_params_file(CONFIG / 'aitsm.yaml', 'controller')
    arm_params = load_simulator_params(CONFIG / 'simulator.yaml')
    spec = RunSpec('aitsm', 'test', 1.0)
    record = run_offline(spec, params, arm_params)
    series, metrics = run_plant('aitsm', params, FlexibleJointArm(arm_params),
                                spec.reference(), spec.duration_s, spec.window_s)
    for key in ('q', 'q_true', 'tau', 'effort', 'theta', 'k_hat', 'rho3_hat', 's'):
        np.testing.assert_array_equal(series[key], record.series[key], err_msg=key)
    mask = record.series['t'] >= 1.0
    e = record.series['qd'][mask] - record.series['q'][mask]
    np.testing.assert_allclose(metrics['rmse_deg'], np.degrees(np.sqrt(np.mean(e ** 2, 0))),
                               rtol=1e-12)
    assert metrics['scored_ticks'] == int(mask.sum())


def test_plant_loop_fast_path_is_the_generic_one():
    # MujocoArm's fast path in the loop gives the numbers of its public step / measure.
    params = dict(load_params_file(CONFIG / 'aitsm.yaml', 'controller'))
    spec = RunSpec('aitsm', 'test', 1.0)

    class Public:
        """The arm seen only through the Plant interface (no fast path)."""

        def __init__(self, arm):
            self._arm = arm

        def __getattr__(self, name):
            return getattr(self._arm, name)

    arm = make_plant(CONFIG / 'simulator_paper_mjcf.yaml')
    fast, _ = run_plant('aitsm', params, arm, spec.reference(), spec.duration_s)
    generic, _ = run_plant('aitsm', params, Public(arm), spec.reference(), spec.duration_s)
    for key in ('q', 'q_true', 'tau', 'effort'):
        np.testing.assert_array_equal(fast[key], generic[key], err_msg=key)


def test_plant_loop_stops_a_diverging_run():
    params = dict(load_params_file(CONFIG / 'aitsm.yaml', 'controller'))
    arm = make_plant(CONFIG / 'simulator_paper_mjcf.yaml')
    spec = RunSpec('aitsm', 'test', 4.0)
    # a bound below the reference's 30 degrees: "diverged" once the arm follows it
    _, metrics = run_plant('aitsm', params, arm, spec.reference(), spec.duration_s,
                           divergence_bound_rad=0.2)
    assert metrics['diverged']
    assert metrics['ticks'] < round(spec.duration_s / arm.dt)
    assert 0.0 < metrics['diverged_at_s'] < 2.0


# ---------------------------------------------------------------------- the Panda URDF
def _rpy_matrix(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _floats(text, default='0 0 0'):
    return np.array([float(v) for v in (text or default).split()])


def _urdf_tree(path):
    """Links (mass, com, inertia tensor) and joints of a URDF, read with ElementTree."""
    root = ET.parse(path).getroot()
    links = {}
    for link in root.iter('link'):
        inertial = link.find('inertial')
        if inertial is None:
            continue
        origin = inertial.find('origin')
        inertia = inertial.find('inertia').attrib
        tensor = np.array([[float(inertia['i' + ''.join(sorted(a + b, key='xyz'.index))])
                            for b in 'xyz'] for a in 'xyz'])
        links[link.get('name')] = {
            'mass': float(inertial.find('mass').get('value')),
            'com': _floats(origin.get('xyz') if origin is not None else None),
            'rpy': _floats(origin.get('rpy') if origin is not None else None),
            'inertia': tensor,
        }
    joints = []
    for joint in root.iter('joint'):
        origin = joint.find('origin')
        axis = joint.find('axis')
        joints.append({
            'name': joint.get('name'), 'type': joint.get('type'),
            'parent': joint.find('parent').get('link'), 'child': joint.find('child').get('link'),
            'xyz': _floats(origin.get('xyz') if origin is not None else None),
            'rpy': _floats(origin.get('rpy') if origin is not None else None),
            'axis': _floats(axis.get('xyz') if axis is not None else None, '1 0 0'),
            'limit': joint.find('limit'),
        })
    return links, joints


def _urdf_gravity_torque(path, q_by_name, gravity=(0.0, 0.0, -9.81)):
    """Holding torque of each revolute joint: minus the generalized gravity force,
    sum over the links below it of (z_i x (c_k - p_i)) . m_k g, by forward kinematics."""
    links, joints = _urdf_tree(path)
    children = {}
    for j in joints:
        children.setdefault(j['parent'], []).append(j)
    frames = {}  # link -> (R, p) in the world
    axes = {}  # joint -> (z, p) in the world
    child_links = {j['child'] for j in joints}
    roots = [name for name in {j['parent'] for j in joints} if name not in child_links]
    stack = [(roots[0], np.eye(3), np.zeros(3))]
    below = {}  # joint -> links below it
    path_joints = {roots[0]: []}
    while stack:
        name, rot, pos = stack.pop()
        frames[name] = (rot, pos)
        for j in children.get(name, []):
            r = rot @ _rpy_matrix(j['rpy'])
            p = pos + rot @ j['xyz']
            if j['type'] in ('revolute', 'continuous'):
                axes[j['name']] = (r @ j['axis'], p)
                r = r @ _rotation_about(j['axis'], q_by_name[j['name']])
            path_joints[j['child']] = path_joints[name] + (
                [j['name']] if j['type'] in ('revolute', 'continuous') else [])
            stack.append((j['child'], r, p))
    for link, joint_names in path_joints.items():
        for jn in joint_names:
            below.setdefault(jn, []).append(link)
    g = np.array(gravity)
    torque = {}
    for jn, (z, p) in axes.items():
        total = 0.0
        for link in below[jn]:
            if link not in links:
                continue
            rot, pos = frames[link]
            com = pos + rot @ links[link]['com']
            total += np.dot(np.cross(z, com - p), links[link]['mass'] * g)
        torque[jn] = -total
    return torque


def _rotation_about(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


@pytest.fixture(scope='module')
def panda():
    return make_plant(CONFIG / 'simulator_panda.yaml')


def test_panda_joints_and_effort_limits_come_from_the_urdf(panda):
    _, joints = _urdf_tree(PANDA_URDF)
    revolute = [j for j in joints if j['type'] == 'revolute']
    assert panda.joint_names == tuple(j['name'] for j in revolute)
    assert panda.n_joints == 7
    np.testing.assert_array_equal(panda.effort_limit,
                                  [float(j['limit'].get('effort')) for j in revolute])
    np.testing.assert_array_equal(panda.effort_limit, [87.0] * 4 + [12.0] * 3)
    model = panda.model
    for j in revolute:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j['name'])
        np.testing.assert_array_equal(model.jnt_range[jid], [float(j['limit'].get('lower')),
                                                              float(j['limit'].get('upper'))])
        assert model.dof_damping[model.jnt_dofadr[jid]] == 0.003


def test_panda_inertials_are_the_urdf_values(panda):
    # MuJoCo keeps each moving link's mass, centre of mass and inertia tensor (as principal
    # axes); it fuses the links fixed to link 7 (flange, hand, fingers) into link 7.
    links, _ = _urdf_tree(PANDA_URDF)
    model = panda.model
    for i in range(1, 7):
        name = f'panda_link{i}'
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        assert model.body_mass[bid] == links[name]['mass']
        np.testing.assert_allclose(model.body_ipos[bid], links[name]['com'], rtol=0, atol=1e-15)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.body_iquat[bid])
        rot = rot.reshape(3, 3)
        tensor = rot @ np.diag(model.body_inertia[bid]) @ rot.T
        np.testing.assert_allclose(tensor, links[name]['inertia'], rtol=0, atol=1e-12)
    fused = ['panda_link7', 'panda_link8', 'panda_hand', 'panda_hand_tcp', 'panda_leftfinger',
             'panda_rightfinger']
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, 'panda_link7')
    np.testing.assert_allclose(model.body_mass[bid], sum(links[n]['mass'] for n in fused),
                               rtol=1e-15)


def test_panda_gravity_torque_against_forward_kinematics(panda):
    _, joints = _urdf_tree(PANDA_URDF)
    names = [j['name'] for j in joints if j['type'] == 'revolute']
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, 7)
        expected = _urdf_gravity_torque(PANDA_URDF, dict(zip(names, q, strict=True)))
        np.testing.assert_allclose(panda.gravity_torque(q), [expected[n] for n in names],
                                   rtol=1e-9, atol=1e-9)


def test_panda_urdf_against_its_mjcf_export(panda, tmp_path):
    # The same arm written out as MJCF by MuJoCo (6 significant digits) and loaded again.
    exported = tmp_path / 'panda.xml'
    mujoco.mj_saveLastXML(str(exported), panda.model)
    text = exported.read_text()
    # the joints carry actuatorfrcrange; an MJCF arm is driven by motor actuators
    motors = ''.join(f'<motor joint="{n}" ctrlrange="{-lim:g} {lim:g}"/>'
                     for n, lim in zip(panda.joint_names, panda.effort_limit, strict=True))
    exported.write_text(text.replace('</mujoco>', f'<actuator>{motors}</actuator></mujoco>'))
    mjcf = MujocoArm(ModelArmParams(model_file=str(exported), timestep=0.001,
                                    initial_positions=list(panda.initial_positions)))
    assert mjcf.joint_names == panda.joint_names
    np.testing.assert_array_equal(mjcf.effort_limit, panda.effort_limit)
    rng = np.random.default_rng(4)
    for q in rng.uniform(-1.5, 1.5, (10, 7)):
        np.testing.assert_allclose(mjcf.gravity_torque(q), panda.gravity_torque(q),
                                   rtol=1e-4, atol=1e-4)
    for arm in (panda, mjcf):
        arm.reset()
    hold = panda.gravity_torque()
    tau = hold + 0.5 * np.sin(np.arange(7))
    for _ in range(300):
        panda.step(tau)
        mjcf.step(tau)
    np.testing.assert_allclose(mjcf.q, panda.q, atol=1e-4)


def test_panda_holds_its_ready_pose(panda):
    panda.reset()
    hold = panda.gravity_torque()
    np.testing.assert_array_equal(panda.measure()[2], hold)
    for _ in range(1000):
        panda.step(hold)
    np.testing.assert_allclose(panda.q, panda.initial_positions, atol=1e-9)


def test_panda_controller_holds_with_the_law():
    # The AITSM law at 7 joints on the Panda through the plant loop: it holds the ready
    # pose against gravity (a smoke test of the n-joint closed loop, not tuned gains).
    panda = make_plant(CONFIG / 'simulator_panda.yaml')
    params = dict(load_params_file(CONFIG / 'aitsm.yaml', 'controller'))
    for key, value in list(params.items()):
        if isinstance(value, list) and len(value) == 2 and key != 'joint_names':
            params[key] = [value[0]] * 7
    params['joint_names'] = list(panda.joint_names)
    params['effort_limit'] = panda.effort_limit.tolist()
    make_controller('aitsm', params, panda.dt)  # valid for 7 joints

    class Hold:
        def sample(self, t):
            q0 = panda.initial_positions
            return (np.tile(q0, (len(t), 1)), np.zeros((len(t), 7)), np.zeros((len(t), 7)))

    _, metrics = run_plant('aitsm', params, panda, Hold(), 2.0)
    assert not metrics['diverged']
    assert np.all(metrics['maxe_true_deg'] < 1.0)


def test_paper_mjcf_payload_is_flexible_joint_arms():
    # The point payload at the model's 'payload' site, the tip of link 2: the same gravity
    # torque and mass matrix as the 2-joint model's tip payload, set live.
    fj, mj = paper_pair()
    rng = np.random.default_rng(5)
    for payload in (0.5, 2.0, 0.0):
        fj.payload_kg = payload
        mj.payload_kg = payload
        assert mj.payload_kg == payload
        for q in rng.uniform(-math.pi, math.pi, (5, 2)):
            np.testing.assert_allclose(mj.gravity_torque(q), fj.gravity_torque(q),
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(mj.mass_matrix(q), fj.mass_matrix(q), rtol=1e-12,
                                       atol=1e-14)
    np.testing.assert_array_equal(mj.model.body_mass[1:], [2.5, 1.2])  # back to the model
    with pytest.raises(ValueError, match=r"parameter 'payload_kg' = -1.0 is out of range"):
        mj.payload_kg = -1.0
    assert mj.payload_kg == 0.0


def test_payload_taken_up_live_sags_the_held_arm():
    fj, mj = paper_pair(encoder_resolution_deg=0.0)
    hold = mj.gravity_torque()
    mj.payload_kg = 0.5
    for _ in range(20):
        mj.step(hold)
    assert mj.q[0] < mj.initial_positions[0] - 1e-4  # the held torque no longer holds it


def test_panda_payload_at_the_hand():
    panda = make_plant(CONFIG / 'simulator_panda.yaml')
    q = panda.initial_positions
    base = panda.gravity_torque(q)
    panda.payload_kg = 1.0
    loaded = panda.gravity_torque(q)
    # 1 kg more at link 7's centre of mass: joint 1's axis is vertical, so no torque on it
    np.testing.assert_allclose(loaded[0], 0.0, atol=1e-9)
    assert abs(loaded[1] - base[1]) > 1.0  # the shoulder carries it: about 1 kg x 9.81 x 0.3 m
    panda.payload_kg = 0.0
    np.testing.assert_allclose(panda.gravity_torque(q), base, rtol=1e-12, atol=1e-12)
