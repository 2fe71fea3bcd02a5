"""Tracking of a multi-point JointTrajectory on the simulated arm, both laws, through the nodes.

For each controller params file, starts the simulator and the controller as processes in
lockstep simulation time (deterministic: the numbers do not depend on the machine's load),
sends one five-point quintic trajectory on ``controller/joint_trajectory`` and prints, per
joint, the largest and the RMS tracking error ``|qd - q|`` over the trajectory, and the
largest ``|q - q_end|`` over ``--settle`` seconds after its end::

    .venv/bin/python bench/trajectory_tracking.py
    .venv/bin/python bench/trajectory_tracking.py --config aitsm.yaml itsm_tuned.yaml
"""

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from builtin_interfaces.msg import Duration  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from aitsm_control.control.state_layout import decode_state  # noqa: E402
from aitsm_control.ros.qos import reference_qos  # noqa: E402
from aitsm_control.ros.spinning import BackgroundNode  # noqa: E402
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids  # noqa: E402

CONFIG = REPO / 'config'
#: time_from_start [s], positions [deg]; zero velocity and acceleration at every point.
POINTS = ((1.5, (15.0, -10.0)), (3.0, (30.0, 10.0)), (4.0, (10.0, 20.0)),
          (5.5, (-10.0, -5.0)), (7.0, (5.0, -5.0)))


class Probe(BackgroundNode):
    def __init__(self, domain, namespace):
        super().__init__('bench_probe', namespace, domain, executor='single')
        self.states = []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(
            Float64MultiArray, 'controller/state',
            lambda m: self.states.append(decode_state(m.data, m.layout)), qos)
        self.pub = self.node.create_publisher(JointTrajectory, 'controller/joint_trajectory',
                                              reference_qos())
        self.start()

    def t(self):
        return self.states[-1]['t'][0] if self.states else -1.0


def wait(predicate, timeout):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError('timed out')
        time.sleep(0.05)


def measure(config, settle):
    domain = domain_ids(1)[0]
    namespace = f'/bench{random.SystemRandom().getrandbits(32):08x}'
    probe = Probe(domain, namespace)
    with tempfile.TemporaryDirectory() as logs:
        procs = RunProcesses(namespace, domain, Path(logs))
        procs.start('simulator', 'aitsm_control.nodes.simulator',
                    ['--params-file', str(CONFIG / 'simulator.yaml'), '-p', 'lockstep:=true',
                     '-p', 'start_subscribers:=1', '-p', 'start_topic:=controller/state'])
        procs.start('controller', 'aitsm_control.nodes.controller',
                    ['--params-file', str(CONFIG / config), '-p', 'trigger:=state',
                     '-p', 'use_sim_time:=true', '-p', 'reference:=hold',
                     '-p', f'qos_overrides.{namespace}/joint_states.subscription.'
                     'reliability:=reliable'])
        try:
            wait(lambda: probe.t() >= 0.5 and probe.node.count_subscribers(
                'controller/joint_trajectory') > 0, 60.0)
            msg = JointTrajectory(joint_names=['joint1', 'joint2'])
            for t, q in POINTS:
                ns = int(t * 1e9)
                msg.points.append(JointTrajectoryPoint(
                    positions=np.radians(q).tolist(), velocities=[0.0, 0.0],
                    accelerations=[0.0, 0.0],
                    time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)))
            t0 = probe.t()
            probe.pub.publish(msg)
            end = POINTS[-1][0]
            wait(lambda: probe.t() >= t0 + end + settle, 120.0)
        finally:
            procs.stop('controller', 15.0)
            procs.stop('simulator', 15.0)
            probe.close()
    rows = [s for s in probe.states if s['t'][0] > t0]
    t = np.array([s['t'][0] for s in rows]) - t0
    e = np.array([s['e'] for s in rows])
    q = np.array([s['q'] for s in rows])
    during = t <= end
    after = t > end
    final = np.degrees(np.abs(q[after] - np.radians(POINTS[-1][1])).max(axis=0))
    return (np.degrees(np.abs(e[during]).max(axis=0)),
            np.degrees(np.sqrt((e[during] ** 2).mean(axis=0))), final)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--config', nargs='+', default=['aitsm.yaml', 'itsm.yaml',
                                                   'aitsm_tuned.yaml', 'itsm_tuned.yaml'])
    p.add_argument('--settle', type=float, default=1.0)
    args = p.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'{len(POINTS)}-point quintic over {POINTS[-1][0]:g} s, lockstep; errors in deg '
          '(joint1 / joint2)')
    print(f'{"params file":18} {"max |e|":>15} {"RMS e":>15} {"final |q - q_end|":>19}')
    for config in args.config:
        mx, rms, final = measure(config, args.settle)
        print(f'{config:18} {mx[0]:7.3f} / {mx[1]:5.3f} {rms[0]:7.3f} / {rms[1]:5.3f} '
              f'{final[0]:9.3f} / {final[1]:5.3f}')


if __name__ == '__main__':
    main()
