"""Faults: the controller's watchdog, bad messages and limits; the simulator's command
timeout and divergence stop; kill -9 of either process; a full disk under the recorder.

The first part drives the controller's ROS-free loop (``ControlLoop``, through
``loop_rig.LoopRig``) tick by tick on a clock of the test's own, so detection is checked to
the tick; then a few in-process ``ControllerNode`` s (real rclpy, not spun) check how the
node wires it: parameters into the loop, the watchdog's own timer and clock. The ``slow``
part runs real processes in a random ROS_DOMAIN_ID and namespace of their own. Their timing
thresholds are 10x the product's claim (detection within
``state_timeout`` / ``command_timeout`` plus one tick): the machine is two shared cores
with DDS tests of other people running beside them, where a process can stall for tens of
milliseconds; the claim itself is measured by ``bench/fault_injection.py``.
"""

import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from loop_rig import ARM_Q, DT, JOINTS, LoopRig
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.control import safety, state_layout
from aitsm_control.control.loop_modes import Mode
from aitsm_control.core import AitsmController
from aitsm_control.nodes.controller import ControllerNode
from aitsm_control.nodes.controller_diagnostics import safety_status
from aitsm_control.nodes.simulator import SimulatorNode
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
TIMEOUT = 0.01          # the controller's default state_timeout
LIMIT = 40.0
MARGIN = 10.0           # process tests: 10x the claim, see the module docstring
START_TIMEOUT = 60.0



def _namespace():
    return f'/f{random.SystemRandom().getrandbits(40):010x}'


# ============================================================ the controller's loop
@pytest.fixture
def rig():
    made = []

    def make(**overrides):
        r = LoopRig(**overrides)
        made.append(r)
        return r

    yield make
    for r in made:
        cmds = np.array(r.cmds)
        # Whatever happened in the test: never a NaN, never beyond the limit.
        assert np.all(np.isfinite(cmds)) and np.all(np.abs(cmds) <= LIMIT)


class BreakableLaw(AitsmController):
    """The real law, until a test breaks it: then every step returns a NaN torque."""

    broken = False

    def step(self, q, qd, dqd, ddqd):
        if self.broken:
            return np.array([math.nan, 1.0])
        return super().step(q, qd, dqd, ddqd)


def test_timeout_commands_zero_every_tick_and_recovery_restarts_the_law(rig):
    r = rig(fault_hold_time=0.0)                 # zero from the first fault tick
    r.run(300)                                   # theta and the integral move away from 0
    before = r.states[-1]
    assert np.all(before['theta'] > 0.0) and before['fault'][0] == 0
    assert not np.any(np.all(np.array(r.cmds) == 0.0, axis=1))
    n_before = len(r.cmds)
    r.run(40, feed=False)                        # the driver goes silent
    ages = DT * np.arange(1, 41) + DT / 2        # of the last sample, at each silent tick
    detected = int(np.argmax(ages > TIMEOUT))    # the first tick past the timeout
    cmds = np.array(r.cmds[n_before:])
    states = r.states[n_before:]
    assert not np.any(np.all(cmds[:detected] == 0.0, axis=1))   # still the law before
    assert np.all(cmds[detected:] == 0.0)                      # zero on every tick after
    assert [s['fault'][0] for s in states[detected:]] == [safety.FAULT_STATE_TIMEOUT] * (
        40 - detected)
    assert r.faults[n_before + detected:] == [safety.FAULT_STATE_TIMEOUT] * (40 - detected)
    assert states[-1]['faults'][0] == 1 and states[-1]['tau'].tolist() == [0.0, 0.0]
    assert ages[detected] <= TIMEOUT + DT                # within the timeout plus one tick
    assert r.loop.watchdog.detection_age == pytest.approx(ages[detected])
    diag = safety_status(r.loop, r.now, 'controller', '/controller')
    assert diag.level == diag.ERROR and 'timeout' in diag.message
    assert {kv.key: kv.value for kv in diag.values}['timeouts'] == '1'

    # The driver comes back at a new pose, far from the setpoint, reporting zero effort
    # (it applied our zeros): the arm is held where it is, TDE from the last healthy torque.
    last_healthy = cmds[detected - 1]
    r.q = np.array([0.3, 0.2])
    r.effort = np.zeros(2)
    n = len(r.cmds)
    r.run(25)
    cmds = np.array(r.cmds[n:])
    states = r.states[n:]
    back = next(i for i, s in enumerate(states) if s['fault'][0] == 0)
    assert np.all(cmds[:back] == 0.0)     # an unbroken stream for state_timeout first
    assert TIMEOUT / DT - 1 <= back <= TIMEOUT / DT + 2
    first = states[back]
    assert first['t'][0] < 0.005                       # reference time restarted
    np.testing.assert_array_equal(first['q'], r.q)      # reset at the new q
    assert np.all(first['theta'] < 0.01)                # theta back at theta0 = 0
    np.testing.assert_array_equal(first['w_hat'], last_healthy)  # not the reported zeros
    assert not np.all(cmds[back:] == 0.0)
    assert states[-1]['faults'][0] == 1
    assert r.loop.reholds == 1 and r.loop.resumes == 0
    assert safety_status(r.loop, r.now, 'controller', '/controller').level == diag.WARN


