"""The Coulomb friction's velocity scale, by output error on the reversals (friction.py).

The slow tests record excitations on the "user's arm" of ``bench/identification.py`` (its
masses, friction, cable and motor values 20-50 % off the shipped file) with a velocity
scale 10 times off the shipped one either way, and one without Coulomb friction, where
the velocity scale shapes nothing.
"""

import math

import numpy as np
import pytest

from aitsm_control.identification.cli import build_parser, run
from aitsm_control.identification.data import Segment, write_run_bag
from aitsm_control.identification.excitation import ExcitationRun
from aitsm_control.identification.fit import FitOptions, prepare_segments
from aitsm_control.identification.friction import (
    RK4_RATE_LIMIT,
    min_velocity_scale,
    reversal_windows,
)
from aitsm_control.plant import ArmParams, load_simulator_params
from aitsm_control.plant import dynamics as dyn
from aitsm_control.simulation.closed_loop import run_record
from aitsm_control.trials.scenarios import RunSpec
from aitsm_control.trials.trial import find_config_file, load_controller_params

SHIPPED = load_simulator_params(find_config_file('simulator.yaml'))
ARM = SHIPPED.replace(
    link_masses=(3.4, 0.85), link_com=(0.16, 0.17), link_inertias=(0.035, 0.0065),
    motor_inertia=(0.045, 0.024), motor_damping=(0.4, 0.2),
    cable_stiffness=(1100.0, 1100.0), cable_damping=(0.9, 0.3),
    coulomb_friction=(0.42, 0.1), viscous_friction=(0.14, 0.035))
LAW = load_controller_params(find_config_file('aitsm.yaml'), 'aitsm')
JOINTS = ('joint1', 'joint2')


def _segment(q, tau=None, start=0.0):
    t = start + np.arange(q.shape[0]) * 1e-3
    tau = np.zeros_like(q) if tau is None else tau
    return Segment(t, q, tau, None, 'test')


def test_the_coulomb_columns_for_another_velocity_scale_are_those_prepare_builds():
    rng = np.random.default_rng(4)
    t = np.arange(6000) * 1e-3
    q = np.column_stack([0.4 * np.sin(2 * np.pi * 0.6 * t), 0.3 * np.cos(2 * np.pi * 0.9 * t)])
    q += rng.normal(scale=1e-4, size=q.shape)
    tau = rng.normal(size=q.shape)
    segments = [_segment(q[:3500], tau[:3500]), _segment(q[3500:], tau[3500:], 4.0)]
    options = FitOptions()
    prep = prepare_segments(segments, 1e-3, ArmParams(friction_velocity_scale=0.01), options)
    other = prepare_segments(segments, 1e-3, ArmParams(friction_velocity_scale=0.003), options)
    moved = prep.with_velocity_scale(0.003)
    assert moved.velocity_scale == 0.003 and prep.velocity_scale == 0.01
    np.testing.assert_allclose(moved.y_f, other.y_f, rtol=1e-12, atol=1e-12)
    assert not np.allclose(prep.y_f, other.y_f, rtol=1e-6, atol=0.0)
    assert prep.with_velocity_scale(0.01) is prep


def test_the_smallest_velocity_scale_keeps_the_plant_s_friction_within_its_rk4_step():
    # The rate of the link velocities' decay at zero speed, from the plant's own equations
    # (a numerical Jacobian of its state derivative), times the RK4 step: at the smallest
    # velocity scale it reaches RK4_RATE_LIMIT (within 2.78 RK4 is stable), and no more.
    arm = ARM.replace(viscous_friction=(0.0, 0.0), cable_damping=(0.0, 0.0),
                      motor_damping=(0.0, 0.0))
    v_min = min_velocity_scale(arm)
    p = dyn.params_vector(arm.replace(friction_velocity_scale=v_min))
    worst = 0.0
    h = 1e-9
    for q2 in np.linspace(0.0, np.pi, 181):
        x = np.array([0.3, q2, 0.0, 0.0, 0.3, q2, 0.0, 0.0])
        jac = np.empty((2, 2))
        for k in range(2):
            up, down = x.copy(), x.copy()
            up[2 + k] += h
            down[2 + k] -= h
            jac[:, k] = (dyn.state_derivative(up, 0.0, p, np.zeros(2))[2:4]
                         - dyn.state_derivative(down, 0.0, p, np.zeros(2))[2:4]) / (2 * h)
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(jac)))))
    np.testing.assert_allclose(worst * arm.integration_dt, RK4_RATE_LIMIT, rtol=0.01)
    assert min_velocity_scale(arm.replace(coulomb_friction=(0.0, 0.0))) == 0.0


