"""Failure modes of the EventsExecutor that can be provoked here, before trusting it.

Usage::

    python bench/events_executor_failure_modes.py [--seconds 10] [--json]

Every case runs in a random ROS_DOMAIN_ID and namespace of its own and prints PASS / FAIL
with what it saw:

1. ``flood best_effort`` / ``flood reliable``: the controller (``executor: events``) while
   another process floods ``joint_states`` as fast as it can (tens of kHz: most samples
   are lost on the KEEP_LAST 1 subscription), with the shipped BEST_EFFORT subscription and
   with it overridden to RELIABLE (``qos_overrides``). Passes if ``controller/state``
   keeps coming (>= 100 messages in every second: alive, not a speed test) and
   ``controller/reset`` answers every call.
2. ``message_lost callback``: a subscriber on an EventsExecutor with a ``message_lost``
   QoS event callback armed (what ros2/rmw_fastrtps#890 fixes: an AB-BA deadlock between
   the executor's ``take_event`` and Fast DDS's ``on_sample_lost``), flooded on a depth-1
   best-effort subscription. Passes if its callbacks never stop for 3 s. The package's
   nodes arm no such callback; this tells whether the installed rmw_fastrtps still has
   the bug.
3. ``publisher killed``: the simulator is killed (SIGKILL) under a running controller on
   the EventsExecutor (and, for comparison, on the SingleThreadedExecutor); passes if
   ``diagnostics`` never pauses for 2.5 s and the controller exits with 0 on SIGINT. Also
   reports the longest pause of ``controller/state`` (the tick) after the kill.
"""

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
sys.path.insert(0, str(REPO))

from aitsm_control.ros.spinning import BackgroundNode  # noqa: E402

FLOODER = r"""
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('flooder', namespace=sys.argv[1])
rel = ReliabilityPolicy.RELIABLE if sys.argv[3] == 'reliable' else ReliabilityPolicy.BEST_EFFORT
pub = node.create_publisher(JointState, sys.argv[2], QoSProfile(
    reliability=rel, history=HistoryPolicy.KEEP_LAST, depth=1000))
msg = JointState(name=['joint1', 'joint2'], position=[0.087, -0.087], velocity=[0.0, 0.0],
                 effort=[10.0, 2.0])
clock = node.get_clock()
n, t0 = 0, time.monotonic()
try:
    while time.monotonic() - t0 < float(sys.argv[4]):
        msg.header.stamp = clock.now().to_msg()
        pub.publish(msg)
        n += 1
except Exception:
    pass
print(f'published {n} in {time.monotonic() - t0:.1f} s', flush=True)
"""

VICTIM = r"""
import sys, threading, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('victim', namespace=sys.argv[1])
counts = {'msgs': 0, 'lost_events': 0}
def on_lost(event):
    counts['lost_events'] += 1
node.create_subscription(
    JointState, sys.argv[2], lambda m: counts.__setitem__('msgs', counts['msgs'] + 1),
    QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
               depth=1),
    event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost))
node.create_timer(0.01, lambda: None)
ex = EventsExecutor()
ex.add_node(node)
def report():
    while True:
        print(f'{time.monotonic():.3f} {counts["msgs"]} {counts["lost_events"]}', flush=True)
        time.sleep(0.25)
threading.Thread(target=report, daemon=True).start()
t0 = time.monotonic()
while time.monotonic() - t0 < float(sys.argv[3]):
    ex.spin_once(timeout_sec=0.1)
print('done', flush=True)
"""


def _env(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
        os.pathsep)
    return env


def _node(module, params, domain, ns, log, extra=()):
    return subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(CONFIG / params),
         '-r', f'__ns:={ns}', *extra], cwd=REPO, env=_env(domain), stdout=log,
        stderr=subprocess.STDOUT)


def _interrupt(proc, timeout=15.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return 'killed'
    return proc.returncode


class Monitor(BackgroundNode):
    """Counts controller/state and diagnostics per second; calls controller/reset."""

    def __init__(self, domain, ns):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        super().__init__('monitor', ns, domain)
        self.states, self.diags = [], []
        be = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Float64MultiArray, 'controller/state',
                                      lambda m: self.states.append(time.monotonic()), be,
                                      raw=True)
        self.node.create_subscription(DiagnosticArray, 'diagnostics',
                                      lambda m: self.diags.append(time.monotonic()), 10,
                                      raw=True)
        self.reset = self.node.create_client(Trigger, 'controller/reset')
        self._trigger = Trigger
        self.start()

    def call_reset(self, timeout=2.0):
        if not self.reset.wait_for_service(timeout_sec=timeout):
            return None
        future = self.reset.call_async(self._trigger.Request())
        t0 = time.monotonic()
        while not future.done() and time.monotonic() - t0 < timeout:
            time.sleep(0.005)
        return time.monotonic() - t0 if future.done() else None

    def per_second(self, stamps, t0, t1):
        return [sum(a <= t < a + 1.0 for t in stamps) for a in _seconds(t0, t1)]


def _seconds(t0, t1):
    a = t0
    while a + 1.0 <= t1:
        yield a
        a += 1.0


def _ids():
    return (random.SystemRandom().randint(1, 101),
            f'/ee{random.SystemRandom().getrandbits(40):010x}')


