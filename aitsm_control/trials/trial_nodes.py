"""Runs of the trial matrix through the real ROS 2 nodes, one rosbag2 bag per run.

Each run starts three processes, ``simulator``, ``controller`` (with the law's params file)
and ``recorder``, in a ROS domain and a namespace of its own, so that runs in parallel
(``trial --jobs 2``) and other ROS processes on the machine do not see each other:

- **lockstep**: the simulator steps on the controller's commands (``lockstep: true``,
  ``lockstep_steps`` = the run's ticks), the controller steps once per JointState
  (``trigger: state``, ``use_sim_time: true``, a reliable ``joint_states`` subscription).
  Simulation time advances only when both have done their part, so a run gives the same
  numbers whatever the machine's load; it takes as long as the round trips take.
- **realtime**: both nodes on wall time, on their 1 kHz timers, as on a robot; the run lasts
  its duration in real time (two periods: 80 s for T = 40 s).

In both, the simulator holds its first tick until the controller subscribes to
``joint_states`` and the recorder to ``controller/state`` (and 0.5 s more), so the bag starts
with the run. After the run the controller and the simulator are stopped (SIGINT: the
controller waits until reliable subscribers have acknowledged its last states; in lockstep the
simulator did so when it finished), then the recorder: nothing is published any more, so it
takes what it was delivered and closes the bag. A process that does not stop within its grace
period gets SIGKILL. The bag is then checked to be complete (every tick, the simulator's
final counters).

Every number of a run is then read back from its bag by :func:`aitsm_control.trials.bag_runs.
run_from_bag`; nothing the processes printed goes into the results, except that a lockstep
run's final log line is kept as a cross-check of the counters recorded on ``diagnostics``.

The processes themselves (start, log, stop) are :mod:`aitsm_control.trials.processes`'s;
:class:`RunProcesses`, :class:`NodeRunError` and :func:`domain_ids` are re-exported here.

This module never imports rclpy (the nodes run in their own processes).
"""

import os
import re
import secrets
import time
from pathlib import Path

from aitsm_control.recording import bag_io
from aitsm_control.trials.bag_runs import run_from_bag
from aitsm_control.trials.processes import (
    STOP_GRACE_S,
    NodeRunError,
    RunProcesses,
    domain_ids,
    wait_for_processes,
)

__all__ = ['NodeRunError', 'RunProcesses', 'STATE_RECORD_TOPICS', 'TRIAL_RECORD_TOPICS',
           'domain_ids', 'node_arguments', 'run_matrix_nodes', 'run_through_nodes']

#: Topics each run records (relative names, in the run's namespace).
TRIAL_RECORD_TOPICS = ('joint_states', 'joint_commands', 'controller/state',
                       'controller/reference', '/parameter_events', 'diagnostics')
#: What ``record='state'`` keeps: everything the report reads, one 1 kHz topic instead of
#: three (each costs the recorder CPU on every step of a lockstep run).
STATE_RECORD_TOPICS = ('controller/state', 'controller/reference', '/parameter_events',
                       'diagnostics')
