"""The start of the loop in real time: how far the held arm moves when the controller takes over.

Usage::

    python bench/start_transient.py [--laws aitsm,itsm] [--order sim-first,together]
        [--load 0,2] [--priority 0,20] [--starts-idle 5] [--starts-load 3] [--window 6]
        [--logdir DIR] [--json]

Each *start* is a fresh ``simulator`` (``config/simulator.yaml``) and a fresh ``controller``
(``config/<law>.yaml``: ``reference: hold``, hold the first measured position), started in
real time (their wall-clock timers, no lockstep, no ``use_sim_time``) by
:class:`aitsm_control.trials.processes.RunProcesses` on a ROS domain id
(:func:`~aitsm_control.trials.processes.domain_ids`) and a namespace of their own. The
simulator holds the arm at its initial position with its gravity torque until the first
command arrives; from then on the controller alone holds it. What the bench measures, from
a :class:`aitsm_control.ros.spinning.BackgroundNode` listening to ``joint_states`` and
``joint_commands`` in this process:

- the release: the time of the simulator's log line ``first command received`` (system
  clock), when the first command reached it and it stopped holding the arm; the time of
  the first command is the release less the controller's start [s];
- ``q_start``: the position in the last ``joint_states`` that arrived here before the
  release (published before it, so held; the spread of all such samples is kept). This
  listener may have been matched to the simulator only after the release (``--order
  together``: the first command can come within some 40 ms of the simulator's first
  sample): ``q_start`` is then the held position measured once at the beginning, by the
  simulator alone (every start holds the same arm at the same place; a start with held
  samples of its own is compared with it);
- the largest ``|q - q_start|`` per joint [deg] over the ``joint_states`` from that last
  held sample (or the first one received) to ``--window`` seconds (default 6) of the
  plant's time after it. The samples are stamped with the plant's clock (a grid of 1 ms
  ticks, which falls behind the system clock when the simulator skips ticks), so the
  window is 6 s of the arm's own motion, and this process falling behind the two 1 kHz
  streams on a loaded machine does not shift it; the encoder resolution is 0.045 deg;
- zero commands: commands received here in the window whose effort is exactly zero for
  every joint (what the controller sends while its ``joint_states`` watchdog has tripped:
  the arm, held against gravity, gets no torque), and samples whose applied effort (the
  simulator reports it) is exactly zero for every joint, the same zeros applied. If neither
  stream was received here from the release on (within 5 ms), zeros at the very start may
  have been missed: such a start without a zero counts as *unseen*, not as zero-free;
- trips: the controller's log lines containing ``no valid JointState`` (the watchdog's
  error line; throttled, so the table also sums the largest ``timeout N since start`` each
  start's lines name) and the simulator's ``no valid command`` lines (its own command
  watchdog).

Conditions, every combination of:

- ``--laws``: the params files ``config/aitsm.yaml`` and ``config/itsm.yaml``;
- ``--order``: ``sim-first`` (the simulator, and the controller 2 s later) or
  ``together`` (both at once);
- ``--load``: the number of CPU-bound hog processes (``python -c 'while True: pass'``, at
  normal priority) started just before the nodes and killed after each start;
- ``--priority``: 0 = both nodes at normal priority; N > 0 = both nodes under
  ``SCHED_FIFO`` N, set on the thread that starts them, so that each node runs at that
  priority from its first instruction on, as under ``chrt -f N`` (checked with
  ``chrt -f N true`` first: if that fails the condition is skipped and the bench says so).
  The listener then runs at ``SCHED_FIFO`` N too (as ``bench/realtime_loop.py``'s probe:
  below the nodes, the nodes' start-up starves it past their first ticks); the hogs stay at
  normal priority. Other users' real-time threads (a shared machine) take the CPUs from
  nodes below their priority: each start lists those it saw (at its start, at the release
  and at the end of its window), and the table counts the starts that saw any, with their
  highest priority.

``--starts-idle`` starts per condition without load (default 5), ``--starts-load`` with
load (default 3). The starts go round robin over the conditions, so that a change in the
machine's load (it is shared) spreads over all of them. Per condition it prints the number
of starts, the median and the largest ``|q - q_start|`` of each joint, every start's value,
the starts within the target (both joints within 0.5 deg idle, 1.0 deg under load), the
starts with a zero command and the trips; and a header with what was measured on what
(nproc, load average, commit). With ``--json`` the last line is one JSON object with the
header, the conditions and every start.

A start whose nodes die or never command is reported as failed with the end of the
logs; the bench goes on. Every start stops its processes (SIGINT, SIGKILL after a grace
period) and kills its hogs, also on error. The logs of every start stay in ``--logdir``
(default a new temporary directory). Nothing here asserts a threshold.
"""

