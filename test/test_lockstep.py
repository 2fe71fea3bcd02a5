"""Lockstep simulation time, and trials through the real nodes (``trial --mode lockstep``).

What is checked:

- the simulator in lockstep steps exactly once per command stamped with the current step,
  publishes ``/clock`` first, counts a command that does not come within
  ``lockstep_timeout_s`` as missed (and steps with the held command), ignores and counts a
  command stamped for a step already taken (in process, a stand-in controller);
- a lockstep run through simulator, controller and recorder (three processes) gives the very
  numbers of the offline loop for the same configuration, to the last bit: every series of
  the bag equals the offline one (why: docs/trials.md, "Lockstep and offline");
- two lockstep runs of the same configuration, at the same time in two ROS domains, are
  identical;
- a realtime run of scenario one at T = 20 s completes, and its report has the loop timing
  (rate, period jitter, late ticks) (slow: 40 s of real time).

Lockstep runs here are short (T = 2 s, two periods: 4000 steps); the paper's matrix is the
same code with longer references.
"""

import json
import os
import random
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from aitsm_control.nodes.simulator import SimulatorNode
from aitsm_control.plant import load_simulator_params
from aitsm_control.recording import bag_io
from aitsm_control.trials.offline import run_offline
from aitsm_control.trials.report import summarize_run
from aitsm_control.trials.scenarios import RunSpec
from aitsm_control.trials.trial import find_config_file, load_controller_params
from aitsm_control.trials.trial import main as trial_main
from aitsm_control.trials.trial_nodes import domain_ids, run_matrix_nodes

SERIES = ('t', 'q', 'qd', 'tau', 'theta', 'k_hat', 'rho3_hat', 's')
METRICS = ('rmse_deg', 'maxe_deg', 'effort_rms', 'chattering', 'saturation_fraction',
           'theta_peak', 'theta_final', 'k_hat_peak', 'k_hat_final', 'rho3_hat_peak',
           'rho3_hat_final')


def _paths():
    return ({k: find_config_file(f'{k}.yaml') for k in ('aitsm', 'itsm')},
            find_config_file('simulator.yaml'))


# ------------------------------------------------------------------ in process
@pytest.fixture
def ros():
    """An rclpy context on a domain of this test's own; nodes made in it are destroyed."""
    domain = domain_ids(1)[0]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    made = []
    yield ctx, made
    for node in made:
        node.destroy_node()
    rclpy.try_shutdown(context=ctx)


