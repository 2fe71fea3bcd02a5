"""Inject faults into a running loop of real processes and measure what the nodes do.

Usage::

    python bench/fault_injection.py [--out DIR] [--settle 2.5] [--json]

Starts a ``recorder`` (a bag of the run, in ``--out`` or a temporary directory), the
``simulator`` and the ``controller`` (shipped params files) as three processes in a random
ROS_DOMAIN_ID and namespace of their own, lets the loop run, then injects one fault after
the other, each followed by ``--settle`` seconds of normal running:

=====================  =========================================================  =========
fault                  how                                                        detected
=====================  =========================================================  =========
simulator killed       SIGKILL, a new simulator started 0.3 s later               controller
simulator stalled      SIGSTOP for 0.3 s, then SIGCONT                            controller
joint_states garbage   simulator stopped, NaN positions at 1 kHz for 0.3 s        controller
stamps go backwards    simulator stopped, its last sample re-sent at 1 kHz for    controller
                       0.3 s with stamps 1 ms further back each time
controller stalled     SIGSTOP for 0.3 s, then SIGCONT                            simulator
controller killed      SIGKILL, a new controller started 0.3 s later              simulator
=====================  =========================================================  =========

Everything in the table comes from the bag (the recorder's receive times, one clock for
all topics), except the node's own detection time, read from its log line:

- *detection (bag)*: controller faults: the first ``controller/state`` at fault 1 (the
  tick that commanded the first zero) minus the last valid ``joint_states`` before it
  (valid as the controller judges: controlled joints present, finite, stamp later than
  every earlier valid one); simulator faults: the first ``joint_states`` reporting zero
  applied effort minus the last command before it;
- *detection (node)*: the age of the newest valid input when the node tripped, from its
  log (``no valid JointState for X ms`` / ``no valid command for X ms``);
- *effort after*: the largest |effort| commanded on the faulted ticks (controller faults:
  the ``tau`` row of ``controller/state``, the published command) or applied (simulator
  faults: ``joint_states`` effort until the simulator logs that commands are back);
- *recovered*: controller faults: ``controller/state`` is back at fault 0 within 10 s,
  with the law restarted (``t`` < 50 ms at that tick) and non-zero commands after;
  simulator faults: the simulator applies non-zero commands again within 10 s;
- *lost*: gaps in the ``tick`` index of ``controller/state`` in the bag over the row's
  window (every state message is numbered), plus the recorder's own count of messages
  lost before reception or not written (its summary and exit status, whole run).

The claim, per row: the node trips at the first check after the deadline (the second
after one of its own ticks was late, when a message may still have been queued behind the
timer), so the age it logs is at most the timeout plus the time since its last check that
found the input in time (``checks after the deadline``); then zero effort, recovery,
nothing lost (``OK``). ``within timeout + 1 ms`` is the same claim with the tick taken as
its nominal 1 ms: on a loaded machine a process that gets no CPU for a while detects that
much later. The bag's detection also includes the scheduling of four busy processes and
DDS delivery on both paths; it is shown, not judged.
"""

import argparse
import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from aitsm_control.control import state_layout  # noqa: E402
from aitsm_control.recording import bag_io  # noqa: E402
from aitsm_control.ros.qos import publisher_qos  # noqa: E402
from aitsm_control.ros.spinning import BackgroundNode  # noqa: E402

CONFIG = REPO / 'config'
JOINTS = ('joint1', 'joint2')
DT = 0.001
STATE_TIMEOUT = 0.01      # controller default
COMMAND_TIMEOUT = 0.05    # simulator default
FAULT_S = 0.3
START_TIMEOUT = 60.0

ROWS = (
    ('simulator killed', 'controller'),
    ('simulator stalled', 'controller'),
    ('joint_states garbage', 'controller'),
    ('stamps go backwards', 'controller'),
    ('controller stalled', 'simulator'),
    ('controller killed', 'simulator'),
)


