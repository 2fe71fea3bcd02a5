"""``trial --scenario excitation``: the excitation runs and their bags (ROS-free).

The trial adds one :class:`~aitsm_control.identification.excitation.ExcitationRun` per law
to its runs and writes the excitation's trajectory points into
``DIR/excitation_points.yaml`` (a ``goto --file`` points file).

- Offline, each run's joint_states go into ``DIR/bags/<run>`` (the simulator's
  conventions: :func:`~aitsm_control.identification.data.write_run_bag`).
- Through the nodes (``--mode lockstep|realtime``, :func:`run_excitation_through_nodes`),
  the run is the one a real arm would see: the simulator, the controller holding its start
  pose (``reference: hold``) and the recorder as processes, and ``goto --file`` sending the
  points on the controller's trajectory interface. The recorder writes ``joint_states``
  and ``controller/state`` into ``DIR/bags/<run>``.

This module never imports rclpy (the nodes run in their own processes).
"""

import os
import secrets
import shutil
from pathlib import Path

from .data import write_run_bag
from .excitation import FourierExcitation, excitation_runs, trajectory_points

__all__ = ['POINTS_FILE', 'add_excitation_runs', 'parse_band', 'write_excitation_bags']

#: The excitation as trajectory points, for ``goto --file``.
POINTS_FILE = 'excitation_points.yaml'


def parse_band(text):
    """``'LOW,HIGH'`` [Hz] as a pair of floats; ValueError naming the option otherwise."""
    parts = [p.strip() for p in str(text).split(',')]
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f'--excitation-band {text!r}: give LOW,HIGH in Hz, e.g. 0.1,2') from None
    return low, high


def add_excitation_runs(specs, args, arm_params):
    """The trial's runs with the excitation runs of ``args.excitation_kinds`` added.

    Raises
    ------
    ValueError
        A bad duration or band (the message names the option).
    """
    band = parse_band(args.excitation_band)
    try:
        runs = excitation_runs(args.excitation_kinds, arm_params, args.excitation_duration,
                               band)
    except ValueError as exc:
        raise ValueError(f'--scenario excitation: {exc}') from None
    return tuple(specs) + runs