#: Time allowed for the three processes to start and the first tick to go out [s].
START_TIMEOUT_S = 180.0
#: A lockstep run is abandoned if it falls below this many steps per second on average.
LOCKSTEP_MIN_STEPS_PER_S = 50.0
#: In realtime, recording continues this long after the run's duration [s].
REALTIME_MARGIN_S = 0.5
#: How long the recorder may take to write what it was delivered [s].
RECORDER_DRAIN_MAX_S = 120.0
#: How often the recorder takes what was delivered, in lockstep [s] (``take_period_s``).
RECORDER_TAKE_PERIOD_S = 0.02
#: Whether the controller runs on the simulator's /clock in lockstep. Its reference time
#: comes from the JointState stamps either way (``trigger: state``), so the numbers are the
#: same; on /clock it takes one more message per step (a wake-up and a callback: about
#: 0.09 ms of its 0.6 ms of CPU per step). Off, its joint_states watchdog runs on the
#: steady clock, with LOCKSTEP_STATE_TIMEOUT_S.
LOCKSTEP_SIM_TIME = False
#: The controller's ``state_timeout`` in lockstep on the steady clock [s]: its largest value,
#: twice LOCKSTEP_TIMEOUT_S, so that a stall of the machine that trips it has already cost
#: the simulator a missed command (counted and reported) rather than restarting the law
#: unseen. At the default 10 ms every stall of a loaded machine would restart the law.
LOCKSTEP_STATE_TIMEOUT_S = 10.0
#: Fast DDS profile of the three processes (unless the environment names one): reliable
#: writers send a heartbeat every 50 ms instead of every 3 s. A sample a reader could not take
#: (a starved process) is resent after the next heartbeat, and waiting for every reader's
#: acknowledgement at the end of a run takes one heartbeat: 3 s of nothing per run otherwise.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="aitsm_trial_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
#: The environment variables Fast DDS reads its profile file from (2.x, 3.x).
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The controller's ``state_timeout`` in realtime runs [s] (see node_arguments).
REALTIME_STATE_TIMEOUT_S = 5.0
#: Publisher history depth beyond the run's ticks (realtime runs record a little longer).
HISTORY_MARGIN = 10000
#: Lockstep wait for a command [s]. Longer than the simulator's default (0.5 s): on a loaded
#: machine a process can stall for a few hundred ms, and a missed command costs the run its
#: determinism, while waiting longer costs nothing when nothing is wrong.
LOCKSTEP_TIMEOUT_S = 5.0

_FINISHED = re.compile(r'lockstep finished: (\d+) steps in ([\d.]+) s wall \((\d+) steps/s\), '
                       r'(\d+) missed commands.*?, (\d+) stale commands ignored; (.*)$', re.M)
_PROGRESS = re.compile(r'lockstep progress: (\d+) steps')


def _list(values):
    return '[' + ', '.join(repr(float(v)) for v in values) + ']'


def node_arguments(spec, mode, namespace, sim_params, controller_params, bag_dir, n_ticks,
                   topics=TRIAL_RECORD_TOPICS):
    """The ``--ros-args`` of the three nodes for one run of ``n_ticks`` control ticks.

    Returns
    -------
    dict of str to (module, ros_args, extra_args)
    """
    import numpy as np

    period = _list([spec.period_s] * len(spec.amplitude_deg))
    amplitude = _list(np.radians(spec.amplitude_deg))
    offset = _list(np.radians(spec.offset_deg))
    sim = ['--params-file', str(sim_params), '-p', f'payload_kg:={spec.payload_kg!r}',
           '-p', 'start_subscribers:=1', '-p', 'start_topic:=controller/state']
    ctl = ['--params-file', str(controller_params), '-p', 'reference:=sinusoid',
           '-p', f'reference_period:={period}',
           '-p', f'reference_amplitude:={amplitude}', '-p', f'reference_offset:={offset}']
    ns = namespace.rstrip('/')
    # Publisher histories deep enough for the whole run: the recorder may fall behind (it
    # is the slowest reader, and in lockstep nothing waits for it) without anything being
    # dropped from a history before it was delivered; it catches up after the run.
    depth = int(n_ticks) + HISTORY_MARGIN
    sim += ['-p', f'qos_overrides.{ns}/joint_states.publisher.depth:={depth}']
    for topic in ('joint_commands', 'controller/state'):
        ctl += ['-p', f'qos_overrides.{ns}/{topic}.publisher.depth:={depth}']
    if mode == 'realtime':
        # The controller's joint_states watchdog restarts the law after a timeout (10 ms by
        # default): on a shared machine a stall of the simulator process would cut the run
        # into pieces. The simulated arm needs no such protection; a stall stays what it is
        # in the timing statistics (jitter, late ticks) and in the tracking.
        ctl += ['-p', f'state_timeout:={REALTIME_STATE_TIMEOUT_S!r}']
    if mode == 'lockstep':
        sim += ['-p', 'lockstep:=true', '-p', f'lockstep_steps:={int(n_ticks)}',
                '-p', f'lockstep_timeout_s:={LOCKSTEP_TIMEOUT_S!r}']
        ctl += ['-p', 'trigger:=state', '-p', f'use_sim_time:={str(LOCKSTEP_SIM_TIME).lower()}',
                '-p', f'qos_overrides.{ns}/joint_states.subscription.reliability:=reliable']
        if not LOCKSTEP_SIM_TIME:
            ctl += ['-p', f'state_timeout:={LOCKSTEP_STATE_TIMEOUT_S!r}']
    topics = '[' + ', '.join(topics) + ']'
    # The recorder is stopped last, when nothing is published any more: it may take all the
    # time it needs to write what it holds (it may have fallen behind).
    rec = ['-p', f'topics:={topics}', '-p', 'controller_node:=controller',
           '-p', 'parameter_nodes:=[simulator]', '-p', f'drain_max_s:={RECORDER_DRAIN_MAX_S!r}']
    if mode == 'lockstep':
        # A third of the CPU per message; it reports no loss before reception, but a
        # lockstep bag is checked tick by tick (_check_against_spec).
        rec += ['-p', 'executor:=events']
        # In batches: the recorder sleeps between them instead of waking for each of the
        # three messages of a step (each wake-up is a thread switch or two; they were most
        # of its CPU). Nothing waits for it in lockstep, and the bag's receive times are
        # wall times of no use here anyway.
        rec += ['-p', f'take_period_s:={RECORDER_TAKE_PERIOD_S!r}']
    return {
        'simulator': ('aitsm_control.nodes.simulator', sim, ()),
        'controller': ('aitsm_control.nodes.controller', ctl, ()),
        'recorder': ('aitsm_control.nodes.recorder', rec, (str(bag_dir),)),
    }