def _env(domain):
    # UDP only: with Fast DDS's shared-memory transport, a process that replaces a
    # SIGKILLed one may never get data (eProsima/Fast-DDS#5469, #5053, #2057).
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1',
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
        os.pathsep)
    return env


class Proc:
    def __init__(self, name, argv, domain, log_dir):
        self.log_path = Path(log_dir) / f'{name}.log'
        self._log = open(self.log_path, 'wb')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen([sys.executable, *argv], cwd=REPO, env=_env(domain),
                                     stdout=self._log, stderr=subprocess.STDOUT)

    def signal(self, signum):
        self.proc.send_signal(signum)

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10.0)

    def stop(self, timeout=30.0):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def log(self):
        return self.log_path.read_text(errors='replace')


class _Logged:
    """A finished process of a saved run: only its log."""

    def __init__(self, log_path):
        self.log_path = Path(log_path)

    def log(self):
        return self.log_path.read_text(errors='replace')


class Injector(BackgroundNode):
    """Publishes bad joint_states and follows the controller's state (in this process)."""

    def __init__(self, domain, namespace):
        super().__init__('injector', namespace, domain)
        self.pub = self.node.create_publisher(JointState, 'joint_states', publisher_qos())
        self.lock = threading.Lock()
        self.last_js = None
        self.last_state = None
        latest = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.BEST_EFFORT)
        # Raw (bytes, decoded on demand): this process must not compete for the CPU.
        self.node.create_subscription(JointState, 'joint_states', self._on_js, latest,
                                      raw=True)
        self.node.create_subscription(Float64MultiArray, 'controller/state', self._on_state,
                                      latest, raw=True)
        self.start()

    def _on_js(self, data):
        with self.lock:
            self.last_js = data

    def _on_state(self, data):
        with self.lock:
            self.last_state = (time.monotonic(), data)

    def state(self):
        with self.lock:
            st = self.last_state
        if st is None:
            return None
        msg = deserialize_message(st[1], Float64MultiArray)
        return st[0], state_layout.decode_state(msg.data, msg.layout)

    def wait_running(self, timeout, min_t=1.0, since=None):
        """Until controller/state is fresh, at fault 0 and t >= min_t.

        ``since`` [steady s]: only a state received after it counts (a killed controller's
        last states can still arrive, fresh-looking, after its replacement started).
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            st = self.state()
            if (st is not None and time.monotonic() - st[0] < 0.5 and st[1]['fault'][0] == 0
                    and st[1]['t'][0] >= min_t and (since is None or st[0] > since)):
                return True
            time.sleep(0.05)
        return False

    def publish_for(self, seconds, make):
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            self.pub.publish(make(k))
            k += 1
            time.sleep(DT)
        return k

    def nan_message(self, k):
        msg = JointState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.name = list(JOINTS)
        msg.position = [math.nan, 0.0]
        msg.velocity = [0.0, 0.0]
        msg.effort = [0.0, 0.0]
        return msg

    def freeze(self):
        """Take the latest sample of the (now stopped) simulator as the one to replay."""
        with self.lock:
            self.frozen = deserialize_message(self.last_js, JointState)

    def backwards_message(self, k):
        base = self.frozen
        msg = JointState()
        stamp_ns = (base.header.stamp.sec * 1_000_000_000 + base.header.stamp.nanosec
                    - k * 1_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = list(base.name)
        msg.position = list(base.position)
        msg.velocity = list(base.velocity)
        msg.effort = list(base.effort)
        return msg



# ------------------------------------------------------------------ the run
def run(out_dir, settle):
    os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'   # this process's participant too
    domain = random.SystemRandom().randint(1, 101)
    ns = f'/fi{random.SystemRandom().getrandbits(32):08x}'
    logs = Path(out_dir)
    bag = logs / 'bag'
    ros = ['--ros-args', '-r', f'__ns:={ns}']
    recorder = Proc('recorder', ['-m', 'aitsm_control.nodes.recorder', str(bag), *ros],
                    domain, logs)
    time.sleep(1.0)
    inj = Injector(domain, ns)
    counter = {'simulator': 0, 'controller': 0}

    def start(kind):
        counter[kind] += 1
        if kind == 'simulator':
            argv = ['-m', 'aitsm_control.nodes.simulator', *ros, '--params-file',
                    str(CONFIG / 'simulator.yaml')]
        else:
            argv = ['-m', 'aitsm_control.nodes.controller', *ros, '--params-file',
                    str(CONFIG / 'aitsm.yaml'), '-p', 'reference:=sinusoid']
        return Proc(f'{kind}{counter[kind]}', argv, domain, logs)

    sim, ctl = start('simulator'), start('controller')
    procs = [recorder, sim, ctl]
    marks = []
    try:
        if not inj.wait_running(START_TIMEOUT, min_t=2.0):
            raise RuntimeError('the loop did not start:\n' + ctl.log() + sim.log())
        for name, _ in ROWS:
            marks.append((name, time.time_ns()))
            injected = time.monotonic()
            if name == 'simulator killed':
                sim.kill()
                time.sleep(FAULT_S)
                sim = start('simulator')
                procs.append(sim)
            elif name == 'simulator stalled':
                sim.signal(signal.SIGSTOP)
                time.sleep(FAULT_S)
                sim.signal(signal.SIGCONT)
            elif name == 'joint_states garbage':
                sim.signal(signal.SIGSTOP)
                inj.publish_for(FAULT_S, inj.nan_message)
                sim.signal(signal.SIGCONT)
            elif name == 'stamps go backwards':
                sim.signal(signal.SIGSTOP)
                time.sleep(0.002)
                inj.freeze()
                inj.publish_for(FAULT_S, inj.backwards_message)
                sim.signal(signal.SIGCONT)
            elif name == 'controller stalled':
                ctl.signal(signal.SIGSTOP)
                time.sleep(FAULT_S)
                ctl.signal(signal.SIGCONT)
            elif name == 'controller killed':
                ctl.kill()
                time.sleep(FAULT_S)
                ctl = start('controller')
                procs.append(ctl)
            if not inj.wait_running(START_TIMEOUT, min_t=0.5, since=injected + FAULT_S):
                print(f'warning: the loop did not come back after {name!r}', file=sys.stderr)
            time.sleep(settle)
        marks.append(('end', time.time_ns()))
    finally:
        for p in (ctl, sim):
            p.stop()
        inj.close()
        time.sleep(0.5)
        recorder_code = recorder.stop(timeout=60.0)
    return bag, marks, procs, recorder_code


# ------------------------------------------------------------------ analysis
def _stamp_ns(stamp):
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def read_bag(bag, ns):
    js, cmds, states = [], [], []
    with bag_io.open_bag(bag) as b:
        for t, m in b.messages(f'{ns}/joint_states'):
            js.append((t, _stamp_ns(m.header.stamp), list(m.name), np.asarray(m.position),
                       np.asarray(m.effort)))
        for t, m in b.messages(f'{ns}/joint_commands'):
            cmds.append((t, np.asarray(m.effort)))
        for t, m in b.messages(f'{ns}/controller/state'):
            states.append((t, state_layout.decode_state(m.data, m.layout)))
    return js, cmds, states


def valid_joint_states(js):
    """Receive times of the joint_states the controller would accept (stamps increasing)."""
    out, last = [], None
    for t, stamp, names, pos, _ in js:
        if not all(n in names for n in JOINTS):
            continue
        q = [pos[names.index(n)] for n in JOINTS]
        if not all(math.isfinite(v) for v in q):
            continue
        if last is not None and stamp <= last:
            continue
        last = stamp
        out.append(t)
    return np.array(out)


def log_events(procs, kind, pattern):
    """(log time [ns], match) of every line of ``kind``'s logs matching ``pattern``."""
    found = []
    for p in procs:
        if p.log_path.name.startswith(kind):
            for line in p.log().splitlines():
                m = re.search(pattern, line)
                if m:
                    found.append((_log_time_ns(line), m))
    return sorted(found, key=lambda x: x[0])


