"""control.safety: the stamp rule (ahead of the clock, one stray stamp) and the start-up seed."""

import math

import numpy as np
import pytest

from aitsm_control.control.safety import (
    STAMP_RELOCK,
    STAMP_TOLERANCE_S,
    StampOrder,
    seed_effort,
)

MS = 1_000_000  # ns


def test_defaults():
    assert STAMP_TOLERANCE_S == 0.05 and STAMP_RELOCK == 3


def test_increasing_stamps_are_accepted_and_repeats_refused():
    order = StampOrder()
    assert order.accept(1 * MS) and order.accept(2 * MS)
    assert not order.accept(2 * MS) and order.reason == 'not later than the last accepted one'
    assert not order.accept(1 * MS)
    assert order.not_later == 2 and order.last == 2 * MS


def test_a_stamp_ahead_of_the_clock_is_refused_and_not_remembered():
    order = StampOrder(tolerance=0.05)
    now = 10_000 * MS
    assert order.accept(now - 1 * MS, now)
    assert order.accept(now + 50 * MS, now + 1 * MS)          # 49 ms ahead: within
    stray = (2**31 - 1) * 1_000_000_000                          # sec = 2^31 - 1
    assert not order.accept(stray, now + 2 * MS)
    assert order.reason.endswith('s ahead of the clock (tolerance 0.05 s)')
    assert order.ahead == 1 and order.last == now + 50 * MS


def test_one_stray_stamp_never_locks_out_the_driver():
    # Without a clock (or one ahead by less than the tolerance), the stray stamp is accepted;
    # the driver's genuine, increasing stamps behind it are taken up at the third.
    order = StampOrder()
    for k in range(1, 11):
        assert order.accept(k * MS)
    assert order.accept((2**31 - 1) * 1_000_000_000)
    accepted = [order.accept(k * MS) for k in range(11, 31)]
    assert accepted == [False, False] + [True] * 18
    assert order.relocks == 1 and order.not_later == 2
    # A stray stamp every 100 samples costs two samples each time, never a lock-out.
    for k in range(31, 1031):
        stamp = (2**31 - 1 + k) * 1_000_000_000 if k % 100 == 0 else k * MS
        order.accept(stamp)
    assert order.relocks == 11 and order.not_later == 22


def test_an_admitted_stamp_is_remembered_only_when_committed():
    order = StampOrder()
    assert order.accept(10 * MS)
    assert order.admit(20 * MS) and order.last == 10 * MS       # admitted, not remembered
    assert order.admit(11 * MS)                                 # so an older one still passes
    order.commit(11 * MS)
    assert order.last == 11 * MS
    assert not order.admit(11 * MS) and order.not_later == 1
    assert order.relocks == 0


def test_repeated_or_decreasing_stamps_never_relock():
    # A run must increase among itself: a stream stuck at one stamp stays refused.
    order = StampOrder()
    assert order.accept(100 * MS)
    assert not any(order.accept(50 * MS) for _ in range(20))
    assert not any(order.accept((50 - k) * MS) for k in range(20))
    assert order.relocks == 0


@pytest.mark.parametrize('kwargs, message', [
    ({'tolerance': -1.0}, 'tolerance'), ({'tolerance': math.inf}, 'tolerance'),
    ({'relock': 0}, 'relock'), ({'relock': True}, 'relock'), ({'relock': 2.0}, 'relock'),
])
def test_bad_stamp_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        StampOrder(**kwargs)


LIMIT = [40.0, 40.0]


def test_seed_is_the_reported_holding_torque():
    tau0, reason = seed_effort([10.15, -1.77], LIMIT)
    np.testing.assert_array_equal(tau0, [10.15, -1.77])
    assert reason is None
    tau0, reason = seed_effort([10.15, -1.77], LIMIT, holding_max=[15.0, 5.0])
    assert reason is None


@pytest.mark.parametrize('effort, holding_max, fragment', [
    (None, None, 'reports no effort'),
    ([], None, 'reports no effort'),
    ([1e308, 0.0], None, 'at or beyond effort_limit [40.0, 40.0] (wrong units'),
    ([1000.0, 2.0], None, 'at or beyond effort_limit'),
    ([10.0, -40.0], None, 'at or beyond effort_limit'),
    ([math.nan, 0.0], None, 'is not finite'),
    ([10.0], None, 'has 1 values for 2 joints'),
    ([20.0, 2.0], [15.0, 5.0], 'above the largest holding torque [15.0, 5.0]'),
])
def test_implausible_effort_seeds_zero_and_says_why(effort, holding_max, fragment):
    tau0, reason = seed_effort(effort, LIMIT, holding_max)
    np.testing.assert_array_equal(tau0, [0.0, 0.0])
    assert fragment in reason and reason.endswith('TDE starts from zero torque')
