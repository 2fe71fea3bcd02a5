"""What a real arm relies on, in real time: real processes on their wall clocks.

The package's other process tests of the hold and of trajectories run on lockstep time,
where a late tick cannot happen. Here the ``simulator`` (``config/simulator.yaml``) and the
``controller`` run as a robot's would: their own timers, no ``use_sim_time``, in a random
ROS_DOMAIN_ID and namespace of their own. A listener in this process keeps the arm's
``joint_states`` (the simulator's stamps are the time base, so this process falling behind
on a loaded machine shifts nothing) and the controller's ``controller/state``:

- the start: the simulator holds the arm until the first command; from then on the
  controller alone holds it, and the arm must not move;
- a 50 ms gap of ``joint_states`` while holding (a relay in this process between the
  simulator and the controller drops every sample for 50 ms; the arm goes on meanwhile);
- a three-point JointTrajectory, a refused bad one, and ``goto``;
- ``trial --mode realtime`` tracks (``test_lockstep.py``).

Both nodes run at ``SCHED_FIFO`` :data:`NODE_PRIORITY` (as under ``chrt -f``), as the
README advises for a shared or loaded machine: at normal priority a CI machine's other work
decides whether the controller gets its ticks, and a controller that gets 40 % of them
cannot hold an arm (``bench/start_transient.py`` measures both). The tolerances are the
package's targets widened for a loaded CI machine: the point is that the arm is held, not
fine timing.
"""

import math
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.control.realtime import scheduled
from aitsm_control.control.state_layout import decode_state
from aitsm_control.ros.qos import publisher_qos, reference_qos, state_qos
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.processes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
START_TIMEOUT_S = 60.0
#: Largest |q - q_start| over the first 2 s after the first command [deg], per gain set:
#: the targets (0.3 deg tuned, 0.5 deg paper gains) with room for a loaded machine.
HOLD_TOLERANCE_DEG = {'aitsm_tuned.yaml': 0.6, 'aitsm.yaml': 1.0}
#: A 50 ms gap of joint_states while holding: the arm moves less than this [deg] ...
GAP_MOVE_DEG = 1.0
#: ... and is back within this of the held pose 2 s later [deg].
GAP_END_DEG = 0.3
#: The goal of a trajectory and of goto, 1 s after the end [deg] (target 0.2 tuned).
GOAL_TOLERANCE_DEG = 0.4
#: SCHED_FIFO priority of the nodes (0 where the OS refuses: normal priority).
NODE_PRIORITY = 20

pytestmark = pytest.mark.slow


def _deg(x):
    return np.degrees(np.asarray(x, dtype=float))


