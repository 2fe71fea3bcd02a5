"""Arms of 1, 3 and 7 joints from model files, through the real nodes: hold, goto, trajectory.

The simulator runs a MuJoCo arm from a simulator params file with ``model_file`` (the 1-joint
pendulum and the 3-joint planar arm of ``test/models``, the 7-joint Franka Panda of
``config/``), the controller the proposed law with the gains ``tune`` found for that arm;
both are separate processes in a ROS domain and namespace of their own
(:class:`~aitsm_control.trials.processes.RunProcesses`), in lockstep simulation time as in
``test/test_trajectory_node.py``. For each arm:

- with no trajectory the arm holds its start pose (the simulator's ``initial_positions``);
- a two-point quintic trajectory on ``controller/joint_trajectory`` is followed to its end;
- ``goto`` moves every joint and reports the final error.

The 7-joint arm also holds and moves on wall time at 1 kHz, both nodes on their timers.
"""

import math
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_trajectory_node import Probe, start_nodes

from aitsm_control.core.params_file import load_params_file
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / 'test' / 'models'
CONFIG = REPO / 'config'
ENCODER_STEP = math.radians(0.045)
START_TIMEOUT = 120.0
#: Longest wait for one step of a test [s, wall]: lockstep time runs as fast as the two
#: processes step (a 7-joint MuJoCo arm steps slower than the paper's arm).
WAIT_S = 300.0

#: name: (simulator params file, controller params file)
ARMS = {
    'pendulum': (MODELS / 'simulator_pendulum.yaml', MODELS / 'aitsm_pendulum.yaml'),
    'planar3': (MODELS / 'simulator_planar3.yaml', MODELS / 'aitsm_planar3.yaml'),
    'panda': (CONFIG / 'simulator_panda.yaml', CONFIG / 'panda_aitsm.yaml'),
}
#: Move of every joint from its start by this much [deg], in the trajectory and goto tests.
MOVE_DEG = 5.0
#: Final |q - target| allowed after the move [deg], over the second half of a settle of
#: SETTLE_S [s]: five encoder counts (0.045 deg each).
FINAL_TOLERANCE_DEG = 5 * 0.045 + 1e-9
SETTLE_S = 1.5
#: Drift allowed while holding [rad]: the encoder's quantization and a count of hunting.
HOLD_TOLERANCE = 2 * ENCODER_STEP + 1e-12

#: SCHED_FIFO priority of both nodes in real time (test_realtime_arm.py's).
NODE_PRIORITY = 20

pytestmark = pytest.mark.slow


def _joint_names(controller_params):
    return list(load_params_file(controller_params, 'controller')['joint_names'])


def _start_pose(sim_params):
    return np.array(load_params_file(sim_params, 'simulator')['initial_positions'], float)


@pytest.fixture(scope='module', params=sorted(ARMS))
def arm(request, tmp_path_factory):
    """Simulator + controller of one arm in lockstep (reference: hold), and a probe."""
    name = request.param
    sim_params, controller_params = ARMS[name]
    tmp = tmp_path_factory.mktemp(f'arm_{name}')
    domain = domain_ids(1)[0]
    namespace = f'/arm{random.SystemRandom().getrandbits(40):010x}'
    probe = Probe(domain, namespace)
    procs = RunProcesses(namespace, domain, tmp)
    start_nodes(procs, namespace, sim_params, controller_params, lockstep=True)
    try:
        probe.wait(lambda: probe.t() >= 0.0 and probe.node.count_subscribers(
            'controller/joint_trajectory') > 0, START_TIMEOUT, 'the controller')
        yield {'name': name, 'probe': probe, 'tmp': tmp, 'domain': domain,
               'namespace': namespace, 'names': _joint_names(controller_params),
               'q0': _start_pose(sim_params)}
    finally:
        codes = (procs.stop('controller', 15.0), procs.stop('simulator', 15.0))
        probe.close()
    assert codes == (0, 0), (tmp / 'controller.log').read_text(errors='replace')


def test_the_arm_holds_its_start_pose(arm):
    probe = arm['probe']
    probe.wait(lambda: probe.t() >= 2.0, WAIT_S, '2 s of holding')
    q = probe.rows(0.0, 'q')
    qd = probe.rows(0.0, 'qd')
    assert q.shape[1] == len(arm['names'])
    # The controller holds the first measured position: the simulator's start pose,
    # quantized by the encoder.
    np.testing.assert_array_equal(qd, np.broadcast_to(qd[0], qd.shape))
    np.testing.assert_allclose(q[0], arm['q0'], rtol=0, atol=ENCODER_STEP)
    drift = np.abs(q - q[0]).max(axis=0)
    print(f'{arm["name"]}: holding, max |q - q0| over 2 s = {np.degrees(drift).round(4)} deg')
    assert np.all(drift <= HOLD_TOLERANCE), np.degrees(drift)


