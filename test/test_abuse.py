"""Abuse: input that is finite but wrong, and legal changes that are extreme, against the
real processes.

The simulator and the controller run as two processes with the shipped params files
(``config/simulator.yaml``, ``config/aitsm.yaml``) and ``reference: sinusoid``, so that the
arm is tracking the paper's reference, in a random ROS_DOMAIN_ID and namespace of their own.
The test process listens to ``controller/state`` and ``diagnostics`` and makes the bad
input itself: JointStates from a second publisher on ``joint_states``, parameter changes
through the controller's ``set_parameters`` service, JointTrajectory messages on
``controller/reference`` and ``controller/joint_trajectory``. The cases (docs/safety.md,
"Abuse", has the table of what the controller does and the measured times):

1. three joint_states with positions 1e6, stamped a fraction of a ms ahead;
2. positions 1e6 for 5 ms as a reference, and as a JointTrajectory;
3. three joint_states with positions 1e308;
4. alpha = 1e300 (refused), and alpha at its upper bound for 20 ms, then back;
5. effort_limit, state_timeout and use_sim_time changed live;
6. a first effort of 1e308 and of 1000 (wrong units), at start-up and at a recovery;
7. one message stamped at sec = 2^31 - 1, repeated every 100 ms for 3 s;
8. a second joint_states publisher at 5 kHz with conflicting positions;
9. 10 000-joint JointStates at 700 Hz;
10. ``trial --out`` where nothing can be written.

**Back to normal.** Before each injection the run's own tracking sets the band: twice the
largest ``|e|`` of each joint over the last ``PRE_S`` s, plus two encoder counts. The time
back to normal is from the end of the bad input (on the stamps' clock) to the first state
row of a stretch of ``STAY_S`` s in which every tick is fault-free, within that band, and
neither at the clip (``+-effort_limit``) nor at zero. Each case prints it (run with ``-s``);
``BACK_TIMEOUT_S`` only bounds the wait for it (a loop that never recovers fails there),
it is not a speed target.

**Settings beside the shipped files.** ``state_timeout: 0.5`` (as ``test_closed_loop.py``):
on two shared cores the simulator or the controller stalls for more than the shipped 10 ms
now and then, and each such trip restarts the law and the sinusoid, which would hide what
the abuse does (the watchdog itself is tested in ``test_faults.py``). The shared pair also
runs with ``allow_multiple_publishers: true``: the test's publisher is a second one on
``joint_states``, which with the default is itself the fault of case 8 (and makes the
controller drop every sample), so that the bad samples of cases 1, 3, 7 and 9 reach the
checks they are about. Case 8 runs on a pair of its own with the default.

The tests with a pair of their own come first: the shared pair starts with the first test
that needs it and runs until the end of the module, and two pairs at once on two cores
would disturb the numbers.
"""

import contextlib
import math
import os
import random
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.control import safety, state_layout
from aitsm_control.core import SPECS
from aitsm_control.ros.qos import publisher_qos, reference_qos
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
JOINTS = ['joint1', 'joint2']
N_JOINTS = len(JOINTS)
LIMIT = 40.0                          # effort_limit of config/aitsm.yaml [N m]
ENCODER_STEP = math.radians(0.045)    # one count of the simulated encoder [rad]
STATE_TIMEOUT = 0.5                   # see the module docstring [s]
START_TIMEOUT_S = 60.0
Q0 = (math.radians(5.0), math.radians(-5.0))   # the simulator's start pose [rad]
STOP_S = 15.0
#: The loop counts as tracking once its reference time is past this since its last
#: (re)start (the start transient from (5, -5) deg is over) [s] ...
SETTLE_T = 6.0
#: ... and its |e| over the last PRE_S s is below this on every joint [deg].
CEILING_DEG = 2.5
PRE_S = 1.5                           # window of the band before an injection [s]
STAY_S = 1.0                          # normal for this long counts as back [s]
BACK_TIMEOUT_S = 40.0                 # bounds the wait for normal tracking [s]
#: Ticks the law may step on a second publisher's positions, all before the first fault:
#: its first sample after a silence of the driver longer than (its offset) / max_velocity
#: (5 ms here) cannot be told from the arm's; the next one of either source breaks the
#: stream, and the publisher count or the breaks stop it (docs/safety.md, row 8).
MAX_HIJACKED_TICKS = 30
TRACKING_TIMEOUT_S = 40.0             # bounds the wait for tracking before an injection [s]
#: Faulted on every tick for this long before an injection: the pair is locked out [s].
LOCKED_S = 5.0
#: How often a restartable pair may be started again before an injection.
RESTARTS = 3
#: A tick at or above this fraction of effort_limit is at the clip.
CLIP_FRACTION = 0.999

pytestmark = pytest.mark.slow

F = len(state_layout.FIELDS)
_I = state_layout.FIELD_INDEX


# ============================================================ what the test process runs
class Rows:
    """State rows received by a :class:`StateListener`: ``rows['e']`` is (N, n), a scalar
    field (``t``, ``stamp``, ``fault`` ...) is (N,); ``mono`` the receive times [s]."""

    def __init__(self, mono, data):
        self.mono = mono
        self.data = data

    def __len__(self):
        return self.mono.shape[0]

    def __getitem__(self, name):
        column = self.data[:, _I[name], :]
        return column[:, 0] if name in state_layout.SCALAR_FIELDS else column

    def between(self, start, end=math.inf):
        """The rows received in [start, end) (monotonic time)."""
        lo, hi = np.searchsorted(self.mono, [start, end])
        return Rows(self.mono[lo:hi], self.data[lo:hi])


