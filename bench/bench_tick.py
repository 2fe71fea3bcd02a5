"""Cost of one controller tick in-process, whole and by part (no executor, no other node).

Usage::

    python bench/bench_tick.py [--ticks N] [--kind aitsm] [--params FILE] [--paced]
        [--readers] [--json]

Builds a ``ControllerNode`` in this process (its own ROS_DOMAIN_ID and namespace) from
``--params`` (default ``config/<kind>.yaml``; ``config/panda_aitsm.yaml`` is the 7-joint
arm), gives it one JointState through its subscription callback, then calls ``_on_timer``
directly ``--ticks`` times (default 20000) after a warm-up, feeding a fresh sample before each
tick, and prints median and p99 [us] of the whole tick and of its parts, each timed on its
own in a loop of the same length:

- the ROS-free loop alone (``node.loop``: ``ControlLoop.receive`` and ``ControlLoop.tick``,
  no clock read, no publish);
- ``law.step`` (the numba law), ``law.diagnostics()`` (the dict of copies an older tick
  built), the reference sample (the source in force), ``clock.now()``;
- the command ``publish`` (the loop writes the effort into the message's memory); the
  state message ``publish``; the law's rows into the state (``np.take`` in place);
- the JointState callback (``_on_joint_state``) for comparison.

By default nothing is subscribed to the node's topics, so ``publish`` costs serialization
and the middleware's write, not delivery; ``--readers`` starts another process that
subscribes to ``joint_commands`` and ``controller/state`` (as the simulator and a recorder
do). ``--paced`` calls the ticks 1 ms apart (sleeping in between, as the real loop does)
instead of back to back: the caches are then cold at every tick. Numbers vary on a shared
machine; nothing here asserts.
"""

import argparse
import json
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from aitsm_control.control.control_loop import LAW_DIAG_ROWS, STATE_DIAG_ROWS  # noqa: E402
from aitsm_control.nodes.controller import ControllerNode  # noqa: E402

WARM_UP = 2000


def _stats(us):
    us = np.asarray(us)
    return {'p50_us': float(np.median(us)), 'p99_us': float(np.percentile(us, 99))}


PACE_S = None  # seconds between timed calls (None: back to back); set by --paced
PACE_SPIN = False  # wait by spinning on the clock instead of sleeping (--spin)


def _time_loop(fn, n):
    clock = time.perf_counter_ns
    out = np.empty(n)
    pace = PACE_S
    next_t = time.perf_counter()
    for i in range(n):
        if pace is not None:
            next_t += pace
            if PACE_SPIN:
                while time.perf_counter() < next_t:
                    pass
            else:
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out * 1e-3


READER = r"""
import sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('reader', namespace=sys.argv[1])
be = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                depth=1)
rel = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                 depth=1000)
node.create_subscription(JointState, 'joint_commands', lambda m: None, be, raw=True)
node.create_subscription(Float64MultiArray, 'controller/state', lambda m: None, rel, raw=True)
ex = EventsExecutor()
ex.add_node(node)
try:
    while True:
        ex.spin_once(timeout_sec=0.1)
except Exception:
    pass
"""


def _feeder(node):
    # Any joint count: the node's own joints, alternately +-5 deg, a holding torque.
    n = len(node.loop.joint_names)
    msg = JointState()
    msg.name = list(node.loop.joint_names)
    msg.position = [0.087 * (-1) ** i for i in range(n)]
    msg.velocity = [0.0] * n
    msg.effort = [10.0 if i == 0 else 2.0 for i in range(n)]
    state = {'ns': time.time_ns()}

    def feed():
        state['ns'] += 1_000_000
        msg.header.stamp = Time(sec=state['ns'] // 1_000_000_000,
                                nanosec=state['ns'] % 1_000_000_000)
        node._on_joint_state(msg)

    def loop_only():
        # The same sample into the ROS-free loop, and its tick: no node, clock or publish.
        state['ns'] += 1_000_000
        now = time.monotonic()
        loop.receive(msg.name, msg.position, msg.velocity, msg.effort, state['ns'], now)
        loop.tick(state['ns'], now, 0.001)
    loop = node.loop
    return feed, loop_only


