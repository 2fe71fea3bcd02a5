"""How closely the paper's arm as MJCF follows FlexibleJointArm in the closed loop.

Usage::

    python bench/paper_mjcf_match.py [--runs aitsm:20 aitsm:30 aitsm:40 itsm:20 ...]
                                     [--timestep 0.0005] [--no-coulomb]

For each run (law : period of scenario one, two periods, the metrics over the second, the
shipped ``config/<law>.yaml``), runs :func:`aitsm_control.simulation.plant_loop.run_plant`
on ``config/simulator.yaml`` (:class:`FlexibleJointArm`) and on
``config/simulator_paper_mjcf.yaml`` (:class:`MujocoArm`, ``config/models/paper_arm.xml``)
and prints per joint the RMS tracking error of both [deg] and the relative differences of
the RMS error and of the RMS torque. ``--timestep`` changes the MJCF arm's integration
step; ``--no-coulomb`` takes the Coulomb friction (the tanh term of eq. (2), which the
simulator adds to the MJCF arm) out of both models.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import FlexibleJointArm, load_simulator_params, make_plant  # noqa: E402
from aitsm_control.plant.model_params import ModelArmParams  # noqa: E402
from aitsm_control.plant.mujoco_arm import MujocoArm  # noqa: E402
from aitsm_control.simulation.plant_loop import run_plant  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402

CONFIG = REPO / 'config'


def arms(timestep, coulomb):
    """(FlexibleJointArm, MujocoArm) of the paper's arm with the changes asked for."""
    arm_params = load_simulator_params(CONFIG / 'simulator.yaml')
    values = make_plant(CONFIG / 'simulator_paper_mjcf.yaml').params.to_mapping()
    values.update(timestep=timestep or 0.0)
    if not coulomb:
        arm_params = arm_params.replace(coulomb_friction=(0.0, 0.0))
        values.update(coulomb_friction=0.0)
    return FlexibleJointArm(arm_params), MujocoArm(ModelArmParams(**values))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', nargs='+', default=['aitsm:20', 'aitsm:30', 'aitsm:40',
                                                       'itsm:20', 'itsm:30', 'itsm:40'])
    parser.add_argument('--timestep', type=float, default=None,
                        help="MJCF timestep [s] (default the model's, 0.0005)")
    parser.add_argument('--no-coulomb', action='store_true',
                        help='no Coulomb friction in either model')
    args = parser.parse_args(argv)
    fj, mj = arms(args.timestep, not args.no_coulomb)
    print(f'MJCF timestep {mj.model.opt.timestep:g} s, '
          f'Coulomb friction {"off" if args.no_coulomb else "on"}')
    print(f'{"run":12s} {"rmse FJA [deg]":>20s} {"rmse MJCF [deg]":>20s} '
          f'{"rmse diff":>16s} {"torque diff":>18s}')
    for run in args.runs:
        kind, period = run.split(':')
        spec = RunSpec(kind, 'one', float(period))
        params = load_params_file(CONFIG / f'{kind}.yaml', 'controller')
        a, b = (run_plant(kind, params, arm, spec.reference(), spec.duration_s,
                          spec.window_s)[1] for arm in (fj, mj))
        d_rmse = b['rmse_deg'] / a['rmse_deg'] - 1.0
        d_tau = b['effort_rms'] / a['effort_rms'] - 1.0

        def pair(x, fmt, unit=''):
            return ' '.join(format(v, fmt) + unit for v in np.asarray(x))

        print(f'{run:12s} {pair(a["rmse_deg"], "9.4f"):>20s} '
              f'{pair(b["rmse_deg"], "9.4f"):>20s} {pair(100 * d_rmse, "+6.1f", "%"):>16s} '
              f'{pair(100 * d_tau, "+7.2f", "%"):>18s}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
