"""Late controller ticks, offline: what each way of handling them does to tracking.

Usage::

    python bench/late_ticks.py [--period 20] [--seconds 20] [--seed 1]

The plant (the shipped ``config/simulator.yaml`` arm) runs every 1 ms; the law (the shipped
params files) misses each tick with probability p (the arm keeps the last command), as a
controller whose tick comes more than a period late does. At the next tick the law gets the
newest sample and either

- ``hold`` (the controller's policy): steps once with the nominal period, its history as is;
- ``bridge``: first inserts the missed samples into its history with
  ``law.bridge_gap`` (positions interpolated, the held torque), then steps.

Prints max |e| per joint after the first 3 s [deg] for each law, policy and p, with the
same random pattern of missed ticks for both policies.

A second table models a stalled *simulator* (``simulator_node``): once a second it
publishes nothing for L ms while the law keeps stepping on the last sample, then runs the
plant ticks it owes with the newest command, all of them or at most
``MAX_CATCH_UP_TICKS`` (the rest skipped, the arm frozen over it). No ROS: the core and
the plant.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.core import make_controller  # noqa: E402
from aitsm_control.nodes.simulator import MAX_CATCH_UP_TICKS  # noqa: E402
from aitsm_control.plant import FlexibleJointArm, load_simulator_params  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402
from aitsm_control.trials.trial import load_controller_params  # noqa: E402

PROBABILITIES = (0.0, 0.005, 0.02, 0.05)
STALLS_MS = (50, 100, 200)
SETTLE_S = 3.0


def _setup(kind, period, seconds, dt):
    law = make_controller(kind, load_controller_params(REPO / 'config' / f'{kind}.yaml', kind),
                          dt)
    arm = FlexibleJointArm(load_simulator_params(REPO / 'config' / 'simulator.yaml'), dt=dt)
    arm.reset()
    n = int(round(seconds / dt))
    reference = RunSpec(kind, 'one', period).reference().sample(np.arange(n) * dt)
    q, _, tau = arm.measure()
    law.reset(q, tau0=tau)
    return law, arm, n, reference, tau


def run(kind, policy, p, period, seconds, seed):
    """max |e| [deg] per joint after SETTLE_S with ticks missed at probability p."""
    dt = 0.001
    law, arm, n, (qd, dqd, ddqd), tau = _setup(kind, period, seconds, dt)
    missed_at = np.random.default_rng(seed).random(n) < p
    missed, worst = 0, np.zeros(2)
    for k in range(n):
        q, _, _ = arm.measure()
        if k > 0 and missed_at[k]:
            missed += 1
        else:
            if missed and policy == 'bridge':
                law.bridge_gap(missed, q, tau)
            missed = 0
            tau = law.step(q, qd[k], dqd[k], ddqd[k])
        arm.step(tau)
        if k * dt >= SETTLE_S:
            worst = np.maximum(worst, np.abs(qd[k] - q))
    return np.degrees(worst)


def run_stalls(kind, stall_ticks, cap, period, seconds, seed):
    """max |e| [deg] per joint after SETTLE_S with a simulator stall of ``stall_ticks`` about
    once a second, of which at most ``cap`` ticks are replayed."""
    dt = 0.001
    law, arm, n, (qd, dqd, ddqd), tau = _setup(kind, period, seconds, dt)
    rng = np.random.default_rng(seed)
    starts = np.arange(1.5, seconds, 1.0) / dt
    starts = set((starts + rng.integers(0, 300, size=starts.size)).astype(int))
    worst = np.zeros(2)
    q, _, _ = arm.measure()
    k = 0
    while k < n:
        if k in starts:
            stall = range(k, min(k + stall_ticks, n))
            for i in stall:                 # the law steps on the last sample it got
                tau = law.step(q, qd[i], dqd[i], ddqd[i])
            for _ in range(min(len(stall), cap)):
                arm.step(tau)               # the catch-up, with the newest command
            k += len(stall)
            continue
        q, _, _ = arm.measure()
        tau = law.step(q, qd[k], dqd[k], ddqd[k])
        arm.step(tau)
        if k * dt >= SETTLE_S:
            worst = np.maximum(worst, np.abs(qd[k] - q))
        k += 1
    return np.degrees(worst)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--period', type=float, default=20.0, help='reference period T [s]')
    parser.add_argument('--seconds', type=float, default=20.0, help='simulated time [s]')
    parser.add_argument('--seed', type=int, default=1)
    args = parser.parse_args(argv)
    print(f'scenario one, T = {args.period:g} s, {args.seconds:g} s simulated, seed '
          f'{args.seed}: max |e| after {SETTLE_S:g} s, joint 1 / joint 2 [deg]')
    print('| law | missed ticks | hold | bridge |')
    print('| --- | --- | --- | --- |')
    for kind in ('aitsm', 'itsm'):
        for p in PROBABILITIES:
            cells = [run(kind, policy, p, args.period, args.seconds, args.seed)
                     for policy in ('hold', 'bridge')]
            print(f'| {kind} | {100 * p:g} % | '
                  + ' | '.join(f'{c[0]:.3f} / {c[1]:.3f}' for c in cells) + ' |')
    print()
    print(f'simulator stalls once a second, T = {args.period:g} s: max |e| after {SETTLE_S:g} s, '
          'joint 1 / joint 2 [deg]')
    print(f'| law | stall | replayed in full | at most {MAX_CATCH_UP_TICKS} ticks |')
    print('| --- | --- | --- | --- |')
    for kind in ('aitsm', 'itsm'):
        for ms in STALLS_MS:
            cells = [run_stalls(kind, ms, cap, args.period, args.seconds, args.seed)
                     for cap in (ms, MAX_CATCH_UP_TICKS)]
            print(f'| {kind} | {ms} ms | '
                  + ' | '.join(f'{c[0]:.2f} / {c[1]:.2f}' for c in cells) + ' |')


if __name__ == '__main__':
    main()