def _log_time_ns(line):
    m = re.search(r'\[(\d+)\.(\d+)\]', line)
    return int(m.group(1)) * 1_000_000_000 + int(m.group(2).ljust(9, '0')[:9]) if m else 0


def tick_gaps(states):
    lost, prev = 0, None
    for _, s in states:
        tick = int(s['tick'][0])
        if prev is not None and tick > prev + 1:
            lost += tick - prev - 1
        prev = tick
    return lost


def analyse(bag, marks, procs, recorder_code, ns):
    js, cmds, states = read_bag(bag, ns)
    valid = valid_joint_states(js)
    cmd_t = np.array([t for t, _ in cmds])
    rows = []
    gap = (r' ms \([a-z_]+ [0-9.]+ ms, checked ([0-9.]+) ms after the last check in time'
           r'(, after a late tick)?')
    det = {'controller': log_events(procs, 'controller', r'no valid JointState for ([0-9.]+)'
                                    + gap),
           'simulator': log_events(procs, 'simulator', r'no valid command for ([0-9.]+)' + gap)}
    sim_back = [t for t, _ in log_events(procs, 'simulator', r'commands back after')]
    for (name, start), (_, end) in zip(marks, marks[1:], strict=False):
        by = dict(ROWS)[name]
        row = {'fault': name, 'detected by': by,
               'timeout_ms': 1e3 * (STATE_TIMEOUT if by == 'controller' else COMMAND_TIMEOUT)}
        window = [(t, s) for t, s in states if start <= t < end]
        row['lost'] = tick_gaps(window)
        node = [m for t, m in det[by] if start <= t < end]
        row['node_ms'] = float(node[0].group(1)) if node else None
        # The bound: the trip comes at the first check after the deadline (the second after
        # a late tick): age <= timeout + the time since the last check that found the input
        # in time, which the node logs (docs/safety.md).
        row['gap_ms'] = float(node[0].group(2)) if node else None
        row['checks'] = (2 if node[0].group(3) else 1) if node else None
        row['first_check'] = bool(node and row['node_ms'] <= row['timeout_ms']
                                  + row['gap_ms'] + 0.05)    # log rounding
        row['one_tick'] = bool(node and row['node_ms'] <= row['timeout_ms'] + 1e3 * DT)
        if by == 'controller':
            # The tick that tripped: the first state message at fault 1 (its command, the
            # first zero, was published just before it).
            trip = next((t for t, s in window if s['fault'][0] == 1), None)
            rec = next((t for t, s in window if trip is not None and t > trip
                        and s['fault'][0] == 0), None)
            if trip is not None:
                last = valid[valid < trip]
                row['bag_ms'] = (trip - last[-1]) * 1e-6 if len(last) else None
                stop = rec if rec is not None else end
                # What the controller commanded on its faulted ticks (the state row 'tau' is
                # the published command).
                row['effort_after'] = max(float(np.abs(s['tau']).max()) for t, s in window
                                          if trip <= t < stop)
            first = next((s for t, s in window if rec is not None and t >= rec), None)
            after = [e for t, e in cmds if rec is not None and rec <= t < end]
            row['recovered'] = bool(
                rec is not None and rec - start < 10e9 and first['t'][0] < 0.05
                and any(np.any(e != 0.0) for e in after))
        else:
            sim_js = [(t, e) for t, _, names, _, e in js if t >= start and t < end
                      and len(e) == len(JOINTS)]
            zero = next((t for t, e in sim_js if np.all(e == 0.0)), None)
            if zero is not None:
                before = cmd_t[cmd_t < zero]
                row['bag_ms'] = (zero - before[-1]) * 1e-6 if len(before) else None
                # Until the simulator applied a command again (its log line comes before
                # the sample of that tick is published).
                back = [t for t in sim_back if t > zero]
                stop = back[0] if back else end
                row['effort_after'] = max(float(np.abs(e).max()) for t, e in sim_js
                                          if zero <= t < stop)
                row['recovered'] = bool(back and back[0] - start < 10e9 and any(
                    np.any(e != 0.0) for t, e in sim_js if t > stop))
            else:
                row['recovered'] = False
        row.setdefault('bag_ms', None)
        row.setdefault('effort_after', None)
        row['ok'] = bool(row['first_check'] and row['effort_after'] == 0.0 and row['recovered']
                         and row['lost'] == 0 and recorder_code == 0)
        rows.append(row)
    return rows, {'messages': len(js) + len(cmds) + len(states), 'recorder_exit': recorder_code}


