"""Run records from rosbag2 recordings: the one place a bag becomes numbers.

``trial --mode lockstep|realtime`` and the ``report`` command both turn each recorded run
into a :class:`~aitsm_control.trials.records.RunRecord` with :func:`run_from_bag`, so the report of
a trial and ``report`` on its bags give the same numbers. It works on any bag with the
controller's topics, whoever recorded it: the package's ``recorder``, or ``ros2 bag record``
on a robot.

What is read, for a controller in namespace ``NS`` (found from the topic names):

- ``NS/controller/state`` (required): every tick's t, stamp, qd, q, tau, theta, k_hat,
  rho3_hat, s and the timing rows (``aitsm_control.control.state_layout``). If ``t`` restarts (a
  ``controller/reset``), the last stretch is the run.
- the parameters of ``NS/controller`` (the recorder's snapshot, or the declarations and
  changes in ``/parameter_events``; else a ``controller_parameters.yaml`` written by
  ``ros2 param dump`` next to ``metadata.yaml``): ``controller_type``, ``reference_period``
  (the run's period T), ``reference_amplitude``, ``reference_offset``, ``effort_limit``,
  ``rate_hz``; the values in force at the end of the recording.
- the parameters of ``NS/simulator`` likewise (``simulator_parameters.yaml``): ``payload_kg``.
- ``NS/diagnostics`` (optional): the simulator's lockstep counters (status ``simulator:
  lockstep``).

The run is cut to whole periods of T from its start, ``[0, n T)``, and scored over the last
one, ``[(n - 1) T, n T)``, as the paper scores the second period of a two-period run.
Arguments given to :func:`run_from_bag` replace what the bag says (the ``report`` flags).

This module never imports rclpy.
"""

import math
from pathlib import Path

import numpy as np

from aitsm_control.control.state_layout import decode_state, parse_labels
from aitsm_control.control.timing import LATE_THRESHOLD_S
from aitsm_control.core import SinusoidReference
from aitsm_control.core.params_file import load_params_file
from aitsm_control.recording import bag_io
from aitsm_control.recording.joint_state_cdr import JOINT_STATE_TYPE, JointStateDecoder
from aitsm_control.trials.records import RunRecord
from aitsm_control.trials.scenarios import DEFAULT_AMPLITUDE_DEG

__all__ = ['BagRunError', 'COMMAND_TOPICS', 'LOCKSTEP_STATUS', 'find_namespace', 'run_from_bag',
           'standard_topics', 'timing_statistics']

STATE_SUFFIX = 'controller/state'
STATE_TYPE = 'std_msgs/msg/Float64MultiArray'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
JOINT_STATES_SUFFIX = 'joint_states'
#: The controller's command topics, as ``(suffix, type)``, in the order they are looked for.
COMMAND_TOPICS = (('joint_commands', JOINT_STATE_TYPE), ('controller/commands', STATE_TYPE))
#: Name of the simulator's DiagnosticStatus with the lockstep counters.
LOCKSTEP_STATUS = 'simulator: lockstep'
#: Series copied from controller/state into the run record.
_SERIES = ('q', 'qd', 'tau', 'theta', 'k_hat', 'rho3_hat', 's')
_TIMING = ('stamp', 'period', 'compute', 'late_ticks')


class BagRunError(ValueError):
    """A bag cannot be made into a run record; the message says what is missing."""