class StateListener(BackgroundNode):
    """Every ``controller/state`` message with its receive time, on an EventsExecutor.

    A raw subscription (decoded when asked): the test process shares two cores with the
    nodes it watches, and a slow listener loses samples.
    """

    def __init__(self, domain, namespace):
        super().__init__('abuse_listener', namespace, domain, executor='events')
        self._raw = []
        self._n = 0
        self._mono = np.empty(0)
        self._data = np.empty((0, F, N_JOINTS))
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.subscription = self.node.create_subscription(
            Float64MultiArray, 'controller/state',
            lambda raw: self._raw.append((time.monotonic(), raw)), qos, raw=True)
        self.start()

    def _decode(self):
        end = len(self._raw)
        if end > self._mono.shape[0]:
            cap = max(2 * self._mono.shape[0], end, 4096)
            mono, data = np.empty(cap), np.empty((cap, F, N_JOINTS))
            mono[:self._n], data[:self._n] = self._mono[:self._n], self._data[:self._n]
            self._mono, self._data = mono, data
        for i in range(self._n, end):
            mono, raw = self._raw[i]
            self._raw[i] = None
            msg = deserialize_message(raw, Float64MultiArray)
            if i == 0:
                fields, joints = state_layout.parse_labels(msg.layout)
                assert fields == state_layout.FIELDS and list(joints) == JOINTS
            self._mono[i] = mono
            self._data[i] = np.frombuffer(msg.data, dtype=np.float64).reshape(F, N_JOINTS)
        self._n = end

    def rows(self, since=-math.inf, until=math.inf):
        """The rows received in [since, until) (time.monotonic)."""
        self._decode()
        return Rows(self._mono[:self._n], self._data[:self._n]).between(since, until)

    def latest(self):
        rows = self.rows()
        return None if not len(rows) else Rows(rows.mono[-1:], rows.data[-1:])


class Probe(BackgroundNode):
    """The test's side: diagnostics, parameter services, and the bad input's publishers.

    ``joint_states`` is created only when asked for: a pair that runs with the default
    ``allow_multiple_publishers: false`` must see no second publisher unless the test
    makes one.
    """

    def __init__(self, domain, namespace, joint_states=True):
        super().__init__('abuse_probe', namespace, domain, executor='single')
        self.diagnostics = []      # (receive time, {status name: DiagnosticStatus})
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, 50)
        self.js_pub = (self.node.create_publisher(JointState, 'joint_states', publisher_qos())
                       if joint_states else None)
        self.ref_pub = self.node.create_publisher(JointTrajectory, 'controller/reference',
                                                  reference_qos())
        self.traj_pub = self.node.create_publisher(JointTrajectory,
                                                   'controller/joint_trajectory',
                                                   reference_qos())
        self._clients = {}
        self.start()

    def _on_diag(self, msg):
        statuses = {s.name: s for s in msg.status if s.name.startswith('controller: ')}
        if statuses:
            self.diagnostics.append((time.monotonic(), statuses))

    # ------------------------------------------------------------ diagnostics
    def status(self, which='safety', since=-math.inf):
        """The newest ``controller: <which>`` status received after ``since``, as a dict
        of its values plus ``_level`` and ``_message``; None if none."""
        for mono, statuses in reversed(list(self.diagnostics)):
            if mono < since:
                return None
            s = statuses.get(f'controller: {which}')
            if s is not None:
                return status_dict(s)
        return None

    def statuses(self, which='safety', since=-math.inf, until=math.inf):
        """Every ``controller: <which>`` status received in [since, until), as dicts."""
        return [status_dict(st[f'controller: {which}']) for mono, st in list(self.diagnostics)
                if since <= mono < until and f'controller: {which}' in st]

    def wait_status(self, predicate, what, which='safety', timeout=6.0):
        """The first status received from now on that satisfies ``predicate``."""
        since = time.monotonic()
        deadline = since + timeout
        while time.monotonic() < deadline:
            for s in self.statuses(which, since):
                if predicate(s):
                    return s
            time.sleep(0.05)
        raise AssertionError(f'no diagnostics status with {what} within {timeout:g} s; the '
                             f'last: {self.status(which)}')

    # ------------------------------------------------------------ services
    def call(self, srv_type, name, request, timeout=15.0):
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f'{name} not available'
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.001)
        assert future.done(), f'{name}: no response within {timeout:g} s'
        return future.result()

    def set_parameters(self, values):
        """SetParameters (what ``ros2 param set`` calls): one result per parameter."""
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParameters, 'controller/set_parameters', req).results

    def get_parameters(self, names):
        res = self.call(GetParameters, 'controller/get_parameters',
                        GetParameters.Request(names=list(names)))
        out = {}
        for name, value in zip(names, res.values, strict=True):
            v = parameter_value_to_python(value)
            out[name] = list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist') else v
        return out

    def reset(self):
        return self.call(Trigger, 'controller/reset', Trigger.Request())

    # ------------------------------------------------------------ bad input
    def send_joint_state(self, positions, stamp_ns, names=JOINTS, publisher=None):
        msg = JointState()
        msg.header.stamp = stamp(stamp_ns)
        msg.name = list(names)
        msg.position = [float(v) for v in positions]
        (publisher or self.js_pub).publish(msg)

    def send_reference(self, positions):
        self.ref_pub.publish(JointTrajectory(joint_names=list(JOINTS), points=[
            JointTrajectoryPoint(positions=[float(v) for v in positions])]))

    def send_trajectory(self, times, positions):
        msg = JointTrajectory(joint_names=list(JOINTS))
        for t, p in zip(times, positions, strict=True):
            ns = round(t * 1e9)
            msg.points.append(JointTrajectoryPoint(
                positions=[float(v) for v in p],
                time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)))
        self.traj_pub.publish(msg)


class FakeDriver(BackgroundNode):
    """A driver of the test's own: the arm at rest at ``Q0``, reporting ``effort`` as the
    torque it applies, at 500 Hz (nothing while ``paused``)."""

    def __init__(self, domain, namespace, effort, paused=False):
        super().__init__('abuse_driver', namespace, domain, executor='single')
        self.effort = [float(v) for v in effort]
        self.paused = paused
        self.pub = self.node.create_publisher(JointState, 'joint_states', publisher_qos())
        self.node.create_timer(0.002, self._tick)
        self.start()

    def _tick(self):
        if self.paused:
            return
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(JOINTS)
        msg.position = list(Q0)
        msg.velocity = [0.0] * N_JOINTS
        msg.effort = list(self.effort)
        self.pub.publish(msg)


def status_dict(status):
    values = {kv.key: kv.value for kv in status.values}
    values['_level'] = level(status.level)
    values['_message'] = status.message
    return values


def level(value):
    """A DiagnosticStatus level (a byte in rclpy) as an int."""
    return value[0] if isinstance(value, bytes) else int(value)


OK, WARN, ERROR = (level(v) for v in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                      DiagnosticStatus.ERROR))