HELD_POSE = {'reference_amplitude': [0.0, 0.0], 'reference_offset': list(ARM_Q)}


def test_a_fault_sends_the_last_healthy_command_for_fault_hold_time_then_zero(rig):
    r = rig(fault_hold_time=0.05)
    r.run(300)
    n = len(r.cmds)
    r.run(100, feed=False)
    cmds, faults = np.array(r.cmds[n:]), r.faults[n:]
    detected = faults.index(safety.FAULT_STATE_TIMEOUT)
    last_healthy = cmds[detected - 1]   # the law stepped on the last sample until then
    assert set(faults[detected:]) == {safety.FAULT_STATE_TIMEOUT}
    # The fault began at the detecting tick; 1 ms a tick: 50 ticks less than 50 ms after.
    np.testing.assert_array_equal(cmds[detected:detected + 50], [last_healthy] * 50)
    assert np.all(cmds[detected + 50:] == 0.0) and len(cmds) > detected + 60
    assert r.loop.mode == Mode.FAULT
    assert r.loop.modes.fault_age(r.now) == pytest.approx(0.1 - detected * DT, abs=2 * DT)


def test_a_short_gap_resumes_the_setpoint_in_force_from_the_last_healthy_torque(rig):
    r = rig(**HELD_POSE)               # the setpoint is the rig's pose: the arm is on it
    r.run(300)
    t_before = r.states[-1]['t'][0]
    r.effort = np.zeros(2)             # what a drive that applied zeros would report
    n = len(r.cmds)
    r.run(50, feed=False)              # a 50 ms gap
    r.run(30)
    states = r.states[n:]
    detected = r.faults[n:].index(safety.FAULT_STATE_TIMEOUT)
    last_healthy = r.cmds[n + detected - 1]
    back = next(i for i in range(detected, len(states)) if states[i]['fault'][0] == 0)
    first = states[back]
    assert r.loop.resumes == 1 and r.loop.reholds == 0 and r.loop.mode == Mode.RUNNING
    # The reference time goes on (no restart at 0), the law from the last healthy torque.
    assert first['t'][0] == pytest.approx(t_before + (back + 1) * DT, abs=1e-9)
    np.testing.assert_array_equal(first['w_hat'], last_healthy)
    # Never a zero command: the gap was shorter than fault_hold_time.
    assert not np.any(np.all(np.array(r.cmds[n:]) == 0.0, axis=1))


def test_a_long_fault_or_a_far_arm_holds_where_the_arm_is(rig):
    for overrides, q_back in (({'resume_max_fault': 0.02}, ARM_Q),
                              ({}, (ARM_Q[0] + 0.06, ARM_Q[1]))):
        r = rig(**HELD_POSE, **overrides)
        r.run(300)
        n = len(r.cmds)
        r.run(50, feed=False)
        r.q = np.array(q_back)
        r.run(30)
        states = r.states[n:]
        detected = r.faults[n:].index(safety.FAULT_STATE_TIMEOUT)
        first = next(s for s in states[detected:] if s['fault'][0] == 0)
        assert r.loop.reholds == 1 and r.loop.resumes == 0
        assert first['t'][0] < 0.0015                      # the reference time from 0
        np.testing.assert_array_equal(first['q'], q_back)
        np.testing.assert_array_equal(first['w_hat'], r.cmds[n + detected - 1])


