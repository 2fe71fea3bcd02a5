"""The controller's loop without ROS: measurements in, one command and one state row out.

:class:`ControlLoop` is what the controller does between a ``JointState`` and a command,
with no node around it (as control_toolbox's ``Pid`` is to ``PidROS``). The node
subscribes, publishes, declares parameters and reads clocks; the loop takes two calls:

- :meth:`ControlLoop.receive`, for every ``JointState``: the one place where a measurement
  is accepted or dropped. It picks the controlled joints
  (:class:`~aitsm_control.control.joint_state_check.JointStateSelector`), drops a message
  whose stamp does not increase (:class:`~aitsm_control.control.safety.StampOrder`), runs
  the sample checks it was given, and feeds the joint_states watchdog with what passes.
- :meth:`ControlLoop.tick`, once per control period: it swaps in parameter sets handed to
  it since the last tick (:meth:`ControlLoop.stage`), records the tick's period
  (:class:`~aitsm_control.control.timing.TickStats`), runs the watchdog (zero effort while
  it has tripped, a fresh law when it recovers), (re)starts the law when due, samples the
  reference (:mod:`~aitsm_control.control.reference_sources`), steps the law on the newest
  accepted sample, applies the limits (:func:`~aitsm_control.control.safety.limit_command`)
  and fills one row of ``~/state`` (:mod:`~aitsm_control.control.state_layout`). It returns
  ``(command, state, fault)``.

Times are arguments, never read here except ``time.perf_counter`` around the law's step
(the ``compute`` row) and ``time.monotonic`` for throttling log lines: ``now_ns`` is the
loop's clock (the node clock, or with ``stamp_time`` the stamp of the sample in use),
``watch_now`` the watchdog's (steady, or simulation time), ``period`` the measured time
since the previous tick. A test drives the loop tick by tick on a clock of its own.

Nothing per tick allocates beyond the law's own step and the reference's sample: the
command and the state row are written in place, into buffers a node may bind to its
messages' memory (``command_out``, ``state_out``).

>>> from aitsm_control.core import SinusoidReference, load_params_file, make_controller
>>> from aitsm_control.control import safety
>>> from aitsm_control.control.reference_sources import SinusoidSource
>>> values = load_params_file('config/aitsm.yaml')
>>> law = make_controller('aitsm', values, 0.001)
>>> limits = safety.check_safety_values(
...     {p.name: p.default_value(2) for p in safety.SAFETY_PARAMS}, 2, 0.001)
>>> loop = ControlLoop(law, SinusoidSource(SinusoidReference([0.5, 0.5], 40.0)), limits)
>>> loop.receive(['joint1', 'joint2'], [0.1, -0.1], [], [10.0, 2.0], 1_000_000, 0.0)
True
>>> command, state, fault = loop.tick(0, 0.0005, 0.0)
>>> fault, command.round(1).tolist()
(0, [10.0, 2.0])

Why one module of some 700 lines: :meth:`ControlLoop.tick` is the order of every check of
a tick (staging, watchdog, plausibility, start, reference, law, health, limits), and that
order is what a reader must see in one place; the checks themselves live in the sibling
modules (safety, plausibility, reference_sources, timing). Most of the length is the
docstrings.
"""

import logging
import time

import numpy as np
from numba import njit

from aitsm_control.control import safety, state_layout, timing
from aitsm_control.control.joint_state_check import JointStateRejected, JointStateSelector
from aitsm_control.control.loop_modes import LoopModes, Mode, Restart
from aitsm_control.control.throttle import Throttle
from aitsm_control.core.laws import DIAGNOSTIC_NAMES, LAW_OK

__all__ = ['TDE_TORQUES', 'WARN_PERIOD_S', 'ControlLoop']

#: Values of ``tde_torque``: which torque the TDE history holds for the last step.
TDE_TORQUES = ('applied', 'commanded')

#: At most one log line of a kind per this many seconds.
WARN_PERIOD_S = 2.0

_I = state_layout.FIELD_INDEX
_T, _STAMP, _QD, _DQD, _DDQD, _Q = (_I[k] for k in ('t', 'stamp', 'qd', 'dqd', 'ddqd', 'q'))
_TAU_RAW, _TAU, _PERIOD, _COMPUTE, _LATE = (
    _I[k] for k in ('tau_raw', 'tau', 'period', 'compute', 'late_ticks'))
_FAULT, _FAULTS, _DROPPED, _LIMITED, _TICK = (
    _I[k] for k in ('fault', 'faults', 'dropped', 'limited', 'tick'))
#: State rows copied from the law's diagnostics each tick, and where they are in the law's.
DIAG_ROWS = ('e', 'de', 's', 'theta', 'k_hat', 'rho3_hat', 'w_hat', 'tau_raw')
STATE_DIAG_ROWS = np.array([_I[name] for name in DIAG_ROWS], dtype=np.intp)
LAW_DIAG_ROWS = np.array([DIAGNOSTIC_NAMES.index(name) for name in DIAG_ROWS], dtype=np.intp)


