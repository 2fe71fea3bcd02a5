"""The controller node over real DDS: a subprocess fed by a fake arm in the test process.

Each process-level test (``@pytest.mark.slow``) starts ``python -m
aitsm_control.nodes.controller --ros-args --params-file config/<kind>.yaml`` in a random
ROS_DOMAIN_ID and a random namespace of its own (``-r __ns:=/t<hex>``; all topic names are
relative), so parallel runs on one machine do not hear each other even if their domain ids
collide. The test process plays the
arm: it publishes JointState on ``joint_states`` from a timer and listens to the commands and
``controller/state``; parameters are set through the same services ``ros2 param set`` calls.

The first part holds unit tests of the parameter helpers (``aitsm_control.ros.parameters``);
the ROS-free loop and the message checks are tested in ``test_control_loop.py``.
"""

import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.control import realtime, state_layout
from aitsm_control.core import SPECS, load_params_file
from aitsm_control.ros import parameters as ros_params
from aitsm_control.ros.qos import publisher_qos
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
JOINTS = ['joint1', 'joint2']
ARM_Q = (0.1, -0.1)
ARM_EFFORT = (10.0, 2.0)  # what the fake arm reports as applied: a holding torque
LIMIT = 40.0
START_TIMEOUT = 30.0  # generous: first start may compile numba's cache on a busy machine


# ============================================================ the parameter helpers, in process
class TestRosParams:
    @pytest.mark.parametrize('kind', sorted(SPECS))
    def test_descriptors_name_unit_paper_and_range(self, kind):
        for spec in SPECS[kind]:
            d = ros_params.gain_descriptor(spec, 2)
            assert f'[{spec.unit}]' in d.description
            assert spec.range_text() in d.additional_constraints
            assert d.read_only == (spec.name in ('joint_names', 'eta'))
            if spec.kind == 'per_joint':
                assert d.additional_constraints.startswith('2 values (one per joint)')
        effort = next(s for s in SPECS[kind] if s.name == 'effort_limit')
        assert 'not in the paper' in ros_params.gain_descriptor(effort, 2).description
        if kind not in ('aitsm', 'itsm'):
            return
        gamma1 = next(s for s in SPECS[kind] if s.name == 'gamma1')
        d = ros_params.gain_descriptor(gamma1, 2)
        assert 'paper: 0.8' in d.description
        (rng,) = d.floating_point_range
        assert (rng.from_value, rng.to_value) == (0.0, 1.0)

    def test_defaults_are_the_shipped_values(self):
        # The params files of the paper's laws hold the same values as a node without a
        # file gets: the paper's gains, and the package's choices where the paper gives
        # none. (pid.yaml and tdc.yaml hold tuned gains.)
        for kind in SPECS:
            for spec in SPECS[kind]:
                assert spec.paper is not None or 'not in the paper' in spec.note, spec.name
        for kind in ('aitsm', 'itsm'):
            shipped = load_params_file(CONFIG / f'{kind}.yaml')
            for spec in SPECS[kind]:
                assert ros_params.gain_default(spec, 2) == shipped[spec.name], spec.name
                if spec.paper is None:
                    assert 'not in the paper' in spec.note, spec.name
                else:
                    assert spec.default == spec.paper, spec.name
            assert shipped['controller_type'] == kind
            for p in ros_params.NODE_PARAMS:
                if p.name != 'controller_type':
                    assert p.default_value(2) == shipped[p.name], p.name

    def test_coerce_to_double(self):
        p = ros_params.coerce_to_double(Parameter('k1', value=[1, 2]),
                                        Parameter.Type.DOUBLE_ARRAY)
        assert p.type_ == Parameter.Type.DOUBLE_ARRAY and p.value == [1.0, 2.0]
        p = ros_params.coerce_to_double(Parameter('rate_hz', value=500), Parameter.Type.DOUBLE)
        assert p.type_ == Parameter.Type.DOUBLE and p.value == 500.0
        s = Parameter('controller_type', value='itsm')
        assert ros_params.coerce_to_double(s, Parameter.Type.STRING) is s
        i = Parameter('x', value=3)
        assert ros_params.coerce_to_double(i, Parameter.Type.INTEGER) is i

    def test_make_reference(self):
        ok = {'reference_amplitude': [0.5, 0.5], 'reference_period': [40.0, 20],
              'reference_offset': [0.0, 0.1]}
        ref = ros_params.make_reference(ok, 2)
        qd, _, _ = ref.sample(10.0)
        np.testing.assert_allclose(qd, [0.5, 0.1], atol=1e-12)
        for change, phrase in [
            ({'reference_period': [40.0, 0.0]}, "'reference_period' = [40.0, 0.0] is out of "
             'range: each value must be > 0'),
            ({'reference_amplitude': [0.5]}, 'has 1 values, expected 2'),
            ({'reference_offset': [0.0, math.nan]}, 'must be finite'),
            ({'reference_offset': 'x'}, 'expected a list of 2 numbers'),
        ]:
            with pytest.raises(ValueError) as info:
                ros_params.make_reference({**ok, **change}, 2)
            assert phrase in str(info.value)

    def test_check_node_value(self):
        assert ros_params.check_node_value('controller_type', 'itsm') == 'itsm'
        with pytest.raises(ValueError, match="'controller_type' = 'lqr': expected one of"):
            ros_params.check_node_value('controller_type', 'lqr')
        with pytest.raises(ValueError, match="'command_format'"):
            ros_params.check_node_value('command_format', 'float')
        with pytest.raises(ValueError, match="'rate_hz' = 0.0 is out of range"):
            ros_params.check_node_value('rate_hz', 0.0)

    @pytest.mark.parametrize('kind', sorted(SPECS))
    def test_parameter_table_lists_every_parameter(self, kind):
        table = ros_params.parameter_table_markdown(kind)
        lines = table.strip().splitlines()
        names = [s.name for s in SPECS[kind]] + [p.name for p in ros_params.NODE_PARAMS]
        assert len(lines) == 2 + len(names)
        for name in names:
            assert sum(line.startswith(f'| `{name}` |') for line in lines) == 1, name
        assert all(line.count(' | ') == 5 for line in lines[2:])

    def test_docs_hold_the_generated_tables(self):
        doc = (REPO / 'docs' / 'controller.md').read_text()
        for kind in SPECS:
            assert ros_params.parameter_table_markdown(kind) in doc, kind

    def test_docs_hold_the_trajectory_parameter_table(self):
        from aitsm_control.core.schema import markdown_table
        from aitsm_control.nodes.controller_trajectory import TRAJECTORY_PARAMS

        doc = (REPO / 'docs' / 'controller.md').read_text()
        assert markdown_table(TRAJECTORY_PARAMS) in doc

    def test_docs_hold_the_input_check_parameter_table(self):
        from aitsm_control.control.plausibility import PLAUSIBILITY_PARAMS
        from aitsm_control.core.schema import markdown_table
        from aitsm_control.nodes.controller_parameters import INPUT_PARAMS

        doc = (REPO / 'docs' / 'safety.md').read_text()
        assert markdown_table(PLAUSIBILITY_PARAMS + INPUT_PARAMS) in doc