def find_namespace(topics, namespace=None, path='bag'):
    """The namespace of the controller whose ``controller/state`` a bag holds.

    Parameters
    ----------
    topics : iterable of str
        Topic names of the bag.
    namespace : str, optional
        Which one, if the bag holds several (``/arm1``).
    path : str
        For the error message.

    Returns
    -------
    str
        ``'/'`` or ``'/arm1/'`` (with the trailing slash).

    Raises
    ------
    BagRunError
        No ``controller/state`` topic, or several and no ``namespace``.
    """
    topics = sorted(topics)
    found = [t[:-len(STATE_SUFFIX)] for t in topics if t.endswith('/' + STATE_SUFFIX)]
    if namespace is not None:
        want = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
        found = [ns for ns in found if ns == want]
    if not found:
        where = f' in namespace {namespace!r}' if namespace is not None else ''
        raise BagRunError(
            f"{path}: no topic {STATE_SUFFIX}{where}: the report needs the controller's "
            f'{STATE_SUFFIX} (std_msgs/Float64MultiArray) recorded, or joint_states '
            f'(sensor_msgs/JointState) with joint_commands (or controller/commands) beside '
            f'it; the bag has: {", ".join(topics) or "no topics"}')
    if len(found) > 1:
        raise BagRunError(f'{path}: {STATE_SUFFIX} of several controllers '
                          f'({", ".join(ns + STATE_SUFFIX for ns in found)}); pick one with '
                          '--namespace')
    return found[0]


def _sidecar(path, node):
    """``<node>_parameters.yaml`` next to a bag's metadata.yaml (``ros2 param dump``)."""
    for name in (f'{node}_parameters.yaml',):
        file = Path(path) / name
        if file.is_file():
            try:
                return load_params_file(file, node)
            except ValueError:
                return load_params_file(file)
    return {}


def _node_parameters(recorded, path, node):
    """Values of a node's parameters at the end of the recording, and where from."""
    if recorded:
        return recorded, 'recorded parameters'
    values = _sidecar(path, node.rsplit('/', 1)[-1])
    if values:
        return values, f'{node.rsplit("/", 1)[-1]}_parameters.yaml'
    return {}, None


def _replay(values, event):
    """Apply one ParameterEvent to ``values`` (as :func:`bag_io.parameters_at` does)."""
    for parameter in event.new_parameters:
        values[parameter.name] = bag_io.parameter_value(parameter.value)
    for parameter in event.changed_parameters:
        values[parameter.name] = bag_io.parameter_value(parameter.value)
    for parameter in event.deleted_parameters:
        values.pop(parameter.name, None)


