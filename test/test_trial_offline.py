"""Offline trials: the run matrix, the simulated closed loop and the ``trial`` CLI."""

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aitsm_control.core import load_params_file, make_controller
from aitsm_control.plant import FlexibleJointArm, load_simulator_params
from aitsm_control.trials.offline import run_matrix, run_offline
from aitsm_control.trials.report import summarize_run
from aitsm_control.trials.scenarios import PAPER_MATRIX, RunSpec, select_runs
from aitsm_control.trials.trial import find_config_file, load_controller_params, main

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

# Both low-pass filters at 10 Hz: with them off the shipped gains do not hold joint 2 of the
# simulated arm (see test_shipped_config_short_run_tracks).
FILTERS_10_HZ = {'velocity_cutoff_hz': 10.0, 'acceleration_cutoff_hz': 10.0}

# A short run: 10 deg amplitude, T = 4 s, three periods (the start-up sag of joint 1 takes
# some 8 s to recover, so the metric window is the third period).
SHORT = {'period_s': 4.0, 'amplitude_deg': (10.0, 10.0), 'n_periods': 3}


def _params(kind, **overrides):
    params = load_params_file(CONFIG / f'{kind}.yaml')
    params.update(overrides)
    return params


@pytest.fixture(scope='module')
def arm_params():
    return load_simulator_params(CONFIG / 'simulator.yaml')


@pytest.fixture(scope='module')
def short_records(arm_params):
    return {kind: run_offline(RunSpec(kind, 'custom', **SHORT), _params(kind, **FILTERS_10_HZ),
                              arm_params)
            for kind in ('aitsm', 'itsm')}


# ----------------------------------------------------------------------------- matrix


def test_paper_matrix_is_the_papers_eight_runs():
    got = [(r.controller, r.scenario, r.period_s, r.payload_kg) for r in PAPER_MATRIX]
    expected = [(k, 'one', t, 0.0) for t in (40.0, 30.0, 20.0) for k in ('aitsm', 'itsm')]
    expected += [(k, 'two', 40.0, 0.5) for k in ('aitsm', 'itsm')]
    assert got == expected
    for run in PAPER_MATRIX:
        assert run.amplitude_deg == (30.0, 30.0)
        assert run.offset_deg == (0.0, 0.0)
        assert run.duration_s == 2 * run.period_s
        assert run.window_s == (run.period_s, 2 * run.period_s)


def test_select_runs_filters_and_refuses_empty_or_unknown():
    assert [r.name for r in select_runs(['aitsm'], [20])] == ['one_aitsm_T20']
    assert len(select_runs(scenarios=['two'])) == 2
    assert len(select_runs(periods=[40.0])) == 4
    with pytest.raises(ValueError, match='no run of the matrix matches'):
        select_runs(periods=[20], scenarios=['two'])
    # A period outside the matrix: scenario one at it (scenario two only when named).
    assert [(r.name, r.payload_kg) for r in select_runs(periods=[25, 40], controllers=['itsm'])] \
        == [('one_itsm_T40', 0.0), ('two_itsm_T40', 0.5), ('one_itsm_T25', 0.0)]
    assert [(r.name, r.payload_kg) for r in select_runs(periods=[2.5], scenarios=['two'])] \
        == [('two_aitsm_T2.5', 0.5), ('two_itsm_T2.5', 0.5)]
    with pytest.raises(ValueError, match=r'period\(s\) -1, 0: must be finite numbers > 0'):
        select_runs(periods=[-1, 0])
    with pytest.raises(ValueError, match='unknown controller'):
        select_runs(controllers=['lqr'])
    with pytest.raises(ValueError, match='unknown scenario'):
        select_runs(scenarios=['three'])