# ============================================================ process-level harness

def _namespace():
    return f'/t{random.SystemRandom().getrandbits(40):010x}'


def wait_until(predicate, timeout, interval=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


class ControllerProcess:
    """``python -m aitsm_control.nodes.controller`` with its output in a log file."""

    def __init__(self, domain_id, log_path, params_file='aitsm.yaml', extra_args=(),
                 namespace='/'):
        self.log_path = Path(log_path)
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(domain_id)
        env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
            os.pathsep)
        env['PYTHONUNBUFFERED'] = '1'
        # state_timeout 1 s: the fake arm is a Python timer in this busy test process and
        # stalls for more than the default 10 ms now and then, which would trip the
        # watchdog (zero effort, law restarted); test_faults.py tests the watchdog.
        self.cmd = [sys.executable, '-m', 'aitsm_control.nodes.controller', '--ros-args',
                    '--params-file', str(CONFIG / params_file), '-r', f'__ns:={namespace}',
                    '-p', 'state_timeout:=1.0', '-p', 'reference:=sinusoid', *extra_args]
        self._log = open(self.log_path, 'wb')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(self.cmd, cwd=REPO, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT)

    def log(self):
        return self.log_path.read_text(errors='replace')

    def interrupt(self):
        self.proc.send_signal(signal.SIGINT)

    def stop(self, timeout=15.0):
        """SIGINT, then wait; returns the exit code."""
        if self.proc.poll() is None:
            self.interrupt()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