class Listener(BackgroundNode):
    """The arm's samples (stamp, q), the controller's state rows, and optionally a relay of
    ``joint_states_driver`` to ``joint_states`` that can drop samples for a while."""

    def __init__(self, domain, namespace, relay=False):
        super().__init__('listener', namespace, domain, executor='events')
        self.lock = threading.Lock()
        self.samples = []          # (stamp [s], q)
        self.states = []
        self.first_command_stamp = None
        self.gap_until = 0.0       # time.monotonic() until which the relay drops samples
        self.dropped = 0
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                          reliability=ReliabilityPolicy.RELIABLE)
        source = 'joint_states_driver' if relay else 'joint_states'
        self.node.create_subscription(JointState, source, self._on_sample, deep)
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._on_state,
                                      deep)
        self.node.create_subscription(JointState, 'joint_commands', self._on_command,
                                      state_qos())
        if relay:
            self._relay_pub = self.node.create_publisher(JointState, 'joint_states',
                                                         publisher_qos())
            self.node.create_subscription(JointState, 'joint_states_driver', self._relay,
                                          state_qos(), raw=True)
        self.traj_pub = self.node.create_publisher(JointTrajectory,
                                                   'controller/joint_trajectory',
                                                   reference_qos())
        self.start()

    def _relay(self, data):
        if time.monotonic() < self.gap_until:
            self.dropped += 1
            return
        self._relay_pub.publish(data)

    def _on_sample(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self.lock:
            self.samples.append((stamp, np.array(msg.position[:2])))

    def _on_state(self, msg):
        row = decode_state(msg.data, msg.layout)
        with self.lock:
            self.states.append(row)

    def _on_command(self, msg):
        if self.first_command_stamp is None:
            self.first_command_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def arm(self):
        """(stamps, q) of every sample so far."""
        with self.lock:
            stamps = np.array([s for s, _ in self.samples])
            q = np.array([q for _, q in self.samples])
        return stamps, q

    def last_stamp(self):
        with self.lock:
            return self.samples[-1][0] if self.samples else -math.inf

    def wait(self, predicate, timeout, what, procs=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            if procs is not None and procs.dead():
                raise AssertionError(f'{procs.dead()} exited while waiting for {what}')
            time.sleep(0.02)
        raise AssertionError(f'timed out waiting for {what}')

    def wait_until_stamp(self, t, procs):
        self.wait(lambda: self.last_stamp() >= t, START_TIMEOUT_S, f'samples up to {t:.3f}',
                  procs)

    def send(self, times, positions):
        msg = JointTrajectory(joint_names=['joint1', 'joint2'])
        for t, p in zip(times, positions, strict=True):
            ns = int(round(t * 1e9))
            msg.points.append(JointTrajectoryPoint(
                positions=[float(x) for x in p], velocities=[0.0, 0.0],
                accelerations=[0.0, 0.0],
                time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)))
        self.traj_pub.publish(msg)


class RealtimeArm:
    """Simulator and controller in real time, the simulator first, as a user starts them."""

    def __init__(self, tmp, controller_config, relay=False):
        self.domain = domain_ids(1)[0]
        self.namespace = f'/rt{random.SystemRandom().getrandbits(40):010x}'
        self.listener = Listener(self.domain, self.namespace, relay=relay)
        self.procs = RunProcesses(self.namespace, self.domain, tmp)
        self.tmp = tmp
        remap = ['-r', 'joint_states:=joint_states_driver'] if relay else []
        with scheduled(NODE_PRIORITY):
            self.procs.start('simulator', 'aitsm_control.nodes.simulator',
                             ['--params-file', str(CONFIG / 'simulator.yaml'), *remap])
        self.listener.wait(lambda: len(self.listener.samples) > 200, START_TIMEOUT_S,
                           'the held arm', self.procs)
        _, q = self.listener.arm()
        self.q_start = q[-1].copy()
        with scheduled(NODE_PRIORITY):
            self.procs.start('controller', 'aitsm_control.nodes.controller',
                             ['--params-file', str(CONFIG / controller_config)])
        self.listener.wait(lambda: self.listener.first_command_stamp is not None,
                           START_TIMEOUT_S, 'the first command', self.procs)

    def after(self, seconds, last):
        """The arm's last ``last`` seconds of samples, once ``seconds`` more have come in
        from now (counted in samples at 1 kHz: this listener may lag the arm, so its
        newest stamp is no clock; the lag is well under the margin of ``seconds - last``)."""
        n0 = len(self.listener.samples)
        n = int(seconds * 1000)
        self.listener.wait(lambda: len(self.listener.samples) >= n0 + n,
                           START_TIMEOUT_S + seconds, f'{seconds} s of samples', self.procs)
        _, q = self.listener.arm()
        return q[-int(last * 1000):]

    def window(self, t0, t1):
        """The arm's samples stamped in [t0, t1] (waits for them)."""
        self.listener.wait_until_stamp(t1, self.procs)
        stamps, q = self.listener.arm()
        keep = (stamps >= t0) & (stamps <= t1)
        return stamps[keep], q[keep]

    def close(self):
        codes = self.procs.stop_all()
        self.listener.close()
        return codes


@pytest.fixture
def realtime_arm(tmp_path):
    made = []

    def make(config, relay=False):
        made.append(RealtimeArm(tmp_path, config, relay=relay))
        return made[-1]

    yield make
    for arm in made:
        codes = arm.close()
        assert all(c == 0 for c in codes.values()), (
            codes, (tmp_path / 'controller.log').read_text(errors='replace')[-3000:])


@pytest.mark.parametrize('config', sorted(HOLD_TOLERANCE_DEG))
def test_the_arm_is_held_from_the_first_command(realtime_arm, config):
    arm = realtime_arm(config)
    t0 = arm.listener.first_command_stamp
    _, q = arm.window(t0, t0 + 2.0)
    assert len(q) > 1000                          # about 2000 samples at 1 kHz
    moved = _deg(np.abs(q - arm.q_start).max(axis=0))
    print(f'{config}: max |q - q_start| over 2 s from the first command = '
          f'{moved.round(3)} deg')
    assert np.all(moved <= HOLD_TOLERANCE_DEG[config]), moved


def test_a_50_ms_gap_of_joint_states_while_holding_costs_no_pose(realtime_arm):
    arm = realtime_arm('aitsm_tuned.yaml', relay=True)
    t0 = arm.listener.first_command_stamp
    _, q_hold = arm.window(t0 + 1.0, t0 + 1.5)
    held = q_hold.mean(axis=0)
    t_gap = arm.listener.last_stamp()
    arm.listener.gap_until = time.monotonic() + 0.050
    time.sleep(0.1)
    assert arm.listener.dropped >= 30              # the gap happened
    _, q_after = arm.window(t_gap, t_gap + 2.5)
    _, q_end = arm.window(t_gap + 2.0, t_gap + 2.5)
    moved = _deg(np.abs(q_after - held).max(axis=0))
    end = _deg(np.abs(q_end - held).max(axis=0))
    log = (arm.tmp / 'controller.log').read_text(errors='replace')
    print(f'50 ms gap: {arm.listener.dropped} samples dropped; max |q - held| '
          f'{moved.round(3)} deg, 2 s later {end.round(3)} deg')
    assert 'no valid JointState' in log            # the watchdog saw it
    assert np.all(moved < GAP_MOVE_DEG), moved
    assert np.all(end <= GAP_END_DEG), end


def test_a_trajectory_a_refused_one_and_goto(realtime_arm):
    arm = realtime_arm('aitsm_tuned.yaml')
    listener = arm.listener
    goal = np.radians([10.0, -5.0])
    listener.send([1.0, 2.0, 3.0], [np.radians([5.0, 0.0]), np.radians([12.0, -8.0]), goal])
    q = arm.after(5.0, 0.5)           # the end is due 3 s after sending: 1.5-2 s after it
    final = _deg(np.abs(q - goal).max(axis=0))
    print(f'three-point trajectory: |q - goal| 1 s after the end = {final.round(3)} deg')
    assert np.all(final <= GOAL_TOLERANCE_DEG), final

    # A trajectory through an absurd point is refused whole; the arm stays at the goal.
    listener.send([1.0], [[1e6, 0.0]])
    q = arm.after(1.5, 1.5)
    stayed = _deg(np.abs(q - goal).max(axis=0))
    assert np.all(stayed <= GOAL_TOLERANCE_DEG), stayed
    log = (arm.tmp / 'controller.log').read_text(errors='replace')
    assert 'refused a JointTrajectory' in log, log[-2000:]

    # goto, as a user runs it.
    env = dict(os.environ, ROS_DOMAIN_ID=str(arm.domain))
    out = subprocess.run([sys.executable, '-m', 'aitsm_control.nodes.goto', '--deg', '-8', '6',
                          '--duration', '1.5', '--wait', '60', '--ros-args',
                          '-r', f'__ns:={arm.namespace}'], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    q = arm.after(3.0, 0.5)
    final = _deg(np.abs(q - np.radians([-8.0, 6.0])).max(axis=0))
    print(f'goto: |q - goal| after it returned = {final.round(3)} deg; {out.stdout.strip()}')
    assert np.all(final <= GOAL_TOLERANCE_DEG), final
