"""Identification on the simulated arm, measured: wall time and closed-loop prediction.

1. A "user's arm": the shipped ``config/simulator.yaml`` with the masses, friction, cable
   stiffness and damping, motor inertia and damping off by 20-50 % (:data:`TRUE_ARM`),
   encoder quantization on.
2. An excitation recorded on it (``trial --scenario excitation`` offline: the proposed law
   tracking the multi-sine), written as a bag of joint_states.
3. ``identify`` on that bag (timed: the wall time of the whole command).
4. The closed loop predicted: validation runs (scenario one at T = 20 s with both laws, and
   another excitation) with the true arm, the identified file and the shipped file; per
   joint the RMS difference of the controller's torque and of the tracking error from the
   true arm's run.

Usage::

    .venv/bin/python bench/identification.py --out /tmp/idbench [--duration 60]

Prints the numbers; writes the bag, the identified file and the report into --out.
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from scipy import signal

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from aitsm_control.identification.cli import main as identify_main  # noqa: E402
from aitsm_control.identification.data import write_run_bag  # noqa: E402
from aitsm_control.identification.excitation import ExcitationRun  # noqa: E402
from aitsm_control.plant import load_simulator_params  # noqa: E402
from aitsm_control.simulation.closed_loop import run_record  # noqa: E402
from aitsm_control.trials.scenarios import RunSpec  # noqa: E402
from aitsm_control.trials.trial import load_controller_params  # noqa: E402

#: The "user's arm": every value the fit changes, off from the shipped one.
TRUE_ARM = {
    'link_masses': [3.4, 0.85],           # +36 %, -29 %
    'link_com': [0.16, 0.17],
    'link_inertias': [0.035, 0.0065],
    'motor_inertia': [0.045, 0.024],      # +36 %, -27 %
    'motor_damping': [0.4, 0.2],          # +33 %, -33 %
    'cable_stiffness': [1100.0, 1100.0],  # -27 %, +38 %
    'cable_damping': [0.9, 0.3],          # +29 %, -25 %
    'coulomb_friction': [0.42, 0.1],      # +40 %, -33 %
    'viscous_friction': [0.14, 0.035],    # +40 %, -30 %
}


def write_true_arm(path):
    shipped = load_simulator_params(ROOT / 'config' / 'simulator.yaml')
    values = shipped.replace(**{k: tuple(v) for k, v in TRUE_ARM.items()}).to_mapping()
    path.write_text(yaml.safe_dump({'/**/simulator': {'ros__parameters': values}},
                                   default_flow_style=None))
    return load_simulator_params(path)


#: Low-pass of the compared series [Hz]: below it the loop is predictable; above it the
#: tick-to-tick chatter of the TDE laws depends on the run's history more than on the arm
#: (the "floor" row: the true arm with one link inertia 1 % off).
COMPARE_CUTOFF_HZ = 10.0


def closed_loop_errors(spec, params, arms):
    """RMS torque and tracking-error differences of each arm's run from the true arm's.

    Returns
    -------
    dict
        Per arm name: (torque raw, torque low-passed, error raw, error low-passed), each
        (2,) [N m] or [deg]; ``true_tau_rms``, ``true_e_rms_deg``.
    """
    sos = signal.butter(2, COMPARE_CUTOFF_HZ, fs=1.0 / arms['true'].control_dt, output='sos')
    runs = {name: run_record(spec, params, arm).series for name, arm in arms.items()}
    true = runs['true']
    e_true = true['qd'] - true['q']
    out = {'true_tau_rms': np.sqrt(np.mean(true['tau'] ** 2, axis=0)),
           'true_e_rms_deg': np.degrees(np.sqrt(np.mean(e_true ** 2, axis=0)))}

    def rms(a, b, lowpass):
        d = a - b
        if lowpass:
            d = signal.sosfiltfilt(sos, d, axis=0)
        return np.sqrt(np.mean(d ** 2, axis=0))

    for name, s in runs.items():
        if name == 'true':
            continue
        e = s['qd'] - s['q']
        out[name] = (rms(s['tau'], true['tau'], False), rms(s['tau'], true['tau'], True),
                     np.degrees(rms(e, e_true, False)), np.degrees(rms(e, e_true, True)))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, required=True)
    parser.add_argument('--duration', type=float, default=60.0, help='excitation length [s]')
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    true = write_true_arm(args.out / 'true_arm.yaml')
    shipped = load_simulator_params(ROOT / 'config' / 'simulator.yaml')
    laws = {kind: load_controller_params(ROOT / 'config' / f'{kind}.yaml', kind)
            for kind in ('aitsm', 'itsm')}

    t0 = time.perf_counter()
    spec = ExcitationRun('aitsm', true.initial_positions, duration_s=args.duration)
    record = run_record(spec, laws['aitsm'], true)
    bag = args.out / 'excitation_bag'
    if bag.exists():
        shutil.rmtree(bag)
    write_run_bag(record, true, bag)
    print(f'excitation: {args.duration:g} s recorded and written in '
          f'{time.perf_counter() - t0:.1f} s: {bag}')

    out = args.out / 'identified'
    t0 = time.perf_counter()
    status = identify_main([str(bag), '--out', str(out)])
    wall = time.perf_counter() - t0
    print(f'identify: exit {status}, wall time {wall:.1f} s for a {args.duration:g} s bag '
          f'at 1 kHz')
    identified = load_simulator_params(out / 'simulator_identified.yaml')

    floor = true.replace(link_inertias=(true.link_inertias[0], 1.01 * true.link_inertias[1]))
    arms = {'true': true, 'identified': identified, 'shipped': shipped, 'floor': floor}
    validations = [
        ('scenario one, T = 20 s, aitsm', RunSpec('aitsm', 'one', 20.0), laws['aitsm']),
        ('scenario one, T = 20 s, itsm', RunSpec('itsm', 'one', 20.0), laws['itsm']),
        ('excitation (another motion: seed 1, 0.2-1.5 Hz, 30 s), aitsm',
         ExcitationRun('aitsm', true.initial_positions, duration_s=30.0, band_hz=(0.2, 1.5),
                       seed=1), laws['aitsm']),
    ]
    print()
    print("closed-loop prediction: RMS difference from the true arm's run, joint 1 / joint 2 "
          f'(raw, and low-passed at {COMPARE_CUTOFF_HZ:g} Hz)')
    print('| validation run | arm file | torque [N m] | torque < 10 Hz [N m] | tracking error '
          '[deg] | tracking error < 10 Hz [deg] |')
    print('| --- | --- | --- | --- | --- | --- |')

    def pair(v, digits):
        return f'{v[0]:.{digits}f} / {v[1]:.{digits}f}'

    for label, vspec, params in validations:
        errors = closed_loop_errors(vspec, params, arms)
        print(f'| {label} | true arm (its torque RMS {pair(errors["true_tau_rms"], 2)} N m, '
              f'tracking error RMS {pair(errors["true_e_rms_deg"], 3)} deg) | | | | |')
        for name, text in (('identified', 'identified'), ('shipped', 'shipped'),
                           ('floor', 'floor: true, I2 +1 %')):
            tau, tau_lp, e, e_lp = errors[name]
            print(f'| | {text} | {pair(tau, 4)} | {pair(tau_lp, 4)} | {pair(e, 4)} | '
                  f'{pair(e_lp, 4)} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