class Probe(BackgroundNode):
    """The test side: a fake arm on ``joint_states`` plus listeners and service clients."""

    def __init__(self, domain_id, namespace='/', arm_rate_hz=500.0):
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        # In the controller's namespace: relative names resolve to the same topics.
        super().__init__('probe', namespace, domain_id)
        self.lock = threading.Lock()
        self.commands = []   # (receive time, JointState)
        self.states = []     # (receive time, Float64MultiArray)
        self.array_commands = []
        self.diagnostics = []  # (receive time, DiagnosticArray)
        self.sent_stamps = set()
        self.arm_enabled = False
        self.arm_names = list(JOINTS)
        self.arm_q = list(ARM_Q)
        self.arm_effort = list(ARM_EFFORT)
        keep_all = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                              reliability=ReliabilityPolicy.RELIABLE)
        self.arm_pub = self.node.create_publisher(JointState, 'joint_states', publisher_qos())
        self.bad_pub = self.node.create_publisher(JointState, 'joint_states', publisher_qos())
        self.ref_pub = self.node.create_publisher(JointTrajectory, 'controller/reference',
                                                  publisher_qos())
        self.node.create_subscription(JointState, 'joint_commands',
                                      self._collect(self.commands), keep_all)
        self.node.create_subscription(Float64MultiArray, 'controller/state',
                                      self._collect(self.states), keep_all)
        self.node.create_subscription(Float64MultiArray, 'controller/commands',
                                      self._collect(self.array_commands), keep_all)
        self.node.create_subscription(DiagnosticArray, 'diagnostics',
                                      self._collect(self.diagnostics), 10)
        self.node.create_timer(1.0 / arm_rate_hz, self._arm_tick)
        self._clients = {}
        self.start()

    def _collect(self, sink):
        def cb(msg):
            with self.lock:
                sink.append((time.monotonic(), msg))
        return cb

    def _arm_tick(self):
        if not self.arm_enabled:
            return
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(self.arm_names)
        msg.position = [float(v) for v in self.arm_q]
        msg.velocity = [0.0] * len(self.arm_q)
        msg.effort = [float(v) for v in self.arm_effort]
        self.sent_stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        self.arm_pub.publish(msg)

    def send_bad(self, names, position, velocity=(), effort=()):
        """Publish one JointState; returns its stamp."""
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(names)
        msg.position = [float(v) for v in position]
        msg.velocity = [float(v) for v in velocity]
        msg.effort = [float(v) for v in effort]
        self.bad_pub.publish(msg)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def loop_timing(self):
        """``(level, message, {key: value})`` of every ``loop timing`` status so far."""
        return [(s.level, s.message, {kv.key: kv.value for kv in s.values})
                for _, msg in self.snapshot('diagnostics') for s in msg.status
                if s.name.endswith(': loop timing')]

    def snapshot(self, which):
        with self.lock:
            return list(getattr(self, which))

    def clear(self):
        with self.lock:
            self.commands.clear()
            self.states.clear()
            self.array_commands.clear()

    def decoded_states(self, since=None):
        out = []
        for t, msg in self.snapshot('states'):
            if since is None or t >= since:
                out.append(state_layout.decode_state(msg.data, msg.layout))
        return out

    def latest_state(self, timeout=5.0, since=None):
        since = time.monotonic() if since is None else since
        assert wait_until(lambda: any(t > since for t, _ in self.snapshot('states')),
                          timeout), 'no controller/state message'
        _, msg = self.snapshot('states')[-1]
        return state_layout.decode_state(msg.data, msg.layout)

    def wait_state(self, predicate, timeout=5.0):
        """Whether a state received from now on satisfies ``predicate`` within timeout.

        A message published before a change may still arrive after it, so tests poll
        rather than take the next message.
        """
        since = time.monotonic()

        def seen():
            return any(predicate(s) for s in self.decoded_states(since=since)[-50:])
        return wait_until(seen, timeout, interval=0.05)

    # ------------------------------------------------------------ services
    def call(self, srv_type, name, request, timeout=10.0):
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f'{name} not available'
        future = client.call_async(request)
        assert wait_until(future.done, timeout), f'{name}: no response'
        return future.result()

    def set_parameters(self, values):
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParameters, 'controller/set_parameters', req).results

    def set_parameters_atomically(self, values):
        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParametersAtomically, 'controller/set_parameters_atomically',
                         req).result

    def get_parameters(self, names):
        req = GetParameters.Request(names=list(names))
        res = self.call(GetParameters, 'controller/get_parameters', req)
        return {n: _plain(parameter_value_to_python(v)) for n, v in zip(names, res.values,
                                                                          strict=True)}

    def describe(self, names):
        req = DescribeParameters.Request(names=list(names))
        res = self.call(DescribeParameters, 'controller/describe_parameters', req)
        return {d.name: d for d in res.descriptors}

    def reset(self):
        return self.call(Trigger, 'controller/reset', Trigger.Request())

    def wait_for_controller(self, timeout=START_TIMEOUT):
        ok = wait_until(lambda: self.node.count_publishers('controller/state') >= 1,
                        timeout, interval=0.05)
        assert ok, 'controller did not come up'
        self.call(GetParameters, 'controller/get_parameters',
                  GetParameters.Request(names=['rate_hz']), timeout=timeout)


def _plain(value):
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return list(value)
    return value


@pytest.fixture
def rig(tmp_path):
    """Start a controller (``rig.start(...)``) and a probe in a fresh domain; stop both."""
    made = []

    class Rig:
        def start(self, params_file='aitsm.yaml', extra_args=(), arm=True):
            domain, ns = domain_ids(1)[0], _namespace()
            self.probe = Probe(domain, ns)
            self.ctl = ControllerProcess(domain, tmp_path / f'controller{len(made)}.log',
                                         params_file, extra_args, ns)
            made.append(self)
            self.probe.wait_for_controller()
            self.probe.arm_enabled = arm
            return self

    yield Rig()
    for r in made:
        code = r.ctl.stop()
        r.probe.close()
        if code not in (0, None):
            print(r.ctl.log())


@pytest.fixture(scope='module')
def running(tmp_path_factory):
    """One aitsm controller fed by the fake arm, shared by the tests that restore what
    they change."""
    domain, ns = domain_ids(1)[0], _namespace()
    probe = Probe(domain, ns)
    ctl = ControllerProcess(domain, tmp_path_factory.mktemp('ctl') / 'controller.log',
                            namespace=ns)
    try:
        probe.wait_for_controller()
        probe.arm_enabled = True
        assert wait_until(lambda: len(probe.snapshot('states')) > 50, 10.0), ctl.log()
        yield probe, ctl
    finally:
        code = ctl.stop()
        probe.close()
        assert code == 0, ctl.log()