def test_a_reset_asked_during_a_fault_is_the_restart_that_ends_it(rig):
    r = rig(**HELD_POSE)
    r.run(300)
    r.run(30, feed=False)
    assert r.loop.mode == Mode.FAULT
    assert r.loop.request_reset() and r.loop.mode == Mode.FAULT
    r.run(30)
    assert r.loop.mode == Mode.RUNNING and r.loop.resumes == r.loop.reholds == 0
    first = next(s for s in r.states[-30:] if s['fault'][0] == 0)
    assert first['t'][0] < 0.0015
    np.testing.assert_array_equal(first['w_hat'], r.effort)   # a reset: the reported effort


def test_a_law_fault_holds_the_last_healthy_command_for_one_tick_and_resumes(rig):
    class FaultOnce(AitsmController):
        trip = False

        def step(self, q, qd, dqd, ddqd):
            tau = super().step(q, qd, dqd, ddqd)
            if self.trip:
                self.trip = False
                self.status = 1   # what the health check sets for a non-finite state
            return tau

    r = rig(law_class=FaultOnce, **HELD_POSE)
    r.run(100)
    last_healthy = r.cmds[-1].copy()
    r.loop.law.trip = True
    r.run(5)
    assert r.faults[-5:] == [safety.FAULT_LAW] + [safety.FAULT_NONE] * 4
    np.testing.assert_array_equal(r.cmds[-5], last_healthy)
    assert r.loop.law_faults == 1 and r.loop.resumes == 1
    np.testing.assert_array_equal(r.states[-4]['w_hat'], last_healthy)


def test_tde_torque_applied_takes_the_reported_effort_as_the_last_torque(rig):
    # q constant: ddq = 0 after 2d ticks and w_hat[k] = tau[k - d] (d = 2). With
    # tde_torque: applied, tau[k - d] is what the sample after that step reported.
    r = rig(tde_torque='applied', acceleration_cutoff_hz=0.0)
    r.run(20)
    r.effort = np.array([7.0, -3.0])      # a drive that applies something else
    r.run(10)
    np.testing.assert_array_equal(r.states[-1]['w_hat'], r.effort)
    c = rig(acceleration_cutoff_hz=0.0)  # commanded: its own commands, whatever is reported
    c.run(20)
    c.effort = np.array([7.0, -3.0])
    c.run(10)
    np.testing.assert_array_equal(c.states[-1]['w_hat'], c.cmds[-1 - 2])
    # A non-finite or missing report is not taken: the commanded torque stays.
    r.effort = np.array([math.nan, 1.0])
    r.run(10)
    np.testing.assert_array_equal(r.states[-1]['w_hat'], r.cmds[-1 - 2])
    with pytest.raises(ValueError, match="tde_torque 'measured'"):
        rig(tde_torque='measured')


def test_a_timeout_on_dropped_samples_says_why_they_are_dropped(rig):
    # The arm is beyond the envelope: every sample is dropped, the watchdog trips, and
    # diagnostics names the reason, not only the timeout.
    from aitsm_control.control.plausibility import PlausibilityChecker, PlausibilityLimits
    r = rig(plausibility=PlausibilityChecker(PlausibilityLimits.default(2)))
    r.run(50)
    r.q = np.array([20.0, 0.0])
    r.run(30)
    assert r.faults[-1] == safety.FAULT_STATE_TIMEOUT
    diag = safety_status(r.loop, r.now, 'controller', '/controller')
    assert diag.level == diag.ERROR
    assert diag.message.startswith('joint_states timeout')
    assert 'JointStates arrive but are dropped: joint1 q = 20 rad outside' in diag.message
    values = {kv.key: kv.value for kv in diag.values}
    assert values['last_drop_reason'].startswith('joint1 q = 20 rad outside')


def test_a_stray_message_does_not_end_a_fault(rig):
    r = rig(fault_hold_time=0.0)
    r.run(50)
    r.run(20, feed=False)
    assert r.states[-1]['fault'][0] == 1
    for _ in range(5):                  # one message every 20 ms: never 10 ms unbroken
        r.feed()
        r.run(20, feed=False)
        assert r.states[-1]['fault'][0] == 1
    assert np.all(np.array(r.cmds[-100:]) == 0.0)


