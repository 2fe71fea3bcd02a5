"""``report BAG_OR_DIR...``: the tables of recorded runs, from the bags alone.

What is checked:

- ``report`` on the bags a ``trial --mode lockstep`` wrote gives the trial's own numbers, to
  the last digit (the same conversion, :mod:`aitsm_control.trials.bag_runs`, makes both);
- a bag like one ``ros2 bag record joint_states joint_commands controller/state
  controller/reference /parameter_events`` makes on a robot (no recorder snapshot: the
  controller's parameters only as the declarations on ``/parameter_events``, no simulator, a
  namespace) gives the same numbers, with the payload from ``--payload``;
- a bag without ``controller/state``, or without any way to tell the law, is refused with
  exit status 2 and a message that names what is missing;
- the metadata sources and the whole-period cut (a bag that goes on after the run).
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from aitsm_control.trials.bag_runs import BagRunError, run_from_bag
from aitsm_control.trials.report_cli import main as report_main
from aitsm_control.trials.trial import main as trial_main

REPO = Path(__file__).resolve().parents[1]
METRICS = ('rmse_deg', 'maxe_deg', 'effort_rms', 'chattering', 'saturation_fraction',
           'theta_peak', 'theta_final', 'k_hat_peak', 'k_hat_final', 'rho3_hat_peak',
           'rho3_hat_final', 'window_s', 'period_s', 'payload_kg', 'controller', 'scenario',
           'name', 'timing', 'lockstep')
STORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope='module')
def trial_dir(tmp_path_factory):
    """A short lockstep trial (Controller 2, T = 2 s, 0.5 kg), bags with every topic."""
    out = tmp_path_factory.mktemp('trial')
    code = trial_main(['--mode', 'lockstep', '--out', str(out), '--controller', 'itsm',
                       '--scenario', 'two', '--run-period', '2', '--record', 'all',
                       '--no-plots'])
    assert code == 0
    return out


def _runs(path):
    return {r['name']: r for r in json.loads((Path(path) / 'results.json').read_text())['runs']}


@pytest.mark.slow
def test_report_on_a_trials_bags_gives_the_trials_numbers(trial_dir, tmp_path, capsys):
    out = tmp_path / 'report'
    assert report_main([str(trial_dir / 'bags'), '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'Table 1. RMSE' in printed and 'Loop timing per run' in printed
    assert 'two_itsm_T2' in printed
    trial, report = _runs(trial_dir), _runs(out)
    assert set(trial) == set(report) == {'two_itsm_T2'}
    for key in METRICS:
        assert report['two_itsm_T2'][key] == trial['two_itsm_T2'][key], key
    assert report['two_itsm_T2']['sources'] == {'controller': 'recorded parameters',
                                                'period_s': 'recorded parameters',
                                                'payload_kg': 'recorded parameters'}
    assert sorted(p.name for p in out.glob('*.png')) == [
        'two_T2_efforts.png', 'two_T2_errors.png', 'two_T2_gains.png', 'two_T2_tracking.png']
    assert json.loads((out / 'results.json').read_text())['mode'] == 'bag'


def _rewrite(src, dst, keep, namespace='/arm1', events_from_snapshot=True, extend_s=0.0):
    """Copy a recorder bag as ``ros2 bag record`` on a robot would have written it.

    Topics of ``keep`` (names relative to the run's namespace) go to ``namespace``; the
    recorder's parameter snapshot of the controller becomes its declarations on
    ``/parameter_events`` (what a recording started before the controller holds); the
    simulator's parameters are dropped. ``extend_s`` appends that much more of the last
    state message, as a recording that goes on after the run.
    """
    with AnyReader([Path(src)], default_typestore=STORE) as reader:
        state = [c.topic for c in reader.connections if c.topic.endswith('/controller/state')]
        old_ns = state[0][:-len('controller/state')]
        with Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns, last = {}, None
            for conn in reader.connections:
                rel = conn.topic[len(old_ns):] if conn.topic.startswith(old_ns) else None
                if rel in keep:
                    topic = f'{namespace}/{rel}'
                elif rel == 'recorder/initial_parameters' and events_from_snapshot:
                    topic = '/parameter_events'
                else:
                    continue
                if topic not in {c.topic for c in conns.values()}:
                    conns[conn.id] = writer.add_connection(topic, conn.msgtype, typestore=STORE)
                else:
                    conns[conn.id] = next(c for c in conns.values() if c.topic == topic)
            for conn, timestamp, data in reader.messages([c for c in reader.connections
                                                          if c.id in conns]):
                if conns[conn.id].topic == '/parameter_events':
                    event = reader.deserialize(data, conn.msgtype)
                    if not event.node.endswith('/controller'):
                        continue  # the simulator's: a robot has none
                    event.node = f'{namespace}/controller'
                    data = STORE.serialize_cdr(event, conn.msgtype)
                writer.write(conns[conn.id], timestamp, data)
                if conn.topic.endswith('/controller/state'):
                    last = (conns[conn.id], timestamp, data, conn.msgtype)
            if extend_s:
                out_conn, timestamp, data, msgtype = last
                msg = reader.deserialize(data, msgtype)
                fields = msg.layout.dim[0].label.split('=')[1].split(',')
                rows = msg.data.reshape(len(fields), -1).copy()
                t0 = rows[0, 0]
                for k in range(1, int(extend_s * 1000)):
                    rows[0, :] = t0 + k * 1e-3
                    msg.data = rows.reshape(-1).copy()
                    writer.write(out_conn, timestamp + k * 10**6,
                                 STORE.serialize_cdr(msg, msgtype))


@pytest.mark.slow
def test_a_robot_bag_from_ros2_bag_record_gives_the_same_numbers(trial_dir, tmp_path):
    (src,) = (trial_dir / 'bags').iterdir()
    robot = tmp_path / 'trial_01'
    _rewrite(src, robot, keep={'joint_states', 'joint_commands', 'controller/state'},
             extend_s=1.5)
    out = tmp_path / 'report'
    assert report_main([str(robot), '--payload', '0.5', '--out', str(out), '--no-plots']) == 0
    (run,) = _runs(out).values()
    trial = _runs(trial_dir)['two_itsm_T2']
    for key in METRICS:
        if key not in ('timing', 'lockstep'):
            assert run[key] == trial[key], key
    assert run['namespace'] == '/arm1/'
    assert run['sources']['payload_kg'] == 'given'
    assert run['sources']['controller'] == 'recorded parameters'
    assert run.get('lockstep') is None          # no simulator diagnostics on a robot
    assert run['timing']['ticks'] == trial['timing']['ticks']   # cut at 2 whole periods

    # Without --payload the payload is unknown: 0 is assumed, and said so.
    record = run_from_bag(robot)
    assert record.meta['payload_kg'] == 0.0 and record.meta['scenario'] == 'one'
    assert any('payload not recorded' in note for note in record.meta['notes'])


def test_a_bag_without_controller_state_is_refused_naming_the_topic(tmp_path):
    bag = tmp_path / 'js_only'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                     typestore=STORE)
        types = STORE.types
        msg = types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id=''),
            name=['joint1', 'joint2'], position=np.zeros(2), velocity=np.zeros(2),
            effort=np.zeros(2))
        writer.write(conn, 1, STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    proc = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.report_cli', str(bag),
                           '--out', str(tmp_path / 'r')], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert 'controller/state' in proc.stderr and '/joint_states' in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not (tmp_path / 'r').exists()


def test_missing_paths_and_empty_directories_exit_2(tmp_path, capsys):
    assert report_main([str(tmp_path / 'nope')]) == 2
    assert 'no such file' in capsys.readouterr().err
    assert report_main([str(tmp_path)]) == 2
    assert 'no bag in it' in capsys.readouterr().err


@pytest.mark.slow
def test_a_bag_without_parameters_needs_the_law_and_period(trial_dir, tmp_path, capsys):
    (src,) = (trial_dir / 'bags').iterdir()
    bare = tmp_path / 'bare'
    _rewrite(src, bare, keep={'controller/state'}, namespace='', events_from_snapshot=False)
    with pytest.raises(BagRunError, match='controller type'):
        run_from_bag(bare)
    assert report_main([str(bare), '--out', str(tmp_path / 'r')]) == 2
    assert '--controller' in capsys.readouterr().err
    assert report_main([str(bare), '--controller', 'itsm', '--out', str(tmp_path / 'r')]) == 2
    assert 'reference_period' in capsys.readouterr().err
    # A ros2 param dump next to the bag is read instead.
    shutil.copy(REPO / 'config' / 'itsm.yaml', bare / 'controller_parameters.yaml')
    record = run_from_bag(bare, period_s=2.0, payload_kg=0.5)
    assert record.meta['controller'] == 'itsm'
    assert record.meta['sources']['controller'] == 'controller_parameters.yaml'
    trial = _runs(trial_dir)['two_itsm_T2']
    from aitsm_control.trials.report import summarize_run
    assert summarize_run(record)['rmse_deg'] == trial['rmse_deg']