def _lockstep_final(text):
    m = _FINISHED.search(text)
    if m is None:
        return None
    steps, wall, rate, missed, stale, delivery = m.groups()
    return {'steps': int(steps), 'wall_s': float(wall), 'steps_per_s': int(rate),
            'missed_commands': int(missed), 'stale_commands': int(stale),
            'delivered': delivery.startswith('everything')}


def run_through_nodes(spec, mode, sim_params, controller_params, bag_dir, log_dir, domain_id,
                      dt, namespace=None, progress=None, topics=TRIAL_RECORD_TOPICS):
    """Run one spec through simulator, controller and recorder; read it back from its bag.

    Parameters
    ----------
    spec : RunSpec
    mode : {'lockstep', 'realtime'}
    sim_params, controller_params : Path
        Params files of the simulator and of the law (``spec.controller``).
    bag_dir : Path
        The bag to write (must not exist).
    log_dir : Path
        Where the three processes' logs go (created).
    domain_id : int
        ROS_DOMAIN_ID of the run.
    dt : float
        Control period [s] (1 / rate_hz of the simulator).
    namespace : str, optional
        Default a fresh ``/<run name>_<random hex>``.
    progress : callable, optional
        Called with the simulated seconds done since the last call.

    Returns
    -------
    RunRecord
        From the bag; ``meta`` also has ``mode``, ``domain_id``, ``logs``, the exit statuses
        (``exit_status``), and for lockstep ``lockstep_log`` (the simulator's final line).

    Raises
    ------
    NodeRunError
        A process died, a wait timed out, or the recorder reported a loss.
    """
    if mode not in ('lockstep', 'realtime'):
        raise ValueError(f'mode {mode!r}: expected lockstep or realtime')
    namespace = namespace or f'/{spec.name.replace(".", "_")}_{secrets.token_hex(3)}'
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    n_ticks = int(round(spec.duration_s / dt))
    args = node_arguments(spec, mode, namespace, sim_params, controller_params, bag_dir,
                          n_ticks, topics)
    procs = RunProcesses(namespace, domain_id, log_dir)
    env = {}
    if not any(os.environ.get(k) for k in PROFILE_VARIABLES):
        profile = log_dir / 'fastdds_profile.xml'
        profile.write_text(FASTDDS_PROFILE)
        env = {k: str(profile) for k in PROFILE_VARIABLES}
    statuses = {}
    wall_start = time.perf_counter()
    try:
        for name in ('simulator', 'controller', 'recorder'):
            module, ros_args, extra = args[name]
            procs.start(name, module, ros_args, extra, env)
        sim = procs.procs['simulator']
        wait_for_processes(procs, lambda: 'start condition met' in sim.text(), START_TIMEOUT_S,
                           'the first tick (controller and recorder subscribed)')
        cpu_start = procs.cpu_seconds()
        if mode == 'lockstep':
            done = [0.0]

            def report_progress():
                if progress is None:
                    return
                found = _PROGRESS.findall(sim.text())
                if found:
                    seconds = int(found[-1]) * dt
                    if seconds > done[0]:
                        progress(seconds - done[0])
                        done[0] = seconds

            budget = START_TIMEOUT_S + n_ticks / LOCKSTEP_MIN_STEPS_PER_S
            wait_for_processes(procs, lambda: _lockstep_final(sim.text()), budget,
                               f'{n_ticks} lockstep steps', poll_s=0.25,
                               on_poll=report_progress)
            if progress is not None and spec.duration_s > done[0]:
                progress(spec.duration_s - done[0])
        else:
            wait_for_processes(procs, lambda: 'first command received' in sim.text(),
                               START_TIMEOUT_S, 'the first command')
            end = time.monotonic() + spec.duration_s + REALTIME_MARGIN_S
            last = time.monotonic()
            while time.monotonic() < end:
                dead = procs.dead()
                if dead:
                    p = procs.procs[dead[0]]
                    raise NodeRunError(f'{dead[0]} exited with status {p.popen.returncode} '
                                       f'during the run; its log ({p.log_path}) ends:\n'
                                       f'{p.tail()}')
                time.sleep(min(0.25, max(0.0, end - time.monotonic())))
                if progress is not None:
                    now = time.monotonic()
                    progress(min(now, end) - last)
                    last = now
        cpu = {name: None if value is None or cpu_start.get(name) is None
               else value - cpu_start[name] for name, value in procs.cpu_seconds().items()}
    finally:
        # The recorder may still be catching up: it gets the time its drain may take.
        statuses = procs.stop_all(grace_s={'recorder': RECORDER_DRAIN_MAX_S + STOP_GRACE_S})
    wall = time.perf_counter() - wall_start
    recorder = procs.procs['recorder']
    if statuses.get('recorder') != 0:
        raise NodeRunError(f'recorder exited with status {statuses.get("recorder")} (1 = a '
                           f'message was lost or not written); its log ({recorder.log_path}) '
                           f'ends:\n{recorder.tail()}')
    record = run_from_bag(bag_dir, scenario=spec.scenario, name=spec.name)
    meta = record.meta
    _check_against_spec(record, spec, mode, n_ticks, topics)
    meta.update({
        'mode': mode,
        'domain_id': domain_id,
        'logs': {name: str(p.log_path) for name, p in procs.procs.items()},
        'exit_status': statuses,
        'run_wall_s': wall,
        'cpu_s': cpu,
    })
    if mode == 'lockstep':
        meta['lockstep_log'] = _lockstep_final(procs.procs['simulator'].text())
    return record


