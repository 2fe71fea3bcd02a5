"""The driver-contract checker: PASS against the simulator, FAIL (with named rows) against
a publisher that breaks the contract, and against no driver at all."""

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aitsm_control.trials.conformance import FAIL, PASS, SKIP, Check, format_table, parse_args
from aitsm_control.trials.processes import RunProcesses

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'simulator.yaml'

# A driver that breaks the contract: 50 Hz, wrong joint names, no command subscriber.
BAD_DRIVER = """
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
rclpy.init()
node = Node('bad_driver')
pub = node.create_publisher(JointState, 'joint_states', 10)
def tick():
    m = JointState()
    m.header.stamp = node.get_clock().now().to_msg()
    m.name = ['shoulder', 'elbow']
    m.position = [0.1, 0.2]
    m.velocity = [0.0, 0.0]
    m.effort = [0.0, 0.0]
    pub.publish(m)
node.create_timer(0.02, tick)
try:
    rclpy.spin(node)
except Exception:
    pass
"""


def ros_env(domain):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@contextlib.contextmanager
def node_process(domain, tmp_path, module, *ros_args, pythonpath=None):
    """A node (``python -m module``) in a subprocess (:class:`RunProcesses`), stopped with
    SIGINT (then killed) on exit."""
    procs = RunProcesses('', domain, tmp_path, cwd=REPO)
    procs.start('node', module, list(ros_args),
                env_extra=None if pythonpath is None else {'PYTHONPATH': str(pythonpath)})
    try:
        yield procs.procs['node']
    finally:
        procs.stop('node', grace_s=15.0)


def simulator(domain, tmp_path, *ros_args):
    return node_process(domain, tmp_path, 'aitsm_control.nodes.simulator', '--params-file',
                        CONFIG, *ros_args)


def conformance(domain, *args, timeout=120):
    cmd = [sys.executable, '-m', 'aitsm_control.trials.conformance', *args]
    r = subprocess.run(cmd, env=ros_env(domain), capture_output=True, text=True,
                       timeout=timeout, cwd=REPO)
    return r.returncode, r.stdout + r.stderr


def rows(output):
    """{check name: status} from the printed table."""
    out = {}
    for line in output.splitlines():
        for status in (PASS, FAIL, SKIP):
            mark = f'  {status}  '
            if mark in line:
                out[line.split(mark)[0].strip()] = status
    return out


# ---------------------------------------------------------------------- pure
def test_table_and_verdict():
    table = format_table([Check('rate', PASS, '1000 Hz'), Check('names', FAIL, 'got a, b'),
                          Check('command', SKIP, 'not run')])
    assert table.splitlines()[-1] == 'RESULT: FAIL (1 passed, 1 failed, 1 skipped)'
    assert rows(table) == {'rate': PASS, 'names': FAIL, 'command': SKIP}
    assert format_table([Check('rate', PASS, '')]).endswith('RESULT: PASS (1 passed, '
                                                            '0 failed, 0 skipped)')


def test_options():
    o = parse_args(['--namespace', 'arm1', '--joint-names', 'a', 'b', 'c', '--rate', '500'])
    assert (o.namespace, o.joint_names, o.rate, o.command_test) == \
        ('arm1', ('a', 'b', 'c'), 500.0, False)
    with pytest.raises(SystemExit):
        parse_args(['--rate', '-1'])
    with pytest.raises(SystemExit):
        parse_args(['--joint-names', 'a', 'a'])


def test_usage_error_exits_2(domain):
    code, out = conformance(domain, '--duration', 'soon')
    assert code == 2 and '--duration' in out


# ---------------------------------------------------------------------- over DDS
# Rows a load spike elsewhere on a shared machine can fail on their own.
TIMING_ROWS = {'rate', 'stamps near clock'}


def skip_if_overloaded(code, out):
    """Skip when only timing rows failed while the machine was busier than its cores."""
    failed = {k for k, v in rows(out).items() if v == FAIL}
    if code != 0 and failed <= TIMING_ROWS and os.getloadavg()[0] > (os.cpu_count() or 1):
        pytest.skip(f'machine overloaded (load {os.getloadavg()[0]:.1f}):\n{out}')


def test_simulator_conforms(domain, tmp_path):
    with simulator(domain, tmp_path):
        for _ in range(3):
            code, out = conformance(domain, '--command-test', '--duration', '2',
                                    '--discovery-timeout', '30')
            failed = {k for k, v in rows(out).items() if v == FAIL}
            if code == 0 or not failed <= TIMING_ROWS:
                break
    skip_if_overloaded(code, out)
    assert code == 0, out
    r = rows(out)
    assert set(r.values()) == {PASS}, out
    for name in ('joint_states type', 'joint_states QoS', 'joint names', 'rate',
                 'stamps increasing', 'stamps near clock', 'finite values',
                 'joint_commands subscriber', 'controller/commands subscriber',
                 'command: joint_commands', 'command: invalid dropped',
                 'command: controller/commands'):
        assert r.get(name) == PASS, f'{name}:\n{out}'
    assert 'RESULT: PASS' in out


