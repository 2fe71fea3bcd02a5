"""identify on an arm whose friction velocity scale is 10 times off the shipped file.

1. The "user's arm" of ``bench/identification.py`` (:data:`identification.TRUE_ARM`: its
   masses, friction, cable and motor values 20-50 % off the shipped file, the encoder's
   quantization on) with ``friction_velocity_scale`` = ``--velocity-scale`` (default
   0.001 rad/s; the shipped file has 0.01).
2. Two excitations recorded on it with the proposed law, ``--duration`` long: a multi-sine
   of 0.1-0.5 Hz, and the shipped one (0.1-2 Hz), each written as a bag of joint_states.
3. ``identify`` on each bag with the shipped file as ``--init``, twice: with the velocity
   scale kept (``--fix friction_velocity_scale``: what ``identify`` did before it fitted
   it) and fitted.
4. The closed loop predicted: scenario one, T = 20 s, the paper's gains, on the arm and on
   each file. Per joint, over the scored (second) period: the RMS difference of the
   controller's torque (20 ms means) and of the tracking error (20 ms means) from the
   arm's run, relative to the arm's RMS; and the relative difference of the tracking
   error's RMS (the trial's RMSE). The "floor" row: the arm with link 2's inertia 1 % off.

Usage::

    .venv/bin/python bench/identification_velocity_scale.py --out /tmp/vsbench \\
        [--velocity-scale 0.001] [--duration 60]

Prints the numbers; writes the bags, the identified files and reports into --out.
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from identification import TRUE_ARM  # noqa: E402

from aitsm_control.identification.cli import build_parser, run  # noqa: E402
from aitsm_control.identification.data import write_run_bag  # noqa: E402
from aitsm_control.identification.excitation import ExcitationRun  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.simulation.closed_loop import run_record  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402
from aitsm_control.trials.trial import load_controller_params  # noqa: E402

#: The excitations: label, band [Hz].
EXCITATIONS = (('multi-sine 0.1-0.5 Hz', (0.1, 0.5)), ('shipped excitation 0.1-2 Hz', (0.1, 2.0)))
#: Samples per mean of the compared series (20 ms at 1 kHz).
MEAN_SAMPLES = 20


def _means(x):
    m = x.shape[0] // MEAN_SAMPLES * MEAN_SAMPLES
    return x[:m].reshape(-1, MEAN_SAMPLES, x.shape[1]).mean(axis=1)


def prediction(spec, law, arm, model):
    """Closed-loop prediction errors of ``model`` for ``arm`` (module docstring, 4).

    Returns
    -------
    torque, error, rmse : (2,) ndarray
        Relative RMS difference of the 20 ms means of the torque and of the tracking error,
        and the relative difference of the tracking error's RMS, per joint.
    """
    runs = [run_record(spec, law, a).series for a in (arm, model)]
    scored = [s['t'] >= spec.period_s * (spec.n_periods - 1) for s in runs]
    tau = [_means(s['tau'][k]) for s, k in zip(runs, scored, strict=True)]
    err = [(s['qd'] - s['q'])[k] for s, k in zip(runs, scored, strict=True)]

    def rel(a, b):
        return np.sqrt(np.mean((b - a) ** 2, axis=0) / np.mean(a ** 2, axis=0))

    rmse = [np.sqrt(np.mean(e ** 2, axis=0)) for e in err]
    return rel(*tau), rel(_means(err[0]), _means(err[1])), rmse[1] / rmse[0] - 1.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, required=True)
    parser.add_argument('--velocity-scale', type=float, default=0.001,
                        help="the arm's friction_velocity_scale [rad/s] (default 0.001)")
    parser.add_argument('--duration', type=float, default=60.0, help='excitation length [s]')
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    shipped = load_simulator_params(ROOT / 'config' / 'simulator.yaml')
    arm = shipped.replace(**{k: tuple(v) for k, v in TRUE_ARM.items()},
                          friction_velocity_scale=args.velocity_scale)
    law = load_controller_params(ROOT / 'config' / 'aitsm.yaml', 'aitsm')
    spec = RunSpec('aitsm', 'one', 20.0)
    floor = arm.replace(link_inertias=(arm.link_inertias[0], 1.01 * arm.link_inertias[1]))
    print(f"the arm: bench/identification.py's, friction_velocity_scale "
          f'{args.velocity_scale:g} rad/s (shipped file: {shipped.friction_velocity_scale:g})')

    found, files = [], {}
    for label, band in EXCITATIONS:
        key = f'{band[0]:g}-{band[1]:g}Hz'
        excitation = ExcitationRun('aitsm', arm.initial_positions, duration_s=args.duration,
                                   band_hz=band)
        bag = args.out / f'bag_{key}'
        if bag.exists():
            shutil.rmtree(bag)
        write_run_bag(run_record(excitation, law, arm), arm, bag)
        for variant, extra in (('kept', ['--fix', 'friction_velocity_scale']),
                               ('fitted', [])):
            argv = [str(bag), '--out', str(args.out / f'identified_{key}_{variant}'),
                    '--no-plots', *extra]
            t0 = time.perf_counter()
            out = run(build_parser().parse_args(argv), argv)
            wall = time.perf_counter() - t0
            files[label, variant] = load_simulator_params(out['written']['params'])
            if variant == 'fitted':
                found.append((label, out['result'], wall))

    print()
    print('| excitation | found [rad/s] | standard error of ln v_s | 95 % interval [rad/s] '
          '| status | identify wall time [s] |')
    print('| --- | --- | --- | --- | --- | --- |')
    for label, result, wall in found:
        vs = result.velocity_scale
        interval = (f'at most {vs.interval[1]:.3g}' if vs.one_sided
                    else f'{vs.interval[0]:.3g}-{vs.interval[1]:.3g}')
        print(f'| {label} | {result.params.friction_velocity_scale:.4g} | '
              f'{vs.se_log:.2f} ({vs.se_log * vs.estimate:.2g} rad/s) | {interval} | '
              f'{result.status["friction_velocity_scale"]} | {wall:.1f} |')

    print()
    print('closed loop, scenario one, T = 20 s, paper gains; joint 1 / joint 2, over the '
          'second period')
    print('| bag | arm file | v_s [rad/s] | torque (20 ms means) | tracking error (20 ms means) '
          '| tracking error RMS |')
    print('| --- | --- | --- | --- | --- | --- |')

    def row(bag, name, model):
        tau, err, rmse = prediction(spec, law, arm, model)
        pct = ' | '.join(f'{100 * a[0]:.2f} % / {100 * a[1]:.2f} %' for a in (tau, err))
        print(f'| {bag} | {name} | {model.friction_velocity_scale:.4g} | {pct} | '
              f'{100 * rmse[0]:+.2f} % / {100 * rmse[1]:+.2f} % |')

    row('-', 'shipped', shipped)
    row('-', 'floor: the arm, I2 +1 %', floor)
    for label, _ in EXCITATIONS:
        row(label, 'identified, v_s kept', files[label, 'kept'])
        row(label, 'identified, v_s fitted', files[label, 'fitted'])
    s = run_record(spec, law, arm).series
    e_rms = np.degrees(np.sqrt(np.mean((s['qd'] - s['q'])[s['t'] >= 20.0] ** 2, axis=0)))
    print(f"\nthe arm's tracking error RMS over the second period: {e_rms[0]:.4f} / "
          f'{e_rms[1]:.4f} deg (encoder step {arm.encoder_resolution_deg:g} deg)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
