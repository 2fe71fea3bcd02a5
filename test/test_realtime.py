"""The real-time settings of the spinning thread (``aitsm_control.control.realtime``).

Nothing here is mocked. Scheduling policy and CPU affinity are per thread, so each
function that changes them runs on a thread of its own that ends afterwards (the test
process keeps its policy and cores); memory locking is per process and runs in a
subprocess. The refusals are real: an invalid priority and a core that does not exist are
refused by the OS or by the module, and a subprocess that drops to an unprivileged user
(``os.setuid``, when the tests run as root) with ``RLIMIT_RTPRIO`` and ``RLIMIT_MEMLOCK``
of 0 gets EPERM from the kernel. The node tests are in ``test_controller_node.py`` and
``test_simulator_node.py``; the start-up refusals in ``test_timing.py``.
"""

import json
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from rclpy.parameter import Parameter

from aitsm_control.control import realtime
from aitsm_control.core.schema import INTEGERS, ParamSpec, markdown_table
from aitsm_control.ros import parameters as ros_params

REPO = Path(__file__).resolve().parents[1]
NOBODY = 65534


def on_a_thread(fn, *args):
    """``fn(*args)`` on a new thread, with that thread's policy and cores afterwards."""
    out = {}

    def run():
        out['result'] = fn(*args)
        out['policy'] = os.sched_getscheduler(0)
        out['priority'] = os.sched_getparam(0).sched_priority
        out['cores'] = os.sched_getaffinity(0)

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return out


def fifo_allowed(priority=10):
    """Whether this process may run a thread at SCHED_FIFO ``priority`` (tried on one)."""
    return on_a_thread(realtime.configure_sched_fifo, priority)['result'].status == \
        realtime.APPLIED


def run_python(code):
    """Run ``code`` in a new interpreter with this source tree first on the path; returns
    the JSON of its last line of output."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO),
                                                       os.environ.get('PYTHONPATH', '')]))
    out = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------- thread_priority
def test_priority_zero_leaves_the_scheduler_alone():
    before = os.sched_getscheduler(0)
    got = on_a_thread(realtime.configure_sched_fifo, 0)
    assert got['result'].status == realtime.UNCHANGED
    assert got['result'].detail == realtime.thread_policy()
    assert got['policy'] == before


@pytest.mark.skipif(not fifo_allowed(), reason='this process may not use SCHED_FIFO')
def test_sched_fifo_on_the_calling_thread_only():
    got = on_a_thread(realtime.configure_sched_fifo, 10)
    assert got['result'].status == realtime.APPLIED, got['result']
    assert got['result'].detail == 'SCHED_FIFO 10'
    assert got['result'].value() == 'SCHED_FIFO 10'
    assert (got['policy'], got['priority']) == (os.SCHED_FIFO, 10)
    # The thread that asked, not the process: this one is as it was.
    assert os.sched_getscheduler(0) != os.SCHED_FIFO


@pytest.mark.parametrize('priority', [100, -1])
def test_an_invalid_priority_is_refused_by_the_os_with_the_range(priority):
    before = os.sched_getscheduler(0)
    got = on_a_thread(realtime.configure_sched_fifo, priority)
    outcome = got['result']
    assert outcome.refused
    assert outcome.detail == (f'sched_setscheduler(SCHED_FIFO, {priority}): invalid priority '
                              '(SCHED_FIFO priorities are 1 to 99)')
    assert outcome.value().startswith('refused: sched_setscheduler')
    assert outcome.fix == ''   # no limit to raise: the value is wrong
    assert got['policy'] == before


# ---------------------------------------------------------------------- cpu_affinity
def test_an_empty_core_list_leaves_the_cores_alone():
    got = on_a_thread(realtime.set_cpu_affinity, [])
    assert got['result'].status == realtime.UNCHANGED
    assert got['result'].detail == str(sorted(os.sched_getaffinity(0)))
    assert got['cores'] == os.sched_getaffinity(0)


def test_pins_the_calling_thread_only():
    allowed = sorted(os.sched_getaffinity(0))
    core = allowed[-1]
    got = on_a_thread(realtime.set_cpu_affinity, [core])
    assert got['result'].status == realtime.APPLIED, got['result']
    assert got['result'].detail == f'[{core}]'
    assert got['cores'] == {core}
    assert sorted(os.sched_getaffinity(0)) == allowed


def test_a_core_that_does_not_exist_is_refused_with_the_cores_there_are():
    allowed = sorted(os.sched_getaffinity(0))
    missing = os.cpu_count() + 3
    got = on_a_thread(realtime.set_cpu_affinity, [allowed[0], missing])
    outcome = got['result']
    assert outcome.refused
    assert outcome.detail.startswith(f'core(s) [{missing}] not among the cores this process '
                                     f'may run on {allowed}')
    assert got['cores'] == set(allowed)   # nothing half-applied


# ---------------------------------------------------------------------- lock_memory, apply
@pytest.mark.skipif(not realtime._capable(realtime._CAP_IPC_LOCK),
                    reason='this process may not lock its memory')
def test_lock_memory_and_apply_in_a_process():
    core = sorted(os.sched_getaffinity(0))[0]
    code = f"""
