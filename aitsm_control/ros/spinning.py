"""How the controller and the simulator spin: the executor, the deadline loop, a clean stop.

Both nodes take a read-only parameter ``executor`` (:data:`EXECUTORS`):

- ``events`` (default): ``rclpy.experimental.EventsExecutor``, the C++ events executor of
  rclpy 7 (Jazzy). It dispatches timers and subscriptions from C++, without the Python
  wait-set rebuild the SingleThreadedExecutor does on every wake-up, which at 1 kHz is
  most of a node's CPU and much of its timer jitter (``docs/performance.md``, "Executor").
- ``single``: ``rclpy.executors.SingleThreadedExecutor``, rclpy's default.

The recorder takes the same parameter with the default ``single``, where it arms a
lost-message callback (``docs/recording.md``).

Both executors run every callback on the thread that spins, one at a time, so the nodes
need no locks. What is here:

- :func:`spin`: ``spin_once`` in a loop until a stop request or the context's shutdown,
  because the EventsExecutor's ``spin()`` never returns to Python, so a Python signal
  handler would never run (Ctrl-C would hang);
- :func:`spin_with_deadlines`: the controller's ``timer: loop``, the tick called at
  absolute deadlines from that same thread, between callbacks;
- :class:`StopRequest`: SIGINT / SIGTERM as a flag the spin loop checks (the controller,
  which publishes a zero command after the loop, and the recorder, which writes what it was
  delivered; the simulator keeps rclpy's handler);
- :func:`make_executor` and :func:`executor_param`: the executor of the ``executor``
  parameter, and that parameter's spec;
- :class:`BackgroundNode`: a node spun on a thread of its own, for probes beside the nodes;
- :func:`set_timer_slack_from_env`: the Linux timer slack from ``$AITSM_TIMER_SLACK_NS``.

Two more limits of the EventsExecutor in rclpy 7.1.6 (``docs/performance.md``): it raises
``SystemError`` for a subscription callback that takes a ``MessageInfo`` argument (the
nodes' callbacks do not), and rmw_fastrtps before ros2/rmw_fastrtps#890 can deadlock it
when a subscription has a QoS *event* callback armed (e.g. ``message_lost``) while samples
are lost. The controller and the simulator arm no such callback, only rclpy's default
incompatible-QoS / incompatible-type handlers, whose events fire at discovery.
"""

import ctypes
import math
import os
import signal
import sys
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from aitsm_control.core.schema import STRING, ParamSpec

#: Values of the ``executor`` parameter. The controller and the simulator default to the
#: first; the recorder to ``single`` (see :func:`executor_param`).
EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = EXECUTORS[0]
#: Longest wait in one ``spin_once`` [s]: bounds how long a stop request waits.
SPIN_TIMEOUT_S = 0.1
#: Ready events taken before a late tick (:func:`spin_with_deadlines`): a JointState, the
#: parameter and trajectory callbacks that may be queued beside it.
DRAIN_EVENTS = 3

__all__ = ['DEFAULT_EXECUTOR', 'EXECUTORS', 'BackgroundNode', 'StopRequest', 'executor_param',
           'make_executor', 'set_timer_slack', 'set_timer_slack_from_env', 'spin',
           'spin_once', 'spin_with_deadlines']


def executor_param(default=DEFAULT_EXECUTOR, note=''):
    """The spec of a node's read-only ``executor`` parameter (one of :data:`EXECUTORS`).

    Parameters
    ----------
    default : str
    note : str, optional
        Why this node's default is what it is, appended to the description.
    """
    return ParamSpec('executor', STRING, '-', 'Executor main() spins the node with: events = '
                     'rclpy.experimental.EventsExecutor (C++ dispatch: lower jitter and CPU), '
                     'single = rclpy SingleThreadedExecutor' + (f'; {note}' if note else '')
                     + '.', default=default, read_only=True, choices=EXECUTORS)