@pytest.mark.slow
def test_simulator_in_a_namespace_conforms(domain, tmp_path):
    with simulator(domain, tmp_path, '-r', '__ns:=/arm1'):
        for _ in range(3):
            code, out = conformance(domain, '--namespace', 'arm1', '--duration', '1',
                                    '--discovery-timeout', '30')
            failed = {k for k, v in rows(out).items() if v == FAIL}
            if code == 0 or not failed <= TIMING_ROWS:
                break
        skip_if_overloaded(code, out)
        assert code == 0, out
        assert '/arm1/joint_states' in out
        r = rows(out)
        assert r['command: joint_commands'] == SKIP  # not asked for: it moves the arm
        code, out = conformance(domain, '--duration', '1', '--discovery-timeout', '3')
        assert code == 1 and rows(out)['joint_states publisher'] == FAIL, out


def test_contract_violations_fail_with_named_rows(domain, tmp_path):
    (tmp_path / 'bad_driver.py').write_text(BAD_DRIVER)
    with node_process(domain, tmp_path, 'bad_driver', pythonpath=tmp_path):
        code, out = conformance(domain, '--command-test', '--duration', '2',
                                '--discovery-timeout', '30')
    assert code == 1, out
    r = rows(out)
    assert r['rate'] == FAIL, out
    assert r['joint names'] == FAIL, out
    assert r['command subscriber'] == FAIL, out
    assert r['joint_states type'] == PASS, out
    assert r['stamps increasing'] == PASS, out
    assert 'RESULT: FAIL' in out
    assert "'shoulder', 'elbow'" in out


def test_no_driver_fails(domain):
    t0 = time.monotonic()
    code, out = conformance(domain, '--discovery-timeout', '2')
    assert code == 1, out
    assert rows(out)['joint_states publisher'] == FAIL
    assert time.monotonic() - t0 < 60


# ---------------------------------------------------------------------- a model-file arm
MODELS = REPO / 'test' / 'models'
PLANAR3 = MODELS / 'simulator_planar3.yaml'
PLANAR3_JOINTS = ('joint1', 'joint2', 'joint3')


def test_the_mujoco_simulator_conforms_in_real_time(domain, tmp_path):
    # The 3-joint arm of a model file: its joint names, three values per array.
    with node_process(domain, tmp_path, 'aitsm_control.nodes.simulator', '--params-file',
                      PLANAR3):
        for _ in range(3):
            code, out = conformance(domain, '--command-test', '--duration', '2',
                                    '--discovery-timeout', '30', '--joint-names',
                                    *PLANAR3_JOINTS)
            failed = {k for k, v in rows(out).items() if v == FAIL}
            if code == 0 or not failed <= TIMING_ROWS:
                break
    skip_if_overloaded(code, out)
    assert code == 0, out
    assert set(rows(out).values()) == {PASS}, out
    assert str(list(PLANAR3_JOINTS)) in out


@pytest.mark.slow
def test_the_mujoco_simulator_conforms_in_lockstep(domain, tmp_path):
    # Lockstep: the simulator steps on the controller's commands and publishes /clock; the
    # checker runs on that clock and only listens (its test commands would fight the
    # controller's).
    procs = RunProcesses('', domain, tmp_path, cwd=REPO)
    procs.start('simulator', 'aitsm_control.nodes.simulator',
                ['--params-file', str(PLANAR3), '-p', 'lockstep:=true',
                 '-p', 'start_subscribers:=1'])
    procs.start('controller', 'aitsm_control.nodes.controller',
                ['--params-file', str(MODELS / 'aitsm_planar3.yaml'), '-p', 'trigger:=state',
                 '-p', 'use_sim_time:=true',
                 '-p', 'qos_overrides./joint_states.subscription.reliability:=reliable'])
    try:
        for _ in range(3):
            code, out = conformance(domain, '--duration', '2', '--discovery-timeout', '30',
                                    '--joint-names', *PLANAR3_JOINTS, '--ros-args', '-p',
                                    'use_sim_time:=true', timeout=300)
            failed = {k for k, v in rows(out).items() if v == FAIL}
            if code == 0 or not failed <= TIMING_ROWS:
                break
    finally:
        codes = procs.stop_all(grace_s={'controller': 15.0, 'simulator': 15.0})
    skip_if_overloaded(code, out)
    assert code == 0, out
    r = rows(out)
    assert r['command: joint_commands'] == SKIP, out   # not asked for
    assert {v for k, v in r.items() if not k.startswith('command:')} == {PASS}, out
    assert 'from stamps' in out and str(list(PLANAR3_JOINTS)) in out
    assert set(codes.values()) == {0}, codes
