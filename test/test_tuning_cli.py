"""``tune`` end to end: small real studies, shared storage, interruption, bad input.

The studies run on short runs (the hidden ``--run-scale 0.2``: T = 8 s instead of 40 s) so
that a trial takes a fraction of a second; everything else is the real command.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from aitsm_control.core import make_gains
from aitsm_control.trials.report import LABELS
from aitsm_control.trials.trial import load_controller_params
from aitsm_control.tuning.cli import main

REPO_ROOT = str(Path(__file__).resolve().parents[1])

optuna.logging.set_verbosity(optuna.logging.WARNING)
TUNE = [sys.executable, '-m', 'aitsm_control.tuning.cli']
# One run of the matrix (scenario one, T = 40 s), shortened to T = 8 s.
SHORT = ['--run-scale', '0.2', '--period', '40', '--scenario', 'one']
CONFIG = Path(REPO_ROOT) / 'config'


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([REPO_ROOT] + [p for p in env.get('PYTHONPATH', '')
                                                       .split(os.pathsep) if p])
    return env


def _tune(*args, timeout=600):
    return subprocess.run([*TUNE, *map(str, args)], cwd=REPO_ROOT, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _journal(out):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return JournalStorage(JournalFileBackend(str(Path(out) / 'tune.journal')))


def _study(storage, name='tune-aitsm'):
    return optuna.load_study(study_name=name, storage=storage)


def _complete(study):
    return sorted((t for t in study.get_trials(states=(TrialState.COMPLETE,))),
                  key=lambda t: t.number)


@pytest.mark.parametrize('laws', [('aitsm', 'itsm'), ('pid', 'tdc')])
def test_a_small_study_of_two_laws_writes_loadable_outputs(tmp_path, laws):
    out = tmp_path / 'tuned'
    run = _tune('--law', ','.join(laws), '--trials', 4, '--out', out, '--workers', 1, *SHORT)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / 'tune.json').read_text())
    for kind in laws:
        path = out / f'{kind}_tuned.yaml'
        params = load_controller_params(path, kind)  # what trial --<kind>-params reads
        gains = make_gains(kind, params, 1e-3)
        shipped = load_controller_params(CONFIG / f'{kind}.yaml', kind)
        assert set(params) == set(shipped) and params['controller_type'] == kind
        pick = summary['picks'][kind]
        for name, value in pick['gains'].items():
            np.testing.assert_allclose(getattr(gains, 'lam' if name == 'lambda' else name),
                                       value, rtol=1e-9)
        header = path.read_text().split('/**/controller:')[0]
        assert all(line.startswith('#') for line in header.strip().splitlines())
        assert f'trial {pick["number"]}' in header and 'Scenarios: one T = 8 s' in header
        assert f'{pick["tracking_deg"]:.4f} deg' in header
        # Both studies had the same budget.
        assert summary['studies'][kind]['complete'] == 4
        assert summary['studies'][kind]['budget'] == 4
    # The base gains are each study's first trial, and the picked point is on the front.
    for kind in laws:
        study = _study(_journal(out), f'tune-{kind}')
        first = _complete(study)[0]
        assert first.number == 0 and first.user_attrs['base_point']
        front = [p['number'] for p in summary['fronts'][kind]]
        assert summary['picks'][kind]['number'] in front
    report = (out / 'report.md').read_text()
    assert '## Fronts' in report and 'Which law wins where' in report
    if 'aitsm' in laws:
        assert 'Tuned proposed law against the paper-gain Controller 2' in report
    for kind in laws:
        assert f'{LABELS[kind]}, tuned' in report  # the re-run tables hold every law tuned
    for name in ('fronts.png', 'history.png', 'errors.png'):
        assert (out / name).stat().st_size > 10000


def test_the_tuned_file_gives_the_same_numbers_in_trial(tmp_path):
    out = tmp_path / 'tuned'
    assert _tune('--law', 'aitsm', '--trials', 3, '--out', out, '--workers', 1, '--no-plots',
                 *SHORT).returncode == 0
    summary = json.loads((out / 'tune.json').read_text())
    tuned = next(r for r in summary['runs'] if r['controller'] == 'aitsm'
                 and r['gains'] == 'tuned')['runs'][0]
    trial_out = tmp_path / 'trial'
    run = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', '--mode',
                          'offline', '--out', str(trial_out), '--controller', 'aitsm',
                          '--aitsm-params', str(out / 'aitsm_tuned.yaml'), '--period', '40',
                          '--scenario', 'one', '--run-period', '8', '--no-plots'],
                         cwd=REPO_ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    got = json.loads((trial_out / 'results.json').read_text())['runs'][0]
    for key in ('rmse_deg', 'maxe_deg', 'chattering'):
        np.testing.assert_allclose(got[key], tuned[key], rtol=1e-9, err_msg=key)


def test_two_worker_processes_share_one_sqlite_study(tmp_path):
    url = f'sqlite:///{tmp_path / "shared.db"}'
    run = _tune('--law', 'aitsm', '--trials', 10, '--out', tmp_path / 'a', '--workers', 2,
                '--storage', url, '--study', 'shared', '--no-plots', *SHORT)
    assert run.returncode == 0, run.stderr
    study = _study(optuna.storages.RDBStorage(url), 'shared-aitsm')
    complete = _complete(study)
    assert [t.number for t in complete] == list(range(10))  # exactly the budget
    workers = {t.user_attrs['worker'] for t in complete}
    assert len(workers) == 2, workers  # both processes scored trials of the one study
    # The same command elsewhere joins the same study: it runs only what the budget lacks.
    run = _tune('--law', 'aitsm', '--trials', 13, '--out', tmp_path / 'b', '--workers', 1,
                '--storage', url, '--study', 'shared', '--no-plots', *SHORT)
    assert run.returncode == 0, run.stderr
    again = _complete(_study(optuna.storages.RDBStorage(url), 'shared-aitsm'))
    assert len(again) == 13
    assert [t.values for t in again[:10]] == [t.values for t in complete]
    assert len({t.user_attrs['worker'] for t in again[10:]} & workers) == 0


@pytest.mark.slow
@pytest.mark.parametrize('workers', [1, 2])
def test_sigint_keeps_the_trials_writes_the_outputs_and_resumes(tmp_path, workers):
    out = tmp_path / 'tuned'
    proc = subprocess.Popen([*TUNE, '--law', 'aitsm', '--trials', '200', '--out', str(out),
                             '--workers', str(workers), '--no-plots', *SHORT], cwd=REPO_ROOT,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            if (out / 'tune.journal').exists():
                try:
                    done = len(_complete(_study(_journal(out))))
                except KeyError:  # the study is not written yet
                    continue
            if done >= 4:
                break
        assert done >= 4, 'the study did not get going'
        proc.send_signal(signal.SIGINT)  # to tune alone: it stops its workers itself
        _, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert 'interrupted: writing the outputs from the trials done' in stderr
    study = _study(_journal(out))
    kept = _complete(study)
    assert 4 <= len(kept) < 200
    assert not study.get_trials(states=(TrialState.RUNNING,))  # nothing left half-done
    load_controller_params(out / 'aitsm_tuned.yaml', 'aitsm')
    report = (out / 'report.md').read_text()
    assert f'| {len(kept)} |' in report and 'interrupted' in report
    # The same command resumes: the budget counts the trials kept.
    run = _tune('--law', 'aitsm', '--trials', len(kept) + 2, '--out', out, '--workers',
                workers, '--no-plots', *SHORT)
    assert run.returncode == 0, run.stderr
    resumed = _complete(_study(_journal(out)))
    assert len(resumed) == len(kept) + 2
    assert [(t.number, t.values) for t in resumed[:len(kept)]] == \
        [(t.number, t.values) for t in kept]


def test_a_second_tune_on_the_same_out_is_refused(tmp_path, capsys):
    out = tmp_path / 'tuned'
    proc = subprocess.Popen([*TUNE, '--law', 'aitsm', '--trials', '200', '--out', str(out),
                             '--workers', '1', '--no-plots', *SHORT], cwd=REPO_ROOT, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / 'tune.journal').exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)  # the run lock is taken before the journal is first written
        assert main(['--law', 'aitsm', '--trials', '3', '--out', str(out), '--workers', '1',
                     '--no-plots', *SHORT]) == 2
        assert 'another tune is running there' in capsys.readouterr().err
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_a_resumed_study_must_be_the_same_search(tmp_path, capsys):
    out = tmp_path / 'tuned'
    assert main(['--law', 'aitsm', '--trials', '2', '--out', str(out), '--workers', '1',
                 '--no-plots', *SHORT]) == 0
    journal = (out / 'tune.journal').read_bytes()
    for extra, phrase in [(['--space', 'k3=0.1:1'], 'made with another search space'),
                          (['--period', '30'], 'made with another scenario set'),
                          (['--robust', '0.1'], 'made with another arm set'),
                          (['--replicas', '2'], 'made with another replica count')]:
        args = ['--law', 'aitsm', '--trials', '3', '--out', str(out), '--workers', '1',
                '--no-plots', *SHORT, *extra]
        capsys.readouterr()
        assert main(args) == 2, extra
        assert phrase in capsys.readouterr().err
        assert (out / 'tune.journal').read_bytes() == journal  # nothing lost, nothing added


@pytest.fixture
def bad_sim(tmp_path):
    path = tmp_path / 'sim.yaml'
    path.write_text((CONFIG / 'simulator.yaml').read_text().replace(
        'link_masses: [2.5, 1.2]', 'link_masses: [2.5, -1.2]'))
    return path


@pytest.mark.parametrize('args, phrase', [
    (['--law', 'lqr'], '--law lqr: expected one of aitsm, itsm, pid, tdc'),
    (['--trials', '0'], '--trials 0: must be at least 1'),
    (['--workers', '0'], '--workers 0: must be at least 1'),
    (['--space', 'k9=0:1'], '--space k9: not a gain of aitsm'),
    (['--fix', 'k9=1'], '--fix k9: not a gain of aitsm'),
    (['--law', 'itsm', '--space', 'mu1=1:2'], '--space mu1: not a gain of itsm'),
    (['--space', 'gamma1=0.5:1.5'], '--space gamma1=0.5:1.5 is outside the valid range: '
     'gamma1 must be in (0, 1)'),
    (['--space', 'k3=0:1'], 'k3 is searched log-uniformly, so LO must be > 0'),
    (['--space', 'k3'], "--space 'k3': expected NAME=VALUE"),
    (['--fix', 'gamma1=1.5'], "--fix gamma1: parameter 'gamma1' = 1.5 is out of range"),
    (['--fix', 'effort_limit=[40]'], "parameter 'effort_limit' = [40] has 1 values"),
    (['--space', 'effort_limit=1:40'], 'a safety limit, not a gain'),
    (['--robust', '1.5'], '--robust 1.5: must be in [0, 1)'),
    (['--replicas', '0'], '--replicas 0: must be at least 1'),
    (['--pick', 'best'], '--pick best: expected one of reference, cells, tracking'),
    (['--period', '0'], 'period(s) 0: must be finite numbers > 0'),
    (['--sim-params', 'missing.yaml'], 'params file not found: missing.yaml'),
    (['--sim-params', 'BAD_SIM'], ('sim.yaml: ', 'link_masses', '-1.2')),
    (['--aitsm-params', 'ITSM_FILE'], "controller_type is 'itsm', but it was given as the "
     'aitsm parameter file'),
    (['--storage', 'sqlite:////nonexistent/dir/study.db'], '--storage sqlite:////nonexistent/'
     'dir/study.db: cannot be opened'),
    (['--storage', 'study.db'], '--storage study.db: not a database URL'),
    (['--out', 'FILE/sub'], 'not writable'),
    (['--out', 'FILE'], 'exists and is not a directory'),
])
def test_bad_input_exits_2_and_runs_nothing(tmp_path, capsys, bad_sim, args, phrase):
    a_file = tmp_path / 'a_file'
    a_file.write_text('keep me\n')
    out = tmp_path / 'out'
    subs = {'BAD_SIM': str(bad_sim), 'ITSM_FILE': str(CONFIG / 'itsm.yaml'),
            'FILE': str(a_file)}
    args = [subs.get(a, a.replace('FILE', str(a_file))) for a in args]
    full = ['--law', 'aitsm', '--trials', '2', '--out', str(out), *args]
    assert main(full) == 2
    err = capsys.readouterr().err
    for part in (phrase,) if isinstance(phrase, str) else phrase:
        assert part in err, err
    assert err.strip().splitlines()[-1].startswith('tune: error: ')
    if '--out' not in args and '--storage' not in args:
        assert not out.exists()  # refused before anything was made
    assert a_file.read_text() == 'keep me\n'


def test_the_console_script_exits_2_on_bad_input(tmp_path):
    run = _tune('--law', 'aitsm', '--trials', 0, '--out', tmp_path / 'o')
    assert run.returncode == 2 and 'tune: error: --trials 0: must be at least 1' in run.stderr
    run = _tune('--law', 'aitsm', '--trials', 'many', '--out', tmp_path / 'o')
    assert run.returncode == 2 and "invalid int value: 'many'" in run.stderr


MODELS = Path(REPO_ROOT) / 'test' / 'models'
PLANAR3 = ['--sim-params', str(MODELS / 'simulator_planar3.yaml'),
           '--aitsm-params', str(MODELS / 'aitsm_planar3.yaml')]


def test_a_study_on_a_model_file_arm_tunes_and_reports_its_joints(tmp_path):
    # The 3-joint MuJoCo arm of test/models; its base gains are tuned ones already. The
    # paper-gain Controller 2 of config/itsm.yaml has 2 joints: refused, so no reference.
    out = tmp_path / 'tuned'
    run = _tune('--law', 'aitsm', '--trials', 3, '--out', out, '--workers', 1, *PLANAR3,
                '--period', '10', '--pick', 'tracking', '--no-plots')
    assert run.returncode == 0, run.stderr
    params = load_controller_params(out / 'aitsm_tuned.yaml', 'aitsm')
    assert params['joint_names'] == ['joint1', 'joint2', 'joint3']
    assert len(make_gains('aitsm', params, 1e-3).k1) == 3
    header = (out / 'aitsm_tuned.yaml').read_text().split('/**/controller:')[0]
    assert 'Scenarios: one T = 10 s' in header and 'planar3.xml' in header
    report = (out / 'report.md').read_text()
    rmse = report.split('### RMSE (deg), metric window')[1].split('###')[0]
    assert [line.split('|')[2].strip() for line in rmse.splitlines()
            if line.startswith('| Proposed, tuned')] == ['1', '2', '3']


@pytest.mark.parametrize('args, phrase', [
    (['--robust', '0.1'], '--robust perturbs the paper arm'),
    (['--aitsm-params', str(CONFIG / 'aitsm.yaml')], 'but the arm of'),
])
def test_a_model_file_arm_refuses_what_does_not_fit_it(tmp_path, capsys, args, phrase):
    assert main(['--law', 'aitsm', '--trials', '2', '--out', str(tmp_path / 'out'),
                 *PLANAR3, *args]) == 2
    assert phrase in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()