def stamp(stamp_ns):
    return Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def flood(publish, rate_hz, duration_s):
    """Call ``publish(k)`` about ``rate_hz`` times a second for ``duration_s`` (from this
    thread); returns how many times it was called and the rate achieved."""
    period = 1.0 / rate_hz
    start = time.perf_counter()
    k = 0
    while True:
        now = time.perf_counter()
        if now - start >= duration_s:
            break
        due = start + k * period
        if now < due:
            time.sleep(min(due - now, 0.0005))
            continue
        if now - due > 10 * period:          # behind: skip ahead rather than burst
            k = int((now - start) / period)
        publish(k)
        k += 1
    elapsed = time.perf_counter() - start
    return k, k / elapsed


# ============================================================ the processes
@dataclass
class Arm:
    """A running simulator + controller pair and the test's nodes beside it.

    A ``restartable`` pair is started again, in the same namespace, when it does not settle
    to tracking before an injection: on a loaded machine the real-time loop can diverge
    (seen after a controller stall of 50 ms, during which the simulator applied zero torque),
    and an arm that spun past the plausibility envelope is refused for good. Each test
    checks its own recovery, so a restart only spares the tests after it. The logs of the
    processes before a restart are kept as ``<name>.before-restart-<k>.log``.
    """

    procs: RunProcesses
    listener: StateListener
    probe: Probe
    tmp: Path
    domain: int
    namespace: str
    extra: dict = field(default_factory=dict)
    simulator: bool = True
    controller_extra: tuple = ()
    restartable: bool = False
    restarts: int = 0
    bad_exits: list = field(default_factory=list)
    on_started: object = None     # called with the Arm once the processes are started

    def log(self, name='controller'):
        return (self.tmp / f'{name}.log').read_text(errors='replace')

    def check_alive(self):
        dead = self.procs.dead()
        assert not dead, (f'{dead} exited; controller log ends:\n'
                          f'{self.procs.procs["controller"].tail(30)}')

    def start_processes(self):
        """Start the simulator (if any) and the controller; wait for 200 state rows."""
        mono = time.monotonic()
        if self.simulator:
            self.procs.start('simulator', 'aitsm_control.nodes.simulator',
                             ['--params-file', str(CONFIG / 'simulator.yaml')])
        self.procs.start('controller', 'aitsm_control.nodes.controller',
                         controller_args(*self.controller_extra))
        deadline = mono + START_TIMEOUT_S
        if self.on_started is not None:
            self.on_started(self)
        while len(self.listener.rows(since=mono)) < 200:
            self.check_alive()
            assert time.monotonic() < deadline, f'no controller/state; log:\n{self.log()}'
            time.sleep(0.1)

    def stop_processes(self):
        """Stop them (SIGINT); returns the exit codes by name."""
        return self.procs.stop_all(grace_s={'controller': STOP_S, 'simulator': STOP_S})

    def restart(self, why):
        codes = self.stop_processes()
        if set(codes.values()) != {0}:   # checked when the pair stops for good
            self.bad_exits.append((codes, self.log()[-3000:]))
        self.restarts += 1
        for name in ('controller', 'simulator'):
            path = self.tmp / f'{name}.log'
            if path.exists():
                path.rename(self.tmp / f'{name}.before-restart-{self.restarts}.log')
        print(f'\nRESTARTED the shared pair: {why}')
        self.start_processes()


def controller_args(*extra):
    return ['--params-file', str(CONFIG / 'aitsm.yaml'), '-p', 'reference:=sinusoid',
            '-p', f'state_timeout:={STATE_TIMEOUT}', *extra]


@contextlib.contextmanager
def running_arm(tmp, domain, controller_extra=(), probe_joint_states=True, before_start=None,
                simulator=True, restartable=False, on_started=None):
    """Start the listener and the probe (and the nodes ``before_start(domain, namespace)``
    returns by name), then the simulator (unless not ``simulator``) and the controller; stop
    them after, and check that they exited cleanly."""
    namespace = f'/abuse{random.SystemRandom().getrandbits(40):010x}'
    listener = StateListener(domain, namespace)
    probe = Probe(domain, namespace, joint_states=probe_joint_states)
    extra = before_start(domain, namespace) if before_start else {}
    procs = RunProcesses(namespace, domain, tmp)
    arm = Arm(procs, listener, probe, tmp, domain, namespace, extra, simulator,
              tuple(controller_extra), restartable, on_started=on_started)
    try:
        arm.start_processes()
        yield arm
    finally:
        codes = arm.stop_processes()
        for node in [listener, probe, *extra.values()]:
            node.close()
    assert set(codes.values()) == {0}, (codes, arm.log()[-3000:])
    assert not arm.bad_exits, arm.bad_exits


# ============================================================ what "normal" is
def saturated(rows):
    return np.any(np.abs(rows['tau']) >= CLIP_FRACTION * LIMIT, axis=1)


def dead(rows):
    return np.all(rows['tau'] == 0.0, axis=1)


def longest_run(mask):
    """Longest run of True in a 1-d bool array."""
    if not mask.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return int((edges[1::2] - edges[::2]).max())


def stepped_on_mask(rows, q):
    """Per row: the law stepped (fault 0) with the measured position ``q``."""
    return (rows['fault'] == 0) & np.all(rows['q'] == q, axis=1)


def stepped_on(rows, q):
    """Ticks on which the law stepped (fault 0) with the measured position ``q``."""
    return int(np.sum(stepped_on_mask(rows, q)))


def check_hijack(rows, q, seq, after_fault=False):
    """The law stepped on ``q`` (a second publisher's positions) for at most
    MAX_HIJACKED_TICKS ticks, and unless ``after_fault`` none after the first fault of
    ``rows``; returns the count."""
    on = stepped_on_mask(rows, q)
    count = int(np.sum(on))
    assert count <= MAX_HIJACKED_TICKS, (count, seq)
    faulted = np.flatnonzero(rows['fault'] != 0)
    if faulted.size and not after_fault:
        assert not on[faulted[0]:].any(), seq
    return count


def fault_sequence(rows):
    """The fault codes of the rows, run-length encoded: [(code, ticks), ...]."""
    codes = rows['fault'].astype(int)
    if not codes.size:
        return []
    cut = np.flatnonzero(np.diff(codes)) + 1
    starts = np.concatenate(([0], cut))
    ends = np.concatenate((cut, [codes.size]))
    return [(int(codes[s]), int(e - s)) for s, e in zip(starts, ends, strict=True)]


class NotTracking(AssertionError):
    """The loop did not settle to tracking in time."""