def test_stamps_that_do_not_increase_are_dropped_and_never_reach_the_law(rig):
    r = rig(fault_hold_time=0.0)
    r.run(20)
    dropped = r.states[-1]['dropped'][0]
    for k in range(30):           # between good samples: replays and stamps from the past
        r.now += DT
        r.feed()
        r.feed(stamp_ns=r.stamp_ns - (k % 3) * 1_000_000, q=[0.5, 0.5])
        r.tick()
    assert all(np.array_equal(s['q'], r.q) for s in r.states[-30:])
    assert r.states[-1]['dropped'][0] == dropped + 30
    assert r.loop.dropped_stamp_not_increasing == 30 and r.states[-1]['fault'][0] == 0
    # Nothing but old stamps: joint_states is stale, and the fault stays (after the trip
    # the stamp memory is forgotten, for a restarted driver, but a stream that does not
    # increase never makes the unbroken state_timeout a recovery needs).
    last = r.stamp_ns
    for k in range(60):
        r.now += DT
        r.feed(stamp_ns=last - k * 1_000_000, q=[0.5, 0.5])
        r.tick()
    assert [s['fault'][0] for s in r.states[-50:]] == [1] * 50
    assert np.all(np.array(r.cmds[-50:]) == 0.0)


def test_rate_limit_bounds_each_step_and_tde_sees_the_limited_torque(rig):
    r = rig(effort_rate_limit=[200.0, 200.0], acceleration_cutoff_hz=0.0)  # 0.2 N m a tick
    r.run(5)
    r.q = np.array([0.4, -0.4])          # a jump: the law wants a large torque change
    n = len(r.cmds)
    r.run(100)
    cmds = np.array(r.cmds[n - 1:])
    assert np.all(np.abs(np.diff(cmds, axis=0)) <= 0.2 + 1e-12)
    states = r.states[n:]
    assert any(s['limited'][0] == 1 for s in states)
    # q constant, so ddq = 0 after 2d ticks and w_hat[k] = tau[k - d], d = eta/dt = 2: the
    # estimate holds the torque that was applied (limited), not the law's own output.
    for k in range(10, len(states)):
        np.testing.assert_allclose(states[k]['w_hat'], cmds[k + 1 - 2], rtol=0, atol=1e-12)
    assert any(np.any(s['tau_raw'] != s['tau']) for s in states)


def test_rate_limit_starts_from_the_reported_effort(rig):
    r = rig(effort_rate_limit=[1.0, 1.0])     # 1 mN m per tick: the start must not ramp
    r.run(3)
    np.testing.assert_allclose(r.cmds[0], r.effort, atol=2e-3)


def test_position_limit_zeroes_effort_pushing_further_out(rig):
    # The position stage alone: with the default rate limit the law's answer to the zeroed
    # joint (TDE sees the 0) would be ramped too, and flagged 1 + 2.
    r = rig(effort_rate_limit=[0.0, 0.0])
    r.run(20)
    assert r.cmds[-1][0] > 5.0          # holding joint 1 up against gravity
    r.set(position_limits_upper=[0.05, math.inf])   # joint 1 (q = 0.1) is beyond it
    n = len(r.cmds)
    r.run(30)
    cmds = np.array(r.cmds[n + 1:])
    assert np.all(cmds[:, 0] <= 0.0)          # never pushing further up
    assert np.all(cmds[:, 1] != 0.0)          # joint 2 untouched
    states = r.states[n + 1:]
    assert all(s['limited'][0] == 2 and s['limited'][1] == 0 for s in states)
    np.testing.assert_array_equal(states[-1]['w_hat'][0], 0.0)   # TDE saw the 0
    # Moving back into the range: any effort is allowed again (ros2_control's rule).
    r.dq = np.array([-0.1, 0.0])
    r.run(5)
    assert r.states[-1]['limited'][0] == 0
    # And limits that would not hold are refused (through the node: test below).
    with pytest.raises(ValueError, match='position_limits_lower < position_limits_upper'):
        r.set(position_limits_lower=[1.0, 0.0])