import argparse
import json
import os
import re
import secrets
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from aitsm_control.control.realtime import scheduled  # noqa: E402
from aitsm_control.ros.spinning import BackgroundNode  # noqa: E402
from aitsm_control.trials.processes import (  # noqa: E402
    NodeRunError,
    RunProcesses,
    domain_ids,
    wait_for_processes,
)

CONFIG = REPO / 'config'
LAWS = ('aitsm', 'itsm')
ORDERS = ('sim-first', 'together')
#: sim-first: the controller starts this long after the simulator [s].
SIM_LEAD_S = 2.0
#: Both joints within this of q_start [deg] is the target: idle, under load.
TARGET_IDLE_DEG = 0.5
TARGET_LOAD_DEG = 1.0
#: Time allowed from the controller's start to its first command [s].
FIRST_COMMAND_TIMEOUT_S = 60.0
#: Time allowed beyond the window for joint_states to cover it [s].
WINDOW_MARGIN_S = 30.0
#: Grace period of a node's SIGINT stop before SIGKILL [s].
STOP_GRACE_S = 15.0
#: Rough cost of a start besides the window and the sim-first lead (discovery, node start-up,
#: stop) [s], for the estimate printed at the start.
OVERHEAD_S = 6.0
HOG = 'while True: pass'
TRIP_LINE = 'no valid JointState'
SIM_TRIP_LINE = 'no valid command'
#: What the simulator logs when the first command arrives and it stops holding the arm.
RELEASE_LINE = 'first command received'


class Listener(BackgroundNode):
    """``joint_states`` and ``joint_commands`` of one start, kept raw with their arrival time.

    Raw subscriptions (bytes, decoded after the start): this process must take as little
    CPU from the nodes as it can. Reliable and deep, so that a listener that falls behind
    gets every sample (the publishers keep 1000).

    Parameters
    ----------
    domain_id : int
    namespace : str
    """

    def __init__(self, domain_id, namespace):
        super().__init__('start_transient_listener', namespace, domain_id)
        self.lock = threading.Lock()
        self.recording = True
        self.js, self.cmds = [], []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, 'joint_states',
                                      lambda d: self._keep(self.js, d), qos, raw=True)
        self.node.create_subscription(JointState, 'joint_commands',
                                      lambda d: self._keep(self.cmds, d), qos, raw=True)
        self.start()

    def _keep(self, into, data):
        if self.recording:
            t = time.time_ns()
            with self.lock:
                into.append((t, data))

    def first_command(self):
        """``(arrival [ns, system clock], message)`` of the first command, or None."""
        with self.lock:
            first = self.cmds[0] if self.cmds else None
        return None if first is None else (first[0], deserialize_message(first[1], JointState))

    def newest_state_stamp(self):
        """Stamp [ns] of the newest ``joint_states`` received, or None."""
        with self.lock:
            last = self.js[-1][1] if self.js else None
        return None if last is None else _stamp_ns(deserialize_message(last, JointState))

    def window_start(self, released):
        """Stamp [ns] the window starts at, once a ``joint_states`` has arrived at or after
        ``released`` [ns, system clock], else None: the stamp of the last sample that arrived
        before it (held for certain), or of the first sample if none did."""
        with self.lock:
            if not self.js or self.js[-1][0] < released:
                return None
            held = [d for t, d in self.js if t < released]
            data = held[-1] if held else self.js[0][1]
        return _stamp_ns(deserialize_message(data, JointState))

    def stop_recording(self):
        """Keep nothing more (e.g. the zero command the controller sends when it stops)."""
        self.recording = False
        with self.lock:
            return list(self.js), list(self.cmds)


