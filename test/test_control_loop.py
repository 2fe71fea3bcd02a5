"""The controller's ROS-free loop (``aitsm_control.control.control_loop``) and the checks
its measurements pass (``aitsm_control.control.joint_state_check``).

No ROS here: ``loop_rig.LoopRig`` drives a ``ControlLoop`` tick by tick on a clock of the
test's own and collects what each tick returns. The loop's faults (watchdog, stamps,
limits) are tested in ``test_faults.py``, the node around it in ``test_controller_node.py``.
"""

import logging
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from loop_rig import ARM_EFFORT, ARM_Q, DT, JOINTS, REPO, T0_NS, LoopRig, params, sinusoid

from aitsm_control.control import safety, state_layout
from aitsm_control.control.control_loop import ControlLoop
from aitsm_control.control.joint_state_check import (
    JointStateRejected,
    JointStateSelector,
    trajectory_point,
)
from aitsm_control.control.reference_sources import ReferenceSource, SetPoint
from aitsm_control.core import AitsmController, make_controller, make_gains

LOG = 'aitsm_control.control.control_loop'


# ============================================================ measurements
class TestJointStateSelector:
    def test_picks_by_name_in_law_order_and_ignores_extra_joints(self):
        sel = JointStateSelector(JOINTS)
        q = sel.select(['gripper', 'joint2', 'joint1'], [5.0, -0.2, 0.1], [], [1.0, 2.0, 3.0])
        np.testing.assert_array_equal(q, [0.1, -0.2])
        # Same names again (cached index), new values.
        q = sel.select(['gripper', 'joint2', 'joint1'], [5.0, -0.3, 0.4], [0.0] * 3, [])
        np.testing.assert_array_equal(q, [0.4, -0.3])

    @pytest.mark.parametrize('names, position, velocity, effort, phrase', [
        (['joint1'], [0.1], [], [], "missing joint(s) 'joint2'"),
        ([], [], [], [], "missing joint(s) 'joint1', 'joint2'"),
        (['joint1', 'joint2', 'joint1'], [0.1, 0.2, 0.3], [], [], "duplicated joint name(s) "
         "'joint1'"),
        (['joint1', 'joint2'], [0.1], [], [], 'position has 1 entries for 2 names'),
        (['joint1', 'joint2'], [0.1, 0.2], [0.0], [], 'velocity has 1 entries for 2 names'),
        (['joint1', 'joint2'], [0.1, 0.2], [], [1.0, 2.0, 3.0], 'effort has 3 entries'),
        (['joint1', 'joint2'], [math.nan, 0.2], [], [], 'non-finite position joint1=nan'),
        (['joint1', 'joint2'], [0.1, math.inf], [], [], 'non-finite position joint2=inf'),
    ])
    def test_rejects(self, names, position, velocity, effort, phrase):
        sel = JointStateSelector(JOINTS)
        with pytest.raises(JointStateRejected) as info:
            sel.select(names, position, velocity, effort)
        assert phrase in str(info.value)
        q, reason = sel.check(names, position, velocity, effort)
        assert q is None and phrase in reason

    def test_nan_on_an_uncontrolled_joint_is_fine(self):
        q = JointStateSelector(JOINTS).select(['joint1', 'x', 'joint2'], [0.1, math.nan, 0.2])
        np.testing.assert_array_equal(q, [0.1, 0.2])

    def test_effort_of_the_controlled_joints(self):
        sel = JointStateSelector(JOINTS)
        names = ['x', 'joint2', 'joint1']
        sel.select(names, [0.0, 0.1, 0.2], [], [5.0, 2.0, 1.0])
        np.testing.assert_array_equal(sel.effort(names, [5.0, 2.0, 1.0]), [1.0, 2.0])
        assert sel.effort(names, []) is None
        assert sel.effort(names, [0.0, math.nan, 1.0]) is None
        np.testing.assert_array_equal(sel.effort(names, [math.nan, 2.0, 1.0]), [1.0, 2.0])

    def test_cached_names_still_check_values(self):
        sel = JointStateSelector(JOINTS)
        sel.select(JOINTS, [0.1, 0.2])
        with pytest.raises(JointStateRejected, match='non-finite'):
            sel.select(JOINTS, [0.1, math.nan])

    def test_refuses_bad_joint_names(self):
        with pytest.raises(ValueError, match='distinct'):
            JointStateSelector(['a', 'a'])

    def test_trajectory_point(self):
        qd, dqd, ddqd = trajectory_point(JOINTS, ['joint2', 'joint1'], [0.2, 0.1])
        np.testing.assert_array_equal(qd, [0.1, 0.2])
        np.testing.assert_array_equal(dqd, [0.0, 0.0])
        np.testing.assert_array_equal(ddqd, [0.0, 0.0])
        _, dqd, ddqd = trajectory_point(JOINTS, JOINTS, [0, 0], [1.0, 2.0], [3.0, 4.0])
        np.testing.assert_array_equal(dqd, [1.0, 2.0])
        np.testing.assert_array_equal(ddqd, [3.0, 4.0])
        for args, phrase in [
            ((['joint1'], [0.1]), 'missing joint'),
            ((JOINTS, [0.1, math.nan]), 'non-finite positions'),
            ((JOINTS, [0.1, 0.2], [0.0]), 'velocities has 1 entries'),
            ((JOINTS, [0.1, 0.2], [], [math.inf, 0.0]), 'non-finite accelerations'),
            ((JOINTS, [0.1]), 'positions has 1 entries'),
        ]:
            with pytest.raises(JointStateRejected, match=phrase):
                trajectory_point(JOINTS, *args)