def make_executor(kind, context=None):
    """A new executor of ``kind`` (one of :data:`EXECUTORS`) on ``context``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'executor {kind!r}: must be one of {", ".join(EXECUTORS)}')


class BackgroundNode:
    """A node in a ROS context of its own, spun on a daemon thread.

    For probes and listeners that run beside the nodes they watch (the tests, the
    benchmarks): create the publishers and subscriptions on :attr:`node`, then
    :meth:`start`; :meth:`close` stops the thread and shuts the context down.

    Parameters
    ----------
    name : str
        Node name.
    namespace : str, optional
        Node namespace; relative topic names resolve in it.
    domain_id : int, optional
        ROS_DOMAIN_ID of the context (default: the environment's).
    executor : str, optional
        One of :data:`EXECUTORS`; default ``single``.
    """

    def __init__(self, name, namespace='', domain_id=None, executor='single'):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = make_executor(executor, self.context)
        self._thread = None

    def start(self):
        """Start spinning, once the node's entities exist."""
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context shut down while waiting
                if self.context.ok():
                    raise

    def close(self):
        """Stop spinning, destroy the node and shut its context down."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self._thread is not None:
            self._thread.join(timeout=5.0)


class StopRequest:
    """Turns SIGINT and SIGTERM into a flag that :func:`spin` checks.

    The first signal only sets the flag: no exception is raised inside a callback (half
    a tick, or a message already taken from the middleware), and the loop ends within
    :data:`SPIN_TIMEOUT_S`. A second one raises ``KeyboardInterrupt``, for a node stuck
    outside the loop, unless ``repeat_raises`` is false (the recorder: a second Ctrl-C must
    not cut short the writing of what was delivered). Use it with
    ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)`` so that rclpy
    does not shut the context down first.

    Parameters
    ----------
    signals : tuple of int
    repeat_raises : bool
    """

    def __init__(self, signals=(signal.SIGINT, signal.SIGTERM), repeat_raises=True):
        self.requested = False
        self.signum = None
        self.repeat_raises = repeat_raises
        for signum in signals:
            signal.signal(signum, self._handle)

    def _handle(self, signum, frame):
        del frame
        if self.requested:
            if self.repeat_raises:
                raise KeyboardInterrupt
            return
        self.requested = True
        self.signum = signum


def spin(node, kind, stop=None, tick=None):
    """Spin ``node`` on a new executor of ``kind`` until ``stop`` is requested or the
    context shuts down.

    Parameters
    ----------
    node : rclpy.node.Node
    kind : str
        One of :data:`EXECUTORS`.
    stop : StopRequest, optional
        Without one, only a context shutdown (rclpy's own signal handler) ends the loop.
    tick : (callable, float) or (callable, float, float), optional
        ``(callback, period[, spin])``: call ``callback()`` at absolute deadlines
        ``t0 + i*period`` of ``time.perf_counter`` from this same thread, between the
        executor's callbacks, busy-polling the last ``spin`` seconds before each (see
        :func:`spin_with_deadlines`), instead of an rclpy timer.
    """
    executor = make_executor(kind, node.context)
    executor.add_node(node)
    context = node.context
    try:
        if tick is not None:
            spin_with_deadlines(executor, context, stop, *tick)
        while context.ok() and not (stop is not None and stop.requested):
            if not spin_once(executor, context, stop, SPIN_TIMEOUT_S):
                break
    finally:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001 - the context may be gone already
            pass
        executor.shutdown(timeout_sec=1.0)


def spin_once(executor, context, stop, timeout_sec):
    """``executor.spin_once(timeout_sec)``; returns False if it raised because the context
    shut down (or a stop was requested) during the call.

    rclpy's EventsExecutor can raise from ``spin_once`` when Ctrl-C shuts the context down
    while it is handling an event (seen on a simulator stopped with SIGINT under load:
    ``RuntimeError: Unable to convert call argument '0' to Python object``): that is the end
    of the spin, not a failure. Raised at any other time, the error is real and propagates.
    """
    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except RuntimeError:
        if context.ok() and not (stop is not None and stop.requested):
            raise
        return False
    return True


def spin_with_deadlines(executor, context, stop, callback, period, spin=0.0,
                        clock=time.perf_counter):
    """Run ``callback`` at absolute deadlines and the executor's work in between.

    One thread: while the next deadline is ahead, ``executor.spin_once`` waits for work
    with a timeout that ends ``spin`` seconds before the deadline; from then on it only
    polls the executor (``spin_once(0)``) in a busy loop, so that the CPU does not go idle
    right before the tick (a tick that starts on a CPU just woken from idle runs with cold
    caches, about twice as slow here); at the deadline ``callback()`` runs. The
    deadlines are ``t0 + i*period`` (no drift: a late call does not move the next one).
    A deadline that has passed runs at once; deadlines more than a period in the past are
    skipped rather than run back to back. The period the callback measures itself stays honest:
    this only decides when it is called.

    Before a callback that no ``spin_once`` preceded since the last one (a late deadline,
    run at once), up to :data:`DRAIN_EVENTS` ready events are taken first: a sample that
    arrived while the loop was late must reach the tick before its watchdog judges the
    driver silent.
    """
    next_t = clock() + period
    spun = True   # whether the executor was spun since the last callback
    while context.ok() and not (stop is not None and stop.requested):
        remaining = next_t - clock()
        if remaining > spin:
            if not spin_once(executor, context, stop, min(remaining - spin, SPIN_TIMEOUT_S)):
                return
            spun = True
            continue
        if remaining > 0.0:
            if not spin_once(executor, context, stop, 0.0):
                return
            spun = True
            continue
        if not spun:
            for _ in range(DRAIN_EVENTS):
                if not spin_once(executor, context, stop, 0.0):
                    return
        spun = False
        callback()
        next_t += period
        behind = clock() - next_t
        if behind > period:  # deadlines more than a period old are skipped, not run
            next_t += math.floor(behind / period) * period


def set_timer_slack(nanoseconds=1):
    """Ask Linux to wake this thread's (and its future threads') timed waits within
    ``nanoseconds`` instead of the default 50 us; returns whether it took effect.

    Call before ``rclpy.init`` so that the middleware's and the executor's threads inherit
    it. A no-op (False) off Linux.
    """
    if not sys.platform.startswith('linux'):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_TIMERSLACK = 29
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(int(nanoseconds)), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


#: Environment variable read by :func:`set_timer_slack_from_env` [ns].
TIMER_SLACK_ENV = 'AITSM_TIMER_SLACK_NS'


def set_timer_slack_from_env():
    """:func:`set_timer_slack` with ``$AITSM_TIMER_SLACK_NS`` if it is set (a positive
    number of ns; 0 restores the kernel's default, 50 us). Unset: nothing is changed (the
    measured effect was not consistent, docs/performance.md). Returns the value applied,
    or None."""
    raw = os.environ.get(TIMER_SLACK_ENV, '').strip()
    try:
        ns = int(raw)
    except ValueError:
        return None
    if ns < 0:
        return None
    return ns if set_timer_slack(ns) else None
