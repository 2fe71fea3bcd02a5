"""The recorder node end to end: a real recorder process, real DDS, real bags read back.

Each test runs ``python -m aitsm_control.nodes.recorder`` in a subprocess on a ROS domain of
its own, publishes from this process, stops the recorder with a signal and reads the bag with
``rosbags`` and with ``aitsm_control.recording.bag_io``.
"""

import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.nodes import recorder as recorder_node
from aitsm_control.nodes import recorder_parameters
from aitsm_control.recording import bag_io
from aitsm_control.trials.processes import RunProcesses

REPO = Path(__file__).resolve().parents[1]

# Publishers keep every message until the recorder has acknowledged it.
DEEP_RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=30000, reliability=ReliabilityPolicy.RELIABLE
)
# Generous: process start-up and DDS discovery on a loaded machine.
STARTUP_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 60.0


# ------------------------------------------------------------------------------ helpers
@pytest.fixture
def ros_context(domain):
    """An rclpy context on the test's domain, shut down afterwards."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    yield context
    context.try_shutdown()


class RecorderProcess:
    """``python -m aitsm_control.nodes.recorder`` (started by :class:`RunProcesses`), with
    its output read back from its log."""

    def __init__(self, domain, args, log_dir, cwd=None):
        args = [str(a) for a in args]
        split = args.index('--ros-args') if '--ros-args' in args else len(args)
        procs = RunProcesses('', domain, log_dir, cwd=cwd)
        self._node = procs.start(f'recorder-{time.monotonic_ns()}',
                                 'aitsm_control.nodes.recorder', args[split + 1:], args[:split])
        self.process = self._node.popen

    @property
    def output(self):
        return self._node.text()

    def wait_for(self, text, timeout=STARTUP_TIMEOUT_S):
        """Wait until a line containing ``text`` was printed."""
        if self._node.wait_for(text, timeout):
            return
        if self.process.poll() is not None:
            pytest.fail(f'recorder exited ({self.process.returncode}):\n{self.output}')
        pytest.fail(f'recorder never printed {text!r}:\n{self.output}')

    def stop(self, signal_number=signal.SIGINT):
        """Send a signal and wait for the exit; return the exit code."""
        self.process.send_signal(signal_number)
        return self.wait()

    def wait(self, timeout=STOP_TIMEOUT_S):
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            pytest.fail(f'recorder did not exit within {timeout} s:\n{self.output}')

    def kill(self):
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def summary_counts(self):
        """{topic: (written, received)} from the shutdown summary."""
        pattern = re.compile(r'^\s+(/\S+)\s+(\d+) written of\s+(\d+) received', re.MULTILINE)
        return {m[1]: (int(m[2]), int(m[3])) for m in pattern.finditer(self.output)}


@pytest.fixture
def start_recorder(domain, tmp_path_factory):
    """Start recorder processes; kill any still running at the end of the test."""
    started = []
    log_dir = tmp_path_factory.mktemp('recorder_logs')   # not in the test's output directory

    def start(*args, cwd=None):
        recorder = RecorderProcess(domain, args, log_dir, cwd=cwd)
        started.append(recorder)
        return recorder

    yield start
    for recorder in started:
        recorder.kill()


def wait_for_subscribers(publishers, recorder, timeout=STARTUP_TIMEOUT_S):
    """Wait until the recorder subscribed to each publisher's topic."""
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() > 0 for p in publishers):
        if recorder.process.poll() is not None:
            pytest.fail(f'recorder exited ({recorder.process.returncode}):\n{recorder.output}')
        if time.monotonic() > deadline:
            pytest.fail(f'recorder did not subscribe within {timeout} s:\n{recorder.output}')
        time.sleep(0.02)


def wait_acked(publishers):
    for publisher in publishers:
        assert publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=30))


def joint_state(i):
    msg = JointState()
    msg.header.stamp = TimeMsg(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
    msg.header.frame_id = 'base'
    msg.name = ['joint1', 'joint2']
    msg.position = [float(i), -0.5 * i]
    msg.velocity = [0.25 * i, 1e-3 * i]
    msg.effort = [float(i % 7), -float(i % 11)]
    return msg


def state_array(i):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='joint', size=2, stride=8)]
    msg.data = [float(i)] + [0.1 * k + i for k in range(7)]
    return msg