def _check_against_spec(record, spec, mode, n_ticks, topics=()):
    """The bag must describe the run that was asked for (else the wiring is wrong)."""
    m = record.meta
    problems = []
    if m['controller'] != spec.controller:
        problems.append(f'controller_type {m["controller"]!r}, expected {spec.controller!r}')
    if abs(m['period_s'] - spec.period_s) > 1e-9:
        problems.append(f'reference_period {m["period_s"]!r}, expected {spec.period_s!r}')
    if abs(m['payload_kg'] - spec.payload_kg) > 1e-12:
        problems.append(f'payload_kg {m["payload_kg"]!r}, expected {spec.payload_kg!r}')
    if m['n_periods'] != spec.n_periods:
        problems.append(f'{m["n_periods"]} whole periods recorded, expected {spec.n_periods}')
    ticks = len(record.series['t'])
    if mode == 'lockstep':
        if ticks != n_ticks:
            problems.append(f'{ticks} controller/state messages, expected {n_ticks}')
        counters = m.get('lockstep') or {}
        if counters.get('finished') != 'true' or counters.get('steps') != n_ticks:
            problems.append(f"the simulator's final lockstep counters are not in the bag "
                            f'(last: {counters or None})')
        # One joint_states per step, one command per step, and the controller's zero
        # command when it is stopped (if it got to publish it): nothing lost, nothing more.
        ns = m['namespace']
        listed = bag_io.list_topics(m['bag'])
        for name, allowed in (('joint_states', (n_ticks,)),
                              ('joint_commands', (n_ticks, n_ticks + 1))):
            if name not in topics:
                continue
            count = listed[ns + name].message_count if ns + name in listed else 0
            if count not in allowed:
                problems.append(f'{ns}{name}: {count} messages, expected '
                                + ' or '.join(map(str, allowed)))
    if problems:
        raise NodeRunError(f'bag {m["bag"]} does not match run {spec.name}: '
                           + '; '.join(problems))


