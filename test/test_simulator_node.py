"""The ``simulator`` node: in-process checks of its parameters and command handling, and
real subprocesses over DDS (each test in its own ROS_DOMAIN_ID) for the driver contract."""

import math
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.core.params_file import load_params_file
from aitsm_control.nodes.simulator import (
    MAX_CATCH_UP_TICKS,
    PARAMETERS,
    SimulatorConfigError,
    SimulatorNode,
    parameter_table_markdown,
)
from aitsm_control.nodes.simulator_parameters import SETTINGS
from aitsm_control.plant import ArmParams, FlexibleJointArm
from aitsm_control.plant.params import IGNORED_KEYS
from aitsm_control.ros.parameters import unknown_overrides
from aitsm_control.ros.qos import publisher_qos
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.conformance import JointStateCollector
from aitsm_control.trials.processes import RunProcesses

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'simulator.yaml'
NAMES = ['joint1', 'joint2']
RES = math.radians(0.045)
Q0 = np.round(np.array(ArmParams().initial_positions) / RES) * RES
LIMIT = 40.0
# The drive's holding torque at the start pose, reported as effort while the arm is held.
HOLDING = FlexibleJointArm(ArmParams()).gravity_torque(np.array(ArmParams().initial_positions))


class Sim:
    """The simulator node in a subprocess (:class:`RunProcesses`); stopped with SIGINT on
    exit."""

    def __init__(self, domain, tmp_path, *ros_args, params_file=CONFIG):
        self._procs = RunProcesses('', domain, tmp_path, cwd=REPO)
        self._name = f'simulator-{time.monotonic_ns()}'
        self._args = (['--params-file', str(params_file)] if params_file is not None else [])
        self._args += list(ros_args)
        self.proc = None
        self.returncode = None

    def __enter__(self):
        self.proc = self._procs.start(self._name, 'aitsm_control.nodes.simulator',
                                      self._args).popen
        return self

    def output(self):
        return self._procs.procs[self._name].text()

    def stop(self):
        self.returncode = self._procs.stop(self._name, grace_s=15.0)
        return self.returncode

    def __exit__(self, *exc):
        self.stop()