def trajectory(i):
    msg = JointTrajectory()
    msg.header.frame_id = f'trajectory{i}'
    msg.joint_names = ['joint1', 'joint2']
    msg.points = [
        JointTrajectoryPoint(
            positions=[0.1 * i, 0.2 * k],
            velocities=[0.0, 1.0],
            accelerations=[2.0, -2.0],
            time_from_start=DurationMsg(sec=k, nanosec=500),
        )
        for k in range(3)
    ]
    return msg


def parameter_event(i):
    return ParameterEvent(
        stamp=TimeMsg(sec=i, nanosec=0),
        node='/trial_test_source',
        new_parameters=[
            Parameter(
                name=f'gain{i}',
                value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5 * i),
            )
        ],
    )


def publish_paced(publishers_and_factories, count, rate_hz=1000.0):
    """Publish message i of every stream at i / rate_hz (catching up when late)."""
    start = time.perf_counter()
    for i in range(count):
        for publisher, factory in publishers_and_factories:
            publisher.publish(factory(i))
        delay = start + (i + 1) / rate_hz - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    return time.perf_counter() - start


def raw_messages(bag_dir, topic):
    """Timestamps and raw CDR bytes of a topic, read with rosbags directly."""
    with Reader(bag_dir) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [(t, bytes(data)) for _, t, data in reader.messages(connections=connections)]


def assert_decodes_to(recorded, expected):
    """Recorded (timestamp, bytes) pairs decode to the expected rclpy messages, in order."""
    assert len(recorded) == len(expected)
    message_type = type(expected[0])
    for i, ((_, data), message) in enumerate(zip(recorded, expected, strict=True)):
        assert deserialize_message(data, message_type) == message, f'message {i}'


def assert_joint_states_equal(recorded, published):
    assert recorded.header.stamp.sec == published.header.stamp.sec
    assert recorded.header.stamp.nanosec == published.header.stamp.nanosec
    assert recorded.header.frame_id == published.header.frame_id
    assert list(recorded.name) == list(published.name)
    assert list(recorded.position) == list(published.position)
    assert list(recorded.velocity) == list(published.velocity)
    assert list(recorded.effort) == list(published.effort)


# -------------------------------------------------------------------------------- tests
@pytest.mark.slow
def test_every_message_is_recorded_with_its_content_in_order(
    tmp_path, ros_context, start_recorder
):
    bag_dir = tmp_path / 'trial'
    recorder = start_recorder('--ros-args', '-p', f'output:={bag_dir}')
    node = Node('trial_test_source', context=ros_context)
    states = node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE)
    internals = node.create_publisher(Float64MultiArray, 'controller/state', DEEP_RELIABLE)
    references = node.create_publisher(JointTrajectory, 'controller/reference', DEEP_RELIABLE)
    events = node.create_publisher(ParameterEvent, '/parameter_events', DEEP_RELIABLE)
    publishers = [states, internals, references, events]
    wait_for_subscribers(publishers, recorder)

    count = 3000
    elapsed = publish_paced([(states, joint_state), (internals, state_array)], count)
    for i in range(4):
        references.publish(trajectory(i))
    for i in range(3):
        events.publish(parameter_event(i))
    wait_acked(publishers)
    assert recorder.stop() == 0, recorder.output
    assert 'none lost' in recorder.output
    print(f'published {count} x 2 in {elapsed:.2f} s; {recorder.summary_counts()}')

    # The metadata is what ros2 bag record writes.
    with Reader(bag_dir) as reader:
        topics = {c.topic: c for c in reader.connections}
        for topic in ['/joint_states', '/controller/state']:
            connection = topics[topic]
            assert connection.ext.serialization_format == 'cdr'
            offered = connection.ext.offered_qos_profiles
            assert [q.reliability.name for q in offered] == ['RELIABLE']
            info = node.get_publishers_info_by_topic(topic)
            assert connection.digest == str(info[0].topic_type_hash)
    metadata = (bag_dir / 'metadata.yaml').read_text()
    assert 'version: 9' in metadata
    assert 'storage_identifier: mcap' in metadata

    # The recorded bytes decode (with rclpy) to exactly what was published, in order, with
    # receive times increasing. (Bytes are not compared: CDR alignment padding is arbitrary.)
    for topic, factory, n in [
        ('/joint_states', joint_state, count),
        ('/controller/state', state_array, count),
        ('/controller/reference', trajectory, 4),
    ]:
        recorded = raw_messages(bag_dir, topic)
        assert len(recorded) == n, topic
        assert_decodes_to(recorded, [factory(i) for i in range(n)])
        stamps = [t for t, _ in recorded]
        assert stamps == sorted(stamps)

    # And field by field through bag_io.
    summary = bag_io.list_topics(bag_dir)
    assert summary['/joint_states'].message_count == count
    assert summary['/joint_states'].msgtype == 'sensor_msgs/msg/JointState'
    assert summary['/controller/reference'].message_count == 4
    with bag_io.open_bag(bag_dir) as bag:
        for i, (_, msg) in enumerate(bag.messages('/joint_states')):
            assert_joint_states_equal(msg, joint_state(i))
        for i, (_, msg) in enumerate(bag.messages('/controller/state')):
            assert msg.data.tolist() == state_array(i).data.tolist()
            assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [('joint', 2, 8)]
        for i, (_, msg) in enumerate(bag.messages('/controller/reference')):
            expected = trajectory(i)
            assert msg.header.frame_id == expected.header.frame_id
            assert list(msg.joint_names) == list(expected.joint_names)
            for point, expected_point in zip(msg.points, expected.points, strict=True):
                assert point.positions.tolist() == list(expected_point.positions)
                assert point.accelerations.tolist() == list(expected_point.accelerations)
                assert point.time_from_start.sec == expected_point.time_from_start.sec
                assert point.time_from_start.nanosec == 500
        ours = [m for _, m in bag.messages('/parameter_events') if m.node == '/trial_test_source']
        assert [(e.stamp.sec, e.new_parameters[0].name) for e in ours] == [
            (i, f'gain{i}') for i in range(3)
        ]
        assert [e.new_parameters[0].value.double_value for e in ours] == [0.0, 0.5, 1.0]
    # Its own summary agrees with the bag.
    assert recorder.summary_counts()['/joint_states'] == (count, count)
    assert recorder.summary_counts()['/controller/state'] == (count, count)
    node.destroy_node()


