"""identify on a bag recorded from the simulated arm with a perturbed arm file.

The "user's arm" has its masses, friction, cable stiffness and damping, motor inertia and
damping 20-50 % off the shipped values, with the encoder's quantization on. The bag is a
60 s excitation recorded offline on it by the proposed law (the controller node cannot
follow a multi-sine yet), written with the simulator's joint_states conventions.
"""

import math

import numpy as np
import pytest
from scipy import signal

from aitsm_control.identification.cli import build_parser, run
from aitsm_control.identification.data import write_run_bag
from aitsm_control.identification.excitation import ExcitationRun
from aitsm_control.identification.model import BASE_NAMES, base_parameters
from aitsm_control.plant import load_simulator_params
from aitsm_control.simulation.closed_loop import run_record
from aitsm_control.trials.scenarios import RunSpec
from aitsm_control.trials.trial import find_config_file, load_controller_params

pytestmark = pytest.mark.slow

SHIPPED = load_simulator_params(find_config_file('simulator.yaml'))
TRUE = SHIPPED.replace(
    link_masses=(3.4, 0.85), link_com=(0.16, 0.17), link_inertias=(0.035, 0.0065),
    motor_inertia=(0.045, 0.024), motor_damping=(0.4, 0.2),
    cable_stiffness=(1100.0, 1100.0), cable_damping=(0.9, 0.3),
    coulomb_friction=(0.42, 0.1), viscous_friction=(0.14, 0.035))
LAW = load_controller_params(find_config_file('aitsm.yaml'), 'aitsm')


def test_the_true_arm_is_20_to_50_percent_off():
    for name in ('link_masses', 'coulomb_friction', 'viscous_friction', 'cable_stiffness',
                 'motor_inertia', 'motor_damping', 'cable_damping'):
        change = np.abs(np.array(getattr(TRUE, name)) / np.array(getattr(SHIPPED, name)) - 1)
        assert np.all((change >= 0.2) & (change <= 0.5)), name
    assert TRUE.encoder_resolution_deg == 0.045