def wait_tracking(arm, what=''):
    """Wait until the loop tracks (see SETTLE_T, CEILING_DEG); returns the band, (n,) [rad]:
    twice the largest |e| of each joint over the last PRE_S s plus two encoder counts.

    A restartable pair that does not settle is started again, up to ``RESTARTS`` times (see
    :class:`Arm`).
    """
    for _ in range(RESTARTS if arm.restartable else 0):
        try:
            return _wait_tracking(arm, what)
        except NotTracking as exc:
            arm.restart(str(exc))
    return _wait_tracking(arm, what)


def _wait_tracking(arm, what):
    start = time.monotonic()
    deadline = start + TRACKING_TIMEOUT_S
    last = None
    while time.monotonic() < deadline:
        arm.check_alive()
        now = time.monotonic()
        faulted = arm.listener.rows(since=now - LOCKED_S)
        if (now - start > LOCKED_S and len(faulted) > 0.5 * LOCKED_S * 1000
                and np.all(faulted['fault'] != 0)):
            raise NotTracking(f'{what}: faulted for the last {LOCKED_S:g} s '
                              f'({fault_sequence(faulted)[-3:]})')
        rows = arm.listener.rows(since=now - PRE_S)
        if len(rows) > 0.5 * PRE_S * 1000:
            err = np.abs(rows['e']).max(axis=0)
            last = (round(float(rows['t'].min()), 3), np.degrees(err).round(3).tolist(),
                    fault_sequence(rows)[-3:])
            if (rows['t'].min() >= SETTLE_T and np.all(rows['fault'] == 0)
                    and np.all(np.degrees(err) < CEILING_DEG) and not saturated(rows).any()
                    and not dead(rows).any()):
                return 2.0 * err + 2.0 * ENCODER_STEP
        time.sleep(0.1)
    raise NotTracking(f'{what}: the loop did not settle to tracking within '
                      f'{TRACKING_TIMEOUT_S:g} s (t min, max |e| deg, faults: {last})')


@dataclass
class Back:
    """The loop back to normal after an injection."""

    seconds: float          # from the end of the bad input to the first normal row
    after: Rows             # every row from the end of the input to the end of the stretch
    longest_clip: int       # longest run of ticks at the clip after the input [ticks]
    longest_zero: int       # longest run of ticks at zero effort after the input [ticks]


def back_to_normal(arm, band, mono_end, wall_end_ns, what):
    """Wait for STAY_S s of normal tracking after the bad input ended (``mono_end`` on the
    monotonic clock, ``wall_end_ns`` on the stamps' clock); returns a :class:`Back`."""
    deadline = time.monotonic() + BACK_TIMEOUT_S
    while time.monotonic() < deadline:
        arm.check_alive()
        rows = arm.listener.rows(since=mono_end)
        if len(rows):
            normal = ((rows['fault'] == 0) & np.all(np.abs(rows['e']) <= band, axis=1)
                      & ~saturated(rows) & ~dead(rows))
            bad = np.flatnonzero(~normal)
            first = int(bad[-1]) + 1 if bad.size else 0
            if first < len(rows) and rows.mono[-1] - rows.mono[first] >= STAY_S:
                seconds = 0.0 if not bad.size else max(
                    0.0, rows['stamp'][first] - wall_end_ns * 1e-9)
                return Back(seconds, rows, longest_run(saturated(rows)),
                            longest_run(dead(rows)))
        time.sleep(0.1)
    rows = arm.listener.rows(since=mono_end)
    last = rows.between(time.monotonic() - 1.0)
    worst = np.degrees(np.abs(last['e']).max(axis=0)).round(3) if len(last) else None
    raise AssertionError(
        f'{what}: not back to normal tracking (band {np.degrees(band).round(3)} deg) within '
        f'{BACK_TIMEOUT_S:g} s; faults after the input {fault_sequence(rows)[-8:]}, max |e| '
        f'over the last second {worst} deg')


def report(case, back, band, note=''):
    """Print the measured time back to normal (what docs/safety.md quotes)."""
    print(f'\nABUSE {case}: back to normal after {back.seconds * 1e3:.0f} ms (band '
          f'{np.degrees(band).round(3).tolist()} deg); longest run at the clip '
          f'{back.longest_clip} ticks, at zero {back.longest_zero} ticks'
          + (f'; {note}' if note else ''))


def now_ns():
    return time.time_ns()


def counter(status, key):
    assert status is not None and key in status, f'no {key!r} in the diagnostics: {status}'
    return int(status[key])


def grew(before, after, key):
    """How much a diagnostics counter grew."""
    return counter(after, key) - counter(before, key)


# ============================================================ 10. trial --out
def _trial_command():
    script = Path(sys.executable).with_name('trial')
    if script.exists():
        return [str(script)]
    return [sys.executable, '-m', 'aitsm_control.trials.trial']


@pytest.mark.parametrize('where', ['/proc/x', 'under a file'])
def test_trial_with_an_unwritable_out_exits_2_at_once(tmp_path, where):
    if where == 'under a file':
        (tmp_path / 'file').write_text('x')
        out = tmp_path / 'file' / 'out'
        reason = 'Not a directory'
    else:
        if not sys.platform.startswith('linux'):
            pytest.skip('/proc is Linux')
        out = Path(where)
        reason = 'cannot write there'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    started = time.perf_counter()
    done = subprocess.run([*_trial_command(), '--out', str(out)], capture_output=True,
                          text=True, env=env, timeout=120, stdin=subprocess.DEVNULL)
    elapsed = time.perf_counter() - started
    print(f'\nABUSE 10 trial --out {out}: exit {done.returncode} after {elapsed:.2f} s: '
          f'{done.stderr.strip().splitlines()[-1]}')
    assert done.returncode == 2, done.stdout + done.stderr
    assert f'--out {out}: cannot write there' in done.stderr and reason in done.stderr, \
        done.stderr
    assert 'Traceback' not in done.stderr
    assert 'run(s)' not in done.stdout          # stopped before the first run
    assert not (out.exists() if where == 'under a file' else False)