@pytest.mark.slow
def test_sigterm_mid_recording_leaves_a_readable_bag_with_all_received(
    tmp_path, ros_context, start_recorder
):
    bag_dir = tmp_path / 'terminated'
    recorder = start_recorder(bag_dir)
    node = Node('trial_test_source', context=ros_context)
    states = node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE)
    wait_for_subscribers([states], recorder)

    published = 0
    start = time.perf_counter()
    while published < 1500:  # 1.5 s at 1 kHz, then SIGTERM while still publishing
        states.publish(joint_state(published))
        published += 1
        delay = start + published / 1000.0 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    recorder.process.send_signal(signal.SIGTERM)
    while recorder.process.poll() is None and published < 20000:
        states.publish(joint_state(published))
        published += 1
        time.sleep(0.001)
    assert recorder.wait() == 0, recorder.output

    assert (bag_dir / 'metadata.yaml').is_file()
    written, received = recorder.summary_counts()['/joint_states']
    assert written == received
    recorded = raw_messages(bag_dir, '/joint_states')
    # Everything received is in the bag: an unbroken prefix of what was published.
    assert 1500 <= len(recorded) == written <= published
    assert_decodes_to(recorded, [joint_state(i) for i in range(written)])
    node.destroy_node()


def test_existing_output_is_refused_and_left_untouched(tmp_path, domain, start_recorder):
    bag_dir = tmp_path / 'previous_trial'
    bag_dir.mkdir()
    kept = bag_dir / 'metadata.yaml'
    kept.write_text('an earlier recording\n')
    before = sorted((p.name, p.stat().st_mtime_ns, p.read_bytes()) for p in bag_dir.iterdir())

    for args in (['--ros-args', '-p', f'output:={bag_dir}'], [bag_dir]):
        recorder = start_recorder(*args)
        assert recorder.wait() == 2, recorder.output
        assert 'already exists' in recorder.output
        assert str(bag_dir) in recorder.output
        assert 'Traceback' not in recorder.output
        after = sorted((p.name, p.stat().st_mtime_ns, p.read_bytes()) for p in bag_dir.iterdir())
        assert after == before


