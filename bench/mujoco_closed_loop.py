"""Speed of the closed loop of a law and a MuJoCo arm (times real time per core).

Usage::

    python bench/mujoco_closed_loop.py [--seconds 20] [--repeats 5] [--json]

For the paper's 2-joint arm as MJCF (``config/simulator_paper_mjcf.yaml``: cable
transmission, 0.5 ms timestep, two MuJoCo steps per 1 ms period) and the 7-joint Franka
Panda URDF (``config/simulator_panda.yaml``: rigid joints, 1 ms timestep, one ``mj_step``
call per period), runs :func:`aitsm_control.simulation.plant_loop.run_plant` with the AITSM
law (``config/aitsm.yaml``; for the Panda its per-joint values of joint 1 on all 7 joints,
``m_bar`` from the arm's inertia and the URDF's effort limits: not tuned gains) on a 5 deg,
4 s sinusoid about the initial positions, and prints the median over ``--repeats`` of:

- the real-time factor per core: simulated seconds per wall second, and per CPU second of
  this process (``time.process_time``), which a shared machine slows less;
- the cost of one tick [us], and of its two parts alone: the law's ``step`` and the
  plant's ``step`` (with a constant command).

The load average before and after is printed with them: on a shared machine the numbers
vary from run to run, and nothing here asserts a threshold.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aitsm_control.core import SinusoidReference, load_params_file, make_controller  # noqa: E402
from aitsm_control.plant import make_plant  # noqa: E402
from aitsm_control.simulation.plant_loop import run_plant  # noqa: E402

ARMS = {'paper_mjcf (2 joints, elastic)': 'simulator_paper_mjcf.yaml',
        'panda (7 joints, rigid)': 'simulator_panda.yaml'}


def law_params(arm):
    """config/aitsm.yaml for the arm's joints: joint 1's values on every joint, and for
    more than 2 joints ``m_bar`` = 0.1 x the diagonal of M(q0), at most 0.1 (the gain
    bound), instead of the paper arm's 0.012."""
    params = dict(load_params_file(REPO / 'config' / 'aitsm.yaml', 'controller'))
    n = arm.n_joints
    for key, value in list(params.items()):
        if isinstance(value, list) and len(value) == 2 and key != 'joint_names':
            params[key] = value if n == 2 else [value[0]] * n
    params['joint_names'] = list(arm.joint_names)
    params['effort_limit'] = arm.effort_limit.tolist()
    if n != 2:
        params['m_bar'] = np.minimum(0.1 * np.diag(arm.mass_matrix()), 0.1).tolist()
    return params


def part_costs(arm, params, ticks=5000):
    """(law step, plant step) [us per tick], each alone."""
    law = make_controller('aitsm', params, arm.dt)
    arm.reset()
    q, _, effort = arm.measure()
    law.reset(q, tau0=effort)
    zero = np.zeros(arm.n_joints)
    start = time.perf_counter()
    for _ in range(ticks):
        law.step(q, q, zero, zero)
    law_us = (time.perf_counter() - start) / ticks * 1e6
    hold = arm.gravity_torque()
    start = time.perf_counter()
    for _ in range(ticks):
        arm.step(hold)
    plant_us = (time.perf_counter() - start) / ticks * 1e6
    return law_us, plant_us


def measure(arm, seconds, repeats):
    params = law_params(arm)
    reference = SinusoidReference(np.radians(np.full(arm.n_joints, 5.0)), 4.0,
                                  arm.initial_positions)
    run_plant('aitsm', params, arm, reference, 0.5)  # warm-up: numba's kernels loaded
    walls, cpus, parts = [], [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        _, metrics = run_plant('aitsm', params, arm, reference, seconds)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
        parts.append(part_costs(arm, params))
    wall, cpu = float(np.median(walls)), float(np.median(cpus))
    law_us, plant_us = np.median(np.asarray(parts), axis=0)
    ticks = round(seconds / arm.dt)
    return {
        'seconds': metrics['duration_s'], 'diverged': metrics['diverged'],
        'rmse_deg_max': float(np.max(metrics['rmse_deg'])),
        'rtf_wall': metrics['duration_s'] / wall, 'rtf_cpu': metrics['duration_s'] / cpu,
        'tick_us': wall / ticks * 1e6, 'law_us': float(law_us), 'plant_us': float(plant_us),
        'substeps': arm.n_substeps,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='simulated s per run')
    parser.add_argument('--repeats', type=int, default=5, help='timed runs per arm')
    parser.add_argument('--json', action='store_true', help='one JSON line instead')
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.seconds <= 0.0:
        parser.error('--repeats must be >= 1 and --seconds > 0')
    load_before = os.getloadavg()
    rows = {}
    for name, params_file in ARMS.items():
        rows[name] = measure(make_plant(REPO / 'config' / params_file), args.seconds,
                             args.repeats)
    load_after = os.getloadavg()
    if args.json:
        print(json.dumps({'arms': rows, 'loadavg_before': load_before,
                          'loadavg_after': load_after, 'cpus': os.cpu_count()}))
        return 0
    print(f'load average before: {load_before[0]:.2f} {load_before[1]:.2f} '
          f'{load_before[2]:.2f} ({os.cpu_count()} CPUs)')
    print(f'median of {args.repeats} runs of {args.seconds:g} s simulated at 1 kHz, AITSM law')
    print(f'{"arm":32s} {"x real time":>11s} {"x per CPU s":>11s} {"tick us":>8s} '
          f'{"law us":>7s} {"plant us":>8s} {"substeps":>8s} {"rmse deg":>8s}')
    for name, r in rows.items():
        flag = ' (diverged)' if r['diverged'] else ''
        print(f'{name:32s} {r["rtf_wall"]:11.1f} {r["rtf_cpu"]:11.1f} {r["tick_us"]:8.1f} '
              f'{r["law_us"]:7.1f} {r["plant_us"]:8.1f} {r["substeps"]:8d} '
              f'{r["rmse_deg_max"]:8.3f}{flag}')
    print(f'load average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
