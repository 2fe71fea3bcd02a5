"""The controller holds the arm and follows JointTrajectory messages: real processes.

The simulator and the controller run as two processes with the shipped params files
(``reference: hold``), in lockstep simulation time, in a random ROS_DOMAIN_ID and namespace of
their own. The test sends
trajectories on ``controller/joint_trajectory`` and reads ``controller/state``,
``diagnostics`` and the controller's log:

- with no trajectory the arm holds its start pose;
- a three-point quintic trajectory is followed and its last point reached;
- a trajectory sent mid-way replaces the running one without a jump in qd;
- each kind of bad trajectory is refused with its reason, and the motion goes on;
- ``goto`` moves the arm and reports the final error.
"""

import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.control.realtime import scheduled
from aitsm_control.control.state_layout import decode_state
from aitsm_control.ros.qos import reference_qos
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
ENCODER_STEP = math.radians(0.045)
START_TIMEOUT = 60.0
JOINTS = ['joint1', 'joint2']
#: The proposed law with the gains `tune` found for this arm. With the paper's gains the arm
#: hunts about a held point (stick-slip on the links' Coulomb friction: |q - qd| up to
#: 0.27 deg on joint 1 for aitsm, 0.31 deg for itsm, measured with this test), so the 0.2 deg
#: final-position check is made with the tuned ones; `bench/trajectory_tracking.py` measures
#: both laws with both gain sets.
CONTROLLER_CONFIG = os.environ.get('TRAJECTORY_TEST_CONFIG', 'aitsm_tuned.yaml')
#: Longest wait for one step of a test [s, wall]: lockstep time runs as fast as the two
#: processes step, which on a loaded machine can be many times slower than real time.
WAIT_S = 180.0
#: The final position is judged over this window after the end time [s].
SETTLE_WINDOW_S = (0.5, 1.0)

pytestmark = pytest.mark.slow


class Probe(BackgroundNode):
    """Sends trajectories; keeps every state row and the controller's diagnostics."""

    def __init__(self, domain, namespace):
        super().__init__('probe', namespace, domain, executor='single')
        self.states = []
        self.diagnostics = {}
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._on_state,
                                      qos)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, 10)
        self.pub = self.node.create_publisher(JointTrajectory, 'controller/joint_trajectory',
                                              reference_qos())
        self.start()

    def _on_state(self, msg):
        self.states.append(decode_state(msg.data, msg.layout))

    def _on_diag(self, msg):
        for status in msg.status:
            if 'controller' in status.name and 'safety' not in status.name \
                    and 'timing' not in status.name:
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics['_message'] = status.message

    def wait(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f'timed out waiting for {what}')

    def t(self):
        return self.states[-1]['t'][0] if self.states else -1.0

    def send(self, times, positions, velocities=None, accelerations=None, names=JOINTS,
             stamp=None):
        msg = JointTrajectory()
        msg.joint_names = list(names)
        if stamp is not None:
            msg.header.stamp = stamp
        for k, t in enumerate(times):
            ns = int(round(t * 1e9))
            p = JointTrajectoryPoint(positions=[float(x) for x in positions[k]],
                                     time_from_start=Duration(sec=ns // 10**9,
                                                              nanosec=ns % 10**9))
            if velocities is not None:
                p.velocities = [float(x) for x in velocities[k]]
            if accelerations is not None:
                p.accelerations = [float(x) for x in accelerations[k]]
            msg.points.append(p)
        self.pub.publish(msg)

    def rows(self, since_t, key):
        return np.array([s[key] for s in self.states if s['t'][0] >= since_t])


def start_nodes(procs, namespace, sim_params, controller_params, lockstep, priority=0,
                controller_args=()):
    """Start ``simulator`` and ``controller`` in ``procs`` from their params files.

    The simulator holds its first tick until the controller's state has a subscriber (the
    test's probe). ``lockstep``: the simulator steps on each command and the controller on
    each (reliable) sample, on the simulation's clock; else both run on their wall clocks.
    ``priority``: SCHED_FIFO priority of both processes from their first instruction, 0 =
    normal.
    """
    sim = ['--params-file', str(sim_params), '-p', 'start_subscribers:=1',
           '-p', 'start_topic:=controller/state']
    ctl = ['--params-file', str(controller_params), *controller_args]
    if lockstep:
        sim += ['-p', 'lockstep:=true', '-p', 'lockstep_timeout_s:=10.0']
        ctl += ['-p', 'trigger:=state', '-p', 'use_sim_time:=true',
                '-p', f'qos_overrides.{namespace}/joint_states.subscription.reliability:='
                'reliable']
    with scheduled(priority):
        procs.start('simulator', 'aitsm_control.nodes.simulator', sim)
        procs.start('controller', 'aitsm_control.nodes.controller', ctl)