def test_default_output_is_a_dated_bag_in_the_working_directory(tmp_path, start_recorder):
    # An unknown parameter (a typo) is warned about, naming the known ones, and ignored.
    recorder = start_recorder('--ros-args', '-p', "controller_node:=''", '-p', 'drain_idle:=0.5',
                              cwd=tmp_path)
    recorder.wait_for('recording to rosbag2_')
    assert recorder.stop() == 0, recorder.output
    assert "ignoring parameter(s) 'drain_idle': unknown to the recorder; its parameters " \
        'are: ' in recorder.output and 'drain_idle_s' in recorder.output
    (bag_dir,) = tmp_path.iterdir()
    assert re.fullmatch(r'rosbag2_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d', bag_dir.name)
    assert (bag_dir / 'metadata.yaml').is_file()
    assert 'none lost' in recorder.output
    assert 'no parameter snapshot' not in recorder.output  # none was asked for
    with bag_io.open_bag(bag_dir) as bag:
        assert bag.message_count == sum(t.message_count for t in bag.topics.values())


def test_unwritable_output_gives_a_clear_error(tmp_path, domain, start_recorder):
    not_a_directory = tmp_path / 'a_file'
    not_a_directory.write_text('')
    recorder = start_recorder(not_a_directory / 'bag')
    assert recorder.wait() == 1, recorder.output
    assert 'cannot create bag directory' in recorder.output
    assert 'Not a directory' in recorder.output
    assert 'Traceback' not in recorder.output


def test_usage_errors_exit_2_without_traceback(tmp_path, domain, start_recorder):
    conflicting = start_recorder(tmp_path / 'a', '--ros-args', '-p', f'output:={tmp_path}/b')
    bad_topics = start_recorder(tmp_path / 'c', '--ros-args', '-p', 'topics:=joint_states')
    bad_ros_args = start_recorder(tmp_path / 'd', '--ros-args', '-p', 'controller_node:=')
    bad_drain = start_recorder(tmp_path / 'e', '--ros-args', '-p', 'drain_idle_s:=0.0')
    assert bad_ros_args.wait() == 2
    assert 'invalid ROS arguments' in bad_ros_args.output
    assert conflicting.wait() == 2
    assert 'two outputs given' in conflicting.output
    assert bad_topics.wait() == 2
    assert "expecting type 'STRING_ARRAY'" in bad_topics.output
    assert '(a list: -p "topics:=[joint_states, /clock]")' in bad_topics.output
    assert bad_drain.wait() == 2
    assert "parameter 'drain_idle_s' = 0.0 is out of range: must be > 0 [s]" in bad_drain.output
    for recorder in (conflicting, bad_topics, bad_ros_args, bad_drain):
        assert 'Traceback' not in recorder.output
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_publisher_starting_after_the_recorder_is_recorded(
    tmp_path, ros_context, start_recorder
):
    bag_dir = tmp_path / 'late'
    recorder = start_recorder(bag_dir)
    node = Node('trial_test_source', context=ros_context)
    states = node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE)
    wait_for_subscribers([states], recorder)
    for i in range(100):
        states.publish(joint_state(i))
    time.sleep(1.0)  # several discovery periods with only joint_states on the graph

    references = node.create_publisher(JointTrajectory, 'controller/reference', DEEP_RELIABLE)
    # A best-effort publisher (sensor data QoS) needs a best-effort subscription.
    diagnostics = node.create_publisher(DiagnosticArray, 'diagnostics', qos_profile_sensor_data)
    wait_for_subscribers([references, diagnostics], recorder)
    for i in range(5):
        references.publish(trajectory(i))
        diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(name=f'arm{i}')]))
        time.sleep(0.01)
    wait_acked([states, references])
    time.sleep(0.5)  # best effort has no acknowledgements to wait for
    assert recorder.stop() == 0, recorder.output

    topics = bag_io.list_topics(bag_dir)
    assert topics['/joint_states'].message_count == 100
    assert topics['/controller/reference'].message_count == 5
    names = [m.status[0].name for _, m in bag_io.read_messages(bag_dir, '/diagnostics')]
    assert names == [f'arm{i}' for i in range(5)]
    with Reader(bag_dir) as reader:
        offered = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert [q.reliability.name for q in offered['/diagnostics']] == ['BEST_EFFORT']
    frames = [m.header.frame_id for _, m in bag_io.read_messages(bag_dir, '/controller/reference')]
    assert frames == [f'trajectory{i}' for i in range(5)]
    assert 'no publisher seen, not recorded: /joint_commands' in recorder.output
    assert 'no parameter snapshot: no node /controller answered' in recorder.output
    node.destroy_node()