import json, logging, os
from aitsm_control.control import realtime

class Lines(logging.Handler):
    def __init__(self):
        super().__init__()
        self.lines = []
    def emit(self, record):
        self.lines.append((record.levelname, record.getMessage()))

def locked_kib():
    return next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmLck'))

before = locked_kib()
log = logging.getLogger('rt'); log.setLevel(logging.INFO); h = Lines(); log.addHandler(h)
out = realtime.apply(realtime.Settings(thread_priority=0, lock_memory=True,
                                       cpu_affinity=({core},)), log)
print(json.dumps(dict(before=before, after=locked_kib(), lines=h.lines,
                      outcomes=[[o.name, o.status, o.value()] for o in out],
                      cores=sorted(os.sched_getaffinity(0)))))
"""
    got = run_python(code)
    assert got['before'] == 0 and got['after'] > 0
    names = [o[0] for o in got['outcomes']]
    assert names == list(realtime.REALTIME_PARAM_NAMES)
    by_name = {o[0]: o for o in got['outcomes']}
    assert by_name['lock_memory'][1] == realtime.APPLIED
    assert by_name['lock_memory'][2] == f'locked, {got["after"] / 1024:.0f} MiB'
    assert by_name['cpu_affinity'][1:] == [realtime.APPLIED, f'[{core}]']
    assert by_name['thread_priority'][1] == realtime.UNCHANGED
    assert got['cores'] == [core]
    assert got['lines'] == [['INFO', 'real-time settings: ' + ', '.join(
        f'{o[0]} {o[2]}' for o in got['outcomes'])]]


REFUSALS = """
import json, logging, os, resource
from aitsm_control.control import realtime

class Lines(logging.Handler):
    def __init__(self):
        super().__init__()
        self.lines = []
    def emit(self, record):
        self.lines.append((record.levelname, record.getMessage()))

INF = resource.RLIM_INFINITY
rt_hard = resource.getrlimit(resource.RLIMIT_RTPRIO)[1]
lock_hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)[1]
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, rt_hard))   # soft limits of 0: refused
resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, lock_hard))
if os.geteuid() == 0:   # drop to an unprivileged user: no capabilities left
    os.setgroups([])
    os.setgid(NOBODY)
    os.setuid(NOBODY)
uid = os.geteuid()
capable = realtime._capable(realtime._CAP_SYS_NICE) or realtime._capable(realtime._CAP_IPC_LOCK)
log = logging.getLogger('rt'); log.setLevel(logging.INFO); h = Lines(); log.addHandler(h)
out = realtime.apply(realtime.Settings(thread_priority=10, lock_memory=True, cpu_affinity=()),
                     log)
