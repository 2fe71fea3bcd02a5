"""Closed loop over real DDS: the simulator and the controller as two processes.

Both start with the shipped params files (``config/simulator.yaml`` and
``config/<kind>.yaml``) in a random ROS_DOMAIN_ID and namespace of their own. The test
process only listens: ``joint_states``, ``joint_commands`` and ``controller/state``.

What is checked, for both laws:

- ``joint_states`` arrives at >= 900 Hz (from the stamps, after the first second);
- every command is finite, within the 40 N m effort limit, and carries the stamp of a
  JointState the simulator published; the last one is the zero sent on shutdown;
- tracking: ``max |e| < TRACKING_BOUND_DEG`` over ``TRACKING_WINDOW_S``.

Tracking, measured on this 2-core machine with other jobs running: the arm starts at
(5, -5) deg with qd(0) = 0; the shipped files have 10 Hz velocity and acceleration filters.
The max |e| over 3-10 s was 0.82-0.93 / 0.31-0.39 deg (joint 1 / joint 2) for aitsm, and
0.73-0.76 / 0.42 deg for itsm, in 2 runs each. Over 6-10 s it was 0.30-0.36 / 0.05 and
0.37-0.39 / 0.05-0.11 deg. With other test suites running beside it (some 900 late ticks
in 10 s) it grew to 2.6 / 1.5 deg. The bound, 5 deg from 3 s on, leaves margin for such
load, and still fails an unstable or wrongly wired loop by far: with both filters off,
joint 2 can wind up to hundreds of degrees.
"""

import os
import random
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.control.state_layout import decode_state
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
LIMIT = 40.0
MIN_RATE_HZ = 900.0
RUN_S = 10.0
TRACKING_WINDOW_S = (3.0, RUN_S)
TRACKING_BOUND_DEG = 5.0
START_TIMEOUT = 30.0
STOP_S = 15.0  # SIGINT, then SIGKILL after this [s]

pytestmark = pytest.mark.slow


class Listener(BackgroundNode):
    """Collects everything the loop publishes, on a background EventsExecutor.

    Raw subscriptions (serialized bytes, decoded after the run) and the EventsExecutor keep
    the cost of three 1 kHz streams low: the test process shares two cores with the two
    nodes it measures, and a slow listener loses samples.
    """

    def __init__(self, domain, namespace):
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        super().__init__('listener', namespace, domain, executor='events')
        self.joint_states, self.commands, self.states = [], [], []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                         reliability=ReliabilityPolicy.RELIABLE)
        for msg_type, topic, sink in ((JointState, 'joint_states', self.joint_states),
                                      (JointState, 'joint_commands', self.commands),
                                      (Float64MultiArray, 'controller/state', self.states)):
            self.node.create_subscription(msg_type, topic, sink.append, qos, raw=True)
        self.start()

    def last_t(self):
        if not self.states:
            return -1.0
        msg = deserialize_message(self.states[-1], Float64MultiArray)
        return decode_state(msg.data, msg.layout)['t'][0]


def run_loop(tmp_path, kind, controller_args=()):
    """Run simulator + controller until the controller's t passes RUN_S; return the data."""
    domain = domain_ids(1)[0]
    namespace = f'/loop{random.SystemRandom().getrandbits(40):010x}'
    listener = Listener(domain, namespace)
    procs = RunProcesses(namespace, domain, tmp_path)
    procs.start('simulator', 'aitsm_control.nodes.simulator',
                ['--params-file', str(CONFIG / 'simulator.yaml')])
    procs.start('controller', 'aitsm_control.nodes.controller',
                ['--params-file', str(CONFIG / f'{kind}.yaml'), '-p', 'reference:=sinusoid',
                 *controller_args])
    try:
        deadline = time.monotonic() + START_TIMEOUT + 3 * RUN_S
        while listener.last_t() < RUN_S and time.monotonic() < deadline:
            if procs.dead():
                break
            time.sleep(0.1)
    finally:
        codes = (procs.stop('controller', STOP_S), procs.stop('simulator', STOP_S))
        listener.close()
    logs = {name: (tmp_path / f'{name}.log').read_text(errors='replace')
            for name in ('simulator', 'controller')}
    assert codes == (0, 0), logs
    assert listener.last_t() >= RUN_S, logs
    joint_states = [deserialize_message(b, JointState) for b in listener.joint_states]
    commands = [deserialize_message(b, JointState) for b in listener.commands]
    states = [decode_state(m.data, m.layout) for m in
              (deserialize_message(b, Float64MultiArray) for b in listener.states)]
    return {
        'states': {k: np.array([s[k] for s in states]) for k in states[0]},
        'js_stamps': np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                               for m in joint_states]),
        'js_stamp_set': {(m.header.stamp.sec, m.header.stamp.nanosec)
                         for m in joint_states},
        'cmd_stamps': [(m.header.stamp.sec, m.header.stamp.nanosec)
                       for m in commands],
        'efforts': np.array([m.effort for m in commands]),
        'cmd_names': {tuple(m.name) for m in commands},
        'logs': logs,
    }