@pytest.mark.slow
def test_controller_parameters_snapshot_and_changes(tmp_path, ros_context, start_recorder):
    bag_dir = tmp_path / 'parameters'
    # The recorder starts first: it must keep asking until the controller is up.
    recorder = start_recorder(bag_dir)
    recorder.wait_for('will be recorded when it answers')
    time.sleep(0.5)

    controller = Node('controller', context=ros_context)
    controller.declare_parameter('kind', 'aitsm')
    controller.declare_parameter('alpha', [2.0, 2.0])
    controller.declare_parameter('gamma1', 0.8)
    controller.declare_parameter('delay_ticks', 2)
    controller.declare_parameter('enabled', True)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(controller)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        recorder.wait_for('parameter values of /controller')

        # Change one as `ros2 param set /controller gamma1 0.7` does.
        tool = Node('param_tool', context=ros_context)
        executor.add_node(tool)
        client = tool.create_client(SetParameters, '/controller/set_parameters')
        assert client.wait_for_service(timeout_sec=30)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.7)
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name='gamma1', value=value)])
        )
        deadline = time.monotonic() + 30
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert future.done() and future.result().results[0].successful
        time.sleep(1.0)  # let the parameter event reach the recorder
        assert recorder.stop() == 0, recorder.output
    finally:
        executor.shutdown()
        spinner.join(5)

    history = bag_io.parameter_history(bag_dir)
    initial = {c.name: c.value for c in history if c.kind == 'initial'}
    assert initial['kind'] == 'aitsm'
    assert initial['alpha'] == [2.0, 2.0]
    assert initial['gamma1'] == 0.8
    assert initial['delay_ticks'] == 2
    assert initial['enabled'] is True
    assert 'use_sim_time' in initial
    snapshot_time = next(c.timestamp for c in history if c.kind == 'initial')

    changes = [c for c in history if c.kind == 'changed']
    assert [(c.name, c.value) for c in changes] == [('gamma1', 0.7)]
    assert changes[0].timestamp > snapshot_time
    assert all(c.node == '/controller' for c in history)

    assert bag_io.parameters_at(bag_dir, snapshot_time)['gamma1'] == 0.8
    assert bag_io.parameters_at(bag_dir, changes[0].timestamp - 1)['gamma1'] == 0.8
    assert bag_io.parameters_at(bag_dir)['gamma1'] == 0.7
    assert bag_io.parameters_at(bag_dir)['alpha'] == [2.0, 2.0]

    # The snapshot is an ordinary ParameterEvent message any bag tool can read.
    topics = bag_io.list_topics(bag_dir)
    assert topics['/recorder/initial_parameters'].msgtype == 'rcl_interfaces/msg/ParameterEvent'
    assert topics['/recorder/initial_parameters'].message_count == 1


@pytest.mark.slow
def test_receive_times_follow_sim_time(tmp_path, ros_context, start_recorder):
    bag_dir = tmp_path / 'sim_time'
    recorder = start_recorder(bag_dir, '--ros-args', '-p', 'use_sim_time:=true')
    node = Node('trial_test_source', context=ros_context)
    clock = node.create_publisher(Clock, '/clock', DEEP_RELIABLE)
    sim_now = Clock(clock=TimeMsg(sec=1000, nanosec=0))
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    # Two subscribers to /clock: the recorder's clock and its recording of the topic.
    while clock.get_subscription_count() < 2:
        assert time.monotonic() < deadline, recorder.output
        clock.publish(sim_now)
        time.sleep(0.01)
    for _ in range(100):  # 1 s: the recorder's clock is now at 1000 s, and stays there
        clock.publish(sim_now)
        time.sleep(0.01)
    # A topic appearing while simulation time stands still is still discovered.
    states = node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE)
    wait_for_subscribers([states], recorder)
    for i in range(10):
        states.publish(joint_state(i))
    wait_acked([clock, states])
    assert recorder.stop() == 0, recorder.output

    stamps = [t for t, _ in raw_messages(bag_dir, '/joint_states')]
    assert stamps == [1000 * 1_000_000_000] * 10
    assert bag_io.list_topics(bag_dir)['/clock'].message_count >= 100