refused = {o.name: [o.status, o.detail, o.fix, o.warning()] for o in out}
policy = realtime.thread_policy()
# The fix named is the one that works: an rtprio limit of 20 allows priority 10, not 30
# (where the hard limit lets the soft one be raised to 20).
above = within = small = None
if rt_hard == INF or rt_hard >= 20:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (20, 20))
    above = realtime.configure_sched_fifo(30)
    within = realtime.configure_sched_fifo(10)
    above, within = [above.status, above.detail], [within.status, within.detail]
# A memlock limit below the process's size: ENOMEM, named with both numbers.
if lock_hard == INF or lock_hard >= 8 << 20:
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (8 << 20, 8 << 20))
    small = realtime.lock_memory()
    small = [small.status, small.detail]
print(json.dumps(dict(uid=uid, capable=capable, refused=refused, policy=policy,
                      lines=h.lines, above=above, within=within, small=small)))
""".replace('NOBODY', str(NOBODY))


def test_refusals_by_the_os_name_the_fix_and_are_not_errors():
    got = run_python(REFUSALS)
    if got['capable']:
        pytest.skip('the unprivileged subprocess kept CAP_SYS_NICE or CAP_IPC_LOCK')
    assert got['uid'] != 0
    status, detail, fix, warning = got['refused']['thread_priority']
    assert status == realtime.REFUSED
    assert detail == ('sched_setscheduler(SCHED_FIFO, 10): Operation not permitted (rtprio '
                      'limit 0, no CAP_SYS_NICE)')
    assert '/etc/security/limits.conf' in fix and 'rtprio' in fix
    assert '--cap-add=sys_nice --ulimit rtprio=99' in fix
    assert warning == (f'thread_priority 10 refused: {detail}; running on without it. To '
                       f'allow it: {fix} (docs/performance.md)')
    assert got['policy'] == 'SCHED_OTHER'
    status, detail, fix, warning = got['refused']['lock_memory']
    assert status == realtime.REFUSED
    assert detail.startswith('mlockall(MCL_CURRENT | MCL_FUTURE): Operation not permitted '
                             '(memlock limit 0 MiB, process size ')
    assert 'memlock unlimited' in fix and '--ulimit memlock=-1' in fix
    assert got['refused']['cpu_affinity'][0] == realtime.UNCHANGED
    # Logged: the info line of what is in force, then one warning per refusal.
    levels = [level for level, _ in got['lines']]
    assert levels == ['INFO', 'WARNING', 'WARNING']
    assert got['lines'][1][1] == got['refused']['thread_priority'][3]
    assert got['lines'][2][1] == got['refused']['lock_memory'][3]
    if got['within'] is not None:   # the hard rtprio limit allowed a soft one of 20
        assert got['above'] == [realtime.REFUSED, 'sched_setscheduler(SCHED_FIFO, 30): '
                                'Operation not permitted (rtprio limit 20, no CAP_SYS_NICE)']
        assert got['within'] == [realtime.APPLIED, 'SCHED_FIFO 10']
    if got['small'] is not None:
        assert got['small'][0] == realtime.REFUSED
        assert got['small'][1].startswith('mlockall(MCL_CURRENT | MCL_FUTURE): Cannot '
                                          'allocate memory (memlock limit 8 MiB, process '
                                          'size ')


# ---------------------------------------------------------------------- the parameters
GOOD = {'thread_priority': 0, 'lock_memory': False, 'cpu_affinity': []}


def test_parse_settings_takes_one_core_or_a_list():
    core = sorted(os.sched_getaffinity(0))[0]
    assert realtime.parse_settings(GOOD) == realtime.Settings(0, False, ())
    assert realtime.parse_settings({**GOOD, 'cpu_affinity': core}).cpu_affinity == (core,)
    assert realtime.parse_settings({**GOOD, 'thread_priority': 99, 'lock_memory': True,
                                    'cpu_affinity': [core]}) == \
        realtime.Settings(99, True, (core,))


@pytest.mark.parametrize('change, message', [
    ({'thread_priority': 100}, "parameter 'thread_priority' = 100 is out of range: must be in "
     '[0, 99] [-]'),
    ({'thread_priority': -1}, "parameter 'thread_priority' = -1 is out of range: must be in "
     '[0, 99] [-]'),
    ({'thread_priority': 1.5}, "parameter 'thread_priority' = 1.5: expected an integer in "
     '[0, 99] [-]'),
    ({'lock_memory': 1}, "parameter 'lock_memory' = 1: expected true or false"),
    ({'cpu_affinity': [-1]}, "parameter 'cpu_affinity' = [-1] is out of range: each value "
     'must be >= 0 [-]'),
    ({'cpu_affinity': 'x'}, "parameter 'cpu_affinity' = 'x': expected an integer or a list of "
     'integers, each >= 0 [-]'),
])
def test_parse_settings_refuses_what_cannot_work(change, message):
    with pytest.raises(ValueError) as info:
        realtime.parse_settings({**GOOD, **change})
    assert str(info.value) == message


def test_a_core_this_process_may_not_use_is_a_parameter_error():
    allowed = sorted(os.sched_getaffinity(0))
    missing = max(os.cpu_count(), max(allowed) + 1)
    with pytest.raises(ValueError) as info:
        realtime.parse_settings({**GOOD, 'cpu_affinity': [allowed[0], missing]})
    assert str(info.value).startswith(
        f"parameter 'cpu_affinity' = [{allowed[0]}, {missing}] is out of range: core(s) "
        f'[{missing}] not among the cores this process may run on {allowed}')


def test_descriptors_of_the_three_parameters():
    d = {s.name: ros_params.descriptor(s) for s in realtime.REALTIME_PARAMS}
    assert all(x.read_only for x in d.values())
    assert d['thread_priority'].type == Parameter.Type.INTEGER.value
    (rng,) = d['thread_priority'].integer_range
    assert (rng.from_value, rng.to_value, rng.step) == (0, 99, 1)
    assert 'default 0 (ros2_control_node: 50' in d['thread_priority'].description
    assert d['lock_memory'].type == Parameter.Type.BOOL.value
    assert 'mlockall(MCL_CURRENT | MCL_FUTURE)' in d['lock_memory'].description
    assert d['cpu_affinity'].type == Parameter.Type.INTEGER_ARRAY.value
    assert d['cpu_affinity'].additional_constraints == (
        'a list of integers, each in >= 0; cores this process may run on '
        '(os.sched_getaffinity); read-only')


def test_the_integer_list_kind():
    spec = ParamSpec('cores', INTEGERS, '-', 'Cores.', lower=0.0, upper=7.0, default=[])
    assert spec.parse(3) == (3,)
    assert spec.parse([0, 2.0]) == (0, 2)
    assert spec.parse([]) == ()
    assert spec.default_value() == []
    with pytest.raises(ValueError, match=r"'cores' = \[8\] is out of range: each value must "
                                         r'be in \[0, 7\]'):
        spec.parse([8])
    with pytest.raises(ValueError, match='expected an integer or a list of integers'):
        spec.parse([1, True])
    assert spec.range_cell() == '[0, 7] each'
    assert '| `cores` | - | [] | [0, 7] each | yes | Cores. |' in markdown_table([spec])


def test_declared_on_a_node_one_core_means_a_list_of_one(domain):
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    nodes = []
    try:
        def declare(**overrides):
            node = Node('rt', context=ctx, parameter_overrides=[
                Parameter(k, value=v) for k, v in overrides.items()])
            nodes.append(node)
            return ros_params.declare_parameters(node, realtime.REALTIME_PARAMS)

        assert declare() == {**GOOD, 'thread_priority': realtime.DEFAULT_THREAD_PRIORITY}
        # The empty list is a value (rclpy cannot declare one), read-only like the others:
        # the parameter services answer for every parameter.
        node = nodes[-1]
        assert node.get_parameter('cpu_affinity').type_ == Parameter.Type.INTEGER_ARRAY
        assert list(node.get_parameter('cpu_affinity').value) == []
        assert all(node.describe_parameter(n).read_only for n in realtime.REALTIME_PARAM_NAMES)
        (refused,) = node.set_parameters([Parameter('cpu_affinity', value=[0])])
        assert not refused.successful and 'read-only' in refused.reason
        assert declare(cpu_affinity=1)['cpu_affinity'] == [1]
        assert nodes[-1].describe_parameter('cpu_affinity').read_only
        assert declare(cpu_affinity=[0, 1], thread_priority=50) == {
            'thread_priority': 50, 'lock_memory': False, 'cpu_affinity': [0, 1]}
        # Outside the descriptor's integer range: worded as the schema words it.
        with pytest.raises(ValueError) as info:
            declare(thread_priority=100)
        assert str(info.value) == ("parameter 'thread_priority' = 100 is out of range: must "
                                   'be in [0, 99] [-]')
        with pytest.raises(ValueError, match="parameter 'cpu_affinity': .*integer array"):
            declare(cpu_affinity='0')
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# ---------------------------------------------------------------------- diagnostics
def test_loop_timing_reports_what_was_applied_and_warns_of_a_refusal():
    from diagnostic_msgs.msg import DiagnosticStatus
    from loop_rig import LoopRig

    from aitsm_control.nodes.controller_diagnostics import timing_status

    rig = LoopRig()
    rig.run(50)
    rig.now += 0.0032
    rig.feed()
    rig.tick(period=0.0032)       # 3.2 ms: two whole periods without a tick
    rig.run(50)
    applied = (realtime.Outcome('thread_priority', 10, realtime.APPLIED, 'SCHED_FIFO 10'),
               realtime.Outcome('lock_memory', False, realtime.UNCHANGED, 'not locked'),
               realtime.Outcome('cpu_affinity', (0,), realtime.APPLIED, '[0]'))
    status = timing_status(rig.loop, 'controller', '/controller', 'events', applied)
    values = {kv.key: kv.value for kv in status.values}
    assert values['thread_priority_applied'] == 'SCHED_FIFO 10'
    assert values['lock_memory_applied'] == 'unchanged: not locked'
    assert values['cpu_affinity_applied'] == '[0]'
    assert values['missed_ticks'] == '2' and values['missed_ticks_total'] == '2'
    assert 'refused' not in status.message
    refused = applied[:1] + (realtime.Outcome('lock_memory', True, realtime.REFUSED,
                                              'mlockall(...): Operation not permitted'),) + \
        applied[2:]
    with_refusal = timing_status(rig.loop, 'controller', '/controller', 'events', refused)
    values = {kv.key: kv.value for kv in with_refusal.values}
    assert values['lock_memory_applied'] == 'refused: mlockall(...): Operation not permitted'
    assert with_refusal.message == (f'{status.message}; real-time settings refused by the OS: '
                                    'lock_memory')
    assert with_refusal.level == DiagnosticStatus.WARN
    # On time, a refusal alone makes it a warning.
    rig = LoopRig()
    rig.run(200)
    on_time = timing_status(rig.loop, 'controller', '/controller', 'events', applied)
    assert (on_time.level, on_time.message) == (DiagnosticStatus.OK, 'on time')
    refused_only = timing_status(rig.loop, 'controller', '/controller', 'events', refused)
    assert refused_only.level == DiagnosticStatus.WARN
    assert refused_only.message == 'real-time settings refused by the OS: lock_memory'


def test_the_module_imports_no_rclpy():
    code = ('import sys, json\nimport aitsm_control.control.realtime\n'
            "print(json.dumps('rclpy' in sys.modules))")
    assert run_python(code) is False


def test_logging_goes_through_any_logger_with_info_and_warning(caplog):
    caplog.set_level(logging.INFO, logger='rt-test')
    out = on_a_thread(realtime.apply, realtime.Settings(100, False, ()),
                      logging.getLogger('rt-test'))['result']
    assert [o.status for o in out] == [realtime.REFUSED, realtime.UNCHANGED, realtime.UNCHANGED]
    assert [r.levelname for r in caplog.records] == ['INFO', 'WARNING']
    assert caplog.records[1].getMessage() == out[0].warning()