def check_plumbing(run):
    stamps = run['js_stamps']
    window = stamps[stamps > stamps[0] + 1.0]
    rate = (len(window) - 1) / (window[-1] - window[0])
    if rate < MIN_RATE_HZ and os.getloadavg()[0] > (os.cpu_count() or 1):
        # As in test_simulator_node: a machine overloaded by other work says nothing about
        # whether the simulator keeps 1 kHz; on a machine that is not, 900 Hz is required.
        pytest.skip(f'machine overloaded (load {os.getloadavg()[0]:.1f}): '
                    f'joint_states at {rate:.0f} Hz')
    assert rate >= MIN_RATE_HZ, f'joint_states at {rate:.0f} Hz'
    efforts = run['efforts']
    assert efforts.shape[0] > 0.5 * RUN_S * 1000.0
    assert efforts.shape[1] == 2
    assert np.all(np.isfinite(efforts)) and np.all(np.abs(efforts) <= LIMIT)
    assert run['cmd_names'] == {('joint1', 'joint2')}
    # Commands carry the stamp of the JointState they were computed from (checked exactly
    # in test_controller_node.py). Here the listener may miss samples the controller saw
    # when the machine is busy (the publisher keeps the last 10), so this only asks that
    # most stamps are ones the simulator published. The zero on shutdown is computed from
    # none.
    computed = run['cmd_stamps'][:-1]
    seen = sum(stamp in run['js_stamp_set'] for stamp in computed)
    print(f'joint_states at {rate:.0f} Hz; {seen} of {len(computed)} command stamps seen '
          'on joint_states')
    assert seen >= 0.5 * len(computed), f'{seen} of {len(computed)} stamps match'
    assert np.all(efforts[-1] == 0.0)


def tracking_error_deg(run):
    """max |e| over TRACKING_WINDOW_S of reference time, in the last stretch of the run.

    A stall of the simulator longer than state_timeout trips the watchdog; on recovery the
    law restarts and so does reference time (docs/safety.md), and the run goes on until
    that stretch reaches RUN_S. Tracking is
    judged on the stretch after the last restart, which starts like the first one.
    """
    s = run['states']
    t = s['t'][:, 0]
    restarts = np.flatnonzero(np.diff(t) < 0)
    start = restarts[-1] + 1 if restarts.size else 0
    t, e = t[start:], s['e'][start:]
    lo, hi = TRACKING_WINDOW_S
    mask = (t >= lo) & (t <= hi)
    assert mask.sum() > 0.5 * (hi - lo) * 1000.0, 'too few ticks in the tracking window'
    return np.degrees(np.abs(e[mask]).max(axis=0))


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_closed_loop_tracks(tmp_path, kind):
    # The shipped 10 ms state_timeout is tested in test_faults.py. Here, on a shared machine,
    # a stall of the simulator in its first milliseconds (seen: 10.5 and 11.9 ms) trips it,
    # and the arm then restarts from where it fell under zero torque: a test of the start
    # transient, not of tracking. 0.5 s keeps the watchdog on for a loop that really stops.
    run = run_loop(tmp_path, kind, ('-p', 'state_timeout:=0.5'))
    check_plumbing(run)
    err = tracking_error_deg(run)
    print(f'{kind}: max |e| over {TRACKING_WINDOW_S} s = {err.round(3)} deg, '
          f'late ticks {run["states"]["late_ticks"][-1, 0]:.0f}, '
          f'watchdog trips {run["states"]["faults"][-1, 0]:.0f}')
    assert np.all(err < TRACKING_BOUND_DEG), f'max |e| = {err} deg'
