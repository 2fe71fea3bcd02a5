"""The multi-sine excitation: limits, smooth start, band, trajectory points, the offline run."""

import math

import numpy as np
import pytest

from aitsm_control.identification.excitation import (
    ExcitationRun,
    FourierExcitation,
    design_excitation,
    trajectory_points,
)
from aitsm_control.identification.model import condition_number, regressor
from aitsm_control.plant import ArmParams
from aitsm_control.simulation.closed_loop import run_record
from aitsm_control.trials.scenarios import RunSpec
from aitsm_control.trials.trial import find_config_file, load_controller_params

START = (0.0872665, -0.0872665)


@pytest.fixture(scope='module')
def ref():
    return design_excitation(START, range_rad=np.radians([50.0, 40.0]),
                             velocity_limit=(1.5, 2.5), band_hz=(0.1, 2.0), period_s=10.0,
                             duration_s=40.0)


def test_starts_and_ends_at_rest_at_the_start_pose(ref):
    for t in (0.0, -1.0, ref.duration_s, ref.duration_s + 3.0):
        qd, dqd, ddqd = ref.sample(t)
        np.testing.assert_allclose(qd, START, atol=1e-15)
        np.testing.assert_allclose(dqd, 0.0, atol=1e-15)
        np.testing.assert_allclose(ddqd, 0.0, atol=1e-12)


def test_stays_within_position_and_velocity_limits(ref):
    t = np.arange(0.0, ref.duration_s, 1e-4)
    qd, dqd, _ = ref.sample(t)
    half = np.radians([50.0, 40.0])
    assert np.all(qd >= np.array(START) - half - 1e-12)
    assert np.all(qd <= np.array(START) + half + 1e-12)
    assert np.all(np.abs(dqd) <= np.array([1.5, 2.5]) * (1 + 1e-6))
    # and it uses them: each joint reaches its binding limit within 2 %
    binding = np.maximum(np.abs(qd - START).max(axis=0) / half, np.abs(dqd).max(axis=0) /
                         np.array([1.5, 2.5]))
    assert np.all(binding > 0.98)


def test_derivatives_are_those_of_the_position(ref):
    # Central differences of qd and dqd over the whole motion, ramps included.
    h = 1e-5
    t = np.linspace(0.0, ref.duration_s, 2001)
    q_p, dq_p, _ = ref.sample(t + h)
    q_m, dq_m, _ = ref.sample(t - h)
    _, dq, ddq = ref.sample(t)
    inner = (t > h) & (t < ref.duration_s - h)
    np.testing.assert_allclose(((q_p - q_m) / (2 * h))[inner], dq[inner], atol=1e-6)
    np.testing.assert_allclose(((dq_p - dq_m) / (2 * h))[inner], ddq[inner], atol=1e-4)


def test_acceleration_is_continuous_where_the_ramps_join(ref):
    # C2: no jump of ddqd at the ends of the ramps (the smoothstep has w'' = 0 there).
    for t in (ref.ramp_s, ref.duration_s - ref.ramp_s):
        before = ref.sample(t - 1e-7)[2]
        after = ref.sample(t + 1e-7)[2]
        np.testing.assert_allclose(before, after, atol=1e-4)


def test_the_periodic_part_lies_in_the_band(ref):
    # One period sampled at 100 Hz: its spectrum has energy only at harmonics in 0.1-2 Hz.
    t = np.arange(0.0, 10.0, 0.01)
    p = ref.periodic(t)[0]
    spectrum = np.abs(np.fft.rfft(p - p.mean(axis=0), axis=0))
    freq = np.fft.rfftfreq(t.size, 0.01)
    inside = (freq >= 0.1 - 1e-9) & (freq <= 2.0 + 1e-9)
    assert np.all(spectrum[~inside] < 1e-9 * spectrum.max())
    assert ref.band_hz == pytest.approx((0.1, 2.0))
    assert ref.frequencies_hz.size == 20


def test_the_design_is_a_pure_function_of_its_arguments_and_conditions_the_regressor():
    a = design_excitation(START, seed=4, candidates=4, duration_s=30.0)
    b = design_excitation(START, seed=4, candidates=4, duration_s=30.0)
    np.testing.assert_array_equal(a.cos_coeff, b.cos_coeff)
    t = np.arange(0.0, 10.0, 0.02)
    y = regressor(*a.periodic(t), 0.35, 9.81, 0.01)
    # well conditioned, unlike the paper's sinusoid (both joints in phase at one frequency)
    sine = RunSpec('aitsm', 'one', 20.0).reference()
    y_sine = regressor(*sine.sample(np.arange(0.0, 40.0, 0.02)), 0.35, 9.81, 0.01)
    assert condition_number(y) < 10.0 < condition_number(y_sine)


def test_round_trip_through_plain_data(ref):
    again = FourierExcitation.from_mapping(ref.to_mapping())
    t = np.linspace(0, ref.duration_s, 77)
    for a, b in zip(ref.sample(t), again.sample(t), strict=True):
        np.testing.assert_array_equal(a, b)