def test_reversal_windows_are_centred_on_the_reversals_of_a_moving_joint():
    # Joint 1 swings (reversals at t = 0.5 + k s); joint 2 is held, dithering by one encoder
    # step: its filtered velocity crosses zero too, but it never moves.
    t = np.arange(12000) * 1e-3
    step = math.radians(0.045)
    q = np.column_stack([0.5 * np.sin(np.pi * t), step * (np.arange(12000) // 7 % 2)])
    prep = prepare_segments([_segment(q)], 1e-3, ArmParams(), FitOptions())
    starts, joint = reversal_windows(prep, (0, 1), 300, 0.02, 100)
    assert set(joint.tolist()) == {0}
    centres = (starts + 150) * 1e-3
    expected = np.arange(0.5, 12.0, 1.0)
    expected = expected[(expected > 0.25 + 0.15) & (expected < 11.75 - 0.15)]
    np.testing.assert_allclose(centres, expected, rtol=0, atol=0.003)
    assert np.all(np.diff(starts) >= 300)            # they do not overlap
    capped, _ = reversal_windows(prep, (0,), 300, 0.02, 4)
    assert len(capped) == 4 and capped[0] == starts[0] and capped[-1] == starts[-1]


def _identify(tmp, arm, band, duration, extra=()):
    spec = ExcitationRun('aitsm', arm.initial_positions, duration_s=duration, band_hz=band)
    bag = write_run_bag(run_record(spec, LAW, arm), arm, tmp / 'bag')
    argv = [str(bag), '--out', str(tmp / 'id'), '--no-plots', *extra]
    out = run(build_parser().parse_args(argv), argv)
    # the written file loads with the simulator's own loader, and is what was found
    assert load_simulator_params(out['written']['params']) == out['result'].params
    return out


def _prediction(arm, model):
    """Relative RMS differences of a closed-loop run on ``model`` from one on ``arm``:
    torque and tracking error, 20 ms means over the scored (second) period, per joint."""
    spec = RunSpec('aitsm', 'one', 20.0)
    runs = [run_record(spec, LAW, a).series for a in (arm, model)]
    out = []
    for key in ('tau', 'e'):
        a, b = ((s['tau'] if key == 'tau' else s['qd'] - s['q'])[s['t'] >= 20.0]
                for s in runs)
        a, b = (x[:x.shape[0] // 20 * 20].reshape(-1, 20, 2).mean(axis=1) for x in (a, b))
        out.append(np.sqrt(np.mean((b - a) ** 2, axis=0) / np.mean(a ** 2, axis=0)))
    return out


@pytest.mark.slow
def test_a_sharp_friction_is_found_from_a_slow_multi_sine_and_the_closed_loop_follows(
        tmp_path):
    # v_s = 0.001 rad/s, the shipped file says 0.01; a 60 s multi-sine of 0.1-0.5 Hz.
    arm = ARM.replace(friction_velocity_scale=0.001)
    out = _identify(tmp_path, arm, (0.1, 0.5), 60.0)
    result = out['result']
    vs = result.velocity_scale
    assert result.status['friction_velocity_scale'].startswith('identified (at most')
    # sharper than the sampling resolves: the data bound it from above only, and the
    # shipped 0.01 lies far outside
    assert vs.one_sided and vs.interval[1] < 0.004
    found = result.params.friction_velocity_scale
    assert vs.bounds[0] <= found <= vs.interval[1] and found == vs.estimate
    assert 0.0 < vs.se_log < 1.0
    report = out['written']['report'].read_text()
    assert '## Velocity scale of the Coulomb friction' in report
    assert '| `friction_velocity_scale` | rad/s | 0.01 |' in report
    text = out['written']['params'].read_text()
    assert '# identified (at most' in text
    # In closed loop (the paper's gains, T = 20 s) the identified file predicts the
    # controller's torque within 5 % and its tracking error within 30 % per joint; with
    # the shipped velocity scale kept, joint 1's tracking error was 9 % off.
    tau, error = _prediction(arm, result.params)
    np.testing.assert_array_less(tau, 0.05)
    np.testing.assert_array_less(error, 0.30)
    tau_kept, error_kept = _prediction(arm, result.params.replace(
        friction_velocity_scale=SHIPPED.friction_velocity_scale))
    assert error[0] < 0.5 * error_kept[0]


@pytest.mark.slow
def test_a_smooth_friction_is_found_within_a_few_percent(tmp_path):
    # v_s = 0.1 rad/s, the shipped excitation band, 30 s.
    arm = ARM.replace(friction_velocity_scale=0.1)
    result = _identify(tmp_path, arm, (0.1, 2.0), 30.0, ['--no-elastic'])['result']
    vs = result.velocity_scale
    assert result.status['friction_velocity_scale'] == 'identified'
    assert not vs.one_sided and vs.interval[0] < vs.estimate < vs.interval[1]
    assert result.params.friction_velocity_scale == pytest.approx(0.1, rel=0.1)
    assert vs.se_log < 0.05
    # the Coulomb terms, biased by the shipped 0.01 in the least squares, come out right
    np.testing.assert_allclose(result.params.coulomb_friction, arm.coulomb_friction,
                               rtol=0.03)


@pytest.mark.slow
def test_without_coulomb_friction_the_velocity_scale_is_kept_and_said_so(tmp_path):
    arm = ARM.replace(coulomb_friction=(0.0, 0.0), friction_velocity_scale=0.001)
    out = _identify(tmp_path, arm, (0.1, 2.0), 30.0, ['--no-elastic'])
    result = out['result']
    assert result.params.friction_velocity_scale == SHIPPED.friction_velocity_scale
    assert result.status['friction_velocity_scale'] == 'not identified: kept'
    assert any(w.startswith('friction_velocity_scale: kept at 0.01 rad/s')
               for w in result.warnings)
    assert 'not identified: kept [rad/s]' in out['written']['params'].read_text()


def test_fix_keeps_the_velocity_scale():
    from aitsm_control.identification.data import IdentificationInputError
    from aitsm_control.identification.fit import parse_fix

    assert parse_fix(['friction_velocity_scale,link_masses[0]']) == {
        'friction_velocity_scale', 'link_masses[0]'}
    with pytest.raises(IdentificationInputError, match='one value for the arm'):
        parse_fix(['friction_velocity_scale[0]'])
