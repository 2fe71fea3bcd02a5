"""``report BAG_OR_DIR...``: the tables of recorded runs, from the bags alone.

What is checked:

- ``report`` on the bags a ``trial --mode lockstep`` wrote gives the trial's own numbers, to
  the last digit (the same conversion, :mod:`aitsm_control.trials.bag_runs`, makes both);
- a bag like one ``ros2 bag record joint_states joint_commands controller/state
  controller/reference /parameter_events`` makes on a robot (no recorder snapshot: the
  controller's parameters only as the declarations on ``/parameter_events``, no simulator, a
  namespace) gives the same numbers, with the payload from ``--payload``;
- a bag of ``joint_states`` and ``joint_commands`` alone (what ``ros2 bag record joint_states
  joint_commands`` makes on a robot: no controller/state, no parameters) gives the report of
  the full bag, the reference computed from the run's definition, and ``identify`` reads the
  same joint data from it;
- a bag without ``controller/state`` or those two, or without any way to tell the law, is
  refused with exit status 2 and a message that names what is missing;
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

from aitsm_control.recording import bag_io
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
    """A short lockstep trial (Controller 2, T = 2 s, 0.5 kg), bags with every topic (the
    default)."""
    out = tmp_path_factory.mktemp('trial')
    code = trial_main(['--mode', 'lockstep', '--out', str(out), '--controller', 'itsm',
                       '--scenario', 'two', '--run-period', '2', '--no-plots'])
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


@pytest.mark.slow
def test_a_bag_of_joint_states_and_joint_commands_alone_gives_the_same_report(
        trial_dir, tmp_path, capsys):
    (src,) = (trial_dir / 'bags').iterdir()
    robot = tmp_path / 'robot'
    _rewrite(src, robot, keep={'joint_states', 'joint_commands'}, namespace='',
             events_from_snapshot=False)
    assert set(bag_io.list_topics(robot)) == {'/joint_states', '/joint_commands'}

    # Nothing tells the law or the period: the report says which flag to give.
    assert report_main([str(robot), '--out', str(tmp_path / 'r'), '--no-plots']) == 2
    assert '--controller' in capsys.readouterr().err
    full_out, robot_out = tmp_path / 'full', tmp_path / 'from_robot'
    assert report_main([str(src), '--out', str(full_out), '--no-plots']) == 0
    full_printed = capsys.readouterr().out
    assert report_main([str(robot), '--controller', 'itsm', '--period', '2', '--payload', '0.5',
                        '--out', str(robot_out), '--no-plots']) == 0
    robot_printed = capsys.readouterr().out
    (full,), (run,) = _runs(full_out).values(), _runs(robot_out).values()
    # The paper's tables as printed (a T = 2 s run fills none of their cells, so also the
    # run's row of the extra metrics: RMSE, MAXE, effort RMS, chattering), and the numbers.
    tables, rows = [], []
    for text in (full_printed, robot_printed):
        head, extra = text.split('## Extra metrics per run')
        tables.append(head)
        rows.append(next(line for line in extra.splitlines()
                         if line.startswith('| two_itsm_T2 ')).split('|')[1:6])
    assert tables[0] == tables[1] and 'Table 1. RMSE' in tables[0]
    assert rows[0] == rows[1] and rows[0][1].strip() == '3.494 / 5.563', rows
    for key in ('rmse_deg', 'maxe_deg', 'effort_rms', 'chattering', 'window_s', 'period_s',
                'payload_kg', 'controller', 'scenario', 'name', 'amplitude_deg'):
        assert run[key] == full[key], key
    # What only controller/state holds is absent, not made up.
    assert run.get('timing') is None and run['theta_peak'] is None and run['k_hat_final'] is None
    assert run['sources']['amplitude'] == "the scenario's default"
    assert run['sources']['topics'] == '/joint_states, /joint_commands'

    # The series themselves, sample by sample: q and tau as published, qd recomputed from
    # the run's definition and the stamps gives the controller's own values, bit for bit.
    a = run_from_bag(src)
    b = run_from_bag(robot, controller='itsm', period_s=2.0, payload_kg=0.5)
    for key in ('t', 'q', 'qd', 'tau'):
        assert np.array_equal(a.series[key], b.series[key]), key
    # A wrong amplitude is a different reference, so a different error.
    c = run_from_bag(robot, controller='itsm', period_s=2.0, amplitude_deg=[20.0, 20.0])
    assert not np.array_equal(c.series['qd'], a.series['qd'])
    assert c.meta['sources']['amplitude'] == 'given'

    # identify reads the same joint data from it as from the full bag.
    from aitsm_control.identification.data import read_bag
    joints = ('joint1', 'joint2')
    d_full, d_robot = read_bag(src, joints), read_bag(robot, joints)
    assert len(d_full.segments) == len(d_robot.segments) == 1
    for field in ('t', 'q', 'tau', 'velocity'):
        assert np.array_equal(getattr(d_full.segments[0], field),
                              getattr(d_robot.segments[0], field)), field


def test_commands_are_matched_to_samples_by_stamp_and_held_where_missing(tmp_path):
    types = STORE.types

    def joint_state(stamp_ns, position, effort):
        return types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                           nanosec=stamp_ns % 10**9),
                frame_id=''),
            name=['joint2', 'joint1'], position=np.array(position, dtype=float),
            velocity=np.zeros(len(position)), effort=np.array(effort, dtype=float))

    bag = tmp_path / 'robot'
    n, dt_ns, first = 3000, 10**6, 5   # 3 s at 1 kHz; the controller answers from sample 5
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=STORE)
        cmd = writer.add_connection('/joint_commands', 'sensor_msgs/msg/JointState',
                                    typestore=STORE)
        for k in range(n):
            stamp = 7 * 10**9 + k * dt_ns
            writer.write(js, stamp, STORE.serialize_cdr(
                joint_state(stamp, [-0.001 * k, 0.002 * k], [0.0, 0.0]),
                'sensor_msgs/msg/JointState'))
            if k >= first and k != 1000:   # sample 1000 gets no command of its own
                writer.write(cmd, stamp + 1, STORE.serialize_cdr(
                    joint_state(stamp, [], [-float(k), float(k)]), 'sensor_msgs/msg/JointState'))
    record = run_from_bag(bag, controller='aitsm', period_s=1.0, offset_deg=10.0)
    s = record.meta
    assert s['joint_names'] == ['joint2', 'joint1'] and s['n_periods'] == 2
    assert s['dt'] == 0.001 and s['sources']['rate_hz'] == 'the stamps'
    t = record.series['t']
    assert t[0] == 0.0 and np.array_equal(t, np.arange(len(t)) * 0.001)
    assert np.array_equal(record.series['q'][:, 1], 0.002 * np.arange(first, first + len(t)))
    tau = record.series['tau']
    assert tau[0].tolist() == [-5.0, 5.0]
    assert tau[1000 - first].tolist() == tau[999 - first].tolist() == [-999.0, 999.0]
    assert any('1 sample(s)' in note for note in s['notes'])
    qd = record.series['qd']
    expected = np.radians(10.0) + np.radians(30.0) * np.sin(2 * np.pi * t)
    assert np.allclose(qd[:, 0], expected, rtol=0, atol=1e-15)
    assert s['offset_deg'] == pytest.approx([10.0, 10.0])

    # Commands that answer no sample: refused, naming both topics.
    empty = tmp_path / 'unanswered'
    with Writer(empty, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                   typestore=STORE)
        cmd = writer.add_connection('/joint_commands', 'sensor_msgs/msg/JointState',
                                    typestore=STORE)
        writer.write(js, 1, STORE.serialize_cdr(joint_state(10**9, [0.0, 0.0], [0.0, 0.0]),
                                                'sensor_msgs/msg/JointState'))
        writer.write(cmd, 2, STORE.serialize_cdr(joint_state(2 * 10**9, [], [0.0, 0.0]),
                                                 'sensor_msgs/msg/JointState'))
    with pytest.raises(BagRunError, match='no message of /joint_commands answers'):
        run_from_bag(empty, controller='aitsm', period_s=1.0)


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
    assert 'joint_commands' in proc.stderr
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