def table(rows, summary, recorder_log):
    def ms(v):
        return '-' if v is None else f'{v:.1f}'

    lines = ['| fault | detected by | timeout (ms) | detection, node (ms) | checks after the '
             'deadline | within timeout + 1 ms | detection, bag (ms) | effort after detection '
             '(N m) | recovered | messages lost | OK |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in rows:
        eff = '-' if r['effort_after'] is None else f"{r['effort_after']:g}"
        lines.append(f"| {r['fault']} | {r['detected by']} | {r['timeout_ms']:g} | "
                     f"{ms(r['node_ms'])} | {r['checks'] or '-'} | "
                     f"{'yes' if r['one_tick'] else 'no'} | {ms(r['bag_ms'])} | {eff} | "
                     f"{'yes' if r['recovered'] else 'no'} | {r['lost']} | "
                     f"{'yes' if r['ok'] else 'NO'} |")
    verdict = re.findall(r'recorded .*', recorder_log)
    lines.append('')
    lines.append(f"recorder: exit status {summary['recorder_exit']}; "
                 + (verdict[-1] if verdict else 'no summary line'))
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, help='directory for the bag and the logs '
                        '(default: a new temporary directory)')
    parser.add_argument('--settle', type=float, default=2.5,
                        help='seconds of normal running after each fault (default 2.5)')
    parser.add_argument('--json', action='store_true', help='print the rows as JSON too')
    parser.add_argument('--analyse', type=Path, metavar='DIR',
                        help='only analyse the bag and logs a previous run left in DIR')
    args = parser.parse_args(argv)
    if args.analyse:
        saved = json.loads((args.analyse / 'run.json').read_text())
        procs = [_Logged(args.analyse / name) for name in saved['logs']]
        rows, summary = analyse(args.analyse / 'bag', [tuple(m) for m in saved['marks']],
                                procs, saved['recorder_exit'], saved['namespace'])
        print(table(rows, summary, procs[0].log()))
        return 0 if all(r['ok'] for r in rows) else 1
    out = args.out or Path(tempfile.mkdtemp(prefix='fault_injection_'))
    out.mkdir(parents=True, exist_ok=True)
    if (out / 'bag').exists():
        parser.error(f'{out / "bag"} exists')
    t0 = time.monotonic()
    bag, marks, procs, code = run(out, args.settle)
    ns = re.search(r"__ns:=(\S+)'", repr(procs[0].proc.args)).group(1)
    (out / 'run.json').write_text(json.dumps({
        'marks': marks, 'recorder_exit': code, 'namespace': ns,
        'logs': [p.log_path.name for p in procs]}))
    rows, summary = analyse(bag, marks, procs, code, ns)
    print(table(rows, summary, procs[0].log()))
    print(f'\n{summary["messages"]} messages in {bag} ({time.monotonic() - t0:.0f} s); '
          f'logs in {out}; load average {os.getloadavg()[0]:.1f}')
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all(r['ok'] for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