# ============================================================ the loop
class RecordingSource(ReferenceSource):
    """A constant reference that records when the loop activates it."""

    def __init__(self, qd, keep_after_fault=False):
        self.qd = np.array(qd, dtype=float)
        self.zero = np.zeros_like(self.qd)
        self.keep_after_fault = keep_after_fault
        self.activations = []   # (now_ns, q, qd, dqd, ddqd), copies

    def activate(self, now_ns, q, qd, dqd, ddqd):
        self.activations.append((now_ns, *(np.array(x) for x in (q, qd, dqd, ddqd))))

    def sample(self, t, now_ns):
        return self.qd, self.zero, self.zero


class BridgeRecordingLaw(AitsmController):
    """The real law, recording any call of ``bridge_gap`` (the loop must never make one)."""

    def __init__(self, gains):
        super().__init__(gains)
        self.bridged = []

    def bridge_gap(self, missed, q_next, tau_held=None):
        self.bridged.append(missed)
        super().bridge_gap(missed, q_next, tau_held)


def _safety_defaults():
    values = {p.name: p.default_value(2) for p in safety.SAFETY_PARAMS}
    return safety.check_safety_values(values, 2, DT)


class TestStart:
    def test_nothing_before_the_first_valid_sample_then_a_bumpless_start(self):
        r = LoopRig()
        assert r.tick() is None and not r.loop.running
        assert not r.feed(q=[math.nan, 0.0])                # refused: nothing to start on
        assert r.tick() is None and r.loop.dropped == 1
        assert r.feed()
        command, state, fault = r.tick()
        assert fault == safety.FAULT_NONE and r.loop.running
        first = r.states[0]
        assert first['t'][0] == 0.0                          # reference time starts here
        assert r.stamp_ns == T0_NS + 2_000_000   # the refused message had the first stamp
        assert first['stamp'][0] == 1 + 2_000_000 * 1e-9     # sec + nanosec * 1e-9
        np.testing.assert_array_equal(first['q'], ARM_Q)
        assert np.all(first['theta'] < 0.01)                 # aitsm theta0 = 0, one tick of (9)
        # Bumpless: the TDE history holds the effort the driver reports, so the first
        # command keeps the holding torque instead of dropping to about 0.
        np.testing.assert_array_equal(first['w_hat'], ARM_EFFORT)
        np.testing.assert_allclose(command, ARM_EFFORT, atol=0.1)
        np.testing.assert_array_equal(first['tau'], command)
        assert first['tick'][0] == 0 and r.loop.states_written == 1

    def test_without_a_reported_effort_the_start_takes_the_last_command(self):
        r = LoopRig()
        r.effort = np.array([])                            # the driver reports no effort
        r.run(1)
        np.testing.assert_array_equal(r.states[0]['w_hat'], [0.0, 0.0])   # none yet: 0
        r.run(50)
        last = r.cmds[-1].copy()
        assert r.loop.request_reset()
        r.run(1)
        np.testing.assert_array_equal(r.states[-1]['w_hat'], last)

    def test_the_first_tick_matches_the_law_stepped_by_hand(self):
        r = LoopRig()
        r.run(1)
        law = make_controller('aitsm', params(), DT)
        law.reset(ARM_Q, ARM_EFFORT)
        qd, dqd, ddqd = sinusoid(params()).sample(0.0, 0)
        np.testing.assert_array_equal(r.cmds[0], law.step(ARM_Q, qd, dqd, ddqd))
        for name, value in law.diagnostics().items():
            if name in r.states[0]:
                np.testing.assert_array_equal(r.states[0][name], value, err_msg=name)


