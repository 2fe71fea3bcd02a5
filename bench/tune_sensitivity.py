"""How much ``tune``'s objectives move when the gains move by a hair.

Scores a params file over the default scenario set (the paper's matrix), then again with
every searched gain multiplied by ``1 + e``, ``e`` drawn uniformly from ``[-rel, rel]``
(seeded), and prints the spread of both objectives::

    .venv/bin/python bench/tune_sensitivity.py config/aitsm_tuned.yaml --rel 1e-10
    .venv/bin/python bench/tune_sensitivity.py config/itsm.yaml --rel 1e-10 --samples 10

With the 0.045 deg encoder and d = 2 TDE, a change in the last digits of a gain changes
which encoder counts the run sees, and with them the even/odd alternation of the command
that makes up much of the chattering index; the tracking objective moves far less.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from aitsm_control.core import load_params_file  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.trials.trial import load_controller_params  # noqa: E402
from aitsm_control.tuning.evaluation import evaluate, nudged_spread, scenario_set  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('params', type=Path)
    parser.add_argument('--rel', type=float, default=1e-10, help='relative size (1e-10)')
    parser.add_argument('--samples', type=int, default=8)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args()

    kind = load_params_file(args.params).get('controller_type', 'aitsm')
    params = load_controller_params(args.params, kind)
    arm = load_simulator_params(REPO / 'config' / 'simulator.yaml')
    specs = scenario_set(kind)
    base = evaluate(params, specs, [arm])
    print(f'{args.params}: tracking {base.tracking:.5f} deg, chattering {base.smoothness:.4f} '
          f'N m{" (" + base.failure + ")" if base.failure else ""}')
    values = nudged_spread(kind, params, specs, [arm], args.rel, args.samples, args.seed)
    for tracking, smoothness in values:
        print(f'  gains x (1 +- {args.rel:g}): tracking {tracking:.5f} deg, chattering '
              f'{smoothness:.4f} N m')
    if values:
        v = np.array(values)
        for i, label in enumerate(('tracking [deg]', 'chattering [N m]')):
            print(f'{label}: min {v[:, i].min():.5f}, max {v[:, i].max():.5f}, spread '
                  f'{100 * (v[:, i].max() - v[:, i].min()) / base.values[i]:.1f}% of the '
                  'unmoved value')


if __name__ == '__main__':
    main()