@pytest.mark.parametrize('field, value, message', [
    ('controller', 'lqr', 'controller'), ('period_s', 0.0, 'period_s'),
    ('payload_kg', -1.0, 'payload_kg'), ('n_periods', 0, 'n_periods'),
    ('amplitude_deg', (math.nan, 1.0), 'amplitude_deg'),
])
def test_run_spec_refuses_bad_fields(field, value, message):
    fields = {'controller': 'aitsm', 'scenario': 'custom', 'period_s': 2.0}
    fields[field] = value
    with pytest.raises(ValueError, match=message):
        RunSpec(**fields)


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_short_run_tracks_with_filters(short_records, kind):
    record = short_records[kind]
    summary = summarize_run(record)
    # Bounds with margin: the runs give RMSE 0.14-0.48 deg and MAXE 0.26-0.78 deg.
    assert max(summary['rmse_deg']) < 0.6
    assert max(summary['maxe_deg']) < 1.5
    tau = record.series['tau']
    assert np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= np.asarray(record.meta['effort_limit']))
    assert summary['saturation_fraction'] == [0.0, 0.0]
    assert record.meta['nonfinite_ticks'] == 0


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_shipped_config_short_run_tracks(arm_params, kind):
    record = run_offline(RunSpec(kind, 'custom', **SHORT), _params(kind), arm_params)
    summary = summarize_run(record)
    assert max(summary['maxe_deg']) < 1.5


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_filters_off_joint_2_is_unstable(arm_params, kind):
    # Why the shipped configs turn the filters on (README "Filters"): with both off, the
    # TDE loop of joint 2 is unstable on the default arm (its 49 Hz cable mode with
    # cable_stiffness 800, cable_damping 0.4, m_bar 0.012 and eta 2 ms). If this starts
    # failing, the plant or the law changed and the README's explanation is stale.
    params = _params(kind)
    params['velocity_cutoff_hz'] = params['acceleration_cutoff_hz'] = 0.0
    summary = summarize_run(run_offline(RunSpec(kind, 'custom', **SHORT), params, arm_params))
    assert summary['maxe_deg'][1] > 10.0


def test_record_layout(short_records, arm_params):
    record = short_records['aitsm']
    n_ticks = int(round(SHORT['n_periods'] * SHORT['period_s'] / 0.001))
    series = record.series
    np.testing.assert_allclose(series['t'], np.arange(n_ticks) * 0.001, rtol=0, atol=1e-12)
    for key in ('q', 'q_true', 'qd', 'tau', 'effort', 'theta', 'k_hat', 'rho3_hat', 's'):
        assert series[key].shape == (n_ticks, 2), key
    # The run starts at the simulator's initial positions (5 deg, -5 deg).
    np.testing.assert_allclose(series['q_true'][0], arm_params.initial_positions, atol=1e-12)
    # The law sees the quantized encoder reading: whole counts, within half a count of q.
    counts = series['q'] / math.radians(arm_params.encoder_resolution_deg)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    half_count = 0.5 * math.radians(arm_params.encoder_resolution_deg)
    assert np.max(np.abs(series['q'][1:] - series['q_true'][1:])) <= half_count + 1e-12
    assert np.any(series['q'] != series['q_true'])
    # Reference: 10 deg sinusoid of period 4 s.
    np.testing.assert_allclose(series['qd'][:, 0],
                               math.radians(10.0) * np.sin(2 * np.pi * series['t'] / 4.0),
                               atol=1e-12)
    # Zero actuation delay: the applied effort is the command.
    np.testing.assert_allclose(series['effort'], series['tau'], atol=1e-12)
    assert record.meta['window_s'] == [8.0, 12.0]
    assert record.meta['controller'] == 'aitsm'


def test_recorded_commands_replay_from_recorded_measurements(short_records, arm_params):
    """The loop feeds the law the measured q and the reference of the same tick."""
    record = short_records['itsm']
    controller = make_controller('itsm', _params('itsm', **FILTERS_10_HZ), 0.001)
    series = record.series
    # The law takes over the drive's holding torque at the start (bumpless).
    arm = FlexibleJointArm(arm_params)
    arm.reset()
    holding = arm.measure()[2]
    np.testing.assert_allclose(holding, arm.gravity_torque(), rtol=1e-12)
    controller.reset(series['q'][0], tau0=holding)
    spec = RunSpec('itsm', 'custom', **SHORT)
    qd, dqd, ddqd = spec.reference().sample(series['t'])
    replay = np.array([controller.step(series['q'][k], qd[k], dqd[k], ddqd[k])
                       for k in range(series['t'].size)])
    np.testing.assert_array_equal(replay, series['tau'])