def test_a_non_finite_torque_is_never_published(rig):
    r = rig(law_class=BreakableLaw)
    r.run(5)
    r.loop.law.broken = True
    r.run(3)
    assert all(np.all(c == 0.0) for c in r.cmds[-3:])
    assert r.states[-1]['fault'][0] == safety.FAULT_NONFINITE
    assert r.faults[-3:] == [safety.FAULT_NONFINITE] * 3


def test_state_timeout_is_validated_and_live(rig):
    r = rig(state_timeout=0.05)
    r.run(10)
    r.run(30, feed=False)
    assert r.states[-1]['fault'][0] == 0        # 30 ms < 50 ms
    for bad in (0.0, -1.0, math.nan, math.inf, 0.001):
        with pytest.raises(ValueError, match="'state_timeout'"):
            r.set(state_timeout=bad)
    r.set(state_timeout=0.02)
    r.run(1, feed=False)
    assert r.states[-1]['fault'][0] == 1        # 31 ms > 20 ms


def test_trigger_state_runs_the_watchdog_on_its_own_timer(rig):
    r = rig(stamp_time=True, fault_hold_time=0.0)  # the law steps on each message
    for _ in range(20):
        r.now += DT
        r.feed()
        r.tick()
    assert len(r.cmds) == 20 and r.states[-1]['fault'][0] == 0
    r.now += TIMEOUT / 2
    assert r.record(r.loop.watch(0, r.now)) is None
    assert len(r.cmds) == 20            # in time: nothing to do
    r.now += TIMEOUT
    r.record(r.loop.watch(0, r.now))
    assert np.all(r.cmds[-1] == 0.0) and r.states[-1]['fault'][0] == 1