class TestReset:
    def test_reset_restarts_the_law_and_brings_the_built_in_reference_back(self):
        r = LoopRig()
        assert not r.loop.request_reset()          # not running yet: refused, nothing due
        r.run(300)
        assert r.states[-1]['theta'].min() > 0.05  # the arm holds still: the error grows
        r.loop.set_reference(SetPoint([0.1, 0.2], [0.0, 0.0], [0.0, 0.0]))
        r.run(1)
        np.testing.assert_array_equal(r.states[-1]['qd'], [0.1, 0.2])
        np.testing.assert_array_equal(r.states[-1]['dqd'], [0.0, 0.0])
        t_before = r.states[-1]['t'][0]
        assert r.loop.request_reset()
        r.run(1)
        first = r.states[-1]
        assert first['t'][0] == 0.0 < t_before              # reference time restarted
        assert np.all(first['theta'] < 0.05)                # theta0, then one tick of (9)
        np.testing.assert_array_equal(first['w_hat'], ARM_EFFORT)
        np.testing.assert_array_equal(first['qd'], [0.0, 0.0])   # the sinusoid at t = 0
        assert r.loop.reference_override is None

    def test_a_set_point_stays_through_a_fault_and_its_recovery(self):
        r = LoopRig()
        r.run(10)
        r.loop.set_reference(SetPoint([0.1, 0.2], [0.0, 0.0], [0.0, 0.0]))
        r.run(5)
        r.run(20, feed=False)
        assert r.faults[-1] == safety.FAULT_STATE_TIMEOUT
        r.run(20)
        assert r.faults[-1] == safety.FAULT_NONE and r.states[-1]['t'][0] < 0.01  # restarted
        np.testing.assert_array_equal(r.states[-1]['qd'], [0.1, 0.2])

    def test_a_set_point_before_the_start_is_dropped_by_it(self):
        r = LoopRig()
        r.loop.set_reference(SetPoint([0.1, 0.2], [0.0, 0.0], [0.0, 0.0]))
        r.run(1)
        np.testing.assert_array_equal(r.states[-1]['qd'], [0.0, 0.0])
        assert r.loop.reference_override is None


