"""The controller's ``diagnostics`` topic: loop timing and safety, read from its loop.

:class:`ControllerDiagnostics` publishes one ``diagnostic_msgs/DiagnosticArray`` on
``diagnostics`` about once a second on the steady clock (also while a simulation is
paused), with one ``DiagnosticStatus`` per provider of :meth:`ControllerDiagnostics.providers`;
a provider that raises becomes an ERROR status and does not stop the others. The providers
are plain functions of a :class:`~aitsm_control.control.control_loop.ControlLoop`
(:func:`timing_status`, :func:`safety_status`), so a test builds a status from a loop it
drives, without a node. ``docs/performance.md`` and ``docs/safety.md`` list the keys.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from aitsm_control.control.control_loop import WARN_PERIOD_S
from aitsm_control.control.throttle import Throttle

__all__ = ['DIAGNOSTICS_PERIOD_S', 'LATE_WARN_FRACTION', 'ControllerDiagnostics',
           'safety_status', 'timing_status']

#: Period of the ``diagnostics`` messages [s] (steady time).
DIAGNOSTICS_PERIOD_S = 1.0
#: ``loop timing`` warns when more than this fraction of the last second's ticks were late.
LATE_WARN_FRACTION = 0.001


def _status(level, name, message, hardware_id, values):
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def timing_status(loop, node_name, hardware_id, executor, realtime=()):
    """Loop timing over the last second.

    Parameters
    ----------
    loop : ControlLoop
    node_name, hardware_id : str
        The status is named ``<node_name>: loop timing``.
    executor : str
        The ``executor`` parameter, reported.
    realtime : sequence of aitsm_control.control.realtime.Outcome, optional
        What ``main()`` applied of ``thread_priority``, ``lock_memory`` and ``cpu_affinity``:
        reported as ``<name>_applied`` (the value in force, ``unchanged: ...`` or
        ``refused: <reason>``).

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticStatus
        WARN when, over the last :data:`~aitsm_control.control.timing.DEFAULT_WINDOW` ticks,
        more than 0.1 % were late, the rate was below 99 % of ``rate_hz``, or the tick's own
        p99 exceeded half the period, or when the OS refused a real-time setting that was
        asked for (the loop runs on without it); else OK.
    """
    st = loop.timing
    w = st.window_summary()
    nominal_hz = 1.0 / loop.dt
    problems = []
    idle = []
    if w['ticks'] == 0:
        idle.append('no ticks yet' if not loop.running else 'no ticks in the window')
    else:
        if w['late_fraction'] > LATE_WARN_FRACTION:
            problems.append(f'{w["late_ticks"]} late ticks in the last {w["ticks"]}')
        if w['ticks'] >= 100 and w['rate_hz'] < 0.99 * nominal_hz:
            problems.append(f'rate {w["rate_hz"]:.1f} Hz < 99 % of {nominal_hz:g} Hz')
        if w['busy_p99_us'] > 0.5e6 * loop.dt:
            problems.append(f'tick p99 {w["busy_p99_us"]:.0f} us > half the period')
    refused = [o.name for o in realtime if o.refused]
    if refused:
        problems.append(f'real-time settings refused by the OS: {", ".join(refused)}')
    text = '; '.join(idle + problems) or 'on time'
    values = {
        'rate_hz': f'{w["rate_hz"]:.2f}',
        'nominal_rate_hz': f'{nominal_hz:g}',
        'window_ticks': w['ticks'],
        'jitter_p50_us': f'{w["jitter_p50_us"]:.1f}',
        'jitter_p99_us': f'{w["jitter_p99_us"]:.1f}',
        'jitter_max_us': f'{w["jitter_max_us"]:.1f}',
        'late_ticks': w['late_ticks'],
        'missed_ticks': w['missed_ticks'],
        'late_ticks_total': st.late_ticks,
        'missed_ticks_total': st.missed_ticks,
        'compute_p50_us': f'{w["compute_p50_us"]:.1f}',
        'compute_p99_us': f'{w["compute_p99_us"]:.1f}',
        'tick_p50_us': f'{w["busy_p50_us"]:.1f}',
        'tick_p99_us': f'{w["busy_p99_us"]:.1f}',
        'stale_ticks_total': loop.stale_ticks,
        'samples_missed_total': loop.samples_missed,
        'ticks_total': st.ticks,
        'executor': executor,
    }
    values.update({f'{o.name}_applied': o.value() for o in realtime})
    level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    return _status(level, f'{node_name}: loop timing', text, hardware_id, values)


def safety_status(loop, now, node_name, hardware_id, extra=None):
    """The watchdog, dropped messages and the limits.

    Parameters
    ----------
    loop : ControlLoop
    now : float [s]
        The watchdog's clock.
    node_name, hardware_id : str
        The status is named ``<node_name>: safety``.
    extra : mapping, optional
        More key-values (the node's count of ``joint_states`` publishers).

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticStatus
        ERROR while joint_states has timed out, the samples are implausible or the input is
        suspended (conflicting publishers), WARN after
        dropped messages, timeouts, law faults, limits that acted or a non-finite torque,
        else OK.
    """
    wd = loop.watchdog
    age = wd.age(now)
    output = ('holding the last healthy command'
              if loop.modes.fault_age(now) < loop.safety.fault_hold_time
              else 'commanding zero effort')
    if wd.faulted:
        level, text = DiagnosticStatus.ERROR, (
            f'joint_states timeout: no valid JointState for {age * 1e3:.0f} ms, {output}')
        if loop.last_drop_reason is not None and loop.dropped > loop.dropped_at_trip:
            text += f' (JointStates arrive but are dropped: {loop.last_drop_reason})'
    elif loop.plausibility is not None and loop.plausibility.faulted:
        level, text = DiagnosticStatus.ERROR, (
            f'implausible joint_states: {output} ({loop.plausibility.fault_reason})')
    elif loop.suspended is not None:
        level, text = DiagnosticStatus.ERROR, (
            f'joint_states suspended: {loop.suspended}: {output}')
    elif wd.state == 'waiting':
        level, text = DiagnosticStatus.OK, 'waiting for the first valid JointState'
    elif (loop.dropped or wd.trips or loop.nonfinite_torques or loop.position_limited_ticks
          or loop.law_faults or loop.implausible_references):
        level, text = DiagnosticStatus.WARN, 'running; faults seen since start'
    else:
        level, text = DiagnosticStatus.OK, 'running'
    values = {
        'mode': loop.mode.name.lower(),
        'state': wd.state,
        'state_timeout_ms': f'{wd.timeout * 1e3:g}',
        'joint_states_age_ms': 'none' if age is None else f'{age * 1e3:.1f}',
        'timeouts': wd.trips,
        'last_detection_ms': ('none' if wd.detection_age is None
                              else f'{wd.detection_age * 1e3:.1f}'),
        'last_fault_duration_ms': ('none' if wd.last_fault_duration is None
                                   else f'{wd.last_fault_duration * 1e3:.0f}'),
        'dropped_joint_states': loop.dropped,
        'dropped_stamp_not_increasing': loop.dropped_stamp_not_increasing,
        'stale_ticks': loop.stale_ticks,
        'nonfinite_torques': loop.nonfinite_torques,
        'rate_limited_ticks': loop.rate_limited_ticks,
        'position_limited_ticks': loop.position_limited_ticks,
        'law_faults': loop.law_faults,
        'resumes': loop.resumes,
        'reholds': loop.reholds,
        'tde_torque': loop.tde_torque,
        'implausible_faults': loop.implausible_faults,
        'implausible_references': loop.implausible_references,
        'dropped_stamp_ahead': loop.dropped_stamp_ahead,
        'last_drop_reason': loop.last_drop_reason or 'none',
    }
    values.update(extra or {})
    return _status(level, f'{node_name}: safety', text, hardware_id, values)


class ControllerDiagnostics:
    """The node's ``diagnostics`` publisher and its steady 1 Hz timer.

    Parameters
    ----------
    node : rclpy.node.Node
    loop : ControlLoop
    watch_now : callable
        ``() -> float``: the watchdog's clock [s].
    executor : str
        The ``executor`` parameter.
    extra : sequence of callables, optional
        More providers (``() -> DiagnosticStatus``), reported after timing and safety.
    safety_values : callable, optional
        ``() -> dict``: more key-values of the safety status.
    """

    def __init__(self, node, loop, watch_now, executor, extra=(), safety_values=None):
        self._node = node
        self._extra = tuple(extra)
        self._safety_values = safety_values
        self._loop = loop
        self._watch_now = watch_now
        self._executor = executor
        #: What main() applied of the real-time settings (``realtime.apply``), reported.
        self.realtime = ()
        self._name = node.get_name()
        self._hardware_id = node.get_fully_qualified_name()
        self._warn = Throttle(WARN_PERIOD_S)
        self._pub = node.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def timing(self):
        """Provider: :func:`timing_status` of the loop."""
        return timing_status(self._loop, self._name, self._hardware_id, self._executor,
                             self.realtime)

    def safety(self):
        """Provider: :func:`safety_status` of the loop, now."""
        return safety_status(self._loop, self._watch_now(), self._name, self._hardware_id,
                             None if self._safety_values is None else self._safety_values())

    def providers(self):
        """What ``diagnostics`` reports, in order: callables returning a DiagnosticStatus."""
        return (self.timing, self.safety) + self._extra

    def publish(self):
        """One DiagnosticArray from every provider."""
        statuses = []
        for provider in self.providers():
            try:
                statuses.append(provider())
            except Exception as exc:  # noqa: BLE001 - one broken provider must not stop us
                if self._warn.ready():
                    self._node.get_logger().error(
                        f'diagnostics provider {provider.__name__} failed: {exc!r}')
                statuses.append(DiagnosticStatus(
                    level=DiagnosticStatus.ERROR, name=f'{self._name}: diagnostics',
                    message=f'{provider.__name__} failed: {exc!r}',
                    hardware_id=self._hardware_id))
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)