def release_ns(log):
    """Time [ns, system clock] of the simulator's release line in its ``log``, or None."""
    for line in log.splitlines():
        if RELEASE_LINE in line:
            m = re.search(r'\[(\d+)\.(\d+)\]', line)
            if m:
                return int(m.group(1)) * 1_000_000_000 + int(m.group(2).ljust(9, '0')[:9])
    return None


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _ordered(msg, names):
    """``msg``'s position and effort in the order of ``names`` (None if a name is missing)."""
    try:
        idx = [list(msg.name).index(n) for n in names]
    except ValueError:
        return None, None
    pos = np.asarray(msg.position, dtype=float)
    eff = np.asarray(msg.effort, dtype=float)
    return (pos[idx] if len(pos) == len(msg.name) else None,
            eff[idx] if len(eff) == len(msg.name) else None)


def chrt_works(priority):
    """None if ``chrt -f priority true`` runs, else why not."""
    try:
        res = subprocess.run(['chrt', '-f', str(priority), 'true'], capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return str(exc)
    return None if res.returncode == 0 else (res.stderr.strip() or f'exit {res.returncode}')


def start_hogs(count):
    """``count`` busy-loop processes at normal priority (started from this thread)."""
    return [subprocess.Popen([sys.executable, '-c', HOG], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True) for _ in range(count)]


def kill_hogs(hogs):
    for h in hogs:
        if h.poll() is None:
            h.kill()
        h.wait()


def _policy(pid):
    try:
        return {os.SCHED_FIFO: 'FIFO', os.SCHED_OTHER: 'OTHER', os.SCHED_RR: 'RR'}.get(
            os.sched_getscheduler(pid), str(os.sched_getscheduler(pid)))
    except OSError:
        return None


def foreign_rt(own_pids):
    """Real-time (SCHED_FIFO / SCHED_RR) threads of user processes other than ``own_pids``.

    On a shared machine another user's real-time processes above the nodes' priority take
    the CPUs from them; a start that saw some is marked. Kernel threads (no command line)
    are left out. Returns ``{'<command> (<pid>)': highest rt priority}``.
    """
    found = {}
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit() or int(proc.name) in own_pids:
            continue
        try:
            cmdline = (proc / 'cmdline').read_bytes().split(b'\0')
            if not cmdline[0]:
                continue
            for task in (proc / 'task').iterdir():
                fields = (task / 'stat').read_text().rsplit(')', 1)[1].split()
                prio, policy = int(fields[37]), int(fields[38])
                if policy in (os.SCHED_FIFO, os.SCHED_RR):
                    name = b' '.join(cmdline[:3]).decode(errors='replace')[:80]
                    key = f'{name} ({proc.name})'
                    found[key] = max(found.get(key, 0), prio)
        except (OSError, IndexError, ValueError):
            continue
    return found


def _loadavg():
    return [round(x, 2) for x in os.getloadavg()]


# ------------------------------------------------------------------ the held position
def held_position(log_dir, joints, samples=200):
    """The position the simulator reports while it holds the arm [rad], from a simulator
    started alone (no controller, so it holds throughout); raises ``NodeRunError``.

    Every start holds the same arm at the same place (``config/simulator.yaml``): this is
    ``q_start`` for a start whose listener was matched only after the simulator's release
    (``--order together``: the simulator may get its first command within some 40 ms of
    its first sample). A start that did receive held samples uses its own.
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    domain = domain_ids(1)[0]
    namespace = f'/start{secrets.token_hex(4)}'
    procs = RunProcesses(namespace, domain, log_dir, cwd=REPO)
    listener = Listener(domain, namespace)
    try:
        procs.start('simulator', 'aitsm_control.nodes.simulator',
                    ['--params-file', str(CONFIG / 'simulator.yaml')])
        wait_for_processes(procs, lambda: len(listener.js) >= samples, 60.0,
                           f'{samples} joint_states of the held arm')
        js, _ = listener.stop_recording()
    finally:
        listener.recording = False
        procs.stop_all(grace_s={'simulator': STOP_GRACE_S})
        listener.close()
    q = np.array([_ordered(deserialize_message(d, JointState), joints)[0] for _, d in js])
    if np.ptp(q, axis=0).max() > 0.0:
        raise NodeRunError(f'the held arm moved: {np.degrees(np.ptp(q, axis=0))} deg')
    return q[-1]


# ------------------------------------------------------------------ one start
def one_start(law, order, load, priority, window, log_dir, joints, q_held):
    """Start the nodes once and measure the transient; returns a dict (``ok`` False and
    ``error`` on failure)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    domain = domain_ids(1)[0]
    namespace = f'/start{secrets.token_hex(4)}'
    result = {'law': law, 'order': order, 'load': load, 'priority': priority, 'ok': False,
              'domain_id': domain, 'namespace': namespace, 'log_dir': str(log_dir),
              'loadavg_before': _loadavg()}
    procs = RunProcesses(namespace, domain, log_dir, cwd=REPO)
    hogs = []
    listener = None
    try:
        with scheduled(priority):
            listener = Listener(domain, namespace)
        hogs = start_hogs(load)

        def own():
            return {os.getpid(), *(p.popen.pid for p in procs.procs.values()),
                    *(h.pid for h in hogs)}

        result['foreign_rt'] = foreign_rt(own())

        def start(name):
            args = ['--params-file', str(CONFIG / ('simulator.yaml' if name == 'simulator'
                                                   else f'{law}.yaml'))]
            if name == 'controller':
                args += ['-p', 'reference:=hold']
            with scheduled(priority):
                return procs.start(name, f'aitsm_control.nodes.{name}', args)

        sim_t0 = time.monotonic()
        start('simulator')
        if order == 'sim-first':
            wait_for_processes(procs, lambda: time.monotonic() - sim_t0 >= SIM_LEAD_S,
                               SIM_LEAD_S + 5.0, 'the controller start time')
        ctl_wall = time.time_ns()
        start('controller')
        result['policy'] = {n: _policy(p.popen.pid) for n, p in procs.procs.items()}
        sim = procs.procs['simulator']
        wait_for_processes(procs, lambda: release_ns(sim.text()) or listener.first_command(),
                           FIRST_COMMAND_TIMEOUT_S, 'the first command')
        first = listener.first_command()
        if first is None:   # the simulator has logged its release: it is on its way here
            wait_for_processes(procs, listener.first_command, 5.0, 'the first command here')
            first = listener.first_command()
        released = wait_for_processes(procs, lambda: release_ns(sim.text()), 5.0,
                                      f'the simulator line "{RELEASE_LINE}"')
        result['foreign_rt'] = {**result['foreign_rt'], **foreign_rt(own())}
        result['first_command_s'] = round((first[0] - ctl_wall) * 1e-9, 3)
        result['release_s'] = round((released - ctl_wall) * 1e-9, 3)
        start_ns = wait_for_processes(procs, lambda: listener.window_start(released),
                                      WINDOW_MARGIN_S, 'a joint_states after the release')
        end_ns = start_ns + int(window * 1e9)
        wait_for_processes(procs, lambda: (listener.newest_state_stamp() or 0) >= end_ns,
                           window + WINDOW_MARGIN_S, f'{window:g} s of joint_states')
        js, cmds = listener.stop_recording()
        result['foreign_rt'] = {**result['foreign_rt'], **foreign_rt(own())}
        result.update(analyse(js, cmds, released, end_ns, joints, q_held))
        result['ok'] = result.get('error') is None
    except NodeRunError as exc:
        result['error'] = str(exc)
    except Exception as exc:  # noqa: BLE001 - one failed start must not end the bench
        result['error'] = f'{type(exc).__name__}: {exc}'
    finally:
        if listener is not None:
            listener.recording = False
        try:
            result['exit'] = procs.stop_all(grace_s={'controller': STOP_GRACE_S,
                                                     'simulator': STOP_GRACE_S})
        finally:
            kill_hogs(hogs)
            if listener is not None:
                listener.close()
    result['loadavg_after'] = _loadavg()
    ctl = procs.procs.get('controller')
    sim = procs.procs.get('simulator')
    ctl_log = ctl.text() if ctl else ''
    sim_log = sim.text() if sim else ''
    trips = [line for line in ctl_log.splitlines() if TRIP_LINE in line]
    result['trip_lines'] = len(trips)
    counts = [int(m) for m in re.findall(r'timeout (\d+) since start', '\n'.join(trips))]
    result['trips_since_start'] = max(counts) if counts else 0
    result['first_trip_line'] = trips[0] if trips else None
    result['sim_trip_lines'] = sum(SIM_TRIP_LINE in line for line in sim_log.splitlines())
    result['controller_warnings'] = [line for line in ctl_log.splitlines()
                                     if '[WARN]' in line or '[ERROR]' in line][:8]
    if not result['ok']:
        result['log_tail'] = {n: p.tail(15) for n, p in procs.procs.items()}
    return result


def analyse(js, cmds, released, end_ns, joints, q_held):
    """The numbers of one start from the raw messages (see the module docstring).

    ``released``: when the simulator logged the first command [ns, system clock]; the
    samples that arrived here before it are the held arm. ``end_ns``: the stamp the window
    ends at (the stamps are the plant's clock, which falls behind the system clock when the
    simulator skips ticks). ``q_held``: the held position of :func:`held_position`,
    ``q_start`` if this start received no held sample.
    """
    before, during = [], []
    zero_applied = 0
    for arrival, data in js:
        msg = deserialize_message(data, JointState)
        q, eff = _ordered(msg, joints)
        if q is None:
            continue
        if arrival < released:
            before.append(q)
        elif _stamp_ns(msg) <= end_ns:
            during.append(q)
            zero_applied += bool(eff is not None and np.all(eff == 0.0))
    if not during:
        return {'error': f'no joint_states here in the window ({len(before)} before it)'}
    q_start = before[-1] if before else q_held
    vs_probe = np.degrees(np.abs(q_start - q_held)).max()
    dev = np.degrees(np.abs(np.array(during) - q_start).max(axis=0))
    spread = np.degrees(np.ptp(np.array(before), axis=0)).round(4).tolist() if before else None
    zero = n_cmds = 0
    first_eff = None
    for _, data in cmds:   # every command until the window's end
        _, eff = _ordered(deserialize_message(data, JointState), joints)
        if first_eff is None and eff is not None:
            first_eff = eff
        n_cmds += 1
        zero += bool(eff is not None and np.all(eff == 0.0))
    return {'max_dev_deg': [round(float(x), 4) for x in dev],
            'q_start_deg': [round(float(x), 4) for x in np.degrees(q_start)],
            'hold_spread_deg': spread,
            'q_start_from': 'this start' if before else 'held probe',
            'q_start_vs_probe_deg': round(float(vs_probe), 4), 'held_samples': len(before),
            'samples': len(during), 'commands': n_cmds, 'zero_commands': zero,
            'zero_applied': zero_applied,
            'first_state_after_release_ms': round((js[0][0] - released) * 1e-6, 1),
            'first_command_arrival_after_release_ms': round((cmds[0][0] - released) * 1e-6, 1),
            'first_command_effort': None if first_eff is None else first_eff.tolist()}


# ------------------------------------------------------------------ summary
#: A stream received here within this of the release was seen from the release on [ms].
SEEN_WITHIN_MS = 5.0


def _zero(start):
    return start['zero_commands'] > 0 or start['zero_applied'] > 0


def _seen_from_release(start):
    return min(start['first_command_arrival_after_release_ms'],
               start['first_state_after_release_ms']) <= SEEN_WITHIN_MS


def summarize(starts, load):
    """Per-condition numbers from its starts."""
    ok = [s for s in starts if s['ok']]
    target = TARGET_IDLE_DEG if load == 0 else TARGET_LOAD_DEG
    dev = np.array([s['max_dev_deg'] for s in ok]) if ok else np.zeros((0, 2))
    out = {'starts': len(starts), 'failed': len(starts) - len(ok), 'target_deg': target,
           'within': int(sum(max(s['max_dev_deg']) <= target for s in ok)),
           'zero_command_starts': int(sum(_zero(s) for s in ok)),
           'zero_unseen_starts': int(sum(not _zero(s) and not _seen_from_release(s)
                                         for s in ok)),
           'trip_lines': int(sum(s['trip_lines'] for s in starts)),
           'trips_since_start': int(sum(s['trips_since_start'] for s in starts)),
           'sim_trip_lines': int(sum(s['sim_trip_lines'] for s in starts)),
           'each_deg': dev.round(3).tolist(),
           'first_command_s': [s['release_s'] for s in ok],
           'q_start_from_probe': int(sum(s['q_start_from'] == 'held probe' for s in ok)),
           'foreign_rt_starts': int(sum(bool(s.get('foreign_rt')) for s in starts)),
           'foreign_rt_max_priority': max((v for s in starts
                                           for v in (s.get('foreign_rt') or {}).values()),
                                          default=0)}
    if ok:
        out['median_deg'] = np.median(dev, axis=0).round(3).tolist()
        out['max_deg'] = dev.max(axis=0).round(3).tolist()
    else:
        out['median_deg'] = out['max_deg'] = None
    loads = [x for s in starts for x in (s['loadavg_before'][0], s['loadavg_after'][0])]
    out['loadavg_1min'] = [min(loads), max(loads)] if loads else None
    return out


def _pair(v):
    return '-' if v is None else f'{v[0]:.2f} / {v[1]:.2f}'


def table(conditions):
    lines = ['| law | order | load | prio | starts (failed) | median j1 / j2 [deg] | '
             'max j1 / j2 [deg] | within target | zero-cmd starts (unseen) | trip lines ctl '
             '(count) / sim | '
             'first cmd [s] | load avg | other RT starts (prio) | each start j1 / j2 [deg] |',
             '|' + ' --- |' * 14]
    for c in conditions:
        s = c['summary']
        each = ', '.join(f'{a:.2f}/{b:.2f}' for a, b in s['each_deg']) or '-'
        first = ('-' if not s['first_command_s'] else
                 f"{min(s['first_command_s']):.1f}-{max(s['first_command_s']):.1f}")
        la = '-' if s['loadavg_1min'] is None else '{:.1f}-{:.1f}'.format(*s['loadavg_1min'])
        lines.append(
            f"| {c['law']} | {c['order']} | {c['load']} | {c['priority'] or '-'} | "
            f"{s['starts']} ({s['failed']}) | {_pair(s['median_deg'])} | "
            f"{_pair(s['max_deg'])} | {s['within']}/{s['starts']} (<= {s['target_deg']:g}) | "
            f"{s['zero_command_starts']} ({s['zero_unseen_starts']}) | "
            f"{s['trip_lines']} ({s['trips_since_start']}) / {s['sim_trip_lines']} | "
            f"{first} | {la} | {s['foreign_rt_starts']} ({s['foreign_rt_max_priority'] or '-'}) | "
            f'{each} |')
    return '\n'.join(lines)


def _commit():
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=REPO, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', 'aitsm_control',
                                'config'], cwd=REPO, text=True, capture_output=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head + (' (aitsm_control/ or config/ modified)' if dirty else '')