class TestReferenceSources:
    def test_a_source_is_activated_where_it_comes_into_force(self):
        builtin = RecordingSource([0.01, 0.02])
        r = LoopRig()
        r.loop = ControlLoop(make_controller('aitsm', params(), DT), builtin,
                             _safety_defaults())
        r.run(3)
        ((now_ns, q, qd, dqd, ddqd),) = builtin.activations    # at the start: q, at rest
        assert now_ns == round(1.5e-3 * 1e9)
        for x in (q, qd):
            np.testing.assert_array_equal(x, ARM_Q)
        np.testing.assert_array_equal(dqd, [0.0, 0.0])
        np.testing.assert_array_equal(ddqd, [0.0, 0.0])

        override = RecordingSource([0.3, 0.4])                # not kept after a fault
        r.loop.set_reference(override)
        assert override.activations == []                     # at the next tick, not now
        r.run(2)
        ((now_ns, q, qd, _, _),) = override.activations
        assert now_ns == r.now_ns - round(0.5e-3 * 1e9)       # the first of the two ticks
        np.testing.assert_array_equal(qd, builtin.qd)         # what was followed until then
        np.testing.assert_array_equal(r.states[-1]['qd'], override.qd)

        r.run(20, feed=False)                                 # a fault, then a recovery
        r.q = np.array([0.3, 0.2])
        r.run(20)
        assert r.loop.reference_override is None              # dropped: the built-in again,
        assert len(builtin.activations) == 2                  # activated where the arm is
        np.testing.assert_array_equal(builtin.activations[1][1], r.q)
        np.testing.assert_array_equal(builtin.activations[1][2], r.q)
        np.testing.assert_array_equal(r.states[-1]['qd'], builtin.qd)

    def test_a_new_built_in_reference_is_staged(self):
        r = LoopRig()
        r.run(5)
        new = RecordingSource([0.5, 0.6])
        r.loop.stage(reference=new)
        assert r.loop.reference is not new
        r.run(1)
        assert r.loop.reference is new and len(new.activations) == 1
        np.testing.assert_array_equal(r.states[-1]['qd'], new.qd)


class TestParameterSwap:
    def test_staged_gains_take_effect_at_the_next_tick_and_not_before(self):
        r = LoopRig()
        r.run(50)
        old = r.loop.law.gains
        gains = make_gains('aitsm', {**r.values, 'k1': [0.3, 0.5]}, DT)
        r.loop.stage(gains=gains)
        assert r.loop.staged == (gains, None, None) and r.loop.law.gains is old
        r.run(1)
        assert r.loop.law.gains is gains and r.loop.staged == (None, None, None)
        s = r.states[-1]
        np.testing.assert_allclose(s['k_hat'], [0.3, 0.5] * (1.0 + gains.k2 * s['theta']),
                                   rtol=1e-12)

    def test_discarded_sets_never_reach_the_law(self):
        r = LoopRig()
        r.run(5)
        old = r.loop.law.gains
        r.loop.stage(gains=make_gains('aitsm', {**r.values, 'k1': [0.3, 0.5]}, DT),
                     safety_values=safety.check_safety_values(
                         {**r.safety, 'state_timeout': 0.5}, 2, DT))
        r.loop.discard_staged()
        r.run(1)
        assert r.loop.law.gains is old and r.loop.watchdog.timeout == 0.01