def _float64_array_offset(raw):
    """Where the ``data`` of a CDR (little-endian) Float64MultiArray starts, and its length.

    Returns None for anything this does not read (big-endian, truncated).
    """
    if len(raw) < 12 or raw[:2] != b'\x00\x01':
        return None

    def align(pos, n):  # CDR alignment is relative to the end of the 4-byte header
        return 4 + -(-(pos - 4) // n) * n

    def u32(pos):
        return int.from_bytes(raw[pos:pos + 4], 'little')

    try:
        pos = 4
        ndim = u32(pos)
        pos += 4
        for _ in range(ndim):
            pos = align(pos + 4 + u32(pos), 4) + 8   # label, then size and stride
        pos += 4                                     # data_offset
        count = u32(pos)
        pos = align(pos + 4, 8)
    except (IndexError, ValueError):
        return None
    if pos + 8 * count > len(raw):
        return None
    return pos, count


def _scan(bag, state_topic, diag_topic, nodes):
    """One pass over the bag: the states, the lockstep counters, the nodes' parameters.

    The messages of one controller share one layout, so the float64 data of a state sits
    at the same offset in each: it is cut out of the serialized bytes (deserializing 80000
    messages one by one takes most of a minute here). The first message is also
    deserialized, to check the cut, and so is any message of another size. Each topic read
    on its own would cost a pass over the whole file; together they cost one.

    Returns
    -------
    state : dict of str to ndarray
    labels : (fields, joints)
    counters : dict or None
        The last lockstep counters on ``diag_topic``.
    parameters : dict of str to dict
        Per node of ``nodes``, its parameter values at the end of the recording.
    """
    param_topics = bag.topics_of_type(bag_io.PARAMETER_EVENT_TYPE)
    topics = [state_topic] + ([diag_topic] if diag_topic else []) + param_topics
    rows, layout_labels, where, size = [], None, None, None
    last_status, parameters = None, {node: {} for node in nodes}
    for topic, msgtype, _, raw in bag.raw_messages_of(topics):
        if topic == state_topic:
            if where is not None and len(raw) == size:
                rows.append(raw[where[0]:where[0] + 8 * where[1]])
                continue
            msg = bag.deserialize(raw, STATE_TYPE)
            labels = [d.label for d in msg.layout.dim]
            if layout_labels is None:
                layout_labels = labels
                where, size = _float64_array_offset(raw), len(raw)
                if where is not None and not np.array_equal(
                        np.frombuffer(raw, '<f8', where[1], where[0]), msg.data):
                    where = None
            elif labels != layout_labels:
                raise BagRunError(f'{topic}: the state layout changes within the bag '
                                  f'({layout_labels!r} then {labels!r})')
            rows.append(np.asarray(msg.data, dtype='<f8').tobytes())
        else:
            last_status = _side_message(bag, topic, msgtype, raw, diag_topic, parameters,
                                        last_status)
    if not rows:
        raise BagRunError(f'{state_topic} is in the bag but holds no message')
    width = len(rows[0]) // 8
    if any(len(r) != 8 * width for r in rows):
        raise BagRunError(f'{state_topic}: messages of different sizes with one layout')
    data = np.frombuffer(b''.join(rows), '<f8').reshape(len(rows), width)
    return (decode_state(data, layout_labels), parse_labels(layout_labels),
            _counters(last_status), parameters)


def _side_message(bag, topic, msgtype, raw, diag_topic, parameters, last_status):
    """A diagnostics or parameter message of a scan; returns the last lockstep status."""
    if topic == diag_topic:
        if msgtype == DIAGNOSTICS_TYPE:
            for status in bag.deserialize(raw, msgtype).status:
                if status.name == LOCKSTEP_STATUS:
                    last_status = {kv.key: kv.value for kv in status.values}
        return last_status
    event = bag.deserialize(raw, msgtype)
    if event.node in parameters:
        _replay(parameters[event.node], event)
    return last_status


def standard_topics(topics, namespace=None, path='bag'):
    """The standard topics of a bag without ``controller/state``, if it has them.

    Parameters
    ----------
    topics : mapping of str to TopicSummary
        The bag's topics (:attr:`bag_io.Bag.topics`).
    namespace : str, optional
        Which one, if the bag holds several arms.
    path : str
        For the error message.

    Returns
    -------
    tuple or None
        ``(namespace, joint_states topic, command topic, command type)``, the namespace with
        its trailing slash; None if no namespace has ``joint_states`` (JointState) beside
        ``joint_commands`` (JointState) or ``controller/commands`` (Float64MultiArray).

    Raises
    ------
    BagRunError
        Several namespaces have them and ``namespace`` does not pick one.
    """
    found = []
    for name in sorted(topics):
        if not name.endswith('/' + JOINT_STATES_SUFFIX) or \
                topics[name].msgtype != JOINT_STATE_TYPE:
            continue
        ns = name[:-len(JOINT_STATES_SUFFIX)]
        for suffix, msgtype in COMMAND_TOPICS:
            if ns + suffix in topics and topics[ns + suffix].msgtype == msgtype:
                found.append((ns, name, ns + suffix, msgtype))
                break
    if namespace is not None:
        want = '/' + namespace.strip('/') + '/' if namespace.strip('/') else '/'
        found = [f for f in found if f[0] == want]
    if len(found) > 1:
        raise BagRunError(f'{path}: joint_states and commands of several arms '
                          f'({", ".join(f[1] for f in found)}); pick one with --namespace')
    return found[0] if found else None


def _scan_standard(bag, topics, diag_topic, nodes):
    """One pass over a bag of standard topics: samples, commands, counters, parameters.

    Returns
    -------
    samples : list of JointStateSample
        The ``joint_states`` messages, in the bag's order.
    commands : list
        JointState commands as JointStateSample; Float64MultiArray commands as
        ``(samples before it, data)``.
    counters, parameters
        As :func:`_scan`.
    """
    _, js_topic, cmd_topic, cmd_type = topics
    decoder = JointStateDecoder(bag.deserialize)
    param_topics = bag.topics_of_type(bag_io.PARAMETER_EVENT_TYPE)
    wanted = [js_topic, cmd_topic] + ([diag_topic] if diag_topic else []) + param_topics
    samples, commands = [], []
    last_status, parameters = None, {node: {} for node in nodes}
    for topic, msgtype, _, raw in bag.raw_messages_of(wanted):
        if topic == js_topic:
            samples.append(decoder.decode(raw))
        elif topic == cmd_topic:
            if cmd_type == JOINT_STATE_TYPE:
                commands.append(decoder.decode(raw))
            else:
                data = np.array(bag.deserialize(raw, cmd_type).data, dtype=float)
                commands.append((len(samples), data))
        else:
            last_status = _side_message(bag, topic, msgtype, raw, diag_topic, parameters,
                                        last_status)
    return samples, commands, _counters(last_status), parameters


def _standard_series(samples, commands, cmd_type, joints, topics, path, notes):
    """Stamps [ns], q and tau (m, n) of the samples the controller answered.

    A JointState command belongs to the sample whose stamp it carries (the controller
    copies it); a Float64MultiArray command, which has none, to the last sample received
    before it. The run is the samples from the first answered one to the last; a sample in
    between without a command of its own keeps the one before (what a driver applies).
    """
    _, js_topic, cmd_topic, _ = topics
    if not samples:
        raise BagRunError(f'{path}: {js_topic} holds no message')
    index = {}

    def pick(names, values, what, k):
        if names not in index:
            lookup = {name: i for i, name in enumerate(names)}
            index[names] = ([lookup[j] for j in joints]
                            if all(j in lookup for j in joints) else None)
        cols = index[names]
        if cols is None or len(values) != len(names):
            raise BagRunError(f'{path}: {what} {k} lacks the joints {list(joints)} or their '
                              f'values (names {list(names)}, {len(values)} values)')
        return values[cols]

    stamps = np.array([sample[0] for sample in samples], dtype=np.int64)
    q = np.array([pick(sample[1], sample[2], f'{js_topic}: message', k)
                  for k, sample in enumerate(samples)]).reshape(len(samples), len(joints))
    answered = {}
    if cmd_type == JOINT_STATE_TYPE:
        at = {int(stamp): k for k, stamp in enumerate(stamps)}
        for k, command in enumerate(commands):
            sample = at.get(command[0])
            if sample is not None and sample not in answered:   # the first answer counts
                answered[sample] = pick(command[1], command[4], f'{cmd_topic}: message', k)
    else:
        for k, (before, data) in enumerate(commands):
            if before and before - 1 not in answered:
                if data.size != len(joints):
                    raise BagRunError(f'{path}: {cmd_topic}: message {k} holds {data.size} '
                                      f'values for {len(joints)} joints')
                answered[before - 1] = data
    if not answered:
        raise BagRunError(f'{path}: no message of {cmd_topic} answers a sample of {js_topic} '
                          '(a JointState command carries the stamp of the sample it was '
                          'computed from)')
    first, last = min(answered), max(answered)
    tau = np.empty((last - first + 1, len(joints)))
    held = 0
    for k in range(first, last + 1):
        if k in answered:
            tau[k - first] = answered[k]
        else:
            tau[k - first] = tau[k - first - 1]
            held += 1
    if held:
        notes.append(f'{held} sample(s) of {js_topic} without a command of their own: the '
                     'command before held for them')
    stamps, q = stamps[first:last + 1], q[first:last + 1]
    back = np.flatnonzero(np.diff(stamps) <= 0)
    if back.size:
        raise BagRunError(f'{path}: {js_topic}: the stamps do not increase at sample '
                          f'{first + int(back[0]) + 1}')
    return stamps, q, tau


def _reference_pair(params, key, given, default, sources, notes, what, n_joints):
    """A per-joint reference parameter [rad] for ``n_joints`` joints: recorded, given [deg]
    (one value for every joint or one per joint) or the default [deg], one value repeated
    if all of it is one value."""
    def per_joint(value):
        value = np.atleast_1d(np.asarray(value, dtype=float))
        if value.size == 1 or (value.size != n_joints and np.all(value == value[0])):
            return np.full(n_joints, value[0])
        return value
    if given is not None:
        sources[key] = 'given'
        return np.radians(per_joint(given))
    recorded = params.get(f'reference_{key}')
    if recorded is not None:
        sources[key] = 'recorded parameters'
        return np.asarray(recorded, dtype=float)
    sources[key] = "the scenario's default"
    notes.append(f'reference {key} not recorded: {what}')
    return np.radians(per_joint(default))


def _last_stretch(state):
    """The ticks after the last restart of t (a reset), and how many restarts there were."""
    t = state['t'][:, 0]
    restarts = np.flatnonzero(np.diff(t) < 0)
    if not restarts.size:
        return state, 0
    first = restarts[-1] + 1
    return {k: v[first:] for k, v in state.items()}, int(restarts.size)


def _counters(last):
    """The simulator's lockstep status values as numbers (None if there were none)."""
    if last is None:
        return None
    out = {}
    for key, value in last.items():
        try:
            number = float(value)
        except ValueError:
            out[key] = value
            continue
        out[key] = int(number) if number.is_integer() and 'per' not in key else number
    return out


def timing_statistics(series, dt):
    """Tick timing of a run from the ``period`` and ``late_ticks`` rows of its states.

    Parameters
    ----------
    series : mapping
        ``period`` (m,) [s]: wall time since the previous tick (0 on the first);
        ``late_ticks`` (m,), optional.
    dt : float
        Nominal period [s].

    Returns
    -------
    dict
        ``ticks``; ``wall_s`` (sum of the periods), ``achieved_rate_hz`` (ticks per second
        of wall time); ``period_p50_ms``, ``period_p99_ms``, ``period_max_ms``;
        ``jitter_p50_ms``, ``jitter_p99_ms``, ``jitter_max_ms`` (``|period - dt|``);
        ``late_ticks`` (periods over dt + 0.5 ms, counted here) and ``late_ticks_reported``
        (the node's own counter at the end, if recorded).
    """
    period = np.asarray(series['period'], dtype=float).reshape(-1)
    ticks = int(period.size)
    used = period[1:] if ticks > 1 else period[:0]
    wall = float(np.sum(used))
    out = {'ticks': ticks, 'wall_s': wall,
           'achieved_rate_hz': (used.size / wall) if wall > 0 else None}
    if used.size:
        jitter = np.abs(used - dt)
        for name, values in (('period', used), ('jitter', jitter)):
            p50, p99 = np.percentile(values, [50, 99])
            out[f'{name}_p50_ms'] = float(p50 * 1e3)
            out[f'{name}_p99_ms'] = float(p99 * 1e3)
            out[f'{name}_max_ms'] = float(np.max(values) * 1e3)
    out['late_ticks'] = int(np.sum(used - dt > LATE_THRESHOLD_S))
    late = series.get('late_ticks')
    out['late_ticks_reported'] = None if late is None or not len(late) else int(
        np.asarray(late).reshape(-1)[-1])
    return out


def _first(value):
    if isinstance(value, (list, tuple)):
        return float(value[0]) if value else None
    return None if value is None else float(value)


def _pair_deg(value):
    if not isinstance(value, (list, tuple)) or not value:
        return None
    return [math.degrees(float(v)) for v in value]


def run_from_bag(path, controller=None, period_s=None, payload_kg=None, scenario=None,
                 namespace=None, name=None, amplitude_deg=None, offset_deg=None):
    """Read one recorded run into a :class:`RunRecord`.

    From the controller's ``controller/state`` if the bag has it; else from the standard
    topics, ``joint_states`` with ``joint_commands`` (or ``controller/commands``): q from the
    samples, tau from the commands, and the reference qd computed from the run's definition,
    ``offset + amplitude sin(2 pi t / period)`` per joint at the controller's own reference
    times, ``t = k dt`` with ``k`` the whole control periods since the first answered
    sample's stamp (what the controller does with ``trigger: state``).

    Parameters
    ----------
    path : str or Path
        The bag directory.
    controller : {'aitsm', 'itsm'}, optional
        Replaces the recorded ``controller_type``.
    period_s : float, optional
        Replaces the recorded ``reference_period`` (joint 1's) [s]; from the standard
        topics, the period of both joints.
    payload_kg : float, optional
        Replaces the simulator's recorded ``payload_kg`` (default 0 if not recorded).
    scenario : str, optional
        Default ``'two'`` with a payload, else ``'one'``.
    namespace : str, optional
        The controller's namespace, if the bag holds several.
    name : str, optional
        Default ``<scenario>_<controller>_T<period>``.
    amplitude_deg, offset_deg : float or (n,) sequence, optional
        From the standard topics only: replace the recorded ``reference_amplitude`` and
        ``reference_offset`` [deg] (defaults, if neither: the scenarios' 30 deg and 0).

    Returns
    -------
    RunRecord
        ``meta`` also holds ``bag``, ``namespace``, ``sources`` (where each of controller,
        period and payload came from, and from the standard topics ``topics``, amplitude
        and offset), ``notes`` (list of str), ``timing`` (see :func:`timing_statistics`;
        None from the standard topics, which carry no loop timing) and, if recorded,
        ``lockstep`` (the simulator's counters). ``series``: t, q, qd, tau, and from
        ``controller/state`` theta, k_hat, rho3_hat, s (as recorded).

    Raises
    ------
    BagRunError
        A required topic or value is missing; the message names it.
    bag_io.BagError
        The bag cannot be read.
    """
    path = Path(path)
    notes = []
    sources = {}
    with bag_io.open_bag(path) as bag:
        topics = bag.topics
        standard = None
        try:
            ns = find_namespace(topics, namespace, str(path))
        except BagRunError as exc:
            if 'several controllers' in str(exc):
                raise
            standard = standard_topics(topics, namespace, str(path))
            if standard is None:
                raise
            ns = standard[0]
        diag_topic = ns + 'diagnostics'
        diag_topic = diag_topic if diag_topic in topics else None
        nodes = (ns + 'controller', ns + 'simulator')
        if standard is None:
            state_topic = ns + STATE_SUFFIX
            if topics[state_topic].msgtype != STATE_TYPE:
                raise BagRunError(f'{path}: {state_topic} is {topics[state_topic].msgtype}, '
                                  f'expected {STATE_TYPE}')
            try:
                state, (fields, joints), lockstep, recorded = _scan(
                    bag, state_topic, diag_topic, nodes)
            except ValueError as exc:
                raise BagRunError(f'{path}: {state_topic}: {exc}') from None
        else:
            samples, commands, lockstep, recorded = _scan_standard(bag, standard, diag_topic,
                                                                   nodes)
            sources['topics'] = f'{standard[1]}, {standard[2]}'
    params, params_source = _node_parameters(recorded[ns + 'controller'], path,
                                             ns + 'controller')
    sim_params, sim_source = _node_parameters(recorded[ns + 'simulator'], path,
                                              ns + 'simulator')
    controller, period_s = _law_and_period(params, params_source, controller, period_s, ns,
                                           path, sources, notes)
    if standard is None:
        missing = [f for f in ('t', 'q', 'qd', 'tau') if f not in fields]
        if missing:
            raise BagRunError(f'{path}: {state_topic} lacks the field(s) {", ".join(missing)}')
        state, restarts = _last_stretch(state)
        if restarts:
            notes.append(f't restarts {restarts} time(s) (controller/reset, or the '
                         'joint_states watchdog restarting the law): the run is the stretch '
                         'after the last restart')
        rate = params.get('rate_hz')
        t_all = state['t'][:, 0]
        if rate:
            dt = 1.0 / float(rate)
        elif t_all.size > 1:
            dt = float(np.median(np.diff(t_all)))
        else:
            dt = 0.0
    else:
        restarts = 0
        state, joints, dt = _standard_state(params, samples, commands, standard, period_s,
                                            amplitude_deg, offset_deg, path, sources, notes)
        t_all = state['t'][:, 0]
        fields = tuple(state)

    if payload_kg is None:
        payload_kg = sim_params.get('payload_kg')
        if payload_kg is None:
            payload_kg = 0.0
            sources['payload_kg'] = 'not recorded, assumed 0'
            notes.append(f'payload not recorded (no parameters of {ns}simulator): assumed '
                         '0 kg; give it with --payload')
        else:
            sources['payload_kg'] = sim_source
    else:
        sources['payload_kg'] = 'given'
    payload_kg = float(payload_kg)

    n_periods = int(math.floor((t_all[-1] + dt) / period_s + 1e-6)) if t_all.size else 0
    if n_periods < 1:
        again = (f' after the last of {restarts} restarts of t (controller/reset, or the '
                 'joint_states watchdog restarting the law)' if restarts else '')
        raise BagRunError(
            f'{path}: the run lasts {t_all[-1] + dt:.3f} s{again}, less than one period '
            f'T = {period_s:g} s: nothing to score')
    keep = t_all < n_periods * period_s - 0.5 * dt
    if n_periods < 2:
        notes.append('shorter than two periods: scored over the first period, start-up '
                     'transient included')
    series = {'t': t_all[keep]}
    for key in _SERIES:
        if key in state:
            series[key] = state[key][keep]
    timing_rows = {key: state[key][keep][:, 0] for key in _TIMING if key in state}

    if scenario is None:
        scenario = 'two' if payload_kg > 0 else 'one'
    limit = params.get('effort_limit')
    amplitude = state.get('amplitude_rad', params.get('reference_amplitude'))
    offset = state.get('offset_rad', params.get('reference_offset'))
    meta = {
        'controller': controller,
        'scenario': scenario,
        'period_s': period_s,
        'payload_kg': payload_kg,
        'amplitude_deg': _pair_deg(None if amplitude is None else list(amplitude)),
        'offset_deg': _pair_deg(None if offset is None else list(offset)),
        'n_periods': n_periods,
        'duration_s': n_periods * period_s,
        'window_s': [(n_periods - 1) * period_s, n_periods * period_s],
        'dt': dt,
        'joint_names': list(joints),
        'effort_limit': None if limit is None else [float(v) for v in limit],
        'source': 'bag',
        'bag': str(path),
        'namespace': ns,
        'sources': sources,
        'notes': notes,
        'timing': timing_statistics(timing_rows, dt) if 'period' in timing_rows else None,
        'lockstep': lockstep,
    }
    meta['name'] = name or f'{scenario}_{controller}_T{period_s:g}'
    if meta['timing'] is not None:
        meta['wall_time_s'] = meta['timing']['wall_s']
    return RunRecord(meta, series)


def _law_and_period(params, params_source, controller, period_s, ns, path, sources, notes):
    """The law and the period T [s]: given, else recorded; BagRunError if neither."""
    if controller is None:
        controller = params.get('controller_type')
        if controller is None:
            raise BagRunError(
                f'{path}: cannot tell the controller type: no recorded parameters of '
                f"{ns}controller (record with the package's recorder, or record "
                '/parameter_events from before the controller starts, or save '
                f'"ros2 param dump {ns}controller" as controller_parameters.yaml in the '
                'bag directory), or give it with --controller')
        sources['controller'] = params_source
    else:
        sources['controller'] = 'given'
    if period_s is None:
        period_s = _first(params.get('reference_period'))
        if period_s is None:
            raise BagRunError(
                f'{path}: cannot tell the reference period: no recorded reference_period '
                f'of {ns}controller; give it with --period')
        sources['period_s'] = params_source
        periods = params.get('reference_period')
        if len(set(periods)) > 1:
            notes.append(f'reference_period differs per joint ({periods}); T = {period_s:g}'
                         ' s (joint 1) sets the metric window')
    else:
        sources['period_s'] = 'given'
    period_s = float(period_s)
    if not (math.isfinite(period_s) and period_s > 0):
        raise BagRunError(f'{path}: period {period_s!r} s: must be > 0')
    return controller, period_s


def _standard_state(params, samples, commands, topics, period_s, amplitude_deg, offset_deg,
                    path, sources, notes):
    """The series of a run from its standard topics (see :func:`run_from_bag`).

    Returns
    -------
    state : dict of str to ndarray
        ``t`` (m, 1), ``q``, ``qd``, ``tau`` (m, n); ``amplitude_rad``, ``offset_rad`` (n,).
    joints : tuple of str
    dt : float
    """
    reference = params.get('reference')
    if reference is not None and reference != 'sinusoid':
        raise BagRunError(
            f'{path}: the controller followed reference {reference!r}, not the sinusoid: its '
            f'qd is only in controller/state, which the bag does not have')
    joints = tuple(params.get('joint_names') or samples[0][1])
    stamps, q, tau = _standard_series(samples, commands, topics[3], joints, topics, path,
                                      notes)
    rate = params.get('rate_hz')
    if rate:
        dt = 1.0 / float(rate)
    else:
        if stamps.size < 2:
            raise BagRunError(f'{path}: one answered sample; the control rate cannot be told')
        step = float(np.median(np.diff(stamps)))
        rate = 1e9 / step
        dt = 1.0 / round(rate) if abs(rate - round(rate)) < 1e-6 * rate else step * 1e-9
        sources['rate_hz'] = 'the stamps'
    dt_ns = round(dt * 1e9)
    # The controller's reference time (trigger: state): whole periods since its first sample.
    t = ((stamps - stamps[0] + dt_ns // 2) // dt_ns) * dt
    if params.get('reference_period') is not None and sources['period_s'] != 'given':
        periods = np.asarray(params['reference_period'], dtype=float)
    else:
        periods = np.full(len(joints), period_s)
    amplitude = _reference_pair(params, 'amplitude', amplitude_deg, DEFAULT_AMPLITUDE_DEG,
                                sources, notes, "30 deg per joint assumed (the scenarios'); "
                                'give it with --amplitude', len(joints))
    offset = _reference_pair(params, 'offset', offset_deg, (0.0, 0.0), sources, notes,
                             '0 assumed; give it with --offset', len(joints))
    if amplitude.shape != (len(joints),) or offset.shape != (len(joints),):
        raise BagRunError(f'{path}: reference amplitude {amplitude.tolist()} and offset '
                          f'{offset.tolist()} [rad]: expected one per joint of {list(joints)}')
    qd = SinusoidReference(amplitude, periods, offset).sample(t)[0]
    notes.append("from joint_states and the commands: qd computed from the run's reference "
                 'parameters; no loop timing, adaptive gains or reset of the law in these '
                 'topics')
    return ({'t': t[:, None], 'q': q, 'qd': qd, 'tau': tau, 'amplitude_rad': amplitude,
             'offset_rad': offset}, joints, dt)