# ============================================================ the controller node, in process
@pytest.fixture
def ros_context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_ids(1)[0])
    made = []

    def node(**overrides):
        n = ControllerNode(context=ctx, namespace=_namespace(), parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        made.append(n)
        return n

    yield node
    for n in made:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_the_node_validates_safety_parameters_and_hands_them_to_its_loop(ros_context):
    node = ros_context()
    loop = node.loop
    for bad in (0.0, -1.0, math.nan, math.inf, 0.001):
        (res,) = node.set_parameters([Parameter('state_timeout', value=bad)])
        assert not res.successful and "'state_timeout'" in res.reason
    assert loop.staged == (None, None, None)
    (res,) = node.set_parameters([Parameter('position_limits_upper',
                                            value=[0.05, math.inf])])
    assert res.successful, res.reason
    (res,) = node.set_parameters([Parameter('position_limits_lower', value=[1.0, 0.0])])
    assert not res.successful and 'position_limits_lower < position_limits_upper' in res.reason
    (res,) = node.set_parameters([Parameter('state_timeout', value=0.02)])
    assert res.successful, res.reason
    assert loop.watchdog.timeout == TIMEOUT     # staged, in force from the next tick
    loop.apply_staged()
    assert loop.watchdog.timeout == 0.02
    assert loop.safety.position_upper.tolist() == [0.05, math.inf]
    assert loop.safety.position_lower.tolist() == [-math.inf, -math.inf]


def test_the_node_with_trigger_state_runs_the_watchdog_on_its_own_timer(ros_context):
    node = ros_context(trigger='state')
    assert node._watch_timer.timer_period_ns == 1_000_000
    msg = JointState(name=list(JOINTS), position=[0.1, -0.1], effort=[10.0, 2.0])
    for k in range(20):               # each valid JointState steps the law at once
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 1_000_000 * (k + 1)
        node._on_joint_state(msg)
    assert node.loop.states_written == 20 and not node.loop.watchdog.faulted
    held = node.loop.command.copy()
    time.sleep(3 * TIMEOUT)           # no JointState for longer than state_timeout
    node._on_watch_timer()
    assert node.loop.watchdog.faulted and node.loop.states_written == 21
    assert node.loop.state[state_layout.FIELD_INDEX['fault'], 0] == safety.FAULT_STATE_TIMEOUT
    # Within fault_hold_time: the last healthy command, not zero.
    assert np.any(held != 0.0)
    np.testing.assert_array_equal(node.loop.command, held)


def test_the_watchdog_clock_is_steady_or_simulation_time(ros_context):
    steady = ros_context()
    assert abs(steady._watch_now() - time.monotonic()) < 1.0
    sim = ros_context(use_sim_time=True)
    assert sim._watch_now() == 0.0     # no /clock yet: simulation time stands still


def test_invalid_safety_parameters_at_start_up_are_refused(ros_context):
    with pytest.raises(ValueError, match="'effort_rate_limit'"):
        ros_context(effort_rate_limit=[-1.0, 0.0])


# ============================================================ in-process simulator
def test_simulator_clamps_drops_and_counts_bad_commands():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_ids(1)[0])
    try:
        n = SimulatorNode(context=ctx)
        n._timer.cancel()

        def js(effort, names=JOINTS):
            m = JointState()
            m.name, m.effort = list(names), [float(v) for v in effort]
            return m

        n._on_joint_command(js([1.0, 2.0]))
        for bad in ([math.nan, 0.0], [0.0, math.inf], [-math.inf, 0.0]):
            n._on_joint_command(js(bad))
            n._on_array_command(Float64MultiArray(data=bad))
        assert n.stats.commands_dropped == 6 and n.command.tolist() == [1.0, 2.0]
        n._on_joint_command(js([1e9, -41.0]))
        assert n.stats.commands_clamped == 1
        n._on_timer()
        assert n.arm.measure()[2].tolist() == [LIMIT, -LIMIT]
        assert np.all(np.isfinite(n.arm.state))
        n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_simulator_command_timeout_applies_zero_until_commands_return():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_ids(1)[0])
    try:
        n = SimulatorNode(context=ctx)
        n._timer.cancel()
        cmd = JointState(name=list(JOINTS), effort=[5.0, 1.0])
        n._on_joint_command(cmd)

        def callback():  # a timer callback with a plant tick due (the plant keeps time)
            time.sleep(0.0011)
            n._on_timer()

        callback()
        assert n.arm.measure()[2].tolist() == [5.0, 1.0]
        time.sleep(0.06)               # > command_timeout (0.05 s); no upper bound needed
        n._on_timer()                  # a late tick (60 ms): a command may be queued, wait one
        assert n.arm.measure()[2].tolist() == [5.0, 1.0] and n.stats.command_timeouts == 0
        callback()
        assert n.arm.measure()[2].tolist() == [0.0, 0.0]
        assert n.stats.command_timeouts == 1
        callback()
        assert n.arm.measure()[2].tolist() == [0.0, 0.0]
        n._on_joint_command(cmd)       # commands return
        callback()
        assert n.arm.measure()[2].tolist() == [5.0, 1.0]
        n.destroy_node()
        off = SimulatorNode(context=ctx, parameter_overrides=[
            Parameter('command_timeout', value=0.0)])
        off._timer.cancel()
        off._on_joint_command(cmd)
        off._on_timer()
        time.sleep(0.06)
        off._on_timer()
        time.sleep(0.0011)
        off._on_timer()
        assert off.arm.measure()[2].tolist() == [5.0, 1.0]    # 0 = off: held forever
        off.destroy_node()
        with pytest.raises(ValueError, match=r"parameter 'command_timeout' = -1.0 is out of "
                           r'range: must be >= 0'):
            SimulatorNode(context=ctx, parameter_overrides=[
                Parameter('command_timeout', value=-1.0)])
    finally:
        rclpy.try_shutdown(context=ctx)


# ============================================================ real processes
#: Fast DDS's shared-memory transport can leave a process that replaces a SIGKILLed one
#: without data for good (eProsima/Fast-DDS#5469, #5053, #2057: the killed reader's port
#: stays in use); kill -9 and restart need UDP, see docs/safety.md.
UDP_ONLY = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}


def _env(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
        os.pathsep)
    return env


class Proc:
    """A node process (``python -m <module> --ros-args ...``) with its output in a file."""

    def __init__(self, module, domain, namespace, log_path, *ros_args):
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', '-r', f'__ns:={namespace}',
             *ros_args], cwd=REPO, env=_env(domain), stdout=self._log,
            stderr=subprocess.STDOUT)

    def log(self):
        return self.log_path.read_text(errors='replace')

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10.0)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


def _detection_ms(log, what):
    """The age of the newest valid input when the node tripped, from its log line."""
    found = re.findall(rf'no valid {what} for ([0-9.]+) ms', log)
    assert found, log
    return float(found[0])


