"""The closed loop in real time: loop timing, jitter, latency and CPU of both nodes.

Usage::

    python bench/realtime_loop.py [--duration 60] [--json] [--hog] [--kind aitsm]
        [--executor single|events] [--ctl-param NAME:=VALUE ...] [--sim-param ...]
        [--env KEY=VALUE ...] [--save FILE.npz] [--rt-priority N] [--probe-rt-priority N]

Starts the ``simulator`` and the ``controller`` as two processes (shipped params files,
a random ROS_DOMAIN_ID and namespace of their own), waits for the loop to run, then
measures for ``--duration`` seconds (default 60) and prints:

- achieved controller rate; period jitter ``|period - 1 ms|`` p50, p99, p99.9 and max;
  ticks more than 0.5 ms late; missed ticks; from ``controller/state``'s ``period`` field
  (measured by the controller with ``time.perf_counter`` at the start of every tick);
- controller compute per tick p50, p99 (``compute`` field: the law's step, timed inside
  the tick) and the whole tick's own time p50, p99 (medians of the 1 s windows the
  controller reports on ``diagnostics``);
- state-to-command latency p50, p99: the command's ``header.stamp`` (a copy of the stamp of
  the JointState it was computed from, i.e. the simulator's clock at the sample) to the
  command's arrival in this process (the DDS reception time of the message, not the time
  Python got round to it); also the part up to the controller's publish (the DDS source
  timestamp);
- the simulator's rate from the ``joint_states`` stamps;
- CPU share (percent of one core) of the simulator, the controller and this probe, from
  ``/proc/<pid>/stat``; the load average before and after.

``--hog`` also runs a busy loop pinned to the second core (CPU 1) for the whole
measurement. ``--rt-priority N`` runs both nodes (every thread: ``chrt -f N``) and this probe
at SCHED_FIFO N; ``--probe-rt-priority N`` only the probe: the nodes start at SCHED_OTHER
(``chrt -o 0``) and keep it unless a parameter of theirs changes it (e.g. ``--ctl-param
thread_priority:=50``, for the thread that spins the node). The scheduling policy of each
node's main thread and of one of its middleware threads is reported (``policy_controller``,
``policy_controller_dds``, ...). The probe uses raw subscriptions (bytes, decoded after the
run) drained by a wait-set thread; publication sequence numbers tell whether it lost any
(``probe_lost``).

With ``--json`` the last line is one JSON object with ``rate_hz``, ``jitter_p50_us``,
``jitter_p99_us``, ``jitter_p999_us``, ``jitter_max_us``, ``late_fraction``,
``compute_p50_us``, ``compute_p99_us``, ``latency_p50_us``, ``latency_p99_us`` and more.
Nothing here asserts a threshold.
"""

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from aitsm_control.control.state_layout import parse_labels  # noqa: E402
from aitsm_control.control.timing import percentile, summarize  # noqa: E402

CONFIG = REPO / 'config'
NOMINAL = 1e-3
START_TIMEOUT = 60.0
CLK_TCK = os.sysconf('SC_CLK_TCK')


def _start(module, params_file, domain, namespace, log_path, extra, env_extra=(), rt=0):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env.update(dict(kv.split('=', 1) for kv in env_extra))
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
        os.pathsep)
    log = open(log_path, 'wb')  # noqa: SIM115 - closed by _stop
    cmd = [sys.executable, '-m', module, '--ros-args', '--params-file', str(params_file),
           '-r', f'__ns:={namespace}', *extra]
    # Explicitly: a child inherits this process's policy, SCHED_FIFO with --probe-rt-priority.
    cmd = ['chrt', '-f', str(rt), *cmd] if rt else ['chrt', '-o', '0', *cmd]
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT), log


def _stop(proc, log):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    log.close()
    return proc.returncode