def test_itsm_gains_as_recorded(short_records):
    series = short_records['itsm'].series
    params = _params('itsm')
    # Controller 2: k_hat is the constant k1, A_hat = k3 (1 + k4 theta), theta never drops.
    np.testing.assert_allclose(series['k_hat'], np.broadcast_to(params['k1'], (1, 2))
                               .repeat(series['t'].size, axis=0), atol=0)
    np.testing.assert_allclose(series['rho3_hat'],
                               np.asarray(params['k3']) * (1 + np.asarray(params['k4'])
                                                           * series['theta']), rtol=1e-12)
    assert np.all(np.diff(series['theta'], axis=0) >= 0.0)


def test_same_run_twice_gives_identical_metrics(arm_params):
    spec = RunSpec('aitsm', 'custom', 1.0, n_periods=2)
    params = _params('aitsm', **FILTERS_10_HZ)
    first = summarize_run(run_offline(spec, params, arm_params))
    second = summarize_run(run_offline(spec, params, arm_params))
    first.pop('wall_time_s')
    second.pop('wall_time_s')
    assert first == second


def test_parallel_matrix_equals_serial(arm_params):
    specs = [RunSpec('aitsm', 'custom', 1.0), RunSpec('itsm', 'custom', 0.5, payload_kg=0.5)]
    params = {kind: _params(kind) for kind in ('aitsm', 'itsm')}
    done = []
    serial = run_matrix(specs, params, arm_params, jobs=1, on_done=done.append)
    parallel = run_matrix(specs, params, arm_params, jobs=2)
    assert [r.meta['name'] for r in parallel] == [s.name for s in specs]
    assert len(done) == 2
    for a, b in zip(serial, parallel, strict=True):
        for key in a.series:
            np.testing.assert_array_equal(a.series[key], b.series[key])
    assert parallel[1].meta['payload_kg'] == 0.5


def test_run_offline_refuses_inconsistent_params(arm_params):
    spec = RunSpec('aitsm', 'custom', 1.0)
    with pytest.raises(ValueError, match="controller_type 'itsm'"):
        run_offline(spec, _params('itsm'), arm_params)
    with pytest.raises(ValueError, match='rate_hz'):
        run_offline(spec, _params('aitsm', rate_hz=500.0), arm_params)
    with pytest.raises(ValueError, match='jobs'):
        run_matrix([spec], {'aitsm': _params('aitsm')}, arm_params, jobs=0)
    with pytest.raises(ValueError, match='no controller parameters given for itsm'):
        run_matrix([RunSpec('itsm', 'custom', 1.0)], {}, arm_params)


# ----------------------------------------------------------------------------- config files


def test_find_config_file_uses_the_source_tree():
    for name in ('aitsm.yaml', 'itsm.yaml', 'simulator.yaml'):
        assert find_config_file(name) == CONFIG / name
    with pytest.raises(FileNotFoundError, match='looked at: .*config/nope.yaml'):
        find_config_file('nope.yaml')


def test_load_controller_params_checks_the_kind(tmp_path):
    assert load_controller_params(CONFIG / 'aitsm.yaml', 'aitsm')['controller_type'] == 'aitsm'
    with pytest.raises(ValueError, match="controller_type is 'itsm'"):
        load_controller_params(CONFIG / 'itsm.yaml', 'aitsm')
    both = tmp_path / 'both.yaml'
    both.write_text((CONFIG / 'aitsm.yaml').read_text()
                    + '\nsimulator:\n  ros__parameters:\n    payload_kg: 0.0\n')
    assert load_controller_params(both, 'aitsm')['k1'] == [0.2, 0.4]


# ----------------------------------------------------------------------------- CLI


