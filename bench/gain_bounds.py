"""What a gain at and beyond its upper bound does to the simulated arm (docs/law.md table).

The controller's ROS-free loop (``ControlLoop``, with the default plausibility rules) runs
the shipped gains on the simulated arm (``FlexibleJointArm``, started at rest at (0, 0)),
one JointState and one tick per millisecond. At 0.5 s one gain is set to a value for
``--burst`` ms, then the shipped gains are back. Printed per gain and law, as a markdown
table: the largest tracking error after the change, and the time from its end until the
error stays below 1 deg with no fault and no saturated tick (over ``--after`` s).

"At the bound" is the spec table's upper bound; "beyond" is 3 times it (alpha, beta) or
10 times, set on a copy of the gains without validation (the node would refuse it).

    python bench/gain_bounds.py                  # the table of docs/law.md, about 2 min
    python bench/gain_bounds.py --gains m_bar k3 --burst 50
"""

import argparse
import copy
import functools
import logging
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from aitsm_control.control import safety  # noqa: E402
from aitsm_control.control.control_loop import ControlLoop  # noqa: E402
from aitsm_control.control.plausibility import (  # noqa: E402
    PlausibilityChecker,
    PlausibilityLimits,
)
from aitsm_control.control.reference_sources import SinusoidSource  # noqa: E402
from aitsm_control.core import (  # noqa: E402
    CONTROLLER_CLASSES,
    SPECS,
    SinusoidReference,
    load_params_file,
    make_gains,
)
from aitsm_control.plant import FlexibleJointArm, load_simulator_params  # noqa: E402

DT = 0.001
JOINTS = ['joint1', 'joint2']
START = 500   # ticks before the change
GAINS = ['alpha', 'beta', 'rho1', 'rho2', 'k1', 'k2', 'k3', 'k4', 'mu1', 'mu2', 'mu',
         'theta_max', 'delta', 'boundary', 'm_bar']


def _with(gains, **values):
    """A copy of ``gains`` with per-joint values set, not validated."""
    out = copy.copy(gains)
    for name, value in values.items():
        x = np.full(gains.n_joints, float(value))
        x.setflags(write=False)
        object.__setattr__(out, name, x)
    return out


def _changed(name, bound, value, gains):
    """``gains`` with ``name`` at ``value``; mu1 needs mu2 above it (and mu2 <= its bound)."""
    if name == 'mu1':
        return _with(gains, mu1=value if value > bound else 0.99 * bound,
                     mu2=1.01 * value if value > bound else bound)
    return _with(gains, **{name: value})


def run(kind, changed, burst_ticks, after_ticks):
    """Returns (max error [deg], time back [s] or None if not back) of one change."""
    values = load_params_file(REPO / 'config' / f'{kind}.yaml')
    gains = make_gains(kind, values, DT)
    limits = safety.check_safety_values(
        {p.name: p.default_value(2) for p in safety.SAFETY_PARAMS}, 2, DT)
    reference = SinusoidSource(SinusoidReference(values['reference_amplitude'],
                                                 values['reference_period'],
                                                 values['reference_offset']))
    loop = ControlLoop(CONTROLLER_CLASSES[kind](gains), reference, limits, stamp_time=True,
                       plausibility=PlausibilityChecker(PlausibilityLimits.default(2)))
    arm = FlexibleJointArm(load_simulator_params(REPO / 'config' / 'simulator.yaml'), dt=DT)
    arm.reset(np.zeros(2))
    total = START + burst_ticks + after_ticks
    error = np.empty(total)
    bad = np.zeros(total, dtype=bool)
    limit = gains.effort_limit
    stamp = 1_000_000_000
    for k in range(total):
        if k == START:
            loop.stage(gains=changed(gains))
        elif k == START + burst_ticks:
            loop.stage(gains=gains)
        q, dq, effort = arm.measure()
        stamp += 1_000_000
        loop.receive(JOINTS, q.tolist(), dq.tolist(), effort.tolist(), stamp, k * DT)
        command, state, fault = loop.tick(stamp, k * DT, DT if k else 0.0)
        qd = state[2]
        error[k] = np.degrees(np.max(np.abs(qd - arm.q)))
        bad[k] = error[k] > 1.0 or fault != 0 or np.any(np.abs(command) >= limit)
        arm.step(command)
    end = START + burst_ticks
    late = np.flatnonzero(bad[end:])
    back = 0.0 if not len(late) else (late[-1] + 1) * DT
    return float(error[START:].max()), (None if late.size and late[-1] == after_ticks - 1
                                        else back)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--gains', nargs='*', default=GAINS)
    parser.add_argument('--burst', type=int, default=200, help='ms the gain is changed for')
    parser.add_argument('--after', type=float, default=10.0, help='s watched after it')
    args = parser.parse_args(argv)
    logging.disable(logging.CRITICAL)   # the loop's drop and fault lines: not the table's
    after = int(round(args.after / DT))
    print(f'{args.burst} ms bursts, {args.after:g} s watched after each\n')
    print('| gain | bound | at the bound: max error, back after '
          '| beyond: value, max error, back after |')
    print('| --- | --- | --- | --- |')

    def cell(result):
        err, back = result
        return f'{err:.1f} deg, ' + (f'> {args.after:g} s' if back is None else f'{back:.1f} s')

    for name in args.gains:
        for kind, label in (('aitsm', 'proposed'), ('itsm', 'Controller 2')):
            spec = next((s for s in SPECS[kind] if s.name == name), None)
            if spec is None or spec.upper is None:
                continue
            bound = spec.upper
            beyond = bound * (3.0 if name in ('alpha', 'beta') else 10.0)

            at = run(kind, functools.partial(_changed, name, bound, bound), args.burst, after)
            out = run(kind, functools.partial(_changed, name, bound, beyond), args.burst,
                      after)
            print(f'| `{name}` ({label}) | {bound:g} | {cell(at)} | {beyond:g}: {cell(out)} |',
                  flush=True)


if __name__ == '__main__':
    main()