def _sec(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


def simulator(domain, ns, log, *args):
    return Proc('aitsm_control.nodes.simulator', domain, ns, log, '--params-file',
                str(CONFIG / 'simulator.yaml'), *args)


def controller(domain, ns, log, *args):
    return Proc('aitsm_control.nodes.controller', domain, ns, log, '--params-file',
                str(CONFIG / 'aitsm.yaml'), '-p', 'reference:=sinusoid', *args)


class Listener(BackgroundNode):
    """joint_states, commands and controller/state, with receive time (steady clock) and
    stamp [s]. Detection is judged on the stamps (the nodes' clocks): this Python listener
    may fall behind three 1 kHz streams on a busy machine, which would add its backlog to
    any receive-time measurement."""

    def __init__(self, domain, namespace):
        super().__init__('listener', namespace, domain)
        self.lock = threading.Lock()
        self.js, self.cmds, self.states = [], [], []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, 'joint_states', self._js, qos)
        self.node.create_subscription(JointState, 'joint_commands', self._cmd, qos)
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._state, qos)
        self.start()

    def _js(self, msg):
        with self.lock:
            self.js.append((time.monotonic(), np.array(msg.effort), _sec(msg.header.stamp)))

    def _cmd(self, msg):
        with self.lock:
            self.cmds.append((time.monotonic(), np.array(msg.effort),
                              _sec(msg.header.stamp)))

    def _state(self, msg):
        s = state_layout.decode_state(np.array(msg.data), msg.layout)
        with self.lock:
            self.states.append((time.monotonic(), s))

    def snap(self, which, since=-math.inf):
        with self.lock:
            return [x for x in getattr(self, which) if x[0] >= since]

    def wait(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return predicate()



@pytest.fixture
def udp_only(monkeypatch):
    """Every participant made from here on (this process and the children) on UDP only."""
    for key, value in UDP_ONLY.items():
        monkeypatch.setenv(key, value)


@pytest.mark.slow
def test_kill_the_simulator_then_the_controller(tmp_path, udp_only):
    """kill -9 the simulator: zero effort within state_timeout, a clean restart with a new
    simulator; then kill -9 the controller: the simulator falls to zero torque."""
    domain, ns = domain_ids(1)[0], _namespace()
    lis = Listener(domain, ns)
    sim = simulator(domain, ns, tmp_path / 'sim1.log')
    ctl = controller(domain, ns, tmp_path / 'ctl.log')
    sim2 = None
    try:
        assert lis.wait(lambda: any(s['t'][0] > 1.5 for _, s in lis.snap('states')[-5:])
                        and len(lis.snap('js')) > 100, START_TIMEOUT), ctl.log() + sim.log()
        sim.kill()
        killed = time.monotonic()
        assert lis.wait(lambda: sum(np.all(e == 0.0) for _, e, _ in lis.snap('cmds', killed))
                        > 100, 10.0)
        cmds = lis.snap('cmds', killed)
        i = next(i for i, (_, e, _) in enumerate(cmds) if np.all(e == 0.0))
        # Zero on every tick after, unless the controller saw a stream again: samples the
        # dead simulator had sent, delivered late to a controller starved of CPU, for
        # longer than state_timeout (seen once in some 20 runs at load 4). Then it must
        # have said so, and be back at zero once they are used up.
        late = [e for _, e, _ in cmds[i:] if np.any(e != 0.0)]
        assert not late or 'joint_states back after' in ctl.log(), ctl.log()
        assert all(np.all(e == 0.0) for _, e, _ in cmds[-100:])
        # Detection as the controller measured it: the age of its newest sample at the trip
        # (what this process received of the dead simulator's last samples says less: a
        # reliable writer's unacknowledged samples die with it).
        assert _detection_ms(ctl.log(), 'JointState') < 1e3 * MARGIN * (TIMEOUT + DT)

        sim2 = simulator(domain, ns, tmp_path / 'sim2.log')
        restarted = time.monotonic()
        assert lis.wait(lambda: any(s['fault'][0] == 0 for _, s in lis.snap('states',
                                                                              restarted)),
                        START_TIMEOUT), ctl.log() + sim2.log()
        assert lis.wait(lambda: lis.snap('states')[-1][1]['t'][0] > 0.5
                        and lis.snap('states')[-1][1]['fault'][0] == 0, 20.0), ctl.log()
        states = [s for _, s in lis.snap('states', restarted)]
        back = next(i for i, s in enumerate(states) if s['fault'][0] == 0)
        assert states[back]['t'][0] < 0.05 and np.all(states[back]['theta'] < 0.01)
        # A simulator starting up on a loaded machine may stall past 10 ms again: more
        # timeouts then, each ending in a clean restart; the law must be running now.
        assert states[-1]['faults'][0] >= 1 and states[-1]['fault'][0] == 0
        assert states[-1]['t'][0] > 0.2
        recent = [e for _, e, _ in lis.snap('cmds')[-200:]]
        assert not all(np.all(e == 0.0) for e in recent)
        assert 'joint_states back after' in ctl.log()

        ctl.kill()
        killed = time.monotonic()
        assert lis.wait(lambda: sum(np.all(e == 0.0) for _, e, _ in lis.snap('js', killed))
                        > 100, 10.0), sim2.log()
        js = lis.snap('js', killed)
        i = next(i for i, (_, e, _) in enumerate(js) if np.all(e == 0.0))
        assert all(np.all(e == 0.0) for _, e, _ in js[i:])       # zero torque from then on
        assert _detection_ms(sim2.log(), 'command') < 1e3 * MARGIN * (0.05 + DT)
        for _, e, _ in lis.snap('cmds'):
            assert np.all(np.isfinite(e)) and np.all(np.abs(e) <= LIMIT)
    finally:
        for p in (ctl, sim, sim2):
            if p is not None:
                p.stop()
        lis.close()
    assert sim2.proc.returncode == 0, sim2.log()


@pytest.mark.slow
def test_a_diverging_simulation_stops_with_an_error_instead_of_publishing_it(tmp_path):
    # RK4 at 0.1 ms is unstable with cables this stiff: the state grows without bound.
    domain, ns = domain_ids(1)[0], _namespace()
    lis = Listener(domain, ns)
    sim = simulator(domain, ns, tmp_path / 'sim.log', '-p', 'hold_until_first_command:=false',
                    '-p', 'cable_stiffness:=[1.0e9, 1.0e9]')
    try:
        code = sim.proc.wait(START_TIMEOUT)
        time.sleep(0.2)
    finally:
        sim.stop()
        lis.close()
    assert code == 3, sim.log()
    assert 'numerical divergence at plant tick' in sim.log()
    assert 'Traceback' not in sim.log()
    for _, e, _ in lis.js:
        assert np.all(np.isfinite(e))


# ============================================================ recorder on a full disk
@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0 or shutil.which('mount') is None,
                    reason='mounting a small tmpfs needs root')