def run_matrix_nodes(specs, mode, sim_params, controller_params, out_dir, dt, jobs=1,
                     on_done=None, on_progress=None, domains=None,
                     topics=TRIAL_RECORD_TOPICS):
    """Run several specs through the nodes, ``jobs`` at a time, one bag each.

    Parameters
    ----------
    specs : sequence of RunSpec
    mode : {'lockstep', 'realtime'}
    sim_params : Path
    controller_params : mapping of str to Path
        Params file per law kind.
    out_dir : Path
        Bags go to ``out_dir/bags/<run name>``, logs to ``out_dir/logs/<run name>/``. An
        existing bag of the same name is replaced.
    dt : float
        Control period [s].
    jobs : int
        Runs at the same time (each in its own ROS domain).
    on_done : callable, optional
        ``on_done(record)`` as each run finishes (from the thread that ran it).
    on_progress : callable, optional
        ``on_progress(seconds)``: simulated seconds done (from the runs' threads).
    domains : sequence of int, optional
        ROS domain ids, one per spec; default distinct random ones.

    Returns
    -------
    list of RunRecord
        In the order of ``specs``.

    Raises
    ------
    NodeRunError
        The first run that failed (the others still finish or are stopped).
    """
    import shutil
    import threading
    from concurrent.futures import ThreadPoolExecutor

    specs = list(specs)
    out_dir = Path(out_dir)
    (out_dir / 'bags').mkdir(parents=True, exist_ok=True)
    domains = list(domains) if domains is not None else domain_ids(len(specs))
    lock = threading.Lock()

    def progress(seconds):
        if on_progress is not None:
            with lock:
                on_progress(seconds)

    def one(i):
        spec = specs[i]
        bag = out_dir / 'bags' / spec.name
        if bag.exists():
            shutil.rmtree(bag)
        record = run_through_nodes(spec, mode, sim_params, controller_params[spec.controller],
                                   bag, out_dir / 'logs' / spec.name, domains[i], dt,
                                   progress=progress, topics=topics)
        if on_done is not None:
            with lock:
                on_done(record)
        return record

    # Longest first, so that two jobs stay busy to the end.
    order = sorted(range(len(specs)), key=lambda i: -specs[i].duration_s)
    with ThreadPoolExecutor(max_workers=max(1, min(int(jobs), len(specs)))) as pool:
        futures = {i: pool.submit(one, i) for i in order}
        return [futures[i].result() for i in range(len(specs))]