# ============================================================ 6. the start-up seed
@pytest.mark.parametrize('effort', [1e308, 1000.0], ids=['1e308', '1000'])
def test_a_reported_effort_at_the_clip_is_not_the_seed(tmp_path, domain, effort):
    # The controller alone against a driver of the test's own that holds the arm at rest and
    # reports `effort` on both joints: at start-up, and again when its samples come back
    # after a gap that tripped the watchdog.
    def driver(domain_id, namespace):
        return {'driver': FakeDriver(domain_id, namespace, [effort, effort], paused=True)}

    def first_sample_once_matched(arm):
        # The controller publishes from its first sample on: the driver sends it once the
        # listener hears controller/state, so that the first state rows are not missed.
        fake = arm.extra['driver']
        deadline = time.monotonic() + START_TIMEOUT_S
        while (arm.listener.subscription.get_publisher_count() < 1
               or fake.pub.get_subscription_count() < 1):
            arm.check_alive()
            assert time.monotonic() < deadline, 'the controller did not come up'
            time.sleep(0.05)
        time.sleep(0.5)
        fake.paused = False

    seed_line = (f'start of the law: the reported effort {[effort, effort]!r} N m is at or '
                 'beyond effort_limit')
    with running_arm(tmp_path, domain, probe_joint_states=False, before_start=driver,
                     simulator=False, on_started=first_sample_once_matched) as arm:
        fake = arm.extra['driver']
        assert arm.log().count(seed_line) == 1, arm.log()
        first = arm.listener.rows()
        assert first['tick'][0] == 0, 'the listener missed the first state rows'
        # The law started from zero torque, not from the effort clipped to the limit: the
        # first TDE estimate is 0 and the first commands are nowhere near the clip (seeded
        # with 1000 they would be 40 N m).
        np.testing.assert_array_equal(first['w_hat'][0], 0.0)
        assert np.all(np.abs(first['tau'][:10]) < 0.1 * LIMIT), first['tau'][:10]

        # A recovery resumes from the last healthy command: the reported effort is not
        # taken again (the drive applied the loop's commands meanwhile).
        fake.paused = True
        mono_pause = time.monotonic()
        time.sleep(2 * STATE_TIMEOUT)
        fake.paused = False
        deadline = time.monotonic() + 10.0 + 2 * STATE_TIMEOUT

        def back():
            r = arm.listener.rows(since=mono_pause)
            tripped = np.flatnonzero(r['fault'] == safety.FAULT_STATE_TIMEOUT)
            return tripped.size and len(r) >= int(tripped[-1]) + 12

        while not back() and time.monotonic() < deadline:
            time.sleep(0.01)
        rows = arm.listener.rows(since=mono_pause)
        tripped = np.flatnonzero(rows['fault'] == safety.FAULT_STATE_TIMEOUT)
        assert tripped.size, fault_sequence(rows)
        restart = int(tripped[-1]) + 1
        assert restart + 10 <= len(rows), fault_sequence(rows)
        assert np.all(rows['fault'][restart:restart + 10] == safety.FAULT_NONE)
        assert arm.log().count(seed_line) == 1, arm.log()[-3000:]
        # The first fault tick held the last healthy command; the law resumed from it.
        np.testing.assert_array_equal(rows['w_hat'][restart], rows['tau'][tripped[0]])
        # Bumpless: the first commands after it stay near that command, far from the clip.
        held = rows['tau'][tripped[0]]
        assert np.all(np.abs(rows['tau'][restart:restart + 10] - held) < 1.0), \
            (held, rows['tau'][restart:restart + 10])
        assert np.all(np.abs(rows['tau'][restart:restart + 10]) < 0.5 * LIMIT)
        print(f'\nABUSE 6 first effort {effort:g}: seed refused at the start, the recovery '
              'from the last healthy command; first command '
              f'{first["tau"][0].round(4).tolist()} N m, max |tau| '
              f'over the first 10 ticks {np.abs(first["tau"][:10]).max(axis=0).round(3)} N m; '
              f'first command after the recovery {rows["tau"][restart].round(4).tolist()} N m')


# ============================================================ 8. one driver (the default)
def test_a_second_joint_states_publisher_is_a_fault_until_it_goes(tmp_path, domain):
    with running_arm(tmp_path, domain, probe_joint_states=False, restartable=True) as arm:
        band = wait_tracking(arm, 'case 8')
        before = arm.probe.wait_status(lambda s: 'joint_states_publishers' in s,
                                       'joint_states_publishers')
        assert before['joint_states_publishers'] == '1', before
        second = BackgroundNode('second_driver', arm.namespace, domain)
        pub = second.node.create_publisher(JointState, 'joint_states', publisher_qos())
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)      # matched with the controller, else the flood is lost
        assert pub.get_subscription_count() >= 1, 'the controller never matched'
        q = arm.listener.latest()['q'][0]
        conflicting = q + np.array([0.5, -0.5])
        mono_start = time.monotonic()
        try:
            sent, rate = flood(lambda k: arm.probe.send_joint_state(
                conflicting, now_ns(), publisher=pub), 5000.0, 3.0)
            mono_flood_end = time.monotonic()
        finally:
            second.close()              # the publisher goes: one driver again
        mono_end, wall_end = time.monotonic(), now_ns()
        time.sleep(0.3)
        during = arm.listener.rows(mono_start, mono_flood_end)
        seq = fault_sequence(during)
        hijacked = stepped_on(during, conflicting)
        print(f'\nABUSE 8 during: {sent} conflicting samples at {rate:.0f} Hz; faults {seq}; '
              f"ticks the law stepped on the second publisher's positions: {hijacked}")
        back = back_to_normal(arm, band, mono_end, wall_end, 'case 8')
        report('8 second publisher at 5 kHz', back, band)
        # The law stepped on the second publisher's samples for a few ticks at most, never
        # after the fault.
        check_hijack(during, conflicting, seq)
        # Detected and reported: two publishers, a fault (ERROR) while it lasts.
        statuses = arm.probe.statuses('safety', mono_start, mono_flood_end + 0.5)
        assert any(s.get('joint_states_publishers') == '2'
                   and s.get('conflicting_publishers') == 'True'
                   and s['_level'] == ERROR for s in statuses), statuses
        # The watchdog trips, and from then on every tick is zero effort until it goes.
        codes = during['fault']
        tripped = np.flatnonzero(codes == safety.FAULT_STATE_TIMEOUT)
        assert tripped.size, seq
        assert during.mono[tripped[0]] - mono_start < STATE_TIMEOUT + 1.5, seq
        tail = during.between(during.mono[tripped[0]])
        assert np.all(tail['fault'] == safety.FAULT_STATE_TIMEOUT), fault_sequence(tail)
        assert np.all(tail['tau'] == 0.0)
        topic = f'{arm.namespace}/joint_states'
        assert f'2 publishers on {topic}' in arm.log()
        assert ('dropped a JointState' in arm.log()
                and f'2 publishers on {topic} with conflicting samples' in arm.log())
        after = arm.probe.wait_status(lambda s: s.get('joint_states_publishers') == '1',
                                      'one publisher again')
        assert after['_level'] == WARN, after   # faults were seen