class TestTiming:
    def test_stale_ticks_step_on_the_last_sample_and_are_counted(self):
        r = LoopRig()
        r.run(10)
        for _ in range(3):
            r.now += DT
            r.tick()
        assert r.loop.stale_ticks == 3 and r.faults[-3:] == [safety.FAULT_NONE] * 3
        assert [s['stamp'][0] for s in r.states[-4:]] == [r.stamp_ns * 1e-9] * 4

    def test_missed_samples_are_counted_by_stamps_and_the_history_left_alone(self):
        r = LoopRig(law_class=BridgeRecordingLaw)
        base = 1_000_000_000_000
        # samples used: 0, 1, 1 again (a stale tick), 3 (no gap: the stale step filled 2), 6
        for k in (0, 1, None, 3, 6, 7):
            r.now += DT
            if k is not None:
                assert r.feed(stamp_ns=base + k * 1_000_000)
            r.tick()
        assert r.loop.samples_missed == 2      # 4 and 5 were missed
        assert r.loop.law.bridged == []        # hold: the law's history is not touched

    def test_late_ticks_are_counted_once_and_reported(self, caplog):
        r = LoopRig()
        r.run(3)
        with caplog.at_level(logging.WARNING, logger=LOG):
            r.now += DT
            r.feed()
            r.tick(period=DT + 2e-3)           # 2 ms late
        assert r.loop.timing.late_ticks == 1 and r.states[-1]['late_ticks'][0] == 1
        assert r.states[-1]['period'][0] == DT + 2e-3
        assert '1 tick(s) more than 0.5 ms late since the last warning, longest period ' \
               '3.00 ms' in caplog.text
        r.run(3)
        assert r.states[-1]['late_ticks'][0] == 1

    def test_stamp_time_counts_reference_time_in_whole_periods(self):
        r = LoopRig(stamp_time=True)
        rng = np.random.default_rng(7)
        jitter = rng.integers(-400_000, 400_000, size=50)   # +-0.4 ms on a 1 ms grid
        jitter[0] = 0
        for k in range(50):
            r.now += DT
            assert r.feed(stamp_ns=T0_NS + k * 1_000_000 + int(jitter[k]))
            r.record(r.loop.tick(12345, r.now, DT))          # now_ns is not the clock here
        t = np.array([s['t'][0] for s in r.states])
        assert np.array_equal(t, np.arange(50) * DT)         # k * dt, to the bit
        ref = sinusoid(r.values)
        for k in (0, 17, 49):
            np.testing.assert_array_equal(r.states[k]['qd'], ref.sample(k * DT, 0)[0])


class TestSampleChecks:
    def test_a_check_drops_a_measurement_before_the_watchdog_and_the_law(self, caplog):
        def within_one_radian(q, stamp_ns):
            return None if np.all(np.abs(q) <= 1.0) else f'|q| > 1 rad: {q.tolist()!r}'

        r = LoopRig(sample_checks=[within_one_radian])
        r.run(5)
        last_rx = r.loop.watchdog.last_rx
        r.now += DT
        with caplog.at_level(logging.WARNING, logger=LOG):
            assert not r.feed(q=[5.0, 0.0])
        assert r.loop.dropped == 1 and r.loop.samples_received == 5
        assert r.loop.watchdog.last_rx == last_rx              # the watchdog was not fed
        assert 'dropped a JointState (1 so far): |q| > 1 rad: [5.0, 0.0]' in caplog.text
        r.tick()
        np.testing.assert_array_equal(r.states[-1]['q'], ARM_Q)   # not what was dropped
        assert r.states[-1]['dropped'][0] == 1

    def test_the_stamp_order_is_reported_with_its_count(self, caplog):
        r = LoopRig()
        r.run(2)
        with caplog.at_level(logging.WARNING, logger=LOG):
            assert not r.feed(stamp_ns=r.stamp_ns)
        assert ('dropped a JointState (1 so far, 1 of them for their stamp): stamp '
                f'1.{r.stamp_ns - T0_NS:09d} is not later than the last accepted one'
                in caplog.text)


class TestTwoSources:
    """A second source on the same topic, stamped fresher than the driver, with positions
    that are not the arm's: its samples are dropped by their content and never advance the
    stamp order, so the driver's samples keep passing and the law never steps on the
    second source's positions."""

    def test_a_fresher_second_source_never_locks_out_the_driver(self):
        from aitsm_control.control.plausibility import PlausibilityChecker, limits_from
        values = {'max_velocity': [100.0, 100.0], 'encoder_step': [7.85e-4, 7.85e-4],
                  'implausible_limit': 5}
        plausible = PlausibilityChecker(limits_from(values, np.full(2, -np.inf),
                                                    np.full(2, np.inf)))
        r = LoopRig(plausibility=plausible)
        r.run(20)
        arm = np.asarray(ARM_Q)
        other = arm + [0.5, -0.5]
        driver_accepted, other_accepted, stepped_on_other = 0, 0, 0
        for _ in range(500):
            r.now += DT
            r.stamp_ns += 1_000_000
            driver_accepted += r.loop.receive(JOINTS, arm, [], ARM_EFFORT, r.stamp_ns, r.now)
            # Two of the second source's samples per driver sample, stamped later than the
            # driver's next one (the driver's samples are older when they arrive).
            for k in (1, 2):
                other_accepted += r.loop.receive(JOINTS, other, [], ARM_EFFORT,
                                                 r.stamp_ns + 1_000_000 + k * 300_000, r.now)
            out = r.loop.tick(r.stamp_ns, r.now, DT)
            stepped_on_other += bool(np.allclose(out[1][state_layout.FIELD_INDEX['q']],
                                                 other))
        assert driver_accepted == 500 and other_accepted == 0
        assert stepped_on_other == 0
        assert r.loop.dropped_stamp_not_increasing == 0
        assert r.loop.dropped == 1000