@pytest.mark.slow
def test_twenty_seconds_at_1khz_on_three_topics_loses_nothing(
    tmp_path, ros_context, start_recorder
):
    bag_dir = tmp_path / 'long'
    recorder = start_recorder(bag_dir)
    node = Node('trial_test_source', context=ros_context)
    streams = [
        (node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE), joint_state),
        (node.create_publisher(JointState, 'joint_commands', DEEP_RELIABLE), joint_state),
        (node.create_publisher(Float64MultiArray, 'controller/state', DEEP_RELIABLE), state_array),
    ]
    publishers = [p for p, _ in streams]
    wait_for_subscribers(publishers, recorder)

    count = 20000
    cpu_before = _process_cpu_seconds(recorder.process.pid)
    elapsed = publish_paced(streams, count)
    wait_acked(publishers)
    cpu = _process_cpu_seconds(recorder.process.pid) - cpu_before
    assert recorder.stop() == 0, recorder.output

    counts = recorder.summary_counts()
    backlog = re.search(r'peak writer backlog: (\d+)', recorder.output)[1]
    print(
        f'\n{3 * count} messages in {elapsed:.1f} s '
        f'({3 * count / elapsed:.0f} msg/s); recorder CPU {cpu:.1f} s '
        f'({1e6 * cpu / (3 * count):.0f} us/msg); peak writer backlog {backlog}; {counts}'
    )
    for topic, factory in [
        ('/joint_states', joint_state),
        ('/joint_commands', joint_state),
        ('/controller/state', state_array),
    ]:
        assert counts[topic] == (count, count)
        recorded = raw_messages(bag_dir, topic)
        assert len(recorded) == count
        assert_decodes_to(recorded, [factory(i) for i in range(count)])
    node.destroy_node()


@pytest.mark.slow
def test_messages_a_shallow_publisher_drops_are_counted_and_fail_the_run(
    tmp_path, ros_context, start_recorder
):
    bag_dir = tmp_path / 'lossy'
    recorder = start_recorder(bag_dir)
    node = Node('trial_test_source', context=ros_context)
    # KEEP_LAST 10, published as fast as possible: the publisher overwrites messages the
    # recorder has not acknowledged yet. They are gone, and the recorder must say so.
    shallow = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
    )
    states = node.create_publisher(JointState, 'joint_states', shallow)
    wait_for_subscribers([states], recorder)
    count = 20000
    for i in range(count):
        states.publish(joint_state(i))
    wait_acked([states])
    assert recorder.stop() == 1, recorder.output

    lost = int(re.search(r'/joint_states .* LOST BEFORE RECEPTION: (\d+)', recorder.output)[1])
    written, received = recorder.summary_counts()['/joint_states']
    print(f'\n{count} published, {written} written, {lost} reported lost')
    assert written == received
    assert lost > 0
    assert written + lost == count
    assert 'LOST 0 received but not written' in recorder.output
    # What did arrive is in the bag, in order, and complete (the bag closed normally).
    recorded = raw_messages(bag_dir, '/joint_states')
    assert len(recorded) == written
    positions = [deserialize_message(d, JointState).position[0] for _, d in recorded]
    assert positions == sorted(positions)
    node.destroy_node()


@pytest.mark.slow
def test_in_batches_five_seconds_on_three_topics_lose_nothing_and_keep_the_order(
    tmp_path, ros_context, start_recorder
):
    # take_period_s: the recorder sleeps between batches (what trial --mode lockstep sets);
    # every message must still be written, in order, and the summary must agree.
    bag_dir = tmp_path / 'batched'
    recorder = start_recorder(bag_dir, '--ros-args', '-p', 'take_period_s:=0.02',
                              '-p', 'executor:=events')
    node = Node('trial_test_source', context=ros_context)
    streams = [
        (node.create_publisher(JointState, 'joint_states', DEEP_RELIABLE), joint_state),
        (node.create_publisher(JointState, 'joint_commands', DEEP_RELIABLE), joint_state),
        (node.create_publisher(Float64MultiArray, 'controller/state', DEEP_RELIABLE), state_array),
    ]
    publishers = [p for p, _ in streams]
    wait_for_subscribers(publishers, recorder)
    count = 5000
    cpu_before = _process_cpu_seconds(recorder.process.pid)
    publish_paced(streams, count)
    wait_acked(publishers)
    cpu = _process_cpu_seconds(recorder.process.pid) - cpu_before
    assert recorder.stop() == 0, recorder.output
    print(f'\nin batches: recorder CPU {1e6 * cpu / (3 * count):.0f} us/msg')
    counts = recorder.summary_counts()
    for topic, factory in [('/joint_states', joint_state), ('/joint_commands', joint_state),
                           ('/controller/state', state_array)]:
        assert counts[topic] == (count, count), topic
        recorded = raw_messages(bag_dir, topic)
        assert_decodes_to(recorded, [factory(i) for i in range(count)])
        stamps = [t for t, _ in recorded]
        assert stamps == sorted(stamps)
    node.destroy_node()


