"""The compiled closed loop against ``run_offline``: same series, same metrics (rtol 1e-9)."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aitsm_control.core import load_params_file, trial_metrics
from aitsm_control.plant import load_simulator_params
from aitsm_control.simulation import DIVERGENCE_BOUND_RAD, closed_loop, run_metrics, run_record
from aitsm_control.trials.offline import run_offline
from aitsm_control.trials.report import summarize_run
from aitsm_control.trials.scenarios import PAPER_MATRIX, RunSpec

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

RTOL = 1e-9

# A short run: 10 deg, T = 2 s, two periods; the metric window is the second period.
SHORT = {'period_s': 2.0, 'amplitude_deg': (10.0, 10.0), 'n_periods': 2}

FILTERS_OFF = {'velocity_cutoff_hz': 0.0, 'acceleration_cutoff_hz': 0.0}

SERIES = ('t', 'q', 'q_true', 'qd', 'tau', 'effort', 'theta', 'k_hat', 'rho3_hat', 's')

# run_metrics key -> summarize_run key, per joint.
SUMMARY_KEYS = {
    'rmse_deg': 'rmse_deg', 'maxe_deg': 'maxe_deg', 'rmse_true_deg': 'rmse_true_deg',
    'maxe_true_deg': 'maxe_true_deg', 'chattering': 'chattering', 'effort_rms': 'effort_rms',
    'saturated_fraction': 'saturation_fraction', 'theta_peak': 'theta_peak',
    'theta_final': 'theta_final', 'k_hat_peak': 'k_hat_peak', 'k_hat_final': 'k_hat_final',
    'rho3_hat_peak': 'rho3_hat_peak', 'rho3_hat_final': 'rho3_hat_final',
}


def _params(kind, **overrides):
    params = load_params_file(CONFIG / f'{kind}.yaml')
    params.update(overrides)
    return params


@pytest.fixture(scope='module')
def shipped_arm():
    return load_simulator_params(CONFIG / 'simulator.yaml')


def _noisy_arm(arm):
    # Every practical effect of the plant at once: noise (seeded), a one-tick actuation
    # delay, a constant and a sinusoidal disturbance torque.
    return arm.replace(position_noise_std=2e-4, seed=7, actuation_delay_ticks=1,
                       disturbance_torque=(0.3, -0.2), disturbance_amplitude=(0.5, 0.25),
                       disturbance_frequency_hz=(0.7, 1.3))


def _assert_same_record(fused, offline):
    for key in SERIES:
        np.testing.assert_allclose(fused.series[key], offline.series[key], rtol=RTOL, atol=0,
                                   err_msg=key)
    assert set(fused.series) == set(offline.series)
    ignored = {'source', 'wall_time_s', 'diverged_at_s'}
    assert {k: v for k, v in fused.meta.items() if k not in ignored} == \
        {k: v for k, v in offline.meta.items() if k not in ignored}
    assert fused.meta['source'] == 'offline_compiled'


def _assert_same_metrics(metrics, offline):
    summary = summarize_run(offline)
    for key, summary_key in SUMMARY_KEYS.items():
        assert metrics[key].shape == (2,), key
        np.testing.assert_allclose(metrics[key], summary[summary_key], rtol=RTOL, atol=0,
                                   err_msg=key)
    # And straight from trial_metrics on the offline record.
    start, stop = offline.meta['window_s']
    s = offline.series
    reference = trial_metrics(s['t'], s['q'], s['qd'], s['tau'], start, stop)
    for key, value in reference.items():
        np.testing.assert_allclose(metrics[key], value, rtol=RTOL, atol=0, err_msg=key)


CASES = {
    'shipped': (SHORT, {}, lambda arm: arm),
    'filters_off': (SHORT, FILTERS_OFF, lambda arm: arm),
    'velocity_filter_only': (SHORT, {'acceleration_cutoff_hz': 0.0}, lambda arm: arm),
    'payload': (dict(SHORT, payload_kg=0.5), {}, lambda arm: arm),
    'noise_delay_disturbance': (SHORT, {}, _noisy_arm),
    'noise_delay_filters_off': (SHORT, FILTERS_OFF, _noisy_arm),
    'two_tick_delay': (SHORT, {}, lambda arm: arm.replace(actuation_delay_ticks=2)),
    # A 10 N m clip: joint 1 needs up to 10.2 N m against gravity, so the clip is active.
    'saturating': (SHORT, {'effort_limit': [10.0, 10.0]}, lambda arm: arm),
    'whole_run_window': ({'period_s': 1.5, 'n_periods': 1}, {}, lambda arm: arm),
}


@pytest.mark.parametrize('case', list(CASES))
@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_fused_loop_agrees_with_run_offline(shipped_arm, kind, case):
    spec_fields, overrides, make_arm = CASES[case]
    spec = RunSpec(kind, 'custom', **spec_fields)
    params = _params(kind, **overrides)
    arm = make_arm(shipped_arm)
    offline = run_offline(spec, params, arm)
    fused = run_record(spec, params, arm)
    _assert_same_record(fused, offline)
    metrics = run_metrics(spec, params, arm)
    _assert_same_metrics(metrics, offline)
    n_ticks = offline.series['t'].shape[0]
    assert metrics['ticks'] == n_ticks
    start, stop = spec.window_s
    t = offline.series['t']
    assert metrics['scored_ticks'] == np.count_nonzero((t >= start) & (t < stop))
    assert metrics['finite'] and not metrics['diverged']
    assert metrics['diverged_at_s'] is None and fused.meta['diverged_at_s'] is None
    assert metrics['nonfinite_ticks'] == offline.meta['nonfinite_ticks'] == 0
    assert metrics['duration_s'] == pytest.approx(spec.duration_s, rel=1e-12)
    if case == 'saturating':
        assert 0.0 < metrics['saturated_fraction'][0] < 1.0
    if 'noise' in case:  # the noise is there: q is off by more than the quantization
        assert np.max(np.abs(offline.series['q'] - offline.series['q_true'])) > \
            0.5 * math.radians(arm.encoder_resolution_deg)


def test_repeated_runs_are_identical(shipped_arm):
    # Nothing of a run leaks into the next (law arrays, delay line, noise stream).
    spec = RunSpec('aitsm', 'custom', **SHORT)
    arm = _noisy_arm(shipped_arm)
    first = run_metrics(spec, _params('aitsm'), arm)
    second = run_metrics(spec, _params('aitsm'), arm)
    for key in SUMMARY_KEYS:
        np.testing.assert_array_equal(first[key], second[key])


@pytest.mark.slow
@pytest.mark.parametrize('name', ['one_aitsm_T40', 'two_itsm_T40'])
def test_paper_matrix_run_agrees_with_run_offline(shipped_arm, name):
    (spec,) = [s for s in PAPER_MATRIX if s.name == name]
    params = _params(spec.controller)
    offline = run_offline(spec, params, shipped_arm)
    _assert_same_record(run_record(spec, params, shipped_arm), offline)
    _assert_same_metrics(run_metrics(spec, params, shipped_arm), offline)


# ----------------------------------------------------------------------------- divergence


def _diverging(kind, shipped_arm):
    # Both filters off makes joint 2's TDE loop unstable (README "Filters"); with the clip
    # of law and drive raised to 1e4 N m (effort_limit's upper bound) nothing bounds its
    # growth.
    arm = shipped_arm.replace(effort_limit=(1e4, 1e4))
    return arm, _params(kind, effort_limit=[1e4, 1e4], **FILTERS_OFF)


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_diverging_run_stops_with_finite_metrics(shipped_arm, kind):
    spec = RunSpec(kind, 'custom', **SHORT)
    arm, params = _diverging(kind, shipped_arm)
    offline = run_offline(spec, params, arm)
    q_true = offline.series['q_true']
    # The first tick after which a true angle is beyond the bound.
    beyond = np.flatnonzero(np.any(np.abs(q_true) > DIVERGENCE_BOUND_RAD, axis=1))
    assert beyond.size, 'the configuration was meant to diverge'
    ticks = int(beyond[0])  # q_true[k] is the state after tick k - 1

    metrics = run_metrics(spec, params, arm)
    assert metrics['diverged'] and metrics['finite']
    assert metrics['ticks'] == ticks
    assert metrics['diverged_at_s'] == pytest.approx(ticks * arm.control_dt, rel=1e-12)
    for key in SUMMARY_KEYS:
        assert np.all(np.isfinite(metrics[key])), key
    # Stopped before the window (which starts at 2 s): the metrics cover the ticks run.
    assert ticks < spec.window_s[0] / arm.control_dt
    assert metrics['scored_ticks'] == ticks
    s = offline.series
    dt = arm.control_dt
    reference = trial_metrics(s['t'], s['q'], s['qd'], s['tau'], -dt / 2, (ticks - 0.5) * dt)
    for key, value in reference.items():
        np.testing.assert_allclose(metrics[key], value, rtol=RTOL, atol=0, err_msg=key)
    np.testing.assert_allclose(metrics['theta_peak'], np.max(s['theta'][:ticks], axis=0),
                               rtol=RTOL, atol=0)
    np.testing.assert_allclose(metrics['theta_final'], s['theta'][ticks - 1], rtol=RTOL,
                               atol=0)

    # run_record goes on to the end like run_offline and says when it left the bound.
    fused = run_record(spec, params, arm)
    _assert_same_record(fused, offline)
    assert fused.meta['diverged_at_s'] == pytest.approx(ticks * dt, rel=1e-12)


def test_diverging_run_in_the_window_scores_the_window_part(shipped_arm):
    # A looser bound lets the same run go on into the window: the metrics then cover the
    # window's ticks that ran, not the ticks before it.
    spec = RunSpec('aitsm', 'custom', period_s=0.3, amplitude_deg=(10.0, 10.0), n_periods=2)
    arm, params = _diverging('aitsm', shipped_arm)
    offline = run_offline(spec, params, arm)
    bound = 50.0
    beyond = np.flatnonzero(np.any(np.abs(offline.series['q_true']) > bound, axis=1))
    ticks = int(beyond[0])
    dt = arm.control_dt
    start = spec.window_s[0]
    assert start / dt < ticks < offline.series['t'].shape[0]
    metrics = run_metrics(spec, params, arm, divergence_bound_rad=bound)
    assert metrics['diverged'] and metrics['ticks'] == ticks
    assert metrics['scored_ticks'] == ticks - round(start / dt)
    s = offline.series
    reference = trial_metrics(s['t'], s['q'], s['qd'], s['tau'], start, (ticks - 0.5) * dt)
    for key, value in reference.items():
        np.testing.assert_allclose(metrics[key], value, rtol=RTOL, atol=0, err_msg=key)


def test_numerically_unstable_plant_is_not_finite(shipped_arm):
    # A 1e7 N m/rad cable is far too stiff for RK4 at 0.1 ms: the state overflows within a
    # few ticks. The loop stops there and the metrics of the ticks before stay finite.
    arm = shipped_arm.replace(cable_stiffness=(1e7, 1e7))
    spec = RunSpec('itsm', 'custom', **SHORT)
    params = _params('itsm')
    metrics = run_metrics(spec, params, arm)
    assert metrics['diverged'] and not metrics['finite']
    assert 1 <= metrics['ticks'] < 10
    for key in SUMMARY_KEYS:
        assert np.all(np.isfinite(metrics[key])), key
    offline = run_offline(spec, params, arm)
    assert not np.all(np.isfinite(offline.series['q_true']))
    _assert_same_record(run_record(spec, params, arm), offline)


# ----------------------------------------------------------------------------- errors


@pytest.mark.parametrize('kind, overrides', [
    ('aitsm', {'gamma1': 1.2}),
    ('aitsm', {'mu1': [9.0, 12.0], 'mu2': [4.5, 9.0]}),
    ('itsm', {'controller_type': 'aitsm'}),
    ('aitsm', {'rate_hz': 500.0}),
    ('aitsm', {'beta': [1.0, 2.0, 3.0]}),
    ('itsm', {'velocity_cutoff_hz': 600.0}),
])
def test_invalid_params_raise_the_offline_error(shipped_arm, kind, overrides):
    spec = RunSpec(kind, 'custom', **SHORT)
    params = _params(kind, **overrides)
    arm = shipped_arm
    with pytest.raises(ValueError) as offline_error:
        run_offline(spec, params, arm)
    for run in (run_metrics, run_record):
        with pytest.raises(ValueError) as fused_error:
            run(spec, params, arm)
        assert str(fused_error.value) == str(offline_error.value)


@pytest.mark.parametrize('bound', [0.0, -1.0, math.inf, math.nan, '10', True])
def test_bad_divergence_bound_is_refused(shipped_arm, bound):
    spec = RunSpec('aitsm', 'custom', period_s=0.1, n_periods=1)
    with pytest.raises(ValueError, match='divergence_bound_rad'):
        run_metrics(spec, _params('aitsm'), shipped_arm, divergence_bound_rad=bound)


# ----------------------------------------------------------------------------- packaging


def test_source_stamp_follows_the_kernel_sources(tmp_path):
    sources = [str(p) for p in closed_loop._kernel_sources(closed_loop._aitsm_tick,
                                                           closed_loop.tick_batch)]
    assert str(REPO / 'aitsm_control' / 'core' / 'laws.py') in sources
    assert str(REPO / 'aitsm_control' / 'plant' / 'dynamics.py') in sources
    assert closed_loop.KERNEL_SOURCE_STAMP == closed_loop._source_stamp(sources)
    a, b = tmp_path / 'a.py', tmp_path / 'b.py'
    a.write_text('x = 1\n')
    b.write_text('y = 2\n')
    before = closed_loop._source_stamp([a, b])
    assert closed_loop._source_stamp([b, a]) == before  # order does not matter
    assert 0 <= before < 2 ** 62
    a.write_text('x = 2\n')
    assert closed_loop._source_stamp([a, b]) != before


def test_import_does_not_load_rclpy():
    code = ('import sys, aitsm_control.simulation; '
            "print('rclpy' in sys.modules, any(m.startswith('aitsm_control.nodes') "
            'for m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                         text=True, check=True, timeout=120)
    assert out.stdout.split() == ['False', 'False']


_CHANGE_PROBE = """
import sys
import numpy as np
from aitsm_control.core import load_params_file
from aitsm_control.plant import load_simulator_params
from aitsm_control.simulation import run_record
from aitsm_control.trials.offline import run_offline
from aitsm_control.trials.scenarios import RunSpec
config = sys.argv[1]
spec = RunSpec('aitsm', 'custom', period_s=0.5, n_periods=1)
params = load_params_file(config + '/aitsm.yaml')
arm = load_simulator_params(config + '/simulator.yaml')
offline = run_offline(spec, params, arm).series['tau']
fused = run_record(spec, params, arm).series['tau']
print(float(np.max(np.abs(fused - offline))), float(np.sum(np.abs(offline))))
"""


@pytest.mark.slow
def test_a_change_to_the_law_kernel_reaches_the_cached_loop(tmp_path):
    # numba's cache of the loop embeds the law kernel it was compiled with; the fingerprint
    # of the kernels' sources in its key must make a changed law compile anew. In a copy
    # of the package (its own numba cache), run, change the law's sat(), run again.
    import shutil

    shutil.copytree(REPO / 'aitsm_control', tmp_path / 'aitsm_control',
                    ignore=shutil.ignore_patterns('__pycache__'))
    probe = tmp_path / 'probe.py'
    probe.write_text(_CHANGE_PROBE)

    def run():
        out = subprocess.run([sys.executable, str(probe), str(CONFIG)], cwd=tmp_path,
                             capture_output=True, text=True, timeout=600,
                             env={**os.environ, 'PYTHONPATH': str(tmp_path)})
        assert out.returncode == 0, out.stderr
        difference, total = (float(x) for x in out.stdout.split())
        return difference, total

    first_difference, first_total = run()
    assert first_difference == 0.0
    laws = tmp_path / 'aitsm_control' / 'core' / 'laws.py'
    text = laws.read_text()
    clip = 'return min(max(x, -1.0), 1.0)'
    assert clip in text, "sat() of core/laws.py changed: update this test's edit"
    laws.write_text(text.replace(clip, 'return min(max(x, -0.25), 0.25)'))
    second_difference, second_total = run()
    assert second_total != first_total  # the law did change
    assert second_difference == 0.0  # and the compiled loop runs the changed law