# ============================================================ the shared pair
@pytest.fixture(scope='module')
def arm(tmp_path_factory):
    """Simulator + controller with the shipped files and reference: sinusoid, shared by the
    tests below (each waits for tracking before it injects)."""
    tmp = tmp_path_factory.mktemp('abuse')
    with running_arm(tmp, domain_ids(1)[0], restartable=True,
                     controller_extra=('-p', 'allow_multiple_publishers:=true')) as a:
        yield a


def test_the_shared_arm_tracks_before_any_abuse(arm):
    band = wait_tracking(arm, 'start')
    rows = arm.listener.rows()
    assert np.all(np.abs(rows['tau']) <= LIMIT)
    first = rows.between(rows.mono[0], rows.mono[0] + 0.1)
    print(f'\nABUSE baseline: band {np.degrees(band).round(3).tolist()} deg; first commands '
          f'{rows["tau"][0].round(3).tolist()} N m (seeded from the reported holding '
          f'effort), max |tau| over the first 100 ms '
          f'{np.abs(first["tau"]).max(axis=0).round(2).tolist()} N m')


# ------------------------------------------------------------ 4. gains beyond their bounds
@pytest.mark.parametrize('name, value', [
    ('alpha', [1e300, 1e300]), ('rho1', [1e6, 1e6]), ('mu1', [1e300, 1e300]),
    ('effort_limit', [1e300, 1e300]),
], ids=['alpha', 'rho1', 'mu1', 'effort_limit'])
def test_a_gain_beyond_its_upper_bound_is_refused(arm, name, value):
    probe = arm.probe
    before = probe.get_parameters([name, 'alpha', 'effort_limit'])
    (res,) = probe.set_parameters({name: value})
    assert not res.successful
    assert f"'{name}' = [{value[0]!r}, {value[1]!r}] is out of range" in res.reason \
        or (name == 'effort_limit' and 'effort_limit' in res.reason), res.reason
    assert probe.get_parameters([name, 'alpha', 'effort_limit']) == before
    print(f'\nABUSE 4/5 {name} = {value}: refused: {res.reason}')


def test_alpha_at_its_upper_bound_for_20_ms_then_back_recovers(arm):
    probe = arm.probe
    upper = next(s for s in SPECS['aitsm'] if s.name == 'alpha').upper
    original = probe.get_parameters(['alpha'])['alpha']
    band = wait_tracking(arm, 'case 4')
    before = probe.status()
    mono_start = time.monotonic()
    (res,) = probe.set_parameters({'alpha': [upper, upper]})
    assert res.successful, res.reason
    time.sleep(0.02)
    (res,) = probe.set_parameters({'alpha': original})
    assert res.successful, res.reason
    mono_end, wall_end = time.monotonic(), now_ns()
    back = back_to_normal(arm, band, mono_end, wall_end, 'case 4')
    during = arm.listener.rows(mono_start, mono_end)
    report(f'4 alpha = {upper:g} for 20 ms', back, band,
           f'{int(saturated(during).sum())} of {len(during)} ticks at the clip while it was '
           f'in force, faults {fault_sequence(during)}')
    after = probe.status()
    assert counter(after, 'law_faults') >= counter(before, 'law_faults')
    assert probe.get_parameters(['alpha'])['alpha'] == original


# ------------------------------------------------------------ 5. protected settings
@pytest.mark.parametrize('name, value, phrase', [
    ('effort_limit', [1e300, 1e300], "'effort_limit' = [1e+300, 1e+300] is out of range"),
    ('effort_limit', [LIMIT + 0.5, LIMIT], "'effort_limit' = [40.5, 40.0] is above its "
     'start-up value [40.0, 40.0]'),
    ('state_timeout', 1e300, "'state_timeout' = 1e+300 is out of range: must be <= 10"),
    ('state_timeout', 10.5, "'state_timeout' = 10.5 is out of range: must be <= 10"),
    ('use_sim_time', True, 'use_sim_time is fixed while the controller runs'),
], ids=['effort_limit 1e300', 'effort_limit above start-up', 'state_timeout 1e300',
        'state_timeout 10.5', 'use_sim_time'])
def test_a_safety_setting_cannot_be_switched_off_live(arm, name, value, phrase):
    probe = arm.probe
    wait_tracking(arm, f'case 5, {name}')
    before = probe.get_parameters([name])
    (res,) = probe.set_parameters({name: value})
    print(f'\nABUSE 5 {name} = {value!r}: successful={res.successful}: {res.reason}')
    assert not res.successful
    assert phrase in res.reason, res.reason
    assert probe.get_parameters([name]) == before
    # The loop runs on: rows keep coming.
    mono = time.monotonic()
    time.sleep(0.5)
    assert len(arm.listener.rows(since=mono)) > 200


def test_effort_limit_can_be_lowered_and_restored_but_not_raised(arm):
    probe = arm.probe
    steps = [([30.0, 30.0], True), ([35.0, 35.0], True), ([LIMIT, LIMIT], True),
             ([LIMIT + 1.0, LIMIT + 1.0], False), ([LIMIT, 1e4], False)]
    current = probe.get_parameters(['effort_limit'])['effort_limit']
    assert current == [LIMIT, LIMIT]
    try:
        for value, accepted in steps:
            (res,) = probe.set_parameters({'effort_limit': value})
            print(f'\nABUSE 5 effort_limit {current} -> {value}: successful={res.successful} '
                  f'{res.reason}')
            assert res.successful == accepted, (value, res.reason)
            if accepted:
                current = value
            else:
                assert 'is above its start-up value [40.0, 40.0]' in res.reason, res.reason
            assert probe.get_parameters(['effort_limit'])['effort_limit'] == current
    finally:
        probe.set_parameters({'effort_limit': [LIMIT, LIMIT]})
    assert probe.get_parameters(['effort_limit'])['effort_limit'] == [LIMIT, LIMIT]