#: The rows :func:`_write_row` writes, in the order of its arguments.
_ROW_INDEX = np.array([_I[k] for k in ('qd', 'dqd', 'ddqd', 'q', 'tau', 'limited', 't',
                                       'stamp', 'period', 'compute', 'late_ticks', 'fault',
                                       'faults', 'dropped', 'tick')], dtype=np.intp)


@njit(cache=True)
def _write_row(st, rows, qd, dqd, ddqd, q, diag, diag_from, diag_to, tau, limited, t, stamp,
               period, compute, late, fault, faults, dropped, tick):
    """The state row of a tick in one compiled call (some twenty numpy row assignments
    cost about half of a tick's bookkeeping): per-joint rows ``rows[0:6]`` from the arrays,
    the law's diagnostics ``diag[diag_from]`` into ``st[diag_to]``, the scalars into
    ``rows[6:]`` on every joint."""
    for j in range(st.shape[1]):
        st[rows[0], j] = qd[j]
        st[rows[1], j] = dqd[j]
        st[rows[2], j] = ddqd[j]
        st[rows[3], j] = q[j]
        st[rows[4], j] = tau[j]
        st[rows[5], j] = limited[j]
        for i in range(diag_from.shape[0]):
            st[diag_to[i], j] = diag[diag_from[i], j]
        st[rows[6], j] = t
        st[rows[7], j] = stamp
        st[rows[8], j] = period
        st[rows[9], j] = compute
        st[rows[10], j] = late
        st[rows[11], j] = fault
        st[rows[12], j] = faults
        st[rows[13], j] = dropped
        st[rows[14], j] = tick


def _buffer(given, shape, name):
    if given is None:
        return np.zeros(shape)
    if (not isinstance(given, np.ndarray) or given.shape != shape
            or given.dtype != np.float64 or not given.flags.c_contiguous
            or not given.flags.writeable):
        raise ValueError(f'{name} must be a writeable C-contiguous float64 array of shape '
                         f'{shape}, got {type(given).__name__} '
                         f'{getattr(given, "shape", None)} {getattr(given, "dtype", "")}')
    return given