class Probe(BackgroundNode):
    """A node in this process, in the test's domain, spun on a thread of its own: collects
    joint_states, sends commands, calls services."""

    def __init__(self, domain):
        super().__init__('probe', domain_id=domain)
        self.col = JointStateCollector(self.node)
        self.js_pub = self.node.create_publisher(JointState, 'joint_commands', publisher_qos())
        self.arr_pub = self.node.create_publisher(
            Float64MultiArray, 'controller/commands', publisher_qos())
        self.start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def spin_until(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)
        return pred()

    def spin_for(self, seconds):
        time.sleep(seconds)

    def wait_started(self, sim, timeout=30.0):
        ok = self.spin_until(
            lambda: self.col.samples and self.js_pub.get_subscription_count() > 0
            and self.arr_pub.get_subscription_count() > 0, timeout)
        assert ok, f'simulator did not come up:\n{sim.output()}'

    def send(self, names, effort):
        msg = JointState()
        msg.name = list(names)
        msg.effort = [float(e) for e in effort]
        self.js_pub.publish(msg)

    def send_array(self, data):
        self.arr_pub.publish(Float64MultiArray(data=[float(v) for v in data]))

    def effort(self):
        return list(self.col.last.effort)

    def effort_becomes(self, want, send=None, timeout=5.0):
        """Wait (re-sending with `send` every 10 ms) until the reported effort is `want`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if send is not None:
                send()
            self.spin_for(0.01)
            if self.col.last is not None and np.allclose(self.effort(), want, atol=1e-12):
                return True
        return False

    def call(self, srv_type, name, request, timeout=10.0):
        cli = self.node.create_client(srv_type, name)
        assert cli.wait_for_service(timeout_sec=timeout), f'no service {name}'
        fut = cli.call_async(request)
        self.spin_until(fut.done, timeout)
        assert fut.done(), f'{name}: no answer'
        self.node.destroy_client(cli)
        return fut.result()


def _param_msg(name, value):
    return Parameter(name, value=value).to_parameter_msg()


# ---------------------------------------------------------------------- docs
def test_docs_parameter_table_matches_the_config():
    values = load_params_file(CONFIG, 'simulator')
    doc = (REPO / 'docs' / 'simulator.md').read_text()
    start = doc.index('<!-- parameter table')
    body = doc[doc.index('\n', start) + 1:doc.index('<!-- end of parameter table -->')]
    assert body.strip() == parameter_table_markdown(values), (
        'docs/simulator.md is out of date; paste the output of '
        'aitsm_control.nodes.simulator.parameter_table_markdown(<config values>)')


# ---------------------------------------------------------------------- in-process
@pytest.fixture
def node(domain):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    made = []

    def make(**overrides):
        n = SimulatorNode(
            context=ctx,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        made.append(n)
        return n

    yield make
    for n in made:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_every_config_key_is_declared_with_unit_and_description(node):
    n = node()
    keys = load_params_file(CONFIG, 'simulator')
    for key in list(keys) + ['hold_until_first_command', 'command_topic',
                             'commands_array_topic']:
        assert n.has_parameter(key), key
        d = n.describe_parameter(key)
        assert d.description and d.description.endswith(f'[{PARAMETERS[key].unit}]'), key
        assert d.read_only == (key != 'payload_kg'), key
    assert set(PARAMETERS) >= set(keys)
    assert n.get_parameter('hold_until_first_command').value is True
    assert n.get_parameter('command_topic').value == 'joint_commands'
    assert n.get_parameter('commands_array_topic').value == 'controller/commands'


def test_every_plant_parameter_is_a_node_parameter():
    import dataclasses

    assert {f.name for f in dataclasses.fields(ArmParams)} <= set(PARAMETERS)
    # The plant loader skips the node's settings by name: the two lists agree.
    settings = {spec.name for spec in SETTINGS}
    assert settings - {'command_timeout'} == IGNORED_KEYS - {'use_sim_time'}


def test_config_values_reach_the_plant(node):
    n = node(payload_kg=0.25, effort_limit=[30, 35], rate_hz=1000)  # integers become doubles
    assert n.arm.payload_kg == 0.25
    assert n.arm.params.effort_limit == (30.0, 35.0)
    assert n.get_parameter('rate_hz').value == 1000.0


@pytest.mark.parametrize('overrides, words', [
    ({'payload_kg': -1.0}, ['payload_kg', '-1.0', '>= 0']),
    ({'link_masses': [2.5]}, ['link_masses', 'expected 2']),
    ({'integration_dt': 0.0003}, ['integration_dt', 'dividing']),
    ({'hold_until_first_command': 'yes'}, ['hold_until_first_command', 'bool']),
    ({'command_topic': 'a b'}, ['command_topic', 'topic name']),
])
def test_bad_parameters_raise_a_named_error(node, overrides, words):
    with pytest.raises(SimulatorConfigError) as err:
        node(**overrides)
    for w in words:
        assert w in str(err.value)


def test_an_unknown_parameter_is_ignored_not_fatal(node):
    # As ROS nodes do (and the controller): warned about, naming it and the known ones.
    n = node(payload_kgg=0.5)
    assert not n.has_parameter('payload_kgg')
    assert unknown_overrides(n) == ['payload_kgg']
    assert n.arm.payload_kg == 0.0


def test_live_payload_validation(node):
    n = node()
    ok = n.set_parameters([Parameter('payload_kg', value=0.5)])[0]
    assert ok.successful and n.arm.payload_kg == 0.5
    ok = n.set_parameters([Parameter('payload_kg', value=1)])[0]  # integer: 1.0 kg
    assert ok.successful and n.arm.payload_kg == 1.0
    for bad in (-0.1, math.nan, math.inf):
        r = n.set_parameters([Parameter('payload_kg', value=bad)])[0]
        assert not r.successful and 'payload_kg' in r.reason
        assert n.arm.payload_kg == 1.0
    r = n.set_parameters([Parameter('link_masses', value=[1.0, 1.0])])[0]
    assert not r.successful and 'read-only' in r.reason


def test_command_matching_in_process(node):
    n = node()
    assert not n.released

    def js(names, effort):
        m = JointState()
        m.name, m.effort = names, effort
        return m

    n._on_joint_command(js(['joint2', 'joint1'], [1.0]))  # lengths differ
    n._on_joint_command(js(['joint1'], [1.0]))  # joint2 missing
    n._on_joint_command(js(['joint1', 'joint2'], [math.nan, 1.0]))
    n._on_joint_command(js(['joint1', 'joint1', 'joint2'], [1.0, 2.0, 3.0]))
    n._on_array_command(Float64MultiArray(data=[1.0]))
    n._on_array_command(Float64MultiArray(data=[1.0, math.inf]))
    assert n.stats.commands_dropped == 6 and not n.released
    n._on_joint_command(js(['gripper', 'joint2', 'joint1'], [9.0, -2.0, 3.0]))
    assert n.released and n.command.tolist() == [3.0, -2.0]
    n._on_array_command(Float64MultiArray(data=[50.0, -1.0]))
    assert n.command.tolist() == [50.0, -1.0] and n.stats.commands_clamped == 1
    n._on_timer()
    assert n.arm.measure()[2].tolist() == [LIMIT, -1.0]


def _callbacks(n, count):
    """``count`` timer callbacks a little more than a period apart (each has a tick due)."""
    for _ in range(count):
        time.sleep(0.0011)
        n._on_timer()


def test_held_arm_does_not_move_in_process(node):
    n = node()
    q = n.arm.state
    _callbacks(n, 50)
    assert np.array_equal(n.arm.state, q) and n.arm.tick == 0
    assert n.stats.ticks == n.plant_ticks >= 50        # time went on: a sample per tick
    free = node(hold_until_first_command=False)
    _callbacks(free, 50)
    # every plant tick due by the clock was run (some callbacks catch up more than one)
    assert free.arm.tick == free.plant_ticks == free.stats.ticks >= 50
    assert free.arm.q[0] < q[0]                         # zero torque: joint 1 sags


def test_the_plant_keeps_up_with_the_clock_and_stamps_its_ticks(node):
    """A late callback runs the ticks it owes and publishes each sample, stamped on the
    period grid; a callback with no tick due publishes nothing."""
    n = node(hold_until_first_command=False)
    stamps = []
    n._pub = SimpleNamespace(publish=lambda m: stamps.append(
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec))
    n._on_timer()
    assert n.arm.tick == 1 and len(stamps) == 1
    time.sleep(0.0052)                                  # a callback 5 periods late
    n._on_timer()
    assert n.arm.tick in (5, 6, 7) and len(stamps) == n.arm.tick
    assert n.stats.late_callbacks == 1 and n.stats.missed_ticks == n.arm.tick - 2
    n._on_timer()                                       # right after: nothing due yet
    assert len(stamps) == n.arm.tick
    assert set(np.diff(stamps)) == {1_000_000}          # whole periods, no gap


def test_a_long_stall_is_replayed_only_up_to_the_cap(node):
    """Beyond MAX_CATCH_UP_TICKS the arm is frozen over the stall, the ticks skipped and
    counted; the stamps jump by the skipped time, so the gap is visible to the reader."""
    n = node(hold_until_first_command=False)
    stamps = []
    n._pub = SimpleNamespace(publish=lambda m: stamps.append(
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec))
    n._on_timer()
    time.sleep((MAX_CATCH_UP_TICKS + 15) * 1e-3)        # a stall longer than the cap
    n._on_timer()
    assert n.arm.tick == 1 + MAX_CATCH_UP_TICKS and len(stamps) == n.arm.tick
    assert n.stats.skipped_ticks >= 14
    assert n.plant_ticks == n.arm.tick + n.stats.skipped_ticks
    gaps = np.diff(stamps) // 1_000_000
    assert gaps[0] == 1 + n.stats.skipped_ticks and set(gaps[1:]) == {1}


# ---------------------------------------------------------------------- over DDS
@pytest.mark.slow
def test_publishes_joint_states_held_at_start(domain, tmp_path):
    rates, all_samples = [], []
    with Sim(domain, tmp_path) as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        # Best of a few 1 s windows: a load spike from elsewhere on a shared machine must
        # not fail the test, a simulator that cannot keep up does.
        for _ in range(4):
            probe.col.clear()
            probe.spin_for(1.0)
            s = list(probe.col.samples)
            all_samples += s
            assert len(s) > 100
            rates.append((len(s) - 1) / ((s[-1].stamp_ns - s[0].stamp_ns) * 1e-9))
            if rates[-1] >= 900.0:
                break
        assert sim.stop() == 0, sim.output()
    for m in all_samples:  # held: the start position, still, the drive's holding torque
        assert list(m.name) == NAMES
        np.testing.assert_allclose(m.position, Q0, rtol=0, atol=1e-12)
        assert list(m.velocity) == [0.0, 0.0]
        np.testing.assert_allclose(m.effort, HOLDING, rtol=1e-12)
    assert all(b.stamp_ns > a.stamp_ns for a, b in zip(s, s[1:], strict=False))
    now = time.time_ns()
    assert abs(now - s[-1].stamp_ns) < 60e9  # the node clock: system time
    if max(rates) < 900.0 and os.getloadavg()[0] > (os.cpu_count() or 1):
        pytest.skip(f'machine overloaded (load {os.getloadavg()[0]:.1f}): '
                    f'{[f"{r:.0f} Hz" for r in rates]}')
    assert max(rates) >= 900.0, [f'{r:.0f} Hz' for r in rates]


@pytest.mark.slow
def test_joint_state_command_releases_applies_and_clamps(domain, tmp_path):
    with Sim(domain, tmp_path) as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        probe.spin_for(0.3)
        np.testing.assert_allclose(probe.effort(), HOLDING, rtol=1e-12)
        assert list(probe.col.last.position) == pytest.approx(Q0.tolist(), abs=1e-12)
        # By name, in any order, extra names ignored.
        want = [1.5, -0.5]
        assert probe.effort_becomes(
            want, lambda: probe.send(['joint2', 'extra', 'joint1'], [-0.5, 7.0, 1.5]))
        probe.col.clear()
        probe.spin_for(0.5)
        moved = probe.col.last.position[0] - Q0[0]
        assert moved < -RES, 'released arm should sag under gravity with 1.5 N m'
        assert probe.effort_becomes(
            [LIMIT, -LIMIT], lambda: probe.send(NAMES, [100.0, -1e6]))
        assert sim.stop() == 0
    out = sim.output()
    assert 'first command received' in out
    assert 'clamped' in out


@pytest.mark.slow
def test_float64_multi_array_command(domain, tmp_path):
    with Sim(domain, tmp_path) as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        assert probe.effort_becomes([2.0, -3.0], lambda: probe.send_array([2.0, -3.0]))


@pytest.mark.slow
def test_bad_commands_are_dropped(domain, tmp_path):
    # command_timeout off: this checks that a dropped command keeps the previous one in force
    # for as long as it takes (test_faults.py checks the timeout).
    with Sim(domain, tmp_path, '-p', 'command_timeout:=0.0') as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        assert probe.effort_becomes([0.5, 0.25], lambda: probe.send(NAMES, [0.5, 0.25]))
        for _ in range(30):
            probe.send(NAMES, [math.nan, 1.0])
            probe.send(['joint1'], [3.0])
            probe.send(NAMES, [3.0])
            probe.send_array([3.0])
            probe.send_array([math.inf, 3.0])
            probe.spin_for(0.01)
        probe.spin_for(0.2)
        assert probe.effort() == [0.5, 0.25]
        sim.stop()
    out = sim.output()
    assert 'command dropped' in out
    assert 'Traceback' not in out


@pytest.mark.slow
def test_hold_disabled_arm_falls_from_the_start(domain, tmp_path):
    with Sim(domain, tmp_path, '-p', 'hold_until_first_command:=false') as sim, \
            Probe(domain) as probe:
        probe.wait_started(sim)
        probe.spin_for(0.5)
        assert probe.col.last.position[0] < Q0[0] - 10 * RES


@pytest.mark.slow
def test_payload_set_live_through_the_parameter_service(domain, tmp_path):
    with Sim(domain, tmp_path) as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        req = SetParameters.Request(parameters=[_param_msg('payload_kg', 0.5)])
        r = probe.call(SetParameters, '/simulator/set_parameters', req).results[0]
        assert r.successful, r.reason
        req = SetParameters.Request(parameters=[_param_msg('payload_kg', -1.0)])
        r = probe.call(SetParameters, '/simulator/set_parameters', req).results[0]
        assert not r.successful
        assert 'payload_kg' in r.reason and '>= 0' in r.reason
        req = SetParameters.Request(parameters=[_param_msg('gravity', 1.0)])
        r = probe.call(SetParameters, '/simulator/set_parameters', req).results[0]
        assert not r.successful and 'read-only' in r.reason
        got = probe.call(GetParameters, '/simulator/get_parameters',
                         GetParameters.Request(names=['payload_kg', 'gravity']))
        assert [v.double_value for v in got.values] == [0.5, 9.81]
        d = probe.call(DescribeParameters, '/simulator/describe_parameters',
                       DescribeParameters.Request(names=['payload_kg'])).descriptors[0]
        assert '[kg]' in d.description and not d.read_only
        # An integer value, as 'ros2 param set /simulator payload_kg 1' sends it.
        msg = ParameterMsg(name='payload_kg', value=ParameterValue(
            type=ParameterType.PARAMETER_INTEGER, integer_value=1))
        r = probe.call(SetParameters, '/simulator/set_parameters',
                       SetParameters.Request(parameters=[msg])).results[0]
        assert r.successful, r.reason
        sim.stop()
    assert 'payload_kg set to 0.5 kg' in sim.output()


@pytest.mark.slow
def test_realtime_settings_apply_to_the_spinning_thread(domain, tmp_path):
    from aitsm_control.control import realtime

    core = min(os.sched_getaffinity(0))
    with Sim(domain, tmp_path, '-p', 'thread_priority:=10', '-p',
             f'cpu_affinity:=[{core}]') as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        assert probe.spin_until(lambda: 'real-time settings: ' in sim.output(), 10.0)
        pid = sim.proc.pid
        policy = realtime.thread_policy(pid)
        cores = os.sched_getaffinity(pid)
        n = len(probe.col.samples)
        assert probe.spin_until(lambda: len(probe.col.samples) > n + 100, 10.0)  # it runs
        assert sim.stop() == 0, sim.output()
    out = sim.output()
    assert cores == {core}
    line = f'real-time settings: thread_priority {policy}, lock_memory unchanged: not ' \
        f'locked, cpu_affinity [{core}]'
    assert line in out, out
    if policy != 'SCHED_FIFO 10':   # this process may not use SCHED_FIFO: said, not fatal
        assert 'thread_priority 10 refused' in out and 'limits.conf' in out, out


@pytest.mark.slow
def test_unknown_key_of_a_params_file_is_warned_about(domain, tmp_path):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('simulator:\n  ros__parameters:\n    link_mass: [1.0, 1.0]\n')
    with Sim(domain, tmp_path, params_file=typo) as sim, Probe(domain) as probe:
        probe.wait_started(sim)
        assert sim.stop() == 0, sim.output()
    out = sim.output()
    assert "ignoring parameter(s) 'link_mass': unknown to the simulator node; its " \
        'parameters are: ' in out and 'link_masses' in out, out


@pytest.mark.slow
@pytest.mark.parametrize('text, code, words', [
    ('simulator:\n  ros__parameters:\n    payload_kg: -1.0\n', 1, ['payload_kg', '>= 0']),
    ('simulator:\n  ros__parameters:\n    gravity: fast\n', 1, ['gravity', 'double']),
    ('simulator:\n  ros__parameters:\n    payload_kg: [1\n', 2, ['params file']),
])
def test_bad_params_file_gives_a_clear_error(domain, tmp_path, text, code, words):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text)
    procs = RunProcesses('', domain, tmp_path, cwd=REPO)
    proc = procs.start('simulator', 'aitsm_control.nodes.simulator', ['--params-file', bad])
    proc.popen.wait(60)
    out = proc.text()
    assert procs.stop('simulator') == code, out
    for w in words:
        assert w in out, out
    assert 'Traceback' not in out


# ---------------------------------------------------------------------- a model-file arm
MODELS = REPO / 'test' / 'models'


def test_a_relative_model_file_is_relative_to_the_params_file_that_sets_it(tmp_path):
    from aitsm_control.nodes.simulator_parameters import model_file_base_dir

    sets = tmp_path / 'a' / 'sets.yaml'
    other = tmp_path / 'b' / 'other.yaml'
    sets.parent.mkdir()
    other.parent.mkdir()
    sets.write_text('/**/simulator:\n  ros__parameters:\n    model_file: arm.xml\n')
    other.write_text('/**/simulator:\n  ros__parameters:\n    seed: 3\n')
    cwd = tmp_path / 'cwd'
    assert model_file_base_dir(['sim'], cwd=cwd) == cwd
    assert model_file_base_dir(['sim', '--ros-args', '--params-file', str(sets),
                                '--params-file', str(other)], cwd=cwd) == sets.parent
    # A relative params file path is relative to the working directory.
    assert model_file_base_dir(['sim', '--ros-args', '--params-file', 'a/sets.yaml'],
                               cwd=tmp_path) == sets.parent
    # -p model_file:=... after it: relative to the working directory.
    assert model_file_base_dir(['sim', '--ros-args', '--params-file', str(sets), '-p',
                                'model_file:=x.xml'], cwd=cwd) == cwd
    # A file for another node does not set it.
    assert model_file_base_dir(['sim', '--ros-args', '--params-file', str(sets)],
                               node_name='controller', cwd=cwd) == cwd


@pytest.mark.slow
def test_a_model_file_arm_publishes_the_models_joints_held_by_their_gravity_torque(
        domain, tmp_path):
    # test/models/simulator_planar3.yaml names planar3.xml relative to itself; the node runs
    # in the repository's root.
    from aitsm_control.plant import make_plant

    plant = make_plant(MODELS / 'simulator_planar3.yaml')
    with Sim(domain, tmp_path, params_file=MODELS / 'simulator_planar3.yaml') as sim, \
            Probe(domain) as probe:
        probe.wait_started(sim)
        probe.spin_for(0.3)
        last = probe.col.last
        assert list(last.name) == ['joint1', 'joint2', 'joint3'], sim.output()
        # Held until the first command: the measured start pose, the holding torque g(q0).
        q, _, effort = plant.measure()
        np.testing.assert_allclose(last.position, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(last.effort, effort, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(effort, plant.gravity_torque(), rtol=1e-12, atol=1e-12)
        # The effort limit is the model's; the payload is live, as for the paper's arm.
        got = probe.call(GetParameters, '/simulator/get_parameters',
                         GetParameters.Request(names=['effort_limit', 'initial_positions']))
        assert list(got.values[0].double_array_value) == [30.0, 20.0, 10.0]
        assert list(got.values[1].double_array_value) == [0.2, -0.3, 0.1]
        listed = probe.call(ListParameters, '/simulator/list_parameters',
                            ListParameters.Request()).result.names
        assert 'model_file' in listed and 'payload_kg' in listed, listed
        assert 'link_masses' not in listed   # the paper arm's
        results = probe.call(SetParameters, '/simulator/set_parameters',
                             SetParameters.Request(parameters=[_param_msg('payload_kg', 0.3),
                                                               _param_msg('payload_kg', -0.1)])
                             ).results
        assert results[0].successful and not results[1].successful
        assert 'payload_kg' in results[1].reason and '>= 0' in results[1].reason
        assert sim.stop() == 0, sim.output()
    assert "simulating model 'planar3.xml', joints ['joint1', 'joint2', 'joint3']" \
        in sim.output()


@pytest.mark.slow
@pytest.mark.parametrize('model, words', [
    ('missing.xml', ['missing.xml', 'no such file']),
    ('broken.xml', ['broken.xml', 'MuJoCo cannot load the model']),
])
def test_a_missing_or_broken_model_file_exits_2_and_publishes_nothing(domain, tmp_path,
                                                                       model, words):
    (tmp_path / 'broken.xml').write_text('<mujoco><worldbody><body></mujoco>\n')
    params = tmp_path / 'arm.yaml'
    params.write_text(f'/**/simulator:\n  ros__parameters:\n    model_file: {model}\n')
    with Probe(domain) as probe:
        procs = RunProcesses('', domain, tmp_path, cwd=REPO)
        proc = procs.start('simulator', 'aitsm_control.nodes.simulator',
                           ['--params-file', params])
        proc.popen.wait(60)
        probe.spin_for(0.5)
        out = proc.text()
        assert procs.stop('simulator') == 2, out
        assert not probe.col.samples
    assert 'bad model file' in out and str(tmp_path) in out, out
    for w in words:
        assert w in out, out
    assert 'Traceback' not in out