class StandIn:
    """A controller stand-in: records /clock and joint_states, answers when told to."""

    def __init__(self, ctx, made, namespace):
        self.node = rclpy.create_node('stand_in', namespace=namespace, context=ctx)
        made.append(self.node)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.events = []        # ('clock' | 'state', stamp ns) in arrival order
        self.states = []
        self.arrivals = []      # time.monotonic() of each state
        self.node.create_subscription(Clock, '/clock', self._on_clock, reliable)
        self.node.create_subscription(JointState, 'joint_states', self._on_state, reliable)
        self.pub = self.node.create_publisher(JointState, 'joint_commands', reliable)

    def _on_clock(self, msg):
        self.events.append(('clock', msg.clock.sec * 10**9 + msg.clock.nanosec))

    def _on_state(self, msg):
        self.events.append(('state', msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
        self.states.append(msg)
        self.arrivals.append(time.monotonic())

    def command(self, stamp, effort=(10.0, 2.0)):
        msg = JointState(name=['joint1', 'joint2'], effort=list(effort))
        msg.header.stamp = stamp
        self.pub.publish(msg)


def _spin_until(executor, predicate, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(timeout_sec=0.01)


def test_lockstep_steps_once_per_matching_command_and_counts_misses(ros):
    ctx, made = ros
    namespace = f'/ls{random.randint(0, 10**6)}'
    sim = SimulatorNode(context=ctx, namespace=namespace, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout_s', value=0.3),
        Parameter('lockstep_steps', value=5)])
    made.append(sim)
    stand_in = StandIn(ctx, made, namespace)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    for node in (sim, stand_in.node):
        executor.add_node(node)
    try:
        # Step 0 goes out once the stand-in is subscribed and publishes commands.
        _spin_until(executor, lambda: len(stand_in.states) == 1)
        assert stand_in.events[0] == ('clock', 0)
        assert stand_in.events[-1] == ('state', 0)
        time.sleep(0.05)
        executor.spin_once(timeout_sec=0.05)
        assert len(stand_in.states) == 1, 'no step without a command'

        stand_in.command(stand_in.states[0].header.stamp)          # step 0 -> 1
        _spin_until(executor, lambda: len(stand_in.states) == 2)
        assert stand_in.states[1].header.stamp.nanosec == 1_000_000
        assert sim.released

        stand_in.command(stand_in.states[0].header.stamp)          # stale: stamped for 0
        executor.spin_once(timeout_sec=0.1)
        executor.spin_once(timeout_sec=0.1)
        assert len(stand_in.states) == 2, 'a stale command must not step'
        assert sim._lockstep.stats.stale == 1

        # No command for step 1: after the timeout the step is taken anyway, counted.
        _spin_until(executor, lambda: len(stand_in.states) == 3)
        assert stand_in.arrivals[2] - stand_in.arrivals[1] >= 0.25
        assert sim._lockstep.stats.missed == 1

        for k in (2, 3, 4):
            stand_in.command(stand_in.states[k].header.stamp)
            if k < 4:
                _spin_until(executor, lambda k=k: len(stand_in.states) == k + 2)
        _spin_until(executor, lambda: sim._lockstep.finished)
        stats = sim._lockstep.stats
        assert (stats.steps, stats.missed, stats.stale) == (5, 1, 1)
        assert [e for e, _ in stand_in.events].count('clock') == 5
        stamps = [s for e, s in stand_in.events if e == 'state']
        assert stamps == [k * 1_000_000 for k in range(5)]
        # clock k always before state k
        order = [(e, s) for e, s in stand_in.events]
        for k in range(5):
            assert order.index(('clock', k * 1_000_000)) < order.index(('state', k * 1_000_000))
    finally:
        executor.shutdown()


def test_lockstep_parameters_are_checked(ros):
    ctx, made = ros
    from aitsm_control.nodes.simulator import SimulatorConfigError
    with pytest.raises(SimulatorConfigError, match='lockstep_timeout_s'):
        SimulatorNode(context=ctx, parameter_overrides=[
            Parameter('lockstep', value=True), Parameter('lockstep_timeout_s', value=0.0)])
    with pytest.raises(SimulatorConfigError, match='lockstep_steps'):
        SimulatorNode(context=ctx, parameter_overrides=[Parameter('lockstep_steps', value=-1)])


# ------------------------------------------------------------------ through the nodes
@pytest.fixture(scope='module')
def twin_runs(tmp_path_factory):
    """The same lockstep run twice, at the same time, in two ROS domains (--jobs 2)."""
    out = tmp_path_factory.mktemp('twins')
    spec = RunSpec('aitsm', 'two', 2.0, payload_kg=0.5)
    twin = RunSpec('aitsm', 'twin', 2.0, payload_kg=0.5)   # another name: another bag
    controllers, simulator = _paths()
    records = run_matrix_nodes([spec, twin], 'lockstep', simulator, controllers, out, 0.001,
                               jobs=2, domains=domain_ids(2))
    offline = run_offline(spec, load_controller_params(controllers['aitsm'], 'aitsm'),
                          load_simulator_params(simulator))
    return records, offline


@pytest.mark.slow
def test_lockstep_equals_offline_to_the_last_bit(twin_runs):
    (run, _), offline = twin_runs
    assert run.meta['lockstep']['missed_commands'] == 0
    assert run.meta['lockstep']['steps'] == 4000
    assert run.meta['payload_kg'] == 0.5 and run.meta['sources']['payload_kg'] == \
        'recorded parameters'
    for key in SERIES:
        assert np.array_equal(run.series[key], offline.series[key]), key
    a, b = summarize_run(run), summarize_run(offline)
    for key in METRICS:
        assert a[key] == b[key], key


@pytest.mark.slow
def test_lockstep_with_the_applied_torque_in_tde_equals_offline_to_the_last_bit(
        tmp_path, twin_runs):
    # The simulator applies every command one step later and reports it as its effort:
    # TDE from the reported effort is TDE from the command, to the bit.
    _, offline = twin_runs
    controllers, simulator = _paths()
    applied = tmp_path / 'aitsm_applied.yaml'
    applied.write_text(controllers['aitsm'].read_text() + '    tde_torque: applied\n')
    spec = RunSpec('aitsm', 'two', 2.0, payload_kg=0.5)
    (run,) = run_matrix_nodes([spec], 'lockstep', simulator, {**controllers, 'aitsm': applied},
                              tmp_path, 0.001, jobs=1, domains=domain_ids(1))
    assert run.meta['lockstep']['missed_commands'] == 0
    for key in SERIES:
        assert np.array_equal(run.series[key], offline.series[key]), key


@pytest.mark.slow
def test_two_lockstep_runs_are_identical(twin_runs):
    (first, second), _ = twin_runs
    assert first.meta['domain_id'] != second.meta['domain_id']
    for key in SERIES:
        assert np.array_equal(first.series[key], second.series[key]), key
    a, b = summarize_run(first), summarize_run(second)
    for key in METRICS:
        assert a[key] == b[key], key
    # the bags hold what the runs say: every tick, one stamp per step
    for run in (first, second):
        topics = bag_io.list_topics(run.meta['bag'])
        state = [t for t in topics if t.endswith('/controller/state')][0]
        assert topics[state].message_count == 4000


@pytest.mark.slow
def test_lockstep_bags_hold_every_joint_state_and_command(twin_runs):
    # As a robot's bag: joint_states at the control rate for the whole run, one per step,
    # stamped k ms, and the controller's command for each, stamped like its sample (plus
    # the zero command it sends when it is stopped, stamped later).
    (run, _), _ = twin_runs
    steps = run.meta['lockstep']['steps']
    assert steps == 4000
    ns = run.meta['namespace']
    with bag_io.open_bag(run.meta['bag']) as bag:
        topics = bag.topics
        assert topics[ns + 'joint_states'].message_count == steps
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                  for _, m in bag.messages(ns + 'joint_states')]
        commands = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.effort.tolist())
                    for _, m in bag.messages(ns + 'joint_commands')]
    assert stamps == [k * 1_000_000 for k in range(steps)]
    assert len(commands) in (steps, steps + 1)
    assert [stamp for stamp, _ in commands[:steps]] == stamps
    if len(commands) > steps:
        assert commands[-1][0] > stamps[-1] and commands[-1][1] == [0.0, 0.0]
    # the command of each step is the torque controller/state reports for it
    assert np.array_equal(np.array([e for _, e in commands[:steps]]), run.series['tau'])