def _quintic(p0, v0, a0, p1, v1, a1, h, s):
    """Quintic Hermite segment (position, velocity, acceleration at both ends) at s in [0, 1]."""
    c0, c1, c2 = p0, v0 * h, 0.5 * a0 * h * h
    d = p1 - c0 - c1 - c2
    e = v1 * h - c1 - 2 * c2
    f = a1 * h * h - 2 * c2
    c3 = 10 * d - 4 * e + 0.5 * f
    c4 = -15 * d + 7 * e - f
    c5 = 6 * d - 3 * e + 0.5 * f
    return c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))


def test_trajectory_points_interpolate_to_the_reference(ref):
    pts = trajectory_points(ref, 0.01, joint_names=('joint1', 'joint2'))
    assert len(pts) == 4001 and pts.time_from_start[-1] == pytest.approx(ref.duration_s)
    np.testing.assert_allclose(pts.positions[0], START, atol=1e-15)
    sec, nanosec = pts.sec_nanosec()
    assert sec[150] == 1 and nanosec[150] == 500_000_000
    # a JointTrajectoryController interpolates points with p, v, a by quintics
    worst = 0.0
    for k in range(0, len(pts) - 1, 7):
        s = np.linspace(0.0, 1.0, 11)[:, None]
        h = pts.time_from_start[k + 1] - pts.time_from_start[k]
        interp = _quintic(pts.positions[k], pts.velocities[k], pts.accelerations[k],
                          pts.positions[k + 1], pts.velocities[k + 1], pts.accelerations[k + 1],
                          h, s)
        exact = ref.sample(pts.time_from_start[k] + s[:, 0] * h)[0]
        worst = max(worst, float(np.abs(interp - exact).max()))
    assert worst < 1e-7   # rad


@pytest.mark.parametrize('kwargs, words', [
    (dict(band_hz=(2.0, 1.0)), 'band_hz'),
    (dict(band_hz=(0.21, 0.29), period_s=10.0), 'no harmonic'),
    (dict(velocity_limit=(0.0, 1.0)), 'velocity_limit'),
    (dict(lower=(-1.0, -1.0), upper=(0.0, 1.0)), 'outside the position limits'),
    (dict(duration_s=math.nan), 'duration_s'),
    (dict(candidates=0), 'candidates'),
    (dict(ramp_s=0.01), 'too short'),
])
def test_bad_designs_are_refused_naming_the_argument(kwargs, words):
    with pytest.raises(ValueError, match=words):
        design_excitation(START, **kwargs)


def test_an_offline_closed_loop_runs_it_as_a_reference():
    # The ExcitationRun has RunSpec's interface: the compiled offline loop tracks it.
    arm = ArmParams()
    law = load_controller_params(find_config_file('aitsm.yaml'), 'aitsm')
    spec = ExcitationRun('aitsm', arm.initial_positions, duration_s=12.0, period_s=5.0,
                         band_hz=(0.2, 1.0))
    record = run_record(spec, law, arm)
    s = record.series
    assert s['q'].shape == (12000, 2) and record.meta['scenario'] == 'excitation'
    np.testing.assert_allclose(s['qd'], spec.reference().sample(s['t'])[0])
    error = np.degrees(s['qd'] - s['q'])
    # tracked: the error is a small part of the motion (the shipped gains are the paper's,
    # for slow sinusoids, and lag a fast multi-sine by a few degrees)
    motion = np.degrees(np.std(s['qd'], axis=0))
    assert np.all(np.sqrt(np.mean(error ** 2, axis=0)) < 0.25 * motion)
    assert np.ptp(np.degrees(s['q']), axis=0).min() > 20.0   # and it moved both joints
    assert record.meta['excitation']['kind'] == 'fourier_excitation'


def test_the_points_file_runs_through_goto_and_the_controllers_trajectory_rules(ref, tmp_path):
    # goto --file reads it, the controller's own validation takes it, and the trajectory it
    # follows (quintic between points, from the start pose at rest) is the multi-sine.
    from aitsm_control.control.trajectory import validate_trajectory
    from aitsm_control.nodes.goto import load_points_file

    path = trajectory_points(ref, 0.01, joint_names=('joint1', 'joint2')).write_points_file(
        tmp_path / 'excitation_points.yaml')
    loaded = load_points_file(path)
    assert loaded['joint_names'] == ['joint1', 'joint2'] and loaded['time_from_start'][0] > 0
    trajectory = validate_trajectory(('joint1', 'joint2'), loaded['joint_names'],
                                     loaded['time_from_start'], loaded['positions'],
                                     loaded['velocities'], loaded['accelerations'],
                                     velocity_limit=(1.5, 2.5))
    active = trajectory.activate(0, 0, np.array(START))
    t = np.linspace(0.0, ref.duration_s, 3001)
    followed = np.array([active.sample(int(round(x * 1e9)))[0] for x in t])
    np.testing.assert_allclose(followed, ref.sample(t)[0], atol=1e-7)