def _csv(text, kind=str):
    return [kind(x) for x in text.split(',') if x.strip()]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--laws', type=_csv, default=list(LAWS), help='default aitsm,itsm')
    p.add_argument('--order', type=_csv, default=list(ORDERS),
                   help='sim-first, together or both (default)')
    p.add_argument('--load', type=lambda t: _csv(t, int), default=[0, 2],
                   help='hog processes per condition (default 0,2)')
    p.add_argument('--priority', type=lambda t: _csv(t, int), default=[0, 20],
                   help='0 = normal, N = SCHED_FIFO N (default 0,20)')
    p.add_argument('--starts-idle', type=int, default=5, help='starts per idle condition')
    p.add_argument('--starts-load', type=int, default=3, help='starts per loaded condition')
    p.add_argument('--window', type=float, default=6.0,
                   help='seconds after the first command (default 6)')
    p.add_argument('--logdir', type=Path, help='logs of every start (default: a new '
                   'temporary directory)')
    p.add_argument('--json', action='store_true', help='print everything as one JSON line')
    args = p.parse_args(argv)
    for law in args.laws:
        if not (CONFIG / f'{law}.yaml').is_file():
            p.error(f'no config/{law}.yaml')
    for order in args.order:
        if order not in ORDERS:
            p.error(f'--order {order}: one of {", ".join(ORDERS)}')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    logdir = args.logdir or Path(tempfile.mkdtemp(prefix='start_transient_'))
    joints = ('joint1', 'joint2')

    priorities, skipped = [], []
    for prio in args.priority:
        why = chrt_works(prio) if prio > 0 else None
        if why is None:
            priorities.append(prio)
        else:
            skipped.append(prio)
            print(f'priority {prio}: chrt -f {prio} fails ({why}); skipping that condition')
    conditions = [{'law': law, 'order': order, 'load': load, 'priority': prio,
                   'count': args.starts_idle if load == 0 else args.starts_load, 'starts': []}
                  for law in args.laws for order in args.order for prio in priorities
                  for load in args.load]
    total = sum(c['count'] for c in conditions)
    estimate = sum(c['count'] * (args.window + OVERHEAD_S
                                 + (SIM_LEAD_S if c['order'] == 'sim-first' else 0.0))
                   for c in conditions)
    header = {'measured': 'max |q - q_start| per joint [deg] from the first command for '
                          f'{args.window:g} s, fresh simulator + controller per start, real '
                          'time, reference: hold',
              'nproc': os.cpu_count(), 'loadavg_start': _loadavg(), 'commit': _commit(),
              'skipped_priorities': skipped, 'logdir': str(logdir)}
    print(f"# start transient: {header['measured']}")
    print(f"# on {header['nproc']} CPUs, load average {header['loadavg_start']} at the "
          f"start; code at {header['commit']}; logs in {logdir}")
    bound = (SIM_LEAD_S + 5.0 + FIRST_COMMAND_TIMEOUT_S + 10.0 + args.window + WINDOW_MARGIN_S
             + 2 * STOP_GRACE_S)
    print(f'# {len(conditions)} conditions, {total} starts, about {estimate / 60:.0f} min '
          f'(at most {bound:.0f} s a start)', flush=True)
    t0 = time.monotonic()
    try:
        q_held = held_position(logdir / 'held_probe', joints)
    except NodeRunError as exc:
        print(f'the held position could not be measured: {exc}')
        return 1
    header['q_held_deg'] = np.degrees(q_held).round(4).tolist()
    print(f"# held position (simulator alone): {_pair(header['q_held_deg'])} deg", flush=True)
    done = 0
    for rep in range(max((c['count'] for c in conditions), default=0)):
        for c in conditions:
            if rep >= c['count']:
                continue
            name = f"{c['law']}_{c['order']}_load{c['load']}_prio{c['priority']}_{rep}"
            r = one_start(c['law'], c['order'], c['load'], c['priority'], args.window,
                          logdir / name, joints, q_held)
            c['starts'].append(r)
            done += 1
            what = (_pair(r['max_dev_deg']) + ' deg' if r['ok']
                    else 'FAILED: ' + r['error'].splitlines()[0])
            print(f'[{done}/{total} {time.monotonic() - t0:4.0f} s] {name}: {what}, trips '
                  f"{r['trip_lines']}, zero cmds {r.get('zero_commands', '-')}, first cmd "
                  f"{r.get('release_s', float('nan')):.2f} s, load {r['loadavg_after'][0]}",
                  file=sys.stderr, flush=True)
    for c in conditions:
        c['summary'] = summarize(c['starts'], c['load'])
    header['loadavg_end'] = _loadavg()
    header['duration_s'] = round(time.monotonic() - t0, 1)
    print()
    print(table(conditions))
    print(f"\nload average {header['loadavg_end']} at the end; {header['duration_s']:.0f} s; "
          f'target: both joints within {TARGET_IDLE_DEG:g} deg idle, {TARGET_LOAD_DEG:g} deg '
          "under load; first cmd: its arrival at the simulator after the controller's start")
    failed = [r for c in conditions for r in c['starts'] if not r['ok']]
    for r in failed:
        print(f"\nfailed start in {r['log_dir']}: {r['error']}")
        for n, tail in r.get('log_tail', {}).items():
            print(f'--- {n} log ends:\n{tail}')
    ok = [r for c in conditions for r in c['starts'] if r['ok']]
    own = [r['q_start_vs_probe_deg'] for r in ok if r['q_start_from'] == 'this start']
    print(f'\nq_start from the held probe in {len(ok) - len(own)} of {len(ok)} starts; in the '
          'others their own held samples differ from it by at most '
          f'{max(own, default=0.0):.3f} deg')
    exits = [f"{r['log_dir']}: {r['exit']}" for c in conditions for r in c['starts']
             if any(v != 0 for v in (r.get('exit') or {}).values())]
    if exits:
        print(f'{len(exits)} starts where a node did not exit with 0 when stopped (SIGINT):')
        print('\n'.join(exits))
    trips = [r['first_trip_line'] for c in conditions for r in c['starts']
             if r['first_trip_line']]
    if trips:
        print(f'first watchdog line of a start ({len(trips)} starts have one): {trips[0]}')
    if args.json:
        for c in conditions:
            c.pop('count')
        print(json.dumps({'header': header, 'conditions': conditions}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