def write_points(spec, arm_params, out_dir):
    """Write the excitation of ``spec`` as ``out_dir/excitation_points.yaml``; its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return trajectory_points(spec.reference(), joint_names=arm_params.joint_names
                             ).write_points_file(out / POINTS_FILE)


#: Simulated time allowed for goto to start and send the points [s]: in lockstep the arm
#: holds its pose meanwhile (the simulation runs as fast as the round trips allow).
GOTO_START_MARGIN_S = 30.0
#: Topics of a node-mode excitation bag (relative names in the run's namespace).
EXCITATION_RECORD_TOPICS = ('joint_states', 'controller/state', '/parameter_events',
                            'diagnostics')


def run_excitation_through_nodes(spec, mode, sim_params, controller_params, out_dir, dt,
                                 domain_id, progress=None):
    """Record one excitation through the simulator, controller, recorder and goto processes.

    Parameters
    ----------
    spec : ExcitationRun
    mode : {'lockstep', 'realtime'}
    sim_params, controller_params : Path
    out_dir : Path
        The trial's directory: the bag goes to ``bags/<run>``, the logs to ``logs/<run>``,
        the points file to ``excitation_points.yaml``.
    dt : float [s]
    domain_id : int
    progress : callable, optional
        Called with a line of text.

    Returns
    -------
    RunRecord
        From the bag (controller/state), scored over the whole recording.

    Raises
    ------
    NodeRunError
        A process died, a wait timed out, goto could not send the points, or the recorder
        reported a loss.
    """
    from aitsm_control.recording.bag_io import list_topics
    from aitsm_control.ros.lockstep import FINISHED_MARKER
    from aitsm_control.trials.bag_runs import run_from_bag
    from aitsm_control.trials.processes import NodeRunError, RunProcesses, wait_for_processes
    from aitsm_control.trials.trial_nodes import (
        FASTDDS_PROFILE,
        PROFILE_VARIABLES,
        RECORDER_DRAIN_MAX_S,
        START_TIMEOUT_S,
        STOP_GRACE_S,
        node_arguments,
    )
    say = progress or (lambda text: None)
    out_dir = Path(out_dir)
    points = out_dir / POINTS_FILE
    bag = out_dir / 'bags' / spec.name
    logs = out_dir / 'logs' / spec.name
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    logs.mkdir(parents=True, exist_ok=True)
    namespace = f'/{spec.name}_{secrets.token_hex(3)}'
    n_ticks = int(round((spec.duration_s + GOTO_START_MARGIN_S) / dt))
    args = node_arguments(spec, mode, namespace, sim_params, controller_params, bag, n_ticks,
                          EXCITATION_RECORD_TOPICS)
    module, ctl, extra = args['controller']
    # Hold the start pose until the points come; the sinusoid's parameters stay unused.
    args['controller'] = (module, [a.replace('reference:=sinusoid', 'reference:=hold')
                                   for a in ctl], extra)
    env = {}
    if not any(os.environ.get(k) for k in PROFILE_VARIABLES):
        profile = logs / 'fastdds_profile.xml'
        profile.write_text(FASTDDS_PROFILE)
        env = {k: str(profile) for k in PROFILE_VARIABLES}
    procs = RunProcesses(namespace, domain_id, logs)
    try:
        for name in ('simulator', 'controller', 'recorder'):
            module, ros_args, extra = args[name]
            procs.start(name, module, ros_args, extra, env)
        sim = procs.procs['simulator']
        wait_for_processes(procs, lambda: 'start condition met' in sim.text(), START_TIMEOUT_S,
                           'the first tick (controller and recorder subscribed)')
        goto_ros = ['-p', 'use_sim_time:=true'] if mode == 'lockstep' else []
        procs.start('goto', 'aitsm_control.nodes.goto', goto_ros,
                    ('--file', str(points), '--wait', str(START_TIMEOUT_S), '--settle', '1',
                     '--tolerance', '180'), env)
        goto = procs.procs['goto']
        say(f"{spec.name}: goto sends {points.name} on the controller's trajectory interface")
        wait_for_processes(procs, lambda: goto.popen.poll() is not None,
                           START_TIMEOUT_S + 20.0 * (spec.duration_s + GOTO_START_MARGIN_S),
                           'goto to send and follow the excitation')
        if goto.popen.returncode not in (0, 1):
            raise NodeRunError(f'goto exited with status {goto.popen.returncode}; its log '
                               f'({goto.log_path}) ends:\n{goto.tail()}')
        if mode == 'lockstep':
            wait_for_processes(procs, lambda: FINISHED_MARKER in sim.text(),
                               START_TIMEOUT_S + 20.0 * GOTO_START_MARGIN_S,
                               f'the {n_ticks} lockstep steps')
    finally:
        statuses = procs.stop_all(order=(('goto',), ('controller', 'simulator'),
                                         ('recorder',)),
                                  grace_s={'recorder': RECORDER_DRAIN_MAX_S + STOP_GRACE_S})
    if statuses.get('recorder') != 0:
        recorder = procs.procs['recorder']
        raise NodeRunError(f'recorder exited with status {statuses.get("recorder")}; its log '
                           f'({recorder.log_path}) ends:\n{recorder.tail()}')
    say(f'wrote {bag} (joint_states and controller/state of {spec.name}, for identify)')
    # Scored over the whole recording, as offline: one 'period' as long as the recording.
    states = [t for name, t in list_topics(bag).items() if name.endswith('/controller/state')]
    ticks = states[0].message_count if states else 0
    if ticks < 2:
        raise NodeRunError(f'{bag}: no controller/state recorded; the controller log '
                           f'({procs.procs["controller"].log_path}) ends:\n'
                           f'{procs.procs["controller"].tail()}')
    record = run_from_bag(bag, period_s=ticks * dt, scenario=spec.scenario, name=spec.name)
    record.meta.update({'mode': mode, 'excitation': spec.reference().to_mapping(),
                        'logs': {name: str(p.log_path) for name, p in procs.procs.items()}})
    return record


def run_excitation_nodes(specs, mode, sim_params, controller_paths, out_dir, dt,
                         on_done=None):
    """The excitation runs among ``specs`` through the nodes, one after the other.

    Parameters
    ----------
    specs : sequence of RunSpec or ExcitationRun
        Only the excitation runs are run.
    mode : {'lockstep', 'realtime'}
    sim_params : Path
    controller_paths : dict of str to Path
        Params file per law.
    out_dir : Path
    dt : float [s]
    on_done : callable, optional
        Called with each RunRecord.

    Returns
    -------
    list of RunRecord
    """
    from aitsm_control.trials.processes import domain_ids

    runs = [s for s in specs if getattr(s, 'scenario', None) == 'excitation']
    records = []
    for spec in runs:
        path = write_points(spec, load_arm(sim_params), out_dir)
        print(f'wrote {path} (the excitation for goto --file)', flush=True)
        record = run_excitation_through_nodes(
            spec, mode, sim_params, controller_paths[spec.controller], out_dir, dt,
            domain_ids(1)[0], progress=lambda text: print(text, flush=True))
        records.append(record)
        if on_done is not None:
            on_done(record)
    return records


def load_arm(path):
    """The arm file at ``path`` (for the joint names of the points file)."""
    from aitsm_control.plant import load_simulator_params

    return load_simulator_params(path)


def write_excitation_bags(records, arm_params, out_dir):
    """Write the joint_states of each excitation record into ``out_dir/bags/<name>``, and
    the excitation's trajectory points into ``out_dir/excitation_points.yaml``.

    An earlier bag of the same name is replaced, as the node modes do. The points file is
    the same motion for ``goto --file`` (the controller's trajectory interface), to record
    it on an arm.

    Returns
    -------
    list of Path
        The bags.
    """
    written = []
    for record in records:
        if record.meta.get('scenario') != 'excitation':
            continue
        if not written:
            design = FourierExcitation.from_mapping(record.meta['excitation'])
            points = Path(out_dir) / POINTS_FILE
            trajectory_points(design, joint_names=arm_params.joint_names).write_points_file(
                points)
            print(f'wrote {points} (the excitation for goto --file)', flush=True)
        bag = Path(out_dir) / 'bags' / record.name
        if bag.exists():
            shutil.rmtree(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_run_bag(record, arm_params, bag))
        print(f'wrote {bag} (joint_states of {record.name}, for identify)', flush=True)
    return written