def cpu_seconds(pid):
    """utime + stime of a process [s], from /proc/<pid>/stat."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def loadavg():
    with open('/proc/loadavg') as f:
        return [float(x) for x in f.read().split()[:3]]


class Probe:
    """Raw subscriptions on the loop's topics, drained by a wait-set loop on a thread.

    Stores ``(bytes, received_timestamp, source_timestamp, publication_sequence_number)``
    per message. A plain wait set and ``take_message`` instead of an executor: rclpy
    7.1.6's EventsExecutor raises ``SystemError`` for callbacks that take the message
    info, and the SingleThreadedExecutor costs some 50 us of Python per message.
    """

    def __init__(self, domain, namespace, light=False):
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = Node('probe', namespace=namespace, context=self.context,
                         start_parameter_services=False, enable_rosout=False)
        self.data = {'joint_states': [], 'joint_commands': [], 'controller/state': [],
                     'diagnostics': []}
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self._subs = [
            (self.node.create_subscription(msg_type, topic, lambda _m: None, qos, raw=True),
             msg_type, self.data[topic].append)
            for msg_type, topic in ((JointState, 'joint_states'),
                                    (JointState, 'joint_commands'),
                                    (Float64MultiArray, 'controller/state'),
                                    (DiagnosticArray, 'diagnostics'))
            if not (light and topic in ('joint_states', 'joint_commands'))]
        self._stop = False
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        with self.context.handle:
            handles = [sub.handle for sub, _, _ in self._subs]
            for h in handles:
                h.__enter__()
            wait_set = _rclpy.WaitSet(len(handles), 0, 0, 0, 0, 0, self.context.handle)
            takes = [(sub.handle.take_message, msg_type, sink)
                     for sub, msg_type, sink in self._subs]
            while not self._stop and self.context.ok():
                wait_set.clear_entities()
                for h in handles:
                    wait_set.add_subscription(h)
                wait_set.wait(50_000_000)
                for take, msg_type, sink in takes:
                    while True:
                        got = take(msg_type, True)
                        if got is None:
                            break
                        raw, info = got
                        sink((raw, info['received_timestamp'], info['source_timestamp'],
                              info['publication_sequence_number']))
            for h in handles:
                h.__exit__(None, None, None)

    def counts(self):
        return {k: len(v) for k, v in self.data.items()}

    def close(self):
        self._stop = True
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _lost(seqs):
    """Messages missing from a stream of publication sequence numbers of one publisher."""
    seqs = np.asarray(seqs, dtype=np.int64)
    if seqs.size < 2:
        return 0
    return int(np.clip(np.diff(seqs) - 1, 0, None).sum())


def thread_policy(tid):
    """The scheduling policy of thread ``tid`` in words: ``'SCHED_FIFO 50'``, ``'SCHED_OTHER'``."""
    policy = os.sched_getscheduler(tid)
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        name = 'SCHED_FIFO' if policy == os.SCHED_FIFO else 'SCHED_RR'
        return f'{name} {os.sched_getparam(tid).sched_priority}'
    return 'SCHED_OTHER' if policy == os.SCHED_OTHER else f'policy {policy}'


def _middleware_policy(pid):
    """The scheduling policy of the first middleware thread (``dds.*``) of ``pid``."""
    for tid in sorted(os.listdir(f'/proc/{pid}/task'), key=int):
        with open(f'/proc/{pid}/task/{tid}/comm') as f:
            if f.read().startswith('dds.'):
                return thread_policy(int(tid))
    return 'none'


def _hog():
    code = ('import os\n'
            'try:\n    os.sched_setaffinity(0, {1})\nexcept OSError:\n    pass\n'
            'while True:\n    pass\n')
    return subprocess.Popen([sys.executable, '-c', code])


def analyse(window, cpu, wall, save=None):
    """Numbers of one measurement window (lists of probe records per topic)."""
    states = window['controller/state']
    out = {}
    if not states:
        raise RuntimeError('no controller/state received in the window')
    first = deserialize_message(states[0][0], Float64MultiArray)
    fields, joints = parse_labels(first.layout)
    nf, nj = len(fields), len(joints)
    every_joint = np.array([np.asarray(deserialize_message(r[0], Float64MultiArray).data)
                            for r in states]).reshape(len(states), nf, nj)
    rows = every_joint[:, :, 0]
    idx = {name: i for i, name in enumerate(fields)}
    period = rows[:, idx['period']]
    compute = rows[:, idx['compute']]
    period = period[period > 0]
    out.update(summarize(period, compute, NOMINAL))
    timing = _loop_timing(window['diagnostics'])
    if timing:  # the node's own report (1 s windows): the whole tick's time
        out['tick_p50_us'] = float(np.median([float(v['tick_p50_us']) for v in timing]))
        p99 = [float(v['tick_p99_us']) for v in timing]
        out['tick_p99_us'] = float(np.median(p99))
        out['tick_p99_worst_us'] = float(np.max(p99))
        out['diagnostics_messages'] = len(timing)
        # Ticks that found no new JointState, driver samples the law never stepped with: a
        # starved middleware thread shows here first.
        for key in ('stale_ticks_total', 'samples_missed_total', 'ticks_total'):
            out[f'window_{key[:-6]}'] = int(timing[-1][key]) - int(timing[0][key])
        if out['window_ticks'] > 0:
            out['stale_fraction'] = out['window_stale_ticks'] / out['window_ticks']
    late = rows[:, idx['late_ticks']]
    out['late_ticks_reported'] = int(late[-1] - late[0])
    out['wall_rate_hz'] = (len(states) + _lost([r[3] for r in states])) / wall
    cmds = window['joint_commands']
    stamps = np.array([_stamp_ns(deserialize_message(r[0], JointState)) for r in cmds],
                      dtype=np.int64)
    received = np.array([r[1] for r in cmds], dtype=np.int64)
    source = np.array([r[2] for r in cmds], dtype=np.int64)
    lat = (received - stamps) * 1e-3
    pub = (source - stamps) * 1e-3
    out['latency_p50_us'] = percentile(lat, 50)
    out['latency_p99_us'] = percentile(lat, 99)
    out['latency_max_us'] = float(lat.max()) if lat.size else float('nan')
    out['latency_to_publish_p50_us'] = percentile(pub, 50)
    out['latency_to_publish_p99_us'] = percentile(pub, 99)
    out['latency_dds_p50_us'] = percentile(lat - pub, 50)
    # Without the command probe (--light): the sample's stamp to the state message's publish
    # (the state is published after the command, so this bounds the command's publish).
    state_pub = (np.array([r[2] for r in states], dtype=np.int64) * 1e-9
                 - rows[:, idx['stamp']]) * 1e6
    out['latency_to_state_publish_p50_us'] = percentile(state_pub, 50)
    out['latency_to_state_publish_p99_us'] = percentile(state_pub, 99)
    js = window['joint_states']
    js_stamps = np.array([r[2] for r in js], dtype=np.int64)  # source time ~ the stamp
    if js_stamps.size > 1:
        js_period = np.diff(js_stamps) * 1e-9
        out['sim_rate_hz'] = (js_stamps.size - 1) / ((js_stamps[-1] - js_stamps[0]) * 1e-9)
        out['sim_jitter_p99_us'] = percentile(np.abs(js_period - NOMINAL), 99) * 1e6
        out['sim_late_fraction'] = float(np.mean(js_period - NOMINAL > 0.5e-3))
    out['probe_lost'] = sum(_lost([r[3] for r in window[k]]) for k in window)
    if save:
        np.savez_compressed(save, state=rows, state_joints=every_joint,
                            fields=np.array(fields), cmd_stamp=stamps,
                            cmd_received=received, cmd_source=source, js_source=js_stamps)
    for name, seconds in cpu.items():
        out[f'cpu_{name}_pct'] = 100.0 * seconds / wall
    return out


def _loop_timing(records):
    """The key/value dicts of the controller's 'loop timing' status, one per message."""
    out = []
    for r in records:
        msg = deserialize_message(r[0], DiagnosticArray)
        for status in msg.status:
            if status.name.endswith(': loop timing'):
                out.append({kv.key: kv.value for kv in status.values})
    return out


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def run(args):
    domain = random.SystemRandom().randint(1, 101)
    namespace = f'/bench{random.SystemRandom().getrandbits(40):010x}'
    logdir = Path(args.logdir or f'/tmp/realtime_loop_{os.getpid()}')
    logdir.mkdir(parents=True, exist_ok=True)
    # '{ns}' in a parameter stands for the namespace, e.g. for a qos_overrides name
    ctl_extra = [x for p in args.ctl_param for x in ('-p', p.replace('{ns}', namespace))]
    sim_extra = [x for p in args.sim_param for x in ('-p', p.replace('{ns}', namespace))]
    if args.executor:
        ctl_extra += ['-p', f'executor:={args.executor}']
        sim_extra += ['-p', f'executor:={args.executor}']
    probe_rt = args.rt_priority if args.probe_rt_priority is None else args.probe_rt_priority
    if probe_rt:  # the probe too, or its readers lag behind the nodes it measures
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(probe_rt))
    probe = Probe(domain, namespace, light=args.light)
    sim = _start('aitsm_control.nodes.simulator', CONFIG / 'simulator.yaml', domain, namespace,
                 logdir / 'simulator.log', sim_extra, args.env, args.rt_priority)
    ctl = _start('aitsm_control.nodes.controller', CONFIG / f'{args.kind}.yaml', domain,
                 namespace, logdir / 'controller.log', ['-p', 'reference:=sinusoid', *ctl_extra],
                 args.env, args.rt_priority)
    hog = None
    result = None
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while not probe.data['controller/state']:
            if time.monotonic() > deadline or sim[0].poll() is not None or \
                    ctl[0].poll() is not None:
                raise RuntimeError(f'the loop did not start; logs in {logdir}')
            time.sleep(0.05)
        if args.hog:
            hog = _hog()
        time.sleep(args.warmup)
        load0 = loadavg()
        start = probe.counts()
        pids = {'simulator': sim[0].pid, 'controller': ctl[0].pid, 'probe': os.getpid()}
        policies = {f'policy_{k}': thread_policy(pids[k]) for k in ('controller', 'simulator')}
        policies.update({f'policy_{k}_dds': _middleware_policy(pids[k])
                         for k in ('controller', 'simulator')})
        cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
        t0 = time.monotonic()
        time.sleep(args.duration)
        wall = time.monotonic() - t0
        cpu1 = {k: cpu_seconds(p) for k, p in pids.items()}
        end = probe.counts()
        load1 = loadavg()
        window = {k: probe.data[k][start[k]:end[k]] for k in probe.data}
        result = analyse(window, {k: cpu1[k] - cpu0[k] for k in pids}, wall, args.save)
        result.update(duration_s=wall, load_before=load0, load_after=load1, hog=bool(args.hog),
                      kind=args.kind, executor=args.executor or 'default',
                      light=bool(args.light), rt_priority=args.rt_priority,
                      probe_rt_priority=probe_rt, **policies,
                      ctl_args=ctl_extra, sim_args=sim_extra, env=list(args.env))
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
        codes = (_stop(*ctl), _stop(*sim))
        probe.close()
    if codes != (0, 0):
        print(f'warning: exit codes controller/simulator {codes}; logs in {logdir}',
              file=sys.stderr)
    return result


