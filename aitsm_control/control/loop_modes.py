"""The control loop's modes as one state machine (ROS-free).

:class:`~aitsm_control.control.control_loop.ControlLoop` is always in one of five
:class:`Mode` s, and every change of mode goes through :meth:`LoopModes.go`, which checks it
against :data:`TRANSITIONS`, the one table of them:

=========== ================================ ======================================
mode        what a tick does                 left by
=========== ================================ ======================================
waiting     nothing (no command is sent      an accepted sample -> starting
            before the first valid sample)
starting    starts the law at the sample,    the start -> running
            from the effort it reports
running     steps the law                    a fault -> fault; a reset -> restarting
fault       holds the last healthy command   the input is healthy again -> restarting
            for ``fault_hold_time``, then
            zero
restarting  restarts the law (resume or      the restart -> running; a fault -> fault
            reset, :class:`Restart`)
=========== ================================ ======================================

A fault is a joint_states timeout, implausible or suspended input, or a faulted step of the
law. What the restart after it does is decided by the loop from how long the fault lasted
and how far the arm is from the setpoint in force (``docs/safety.md``, "Faults and
restarts"): a *resume* keeps the setpoint, a *re-hold* holds where the arm is.

>>> modes = LoopModes()
>>> modes.go('sample')
>>> modes.go('started')
>>> modes.mode.name
'RUNNING'
>>> modes.fault(1, 0.50); modes.fault(1, 0.51); modes.fault_age(0.53)
0.03
>>> modes.go('healthy'); modes.mode.name, modes.restart.name
('RESTARTING', 'RESUME')
"""

import enum

__all__ = ['Mode', 'Restart', 'TRANSITIONS', 'LoopModes', 'IllegalTransition']


class Mode(enum.IntEnum):
    """The loop's mode; its value is what ``diagnostics`` and the state row report."""

    WAITING = 0
    STARTING = 1
    RUNNING = 2
    FAULT = 3
    RESTARTING = 4


class Restart(enum.IntEnum):
    """What the next (re)start of the law does.

    - ``START``: the first start. The law is reset at the sample, its torque history at the
      effort the drive reports (the holding torque of a drive that holds the arm); the
      built-in reference comes into force at the measured position.
    - ``RESUME``: after a fault. The law is reset at the sample, its torque history at the
      last healthy command (what the drive applied while the loop was healthy, not the
      zeros of a long fault); the loop then keeps the setpoint in force if the fault was
      short and the arm is near it, and else holds where the arm is.
    - ``RESET``: asked for (``~/reset``). As ``START``, the reference time from 0 and the
      built-in reference back in force.
    """

    START = 0
    RESUME = 1
    RESET = 2


#: Every legal change of mode: ``(mode, event) -> mode``.
TRANSITIONS = {
    (Mode.WAITING, 'sample'): Mode.STARTING,
    (Mode.STARTING, 'started'): Mode.RUNNING,
    (Mode.RUNNING, 'fault'): Mode.FAULT,
    (Mode.RUNNING, 'reset'): Mode.RESTARTING,
    (Mode.FAULT, 'fault'): Mode.FAULT,
    (Mode.FAULT, 'healthy'): Mode.RESTARTING,
    (Mode.FAULT, 'reset'): Mode.FAULT,
    (Mode.RESTARTING, 'started'): Mode.RUNNING,
    (Mode.RESTARTING, 'fault'): Mode.FAULT,
    (Mode.RESTARTING, 'reset'): Mode.RESTARTING,
}


class IllegalTransition(RuntimeError):
    """An event that :data:`TRANSITIONS` does not allow in the current mode (a bug)."""


class LoopModes:
    """The mode, the fault in force and the kind of the next restart.

    Attributes
    ----------
    mode : Mode
    restart : Restart
        What the next ``starting`` / ``restarting`` tick does.
    fault_code : int
        The fault code in force (``safety.FAULT_*``), 0 outside ``fault``.
    fault_since : float or None [s]
        When the fault in force began, on the watchdog's clock.
    last_fault_duration : float or None [s]
        How long the last fault lasted, set when it ended.
    transitions : int
        Changes of mode since construction.
    """

    def __init__(self):
        self.mode = Mode.WAITING
        self.restart = Restart.START
        self.fault_code = 0
        self.fault_since = None
        self.last_fault_duration = None
        self.transitions = 0
        self._reset_pending = False

    @property
    def started(self):
        """bool: the law has started once (running, fault or restarting)."""
        return self.mode >= Mode.RUNNING

    def go(self, event):
        """Apply ``event`` (``'sample'``, ``'started'``, ``'fault'``, ``'healthy'``,
        ``'reset'``).

        Raises
        ------
        IllegalTransition
            If :data:`TRANSITIONS` has no entry for the mode and the event.
        """
        try:
            new = TRANSITIONS[(self.mode, event)]
        except KeyError:
            raise IllegalTransition(f'{event!r} in mode {self.mode.name.lower()}') from None
        if event == 'reset':
            # In fault the reset waits for the fault to end; restarting turns into a reset.
            self._reset_pending = new == Mode.FAULT
            if new == Mode.RESTARTING:
                self.restart = Restart.RESET
        elif event == 'healthy':
            self.restart = Restart.RESET if self._reset_pending else Restart.RESUME
            self._reset_pending = False
        if new != self.mode:
            self.transitions += 1
        self.mode = new

    def fault(self, code, now):
        """A fault (``code``) at ``now`` [s]; the start of the fault is kept while it lasts."""
        if self.mode != Mode.FAULT:
            self.fault_since = now
        self.go('fault')
        self.fault_code = int(code)

    def end_fault(self, now):
        """The input is healthy again at ``now``: ``fault -> restarting``."""
        self.last_fault_duration = self.fault_age(now)
        self.go('healthy')
        self.fault_code = 0

    def fault_age(self, now):
        """Time since the fault in force began [s] (0 outside a fault)."""
        if self.mode != Mode.FAULT or self.fault_since is None:
            return 0.0
        return round(now - self.fault_since, 12)