class ControlLoop:
    """The law, its reference, its limits and its watchdog, one tick at a time.

    Parameters
    ----------
    law : aitsm_control.core.laws.AitsmController or ItsmController
        Stepped by :meth:`tick`; the loop resets it and swaps its gains.
    reference : aitsm_control.control.reference_sources.ReferenceSource
        The built-in reference (the paper's sinusoid: ``SinusoidSource``).
    safety_values : aitsm_control.control.safety.SafetyValues
        ``state_timeout`` and the limits, from
        :func:`~aitsm_control.control.safety.check_safety_values`.
    stamp_time : bool, optional
        The loop's clock is the stamp of the sample in use, not ``now_ns`` (``trigger:
        state``, lockstep): ``now_ns`` is then ignored, and the reference time ``t`` counts
        whole control periods, ``round(elapsed / dt) * dt`` (the offline loop's ``k * dt``
        to the bit, whatever the jitter of the stamps). Default False: ``t = elapsed``.
    logger : object with ``info``, ``warning`` and ``error`` methods, optional
        Where drops, faults and late ticks are reported (throttled: at most one line of a
        kind per :data:`WARN_PERIOD_S`); an rclpy logger, or by default
        ``logging.getLogger(__name__)``.
    state_out : (len(state_layout.FIELDS), n) float64 ndarray, optional
        The state buffer to write (a node's message memory); a new one if omitted.
    command_out : (n,) float64 ndarray, optional
        The command buffer to write; a new one if omitted. It holds the last command
        between ticks (the rate limit starts from it).
    sample_checks : sequence of callables, optional
        Plausibility checks of a measurement, run by :meth:`receive` in order after the
        stamp order: ``check(q, stamp_ns) -> None`` to pass it on, or a reason (str) to
        drop it. Default none.
    plausibility : aitsm_control.control.plausibility.PlausibilityChecker, optional
        The plausibility of every measurement, run after ``sample_checks``. While it is
        faulted (``implausible_limit`` drops in a row) every tick commands zero
        (``FAULT_IMPLAUSIBLE``); when it recovers, the law restarts as after a timeout,
        but from the torque of the last healthy tick (the drive applied the zeros).
    reference_plausibility : PlausibilityChecker, optional
        The same for every reference point the loop samples (usually ``jumps=False``): an
        implausible point is replaced by the last plausible one (the position it held;
        at a start, the measured position, with zero velocity and acceleration), and while
        it is faulted the tick reports ``FAULT_REFERENCE`` (the hold goes on).
    stamp_tolerance : float [s], optional
        A measurement stamped further ahead of the receiver's clock (``clock_ns`` of
        :meth:`receive`) is dropped (:class:`~aitsm_control.control.safety.StampOrder`).
    holding_max : (n,) array_like [N m], optional
        The largest holding torque of the arm: a reported effort above it is not taken as
        the start's seed (:func:`~aitsm_control.control.safety.seed_effort`).
    on_drop : callable, optional
        ``on_drop(reason)`` after every dropped JointState, at once (the node checks then
        whether a second publisher is on the topic, instead of waiting for its next
        periodic check).
    tde_torque : {'commanded', 'applied'}, optional
        The torque TDE (14) takes for the last step: ``commanded`` (default), what the loop
        sent after its limits; ``applied``, the ``effort`` the next JointState reports (the
        torque the drive applied over that sample, by the driver contract), where it
        reports a finite one for every joint. So a command the drive did not apply (its
        command timeout, its own clamp, a lost message) cannot wind the estimate up.

    The loop's modes (:mod:`~aitsm_control.control.loop_modes`): *waiting* for the first
    sample, *starting* the law from the effort the drive reports, *running*, *fault* and
    *restarting*. During a fault (a timeout, implausible or suspended input, a faulted step
    of the law) it sends the last healthy command for ``fault_hold_time``, then zero. When
    the fault ends it restarts the law from the last healthy command; the setpoint in force
    is kept if the fault lasted at most ``resume_max_fault`` and the arm is within
    ``resume_max_error`` of it (a *resume*), else the arm is held where it is (a *re-hold*,
    the reference time from 0).

    The law's own health check (``law.status``) is always on: a faulted step is a fault
    of one tick (``FAULT_LAW``, counted in ``law_faults``, logged), and the next tick
    resumes.

    Attributes
    ----------
    law, safety, watchdog, stamps, selector, timing
        The parts (``safety`` is the :class:`~aitsm_control.control.safety.SafetyValues` in
        force, ``timing`` the :class:`~aitsm_control.control.timing.TickStats`).
    command : (n,) ndarray
        The last command [N m].
    state : (len(state_layout.FIELDS), n) ndarray
        The last state row.
    samples_received, stale_ticks, dropped, dropped_stamp_not_increasing,
    dropped_stamp_ahead, nonfinite_torques, law_faults, implausible_faults,
    implausible_references, rate_limited_ticks, position_limited_ticks, samples_missed,
    states_written : int
        Counts since construction: accepted samples; ticks that found no new sample;
        dropped JointStates (of them: for their stamp not increasing, and for a stamp ahead
        of the clock); ticks whose torque was not finite; law health faults; faults of the
        sample plausibility; reference points replaced by a held one; ticks on which the
        rate limit or a position limit changed the effort; driver samples the law did not
        step with; state rows written.
    resumes, reholds : int
        Restarts after a fault that kept the setpoint in force, and that held the arm where
        it was.
    modes : aitsm_control.control.loop_modes.LoopModes
        The mode and the fault in force.
    last_compute : float [s]
        Time the law's last step took.
    last_drop_reason : str or None
        Why the last dropped JointState was dropped (also while the watchdog has tripped:
        why the samples that do arrive are not taken).
    dropped_at_trip : int
        ``dropped`` when the watchdog last tripped.
    """

    def __init__(self, law, reference, safety_values, *, stamp_time=False, logger=None,
                 state_out=None, command_out=None, sample_checks=(), plausibility=None,
                 reference_plausibility=None, stamp_tolerance=None, holding_max=None,
                 on_drop=None, tde_torque='commanded'):
        self.law = law
        self.dt = law.dt
        n = self.n_joints = law.n_joints
        self.joint_names = tuple(law.gains.joint_names)
        self.selector = JointStateSelector(self.joint_names)
        self.stamp_time = bool(stamp_time)
        self._dt_ns = round(self.dt * 1e9)
        self._log = logging.getLogger(__name__) if logger is None else logger
        self.plausibility = plausibility
        self.reference_plausibility = reference_plausibility
        self.sample_checks = tuple(sample_checks) + (
            () if plausibility is None else (plausibility,))
        self.holding_max = None if holding_max is None else np.asarray(holding_max, float)
        self._on_drop = on_drop
        if tde_torque not in TDE_TORQUES:
            raise ValueError(f'tde_torque {tde_torque!r}: must be one of '
                             f'{", ".join(TDE_TORQUES)}')
        self.tde_torque = tde_torque
        self._tde_applied = tde_torque == 'applied'
        self.state = _buffer(state_out, (len(state_layout.FIELDS), n), 'state_out')
        self.command = _buffer(command_out, (n,), 'command_out')
        self._limited = np.zeros(n)
        self._zeros = np.zeros(n)

        # The reference in force: the override if there is one, else the built-in one.
        self._builtin = reference
        self._override = None
        self._reference = reference
        self._activate_due = False   # a source came into force: activate it at the next tick

        self.safety = None
        self._install_safety(safety_values)
        timeout = safety_values.state_timeout
        self.watchdog = safety.Watchdog(timeout, recovery_time=timeout)
        self.stamps = safety.StampOrder(stamp_tolerance)
        self.timing = timing.TickStats(self.dt)

        # The newest accepted sample: position, stamp, and the message's arrays (velocity
        # and effort are gathered only when needed).
        self._q = None
        self._stamp_ns = 0
        self._names = self._velocity = self._effort = ()

        self.modes = LoopModes()
        self._t0_ns = 0
        self._staged_gains = self._staged_reference = self._staged_safety = None
        self._last_good = np.zeros(n)       # the command of the last healthy tick
        self._implausible = False           # the sample plausibility was faulted last tick
        self._suspended = None              # why suspend() stopped the input, if it did
        self._fresh = True                  # the law has not stepped since its last reset
        self._ref_held = np.zeros((3, n))   # the last plausible reference point

        self.samples_received = 0
        self.last_drop_reason = None
        self.dropped_at_trip = 0
        self._samples_used = 0
        self.stale_ticks = 0
        self.dropped = 0
        self.dropped_stamp_not_increasing = 0
        self.dropped_stamp_ahead = 0
        self.nonfinite_torques = 0
        self.law_faults = 0
        self.implausible_faults = 0
        self.implausible_references = 0
        self.rate_limited_ticks = 0
        self.position_limited_ticks = 0
        self.states_written = 0
        self.resumes = 0
        self.reholds = 0
        self.last_compute = 0.0
        # Samples the law did not step with, from the stamps (the hold policy, see
        # _count_missed_samples).
        self.samples_missed = 0
        self._stepped_stamp_ns = 0    # stamp of the sample the law stepped with last
        self._steps_on_sample = 0     # law steps taken with that sample
        self._late_warned = 0         # late ticks already reported in a warning
        self._worst_period = 0.0      # longest late period since that warning

        self._warn_drop = Throttle(WARN_PERIOD_S)
        self._warn_nonfinite = Throttle(WARN_PERIOD_S)
        self._warn_limit = Throttle(WARN_PERIOD_S)
        self._warn_fault = Throttle(WARN_PERIOD_S)
        self._warn_recover = Throttle(WARN_PERIOD_S)
        self._warn_restart = Throttle(WARN_PERIOD_S)
        self._warn_late = Throttle(WARN_PERIOD_S)
        self._warn_law = Throttle(WARN_PERIOD_S)
        self._warn_implausible = Throttle(WARN_PERIOD_S)
        self._warn_reference = Throttle(WARN_PERIOD_S)

        # Compile the law and the limits (or load them from numba's cache) now, not on the
        # first tick.
        zeros = self._zeros
        law.step(zeros, zeros, zeros, zeros)
        law.reset(zeros)
        safety.limit_command(zeros, zeros, np.full(n, np.inf), zeros, zeros,
                             np.full(n, -np.inf), np.full(n, np.inf), np.ones(n),
                             np.empty(n), np.empty(n))
        _write_row(self.state, _ROW_INDEX, zeros, zeros, zeros, zeros, law.diagnostic_array(),
                   LAW_DIAG_ROWS, STATE_DIAG_ROWS, zeros, zeros, 0.0, 0.0, 0.0, 0.0, 0, 0, 0,
                   0, 0)

    # ------------------------------------------------------------------ state
    @property
    def running(self):
        """bool: the law has started (a valid sample arrived and a tick used it)."""
        return self.modes.started

    @property
    def mode(self):
        """aitsm_control.control.loop_modes.Mode: the mode in force."""
        return self.modes.mode

    @property
    def suspended(self):
        """str or None: why :meth:`suspend` stopped the input, until a sample is accepted
        again."""
        return self._suspended

    @property
    def reference(self):
        """ReferenceSource: the source in force."""
        return self._reference

    @property
    def reference_override(self):
        """ReferenceSource or None: the source handed to :meth:`set_reference`, if in force."""
        return self._override

    @property
    def staged(self):
        """``(gains, reference, safety_values)`` handed to :meth:`stage` and not yet in
        force (None where nothing is staged)."""
        return self._staged_gains, self._staged_reference, self._staged_safety

    # ------------------------------------------------------------------ between ticks
    def stage(self, gains=None, reference=None, safety_values=None):
        """Hand over validated parameter sets; they are swapped in at the next tick.

        Parameters
        ----------
        gains : AitsmGains or ItsmGains, optional
            Same structure as the gains in force (``law.set_gains`` refuses others, at the
            swap).
        reference : ReferenceSource, optional
            A new built-in reference.
        safety_values : SafetyValues, optional
            New ``state_timeout`` and limits.

        A later call replaces what an earlier one staged of the same kind.
        """
        if gains is not None:
            self._staged_gains = gains
        if reference is not None:
            self._staged_reference = reference
        if safety_values is not None:
            self._staged_safety = safety_values

    def discard_staged(self):
        """Forget what :meth:`stage` was given and is not yet in force."""
        self._staged_gains = self._staged_reference = self._staged_safety = None

    def apply_staged(self):
        """Swap in what was staged: the first thing a tick does."""
        gains, self._staged_gains = self._staged_gains, None
        if gains is not None:
            self.law.set_gains(gains)
        reference, self._staged_reference = self._staged_reference, None
        if reference is not None:
            self._builtin = reference
            if self._override is None:
                self._reference = reference
                self._activate_due = True
        values, self._staged_safety = self._staged_safety, None
        if values is not None:
            self._install_safety(values)
            self.watchdog.timeout = self.watchdog.recovery_time = values.state_timeout

    def _install_safety(self, values):
        # What the limits need per tick, derived once per parameter set.
        self.safety = values
        self._max_step = values.max_step(self.dt)
        self._has_position_limits = bool(np.any(np.isfinite(values.position_lower))
                                         or np.any(np.isfinite(values.position_upper)))

    def set_reference(self, source):
        """Follow ``source`` instead of the built-in reference, from the next tick until a
        reset (and a restart after a fault, unless ``source.keep_after_fault``).

        A source handed over before the law has started is dropped by the start.
        """
        self._override = self._reference = source
        self._activate_due = True

    def request_reset(self):
        """Restart the law at the next tick: integral, adaptive state and TDE history
        cleared, reference time from 0, the built-in reference back in force.

        Returns
        -------
        bool
            False (and nothing happens) while the law has not started. During a fault the
            reset is the restart that ends it.
        """
        if not self.modes.started:
            return False
        self.modes.go('reset')
        return True

    def watchdog_clock_changed(self, now):
        """The watchdog's clock was switched (e.g. simulation time started): the newest
        sample's age counts from ``now`` on the new clock."""
        if self.watchdog.last_rx is not None:
            self.watchdog.last_rx = now

    # ------------------------------------------------------------------ a measurement
    def receive(self, names, position, velocity, effort, stamp_ns, now, clock_ns=None):
        """A JointState arrived: accept it as the newest sample, or drop it.

        In order: the controlled joints must be there, consistent and finite
        (:class:`~aitsm_control.control.joint_state_check.JointStateSelector`); the stamp
        must be later than the last accepted one; then each of ``sample_checks``. A dropped
        message is counted (``dropped``) and reported (throttled) and neither feeds the
        watchdog nor reaches the law; an accepted one feeds the watchdog at ``now``.

        Parameters
        ----------
        names : sequence of str
        position, velocity, effort : sequence of float
            The message's arrays (``velocity`` and ``effort`` may be empty). Kept by
            reference until the next accepted message.
        stamp_ns : int [ns]
            ``header.stamp``.
        now : float [s]
            The watchdog's clock.
        clock_ns : int [ns], optional
            The receiver's clock on the stamps' clock (ROS time), for ``stamp_tolerance``.

        Returns
        -------
        bool
            Whether the sample was accepted.
        """
        try:
            q = self.selector.select(names, position, velocity, effort)
        except JointStateRejected as exc:
            return self._drop(str(exc))
        if not self.stamps.admit(stamp_ns, clock_ns):
            sec, nanosec = divmod(stamp_ns, 1_000_000_000)
            if self.stamps.reason != 'not later than the last accepted one':
                self.dropped_stamp_ahead += 1
                return self._drop(f'stamp {sec}.{nanosec:09d} is {self.stamps.reason}',
                                  f', {self.dropped_stamp_ahead} of them for a stamp ahead')
            self.dropped_stamp_not_increasing += 1
            if self.plausibility is not None:
                # Two sources interleaved: the one refused here still breaks the stream.
                self.plausibility.observe(q, stamp_ns * 1e-9)
            return self._drop(f'stamp {sec}.{nanosec:09d} is not later than the last '
                              'accepted one', f', {self.dropped_stamp_not_increasing} of '
                              'them for their stamp')
        for check in self.sample_checks:
            reason = check(q, stamp_ns)
            if reason is not None:
                return self._drop(reason)
        # Only now is the stamp the last one: a sample dropped by a check above leaves the
        # order as it was, so that a second source's fresher stamps never lock the
        # driver out (its samples are refused by their content, the driver's still pass).
        self.stamps.commit(stamp_ns)
        self._suspended = None
        self.watchdog.feed(now)
        self._q = q
        self._stamp_ns = stamp_ns
        self._names, self._velocity, self._effort = names, velocity, effort
        self.samples_received += 1
        if self.modes.mode == Mode.WAITING:
            self.modes.go('sample')
        return True

    def suspend(self, reason):
        """The caller found the input untrustworthy (two publishers with conflicting
        samples): from the next tick, zero effort (``FAULT_IMPLAUSIBLE``) until a sample
        is accepted again, instead of stepping on the last accepted one, which may be the
        other source's, until the watchdog trips. The law then restarts as after an
        implausibility fault.

        Parameters
        ----------
        reason : str
            For the log line.
        """
        self._suspended = str(reason)

    def reject(self, reason):
        """Drop a JointState the caller refused before it could be read (counted and
        reported like every drop; it does not feed the watchdog)."""
        return self._drop(reason)

    def _drop(self, reason, note=''):
        self.dropped += 1
        self.last_drop_reason = reason
        if self._warn_drop.ready():
            self._log.warning(f'dropped a JointState ({self.dropped} so far{note}): {reason}')
        if self._on_drop is not None:
            self._on_drop(reason)
        return False

    # ------------------------------------------------------------------ the tick
    def tick(self, now_ns, watch_now, period):
        """One control period on the newest accepted sample.

        Parameters
        ----------
        now_ns : int [ns]
            The loop's clock (ignored with ``stamp_time``).
        watch_now : float [s]
            The watchdog's clock.
        period : float [s]
            Time since the previous tick started (0 for the first).

        Returns
        -------
        (command, state, fault) or None
            None before the first accepted sample (nothing to command). Else ``command``
            (n,) [N m], finite and within ``+-effort_limit``, ``state`` the
            ``(len(FIELDS), n)`` state row (both the loop's buffers, overwritten by the next
            tick: copy to keep) and ``fault`` the tick's fault code
            (``safety.FAULT_NONE``; ``FAULT_STATE_TIMEOUT``, ``FAULT_IMPLAUSIBLE``,
            ``FAULT_LAW``: the last healthy command for ``fault_hold_time``, then zero;
            ``FAULT_NONFINITE``: zero effort this tick).
        """
        modes = self.modes
        started = modes.started
        late = self._record_period(period) if started and period > 0.0 else False
        self.apply_staged()
        if self._q is None:
            return None
        new_sample = self.samples_received != self._samples_used
        if started and not new_sample:
            self.stale_ticks += 1     # no new sample: step with the last one again
        self._samples_used = self.samples_received
        if self.stamp_time:
            now_ns = self._stamp_ns
        if started:
            fault = self._input_fault(watch_now, late)
            if fault != safety.FAULT_NONE:
                modes.fault(fault, watch_now)
                return self._fault_tick(now_ns, period, fault, watch_now)
            if modes.mode == Mode.FAULT:
                modes.end_fault(watch_now)
        q = self._q
        mode = modes.mode
        if mode == Mode.STARTING:
            self._start(q, now_ns, self._reported_seed())
        elif mode == Mode.RESTARTING:
            self._restart(q, now_ns)
        if self._activate_due:
            self._activate_due = False
            st = self.state
            self._reference.activate(now_ns, q, st[_QD], st[_DQD], st[_DDQD])
        t = self._reference_time(now_ns)
        qd, dqd, ddqd = self._reference.sample(t, now_ns)
        ref_fault = safety.FAULT_NONE
        if self.reference_plausibility is not None:
            qd, dqd, ddqd, ref_fault = self._check_reference(qd, dqd, ddqd, t)
        self._count_missed_samples(self._stamp_ns)
        if self._tde_applied and new_sample and not self._fresh:
            self._record_reported_effort()
        c0 = time.perf_counter()
        tau = self.law.step(q, qd, dqd, ddqd)
        compute = self.last_compute = time.perf_counter() - c0
        self._fresh = False
        if self.law.status != LAW_OK:
            return self._law_fault(now_ns, period, watch_now)
        fault = self._limit(tau, q)
        if fault == safety.FAULT_NONE:
            self._last_good[:] = self.command
            fault = ref_fault

        sec, nanosec = divmod(self._stamp_ns, 1_000_000_000)
        _write_row(self.state, _ROW_INDEX, qd, dqd, ddqd, q, self.law.diagnostic_array(),
                   LAW_DIAG_ROWS, STATE_DIAG_ROWS, self.command, self._limited, t,
                   sec + nanosec * 1e-9, period, compute, self.timing.late_ticks, fault,
                   self.watchdog.trips, self.dropped, self.states_written)
        self.states_written += 1
        return self.command, self.state, fault

    def watch(self, now_ns, watch_now):
        """The watchdog alone, between ticks: with ``trigger: state`` no tick comes while
        joint_states is missing, so a timer of the node calls this instead.

        Returns
        -------
        (command, state, fault) or None
            As :meth:`tick` while the watchdog has tripped (zero effort), else None.
        """
        if not self.modes.started or not self._watch(watch_now, False):
            return None
        self.modes.fault(safety.FAULT_STATE_TIMEOUT, watch_now)
        return self._fault_tick(self._stamp_ns if self.stamp_time else now_ns, 0.0,
                                safety.FAULT_STATE_TIMEOUT, watch_now)

    def _reference_time(self, now_ns):
        """Reference time ``t`` [s] at ``now_ns``: since the law (re)started."""
        elapsed = now_ns - self._t0_ns
        if self.stamp_time:
            return ((elapsed + self._dt_ns // 2) // self._dt_ns) * self.dt
        return elapsed * 1e-9

    def _reported_seed(self):
        """The torque a (re)start takes over from: the JointState's ``effort``, or if it
        has none, the last command (0 before the first); zero if it cannot be a holding
        torque (:func:`~aitsm_control.control.safety.seed_effort`)."""
        tau0 = self.selector.effort(self._names, self._effort)
        if tau0 is None:
            return self.command.copy()
        tau0, reason = safety.seed_effort(tau0, self.law.gains.effort_limit, self.holding_max)
        if reason is not None:
            self._log.warning(f'start of the law: {reason}')
        return tau0

    def _record_reported_effort(self):
        """``tde_torque: applied``: TDE takes the effort this sample reports as the torque
        of the last step, where it is there and finite for every joint."""
        effort = self.selector.effort(self._names, self._effort)   # None if not finite
        if effort is not None:
            self.law.record_applied(effort)

    def _restart(self, q, now_ns):
        """The restart of mode ``restarting``: a reset, or the end of a fault.

        After a fault the law restarts from the last healthy command (what the drive
        applied while the loop was healthy: the zeros of a long fault would start TDE from
        nothing against gravity). The setpoint in force goes on (a *resume*) if the fault
        lasted at most ``resume_max_fault`` and every joint is within ``resume_max_error``
        of it; else the arm is held where it is (a *re-hold*: the built-in reference, or an
        override kept after faults, activated at q, the reference time from 0).
        """
        modes = self.modes
        if modes.restart == Restart.RESET:
            self._start(q, now_ns, self._reported_seed())
            return
        s = self.safety
        duration = modes.last_fault_duration
        near = duration is not None and duration <= s.resume_max_fault
        if near:
            qd = self._reference.sample(self._reference_time(now_ns), now_ns)[0]
            error = float(np.max(np.abs(qd - q)))
            near = error <= s.resume_max_error
        seed = self._last_good.copy()
        if not near:
            self.reholds += 1
            self._start(q, now_ns, seed, keep_reference=True)
            if self._warn_restart.ready():
                self._log.warning(
                    f'fault over after {duration * 1e3:.0f} ms: the arm is held where it is '
                    '(too long or too far from the setpoint to resume it), the law '
                    'restarted from the last healthy command')
            return
        self.resumes += 1
        self.law.reset(q, seed)
        self._fresh = True
        limit = self.law.gains.effort_limit
        np.clip(seed, -limit, limit, out=self.command)   # where the rate limit starts
        modes.go('started')
        if self._warn_restart.ready():
            self._log.warning(
                f'fault over after {duration * 1e3:.0f} ms: the setpoint in force resumed '
                f'(|qd - q| <= {error:.3g} rad), the law restarted from the last healthy '
                'command')

    def _start(self, q, now_ns, tau0, keep_reference=False):
        """Reset the law at q from the torque ``tau0``; the reference time restarts at 0
        (at ``now_ns``).

        Also the re-hold after a fault, with ``keep_reference``: an override then stays in
        force if its ``keep_after_fault`` says so.

        The TDE torque history starts at ``tau0``, the torque being applied, so that the law
        takes over without a bump (a holding torque against gravity is not dropped to 0).
        """
        self.law.reset(q, tau0)
        self._fresh = True
        self._last_good[:] = np.clip(tau0, -self.law.gains.effort_limit,
                                     self.law.gains.effort_limit)
        if self.reference_plausibility is not None:
            self.reference_plausibility.forget()
            self._ref_held[0] = q
            self._ref_held[1:] = 0.0
        limit = self.law.gains.effort_limit
        np.clip(tau0, -limit, limit, out=self.command)   # where the rate limit starts
        self._t0_ns = now_ns
        override = self._override
        if override is not None and not (keep_reference and override.keep_after_fault):
            self._override = None
        self._reference = self._builtin if self._override is None else self._override
        self._reference.activate(now_ns, q, q, self._zeros, self._zeros)
        self._activate_due = False
        self.modes.go('started')

    def _limit(self, tau, q):
        """After the law: rate limit, position limits, the final check; TDE is told.

        One compiled call (:func:`safety.limit_command`), writing ``self.command`` (from
        the last command, which it holds) and per joint 1 (rate limit) + 2 (position
        limit) into ``self._limited`` where a stage changed the effort. Returns the fault
        code of the tick.
        """
        s = self.safety
        dq = self._zeros
        if self._has_position_limits:
            velocity = self.selector.effort(self._names, self._velocity)  # the same gather
            if velocity is not None:
                dq = velocity
        out, limited = self.command, self._limited
        finite = safety.limit_command(tau, out, self._max_step, q, dq, s.position_lower,
                                      s.position_upper, self.law.gains.effort_limit, out,
                                      limited)
        fault = safety.FAULT_NONE
        if not finite:
            fault = safety.FAULT_NONFINITE
            self.nonfinite_torques += 1
            if self._warn_nonfinite.ready():
                self._log.error(f'non-finite torque {tau.tolist()!r} '
                                f'({self.nonfinite_torques} so far): commanding zero')
        changed = not finite
        if limited.any():
            changed = True
            self.rate_limited_ticks += bool(np.any(limited % 2.0 == 1.0))
            if np.any(limited >= 2.0):
                self.position_limited_ticks += 1
                if self._warn_limit.ready():
                    self._log.warning(
                        f'position limit: q = {q.tolist()!r}, limits '
                        f'{s.position_lower.tolist()!r} .. {s.position_upper.tolist()!r}: '
                        f'effort pushing further set to 0 ({self.position_limited_ticks} '
                        'ticks so far)')
        if changed:
            # A stage changed the law's (clipped) output: TDE must see the torque applied.
            self.law.record_applied(out)
        return fault

    def _input_fault(self, watch_now, late):
        """The fault code of the input at this tick: a timeout, implausible or suspended
        samples, or ``FAULT_NONE``."""
        if self._watch(watch_now, late):
            return safety.FAULT_STATE_TIMEOUT
        if self._watch_plausibility():
            return safety.FAULT_IMPLAUSIBLE
        return safety.FAULT_NONE

    def _watch(self, watch_now, late):
        """The joint_states watchdog, once per tick: whether it has tripped (a fault)."""
        wd = self.watchdog
        event = wd.check(watch_now, late=late)
        if event == safety.TRIPPED:
            self.dropped_at_trip = self.dropped
            self.stamps.forget()  # a restarted driver's clock may start over
            if self.plausibility is not None:
                # Nothing was accepted for state_timeout: the arm may be anywhere, and the
                # last accepted point may have been a second source's. The next sample is
                # checked against the envelope only.
                self.plausibility.forget()
            if self._warn_fault.ready():
                self._log.error(
                    wd.trip_text('JointState', 'state_timeout') + ': the last healthy command '
                    f'for {self.safety.fault_hold_time * 1e3:g} ms, then zero effort, until '
                    f'joint_states is back (timeout {wd.trips} since start)')
        elif event == safety.RECOVERED and self._warn_recover.ready():
            self._log.warning(
                f'joint_states back after {wd.last_fault_duration * 1e3:.0f} ms without')
        return wd.faulted

    def _watch_plausibility(self):
        """Whether the sample plausibility is faulted or the input suspended (a fault)."""
        check = self.plausibility
        faulted = self._suspended is not None or (check is not None and check.faulted)
        if faulted and not self._implausible:
            self.implausible_faults += 1
            if self._warn_implausible.ready():
                reason = self._suspended or check.fault_reason
                self._log.error(
                    f'implausible JointStates ({reason}): the last healthy command for '
                    f'{self.safety.fault_hold_time * 1e3:g} ms, then zero effort, until '
                    f'plausible ones are back (fault {self.implausible_faults} since start)')
        elif self._implausible and not faulted and self._warn_recover.ready():
            self._log.warning('plausible JointStates back')
        self._implausible = faulted
        return faulted

    def _check_reference(self, qd, dqd, ddqd, t):
        """The reference point of this tick, or the last plausible one held."""
        check = self.reference_plausibility
        reason = check.check(qd, t, dqd, ddqd)
        held = self._ref_held
        if reason is None:
            held[0] = qd
            held[1] = dqd
            held[2] = ddqd
        else:
            self.implausible_references += 1
            if self._warn_reference.ready():
                self._log.warning(
                    f'implausible reference ({reason}): holding the last plausible one '
                    f'({self.implausible_references} points so far)')
            held[1:] = 0.0   # hold the position, at rest
        fault = safety.FAULT_REFERENCE if check.faulted else safety.FAULT_NONE
        return held[0], held[1], held[2], fault

    def _law_fault(self, now_ns, period, watch_now):
        """The law's health check failed: a fault of this tick, a resume at the next."""
        self.law_faults += 1
        self.modes.fault(safety.FAULT_LAW, watch_now)
        if self._warn_law.ready():
            self._log.error(f'law fault ({self.law_faults} so far): {self.law.status_text()}: '
                            'the last healthy command sent, the law resumes at the next '
                            'sample')
        return self._fault_tick(now_ns, period, safety.FAULT_LAW, watch_now)

    def _fault_tick(self, now_ns, period, fault, watch_now):
        """The command and state of a fault tick: joint_states has timed out or is
        implausible, or the law faulted.

        The last healthy command for ``fault_hold_time`` from the start of the fault, then
        zero effort: a drive holds its last command when none arrives, so explicit zeros
        during a short gap would drop an arm against gravity sooner than silence.
        """
        if self.modes.fault_age(watch_now) < self.safety.fault_hold_time:
            self.command[:] = self._last_good   # also where the rate limit starts after it
        else:
            self.command.fill(0.0)
        st = self.state
        st[_T] = (now_ns - self._t0_ns) * 1e-9
        st[_TAU_RAW] = 0.0
        st[_TAU] = self.command
        st[_PERIOD] = period
        st[_COMPUTE] = 0.0
        st[_LIMITED] = 0.0
        self._fill_safety_rows(fault)
        return self.command, st, fault

    def _fill_safety_rows(self, fault):
        st = self.state
        st[_FAULT] = fault
        st[_FAULTS] = self.watchdog.trips
        st[_DROPPED] = self.dropped
        st[_TICK] = self.states_written
        self.states_written += 1

    # ------------------------------------------------------------------ timing
    def _record_period(self, period):
        """Record a tick's period; warn (throttled) while ticks run late. Returns whether
        this one was late (more than ``timing.LATE_THRESHOLD_S`` over the period)."""
        st = self.timing
        if not st.record_period(period):
            return False
        self._worst_period = max(self._worst_period, period)
        if self._warn_late.ready():
            self._log.warning(
                f'{st.late_ticks - self._late_warned} tick(s) more than '
                f'{st.late_threshold * 1e3:g} ms late since the last warning, longest '
                f'period {self._worst_period * 1e3:.2f} ms ({st.late_ticks} late, '
                f'{st.missed_ticks} missed of {st.ticks} ticks since start; the law keeps the '
                'nominal period)')
            self._late_warned = st.late_ticks
            self._worst_period = 0.0
        return True

    def _count_missed_samples(self, stamp_ns):
        """Count the driver samples the law did not step with, from the stamps.

        The late-tick policy is to hold: the law steps once on the newest sample with the
        nominal period and its history as it is (``docs/performance.md``, "Late and missed
        ticks", says why not ``law.bridge_gap``)."""
        if stamp_ns == self._stepped_stamp_ns:
            self._steps_on_sample += 1  # no new sample: this step re-uses the last one
            return
        missed = timing.missed_samples(stamp_ns, self._stepped_stamp_ns, self._dt_ns,
                                       self._steps_on_sample)
        self._stepped_stamp_ns = stamp_ns
        self._steps_on_sample = 1
        self.samples_missed += missed