@pytest.fixture(scope='module')
def outcome(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('identify')
    record = run_record(ExcitationRun('aitsm', TRUE.initial_positions, duration_s=60.0), LAW,
                        TRUE)
    bag = write_run_bag(record, TRUE, tmp / 'excitation')
    argv = [str(bag), '--out', str(tmp / 'out')]
    out = run(build_parser().parse_args(argv), argv)
    out['bag'] = bag
    return out


def test_identifiable_combinations_are_recovered_within_a_few_percent(outcome):
    base = outcome['result'].base
    truth = base_parameters(TRUE)
    assert base.status == ['identified'] * len(BASE_NAMES)
    error = base.estimate / truth - 1.0
    np.testing.assert_array_less(np.abs(error), 0.02)      # every one within 2 %
    # each with its standard error (noise only: the few tenths of a percent of bias the
    # rigid-arm approximation leaves are not in it, docs/identification.md)
    rel_se = base.se / np.abs(base.estimate)
    assert np.all((rel_se > 0.0) & (rel_se < 0.01))


def test_elastic_combinations_the_data_determines_are_recovered(outcome):
    el = outcome['result'].elastic
    assert el is not None and el.directions
    start = dict(zip(el.names, el.start, strict=True))
    for d in el.directions:
        true_ratio = math.prod((TRUE_VALUE(name) / start[name]) ** e
                               for name, e in d['exponents'].items())
        assert d['ratio_to_start'] == pytest.approx(true_ratio, rel=0.05), d['combination']
        assert d['rel_se'] <= 0.10
    # joint 2's cable stiffness is one of them, on its own
    params = outcome['result'].params
    assert outcome['result'].status['cable_stiffness[1]'] == 'identified (output error)'
    assert params.cable_stiffness[1] == pytest.approx(1100.0, rel=0.05)


def TRUE_VALUE(scalar):
    return getattr(TRUE, scalar[:-3])[int(scalar[-2])]


def test_the_friction_velocity_scale_is_found_again(outcome):
    # The arm's is the shipped 0.01 rad/s: found within 10 % (0.0094 measured), with its
    # standard error from the bootstrap over the reversal windows.
    result = outcome['result']
    vs = result.velocity_scale
    assert result.status['friction_velocity_scale'] == 'identified'
    assert result.params.friction_velocity_scale == pytest.approx(0.01, rel=0.1)
    assert not vs.one_sided and vs.interval[0] < vs.estimate < vs.interval[1]
    assert 0.05 < vs.se_log < 0.5
    assert vs.windows[0] > 50 and vs.windows[1] > 50


def test_values_the_data_cannot_support_are_not_reported_as_measured(outcome):
    result = outcome['result']
    status, params = result.status, result.params
    # single masses are combinations: labelled so, not as identified
    for scalar in ('link_masses[0]', 'link_masses[1]', 'link_com[0]', 'link_inertias[0]'):
        assert status[scalar].startswith('set from'), scalar
    # the cable damping is not determined: kept at the starting value exactly, and said so
    assert params.cable_damping == SHIPPED.cable_damping
    assert status['cable_damping[0]'] == 'not identified: kept'
    assert any(w.startswith('cable_damping[0]: not determined') for w in result.warnings)
    # one consistent physical set: it reproduces the identified combinations
    np.testing.assert_allclose(base_parameters(params), result.base.estimate, rtol=1e-6)


def test_the_outputs_load_and_report(outcome):
    written = outcome['written']
    loaded = load_simulator_params(written['params'])
    assert loaded == outcome['result'].params     # every value, to the last bit
    np.testing.assert_allclose(base_parameters(loaded), outcome['result'].base.estimate,
                               rtol=1e-6)
    text = written['report'].read_text()
    for heading in ('## Prediction of the validation data', '## Identified combinations',
                    '## Elastic terms', '## Physical values', '## Warnings'):
        assert heading in text
    assert [p.name for p in written['figures']] == ['validation_torque.png',
                                                    'validation_position.png']
    assert all(p.stat().st_size > 10_000 for p in written['figures'])


def test_the_held_out_data_is_predicted_far_better(outcome):
    start, ident = outcome['predictions']['start'], outcome['predictions']['identified']
    np.testing.assert_array_less(ident.torque_rms_error, 0.1 * start.torque_rms_error)
    np.testing.assert_array_less(ident.position_rms_error, 0.1 * start.position_rms_error)


def _lowpassed_differences(spec, law, arm):
    sos = signal.butter(2, 10.0, fs=1000.0, output='sos')
    true = run_record(spec, law, TRUE).series
    other = run_record(spec, law, arm).series
    tau = signal.sosfiltfilt(sos, other['tau'] - true['tau'], axis=0)
    error = signal.sosfiltfilt(sos, (other['qd'] - other['q']) - (true['qd'] - true['q']),
                               axis=0)
    return np.sqrt(np.mean(tau ** 2, axis=0)), np.sqrt(np.mean(error ** 2, axis=0))


def test_the_identified_file_predicts_the_closed_loop_far_better_than_the_shipped_one(outcome):
    # The controller's torque and tracking error in scenario one (T = 20 s), compared below
    # 10 Hz: above it the laws' tick-to-tick chatter depends on each run's history more
    # than on the arm (bench/identification.py shows the floor).
    identified = load_simulator_params(outcome['written']['params'])
    spec = RunSpec('aitsm', 'one', 20.0)
    tau_id, err_id = _lowpassed_differences(spec, LAW, identified)
    tau_sh, err_sh = _lowpassed_differences(spec, LAW, SHIPPED)
    np.testing.assert_array_less(tau_id, 0.1 * tau_sh)
    np.testing.assert_array_less(err_id, 0.25 * err_sh)


def test_fix_keeps_values_and_the_rest_still_reproduces_the_combinations(outcome, tmp_path):
    # Masses kept at the (wrong) starting ones: the centres of mass and inertias take up the
    # identified combinations. Two bags (the same one twice) and a validation bag.
    bag = str(outcome['bag'])
    argv = [bag, bag, '--validate', bag, '--fix', 'link_masses,motor_inertia[1]',
            '--no-elastic', '--no-plots', '--out', str(tmp_path / 'fixed')]
    fixed = run(build_parser().parse_args(argv), argv)
    result = fixed['result']
    assert load_simulator_params(fixed['written']['params']) == result.params
    assert fixed['data'].n_samples == 2 * outcome['data'].n_samples
    assert result.params.link_masses == SHIPPED.link_masses
    assert result.params.motor_inertia[1] == SHIPPED.motor_inertia[1]
    assert result.status['link_masses[0]'] == 'kept (--fix)'
    assert result.status['link_com[1]'].startswith('set from')
    # IM2 is kept with joint 2's motor inertia; the other eight are fitted and reproduced
    assert result.base.status[BASE_NAMES.index('IM2')] == 'kept (--fix)'
    fitted = [i for i, st in enumerate(result.base.status) if st == 'identified']
    assert len(fitted) == 8
    np.testing.assert_allclose(base_parameters(result.params)[fitted],
                               result.base.estimate[fitted], rtol=1e-6)
    assert f'validation: {bag}' in fixed['written']['report'].read_text()