def test_recorder_on_a_full_disk_fails_clearly_and_leaves_a_readable_bag(tmp_path):
    from aitsm_control.recording import bag_io

    mnt = Path(tempfile.mkdtemp(prefix='fulldisk'))
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(mnt)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        mnt.rmdir()
        pytest.skip(f'cannot mount a tmpfs here: {mounted.stderr.strip()}')
    domain = domain_ids(1)[0]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = Node('filler', context=ctx)
        pub = node.create_publisher(Float64MultiArray, '/filler', QoSProfile(
            depth=20000, reliability=ReliabilityPolicy.RELIABLE))
        bag = mnt / 'bag'
        rec = subprocess.Popen(
            [sys.executable, '-m', 'aitsm_control.nodes.recorder', str(bag), '--ros-args',
             '-p', 'topics:=[/filler]', '-p', "controller_node:=''"],
            cwd=REPO, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        deadline = time.monotonic() + START_TIMEOUT
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        payload = Float64MultiArray(data=[float(i) for i in range(500)])   # 4 kB each
        for _ in range(600):                      # 2.4 MB into 1 MB
            pub.publish(payload)
            time.sleep(0.002)
        time.sleep(1.0)
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=60.0)
    finally:
        rclpy.try_shutdown(context=ctx)
        try:
            assert rec.returncode == 1, out
            assert 'No space left on device' in out, out
            assert 'Traceback' not in out, out
            with bag_io.open_bag(bag) as b:           # what was written is readable
                n = b.topics['/filler'].message_count
                got = sum(1 for _ in b.messages('/filler'))
            assert 0 < n == got < 600
        finally:
            subprocess.run(['umount', str(mnt)], check=False)
            mnt.rmdir()