def run(kind, n, readers=False, params_file=None):
    import subprocess

    domain = random.SystemRandom().randint(1, 101)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    params_file = params_file or REPO / 'config' / f'{kind}.yaml'
    rclpy.init(args=['--ros-args', '--params-file', str(params_file)], domain_id=domain)
    namespace = f'/bench{random.SystemRandom().getrandbits(32):08x}'
    node = ControllerNode(namespace=namespace)
    reader = None
    if readers:
        reader = subprocess.Popen([sys.executable, '-c', READER, namespace],
                                  env=dict(os.environ, ROS_DOMAIN_ID=str(domain)))
        deadline = time.monotonic() + 30
        while (node._state_pub.get_subscription_count() < 1
               or node._cmd_pub.get_subscription_count() < 1) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
    try:
        feed, loop_only = _feeder(node)
        results = {}

        def tick():
            feed()
            node._on_timer()
        for _ in range(WARM_UP):
            tick()
        feed_us = _time_loop(feed, n)
        results['joint_state_callback'] = _stats(feed_us)
        whole = _time_loop(tick, n) - np.median(feed_us)
        results['whole_tick'] = _stats(whole)
        results['loop.receive+tick (no ROS)'] = _stats(_time_loop(loop_only, n))

        law = node.loop.law
        joints = len(node.loop.joint_names)
        q = np.array([0.087 * (-1) ** i for i in range(joints)])
        z = np.zeros(joints)
        results['law.step'] = _stats(_time_loop(lambda: law.step(q, z, z, z), n))
        results['law.diagnostics()'] = _stats(_time_loop(law.diagnostics, n))
        reference = node.loop.reference
        results['reference sample'] = _stats(_time_loop(lambda: reference.sample(1.234, 0),
                                                        n))
        clock = node.get_clock()
        results['clock.now()'] = _stats(_time_loop(clock.now, n))
        stamp = Time(sec=1, nanosec=2)
        results['command publish'] = _stats(
            _time_loop(lambda: node._publish_command(stamp), n))
        pub, msg = node._state_pub, node._state_msg
        results['state publish'] = _stats(_time_loop(lambda: pub.publish(msg), n))
        diag = law.diagnostic_array()
        rows = node.loop.state[STATE_DIAG_ROWS[0]:STATE_DIAG_ROWS[-1] + 1]  # a view

        def copy_rows():  # the law's rows into the state, as the tick does
            np.take(diag, LAW_DIAG_ROWS, axis=0, out=rows, mode='clip')
        results['law.diagnostic_array() rows'] = _stats(_time_loop(copy_rows, n))
    finally:
        if reader is not None:
            reader.terminate()
            reader.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    return results


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--ticks', type=int, default=20000)
    parser.add_argument('--kind', default='aitsm',
                        help='a controller_type (default aitsm): config/<kind>.yaml')
    parser.add_argument('--params', type=Path, default=None,
                        help='controller params file (default config/<kind>.yaml)')
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--paced', action='store_true', help='1 ms between timed calls')
    parser.add_argument('--spin', action='store_true',
                        help='with --paced: wait by spinning on time.perf_counter, not sleeping')
    parser.add_argument('--readers', action='store_true',
                        help='another process subscribes to the commands and the state')
    args = parser.parse_args(argv)
    global PACE_S, PACE_SPIN
    PACE_S = 1e-3 if args.paced else None
    PACE_SPIN = bool(args.spin)
    with open('/proc/loadavg') as f:
        load = f.read().split()[0]
    results = run(args.kind, args.ticks, args.readers, args.params)
    pacing = ('back to back' if not args.paced
              else 'paced 1 ms, spinning' if args.spin else 'paced 1 ms, sleeping')
    source = args.params or f'config/{args.kind}.yaml'
    print(f'{source}, {args.ticks} ticks, load {load}, {pacing}, '
          f'{"a reader" if args.readers else "no reader"} on the topics')
    for name, r in results.items():
        print(f'  {name:28s} p50 {r["p50_us"]:7.2f} us  p99 {r["p99_us"]:7.2f} us')
    if args.json:
        print(json.dumps({'load': float(load), 'paced': args.paced, 'readers': args.readers,
                          **results}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
