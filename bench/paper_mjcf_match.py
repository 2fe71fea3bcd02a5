"""How closely the paper's arm as MJCF follows FlexibleJointArm in the closed loop.

Usage::

    python bench/paper_mjcf_match.py [--runs aitsm:20 aitsm:30 aitsm:40 itsm:20]
                                     [--timestep 0.0005] [--solreffriction 0.01]
                                     [--no-coulomb]

For each run (law : period of scenario one, two periods, the metrics over the second, the
shipped ``config/<law>.yaml``), runs :func:`aitsm_control.simulation.plant_loop.run_plant`
on ``config/simulator.yaml`` (:class:`FlexibleJointArm`) and on
``config/simulator_paper_mjcf.yaml`` (:class:`MujocoArm`, ``config/models/paper_arm.xml``)
and prints per joint the RMS tracking error of both [deg] and the relative differences of
the RMS error and of the RMS torque. ``--timestep`` and ``--solreffriction`` change the
MJCF's integration step and its friction loss's time constant (written to a temporary
copy of the model); ``--no-coulomb`` takes the Coulomb friction out of both models.
"""

import argparse
import re
import sys
import tempfile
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


def arms(directory, timestep, solreffriction, coulomb):
    """(FlexibleJointArm, MujocoArm) of the paper's arm with the changes asked for."""
    arm_params = load_simulator_params(CONFIG / 'simulator.yaml')
    text = (CONFIG / 'models' / 'paper_arm.xml').read_text()
    if solreffriction is not None:
        text = re.sub(r'solreffriction="[^"]*"', f'solreffriction="{solreffriction:g} 1"', text)
    if not coulomb:
        arm_params = arm_params.replace(coulomb_friction=(0.0, 0.0))
        text = re.sub(r'frictionloss="[^"]*"', 'frictionloss="0"', text)
    model_file = Path(directory) / 'paper_arm.xml'
    model_file.write_text(text)
    values = make_plant(CONFIG / 'simulator_paper_mjcf.yaml').params.to_mapping()
    values.update(model_file=str(model_file), timestep=timestep or 0.0)
    return FlexibleJointArm(arm_params), MujocoArm(ModelArmParams(**values))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', nargs='+', default=['aitsm:20', 'aitsm:30', 'aitsm:40',
                                                       'itsm:20'])
    parser.add_argument('--timestep', type=float, default=None,
                        help="MJCF timestep [s] (default the model's, 0.0005)")
    parser.add_argument('--solreffriction', type=float, default=None,
                        help="friction loss time constant [s] (default the model's, 0.01)")
    parser.add_argument('--no-coulomb', action='store_true',
                        help='no Coulomb friction in either model')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as directory:
        fj, mj = arms(directory, args.timestep, args.solreffriction, not args.no_coulomb)
        print(f'MJCF timestep {mj.model.opt.timestep:g} s, solreffriction '
              f'{args.solreffriction if args.solreffriction is not None else 0.01:g} s, '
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