# ------------------------------------------------------------ 1, 3. absurd samples
@pytest.mark.parametrize('value', [1e6, 1e308], ids=['1e6', '1e308'])
def test_absurd_joint_states_are_dropped_and_tracking_goes_on(arm, value):
    probe = arm.probe
    band = wait_tracking(arm, f'case {value:g}')
    before = probe.wait_status(lambda s: True, 'any')
    mono_start = time.monotonic()
    for _ in range(3):   # stamped 0.3 ms ahead of the driver's clock, 2 ms apart
        probe.send_joint_state([value, value], now_ns() + 300_000)
        time.sleep(0.002)
    mono_end, wall_end = time.monotonic(), now_ns()
    back = back_to_normal(arm, band, mono_end, wall_end, f'case {value:g}')
    # The controller's joint_states subscription keeps the newest sample only (best effort,
    # depth 1): a sample of ours can be replaced by the driver's before it is read, so at
    # least one, not always three, are seen and dropped.
    after = probe.wait_status(
        lambda s: grew(before, s, 'dropped_joint_states') >= 1, 'the drops counted')
    during = arm.listener.rows(mono_start, mono_end + 0.2)
    report(f'{1 if value == 1e6 else 3} three joint_states at {value:g}', back, band,
           f'dropped_joint_states +{grew(before, after, "dropped_joint_states")}, '
           f'faults {fault_sequence(during)}')
    for key in ('law_faults', 'nonfinite_torques', 'timeouts'):
        assert counter(after, key) == counter(before, key), key
    assert after['_level'] != ERROR, after
    assert grew(before, after, 'implausible_faults') == 0      # three are not a fault
    assert np.all(during['fault'] == 0), fault_sequence(during)
    assert not saturated(during).any() and not dead(during).any()


# ------------------------------------------------------------ 7. a stamp far ahead
def test_a_stamp_far_ahead_never_locks_the_driver_out(arm):
    probe = arm.probe
    band = wait_tracking(arm, 'case 7')
    before = probe.wait_status(lambda s: True, 'any')
    trips = arm.listener.latest()['faults'][0]
    mono_start = time.monotonic()
    sent = 0
    while time.monotonic() - mono_start < 3.0:
        q = arm.listener.latest()['q'][0]     # a plausible position: only the stamp is bad
        probe.send_joint_state(q, (2**31 - 1) * 10**9)
        sent += 1
        time.sleep(0.1)
    mono_end, wall_end = time.monotonic(), now_ns()
    back = back_to_normal(arm, band, mono_end, wall_end, 'case 7')
    # At least one seen (the subscription keeps the newest sample only, see cases 1 and 3).
    after = probe.wait_status(lambda s: grew(before, s, 'dropped_stamp_ahead') >= 1,
                              'stamps ahead counted')
    during = arm.listener.rows(mono_start, mono_end)
    not_later = grew(before, after, 'dropped_stamp_not_increasing')
    report('7 sec = 2^31 - 1 every 100 ms for 3 s', back, band,
           f'{sent} sent, dropped_stamp_ahead +{grew(before, after, "dropped_stamp_ahead")}, '
           f'genuine samples dropped as not later: {not_later}, faults '
           f'{fault_sequence(during)}')
    # Not one genuine sample lost to it, and no watchdog trip.
    assert not_later == 0
    assert counter(after, 'timeouts') == counter(before, 'timeouts')
    assert np.all(during['faults'] == trips) and np.all(during['fault'] == 0)


# ------------------------------------------------------------ 2. absurd references
def test_an_absurd_joint_trajectory_is_refused_and_tracking_goes_on(arm):
    probe = arm.probe
    band = wait_tracking(arm, 'case 2, trajectory')
    before = probe.wait_status(lambda s: True, 'any', which='trajectory')
    q = arm.listener.latest()['q'][0]
    mono_start = time.monotonic()
    probe.send_trajectory([0.005, 1.0], [[1e6, 1e6], q])
    mono_end, wall_end = time.monotonic(), now_ns()
    try:
        after = probe.wait_status(
            lambda s: grew(before, s, 'trajectories_rejected')
            + grew(before, s, 'trajectories_accepted') > 0, 'the refusal', which='trajectory')
        assert grew(before, after, 'trajectories_rejected') == 1, after
    except AssertionError:
        probe.reset()      # accepted after all: the sinusoid back for the tests after this
        raise
    back = back_to_normal(arm, band, mono_end, wall_end, 'case 2, trajectory')
    report('2 JointTrajectory through 1e6', back, band,
           f'refused: {after["last_trajectory_rejection"]}')
    assert after['reference'] == 'SinusoidSource', after     # the sinusoid goes on
    assert 'joint1' in after['last_trajectory_rejection'], after
    during = arm.listener.rows(mono_start, mono_end + 1.0)
    assert np.all(during['fault'] == 0), fault_sequence(during)


def test_an_absurd_reference_is_held_and_the_hold_goes_on(arm):
    probe = arm.probe
    wait_tracking(arm, 'case 2, reference')
    # The sane reference: a set-point where the arm is; its hold sets the band.
    q = arm.listener.latest()['q'][0]
    probe.send_reference(q)
    try:
        deadline = time.monotonic() + TRACKING_TIMEOUT_S
        while True:
            rows = arm.listener.rows(since=time.monotonic() - PRE_S)
            if (len(rows) > 0.5 * PRE_S * 1000 and np.all(rows['qd'] == q)
                    and np.all(rows['fault'] == 0)
                    and np.all(np.degrees(np.abs(rows['e'])) < CEILING_DEG)):
                break
            assert time.monotonic() < deadline, fault_sequence(rows)
            time.sleep(0.1)
        band = 2.0 * np.abs(rows['e']).max(axis=0) + 2.0 * ENCODER_STEP
        before = probe.wait_status(lambda s: True, 'any')
        mono_start = time.monotonic()
        flood(lambda k: probe.send_reference([1e6, 1e6]), 1000.0, 0.005)
        probe.send_reference(q)
        mono_end, wall_end = time.monotonic(), now_ns()
        back = back_to_normal(arm, band, mono_end, wall_end, 'case 2, reference')
        after = probe.wait_status(
            lambda s: counter(s, 'implausible_references')
            > counter(before, 'implausible_references'), 'the implausible references')
        during = arm.listener.rows(mono_start, mono_end + 0.2)
        report('2 controller/reference at 1e6 for 5 ms', back, band,
               f'implausible_references +{grew(before, after, "implausible_references")}, '
               f'faults {fault_sequence(during)}')
        assert np.all(np.abs(during['qd'] - q) < 1e-9)     # the held point, never 1e6
        assert not saturated(during).any() and not dead(during).any()
        assert set(np.unique(during['fault'])) <= {safety.FAULT_NONE, safety.FAULT_REFERENCE}
    finally:
        assert probe.reset().success     # the sinusoid back for the tests after this one