def case_flood(seconds, reliability, logdir):
    domain, ns = _ids()
    mon = Monitor(domain, ns)
    extra = ['-p', 'executor:=events']
    if reliability == 'reliable':
        extra += ['-p', f'qos_overrides.{ns}/joint_states.subscription.reliability:=reliable']
    log = open(logdir / f'flood_{reliability}_controller.log', 'wb')  # noqa: SIM115
    ctl = _node('aitsm_control.nodes.controller', 'aitsm.yaml', domain, ns, log, extra)
    flood = subprocess.Popen([sys.executable, '-c', FLOODER, ns, 'joint_states', reliability,
                              str(seconds + 5)], env=_env(domain), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 40
        while len(mon.states) < 200 and time.monotonic() < deadline:
            time.sleep(0.1)
        t0 = time.monotonic()
        answers = []
        while time.monotonic() - t0 < seconds:
            answers.append(mon.call_reset())
            time.sleep(1.0)
        t1 = time.monotonic()
        rates = mon.per_second(list(mon.states), t0, t1)
    finally:
        flood.wait(seconds + 30)
        code = _interrupt(ctl)
        log.close()
        mon.close()
    published = flood.stdout.read().strip()
    ok = bool(rates) and min(rates) >= 100 and all(a is not None for a in answers) \
        and code == 0
    return ok, {'state_per_second': rates, 'reset_answers_s': answers, 'flooder': published,
                'controller_exit': code}


def case_message_lost(seconds, logdir):
    domain, ns = _ids()
    victim = subprocess.Popen([sys.executable, '-c', VICTIM, ns, 'flooded', str(seconds + 6)],
                              env=_env(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(victim.stdout), daemon=True)
    reader.start()
    time.sleep(3.0)
    flood = subprocess.Popen([sys.executable, '-c', FLOODER, ns, 'flooded', 'best_effort',
                              str(seconds)], env=_env(domain), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    flood_start = time.monotonic()
    flood.wait(seconds + 30)
    flood_end = time.monotonic()
    time.sleep(1.0)
    samples = []
    for line in list(lines):
        parts = line.split()
        if len(parts) == 3:
            samples.append((float(parts[0]), int(parts[1]), int(parts[2])))
    try:
        victim.wait(15)
    except subprocess.TimeoutExpired:
        victim.kill()
        victim.wait()
    (logdir / 'message_lost_victim.log').write_text(''.join(lines))
    # Longest time during the flood in which the message count did not move (the victim's
    # clock is CLOCK_MONOTONIC too). The first 2 s are discovery and the flooder's start-up.
    stall, last_change, last_count = 0.0, None, None
    for t, count, _ in samples:
        if not flood_start + 2.0 <= t <= flood_end - 0.5:
            continue
        if last_count is None or count != last_count:
            last_change, last_count = t, count
        stall = max(stall, t - last_change)
    lost_events = samples[-1][2] if samples else 0
    received = samples[-1][1] if samples else 0
    ok = received > 0 and stall < 3.0 and 'done' in ''.join(lines)
    return ok, {'received': received, 'message_lost_events': lost_events,
                'longest_stall_s': round(stall, 2), 'flooder': flood.stdout.read().strip(),
                'victim_finished': 'done' in ''.join(lines)}


def case_publisher_killed(seconds, logdir, executor='events'):
    domain, ns = _ids()
    mon = Monitor(domain, ns)
    slog = open(logdir / f'killed_{executor}_simulator.log', 'wb')  # noqa: SIM115
    clog = open(logdir / f'killed_{executor}_controller.log', 'wb')  # noqa: SIM115
    sim = _node('aitsm_control.nodes.simulator', 'simulator.yaml', domain, ns, slog,
                ('-p', f'executor:={executor}'))
    ctl = _node('aitsm_control.nodes.controller', 'aitsm.yaml', domain, ns, clog,
                ('-p', f'executor:={executor}'))
    try:
        deadline = time.monotonic() + 40
        while len(mon.states) < 500 and time.monotonic() < deadline:
            time.sleep(0.1)
        before = len(mon.states)
        sim.kill()
        sim.wait()
        t0 = time.monotonic()
        time.sleep(seconds)
        t1 = time.monotonic()
        diag_times = [t for t in list(mon.diags) if t >= t0]
        gaps = np.diff([t0, *diag_times, t1])
        states = [t for t in list(mon.states)[before:] if t >= t0]
        state_gaps = np.diff([t0, *states, t1]) if states else np.array([t1 - t0])
        answer = mon.call_reset()
    finally:
        code = _interrupt(ctl)
        slog.close()
        clog.close()
        mon.close()
    ok = float(gaps.max()) < 2.5 and code == 0
    return ok, {'longest_gap_between_diagnostics_s': round(float(gaps.max()), 2),
                'longest_gap_between_states_s': round(float(state_gaps.max()), 3),
                'diagnostics_after_kill': len(diag_times), 'reset_answer_s': answer,
                'controller_exit': code}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--logdir', default=f'/tmp/events_failure_modes_{os.getpid()}')
    args = parser.parse_args(argv)
    logdir = Path(args.logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    cases = [('flood best_effort', lambda: case_flood(args.seconds, 'best_effort', logdir)),
             ('flood reliable', lambda: case_flood(args.seconds, 'reliable', logdir)),
             ('message_lost callback', lambda: case_message_lost(args.seconds, logdir)),
             ('publisher killed', lambda: case_publisher_killed(args.seconds, logdir)),
             ('publisher killed, single executor',
              lambda: case_publisher_killed(args.seconds, logdir, 'single'))]
    results = {}
    for name, run in cases:
        ok, info = run()
        results[name] = {'pass': ok, **info}
        print(f'{"PASS" if ok else "FAIL"} {name}: {info}', flush=True)
    print(f'logs in {logdir}')
    if args.json:
        print(json.dumps(results))
    return 0 if all(r['pass'] for r in results.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