def test_the_writer_writes_batches_and_single_messages_in_queue_order(tmp_path):
    from aitsm_control.recording.bag_writer import BagWriterThread
    from aitsm_control.recording.message_types import message_definition

    class Log:
        def error(self, text):
            raise AssertionError(text)

    writer = BagWriterThread(tmp_path / 'b', Log())
    writer.start()
    msgdef, rihs01 = message_definition('std_msgs/msg/Float64MultiArray')
    index = writer.add_topic('/a', 'std_msgs/msg/Float64MultiArray', msgdef, rihs01, [])
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    messages = [bytes(store.serialize_cdr(types['std_msgs/msg/Float64MultiArray'](
        layout=types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
        data=np.array([float(i)])), 'std_msgs/msg/Float64MultiArray')) for i in range(7)]
    writer.put((index, 0, messages[0]))
    writer.put_batch([(index, i, messages[i]) for i in range(1, 5)])
    writer.put_batch([])
    writer.put((index, 5, messages[5]))
    writer.put_batch([(index, 6, messages[6])])
    writer.stop()
    assert writer.closed and writer.error is None and writer.written == [7]
    assert writer.peak_backlog >= 4
    with bag_io.open_bag(tmp_path / 'b') as bag:
        assert [(t, m.data.tolist()) for t, m in bag.messages('/a')] == [
            (i, [float(i)]) for i in range(7)]


def _process_cpu_seconds(pid):
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def test_docs_hold_the_generated_parameter_table():
    doc = (REPO / 'docs' / 'recording.md').read_text()
    assert recorder_parameters.parameter_table_markdown() in doc, (
        'paste aitsm_control.nodes.recorder_parameters.parameter_table_markdown()')


def test_parameters_are_checked_with_the_rule():
    values = {s.name: s.default_value() for s in recorder_parameters.RECORDER_PARAMS}
    parsed = recorder_parameters.check_parameters({**values, 'parameter_nodes': ['', 'sim']})
    assert parsed['parameter_nodes'] == ['sim'] and parsed['executor'] == 'single'
    for change, phrase in [
        ({'topics': []}, "parameter 'topics' = [] is out of range: must be a non-empty list"),
        ({'topics': ['a', '']}, "parameter 'topics' = ['a', ''] is out of range"),
        ({'drain_max_s': -1.0}, "parameter 'drain_max_s' = -1.0 is out of range: must be >= 0"),
        ({'executor': 'multi'}, "parameter 'executor' = 'multi': expected one of events, single"),
        ({'take_period_s': -0.1}, "parameter 'take_period_s' = -0.1 is out of range"),
    ]:
        with pytest.raises(ValueError) as info:
            recorder_parameters.check_parameters({**values, **change})
        assert phrase in str(info.value)


def test_bag_io_reports_missing_bags_and_topics(tmp_path):
    with pytest.raises(bag_io.BagError, match='does not exist'):
        bag_io.open_bag(tmp_path / 'nothing')
    with pytest.raises(bag_io.BagError, match='no metadata.yaml'):
        bag_io.open_bag(tmp_path)


