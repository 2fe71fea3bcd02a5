"""Check a running driver (or the ``simulator`` node) against the driver contract.

Usage::

    python -m aitsm_control.trials.conformance [--namespace NS] [--duration S]
        [--joint-names joint1 joint2] [--rate 1000] [--command-test] [--ros-args ...]

It subscribes to ``joint_states`` in the namespace for ``--duration`` seconds and checks
what ``docs/driver_contract.md`` asks of a driver: the topic's type, the QoS it offers
(``get_publishers_info_by_topic``, checked against the controller's subscription), the
joint names and array sizes, finite values, the publishing rate (>= 0.9 x ``--rate``),
strictly increasing stamps close to this node's clock, and that a command subscriber
exists on ``joint_commands`` and/or ``controller/commands``.

With ``--command-test`` it also sends small effort commands (``--command-effort``,
default 0.1 N m) in both command forms, and a NaN command, and checks that the ``effort``
reported in ``joint_states`` follows the valid ones and ignores the invalid one. This
moves a real arm (and releases a simulator held waiting for its first command): run it
only with the arm supported or free to move. The driver keeps applying the last test
command afterwards, as the contract says; stop the driver when done.

It prints a table of PASS / FAIL / SKIP rows and exits 0 if no row failed, 1 otherwise
(2 for a bad command line).

One module of about 580 lines for a reason: it is one checker whose rows follow
``docs/driver_contract.md`` in order, each a few lines against the samples collected from one
subscription; split, a row and the clause it checks would live apart.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import statistics
import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.duration import Infinite
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from aitsm_control.control.joint_state_check import JointStateSelector
from aitsm_control.ros.qos import publisher_qos, state_qos

__all__ = [
    'Check',
    'ConformanceOptions',
    'JointStateCollector',
    'Sample',
    'format_table',
    'main',
    'run_checks',
]

STATE_TOPIC = 'joint_states'
COMMAND_TOPIC = 'joint_commands'
COMMANDS_ARRAY_TOPIC = 'controller/commands'
STATE_TYPE = 'sensor_msgs/msg/JointState'
COMMAND_TYPE = 'sensor_msgs/msg/JointState'
COMMANDS_ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
#: A driver must publish at least this fraction of the nominal rate.
MIN_RATE_FRACTION = 0.9
#: Test commands are re-sent at this rate until the effort follows [Hz].
COMMAND_RESEND_HZ = 100.0

PASS, FAIL, SKIP = 'PASS', 'FAIL', 'SKIP'


@dataclasses.dataclass
class Check:
    """One row of the report."""

    name: str
    status: str
    detail: str


@dataclasses.dataclass(frozen=True)
class Sample:
    """One received JointState: receive time and stamp [ns of the node clock], arrays."""

    recv_ns: int
    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


@dataclasses.dataclass
class ConformanceOptions:
    """What to check (the command-line options of `main`)."""

    namespace: str = ''
    duration: float = 3.0
    joint_names: tuple = ('joint1', 'joint2')
    rate: float = 1000.0
    stamp_tolerance: float = 0.1
    discovery_timeout: float = 10.0
    command_test: bool = False
    command_effort: float = 0.1
    effort_tolerance: float = 1e-3
    command_timeout: float = 3.0


class JointStateCollector:
    """Subscribe to a JointState topic and keep every message as a `Sample`.

    BEST_EFFORT with a deep queue (matches any publisher, and a busy checker loses
    nothing to its own latency).
    """

    def __init__(self, node: Node, topic: str = STATE_TOPIC, depth: int = 1000) -> None:
        self._clock = node.get_clock()
        self.samples: list[Sample] = []
        qos = QoSProfile(
            reliability=ReliabilityPolicy.BEST_EFFORT,
            history=HistoryPolicy.KEEP_LAST,
            depth=depth,
            durability=DurabilityPolicy.VOLATILE,
        )
        self.subscription = node.create_subscription(JointState, topic, self._cb, qos)

    def _cb(self, msg: JointState) -> None:
        st = msg.header.stamp
        self.samples.append(Sample(
            self._clock.now().nanoseconds,
            st.sec * 1_000_000_000 + st.nanosec,
            tuple(msg.name),
            tuple(msg.position),
            tuple(msg.velocity),
            tuple(msg.effort),
        ))

    def clear(self) -> None:
        self.samples = []

    @property
    def last(self) -> Sample | None:
        return self.samples[-1] if self.samples else None


def _spin_until(executor, pred: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() >= end:
            return False
        executor.spin_once(timeout_sec=0.01)


def _spin_for(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def _qos_text(q: QoSProfile) -> str:
    return f'{q.reliability.name.lower()}, {q.durability.name.lower()}'


def _as_used(q: QoSProfile) -> QoSProfile:
    """A local profile with the unset policies DDS fills in (infinite deadline, lifespan
    and lease, automatic liveliness), comparable with a profile read from the graph."""
    q = copy.copy(q)
    for attr in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        if getattr(q, attr).nanoseconds == 0:
            setattr(q, attr, Infinite)
    if q.liveliness == LivelinessPolicy.SYSTEM_DEFAULT:
        q.liveliness = LivelinessPolicy.AUTOMATIC
    return q


def _compat(pub: QoSProfile, sub: QoSProfile) -> tuple[bool, str]:
    c, reason = qos_check_compatible(_as_used(pub), _as_used(sub))
    return c != QoSCompatibility.ERROR, reason.strip()


#: Attempts of the NaN-command check, and the gap between two valid commands of this
#: process that makes an attempt void (a driver's command timeout may have fired) [s].
NAN_ATTEMPTS = 3
STALL_S = 0.03


def _effort_of(sample: Sample, names: Sequence[str]) -> list[float] | None:
    if len(sample.effort) != len(sample.name):
        return None
    where = {n: i for i, n in enumerate(sample.name)}
    if any(n not in where for n in names):
        return None
    return [sample.effort[where[n]] for n in names]


def _test_efforts(names: Sequence[str], e: float, flip: bool) -> list[float]:
    # Distinct magnitudes and alternating signs, so that swapped joints are noticed.
    n = len(names)
    out = [e * (1.0 - 0.5 * i / max(n, 1)) * (-1.0) ** i for i in range(n)]
    return [-v for v in reversed(out)] if flip else out


class _Checker:
    def __init__(self, node: Node, executor, opts: ConformanceOptions) -> None:
        self.node, self.ex, self.o = node, executor, opts
        self.names = list(opts.joint_names)
        self.rows: list[Check] = []
        self.state_topic = node.resolve_topic_name(STATE_TOPIC)
        self.cmd_topic = node.resolve_topic_name(COMMAND_TOPIC)
        self.arr_topic = node.resolve_topic_name(COMMANDS_ARRAY_TOPIC)
        self.col = JointStateCollector(node, STATE_TOPIC)

    def add(self, name: str, ok: bool | None, detail: str) -> None:
        status = SKIP if ok is None else (PASS if ok else FAIL)
        self.rows.append(Check(name, status, detail))

    # -------------------------------------------------------------- discovery, QoS
    def check_topic(self) -> bool:
        n = self.node
        found = _spin_until(
            self.ex, lambda: bool(n.get_publishers_info_by_topic(self.state_topic)),
            self.o.discovery_timeout,
        )
        if not found:
            self.add('joint_states publisher', False,
                     f'no publisher on {self.state_topic} within '
                     f'{self.o.discovery_timeout:g} s')
            return False
        # The graph learns the publishing node's name a little after the endpoint itself.
        _spin_until(self.ex, lambda: all(
            i.node_name != '_NODE_NAME_UNKNOWN_'
            for i in n.get_publishers_info_by_topic(self.state_topic)), 2.0)
        infos = n.get_publishers_info_by_topic(self.state_topic)
        who = ', '.join(sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                                for i in infos}))
        types = sorted({i.topic_type for i in infos})
        self.add('joint_states type', types == [STATE_TYPE],
                 f'{self.state_topic}: {", ".join(types)} from {who}')
        bad = []
        text = []
        for i in infos:
            ok, reason = _compat(i.qos_profile, state_qos())
            text.append(_qos_text(i.qos_profile))
            if not ok:
                bad.append(f'{i.node_name}: {reason}')
        detail = 'offered ' + '; '.join(sorted(set(text)))
        if bad:
            detail += ' -- incompatible with the controller subscription: ' + '; '.join(bad)
        elif any(i.qos_profile.reliability != ReliabilityPolicy.RELIABLE for i in infos):
            detail += ' (works with the controller; reliable subscribers get nothing)'
        self.add('joint_states QoS', not bad, detail)
        return types == [STATE_TYPE]

    def check_command_subscribers(self) -> dict[str, bool]:
        n = self.node
        avail = {}
        for label, topic, mtype in (
            ('joint_commands subscriber', self.cmd_topic, COMMAND_TYPE),
            ('controller/commands subscriber', self.arr_topic, COMMANDS_ARRAY_TYPE),
        ):
            _spin_until(self.ex, lambda t=topic: bool(n.get_subscriptions_info_by_topic(t)),
                        1.0)
            infos = n.get_subscriptions_info_by_topic(topic)
            if not infos:
                avail[topic] = False
                self.rows.append(Check(label, SKIP, f'no subscriber on {topic}'))
                continue
            types = sorted({i.topic_type for i in infos})
            bad = [f'{i.node_name}: {_compat(publisher_qos(), i.qos_profile)[1]}'
                   for i in infos if not _compat(publisher_qos(), i.qos_profile)[0]]
            ok = types == [mtype] and not bad
            avail[topic] = ok
            who = ', '.join(sorted({i.node_name for i in infos}))
            detail = f'{topic}: {", ".join(types)} from {who}, ' + '; '.join(
                sorted({_qos_text(i.qos_profile) for i in infos}))
            if types != [mtype]:
                detail += f' -- expected {mtype}'
            if bad:
                detail += ' -- incompatible with the controller publisher: ' + '; '.join(bad)
            self.add(label, ok, detail)
        if not any(avail.values()):
            self.add('command subscriber', False,
                     f'the driver must subscribe to {self.cmd_topic} (JointState) or '
                     f'{self.arr_topic} (Float64MultiArray)')
        return avail

    # -------------------------------------------------------------- joint_states
    def check_stream(self) -> bool:
        o = self.o
        if not _spin_until(self.ex, lambda: bool(self.col.samples), o.discovery_timeout):
            self.add('joint_states messages', False,
                     f'no message on {self.state_topic} within {o.discovery_timeout:g} s')
            return False
        self.col.clear()
        _spin_for(self.ex, o.duration)
        s = list(self.col.samples)
        if len(s) < 2:
            self.add('joint_states messages', False,
                     f'{len(s)} message(s) in {o.duration:g} s')
            return False
        self.add('joint_states messages', True, f'{len(s)} in {o.duration:g} s')

        sel = JointStateSelector(self.names)
        bad_names = bad_sizes = bad_finite = None
        for m in s:
            where = {}
            dup = len(set(m.name)) != len(m.name)
            for i, nm in enumerate(m.name):
                where.setdefault(nm, i)
            if bad_names is None and (dup or any(nm not in where for nm in self.names)):
                bad_names = f'got {list(m.name)}, expected {self.names}' + (
                    ' (a name appears twice)' if dup else '')
            sizes = (len(m.position), len(m.velocity), len(m.effort))
            if bad_sizes is None and sizes != (len(m.name),) * 3:
                bad_sizes = (f'{len(m.name)} names, position/velocity/effort sizes '
                             f'{sizes[0]}/{sizes[1]}/{sizes[2]}')
            if bad_finite is None and bad_names is None and bad_sizes is None:
                _, why = sel.check(m.name, m.position, m.velocity, m.effort)
                vals = [m.velocity[where[n]] for n in self.names] + \
                    [m.effort[where[n]] for n in self.names]
                if why is None and not all(math.isfinite(v) for v in vals):
                    why = f'non-finite velocity/effort {vals}'
                if why is not None:
                    bad_finite = why
        self.add('joint names', bad_names is None,
                 bad_names or f'{self.names}' + (
                     f' (message order {list(s[0].name)})'
                     if list(s[0].name) != self.names else ''))
        self.add('array sizes', bad_sizes is None,
                 bad_sizes or 'position, velocity, effort: one entry per name')
        if bad_names is None and bad_sizes is None:
            self.add('finite values', bad_finite is None, bad_finite or 'all finite')
        else:
            self.add('finite values', None, 'not checked: names or sizes wrong')

        stamps = [m.stamp_ns for m in s]
        span = (stamps[-1] - stamps[0]) * 1e-9
        diffs = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
        n_bad = sum(1 for d in diffs if d <= 0)
        self.add('stamps increasing', n_bad == 0,
                 f'{n_bad} of {len(diffs)} stamps not after the previous one'
                 if n_bad else f'{len(diffs)} steps, all > 0')
        rate = (len(s) - 1) / span if span > 0 else 0.0
        max_gap = max(diffs) * 1e-9 if diffs else 0.0
        need = MIN_RATE_FRACTION * o.rate
        self.add('rate', rate >= need,
                 f'{rate:.0f} Hz from stamps (need >= {need:.0f} Hz), longest gap '
                 f'{max_gap * 1e3:.1f} ms')
        lat = [(m.recv_ns - m.stamp_ns) * 1e-9 for m in s]
        med = statistics.median(lat)
        worst = max(lat, key=abs)
        self.add('stamps near clock', abs(med) <= o.stamp_tolerance,
                 f'receive time - stamp: median {med * 1e3:.1f} ms, worst {worst * 1e3:.1f} ms '
                 f'(need |median| <= {o.stamp_tolerance * 1e3:.0f} ms)')
        return bad_names is None and bad_sizes is None

    # -------------------------------------------------------------- commands
    def _follow(self, publish: Callable[[], None], want: list[float]) -> tuple[bool, str]:
        """Publish until the reported effort equals `want`; return (ok, detail)."""
        o = self.o
        t0 = time.monotonic()
        period = 1.0 / COMMAND_RESEND_HZ
        next_pub = t0
        seen: list[float] | None = None
        while time.monotonic() - t0 < o.command_timeout:
            now = time.monotonic()
            if now >= next_pub:
                publish()
                next_pub = now + period
            self.ex.spin_once(timeout_sec=0.002)
            last = self.col.last
            if last is None:
                continue
            seen = _effort_of(last, self.names)
            if seen is not None and all(
                abs(a - b) <= o.effort_tolerance for a, b in zip(seen, want, strict=True)
            ):
                return True, f'effort {_fmt(seen)} N m after {(now - t0) * 1e3:.0f} ms'
        return False, (f'sent {_fmt(want)} N m for {o.command_timeout:g} s, joint_states '
                       f'effort still {_fmt(seen) if seen is not None else "absent"}')

    def _stamp(self):
        last = self.col.last
        msg = JointState()
        if last is not None:
            msg.header.stamp.sec = last.stamp_ns // 1_000_000_000
            msg.header.stamp.nanosec = last.stamp_ns % 1_000_000_000
        return msg

    def check_commands(self, avail: dict[str, bool]) -> None:
        o = self.o
        labels = ('command: joint_commands', 'command: invalid dropped',
                  'command: controller/commands')
        if not o.command_test:
            for label in labels:
                self.add(label, None, 'not run: pass --command-test (moves the arm)')
            return
        qos = publisher_qos()
        js_pub = self.node.create_publisher(JointState, COMMAND_TOPIC, qos)
        arr_pub = self.node.create_publisher(Float64MultiArray, COMMANDS_ARRAY_TOPIC, qos)
        # Give discovery a moment so that the first commands are not lost.
        _spin_until(self.ex, lambda: js_pub.get_subscription_count() > 0
                    or arr_pub.get_subscription_count() > 0, 2.0)
        want_js = _test_efforts(self.names, o.command_effort, flip=False)
        order = list(reversed(self.names))  # the driver must match by name, not order

        def send_js(values=want_js):
            msg = self._stamp()
            msg.name = order
            msg.effort = [values[self.names.index(n)] for n in order]
            js_pub.publish(msg)

        last_good = None
        if avail.get(self.cmd_topic):
            ok, detail = self._follow(send_js, want_js)
            self.add(labels[0], ok, detail)
            if ok:
                last_good = want_js
        else:
            self.add(labels[0], None, f'no subscriber on {self.cmd_topic}')

        if last_good is not None:
            def send_nan():
                msg = self._stamp()
                msg.name = list(self.names)
                msg.effort = [math.nan] * len(self.names)
                js_pub.publish(msg)

            # The last valid command is re-sent between the NaN ones, so that a driver's
            # command watchdog (the simulator's command_timeout) does not fire meanwhile.
            # If this process itself stalls longer than such a timeout (a loaded machine),
            # a zero effort may be the watchdog's, not the NaN's: that attempt is repeated.
            for _attempt in range(NAN_ATTEMPTS):
                end = time.monotonic() + 0.3
                changed = None
                stalled = False
                last_sent = time.monotonic()
                while time.monotonic() < end:
                    send_nan()
                    _spin_for(self.ex, 0.5 / COMMAND_RESEND_HZ)
                    send_js(last_good)
                    now = time.monotonic()
                    stalled = stalled or now - last_sent > STALL_S
                    last_sent = now
                    _spin_for(self.ex, 0.5 / COMMAND_RESEND_HZ)
                    last = self.col.last
                    seen = _effort_of(last, self.names) if last is not None else None
                    if seen is None or any(
                        not abs(a - b) <= o.effort_tolerance
                        for a, b in zip(seen, last_good, strict=True)
                    ):
                        changed = seen
                        break
                if changed is None or not stalled or any(changed):
                    break
                self._follow(send_js, last_good)   # the driver's timeout over: try again
            self.add(labels[1], changed is None,
                     'NaN command ignored, effort kept at the last valid command'
                     if changed is None else f'after a NaN command the effort is {changed}')
        else:
            self.add(labels[1], None, 'not run: needs a working joint_commands subscriber')

        if avail.get(self.arr_topic):
            want_arr = _test_efforts(self.names, o.command_effort, flip=True)

            def send_arr():
                arr_pub.publish(Float64MultiArray(data=want_arr))

            ok, detail = self._follow(send_arr, want_arr)
            self.add(labels[2], ok, detail)
        else:
            self.add(labels[2], None, f'no subscriber on {self.arr_topic} (optional)')
        self.node.destroy_publisher(js_pub)
        self.node.destroy_publisher(arr_pub)


def _fmt(values) -> str:
    return '[' + ', '.join(f'{v:.4g}' for v in values) + ']'


def run_checks(node: Node, executor, opts: ConformanceOptions) -> list[Check]:
    """Run every check with `node` (already added to `executor`); return the rows."""
    c = _Checker(node, executor, opts)
    if c.check_topic():
        c.check_stream()
    avail = c.check_command_subscribers()
    if any(r.status == FAIL for r in c.rows if r.name.startswith('joint_states')):
        c.add('command test', None, 'not run: joint_states does not conform')
    else:
        c.check_commands(avail)
    return c.rows


def format_table(rows: Sequence[Check]) -> str:
    """The report: one line per check, then a RESULT line."""
    w = max([len(r.name) for r in rows] + [5])
    lines = [f'{"check":<{w}}  result  detail', f'{"-" * w}  ------  ------']
    lines += [f'{r.name:<{w}}  {r.status:<6}  {r.detail}' for r in rows]
    n = {s: sum(1 for r in rows if r.status == s) for s in (PASS, FAIL, SKIP)}
    verdict = FAIL if n[FAIL] else PASS
    lines.append(f'RESULT: {verdict} ({n[PASS]} passed, {n[FAIL]} failed, '
                 f'{n[SKIP]} skipped)')
    return '\n'.join(lines)


def _positive(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f'must be a number > 0, got {text!r}')
    return v


def parse_args(argv: Sequence[str]) -> ConformanceOptions:
    d = ConformanceOptions()
    p = argparse.ArgumentParser(
        prog='python -m aitsm_control.trials.conformance',
        description='Check a running driver node against the aitsm_control driver '
                    'contract (docs/driver_contract.md). Exit 0 if every check passes.')
    p.add_argument('--namespace', default=d.namespace,
                   help='namespace of the driver topics (default: none)')
    p.add_argument('--duration', type=_positive, default=d.duration,
                   help='seconds of joint_states to record (default %(default)s)')
    p.add_argument('--joint-names', nargs='+', default=list(d.joint_names),
                   help='joints the controller drives (default: %(default)s)')
    p.add_argument('--rate', type=_positive, default=d.rate,
                   help='nominal joint_states rate [Hz] (default %(default)s)')
    p.add_argument('--stamp-tolerance', type=_positive, default=d.stamp_tolerance,
                   help='largest |median(receive time - stamp)| [s] (default %(default)s)')
    p.add_argument('--discovery-timeout', type=_positive, default=d.discovery_timeout,
                   help='seconds to wait for the driver (default %(default)s)')
    p.add_argument('--command-test', action='store_true',
                   help='also send small effort commands and check the reported effort '
                        'follows them. MOVES THE ARM: support it or run on a simulator')
    p.add_argument('--command-effort', type=_positive, default=d.command_effort,
                   help='largest test effort [N m] (default %(default)s)')
    p.add_argument('--effort-tolerance', type=_positive, default=d.effort_tolerance,
                   help='|reported - commanded| effort that counts as equal [N m] '
                        '(default %(default)s)')
    p.add_argument('--command-timeout', type=_positive, default=d.command_timeout,
                   help='seconds for the effort to follow a command (default %(default)s)')
    a = p.parse_args(list(argv))
    if len(set(a.joint_names)) != len(a.joint_names):
        p.error(f'--joint-names: names must be distinct, got {a.joint_names}')
    return ConformanceOptions(
        namespace=a.namespace, duration=a.duration, joint_names=tuple(a.joint_names),
        rate=a.rate, stamp_tolerance=a.stamp_tolerance,
        discovery_timeout=a.discovery_timeout, command_test=a.command_test,
        command_effort=a.command_effort, effort_tolerance=a.effort_tolerance,
        command_timeout=a.command_timeout)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0 pass, 1 fail, 2 usage)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from rclpy.utilities import remove_ros_args

    try:
        opts = parse_args(remove_ros_args(['conformance'] + argv)[1:])
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    rclpy.init(args=['conformance'] + argv)
    node = None
    try:
        try:
            node = Node('conformance_check', namespace=opts.namespace or None)
        except Exception as exc:  # an invalid namespace
            print(f'conformance: error: --namespace {opts.namespace!r}: {exc}',
                  file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        rows = run_checks(node, executor, opts)
        print(format_table(rows))
        return 1 if any(r.status == FAIL for r in rows) else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        print('conformance: interrupted', file=sys.stderr)
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
