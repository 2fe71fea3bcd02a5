"""Deterministic simulation time for the ``simulator`` node: lockstep with the controller.

With ``lockstep: true`` the simulator does not step on a wall-clock timer. It owns the
simulation time and advances it only when the controller has answered:

1. publish ``/clock`` (rosgraph_msgs/Clock) at ``t_k = k / rate_hz``;
2. publish ``joint_states`` stamped ``t_k`` (the measurement of step k);
3. wait for the command computed from it: a ``joint_commands`` JointState whose
   ``header.stamp`` is ``t_k`` (the controller copies the stamp of the JointState it used).
   A ``controller/commands`` Float64MultiArray carries no stamp; in lockstep it counts as the
   command of the step being waited for;
4. step the plant with it over ``[t_k, t_k+1)`` and go on with step k + 1.

Time is integer nanoseconds (``k * round(1e9 / rate_hz)``), so the stamps and the times
derived from them are the same in every run, whatever the wall clock does.

A command for step k that has not arrived ``lockstep_timeout_s`` (wall time, checked every
quarter of it) after ``joint_states`` of step k was published is a **missed command**: the
step is taken anyway with the last valid command held (as the timer mode does), the miss is
counted, warned about (throttled) and reported in the final log line. A command that arrives
later, stamped for a step already taken, is a **stale command**: counted, not stepped on (it
still becomes the held command, as any valid command does). A run with a missed command is no
longer deterministic; ``trial --mode lockstep`` reports the count of every run.

Before the first step the simulator waits until ``joint_states`` has at least
``start_subscribers`` subscriptions (at least one in lockstep), ``start_topic`` (if not
empty) has a subscription and, in lockstep, a command topic has a publisher; then another
:data:`START_SETTLE_S` for the remaining endpoints to match (a recorder subscribes to all its
topics at once; the publishers' side of the match may trail the graph by a little). The same
gate, without the command-publisher condition, holds back the first timer tick in the timer
mode when ``start_subscribers`` > 0 or ``start_topic`` is set.

With ``lockstep_steps`` > 0 the simulator stops after that many steps: it logs
``lockstep finished: ...`` and goes idle (publishing nothing) until it is stopped, so that
reliable subscribers can still fetch what they have not acknowledged.

The counters (steps, missed and stale commands, wall time, steps per second) are published
as a ``diagnostic_msgs/DiagnosticArray`` on ``diagnostics`` (status ``simulator: lockstep``)
every 2 s of wall time and once more at the end, so a recording of the run holds them; a
progress line is logged every 10 s.

This module is used by :mod:`aitsm_control.nodes.simulator`; it needs rclpy.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from aitsm_control.control.throttle import Throttle

__all__ = ['START_SETTLE_S', 'LockstepDriver', 'LockstepStats', 'StartGate',
           'lockstep_command_qos']

#: After the start condition holds, wait this long before the first step [s].
START_SETTLE_S = 0.5
#: How often the start condition is checked [s].
GATE_CHECK_S = 0.02
#: Minimum interval between two "missed command" warnings [s].
MISS_WARN_THROTTLE_S = 2.0
#: Marker of the log line written when ``lockstep_steps`` steps are done.
FINISHED_MARKER = 'lockstep finished:'
#: Marker of the progress log line.
PROGRESS_MARKER = 'lockstep progress:'
#: The counters go out on ``diagnostics`` this often (wall time) and at the end [s].
DIAGNOSTICS_PERIOD_S = 2.0
#: A progress line is logged this often (wall time) [s].
PROGRESS_PERIOD_S = 10.0
#: At the end, wait this long for reliable subscribers to acknowledge everything [s]
#: (more than one Fast DDS heartbeat period, 3 s).
DELIVERY_TIMEOUT_S = 3.5
#: Name of the DiagnosticStatus with the counters.
STATUS_NAME = 'simulator: lockstep'


def lockstep_command_qos():
    """Command subscription in lockstep: RELIABLE, KEEP_LAST 10 (no command may be lost)."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10, durability=DurabilityPolicy.VOLATILE)


