"""The platform's floor: period jitter of an empty 1 kHz tick, by executor and timer kind.

Usage::

    python bench/timer_floor.py [--seconds 10] [--json]

One process, one node, no subscriptions, no publishers: a tick that only reads
``time.perf_counter``. Compared, one after the other: an rclpy timer on the
SingleThreadedExecutor, on the EventsExecutor, and the package's deadline loop
(``aitsm_control.ros.spinning.spin_with_deadlines``, ``timer: loop``) on the EventsExecutor;
each with the kernel's default timer slack and with 1 ns. Prints rate, jitter p50 / p99 /
p99.9 / max, late fraction (> 0.5 ms) and the CPU share of the process. Whatever the
controller shows above these numbers is the cost of its own work and of DDS, not of the
timer.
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
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402

from aitsm_control.control import timing  # noqa: E402
from aitsm_control.ros import spinning  # noqa: E402

DT = 1e-3


def run_case(executor_kind, timer_kind, seconds):
    context = Context()
    rclpy.init(args=[], context=context, domain_id=random.SystemRandom().randint(1, 101))
    node = Node('floor', context=context, start_parameter_services=False)
    ticks = np.zeros(int(seconds / DT) + 10)
    count = [0]

    def tick():
        i = count[0]
        if i < ticks.shape[0]:
            ticks[i] = time.perf_counter()
        count[0] = i + 1

    stop = type('Stop', (), {'requested': False})()
    executor = spinning.make_executor(executor_kind, context)
    executor.add_node(node)
    cpu0, t0 = time.process_time(), time.perf_counter()
    if timer_kind == 'ros':
        node.create_timer(DT, tick)
        while time.perf_counter() - t0 < seconds:
            executor.spin_once(timeout_sec=0.1)
    else:
        def bounded():
            tick()
            if time.perf_counter() - t0 >= seconds:
                stop.requested = True
        spinning.spin_with_deadlines(executor, context, stop, bounded, DT)
    cpu = (time.process_time() - cpu0) / (time.perf_counter() - t0)
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    stamps = ticks[:min(count[0], ticks.shape[0])]
    periods = np.diff(stamps[100:])  # leave out the start
    out = timing.summarize(periods, [], DT)
    out['cpu_pct'] = 100.0 * cpu
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    with open('/proc/loadavg') as f:
        load = f.read().split()[0]
    print(f'empty 1 kHz tick, {args.seconds:g} s per case, load {load}, '
          f'{os.cpu_count()} CPUs')
    results = {}
    for slack in (0, 1):
        spinning.set_timer_slack(slack)
        for executor_kind, timer_kind in (('single', 'ros'), ('events', 'ros'),
                                          ('events', 'loop')):
            name = f'{executor_kind}/{timer_kind}/slack{"1ns" if slack else "default"}'
            r = run_case(executor_kind, timer_kind, args.seconds)
            results[name] = r
            print(f'  {name:28s} rate {r["rate_hz"]:7.1f} Hz  jitter p50 '
                  f'{r["jitter_p50_us"]:6.1f} p99 {r["jitter_p99_us"]:7.1f} p99.9 '
                  f'{r["jitter_p999_us"]:7.1f} max {r["jitter_max_us"]:8.1f} us  late '
                  f'{100 * r["late_fraction"]:.3f} %  CPU {r["cpu_pct"]:.0f} %', flush=True)
    if args.json:
        print(json.dumps({'load': float(load), **results}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