def report(r):
    print(f'loop {r["kind"]}, executor {r["executor"]}, hog {r["hog"]}, '
          f'{r["duration_s"]:.1f} s, load {r["load_before"][0]:.2f} -> '
          f'{r["load_after"][0]:.2f}')
    print(f'  controller rate      {r["rate_hz"]:8.2f} Hz  (wall {r["wall_rate_hz"]:.2f} Hz, '
          f'{r["ticks"]} ticks)')
    print(f'  period jitter        p50 {r["jitter_p50_us"]:7.1f}  p99 {r["jitter_p99_us"]:7.1f}'
          f'  p99.9 {r["jitter_p999_us"]:7.1f}  max {r["jitter_max_us"]:8.1f} us')
    print(f'  late > 0.5 ms        {r["late_ticks"]} ({100 * r["late_fraction"]:.3f} %), '
          f'missed {r["missed_ticks"]}, controller counted {r["late_ticks_reported"]}')
    print(f'  law compute          p50 {r["compute_p50_us"]:7.1f}  p99 {r["compute_p99_us"]:7.1f}'
          f'  max {r["compute_max_us"]:8.1f} us')
    if 'tick_p50_us' in r:
        print(f'  whole tick           p50 {r["tick_p50_us"]:7.1f}  p99 {r["tick_p99_us"]:7.1f}'
              f'  worst 1 s p99 {r["tick_p99_worst_us"]:7.1f} us (the node\'s diagnostics)')
    if 'window_stale_ticks' in r:
        print(f'  stale ticks          {r["window_stale_ticks"]} of {r["window_ticks"]} (no new '
              f'JointState), driver samples missed {r["window_samples_missed"]} (the '
              "node's diagnostics)")
    if r['light']:
        print(f'  stamp -> state publish p50 {r["latency_to_state_publish_p50_us"]:7.1f}  p99 '
              f'{r["latency_to_state_publish_p99_us"]:7.1f} us (light probe: no command '
              'reader)')
    print(f'  stamp -> arrival     p50 {r["latency_p50_us"]:7.1f}  p99 {r["latency_p99_us"]:7.1f}'
          f'  max {r["latency_max_us"]:8.1f} us (to publish p50 '
          f'{r["latency_to_publish_p50_us"]:.1f}, p99 {r["latency_to_publish_p99_us"]:.1f}; '
          f'DDS p50 {r["latency_dds_p50_us"]:.1f})')
    if 'sim_rate_hz' in r:
        print(f'  simulator            {r["sim_rate_hz"]:8.2f} Hz, jitter p99 '
              f'{r["sim_jitter_p99_us"]:.1f} us, late {100 * r["sim_late_fraction"]:.3f} %')
    print(f'  CPU % of one core    simulator {r["cpu_simulator_pct"]:.1f}, controller '
          f'{r["cpu_controller_pct"]:.1f}, probe {r["cpu_probe_pct"]:.1f}; '
          f'probe lost {r["probe_lost"]}')
    probe = f'SCHED_FIFO {r["probe_rt_priority"]}' if r['probe_rt_priority'] else 'SCHED_OTHER'
    print(f'  main threads         controller {r["policy_controller"]}, simulator '
          f'{r["policy_simulator"]}, probe {probe}; middleware threads controller '
          f'{r["policy_controller_dds"]}, simulator {r["policy_simulator_dds"]}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=60.0, help='[s], default 60')
    parser.add_argument('--warmup', type=float, default=3.0, help='[s] before measuring')
    parser.add_argument('--json', action='store_true', help='end with one JSON line')
    parser.add_argument('--hog', action='store_true', help='busy loop on CPU 1 meanwhile')
    parser.add_argument('--light', action='store_true',
                        help='probe only controller/state and diagnostics: no extra reader on '
                        'joint_states and joint_commands (latency then only up to the '
                        "state's publish)")
    parser.add_argument('--rt-priority', type=int, default=0, metavar='N',
                        help='run both nodes and this probe with SCHED_FIFO priority N (chrt -f '
                        'N), which keeps other users of the machine out; 0 = no')
    parser.add_argument('--probe-rt-priority', type=int, default=None, metavar='N',
                        help='SCHED_FIFO priority N for this probe only (default: '
                        '--rt-priority), e.g. with --ctl-param thread_priority:=N')
    parser.add_argument('--kind', choices=('aitsm', 'itsm'), default='aitsm')
    parser.add_argument('--executor', choices=('single', 'events'), default=None,
                        help="both nodes' executor (default: the nodes' default)")
    parser.add_argument('--ctl-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='controller parameter (-p), e.g. executor:=events; repeatable; '
                        "'{ns}' is replaced by the namespace, e.g. "
                        "'qos_overrides.{ns}/joint_states.subscription.reliability:=reliable'")
    parser.add_argument('--sim-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='simulator parameter (-p); repeatable')
    parser.add_argument('--env', action='append', default=[], metavar='KEY=VALUE',
                        help='environment variable for both nodes; repeatable')
    parser.add_argument('--logdir', default=None, help='node logs (default /tmp/...)')
    parser.add_argument('--save', default=None, metavar='FILE.npz',
                        help='also save the raw per-tick arrays')
    args = parser.parse_args(argv)
    result = run(args)
    report(result)
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
