"""The ROS-free control loop returns to normal after bursts of finite but absurd input.

Hypothesis drives ``ControlLoop`` (the controller node's loop) on the simulated arm
(``FlexibleJointArm``, the simulator node's plant), one JointState and one tick per
millisecond, with the shipped gains and the default plausibility rules. Between normal
stretches it sends bursts of 1-50 ms of one of:

- samples: positions far outside the envelope (up to 1e308), or inside it but wrong
  (a bogus pose, which the plausibility rules cannot tell from a real one at first);
- references: positions, velocities or accelerations up to 1e300;
- gain sets: 1-3 gains at their bounds or anywhere in their valid range (staged as the
  node stages an accepted parameter change), or beyond the bounds (refused, as the node
  refuses them: nothing is staged).

After the last burst the shipped gains are back in force. The property: within the
recovery window the loop is back to normal tracking, and in its last second every tick
is fault-free, unsaturated and tracks within 1 deg. The window is long (15 s) because a
burst of extreme but valid gains can throw the simulated arm far (up to 100 deg was seen),
and the paper's gains bring it back slowly, as after the start-up sag; what the test
rules out is a loop that stays saturated, faulted or dead.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from loop_rig import CONFIG, JOINTS

from aitsm_control.control import safety, state_layout
from aitsm_control.control.control_loop import ControlLoop
from aitsm_control.control.plausibility import PlausibilityChecker, PlausibilityLimits
from aitsm_control.control.reference_sources import ReferenceSource, SinusoidSource
from aitsm_control.core import (
    CONTROLLER_CLASSES,
    SPECS,
    SinusoidReference,
    load_params_file,
    make_gains,
)
from aitsm_control.plant import FlexibleJointArm, load_simulator_params

DT = 0.001
START_NS = 1_000_000_000
WARM_UP = 300        # ticks of normal tracking before the first burst
GAP = 200            # normal ticks between bursts
RECOVERY = 15_000    # ticks after the last burst
CHECK = 1_000        # the last ticks of the recovery, where all must be normal
_QD = state_layout.FIELD_INDEX['qd']


class BurstSource(ReferenceSource):
    """The built-in sinusoid, or an absurd point while a burst is on."""

    def __init__(self, inner):
        self.inner = inner
        self.bad = None

    def activate(self, now_ns, q, qd, dqd, ddqd):
        self.inner.activate(now_ns, q, qd, dqd, ddqd)

    def sample(self, t, now_ns):
        return self.bad if self.bad is not None else self.inner.sample(t, now_ns)


def _loop(kind):
    values = load_params_file(CONFIG / f'{kind}.yaml')
    gains = make_gains(kind, values, DT)
    reference = BurstSource(SinusoidSource(SinusoidReference(
        values['reference_amplitude'], values['reference_period'],
        values['reference_offset'])))
    limits = safety.check_safety_values(
        {p.name: p.default_value(2) for p in safety.SAFETY_PARAMS}, 2, DT)
    loop = ControlLoop(
        CONTROLLER_CLASSES[kind](gains), reference, limits, stamp_time=True,
        plausibility=PlausibilityChecker(PlausibilityLimits.default(2), JOINTS),
        reference_plausibility=PlausibilityChecker(PlausibilityLimits.default(2), JOINTS,
                                                   jumps=False))
    return loop, reference, gains


def _run(kind, bursts):
    """Run the plan; returns per tick (command, fault, true q, qd) and the loop."""
    loop, reference, gains = _loop(kind)
    arm = FlexibleJointArm(load_simulator_params(CONFIG / 'simulator.yaml'), dt=DT)
    arm.reset(np.zeros(2))   # at rest on the reference's start, so tracking starts normal
    plan = []                # per tick: (what, payload) or None
    plan += [None] * WARM_UP
    for what, ticks, payload in bursts:
        plan += [(what, payload)] * ticks + [None] * GAP
    plan += [None] * RECOVERY
    tau, faults, q_true, qd = (np.empty((len(plan), 2)), np.empty(len(plan), int),
                               np.empty((len(plan), 2)), np.empty((len(plan), 2)))
    staged = False
    stamp = START_NS
    for k, step in enumerate(plan):
        what, payload = step if step is not None else (None, None)
        q, dq, effort = arm.measure()
        if what == 'sample':
            q = payload
        reference.bad = payload if what == 'reference' else None
        if what == 'gains' and not staged:
            loop.stage(gains=payload)
            staged = True
        elif what != 'gains' and staged:
            loop.stage(gains=gains)     # the shipped gains back
            staged = False
        stamp += 1_000_000
        loop.receive(JOINTS, q.tolist(), dq.tolist(), effort.tolist(), stamp, k * DT)
        command, state, fault = loop.tick(stamp, k * DT, DT if k else 0.0)
        tau[k], faults[k], q_true[k], qd[k] = command, fault, arm.q, state[_QD]
        arm.step(command)
    return tau, faults, q_true, qd, loop


absurd = st.floats(1e3, 1e308) | st.sampled_from([1e6, 1e300])
signed_absurd = st.tuples(absurd, st.sampled_from([-1.0, 1.0])).map(lambda x: x[0] * x[1])
wrong_pose = st.floats(-12.0, 12.0).filter(lambda x: abs(x) > 0.2)
sample_burst = st.tuples(st.just('sample'), st.integers(1, 50),
                         st.lists(signed_absurd | wrong_pose, min_size=2, max_size=2)
                         .map(np.array))
reference_burst = st.tuples(
    st.just('reference'), st.integers(1, 50),
    st.tuples(*[st.lists(signed_absurd | st.floats(-0.5, 0.5), min_size=2, max_size=2)
                for _ in range(3)]).map(lambda p: tuple(np.array(x) for x in p)))


@st.composite
def gain_burst(draw, kind):
    """1-3 per-joint gains at a bound, anywhere in range, or beyond the upper bound."""
    specs = [s for s in SPECS[kind] if s.kind == 'per_joint' and s.upper is not None]
    chosen = draw(st.lists(st.sampled_from(specs), min_size=1, max_size=3,
                           unique_by=lambda s: s.name))
    values = load_params_file(CONFIG / f'{kind}.yaml')
    for spec in chosen:
        lo = spec.lower if spec.lower is not None else 0.0
        value = draw(st.sampled_from([spec.upper, spec.upper * 10.0, 1e300, max(lo, 1e-6)])
                     | st.floats(max(lo, 1e-6), spec.upper))
        values[spec.name] = [value] * 2
    try:
        gains = make_gains(kind, values, DT)
    except ValueError:
        gains = None     # refused, as the node refuses it: nothing reaches the loop
    return 'gains', draw(st.integers(1, 50)), gains


@st.composite
def plans(draw):
    kind = draw(st.sampled_from(['aitsm', 'itsm']))
    bursts = draw(st.lists(sample_burst | reference_burst | gain_burst(kind), min_size=1,
                           max_size=3))
    # A refused gain set is a normal stretch for the loop.
    return kind, [b if b[2] is not None else ('none', b[1], None) for b in bursts]


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(plan=plans())
def test_the_loop_returns_to_normal_after_bursts_of_absurd_input(plan):
    kind, bursts = plan
    tau, faults, q_true, qd, loop = _run(kind, bursts)
    last = slice(len(tau) - CHECK, len(tau))
    limit = loop.law.gains.effort_limit
    assert np.all(faults[last] == safety.FAULT_NONE), sorted(set(faults[last].tolist()))
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
    assert np.all(np.abs(tau[last]) < limit), 'saturated after the recovery'
    error = np.degrees(np.abs(qd[last] - q_true[last]))
    assert error.max() < 1.0, f'tracking error {error.max():.2f} deg after the recovery'
    # Not dead: joint 1 holds itself against gravity (some 10 N m).
    assert np.all(np.abs(tau[last, 0]) > 1.0)


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_without_bursts_the_loop_tracks_from_the_start(kind):
    # The rig itself: the property's thresholds hold for plain tracking, from tick 0.
    tau, faults, q_true, qd, loop = _run(kind, [])
    assert np.all(faults == safety.FAULT_NONE)
    assert np.degrees(np.abs(qd - q_true)).max() < 1.0
    assert np.abs(tau).max() < 15.0
    assert loop.dropped == loop.law_faults == loop.implausible_references == 0


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_three_samples_of_1e6_are_dropped_and_nothing_else_happens(kind):
    # The first case of the issue: three samples at 1e6 rad. They are dropped (fewer than
    # implausible_limit: no fault), the law steps on the last good sample, and tracking
    # is as without them.
    clean = _run(kind, [('none', 3, None)])
    tau, faults, q_true, qd, loop = _run(kind, [('sample', 3, np.array([1e6, 1e6]))])
    assert loop.plausibility.dropped == 3 and loop.implausible_faults == 0
    assert np.all(faults == safety.FAULT_NONE) and loop.law_faults == 0
    np.testing.assert_allclose(q_true, clean[2], atol=math.radians(0.2))
