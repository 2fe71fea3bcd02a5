"""Timing of the simulated arm: ``arm.step`` + ``arm.measure`` per control tick.

Usage: ``python bench/bench_plant.py [n_steps]`` (default 20000). JIT compilation is
excluded by a warm-up. Prints median and p99 in microseconds for one arm and for a batch
of 8, plus the resulting real-time factor at 1 kHz.
"""

import os
import sys
import time

import numpy as np

try:
    from aitsm_control.plant import ArmBatch, ArmParams, FlexibleJointArm
except ModuleNotFoundError:  # run from a source checkout without installing
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from aitsm_control.plant import ArmBatch, ArmParams, FlexibleJointArm


def _time(step, measure, tau, n):
    for _ in range(2000):  # warm-up (JIT, caches)
        step(tau)
        measure()
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        step(tau)
        measure()
        out[i] = clock() - t0
    return out * 1e-3


def _report(name, us):
    med, p99 = np.median(us), np.percentile(us, 99)
    print(f'{name:28s} median {med:6.2f} us  p99 {p99:6.2f} us  ({1000.0 / med:7.1f}x real time)')


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 20000
    p = ArmParams(position_noise_std=0.0)
    arm = FlexibleJointArm(p, dt=0.001)
    tau = arm.gravity_torque()
    _report('1 arm', _time(arm.step, arm.measure, tau, n))
    arm_n = FlexibleJointArm(p.replace(position_noise_std=1e-4, actuation_delay_ticks=1))
    _report('1 arm, noise + delay', _time(arm_n.step, arm_n.measure, tau, n))
    ps = [p.replace(payload_kg=0.5 * (i % 2), seed=i) for i in range(8)]
    batch = ArmBatch(ps, dt=0.001)
    _report('batch of 8', _time(batch.step, batch.measure, batch.gravity_torque(), n))
    print(f'substeps per tick: {arm.n_substeps}, steps timed: {n}')


if __name__ == '__main__':
    main()