class TestSuspend:
    def test_a_suspended_input_is_a_fault_until_a_sample_is_accepted(self, caplog):
        r = LoopRig(fault_hold_time=0.005)
        r.run(50)
        assert r.faults[-1] == safety.FAULT_NONE and np.any(r.cmds[-1] != 0.0)
        last_healthy = r.cmds[-1].copy()
        with caplog.at_level(logging.ERROR, logger=LOG):
            r.loop.suspend('2 publishers on /joint_states with conflicting samples')
            for _ in range(8):               # no new sample: the law does not step on it
                r.now += DT
                r.tick()
        assert r.faults[-8:] == [safety.FAULT_IMPLAUSIBLE] * 8
        # The last healthy command for fault_hold_time (5 ms), then zero.
        np.testing.assert_array_equal(r.cmds[-8:-3], [last_healthy] * 5)
        np.testing.assert_array_equal(r.cmds[-3:], np.zeros((3, 2)))
        assert r.loop.suspended.startswith('2 publishers')
        assert 'implausible JointStates (2 publishers on /joint_states' in caplog.text
        r.run(1)                             # a sample accepted: the law restarts
        assert r.loop.suspended is None
        r.run(20)
        assert r.faults[-1] == safety.FAULT_NONE and r.loop.implausible_faults == 1


class TestBuffers:
    def test_the_command_and_the_state_are_written_in_place(self):
        state = np.zeros((len(state_layout.FIELDS), 2))
        command = np.zeros(2)
        law = make_controller('aitsm', params(), DT)
        loop = ControlLoop(law, sinusoid(params()), _safety_defaults(), state_out=state,
                           command_out=command)
        loop.receive(JOINTS, list(ARM_Q), [], list(ARM_EFFORT), T0_NS, 0.0)
        out_command, out_state, _ = loop.tick(0, 0.0, 0.0)
        assert out_command is command and out_state is state
        assert np.all(command != 0.0)
        np.testing.assert_array_equal(state[state_layout.FIELD_INDEX['tau']], command)

    @pytest.mark.parametrize('name, value, phrase', [
        ('state_out', np.zeros((3, 2)), 'state_out must be a writeable C-contiguous float64 '
         'array of shape (23, 2), got ndarray (3, 2) float64'),
        ('command_out', np.zeros(2, dtype=np.float32), 'command_out must be a writeable '
         'C-contiguous float64 array of shape (2,), got ndarray (2,) float32'),
        ('command_out', [0.0, 0.0], 'command_out must be a writeable C-contiguous float64 '
         'array of shape (2,), got list None'),
    ])
    def test_buffers_of_the_wrong_shape_or_type_are_refused(self, name, value, phrase):
        law = make_controller('aitsm', params(), DT)
        with pytest.raises(ValueError) as info:
            ControlLoop(law, sinusoid(params()), _safety_defaults(), **{name: value})
        assert phrase in str(info.value)


def test_import_does_not_load_rclpy():
    code = (
        'import sys\n'
        'import aitsm_control.control.control_loop\n'
        'import aitsm_control.control.reference_sources\n'
        "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    res = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