@pytest.fixture(scope='module')
def arm(tmp_path_factory):
    """Simulator + controller (proposed law, reference: hold) and a probe, for the module."""
    tmp = tmp_path_factory.mktemp('trajectory')
    domain = domain_ids(1)[0]
    namespace = f'/traj{random.SystemRandom().getrandbits(40):010x}'
    probe = Probe(domain, namespace)
    procs = RunProcesses(namespace, domain, tmp)
    # Lockstep simulation time (docs/trials.md): the simulator steps on each command, the
    # controller steps on each sample, and both keep the simulation's time, so that a stall of
    # a process on a shared machine pauses the arm instead of dropping it. Everything the
    # tests check (the reference, the tracking) is on that clock.
    start_nodes(procs, namespace, CONFIG / 'simulator.yaml', CONFIG / CONTROLLER_CONFIG,
                lockstep=True, controller_args=['-p', 'position_limits_lower:=[-3.0, -3.0]',
                                                '-p', 'position_limits_upper:=[3.0, 3.0]',
                                                '-p', 'velocity_limit:=[2.0, 2.0]'])
    try:
        probe.wait(lambda: probe.t() >= 0.0 and probe.node.count_subscribers(
            'controller/joint_trajectory') > 0, START_TIMEOUT, 'the controller')
        yield {'probe': probe, 'procs': procs, 'tmp': tmp, 'domain': domain,
               'namespace': namespace}
    finally:
        codes = (procs.stop('controller', 15.0), procs.stop('simulator', 15.0))
        probe.close()
    assert codes == (0, 0), (tmp / 'controller.log').read_text(errors='replace')


def controller_log(arm):
    return (arm['tmp'] / 'controller.log').read_text(errors='replace')


def test_holds_its_start_pose_with_no_trajectory(arm):
    probe = arm['probe']
    probe.wait(lambda: probe.t() >= 2.0, WAIT_S, '2 s of holding')
    q = probe.rows(0.0, 'q')
    qd = probe.rows(0.0, 'qd')
    dqd = probe.rows(0.0, 'dqd')
    # The reference is the first measured position, at rest, the whole time.
    np.testing.assert_array_equal(qd, np.broadcast_to(qd[0], qd.shape))
    np.testing.assert_array_equal(dqd, 0.0)
    np.testing.assert_array_equal(qd[0], q[0])
    drift = np.degrees(np.abs(q - q[0]).max(axis=0))
    print(f'holding: max |q - q0| over 2 s = {drift.round(4)} deg')
    assert np.all(np.abs(q - q[0]) <= 2 * ENCODER_STEP + 1e-12), drift


def _follow(probe, t_from, duration):
    probe.wait(lambda: probe.t() >= t_from + duration, WAIT_S + 30.0 * duration,
               'the trajectory')


def test_a_three_point_quintic_trajectory_is_followed_to_its_end(arm):
    probe = arm['probe']
    t_sent = probe.t()
    targets = np.radians([[10.0, -5.0], [20.0, 5.0], [5.0, 0.0]])
    zeros = np.zeros((3, 2))
    probe.send([1.0, 2.0, 3.5], targets, velocities=[[0.1, 0.05], [0.0, -0.05], [0, 0]],
               accelerations=zeros)
    lo, hi = SETTLE_WINDOW_S
    _follow(probe, t_sent, 3.5 + hi)
    e = probe.rows(t_sent, 'e')
    q = np.array([s['q'] for s in probe.states
                  if t_sent + 3.5 + lo <= s['t'][0] <= t_sent + 3.5 + hi])
    assert len(q) > 100
    final = np.degrees(np.abs(q - targets[-1]).max(axis=0))
    print(f'three-point quintic: max |e| = {np.degrees(np.abs(e).max(axis=0)).round(3)} deg, '
          f'RMS {np.degrees(np.sqrt((e ** 2).mean(axis=0))).round(3)} deg, final |q - q_end| '
          f'{final.round(3)} deg')
    assert np.all(final < 0.2), final
    qd_end = probe.rows(t_sent + 3.5 + lo, 'qd')
    np.testing.assert_allclose(qd_end, np.broadcast_to(targets[-1], qd_end.shape), rtol=0,
                               atol=1e-12)
    # The diagnostics report the finished trajectory and its largest error.
    probe.wait(lambda: probe.diagnostics.get('trajectory_active') == 'false', WAIT_S,
               'diagnostics of the finished trajectory')
    worst = [float(v) for v in probe.diagnostics['last_trajectory_max_error_deg'].split(',')]
    assert max(worst) < 5.0, worst