@pytest.mark.slow
def test_realtime_run_of_scenario_one_reports_its_timing(tmp_path, capsys):
    out = tmp_path / 'rt'
    code = trial_main(['--mode', 'realtime', '--out', str(out), '--scenario', 'one',
                       '--period', '20', '--controller', 'aitsm', '--no-plots'])
    assert code == 0, capsys.readouterr()
    results = json.loads((out / 'results.json').read_text())
    assert results['mode'] == 'realtime'
    (run,) = results['runs']
    assert run['name'] == 'one_aitsm_T20' and run['window_s'] == [20.0, 40.0]
    assert os.path.isdir(run['bag']) and run['bag'].startswith(str(out / 'bags'))
    timing = run['timing']
    # 2 periods of wall time at up to 1 kHz. No bound on the rate or the tracking: on this
    # shared machine, with other suites running, 650 Hz and 5000 late ticks were seen, and
    # then the arm does not track (that is what the mode is there to show).
    assert 1000 <= timing['ticks'] <= 40001
    assert 0 < timing['achieved_rate_hz'] < 1100
    assert abs(timing['wall_s'] - 40.0) < 1.0   # the periods of the ticks in [0, 2T)
    for key in ('jitter_p50_ms', 'jitter_p99_ms', 'jitter_max_ms', 'late_ticks'):
        assert timing[key] is not None and timing[key] >= 0
    assert all(np.isfinite(run['rmse_deg']))
    report = (out / 'report.md').read_text()
    assert '## Loop timing per run' in report and 'one_aitsm_T20' in report


@pytest.mark.slow
def test_a_model_file_arm_in_lockstep_equals_offline_to_the_last_bit(tmp_path):
    # The 3-joint MuJoCo arm of test/models with scenario two's payload: through the
    # simulator node (joints from the model, payload_kg given) and offline through the
    # plant interface.
    from aitsm_control.trials.sim_arm import load_arm_params, runs_for_arm

    models = find_config_file('aitsm.yaml').parents[1] / 'test' / 'models'
    simulator = models / 'simulator_planar3.yaml'
    # The controller node limits the command's rate of change (effort_rate_limit, 10 N m per
    # tick by default), which the offline loop does not: with the payload this arm's command
    # steps by more than that once. Off, both loops are the same arithmetic.
    controller = tmp_path / 'aitsm_planar3.yaml'
    controller.write_text((models / 'aitsm_planar3.yaml').read_text()
                          + '    effort_rate_limit: 0.0\n')
    arm = load_arm_params(simulator)
    (spec,) = runs_for_arm([RunSpec('aitsm', 'two', 1.5, payload_kg=0.5)], arm)
    assert len(spec.amplitude_deg) == 3
    np.testing.assert_allclose(spec.offset_deg, np.degrees([0.2, -0.3, 0.1]), rtol=1e-15)
    (run,) = run_matrix_nodes([spec], 'lockstep', simulator, {'aitsm': controller}, tmp_path,
                              arm.control_dt, jobs=1, domains=domain_ids(1))
    offline = run_offline(spec, load_controller_params(controller, 'aitsm'), arm)
    assert run.meta['lockstep']['missed_commands'] == 0
    assert run.meta['lockstep']['steps'] == 3000
    assert run.meta['payload_kg'] == 0.5
    assert run.series['q'].shape == (3000, 3)
    for key in SERIES:
        assert np.array_equal(run.series[key], offline.series[key]), key
    a, b = summarize_run(run), summarize_run(offline)
    for key in METRICS:
        assert a[key] == b[key], key