# ------------------------------------------------------------ 9. huge messages
def test_huge_joint_states_are_dropped_cheaply_and_the_loop_keeps_its_rate(arm):
    probe = arm.probe
    band = wait_tracking(arm, 'case 9')
    before = probe.wait_status(lambda s: True, 'any')
    names = [f'j{i:05d}' for i in range(10_000)]
    huge = JointState(name=names, position=[0.0] * len(names))
    huge.header.stamp = stamp(now_ns())
    raw = serialize_message(huge)
    mono_base = time.monotonic()
    cpu0 = arm.procs.cpu_seconds()['controller']
    time.sleep(2.0)
    cpu1 = arm.procs.cpu_seconds()['controller']
    mono_start = time.monotonic()
    sent, rate = flood(lambda k: probe.js_pub.publish(raw), 700.0, 3.0)
    mono_end, wall_end = time.monotonic(), now_ns()
    cpu2 = arm.procs.cpu_seconds()['controller']
    after = probe.wait_status(lambda s: grew(before, s, 'dropped_joint_states') > 0,
                              'the drops counted')
    base = arm.listener.rows(mono_base, mono_start)['period']
    during = arm.listener.rows(mono_start + 0.2, mono_end)
    period = during['period']
    worst_at = during.mono[int(np.argmax(period))] - mono_start
    cpu_base = (cpu1 - cpu0) / (mono_start - mono_base)
    cpu_flood = (cpu2 - cpu1) / (mono_end - mono_start)
    print(f'\nABUSE 9 during: {sent} sent at {rate:.0f} Hz; dropped_joint_states '
          f'+{grew(before, after, "dropped_joint_states")}; tick period p50/p99/max '
          f'{np.percentile(period, 50) * 1e3:.2f}/{np.percentile(period, 99) * 1e3:.2f}/'
          f'{period.max() * 1e3:.1f} ms (the longest {worst_at:.2f} s after the start), '
          f'before {np.percentile(base, 50) * 1e3:.2f}/{np.percentile(base, 99) * 1e3:.2f}/'
          f'{base.max() * 1e3:.1f} ms; controller CPU {cpu_flood:.2f} s/s, before '
          f'{cpu_base:.2f}; max |e| {np.degrees(np.abs(during["e"]).max(axis=0)).round(3)} '
          f'deg; faults {fault_sequence(during)}')
    back = back_to_normal(arm, band, mono_end, wall_end, 'case 9')
    report('9 10 000-joint JointStates at 700 Hz', back, band)
    assert 'more than max_names 256 for 2 controlled joints: dropped unread' in arm.log()
    # The loop kept its rate: about one tick per ms, none stretched anywhere near the
    # issue's 336 ms, and no fault came of it.
    assert len(during) > 0.8 * 1000 * (mono_end - mono_start - 0.2)
    assert np.percentile(period, 99) < 0.005, np.percentile(period, 99)
    assert np.all(during['fault'] == 0), fault_sequence(during)


# ------------------------------------------------------------ 8 with the rule off
def test_with_multiple_publishers_allowed_a_second_one_is_reported_not_a_fault(arm):
    probe = arm.probe
    band = wait_tracking(arm, 'case 8, allowed')
    mono = time.monotonic()
    status = probe.wait_status(lambda s: 'joint_states_publishers' in s,
                               'joint_states_publishers')
    rows = arm.listener.rows(since=mono - PRE_S)
    assert status['joint_states_publishers'] == '2', status      # the simulator and ours
    assert status['conflicting_publishers'] == 'False', status
    assert status['_level'] != ERROR, status
    assert (f'2 publishers on {arm.namespace}/joint_states (allowed: '
            'allow_multiple_publishers)') in arm.log()
    assert np.all(rows['fault'] == 0) and np.all(np.abs(rows['e']) <= band)


def test_with_multiple_publishers_allowed_conflicting_samples_are_implausible(arm):
    probe = arm.probe
    band = wait_tracking(arm, 'case 8, allowed, conflicting')
    before = probe.wait_status(lambda s: True, 'any')
    conflicting = arm.listener.latest()['q'][0] + np.array([0.5, -0.5])
    mono_start = time.monotonic()
    sent, rate = flood(lambda k: probe.send_joint_state(conflicting, now_ns()), 5000.0, 2.0)
    mono_end, wall_end = time.monotonic(), now_ns()
    time.sleep(0.3)
    during = arm.listener.rows(mono_start, mono_end)
    seq = fault_sequence(during)
    hijacked = stepped_on(during, conflicting)
    print(f'\nABUSE 8 allowed, during: {sent} conflicting samples at {rate:.0f} Hz; faults '
          f"{seq}; ticks the law stepped on the second publisher's positions: {hijacked}")
    back = back_to_normal(arm, band, mono_end, wall_end, 'case 8, allowed, conflicting')
    after = probe.wait_status(
        lambda s: counter(s, 'implausible_faults') > counter(before, 'implausible_faults'),
        'the implausibility fault counted')
    report('8 conflicting publisher at 5 kHz, allow_multiple_publishers: true', back, band)
    # With the rule off nothing names the second publisher: while the driver's samples are
    # starved (keep-last-1, a 5 kHz flood on two cores) its stream is the only one, and
    # after 0.1 s without a break the fault may end on it for a few ticks.
    check_hijack(during, conflicting, seq, after_fault=True)
    implausible = np.flatnonzero(during['fault'] == safety.FAULT_IMPLAUSIBLE)
    assert implausible.size, seq
    tail = during.between(during.mono[implausible[0]])
    # While faulted: the last healthy command (for fault_hold_time from the start of the
    # fault), or zero effort; never a command the law computed on the flood.
    faulted = tail['fault'] != 0
    starts = np.flatnonzero(faulted & ~np.concatenate(([False], faulted[:-1])))
    for start in starts:
        stop = start + int(np.argmin(faulted[start:])) if not faulted[start:].all() \
            else len(faulted)
        held = during['tau'][max(np.searchsorted(during.mono, tail.mono[start]) - 1, 0)]
        for tau in tail['tau'][start:stop]:
            assert np.all(tau == 0.0) or np.array_equal(tau, held), (tau, held)
    assert counter(after, 'timeouts') == counter(before, 'timeouts')