def _k1_seen(state, k2):
    """k1 recovered from the published k_hat = k1 (1 + k2 theta)."""
    return state['k_hat'] / (1.0 + np.asarray(k2) * state['theta'])


# ============================================================ one shared controller
@pytest.mark.slow
class TestRunningController:
    def test_commands_are_finite_within_limits_named_and_stamped(self, running):
        probe, _ = running
        since = time.monotonic()
        assert wait_until(lambda: sum(t > since for t, _ in probe.snapshot('commands')) > 200,
                          10.0)
        cmds = [m for t, m in probe.snapshot('commands') if t > since]
        for m in cmds:
            assert list(m.name) == JOINTS
            assert len(m.position) == 0 and len(m.velocity) == 0
            effort = np.asarray(m.effort)
            assert effort.shape == (2,)
            assert np.all(np.isfinite(effort)) and np.all(np.abs(effort) <= LIMIT)
            assert (m.header.stamp.sec, m.header.stamp.nanosec) in probe.sent_stamps
        assert not probe.snapshot('array_commands')  # default command_format: joint_state

    def test_state_layout_on_the_wire(self, running):
        probe, _ = running
        _, msg = probe.snapshot('states')[-1]
        fields, joints = state_layout.parse_labels(msg.layout)
        assert fields == state_layout.FIELDS and list(joints) == JOINTS
        assert [(d.size, d.stride) for d in msg.layout.dim] == [
            (len(fields), 2 * len(fields)), (2, 2)]
        states = probe.decoded_states()[-100:]
        t = np.array([s['t'][0] for s in states])
        assert np.all(np.diff(t) > 0)
        for s in states:
            np.testing.assert_array_equal(s['q'], ARM_Q)
            np.testing.assert_allclose(s['e'], s['qd'] - s['q'], atol=1e-12)
            assert np.all(np.abs(s['tau']) <= LIMIT)
            for name in state_layout.SCALAR_FIELDS:
                assert s[name][0] == s[name][1]
            assert s['period'][0] > 0 and s['compute'][0] > 0
        # The stamp row is the stamp of a JointState the arm sent.
        stamp = states[-1]['stamp'][0]
        assert min(abs(stamp - (a + b * 1e-9)) for a, b in probe.sent_stamps) < 1e-6

    def test_valid_gain_set_takes_effect(self, running):
        probe, _ = running
        k2 = probe.get_parameters(['k2'])['k2']
        results = probe.set_parameters({'k1': [0.3, 0.5]})
        assert results[0].successful, results[0].reason
        try:
            assert probe.get_parameters(['k1'])['k1'] == [0.3, 0.5]
            assert probe.wait_state(
                lambda s: np.allclose(_k1_seen(s, k2), [0.3, 0.5], rtol=1e-9, atol=0))
        finally:
            assert probe.set_parameters({'k1': [0.2, 0.4]})[0].successful
        assert probe.wait_state(
            lambda s: np.allclose(_k1_seen(s, k2), [0.2, 0.4], rtol=1e-9, atol=0))

    @pytest.mark.parametrize('name, value, phrase', [
        ('gamma1', 1.5, 'Parameter gamma1 out of range Min: 0.0, Max: 1.0'),  # rclpy's range
        ('gamma1', 1.0, "parameter 'gamma1' = 1.0 is out of range: must be in (0, 1)"),
        ('k1', [0.3], "parameter 'k1' = [0.3] has 1 values, expected 2 (one per joint)"),
        ('k1', [0.3, -0.1], "'k1' = [0.3, -0.1] is out of range: each value must be in (0, 10]"),
        ('mu2', [4.0, 12.0], 'must satisfy mu2 > mu1 > 0 per joint'),
        ('theta0', [0.3, 0.0], 'must satisfy 0 <= theta0 <= theta_max per joint'),
        ('velocity_cutoff_hz', 600.0, 'below the Nyquist frequency 500 Hz'),
        ('reference_period', [40.0, -1.0], "'reference_period' = [40.0, -1.0] is out of range"),
        ('k1', 'fast', "Wrong parameter type, expected 'Type.DOUBLE_ARRAY'"),
    ])
    def test_invalid_set_is_refused_with_the_rule_and_changes_nothing(self, running, name,
                                                                      value, phrase):
        probe, _ = running
        before = probe.get_parameters([name, 'k1', 'k2'])
        (result,) = probe.set_parameters({name: value})
        assert not result.successful
        assert phrase in result.reason
        assert probe.get_parameters([name, 'k1', 'k2']) == before
        time.sleep(0.05)
        np.testing.assert_allclose(_k1_seen(probe.latest_state(), before['k2']), before['k1'],
                                   rtol=1e-9)

    @pytest.mark.parametrize('name, value', [
        ('joint_names', ['a', 'b']), ('rate_hz', 500.0), ('eta', 0.003),
        ('controller_type', 'itsm'), ('command_format', 'float64_multi_array'),
    ])
    def test_read_only_parameters_refuse_changes(self, running, name, value):
        probe, _ = running
        before = probe.get_parameters([name])
        (result,) = probe.set_parameters({name: value})
        assert not result.successful
        assert result.reason == f'Trying to set a read-only parameter: {name}.'
        assert probe.get_parameters([name]) == before

    def test_set_parameters_judges_each_atomically_all_or_nothing(self, running):
        probe, _ = running
        old = probe.get_parameters(['mu1', 'mu2', 'k1'])
        new = {'mu1': [10.0, 13.0], 'mu2': [11.0, 14.0]}
        try:
            # SetParameters: one by one, each against the values in force. mu1 alone would
            # break mu2 > mu1; mu2 alone is fine.
            r_mu1, r_mu2 = probe.set_parameters(new)
            assert not r_mu1.successful and 'mu2 > mu1' in r_mu1.reason
            assert r_mu2.successful, r_mu2.reason
            assert probe.get_parameters(['mu1', 'mu2']) == {'mu1': old['mu1'],
                                                            'mu2': new['mu2']}
            assert probe.set_parameters({'mu2': old['mu2']})[0].successful
            # SetParametersAtomically: judged together.
            result = probe.set_parameters_atomically(new)
            assert result.successful, result.reason
            assert probe.get_parameters(['mu1', 'mu2']) == new
            # ... and all or nothing: one bad value refuses the whole set.
            result = probe.set_parameters_atomically({'k1': [0.3, 0.5], 'gamma1': 1.0})
            assert not result.successful and "'gamma1' = 1.0" in result.reason
            assert probe.get_parameters(['k1'])['k1'] == old['k1']
        finally:
            assert probe.set_parameters_atomically({'mu1': old['mu1'],
                                                    'mu2': old['mu2']}).successful
        assert probe.get_parameters(['mu1', 'mu2', 'k1']) == old

    def test_integer_values_are_taken_as_doubles(self, running):
        probe, _ = running
        (result,) = probe.set_parameters({'effort_limit': [30, 30]})
        assert result.successful, result.reason
        try:
            assert probe.get_parameters(['effort_limit'])['effort_limit'] == [30.0, 30.0]
            # The arm holds still, so the law pushes to the limit: the latest commands show
            # the new clip (older ones may still be in flight on a busy machine).
            def clipped_at_30():
                recent = [np.asarray(m.effort) for _, m in probe.snapshot('commands')[-50:]]
                return all(np.all(np.abs(e) <= 30.0) for e in recent)
            assert wait_until(clipped_at_30, 5.0)
            assert probe.wait_state(lambda s: np.all(np.abs(s['tau']) <= 30.0)
                                    and np.any(np.abs(s['tau_raw']) > 30.0))
        finally:
            assert probe.set_parameters({'effort_limit': [40.0, 40.0]})[0].successful

    def test_reference_override_and_reset(self, running):
        probe, _ = running
        # An AITSM theta that has moved away from theta0 = 0 (the arm holds still, so the
        # error grows and so does theta).
        assert wait_until(lambda: probe.latest_state()['theta'].min() > 0.05, 20.0)
        traj = JointTrajectory(joint_names=['joint2', 'joint1'],
                               points=[JointTrajectoryPoint(positions=[0.2, 0.1])])
        probe.ref_pub.publish(traj)
        assert wait_until(lambda: np.allclose(probe.latest_state()['qd'], [0.1, 0.2]), 5.0)
        s = probe.latest_state()
        np.testing.assert_array_equal(s['dqd'], [0.0, 0.0])
        np.testing.assert_array_equal(s['ddqd'], [0.0, 0.0])
        # Rejected references leave the override in force.
        for bad in (JointTrajectory(joint_names=['joint1'],
                                    points=[JointTrajectoryPoint(positions=[0.5])]),
                    JointTrajectory(joint_names=JOINTS,
                                    points=[JointTrajectoryPoint(positions=[math.nan, 0.0])]),
                    JointTrajectory(joint_names=JOINTS, points=[])):
            probe.ref_pub.publish(bad)
        time.sleep(0.3)
        np.testing.assert_array_equal(probe.latest_state()['qd'], [0.1, 0.2])
        assert 'rejected a reference JointTrajectory: missing joint' in running[1].log()

        t_before = probe.latest_state()['t'][0]
        mark = time.monotonic()
        res = probe.reset()
        assert res.success, res.message
        assert wait_until(lambda: any(s['t'][0] < t_before for s in
                                      probe.decoded_states(since=mark)), 5.0)
        after = [s for s in probe.decoded_states(since=mark) if s['t'][0] < t_before]
        first = min(after, key=lambda s: s['t'][0])
        assert first['t'][0] < 0.1  # reference time restarted
        # theta back at theta0 = 0, then one tick of the adaptive law (9)
        assert np.all(first['theta'] < 0.05)
        # TDE history restarted at the effort being applied
        np.testing.assert_array_equal(first['w_hat'], ARM_EFFORT)
        # the built-in sinusoid is back: qd(t) = A sin(2 pi t / 40) near t = 0
        np.testing.assert_allclose(first['qd'], 0.5235987755982988 * np.sin(
            2 * np.pi * first['t'] / 40.0), atol=1e-12)

    def test_describe_parameters(self, running):
        probe, _ = running
        d = probe.describe(['k1', 'gamma1', 'eta', 'joint_names', 'controller_type',
                            'reference_period', 'effort_limit'])
        assert d['k1'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert '[1/s]' in d['k1'].description and 'paper: [0.2, 0.4]' in d['k1'].description
        assert d['k1'].additional_constraints == ('2 values (one per joint) or one number for '
                                                   'every joint, each in (0, 10]')
        assert not d['k1'].read_only
        (rng,) = d['gamma1'].floating_point_range
        assert (rng.from_value, rng.to_value) == (0.0, 1.0)
        assert d['gamma1'].additional_constraints == 'in (0, 1)'
        for name in ('eta', 'joint_names', 'controller_type'):
            assert d[name].read_only, name
        assert d['controller_type'].additional_constraints.startswith('one of: aitsm, itsm')
        assert '[s]' in d['reference_period'].description
        assert 'not in the paper' in d['effort_limit'].description

    def test_bad_joint_states_never_reach_the_law(self, running):
        probe, ctl = running
        bad = [
            (['joint1'], [0.3]),                              # missing joint
            (JOINTS, [math.nan, 0.0]),                        # NaN
            (JOINTS, [0.0, math.inf]),                        # inf
            (JOINTS, [0.3]),                                  # length mismatch
            (['joint1', 'joint2', 'joint2'], [0.3, 0.3, 0.3]),  # duplicate
        ]
        bad_stamps = set()
        for _ in range(20):
            for names, pos in bad:
                bad_stamps.add(probe.send_bad(names, pos))
                time.sleep(0.002)
        time.sleep(0.3)
        stamps = {(m.header.stamp.sec, m.header.stamp.nanosec)
                  for _, m in probe.snapshot('commands')}
        assert not stamps & bad_stamps
        for s in probe.decoded_states()[-500:]:
            np.testing.assert_array_equal(s['q'], ARM_Q)
        assert 'dropped a JointState' in ctl.log()


# ============================================================ one controller per test
@pytest.mark.slow
def test_waits_for_a_valid_joint_state_before_publishing(rig):
    r = rig.start(arm=False)
    probe = r.probe
    time.sleep(1.0)
    # Bad messages do not start it either.
    for _ in range(50):
        probe.send_bad(['joint1'], [0.1])
        probe.send_bad(JOINTS, [math.nan, 0.1])
        time.sleep(0.004)
    time.sleep(0.5)
    assert not probe.snapshot('commands') and not probe.snapshot('states')
    res = probe.reset()
    assert not res.success and 'no valid joint_states' in res.message
    probe.arm_enabled = True
    assert wait_until(lambda: probe.snapshot('commands') and probe.snapshot('states'), 10.0)
    first = probe.decoded_states()[0]
    assert first['t'][0] < 0.05  # reference time starts at the first measurement
    assert np.all(first['theta'] < 0.01)  # aitsm theta0 = 0, then one tick of (9)
    # Bumpless start: the TDE history holds the effort the arm reports, so the first
    # command keeps the holding torque instead of dropping to about 0.
    np.testing.assert_array_equal(first['w_hat'], ARM_EFFORT)
    np.testing.assert_allclose(first['tau'], ARM_EFFORT, atol=0.1)
    np.testing.assert_allclose(probe.snapshot('commands')[0][1].effort, ARM_EFFORT, atol=0.1)
    assert 'dropped a JointState' in r.ctl.log()


@pytest.mark.slow
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_zero_effort_is_published_once_on_shutdown(rig, signum):
    r = rig.start()
    probe = r.probe
    assert wait_until(lambda: len(probe.snapshot('commands')) > 100, 10.0)
    assert not any(np.all(np.asarray(m.effort) == 0.0) for _, m in probe.snapshot('commands'))
    r.ctl.proc.send_signal(signum)
    assert r.ctl.proc.wait(15.0) == 0, r.ctl.log()
    time.sleep(0.3)
    efforts = [np.asarray(m.effort) for _, m in probe.snapshot('commands')]
    zeros = [e for e in efforts if np.all(e == 0.0)]
    assert len(zeros) == 1
    assert np.all(efforts[-1] == 0.0)
    assert 'published zero effort' in r.ctl.log()


@pytest.mark.slow
@pytest.mark.slow
def test_a_seven_joint_controller_comes_up_with_only_its_joint_names(rig, tmp_path):
    """Every default is valid for any number of joints; one number for a per-joint gain is
    that number on every joint, in the params file and in a live set."""
    import yaml

    names = [f'arm_joint{i}' for i in range(1, 8)]
    path = tmp_path / 'seven.yaml'
    path.write_text(yaml.safe_dump({'/**/controller': {'ros__parameters': {
        'joint_names': names, 'k1': 0.3}}}))
    r = rig.start(path, arm=False)
    r.probe.arm_names, r.probe.arm_q, r.probe.arm_effort = names, [0.1] * 7, [0.0] * 7
    r.probe.arm_enabled = True
    assert r.probe.wait_state(lambda s: len(s['q']) == 7 and np.all(s['q'] == 0.1), 10.0), \
        r.ctl.log()
    got = r.probe.get_parameters(['k1', 'alpha', 'beta', 'effort_limit'])
    assert got == {'k1': [0.3] * 7, 'alpha': [2.0] * 7, 'beta': [1.0] * 7,
                   'effort_limit': [40.0] * 7}
    (result,) = r.probe.set_parameters({'k1': 0.25})
    assert result.successful, result.reason
    assert r.probe.get_parameters(['k1'])['k1'] == [0.25] * 7
    k2 = r.probe.get_parameters(['k2'])['k2']
    assert r.probe.wait_state(lambda s: np.allclose(_k1_seen(s, k2), 0.25, rtol=1e-9, atol=0))
    assert np.all(np.isfinite(r.probe.latest_state()['tau']))


@pytest.mark.slow
@pytest.mark.parametrize('kind', ['pid', 'tdc'])
def test_pid_and_tdc_run_with_their_params_files_and_live_gains(rig, kind):
    r = rig.start(f'{kind}.yaml')
    assert r.probe.wait_state(lambda s: np.all(np.abs(s['tau']) > 0), 10.0), r.ctl.log()
    gain = {'pid': 'p', 'tdc': 'kp'}[kind]
    before = r.probe.get_parameters([gain])[gain]
    (result,) = r.probe.set_parameters({gain: [2 * before[0], before[1]]})
    assert result.successful, result.reason
    (result,) = r.probe.set_parameters({gain: [-1.0, before[1]]})
    assert not result.successful and f"'{gain}' = [-1.0" in result.reason
    desc = r.probe.describe([gain])[gain]
    assert 'each in [0,' in desc.additional_constraints
    assert r.probe.get_parameters(['controller_type'])['controller_type'] == kind


def test_itsm_runs_with_its_params_file(rig):
    probe = rig.start('itsm.yaml').probe
    assert wait_until(lambda: len(probe.snapshot('states')) > 20, 10.0)
    first = probe.decoded_states()[0]
    # Controller 2: theta starts at theta0 = (4, 3) and only grows; k_hat is the constant k1.
    assert np.all(first['theta'] >= [4.0, 3.0]) and np.all(first['theta'] < [4.1, 3.1])
    states = probe.decoded_states()
    for s in states:
        np.testing.assert_array_equal(s['k_hat'], [0.2, 0.4])
        np.testing.assert_allclose(s['rho3_hat'], 0.5 * (1.0 + s['theta']), rtol=1e-12)
    theta = np.array([s['theta'] for s in states])
    assert np.all(np.diff(theta, axis=0) >= 0.0)
    for _, m in probe.snapshot('commands'):
        e = np.asarray(m.effort)
        assert np.all(np.isfinite(e)) and np.all(np.abs(e) <= LIMIT)
    params = probe.get_parameters(['controller_type', 'mu', 'theta0'])
    assert params == {'controller_type': 'itsm', 'mu': [0.02, 0.1], 'theta0': [4.0, 3.0]}
    assert probe.set_parameters({'k1': [0.3, 0.5]})[0].successful
    assert probe.wait_state(lambda s: np.array_equal(s['k_hat'], [0.3, 0.5]))
    (res,) = probe.set_parameters({'mu1': [1.0, 1.0]})  # an aitsm gain: not declared here
    assert not res.successful


@pytest.mark.slow
def test_float64_multi_array_command_format(rig):
    # Also: an integer on the command line (rate_hz:=1000) is taken as a double, and an
    # unknown parameter is reported.
    r = rig.start(extra_args=('-p', 'command_format:=float64_multi_array',
                              '-p', 'rate_hz:=1000', '-p', 'k_1:=0.3'))
    probe = r.probe
    assert wait_until(lambda: len(probe.snapshot('array_commands')) > 100, 10.0), r.ctl.log()
    for _, m in probe.snapshot('array_commands'):
        e = np.asarray(m.data)
        assert e.shape == (2,) and np.all(np.isfinite(e)) and np.all(np.abs(e) <= LIMIT)
    assert not probe.snapshot('commands')
    assert probe.get_parameters(['rate_hz', 'command_format']) == {
        'rate_hz': 1000.0, 'command_format': 'float64_multi_array'}
    assert "ignoring parameter(s) 'k_1'" in r.ctl.log()
    # The zero on shutdown goes to the same topic.
    r.ctl.interrupt()
    assert r.ctl.proc.wait(15.0) == 0
    time.sleep(0.3)
    assert np.all(np.asarray(probe.snapshot('array_commands')[-1][1].data) == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize('args, phrase', [
    (('-p', 'gamma1:=1.2'), "parameter 'gamma1' = 1.2 is out of range: must be in (0, 1)"),
    (('-p', 'controller_type:=lqr'), "parameter 'controller_type' = 'lqr': expected one of"),
    (('-p', 'k1:=[0.1]'), "parameter 'k1' = [0.1] has 1 values, expected 2"),
    (('-p', 'rate_hz:=300.0'), "parameter 'eta' = 0.002 is out of range: must be a positive "
     'whole multiple of the sample period'),
    (('-p', 'k1:=fast'), "parameter 'k1': Trying to set parameter 'k1' to 'fast'"),
    (('-p', 'thread_priority:=100'), "parameter 'thread_priority' = 100 is out of range: must "
     'be in [0, 99] [-]'),
    (('-p', 'cpu_affinity:=[0, 4096]'), "parameter 'cpu_affinity' = [0, 4096] is out of "
     'range: core(s) [4096] not among the cores this process may run on'),
])
def test_invalid_startup_parameters_exit_with_the_rule(tmp_path, args, phrase):
    ctl = ControllerProcess(domain_ids(1)[0], tmp_path / 'controller.log', 'aitsm.yaml', args)
    try:
        code = ctl.proc.wait(START_TIMEOUT)
    finally:
        ctl.stop()
    assert code == 1, ctl.log()
    assert 'invalid parameters: ' + phrase in ctl.log()


@pytest.mark.slow
def test_a_params_file_that_matches_no_node_is_reported(tmp_path):
    # A plain 'controller:' key does not match /<ns>/controller: ROS ignores the whole file.
    plain = tmp_path / 'plain.yaml'
    plain.write_text((CONFIG / 'itsm.yaml').read_text().replace('/**/controller:',
                                                                 'controller:'))
    ctl = ControllerProcess(domain_ids(1)[0], tmp_path / 'controller.log', plain,
                            namespace=_namespace())
    try:
        assert wait_until(lambda: 'waiting for' in ctl.log(), START_TIMEOUT), ctl.log()
    finally:
        assert ctl.stop() == 0
    assert 'no entry of the params file applies to node /t' in ctl.log()
    assert "running with the paper's defaults" in ctl.log()


def _fifo_allowed(priority):
    """Whether a thread of this process may take SCHED_FIFO ``priority`` (tried on a thread
    of its own, which ends)."""
    out = []
    t = threading.Thread(target=lambda: out.append(realtime.configure_sched_fifo(priority)))
    t.start()
    t.join()
    return out[0].status == realtime.APPLIED


def _thread_settings(pid):
    """``{tid: (name, policy, priority, cores)}`` of every thread of process ``pid``."""
    out = {}
    for entry in os.listdir(f'/proc/{pid}/task'):
        tid = int(entry)
        name = Path(f'/proc/{pid}/task/{entry}/comm').read_text().strip()
        out[tid] = (name, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                    os.sched_getaffinity(tid))
    return out


@pytest.mark.slow
def test_realtime_settings_apply_to_the_spinning_thread(rig):
    """thread_priority, lock_memory and cpu_affinity reach the main thread (the one that
    spins and ticks), not the middleware's threads; diagnostics says what is in force. Where
    this process may not use SCHED_FIFO, the node says so and runs on."""
    cores = os.sched_getaffinity(0)   # what the controller inherits
    core = max(cores)
    privileged = _fifo_allowed(10)
    r = rig.start(extra_args=('-p', 'thread_priority:=10', '-p', 'lock_memory:=true',
                              '-p', f'cpu_affinity:=[{core}]'))
    probe, pid = r.probe, r.ctl.proc.pid
    assert wait_until(lambda: len(probe.snapshot('commands')) > 100, 10.0), r.ctl.log()
    assert wait_until(lambda: any(int(v['ticks_total']) > 0 for _, _, v in probe.loop_timing()),
                      10.0), r.ctl.log()
    level, message, values = next(t for t in reversed(probe.loop_timing())
                                  if int(t[2]['ticks_total']) > 0)
    threads = _thread_settings(pid)
    main = threads[pid]
    middleware = [t for t in threads.values() if t[0].startswith('dds.')]
    assert middleware, threads
    for name, policy, _, their_cores in middleware:   # created with the node: as they were
        assert policy == os.SCHED_OTHER, name
        assert their_cores == cores, name
    assert main[3] == {core}
    assert values['cpu_affinity_applied'] == f'[{core}]'
    locked_kib = int(next(line.split()[1] for line in
                          Path(f'/proc/{pid}/status').read_text().splitlines()
                          if line.startswith('VmLck:')))
    log = r.ctl.log()
    if privileged:
        assert main[1:3] == (os.SCHED_FIFO, 10)
        assert values['thread_priority_applied'] == 'SCHED_FIFO 10'
        assert values['lock_memory_applied'].startswith('locked, ')
        assert locked_kib > 0
        assert 'real-time settings: thread_priority SCHED_FIFO 10, lock_memory locked, ' in log
        assert 'refused' not in message
    else:   # refused by the OS: a warning that names the fix, and the loop runs
        assert main[1] == os.SCHED_OTHER
        assert values['thread_priority_applied'].startswith('refused: ')
        assert level == DiagnosticStatus.WARN
        assert message.endswith('real-time settings refused by the OS: thread_priority')
        assert 'thread_priority 10 refused' in log and 'limits.conf' in log