def test_a_trajectory_is_followed_to_its_end(arm):
    probe = arm['probe']
    n = len(arm['names'])
    t_sent = probe.t()
    start = np.array(probe.states[-1]['qd'])
    signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    middle = start + np.radians(MOVE_DEG) * signs
    end = start - 0.5 * np.radians(MOVE_DEG) * signs
    zeros = np.zeros((2, n))
    probe.send([1.5, 3.0], [middle, end], velocities=zeros, accelerations=zeros,
               names=arm['names'])
    probe.wait(lambda: np.allclose(probe.states[-1]['qd'], end, rtol=0, atol=1e-12),
               WAIT_S + 120.0, 'the end of the trajectory')
    t_end = probe.t()
    probe.wait(lambda: probe.t() >= t_end + SETTLE_S, WAIT_S, 'the settle')
    e = probe.rows(t_sent, 'e')
    settled = probe.rows(t_end + SETTLE_S / 2, 'q')
    assert len(settled) > 100
    # The desired state stays at the last point exactly once there.
    qd_end = probe.rows(t_end, 'qd')
    np.testing.assert_allclose(qd_end, np.broadcast_to(end, qd_end.shape), rtol=0, atol=1e-12)
    final = np.degrees(np.abs(settled - end).max(axis=0))
    print(f'{arm["name"]}: two-point trajectory, max |e| = '
          f'{np.degrees(np.abs(e).max(axis=0)).round(3)} deg, final |q - q_end| '
          f'{final.round(3)} deg')
    assert np.all(final <= FINAL_TOLERANCE_DEG), final
    # On the way the arm passed near the middle point, not straight to the end.
    q = probe.rows(t_sent, 'q')
    assert np.all(np.abs(q - start).max(axis=0) > np.radians(0.8 * MOVE_DEG))


def _goto(arm, target, extra=()):
    cmd = [sys.executable, '-m', 'aitsm_control.nodes.goto', '--deg',
           *[f'{x:.4f}' for x in np.degrees(target)], '--duration', '1.5', '--wait', '120',
           *extra, '--ros-args', '-r', f'__ns:={arm["namespace"]}']
    env = dict(os.environ, ROS_DOMAIN_ID=str(arm['domain']),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)


def test_goto_moves_every_joint(arm):
    probe = arm['probe']
    start = np.array(probe.states[-1]['qd'])
    target = start + np.radians(MOVE_DEG)
    out = _goto(arm, target)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'final error [deg]' in out.stdout and 'reached' in out.stdout, out.stdout
    probe.wait(lambda: np.allclose(probe.states[-1]['qd'], target, rtol=0, atol=1e-9),
               WAIT_S, 'the probe to see the end of the move')
    t_end = probe.t()
    probe.wait(lambda: probe.t() >= t_end + SETTLE_S, WAIT_S, 'the settle')
    final = np.degrees(np.abs(probe.rows(t_end + SETTLE_S / 2, 'q') - target).max(axis=0))
    print(f'{arm["name"]}: goto +{MOVE_DEG:g} deg, final |q - target| {final.round(3)} deg')
    assert np.all(final <= FINAL_TOLERANCE_DEG), final


def test_the_7_joint_arm_holds_and_moves_in_real_time(tmp_path):
    """Both nodes on wall time at 1 kHz: hold, then goto, as on a robot. At SCHED_FIFO
    priority, as the README advises on a shared machine and test_realtime_arm.py runs them:
    at normal priority a stall of a few hundred ms on a loaded 2-core machine (seen) leaves
    the arm to gravity, and the Panda falls."""
    sim_params, controller_params = ARMS['panda']
    domain = domain_ids(1)[0]
    namespace = f'/rt{random.SystemRandom().getrandbits(40):010x}'
    probe = Probe(domain, namespace)
    procs = RunProcesses(namespace, domain, tmp_path)
    start_nodes(procs, namespace, sim_params, controller_params, lockstep=False,
           priority=NODE_PRIORITY)
    arm = {'name': 'panda (real time)', 'domain': domain, 'namespace': namespace}
    try:
        probe.wait(lambda: probe.t() >= 2.0, START_TIMEOUT, '2 s of holding')
        q = probe.rows(0.0, 'q')
        drift = np.abs(q - q[0]).max(axis=0)
        print(f'panda, real time: holding, max |q - q0| over 2 s = '
              f'{np.degrees(drift).round(4)} deg')
        # Wall time: a late tick of a loaded machine costs a little tracking.
        assert np.all(drift <= 4 * ENCODER_STEP), np.degrees(drift)
        target = np.array(probe.states[-1]['qd']) + np.radians(MOVE_DEG)
        out = _goto(arm, target, ('--tolerance', '0.5'))
        assert out.returncode == 0, out.stdout + out.stderr
        assert 'reached' in out.stdout, out.stdout
    finally:
        codes = (procs.stop('controller', 15.0), procs.stop('simulator', 15.0))
        probe.close()
    assert codes == (0, 0), (tmp_path / 'controller.log').read_text(errors='replace')
