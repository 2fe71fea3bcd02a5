"""Parameters under fuzz: random sets against an in-process controller (real rclpy).

Hypothesis sends random values of random types (bool, int, float with NaN, inf and huge
values, str, lists of mixed types and of any length) for random parameters, one at a time
(``set_parameters``, what ``ros2 param set`` calls), as one atomic set
(``set_parameters_atomically``), and straight into the node's on-set callback. Checked:

- nothing raises out of rclpy's set path or the callback;
- a refused set changes nothing: every parameter value, what is staged in the loop, the
  law's gains in force after the next tick, and the safety values;
- an accepted set is applied whole: every value it named is in force after the next tick.
"""

import math
import random

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.context import Context
from rclpy.parameter import Parameter

from aitsm_control.control import safety
from aitsm_control.core import SPECS
from aitsm_control.nodes.controller import ControllerNode
from aitsm_control.trials.trial_nodes import domain_ids

NAMES = sorted({s.name for s in SPECS['aitsm']} | {
    'reference_amplitude', 'reference_period', 'reference_offset', 'controller_type',
    'rate_hz', 'command_format'} | set(safety.SAFETY_PARAM_NAMES))

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, 1e-300, 1e300, -1e300, 0.5, 1.0, 2.0, 0.01, 40.0, 1000.0]),
    st.text(max_size=5),
)
homogeneous_lists = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=4),
    st.lists(st.sampled_from([0.001, 0.1, 0.5, 1.0, 5.0, 20.0, 40.0, math.inf, -math.inf]),
             max_size=4),
    st.lists(st.integers(min_value=-10, max_value=10**6), max_size=4),
    st.lists(st.booleans(), max_size=3),
    st.lists(st.text(max_size=3), max_size=3),
)
mixed_lists = st.lists(st.one_of(st.integers(-5, 5), st.floats(width=64), st.booleans(),
                                 st.text(max_size=2)), min_size=1, max_size=4)
# Values that are often valid, so that accepted sets are exercised too.
plausible = st.one_of(st.lists(st.floats(0.001, 50.0), min_size=2, max_size=2),
                      st.floats(0.01, 0.99), st.sampled_from([0.003, 0.01, 0.05]))
values = st.one_of(scalars, homogeneous_lists, mixed_lists, plausible, plausible)
parameter = st.tuples(st.sampled_from(NAMES), values)


def _to_parameter(name, value):
    """An rclpy Parameter as a service request would carry it (None if rclpy cannot)."""
    try:
        return Parameter(name, value=value)
    except (TypeError, ValueError, OverflowError):
        return None


@pytest.fixture(scope='module')
def node():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_ids(1)[0])
    n = ControllerNode(context=ctx, namespace=f'/z{random.getrandbits(32):08x}')
    n._timer.cancel()   # ticks are run by hand: apply_staged is what a tick does first
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _snapshot(node):
    node.loop.apply_staged()    # what the next tick does
    params = {name: _plain(node.get_parameter(name).value) for name in NAMES}
    law = {k: _plain(v) for k, v in vars(node.loop.law.gains).items()}
    s = node.loop.safety
    saf = (s.state_timeout, s.effort_rate_limit.tolist(), s.position_lower.tolist(),
           s.position_upper.tolist(), node.loop.watchdog.timeout)
    return params, law, saf


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _same(a, b):
    """Equality that treats NaN as equal to NaN (a stored NaN must stay a NaN)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _applied(node, sent):
    """Every value of an accepted set is in force (ints of double parameters as floats)."""
    params, _, _ = _snapshot(node)
    for p in sent:
        got, want = params[p.name], _plain(p.value)
        if isinstance(got, list) and isinstance(want, (int, float)) and \
                not isinstance(want, bool):
            want = [float(want)] * len(got)  # one number for a per-joint parameter
        if isinstance(want, list):
            want = [float(x) if isinstance(x, int) and not isinstance(x, bool)
                    and isinstance(g, float) else x for x, g in zip(want, got, strict=False)]
        elif isinstance(want, int) and not isinstance(want, bool) and isinstance(got, float):
            want = float(want)
        assert _same(got, want), (p.name, got, want)


def _restore(node, before):
    params = before[0]
    node.set_parameters_atomically([Parameter(k, value=v) for k, v in params.items()
                                    if k not in ('controller_type', 'rate_hz',
                                                 'command_format', 'joint_names', 'eta')])
    assert _same(_snapshot(node), before)


FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@FUZZ
@given(sets=st.lists(parameter, min_size=1, max_size=4))
def test_set_parameters_one_by_one(node, sets):
    before = _snapshot(node)
    for name, value in sets:
        p = _to_parameter(name, value)
        if p is None:
            continue
        snap = _snapshot(node)
        (result,) = node.set_parameters([p])
        if result.successful:
            _applied(node, [p])
        else:
            assert result.reason
            assert _same(_snapshot(node), snap), (name, value, result.reason)
    _restore(node, before)


@FUZZ
@given(sets=st.lists(parameter, min_size=1, max_size=5, unique_by=lambda x: x[0]))
def test_set_parameters_atomically_is_all_or_nothing(node, sets):
    params = [p for p in (_to_parameter(n, v) for n, v in sets) if p is not None]
    if not params:
        return
    before = _snapshot(node)
    result = node.set_parameters_atomically(params)
    if result.successful:
        _applied(node, params)
        _restore(node, before)
    else:
        assert result.reason
        assert _same(_snapshot(node), before), result.reason


@FUZZ
@given(sets=st.lists(parameter, min_size=1, max_size=5))
def test_the_callback_itself_never_raises(node, sets):
    """Straight into the on-set callback, past rclpy's type and read-only checks."""
    params = [p for p in (_to_parameter(n, v) for n, v in sets) if p is not None]
    if not params:
        return
    before = _snapshot(node)
    staged = node.loop.staged
    result = node.params.on_set(params)
    assert isinstance(result.successful, bool)
    if not result.successful:
        assert result.reason
        assert node.loop.staged == staged   # nothing staged
    # The callback only stages; rclpy stores the values after it. Drop what was staged.
    node.loop.discard_staged()
    assert _same(_snapshot(node), before)


def test_known_refusals_leave_everything_unchanged(node):
    before = _snapshot(node)
    for name, value in [('gamma1', math.nan), ('k1', [math.inf, 0.1]), ('k1', [0.1]),
                        ('mu2', [1.0, 1.0]), ('effort_limit', [1e400, 40.0]),
                        ('state_timeout', -0.01), ('effort_rate_limit', [math.nan, 0.0]),
                        ('position_limits_upper', [math.nan, 1.0]),
                        ('position_limits_upper', [-math.inf, 1.0]), ('k1', ['a', 'b']),
                        ('theta0', [0.5, 0.5]), ('velocity_cutoff_hz', 1e300)]:
        (result,) = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful, (name, value)
        assert _same(_snapshot(node), before), (name, value)
    # One bad value refuses the whole atomic set, safety and gains together.
    result = node.set_parameters_atomically([Parameter('k1', value=[0.3, 0.5]),
                                             Parameter('state_timeout', value=0.05),
                                             Parameter('gamma1', value=1.0)])
    assert not result.successful
    assert _same(_snapshot(node), before)
    result = node.set_parameters_atomically([Parameter('k1', value=[0.3, 0.5]),
                                             Parameter('state_timeout', value=0.05)])
    assert result.successful, result.reason
    _, law, saf = _snapshot(node)
    assert law['k1'] == [0.3, 0.5] and saf[0] == 0.05 and saf[-1] == 0.05
    _restore(node, before)
