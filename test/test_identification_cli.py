"""The identify command: exit status 2 on bad input with nothing written, and the bags it
reads: the package's own trial bags (lockstep, offline excitation), MCAP and SQLite3."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aitsm_control.identification.cli import main
from aitsm_control.identification.data import write_joint_states_bag
from aitsm_control.identification.model import base_parameters
from aitsm_control.plant import load_simulator_params
from aitsm_control.trials.trial import find_config_file
from aitsm_control.trials.trial import main as trial_main

REPO = Path(__file__).resolve().parent.parent
JOINTS = ('joint1', 'joint2')


def _bag(path, m=5000, moving=True, **kwargs):
    t = np.arange(m) * 1e-3
    amp = 0.3 if moving else 0.0
    pos = np.column_stack([amp * np.sin(2 * np.pi * 0.7 * t), amp * np.sin(2 * np.pi * t)])
    vel = np.gradient(pos, 1e-3, axis=0)
    eff = np.column_stack([10.0 + amp * np.sin(t), 1.8 + 0 * t])
    args = dict(stamps_ns=np.arange(m, dtype=np.int64) * 1_000_000, joint_names=JOINTS,
                position=pos, velocity=vel, effort=eff)
    args.update(kwargs)
    return write_joint_states_bag(path, **args)


def _refused(capsys, tmp_path, argv, words):
    out = tmp_path / 'out'
    assert main(argv + ['--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'identify: error:' in err and words in err, err
    assert 'Traceback' not in err
    assert not out.exists()          # nothing written


def test_bad_input_exits_2_naming_it_and_writes_nothing(tmp_path, capsys):
    _bag(tmp_path / 'topic', topic='/other')
    _refused(capsys, tmp_path, [str(tmp_path / 'topic')], 'no joint_states topic')
    _bag(tmp_path / 'joints', joint_names=('a', 'b'))
    _refused(capsys, tmp_path, [str(tmp_path / 'joints')], "joints ['joint1', 'joint2']")
    _bag(tmp_path / 'effort', effort=np.empty((5000, 0)))
    _refused(capsys, tmp_path, [str(tmp_path / 'effort')], 'effort is empty')
    _bag(tmp_path / 'velocity', velocity=np.empty((5000, 0)))
    _refused(capsys, tmp_path, [str(tmp_path / 'velocity')], 'velocity is empty')
    stamps = np.arange(5000, dtype=np.int64) * 1_000_000
    stamps[3000:] += 50_000_000
    _bag(tmp_path / 'gap', stamps_ns=stamps)
    _refused(capsys, tmp_path, [str(tmp_path / 'gap')], 'a gap in the stamps')
    _bag(tmp_path / 'still', moving=False)
    _refused(capsys, tmp_path, [str(tmp_path / 'still')], 'too little motion')
    _refused(capsys, tmp_path, [str(tmp_path / 'nothing')], 'no such file')
    (tmp_path / 'empty').mkdir()
    _refused(capsys, tmp_path, [str(tmp_path / 'empty')], 'not a rosbag2 bag')
    bag = _bag(tmp_path / 'cut', m=20000)
    mcap = next(bag.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:-4000])
    _refused(capsys, tmp_path, [str(bag)], 'unreadable bag')
    good = _bag(tmp_path / 'good')
    _refused(capsys, tmp_path, [str(good), '--fix', 'link_mass'], '--fix link_mass')
    (tmp_path / 'bad.yaml').write_text('/**/simulator:\n  ros__parameters:\n    gravity: -1\n')
    _refused(capsys, tmp_path, [str(good), '--init', str(tmp_path / 'bad.yaml')],
             '--init')


@pytest.fixture(scope='module')
def excitation_bag(tmp_path_factory):
    """A 20 s offline excitation of the shipped arm (identify needs motion to fit)."""
    out = tmp_path_factory.mktemp('excitation') / 'trial'
    assert trial_main(['--mode', 'offline', '--scenario', 'excitation', '--controller',
                       'aitsm', '--excitation-duration', '20', '--out', str(out),
                       '--no-plots']) == 0
    return out / 'bags' / 'excitation_aitsm'


def test_non_finite_samples_are_dropped_and_counted_in_the_report(tmp_path, excitation_bag):
    # A real excitation, with NaNs put in.
    from aitsm_control.identification.data import read_bag
    data = read_bag(excitation_bag, JOINTS)
    seg = data.segments[0]
    position = np.vstack([seg.q, seg.q[-1:]])
    effort = np.vstack([seg.tau[:1], seg.tau])
    velocity = np.vstack([seg.velocity, seg.velocity[-1:]])
    position[5000, 0] = np.nan
    effort[12000, 1] = np.inf
    stamps = np.round(np.arange(position.shape[0]) * 1e6).astype(np.int64)
    write_joint_states_bag(tmp_path / 'nan', stamps, JOINTS, position, velocity, effort)
    assert main([str(tmp_path / 'nan'), '--out', str(tmp_path / 'id'), '--no-elastic',
                 '--no-plots']) == 0
    report = (tmp_path / 'id' / 'report.md').read_text()
    assert 'dropped 2 (non finite)' in report
    assert load_simulator_params(tmp_path / 'id' / 'simulator_identified.yaml')


def test_a_value_clamped_to_its_range_is_a_warning_and_a_report_row(tmp_path, excitation_bag,
                                                                    capsys):
    # Joint 2's link viscous friction kept (--fix) at more than the identified total FV2
    # (0.35 N m s/rad on the shipped arm): the motor damping, the total less the kept part,
    # comes out below 0 and is written as 0.
    shipped = load_simulator_params(find_config_file('simulator.yaml'))
    start = shipped.replace(viscous_friction=(shipped.viscous_friction[0], 0.5))
    (tmp_path / 'start.yaml').write_text(
        '/**/simulator:\n  ros__parameters:\n'
        + ''.join(f'    {k}: {v}\n' for k, v in start.to_mapping().items()))
    assert main([str(excitation_bag), '--init', str(tmp_path / 'start.yaml'), '--fix',
                 'viscous_friction[1]', '--no-elastic', '--no-plots', '--out',
                 str(tmp_path / 'id')]) == 0
    printed = capsys.readouterr().out
    assert 'warning: motor_damping[1] came out as -0.1' in printed
    assert 'outside its range >= 0; written as 0 N m s/rad' in printed
    found = load_simulator_params(tmp_path / 'id' / 'simulator_identified.yaml')
    assert found.motor_damping[1] == 0.0 and found.viscous_friction[1] == 0.5
    report = (tmp_path / 'id' / 'report.md').read_text()
    section = report.split('## Values clamped to their range')[1].split('\n## ')[0]
    assert '| `motor_damping[1]` | -0.1' in section
    assert 'less the kept viscous_friction[1]' in section


def test_the_console_script_runs_as_a_process(tmp_path):
    script = Path(sys.executable).with_name('identify')
    assert script.exists(), 'pip install -e . to create the console scripts'
    proc = subprocess.run([str(script), '--help'], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and '--fix NAME,...' in proc.stdout
    _bag(tmp_path / 'still', moving=False)
    proc = subprocess.run([sys.executable, '-m', 'aitsm_control.identification.cli',
                           str(tmp_path / 'still'), '--out', str(tmp_path / 'o')], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and 'too little motion' in proc.stderr
    assert not (tmp_path / 'o').exists()


@pytest.mark.slow
def test_an_offline_excitation_trial_bag_in_sqlite3_too_identifies_the_arm(tmp_path):
    out = tmp_path / 'trial'
    assert trial_main(['--mode', 'offline', '--scenario', 'excitation', '--controller',
                       'aitsm', '--excitation-duration', '40', '--out', str(out),
                       '--no-plots']) == 0
    bag = out / 'bags' / 'excitation_aitsm'
    assert (bag / 'metadata.yaml').is_file()
    from aitsm_control.identification.data import read_bag
    seg = read_bag(bag, JOINTS).segments[0]
    stamps = np.round(seg.t * 1e9).astype(np.int64)
    write_joint_states_bag(tmp_path / 'sqlite', stamps, JOINTS, seg.q,
                           seg.velocity, np.vstack([seg.tau[:1], seg.tau[:-1]]),
                           storage='sqlite3')
    assert list((tmp_path / 'sqlite').glob('*.db3'))
    shipped = load_simulator_params(find_config_file('simulator.yaml'))
    for name, path in (('mcap', bag), ('sqlite3', tmp_path / 'sqlite')):
        assert main([str(path), '--out', str(tmp_path / name), '--no-plots']) == 0
        found = load_simulator_params(tmp_path / name / 'simulator_identified.yaml')
        # the shipped arm, found again
        np.testing.assert_allclose(base_parameters(found), base_parameters(shipped),
                                   rtol=0.02)


@pytest.mark.slow
def test_an_excitation_through_the_nodes_and_the_trajectory_interface(tmp_path, domain):
    # trial --mode lockstep --scenario excitation: the real simulator, controller (holding
    # its pose) and recorder, and goto sending the points on ~/joint_trajectory.
    out = tmp_path / 'ls'
    proc = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', '--mode',
                           'lockstep', '--scenario', 'excitation', '--controller', 'aitsm',
                           '--excitation-duration', '15', '--no-plots', '--out', str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    goto_log = (out / 'logs' / 'excitation_aitsm' / 'goto.log').read_text()
    assert 'sent 1500 point(s) over 15 s' in goto_log
    bag = out / 'bags' / 'excitation_aitsm'
    assert (out / 'excitation_points.yaml').is_file()
    assert main([str(bag), '--out', str(tmp_path / 'id'), '--no-plots']) == 0
    # The file loads, whatever values the fit clamped (a link viscous friction of
    # -5.55e-17 N m s/rad made the simulator refuse it once).
    found = load_simulator_params(tmp_path / 'id' / 'simulator_identified.yaml')
    shipped = load_simulator_params(find_config_file('simulator.yaml'))
    # What does not change from run to run: the fit's quality against the arm. Measured in
    # 7 runs (load average 0.4-14, goto's points arriving 0.4-6.1 s into the run): the
    # same fit each time, the arm resting until the points come; the base parameters
    # within 1.25 % of the shipped arm's (FV1 the farthest), the velocity scale 0.0116
    # rad/s (0.01 shipped, 95 % interval 0.0069-0.0169).
    np.testing.assert_allclose(base_parameters(found), base_parameters(shipped), rtol=0.02)
    assert shipped.friction_velocity_scale / 1.5 < found.friction_velocity_scale \
        < 1.5 * shipped.friction_velocity_scale
    assert 'of rest at the start' in (tmp_path / 'id' / 'report.md').read_text()


@pytest.mark.slow
def test_the_package_s_own_lockstep_trial_bag_is_read_either_way(tmp_path, domain):
    # trial --mode lockstep through the real simulator, controller and recorder nodes;
    # --record all keeps joint_states next to controller/state.
    out = tmp_path / 'ls'
    proc = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', '--mode',
                           'lockstep', '--scenario', 'one', '--period', '20', '--controller',
                           'aitsm', '--record', 'all', '--run-period', '8', '--no-plots',
                           '--out', str(out)], cwd=REPO, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    bag = out / 'bags' / 'one_aitsm_T8'
    from aitsm_control.recording.bag_io import list_topics
    topics = list_topics(bag)
    js = [t for t in topics if t.endswith('/joint_states')]
    state = [t for t in topics if t.endswith('/controller/state')]
    assert js and state
    results = {}
    for label, topic in (('joint_states', js[0]), ('state', state[0])):
        assert main([str(bag), '--topic', topic, '--out', str(tmp_path / label),
                     '--no-plots', '--no-elastic']) == 0
        results[label] = load_simulator_params(tmp_path / label / 'simulator_identified.yaml')
    # the same samples either way: the command of tick k is the effort of sample k + 1
    np.testing.assert_allclose(base_parameters(results['joint_states']),
                               base_parameters(results['state']), rtol=1e-3)
    # and the identified file runs the simulator node: a lockstep trial on it
    identified = tmp_path / 'joint_states' / 'simulator_identified.yaml'
    proc = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', '--mode',
                           'lockstep', '--scenario', 'one', '--period', '20', '--controller',
                           'aitsm', '--run-period', '4', '--no-plots', '--sim-params',
                           str(identified), '--out', str(tmp_path / 'again')], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / 'again' / 'bags' / 'one_aitsm_T4' / 'metadata.yaml').is_file()


@pytest.mark.slow
def test_a_joint_that_hardly_moves_keeps_what_it_cannot_show(tmp_path):
    # Joint 1 swings (30 deg, T = 5 s), joint 2 is held: its friction and the cable terms
    # are not determined by such data, and are kept, with warnings.
    from aitsm_control.identification.data import write_run_bag
    from aitsm_control.simulation.closed_loop import run_record
    from aitsm_control.trials.scenarios import RunSpec
    from aitsm_control.trials.trial import load_controller_params

    arm = load_simulator_params(find_config_file('simulator.yaml'))
    law = load_controller_params(find_config_file('aitsm.yaml'), 'aitsm')
    record = run_record(RunSpec('aitsm', 'one', 5.0, amplitude_deg=(30.0, 0.0), n_periods=6),
                        law, arm)
    bag = write_run_bag(record, arm, tmp_path / 'bag')
    start = arm.replace(coulomb_friction=(0.2, 0.3), cable_stiffness=(1000.0, 1000.0))
    (tmp_path / 'start.yaml').write_text(
        '/**/simulator:\n  ros__parameters:\n'
        + ''.join(f'    {k}: {v}\n' for k, v in start.to_mapping().items()))
    assert main([str(bag), '--init', str(tmp_path / 'start.yaml'), '--out',
                 str(tmp_path / 'id'), '--no-plots']) == 0
    found = load_simulator_params(tmp_path / 'id' / 'simulator_identified.yaml')
    assert found.coulomb_friction[1] == 0.3          # joint 2's: kept
    assert found.coulomb_friction[0] == pytest.approx(arm.coulomb_friction[0], rel=0.02)
    assert found.cable_stiffness == start.cable_stiffness
    report = (tmp_path / 'id' / 'report.md').read_text()
    assert 'joint2 moves slower than 0.05 rad/s most of the time' in report
    assert 'the output-error step needs every joint moving: joint2 hardly moved' in report
    # gravity is still seen on the held joint (within 2 %: its kept friction is 2x off)
    np.testing.assert_allclose(base_parameters(found)[3], base_parameters(arm)[3], rtol=0.02)
