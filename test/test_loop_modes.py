"""The control loop's modes (``aitsm_control.control.loop_modes``): every transition of the
table, on the machine alone and through a ``ControlLoop`` on the test's own clock."""

import sys

import numpy as np
import pytest
from loop_rig import LoopRig

from aitsm_control.control import safety
from aitsm_control.control.loop_modes import (
    TRANSITIONS,
    IllegalTransition,
    LoopModes,
    Mode,
    Restart,
)

EVENTS = ('sample', 'started', 'fault', 'healthy', 'reset')


def _in(mode):
    """A machine brought to ``mode`` by legal events."""
    m = LoopModes()
    path = {Mode.WAITING: (), Mode.STARTING: ('sample',),
            Mode.RUNNING: ('sample', 'started'),
            Mode.FAULT: ('sample', 'started', 'fault'),
            Mode.RESTARTING: ('sample', 'started', 'reset')}[mode]
    for event in path:
        if event == 'fault':
            m.fault(safety.FAULT_STATE_TIMEOUT, 1.0)
        else:
            m.go(event)
    assert m.mode == mode
    return m


@pytest.mark.parametrize('mode', list(Mode))
@pytest.mark.parametrize('event', EVENTS)
def test_every_event_in_every_mode_follows_the_table_or_is_refused(mode, event):
    m = _in(mode)
    if (mode, event) in TRANSITIONS:
        m.go(event)
        assert m.mode == TRANSITIONS[(mode, event)]
    else:
        with pytest.raises(IllegalTransition, match=f"'{event}' in mode {mode.name.lower()}"):
            m.go(event)
        assert m.mode == mode          # a refused event changes nothing


def test_a_fault_keeps_its_start_while_it_lasts_and_reports_its_duration():
    m = _in(Mode.RUNNING)
    assert m.fault_age(5.0) == 0.0
    m.fault(safety.FAULT_STATE_TIMEOUT, 2.0)
    m.fault(safety.FAULT_IMPLAUSIBLE, 2.5)     # another cause: the same fault goes on
    assert m.fault_since == 2.0 and m.fault_code == safety.FAULT_IMPLAUSIBLE
    assert m.fault_age(2.75) == pytest.approx(0.75)
    m.end_fault(3.0)
    assert m.mode == Mode.RESTARTING and m.restart == Restart.RESUME
    assert m.last_fault_duration == pytest.approx(1.0) and m.fault_code == 0
    assert m.fault_age(4.0) == 0.0
    m.go('started')
    m.fault(safety.FAULT_LAW, 7.0)             # a new fault starts its own clock
    assert m.fault_since == 7.0


def test_a_reset_during_a_fault_waits_for_its_end_and_is_the_restart():
    m = _in(Mode.FAULT)
    m.go('reset')
    assert m.mode == Mode.FAULT
    m.end_fault(2.0)
    assert m.mode == Mode.RESTARTING and m.restart == Restart.RESET
    m.go('started')
    m.fault(1, 3.0)
    m.end_fault(3.1)
    assert m.restart == Restart.RESUME         # the pending reset was used up


def test_the_first_start_is_a_start_and_a_reset_while_running_a_reset():
    m = _in(Mode.STARTING)
    assert m.restart == Restart.START and not m.started
    m.go('started')
    assert m.started and m.transitions == 2
    m.go('reset')
    assert m.mode == Mode.RESTARTING and m.restart == Restart.RESET


class TestThroughTheLoop:
    def test_waiting_starting_running_fault_restarting_running(self):
        r = LoopRig()
        assert r.loop.mode == Mode.WAITING and r.tick() is None      # nothing to command
        r.feed()
        assert r.loop.mode == Mode.STARTING
        r.now += 0.0005
        r.tick()
        assert r.loop.mode == Mode.RUNNING
        # The start takes over from the torque the drive reports: no bump.
        np.testing.assert_array_equal(r.states[-1]['w_hat'], r.effort)
        r.run(50)
        r.run(15, feed=False)
        assert r.loop.mode == Mode.FAULT
        r.run(9)                 # back, but not yet for state_timeout without a gap
        assert r.loop.mode == Mode.FAULT
        r.run(5)
        assert r.loop.mode == Mode.RUNNING and r.loop.modes.transitions == 5

    def test_a_reset_request_before_the_start_is_refused(self):
        r = LoopRig()
        assert not r.loop.request_reset()
        r.run(3)
        assert r.loop.request_reset() and r.loop.mode == Mode.RESTARTING
        r.run(1)
        assert r.loop.mode == Mode.RUNNING and r.states[-1]['t'][0] < 0.001


def test_the_modes_import_no_ros():
    import subprocess

    code = ('import sys, aitsm_control.control.loop_modes, aitsm_control.control.control_loop;'
            'sys.exit(int("rclpy" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0