def test_a_replacement_mid_way_changes_course_without_a_jump(arm):
    probe = arm['probe']
    t_sent = probe.t()
    zeros = np.zeros((1, 2))
    probe.send([3.0], np.radians([[-20.0, 10.0]]), velocities=zeros, accelerations=zeros)
    probe.wait(lambda: probe.t() >= t_sent + 1.5, WAIT_S, 'half of the first trajectory')
    t_second = probe.t()
    probe.send([1.5], np.radians([[0.0, -10.0]]), velocities=zeros, accelerations=zeros)
    _follow(probe, t_second, 2.0)
    rows = [s for s in list(probe.states) if s['t'][0] >= t_sent]   # one snapshot
    qd, dqd = np.array([s['qd'] for s in rows]), np.array([s['dqd'] for s in rows])
    dt = np.diff([s['t'][0] for s in rows])[:, None]
    # Quintic segments from the desired state in force: from one tick to the next, qd moves
    # no further than its speed allows over the time between them (late ticks included),
    # never a jump. A jump of 0.01 deg would break this by far.
    allowed = np.maximum(np.abs(dqd[1:]), np.abs(dqd[:-1])) * dt * 1.01 + 1e-9
    excess = np.abs(np.diff(qd, axis=0)) - allowed
    assert np.all(excess <= 0.0), np.degrees(excess.max(axis=0))
    assert np.abs(dqd).max() > 0.1   # it moved
    np.testing.assert_allclose(qd[-1], np.radians([0.0, -10.0]), rtol=0, atol=1e-12)


BAD = [
    ('unknown joint', dict(names=['joint1', 'elbow']), 'elbow'),
    ('missing joint', dict(names=['joint1'], positions=[[0.1]]), 'joint2'),
    ('duplicate names', dict(names=['joint1', 'joint1']), 'joint1'),
    ('non-increasing times', dict(times=[1.0, 1.0], positions=[[0.1, 0.1], [0.2, 0.2]]),
     'time'),
    ('negative time', dict(times=[-1.0]), 'time'),
    ('length mismatch', dict(positions=[[0.1]]), 'position'),
    ('NaN', dict(positions=[[math.nan, 0.0]]), 'finite'),
    ('outside the position limits', dict(positions=[[4.0, 0.0]]), 'position_max'),
    ('too fast for velocity_limit', dict(times=[0.05], positions=[[0.5, 0.0]]), 'velocity'),
]


_SIGN = [1.0]


@pytest.mark.parametrize('what, change, reason', BAD, ids=[b[0] for b in BAD])
def test_a_bad_trajectory_is_refused_and_the_motion_goes_on(arm, what, change, reason):
    probe = arm['probe']
    # A slow motion in progress that the refusal must not disturb, each case the other way.
    _SIGN[0] = -_SIGN[0]
    start = np.array(probe.states[-1]['qd'])
    target = np.radians([8.0, -8.0]) * _SIGN[0]
    t_sent = probe.t()
    zeros = np.zeros((1, 2))
    probe.send([2.0], [target], velocities=zeros, accelerations=zeros)
    probe.wait(lambda: np.all(np.abs(probe.states[-1]['qd'] - start) > np.radians(1.0)),
               WAIT_S, 'the motion to start')
    before = int(probe.diagnostics.get('trajectories_rejected', 0))
    kwargs = dict(times=[1.0], positions=[[0.1, 0.1]], names=JOINTS)
    kwargs.update(change)
    probe.send(kwargs.pop('times'), kwargs.pop('positions'), **kwargs)
    probe.wait(lambda: int(probe.diagnostics.get('trajectories_rejected', 0)) > before,
               WAIT_S, f'the refusal of {what}')
    assert reason in probe.diagnostics['last_trajectory_rejection'], probe.diagnostics
    assert 'refused a JointTrajectory' in controller_log(arm)
    probe.wait(lambda: np.all(probe.states[-1]['qd'] == target), WAIT_S, 'the motion to end')
    # The motion went from its start to its target and nowhere else.
    qd = np.array([s['qd'] for s in list(probe.states) if s['t'][0] >= t_sent])
    lo, hi = np.minimum(start, target), np.maximum(start, target)
    assert np.all((qd >= lo - 1e-9) & (qd <= hi + 1e-9)), np.degrees([qd.min(0), qd.max(0)])


def test_goto_moves_the_arm_and_reports_the_final_error(arm):
    env_cmd = [sys.executable, '-m', 'aitsm_control.nodes.goto', '--deg', '12', '-6',
               '--duration', '1.5', '--wait', '60', '--ros-args',
               '-r', f'__ns:={arm["namespace"]}']
    env = dict(os.environ, ROS_DOMAIN_ID=str(arm['domain']))
    out = subprocess.run(env_cmd, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'final error [deg]' in out.stdout and 'reached' in out.stdout, out.stdout
    # The probe may be behind the controller on a loaded machine: let it catch up.
    probe = arm['probe']
    target = np.radians([12.0, -6.0])
    probe.wait(lambda: np.allclose(probe.states[-1]['qd'], target, rtol=0, atol=1e-12),
               WAIT_S, 'the probe to see the end of the move')
    t_end = probe.t()
    probe.wait(lambda: probe.t() >= t_end + 0.5, WAIT_S, 'the settle')
    np.testing.assert_allclose(np.degrees(probe.states[-1]['q']), [12.0, -6.0], rtol=0,
                               atol=0.5)