def test_parameter_snapshot_round_trips_every_value_type(tmp_path):
    values = {
        'flag': ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True),
        'ticks': ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=-3),
        'gain': ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.025),
        'kind': ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='itsm'),
        'blob': ParameterValue(
            type=ParameterType.PARAMETER_BYTE_ARRAY, byte_array_value=[b'\x00', b'\xff']
        ),
        'mask': ParameterValue(
            type=ParameterType.PARAMETER_BOOL_ARRAY, bool_array_value=[True, False]
        ),
        'sizes': ParameterValue(
            type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, 2, 3]
        ),
        'alpha': ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[2.0, 2.5]
        ),
        'joints': ParameterValue(
            type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=['j1', 'j2']
        ),
        'unset': ParameterValue(type=ParameterType.PARAMETER_NOT_SET),
    }
    snapshot = recorder_node.serialize_parameter_snapshot(
        '/arm/controller', 5_000_000_123, list(values), list(values.values())
    )
    # rclpy decodes it to the same values.
    decoded = deserialize_message(snapshot, ParameterEvent)
    assert decoded.node == '/arm/controller'
    assert (decoded.stamp.sec, decoded.stamp.nanosec) == (5, 123)
    assert {p.name: p.value for p in decoded.new_parameters} == values

    # A later event deletes one parameter and changes another; a second node is ignored.
    bag_dir = tmp_path / 'parameters'
    store = get_typestore(Stores.ROS2_JAZZY)
    event_type = 'rcl_interfaces/msg/ParameterEvent'
    change = _event_bytes(store, '/arm/controller', changed={'gain': 0.03}, deleted=['unset'])
    other = _event_bytes(store, '/simulator', changed={'gain': 9.0})
    with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        add = writer.add_connection
        initial = add('/recorder/initial_parameters', event_type, typestore=store)
        events = add('/parameter_events', event_type, typestore=store)
        writer.write(initial, 10, snapshot)
        writer.write(events, 20, change)
        writer.write(events, 30, other)

    history = bag_io.parameter_history(bag_dir)  # node taken from the snapshot
    assert {c.name: c.value for c in history if c.kind == 'initial'} == {
        'flag': True,
        'ticks': -3,
        'gain': 0.025,
        'kind': 'itsm',
        'blob': b'\x00\xff',
        'mask': [True, False],
        'sizes': [1, 2, 3],
        'alpha': [2.0, 2.5],
        'joints': ['j1', 'j2'],
        'unset': None,
    }
    assert [(c.timestamp, c.name, c.value, c.kind) for c in history if c.timestamp > 10] == [
        (20, 'gain', 0.03, 'changed'),
        (20, 'unset', None, 'deleted'),
    ]
    assert bag_io.parameters_at(bag_dir, 19)['gain'] == 0.025
    assert 'unset' in bag_io.parameters_at(bag_dir, 19)
    at_end = bag_io.parameters_at(bag_dir)
    assert at_end['gain'] == 0.03
    assert 'unset' not in at_end
    assert bag_io.parameters_at(bag_dir, 9) == {}
    assert bag_io.parameter_history(bag_dir, node='/nobody') == []


def _event_bytes(store, node, changed=None, deleted=()):
    """CDR bytes of a ParameterEvent changing double parameters and deleting others."""
    types = store.types

    def parameter(name, value=None):
        kind = ParameterType.PARAMETER_NOT_SET if value is None else ParameterType.PARAMETER_DOUBLE
        return types['rcl_interfaces/msg/Parameter'](
            name=name,
            value=types['rcl_interfaces/msg/ParameterValue'](
                type=kind,
                bool_value=False,
                integer_value=0,
                double_value=value or 0.0,
                string_value='',
                byte_array_value=np.array([], np.uint8),
                bool_array_value=np.array([], np.bool_),
                integer_array_value=np.array([], np.int64),
                double_array_value=np.array([], np.float64),
                string_array_value=[],
            ),
        )

    event = types['rcl_interfaces/msg/ParameterEvent'](
        stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
        node=node,
        new_parameters=[],
        changed_parameters=[parameter(n, v) for n, v in (changed or {}).items()],
        deleted_parameters=[parameter(n) for n in deleted],
    )
    return bytes(store.serialize_cdr(event, 'rcl_interfaces/msg/ParameterEvent'))


def test_definitions_of_robot_specific_messages_come_from_installed_files(
    tmp_path, monkeypatch
):
    msg_dir = tmp_path / 'share' / 'my_robot_msgs' / 'msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Status.msg').write_text(
        'std_msgs/Header header\nmy_robot_msgs/Mode mode\nfloat64[] temperatures\n'
    )
    (msg_dir / 'Mode.msg').write_text('uint8 IDLE=0\nuint8 RUNNING=1\nuint8 value\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    store = get_typestore(Stores.ROS2_JAZZY)

    recorder_node.register_from_share(store, 'my_robot_msgs/msg/Status')
    msgdef, _ = store.generate_msgdef('my_robot_msgs/msg/Status', ros_version=2)
    assert 'my_robot_msgs/Mode mode' in msgdef
    assert 'uint8 RUNNING=1' in msgdef
    assert store.hash_rihs01('my_robot_msgs/msg/Status').startswith('RIHS01_')

    with pytest.raises(recorder_node.UnrecordableTopic, match='Missing.msg'):
        recorder_node.register_from_share(store, 'my_robot_msgs/msg/Missing')