class StartGate:
    """Call ``on_open`` once the first tick may go out.

    Parameters
    ----------
    node : rclpy.node.Node
    publisher : rclpy.publisher.Publisher
        The ``joint_states`` publisher.
    min_subscribers : int
        Subscriptions ``publisher`` must have.
    command_topics : sequence of str
        If given, at least one of them must have a publisher (lockstep: a controller).
    on_open : callable
        Called with no argument, once.
    watched_topic : str, optional
        A topic that must have a subscription too (a recorder's); '' for none.
    settle_s : float
        Wait after the condition first holds [s].
    """

    def __init__(self, node, publisher, min_subscribers, command_topics, on_open,
                 watched_topic='', settle_s=START_SETTLE_S):
        self._node = node
        self._publisher = publisher
        self._min = int(min_subscribers)
        self._topics = [node.resolve_topic_name(t) for t in command_topics]
        self._watched = node.resolve_topic_name(watched_topic) if watched_topic else ''
        self._on_open = on_open
        self._settle_s = settle_s
        self._since = None
        self.opened = False
        self._timer = node.create_timer(GATE_CHECK_S, self._check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        what = [f'{self._min} subscription(s) on {publisher.topic_name}']
        if self._topics:
            what.append(f'a publisher on {" or ".join(self._topics)}')
        if self._watched:
            what.append(f'a subscription on {self._watched}')
        node.get_logger().info(f'waiting for {" and ".join(what)} before the first tick')

    def _ready(self):
        if self._publisher.get_subscription_count() < self._min:
            return False
        if self._watched and not self._node.count_subscribers(self._watched):
            return False
        return not self._topics or any(self._node.count_publishers(t) for t in self._topics)

    def _check(self):
        if self.opened:
            return
        now = time.monotonic()
        if not self._ready():
            self._since = None
            return
        if self._since is None:
            self._since = now
        if now - self._since >= self._settle_s:
            self.opened = True
            self._timer.cancel()
            self._node.get_logger().info('start condition met: first tick')
            self._on_open()


class LockstepStats:
    """Counters of a lockstep run (logged in the final line)."""

    def __init__(self):
        self.steps = 0           # commands stepped on (plant steps taken)
        self.missed = 0          # steps taken after a timeout, with the held command
        self.stale = 0           # commands stamped for a step already taken
        self.wall_start = None   # time.monotonic() of the first joint_states
        self.wall_end = None     # of the last step

    @property
    def wall_s(self):
        """Wall time from the first joint_states to the last step [s] (0 before)."""
        if self.wall_start is None:
            return 0.0
        end = self.wall_end if self.wall_end is not None else time.monotonic()
        return end - self.wall_start

    def line(self):
        wall = self.wall_s
        rate = self.steps / wall if wall > 0 else 0.0
        return (f'{self.steps} steps in {wall:.2f} s wall ({rate:.0f} steps/s), '
                f'{self.missed} missed commands (stepped with the held command), '
                f'{self.stale} stale commands ignored')


class LockstepDriver:
    """Steps the simulator node's plant command by command (see the module docstring).

    Parameters
    ----------
    node : SimulatorNode
        Provides ``_publish_sample(stamp_msg)`` (measure and publish ``joint_states``) and
        ``_step_plant()`` (one plant tick with the held command).
    period_s : float
        Simulation step 1 / rate_hz [s].
    timeout_s : float
        Wall time to wait for a step's command [s], > 0.
    max_steps : int
        Stop after this many steps; 0 = never.
    """

    def __init__(self, node, period_s, timeout_s, max_steps):
        self._node = node
        self.period_ns = int(round(period_s * 1e9))
        self.timeout_s = float(timeout_s)
        self.max_steps = int(max_steps)
        self.stats = LockstepStats()
        self.k = 0
        self.started = False
        self.finished = False
        self._waiting = False
        self._sent_at = 0.0
        self._warn_miss = Throttle(MISS_WARN_THROTTLE_S)
        self._clock_pub = node.create_publisher(
            ClockMsg, '/clock', QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                           history=HistoryPolicy.KEEP_LAST, depth=10))
        self._clock_msg = ClockMsg()
        self._expected = None  # (sec, nanosec) of the step waited for
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(max(self.timeout_s / 4.0, 1e-3), self._check_timeout,
                                        clock=steady)
        self._diag_pub = node.create_publisher(
            DiagnosticArray, 'diagnostics', QoSProfile(
                reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                depth=10))
        self._diag_timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_counters,
                                             clock=steady)
        self._last_progress = time.monotonic()

    # ------------------------------------------------------------------ stepping
    def start(self):
        """Publish step 0 (called by the start gate)."""
        self.started = True
        self.stats.wall_start = time.monotonic()
        self._publish_step()

    def _publish_step(self):
        stamp = Time(nanoseconds=self.k * self.period_ns).to_msg()
        self._expected = (stamp.sec, stamp.nanosec)
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        self._waiting = True
        self._sent_at = time.monotonic()
        self._node._publish_sample(stamp)

    def _advance(self):
        self._waiting = False
        self._node._step_plant()
        self.stats.steps += 1
        self.k += 1
        if self.max_steps and self.k >= self.max_steps:
            self.finished = True
            self.stats.wall_end = time.monotonic()
            self._timer.cancel()
            self._diag_timer.cancel()
            self.publish_counters()
            delivered = self._wait_for_delivery()
            self._node.get_logger().info(
                f'{FINISHED_MARKER} {self.stats.line()}; '
                + ('everything published was acknowledged' if delivered else
                   f'NOT acknowledged by every reliable subscriber within '
                   f'{DELIVERY_TIMEOUT_S:g} s'))
            return
        self._publish_step()

    def on_command(self, stamp):
        """A valid command was accepted (and is now the held command).

        Parameters
        ----------
        stamp : builtin_interfaces.msg.Time or None
            Its ``header.stamp``; None for a command without one (Float64MultiArray).
        """
        if not self._waiting:
            if self.started and not self.finished:
                self.stats.stale += 1
            return
        if stamp is not None and (stamp.sec, stamp.nanosec) != self._expected:
            self.stats.stale += 1
            return
        self._advance()

    def _check_timeout(self):
        if not self._waiting or time.monotonic() - self._sent_at < self.timeout_s:
            return
        self.stats.missed += 1
        if self._warn_miss.ready():
            self._node.get_logger().warning(
                f'lockstep: no command for step {self.k} (t = {self.k * self.period_ns * 1e-9:.3f}'
                f' s) within {self.timeout_s:g} s; stepping with the held command '
                f'({self.stats.missed} missed so far)')
        self._advance()

    def _wait_for_delivery(self):
        """Wait until every reliable subscriber (a recorder) has all that was published.

        A reader that missed a sample gets it again after the publisher's next heartbeat
        (every 3 s with Fast DDS); after this, stopping the node loses nothing.
        """
        timeout = Duration(seconds=DELIVERY_TIMEOUT_S)
        return all([pub.wait_for_all_acked(timeout)
                    for pub in (self._node._pub, self._diag_pub, self._clock_pub)])

    def publish_counters(self):
        """Publish the counters as a DiagnosticStatus (recorded with the trial)."""
        if not self.started:
            return
        st = self.stats
        wall = st.wall_s
        level = DiagnosticStatus.OK if not st.missed else DiagnosticStatus.WARN
        status = DiagnosticStatus(
            level=level, name=STATUS_NAME, hardware_id=self._node.get_fully_qualified_name(),
            message=('finished' if self.finished else 'running') + (
                f', {st.missed} missed commands' if st.missed else ''),
            values=[KeyValue(key=k, value=str(v)) for k, v in (
                ('steps', st.steps), ('missed_commands', st.missed),
                ('stale_commands', st.stale), ('wall_s', f'{wall:.6f}'),
                ('steps_per_s', f'{st.steps / wall if wall > 0 else 0.0:.3f}'),
                ('sim_time_s', f'{self.k * self.period_ns * 1e-9:.6f}'),
                ('finished', str(self.finished).lower()))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = Time(nanoseconds=self.k * self.period_ns).to_msg()
        self._diag_pub.publish(msg)
        now = time.monotonic()
        if not self.finished and now - self._last_progress >= PROGRESS_PERIOD_S:
            self._last_progress = now
            self._node.get_logger().info(f'{PROGRESS_MARKER} {st.line()}')

    def summary(self):
        """The final log line (also when stopped before ``lockstep_steps``)."""
        return f'lockstep: {self.stats.line()}'