@pytest.mark.parametrize('argv, message', [
    (['--period', '0'], 'period(s) 0: must be finite numbers > 0'),
    (['--period', 'abc'], "--period: not a number: 'abc'"),
    (['--controller', 'lqr'], 'unknown controller(s) lqr'),
    (['--scenario', 'two', '--period', '20'], 'no run of the matrix matches'),
    (['--jobs', '0'], '--jobs 0: must be >= 1'),
    (['--aitsm-params', '/nonexistent/a.yaml'], 'params file not found: /nonexistent/a.yaml'),
    (['--aitsm-params', str(CONFIG / 'itsm.yaml')], "controller_type is 'itsm'"),
    (['--sim-params', str(CONFIG / 'aitsm.yaml')], "no entry for node 'simulator'"),
    (['--mode', 'bogus'], "invalid choice: 'bogus'"),
])
def test_bad_flags_exit_2_with_a_clear_message(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(['--out', str(tmp_path / 'out')] + argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_ros_modes_check_their_arguments_before_starting_anything(tmp_path, capsys, mode):
    # The node modes run (test/test_lockstep.py); bad arguments stop them before any process.
    with pytest.raises(SystemExit) as exc:
        main(['--mode', mode, '--out', str(tmp_path), '--period', '-25'])
    assert exc.value.code == 2
    assert 'must be finite numbers > 0' in capsys.readouterr().err
    assert not (tmp_path / 'bags').exists()


def test_out_must_be_given(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    assert '--out' in capsys.readouterr().err


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', *args], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=600)


def _table_rows(text, heading):
    """Rows of the first markdown table after a heading, as {first cell: [cells]}."""
    section = text.split(heading, 1)[1]
    rows = {}
    for line in section.splitlines():
        if line.startswith('| ---'):
            continue
        if line.startswith('|'):
            cells = [c.strip() for c in line.strip('|').split('|')]
            rows[cells[0]] = cells[1:]
        elif rows:
            break
    return rows


def _number(cell):
    return float(re.match(r'-?\d+\.\d+', cell).group())


RUN_KEYS = {'controller', 'scenario', 'period_s', 'payload_kg', 'rmse_deg', 'maxe_deg',
            'effort_rms', 'chattering', 'theta_peak', 'theta_final', 'k_hat_peak',
            'k_hat_final', 'rho3_hat_peak', 'rho3_hat_final', 'duration_s', 'wall_time_s'}


@pytest.mark.slow
def test_cli_offline_single_run_writes_consistent_outputs(tmp_path):
    out = tmp_path / 'trial'
    out.mkdir()
    (out / 'results.json').write_text('stale')  # an existing directory is fine: overwritten
    proc = _cli('--mode', 'offline', '--out', str(out), '--period', '20', '--controller',
                'aitsm', '--jobs', '1')
    assert proc.returncode == 0, proc.stderr
    assert 'one_aitsm_T20' in proc.stdout
    assert re.search(r'matrix: 1 run\(s\), 40 s simulated in [\d.]+ s wall '
                     r'\([\d.]+x real time', proc.stdout)

    results = json.loads((out / 'results.json').read_text())
    assert results['mode'] == 'offline'
    assert set(results['config']) >= {'aitsm', 'simulator'}
    assert results['config']['aitsm']['k1'] == [0.2, 0.4]
    (run,) = results['runs']
    assert RUN_KEYS <= set(run)
    assert (run['controller'], run['scenario'], run['period_s'], run['payload_kg']) == \
        ('aitsm', 'one', 20.0, 0.0)
    assert run['duration_s'] == pytest.approx(40.0)
    for key in RUN_KEYS - {'controller', 'scenario', 'period_s', 'payload_kg', 'duration_s',
                           'wall_time_s'}:
        assert len(run[key]) == 2 and all(math.isfinite(v) for v in run[key]), key

    report = (out / 'report.md').read_text(encoding='utf-8')
    table1 = _table_rows(report, 'Table 1.')
    table2 = _table_rows(report, 'Table 2.')
    assert table1['(deg / period)'] == ['T = 40 s', 'T = 30 s', 'T = 20 s']
    for joint in (0, 1):
        row = f'Proposed joint {joint + 1}'
        assert _number(table1[row][2]) == pytest.approx(run['rmse_deg'][joint], abs=5e-4)
        assert _number(table2[row][2]) == pytest.approx(run['maxe_deg'][joint], abs=5e-4)
        assert table1[row][0] == '— (paper {})'.format(('0.26', '0.22')[joint])
        assert table1[f'Controller 2 joint {joint + 1}'][2].startswith('—')
        assert table1[f'Proposed / Controller 2 joint {joint + 1}'][2].startswith('—')
    extra = _table_rows(report, 'Extra metrics per run')
    cells = dict(zip(extra['run'], extra['one_aitsm_T20'], strict=True))
    for column, key in (('effort RMS (N·m)', 'effort_rms'), ('chattering (N·m)', 'chattering'),
                        ('theta peak', 'theta_peak'), ('k_hat final (1/s)', 'k_hat_final')):
        values = [float(v) for v in cells[column].split(' / ')]
        np.testing.assert_allclose(values, run[key], atol=5e-4, err_msg=column)

    for kind in ('tracking', 'errors', 'efforts', 'gains'):
        png = out / f'one_T20_{kind}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', png
        assert f'({png.name})' in report


# ----------------------------------------------------------------------------- --out


@pytest.fixture
def tmpfs(tmp_path):
    """Mount a tmpfs with the given options (root only); unmounted after the test."""
    mounted = []

    def mount(options):
        point = tmp_path / f'fs{len(mounted)}'
        point.mkdir()
        if os.geteuid() != 0 or subprocess.run(
                ['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(point)],
                capture_output=True).returncode != 0:
            pytest.skip('needs root to mount a tmpfs')
        mounted.append(point)
        return point

    yield mount
    for point in mounted:
        subprocess.run(['umount', str(point)], check=False)


def _bad_out(out, capsys, *extra):
    with pytest.raises(SystemExit) as exc:
        main(['--out', str(out), '--period', '20', '--controller', 'aitsm', '--no-plots',
              *extra])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert 'run(s)' not in captured.out   # stopped before the first run
    return captured.err


def test_out_under_a_file_exits_2_before_any_run(tmp_path, capsys):
    (tmp_path / 'f').write_text('x')
    err = _bad_out(tmp_path / 'f' / 'out', capsys)
    assert f'--out {tmp_path}/f/out: cannot write there: Not a directory' in err
    assert 'exists and is not a directory' in _bad_out(tmp_path / 'f', capsys)


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='/proc is Linux')
def test_out_in_proc_exits_2(capsys):
    assert '--out /proc/x: cannot write there' in _bad_out(Path('/proc/x'), capsys)


def test_read_only_out_exits_2(tmp_path, tmpfs, capsys):
    if os.geteuid() == 0:
        out = tmpfs('ro,size=1m')
    else:
        out = tmp_path / 'ro'
        out.mkdir(mode=0o500)
    assert f'--out {out}: cannot write there:' in _bad_out(out, capsys)


def test_full_disk_out_exits_2(tmpfs, capsys):
    out = tmpfs('size=64k')
    err = _bad_out(out / 'trial', capsys)
    assert f'--out {out}/trial: 0.1 MiB free, the outputs need about 16 MiB' in err
    # The node modes also need room for their bags: 1.5 MiB per simulated second (40 s)
    # with joint_states and joint_commands (the default), 1 MiB without.
    err = _bad_out(out / 'trial', capsys, '--mode', 'lockstep')
    assert 'the outputs need about 76 MiB' in err
    err = _bad_out(out / 'trial', capsys, '--mode', 'lockstep', '--record', 'state')
    assert 'the outputs need about 56 MiB' in err


@pytest.mark.slow
def test_cli_offline_runs_every_law_of_the_registry(tmp_path):
    # trial --controller aitsm,itsm,pid,tdc: one run each, in the report's tables.
    out = tmp_path / 'four'
    proc = _cli('--mode', 'offline', '--out', str(out), '--period', '20', '--scenario', 'one',
                '--controller', 'aitsm,itsm,pid,tdc', '--no-plots')
    assert proc.returncode == 0, proc.stderr
    results = json.loads((out / 'results.json').read_text())
    assert [r['controller'] for r in results['runs']] == ['aitsm', 'itsm', 'pid', 'tdc']
    assert set(results['config']) >= {'aitsm', 'itsm', 'pid', 'tdc'}
    report = (out / 'report.md').read_text()
    for label in ('Proposed', 'Controller 2', 'JTC PID', 'TDC'):
        assert f'| {label} joint 1 |' in report and f'| {label} joint 2 |' in report
    for run in results['runs']:
        # Every law holds the arm on the paper's sinusoid (the trial report's rule: MAXE
        # below half the 30 deg amplitude), with the shipped params files.
        assert max(run['maxe_deg']) < 1.0, run


# ----------------------------------------------------------------------------- any arm
MODELS = REPO / 'test' / 'models'


def test_a_model_file_arm_runs_offline_and_reports_its_joints(tmp_path):
    # The 3-joint MuJoCo arm of test/models, with a period outside the paper's matrix.
    out = tmp_path / 'out'
    assert main(['--out', str(out), '--sim-params', str(MODELS / 'simulator_planar3.yaml'),
                 '--aitsm-params', str(MODELS / 'aitsm_planar3.yaml'), '--controller',
                 'aitsm', '--period', '3', '--jobs', '1']) == 0
    results = json.loads((out / 'results.json').read_text())
    (run,) = results['runs']
    assert run['name'] == 'one_aitsm_T3' and run['payload_kg'] == 0.0
    # Tracked (gains tuned at T = 10 s: a few degrees at T = 3 s), not lost.
    assert len(run['rmse_deg']) == 3 and all(0.0 < x < 5.0 for x in run['rmse_deg'])
    # The reference: 30 deg about the arm's start pose on every joint.
    assert run['amplitude_deg'] == [30.0] * 3
    (offset,) = results['config']['reference']['offset_deg']
    np.testing.assert_allclose(offset, np.degrees([0.2, -0.3, 0.1]), rtol=1e-12)
    report = (out / 'report.md').read_text()
    table_1 = report.split('## Table 1.')[1].split('## Table 2.')[0]
    assert '| (deg / period) | T = 3 s |' in table_1 and '| Proposed joint 3 |' in table_1
    assert '(paper' not in report and 'Table 3.' not in report
    assert 'planar3.xml' in report
    for name in ('one_T3_tracking.png', 'one_T3_errors.png'):
        assert (out / name).stat().st_size > 10000


def test_a_model_file_arm_refuses_a_params_file_of_another_joint_count(tmp_path, capsys):
    sim = str(MODELS / 'simulator_planar3.yaml')
    # The shipped 2-joint params file on the 3-joint arm: a run error naming both.
    assert main(['--out', str(tmp_path / 'b'), '--sim-params', sim, '--controller', 'aitsm',
                 '--period', '2', '--jobs', '1', '--no-plots']) == 1
    assert 'joint_names has 2 joints; the simulated arm has 3' in capsys.readouterr().err


@pytest.mark.slow
def test_the_shipped_panda_files_track_with_every_tuned_law(tmp_path):
    # config/panda_{aitsm,itsm,pid}.yaml come from tune on the Panda (T = 20 and 10 s); on
    # the paper's T = 20 s sinusoid about the start pose each law tracks every joint: measured
    # RMSE at most 0.074 (aitsm), 2.47 (itsm) and 0.42 deg (pid).
    out = tmp_path / 'out'
    assert main(['--out', str(out), '--sim-params', str(CONFIG / 'simulator_panda.yaml'),
                 '--controller', 'aitsm,itsm,pid', '--scenario', 'one', '--period', '20',
                 '--aitsm-params', str(CONFIG / 'panda_aitsm.yaml'),
                 '--itsm-params', str(CONFIG / 'panda_itsm.yaml'),
                 '--pid-params', str(CONFIG / 'panda_pid.yaml'),
                 '--jobs', '1', '--no-plots']) == 0
    runs = {r['controller']: r for r in json.loads((out / 'results.json').read_text())['runs']}
    bounds = {'aitsm': 0.15, 'itsm': 5.0, 'pid': 0.8}
    for law, bound in bounds.items():
        rmse = runs[law]['rmse_deg']
        assert len(rmse) == 7 and max(rmse) < bound, (law, rmse)
    # JTC's PID, without TDE, is the smoothest of the three (0.12 against 0.64 and 2.04 N m).
    chattering = {law: np.mean(runs[law]['chattering']) for law in bounds}
    assert chattering['pid'] < min(chattering['aitsm'], chattering['itsm']), chattering
