"""Loop timing: the statistics module, the late-tick policy, ``diagnostics`` and the executor.

The first part is ROS-free: percentiles and late / missed counting checked against values
worked out by hand, :class:`~aitsm_control.control.timing.TickStats`, and the policy for ticks that
come late (the law keeps the nominal period and steps on the newest sample; samples it
missed are counted, ``docs/performance.md``). The process tests
(``@pytest.mark.slow``) run the simulator and the controller in a random ROS_DOMAIN_ID and
namespace of their own and listen to ``diagnostics``; nothing here measures speed (that is
``bench/realtime_loop.py``).
"""

import importlib.util
import math
import os
import random
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray

from aitsm_control.control import timing
from aitsm_control.core import load_params_file, make_controller
from aitsm_control.core.functions import sig
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
DT = 1e-3
STOP_S = 15.0  # SIGINT, then SIGKILL after this [s]


# ============================================================ statistics
class TestPercentile:
    def test_hand_computed(self):
        # h = (m - 1) p / 100; x[i] + (h - i)(x[i+1] - x[i])
        assert timing.percentile([1.0, 2.0, 3.0, 4.0], 50) == pytest.approx(2.5)
        assert timing.percentile([4.0, 1.0, 3.0, 2.0], 25) == pytest.approx(1.75)
        assert timing.percentile([10.0, 20.0], 90) == pytest.approx(19.0)
        assert timing.percentile(range(101), 99) == pytest.approx(99.0)
        assert timing.percentile(range(1001), 99.9) == pytest.approx(999.0)
        assert timing.percentile([3.0, 7.0], 0) == 3.0
        assert timing.percentile([3.0, 7.0], 100) == 7.0
        assert timing.percentile([5.0], 99) == 5.0

    def test_empty_and_out_of_range(self):
        assert math.isnan(timing.percentile([], 50))
        with pytest.raises(ValueError, match='outside'):
            timing.percentile([1.0], 101)


def test_missed_ticks():
    assert [timing.missed_ticks(p * DT, DT) for p in (0.4, 1.0, 1.49, 1.6, 2.4, 3.2)] == \
        [0, 0, 0, 1, 1, 2]


def test_missed_samples_from_stamps():
    ms = 1_000_000
    assert timing.missed_samples(2 * ms, 1 * ms, ms) == 0           # the next sample
    assert timing.missed_samples(4 * ms, 1 * ms, ms) == 2           # two in between
    assert timing.missed_samples(3 * ms + 400_000, 1 * ms, ms) == 1  # rounds to 2 periods
    assert timing.missed_samples(3 * ms, 1 * ms, ms, steps=2) == 0  # a stale tick filled one
    assert timing.missed_samples(1 * ms, 1 * ms, ms) == 0           # the same sample
    assert timing.missed_samples(1 * ms, 2 * ms, ms) == 0           # went back
    assert timing.missed_samples(5 * ms, 0, ms) == 0                # no previous sample
    assert timing.missed_samples(0, 0, ms) == 0                     # a driver without stamps


def test_summarize_hand_computed():
    periods = np.array([1.0, 1.0, 1.6, 0.9, 3.2]) * 1e-3
    computes = np.array([10.0, 20.0, 30.0, 40.0]) * 1e-6
    s = timing.summarize(periods, computes, DT)
    # |period - 1 ms| = 0, 0, 0.6, 0.1, 2.2 ms: sorted 0, 0, 0.1, 0.6, 2.2
    assert s['ticks'] == 5
    assert s['rate_hz'] == pytest.approx(5 / 7.7e-3)
    assert s['jitter_p50_us'] == pytest.approx(100.0)
    assert s['jitter_p99_us'] == pytest.approx(600.0 + 0.96 * 1600.0)  # h = 3.96
    assert s['jitter_max_us'] == pytest.approx(2200.0)
    assert s['late_ticks'] == 2 and s['late_fraction'] == pytest.approx(0.4)
    assert s['missed_ticks'] == 3                                   # 1 (1.6 ms) + 2 (3.2 ms)
    assert s['period_max_us'] == pytest.approx(3200.0)
    assert s['compute_p50_us'] == pytest.approx(25.0)
    assert s['compute_p99_us'] == pytest.approx(30.0 + 0.97 * 10.0)  # h = 2.97
    assert s['compute_max_us'] == pytest.approx(40.0)


def test_summarize_empty_is_nan():
    s = timing.summarize([], [], DT)
    assert s['ticks'] == 0 and s['late_ticks'] == 0
    assert math.isnan(s['rate_hz']) and math.isnan(s['jitter_p99_us'])


class TestTickStats:
    def test_totals_and_late_counting(self):
        st = timing.TickStats(DT, window=4)
        late = [st.record(p * 1e-3, 5e-6, 20e-6) for p in (1.0, 1.4, 1.6, 0.4, 2.6, 1.0)]
        assert late == [False, False, True, False, True, False]
        assert (st.ticks, st.late_ticks, st.missed_ticks) == (6, 2, 3)  # 1.6 -> 1, 2.6 -> 2
        st.clear_totals()
        assert (st.ticks, st.late_ticks, st.missed_ticks) == (0, 0, 0)

    def test_window_keeps_the_last_ticks_oldest_first(self):
        st = timing.TickStats(DT, window=3)
        for i in range(2):
            st.record_period((1 + i) * 1e-3)
        np.testing.assert_allclose(st.window()[0], [1e-3, 2e-3])
        for i in range(2, 5):
            st.record_period((1 + i) * 1e-3)
            st.record_work(i * 1e-6, 2 * i * 1e-6)
        periods, computes, busy = st.window()
        np.testing.assert_allclose(periods, [3e-3, 4e-3, 5e-3])
        np.testing.assert_allclose(computes, [2e-6, 3e-6, 4e-6])
        np.testing.assert_allclose(busy, [4e-6, 6e-6, 8e-6])
        w = st.window_summary()
        assert w['ticks'] == 3 and w['total_ticks'] == 5
        assert w['late_ticks'] == 3 and w['total_late_ticks'] == 4   # 2, 3, 4, 5 ms are late
        assert w['busy_p50_us'] == pytest.approx(6.0)
        assert w['compute_p50_us'] == pytest.approx(3.0)

    def test_record_allocates_nothing(self):
        st = timing.TickStats(DT, window=8)
        ids = (id(st._periods._data), id(st._computes._data), id(st._busy._data))
        for _ in range(20):
            st.record(1e-3, 1e-6, 2e-6)
        assert ids == (id(st._periods._data), id(st._computes._data), id(st._busy._data))

    def test_refuses_bad_arguments(self):
        with pytest.raises(ValueError):
            timing.TickStats(0.0)
        with pytest.raises(ValueError):
            timing.TickStats(DT, window=0)


# ============================================================ the late-tick policy
def _law(kind='aitsm'):
    params = load_params_file(CONFIG / f'{kind}.yaml')
    params['velocity_cutoff_hz'] = 0.0      # filters off: exact differences
    params['acceleration_cutoff_hz'] = 0.0
    return make_controller(kind, params, DT)


def _ramp(k):
    """Both joints moving at 0.5 and -0.2 rad/s: a ramp sampled at tick k."""
    return np.array([0.1 + 0.5 * k * DT, -0.1 - 0.2 * k * DT])


ZERO = np.zeros(2)


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
@pytest.mark.parametrize('missed', [1, 2, 3, 7])
def test_a_bridged_gap_gives_true_differences(kind, missed):
    """After samples are missed, velocity and TDE acceleration are those of the true motion,
    as if every tick had run; without the bridge they spike."""
    full, bridged, raw = _law(kind), _law(kind), _law(kind)
    for law in (full, bridged, raw):
        law.reset(_ramp(0), [1.0, 2.0])
    gap_at = 10
    for k in range(gap_at):
        for law in (full, bridged, raw):
            law.step(_ramp(k), ZERO, ZERO, ZERO)
    held = bridged.diagnostics()['tau']
    for k in range(gap_at, gap_at + missed):
        full.step(_ramp(k), ZERO, ZERO, ZERO)
    k = gap_at + missed
    integral_before = bridged.diagnostics()['integral']
    bridged.bridge_gap(missed, _ramp(k), held)
    for law in (full, bridged, raw):
        law.step(_ramp(k), ZERO, ZERO, ZERO)
    f, b, r = full.diagnostics(), bridged.diagnostics(), raw.diagnostics()
    np.testing.assert_allclose(b['de'], f['de'], rtol=0, atol=1e-9)       # dq = true velocity
    np.testing.assert_allclose(b['ddq_delayed'], 0.0, atol=1e-6)           # a ramp: no accel
    np.testing.assert_allclose(f['ddq_delayed'], 0.0, atol=1e-6)
    assert np.all(np.abs(r['ddq_delayed']) > 10.0)                        # the unbridged spike
    np.testing.assert_allclose(np.abs(r['de']), (missed + 1) * np.array([0.5, 0.2]),
                               rtol=1e-9)                                 # dq (m+1) x too big
    if missed >= bridged.d:
        # tau[k-d] lies in the gap: the held torque; with ddq = 0, w_hat is exactly it
        np.testing.assert_allclose(b['w_hat'], held, rtol=1e-12)
    # The law keeps the nominal period: one dt of integration for the step, none for the gap
    gains = bridged.gains
    g = gains.alpha * sig(b['de'], gains.gamma1) + gains.beta * sig(b['e'], gains.gamma2)
    np.testing.assert_allclose(b['integral'] - integral_before, DT * g, rtol=1e-9, atol=1e-15)
    assert bridged.dt == DT


def test_bridge_does_nothing_without_a_gap_or_before_the_first_step():
    a, b = _law(), _law()
    for law in (a, b):
        law.reset(_ramp(0))
    b.bridge_gap(3, _ramp(4))           # before the first step after a reset: no history yet
    b.bridge_gap(0, _ramp(4))
    for k in range(5):
        a.step(_ramp(k), ZERO, ZERO, ZERO)
        b.step(_ramp(k), ZERO, ZERO, ZERO)
        b.bridge_gap(0, _ramp(k + 1))
    for name in ('tau', 'ddq_delayed', 'de', 'integral'):
        np.testing.assert_array_equal(a.diagnostics()[name], b.diagnostics()[name])


def test_holding_beats_bridging_when_ticks_are_missed():
    """The reason the node holds (docs/performance.md): with 2 % of ticks missed, bridging
    the gaps in the TDE history tracks several times worse than stepping on."""
    spec = importlib.util.spec_from_file_location('late_ticks', REPO / 'bench' / 'late_ticks.py')
    late_ticks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(late_ticks)
    hold = late_ticks.run('aitsm', 'hold', 0.02, period=20.0, seconds=8.0, seed=1)
    bridge = late_ticks.run('aitsm', 'bridge', 0.02, period=20.0, seconds=8.0, seed=1)
    clean = late_ticks.run('aitsm', 'hold', 0.0, period=20.0, seconds=8.0, seed=1)
    assert np.all(hold < 1.5 * clean + 0.1), (hold, clean)
    assert np.all(bridge > 3.0 * hold), (bridge, hold)


# ============================================================ processes

class DiagnosticsListener(BackgroundNode):
    """Collects ``diagnostics`` (arrival time, message) on a background thread."""

    def __init__(self, domain, namespace):
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        super().__init__('diag_listener', namespace, domain)
        self.messages = []
        self.node.create_subscription(
            DiagnosticArray, 'diagnostics',
            lambda m: self.messages.append((time.monotonic(), m)), 10)
        self.start()

    def timing(self):
        """(header stamp [s], {key: value}, level, message) of each 'loop timing' status."""
        out = []
        for _, msg in list(self.messages):
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            for s in msg.status:
                if s.name.endswith(': loop timing'):
                    out.append((stamp, {kv.key: kv.value for kv in s.values}, s.level,
                                s.message))
        return out


#: Keys of the 'loop timing' status, as docs/performance.md lists them.
TIMING_KEYS = ('rate_hz', 'nominal_rate_hz', 'window_ticks', 'jitter_p50_us', 'jitter_p99_us',
               'jitter_max_us', 'late_ticks', 'missed_ticks', 'late_ticks_total',
               'missed_ticks_total', 'compute_p50_us', 'compute_p99_us', 'tick_p50_us',
               'tick_p99_us', 'stale_ticks_total', 'samples_missed_total', 'ticks_total',
               'executor', 'thread_priority_applied', 'lock_memory_applied',
               'cpu_affinity_applied')


def test_docs_list_every_loop_timing_key():
    doc = (REPO / 'docs' / 'performance.md').read_text()
    table = doc[doc.index('`controller: loop timing`, `hardware_id`'):]
    for key in TIMING_KEYS:
        assert f'`{key}`' in table, key


@pytest.mark.slow
@pytest.mark.parametrize('executor, timer', [('events', 'loop'), ('single', 'ros')])
def test_diagnostics_at_1hz_with_either_executor_and_timer(tmp_path, executor, timer):
    """Both nodes spin on ``executor``; the controller's tick comes from ``timer``."""
    domain = domain_ids(1)[0]
    ns = f'/tm{random.SystemRandom().getrandbits(40):010x}'
    listener = DiagnosticsListener(domain, ns)
    arg = ('-p', f'executor:={executor}')
    procs = RunProcesses(ns, domain, tmp_path)
    procs.start('sim', 'aitsm_control.nodes.simulator',
                ['--params-file', str(CONFIG / 'simulator.yaml'), *arg])
    procs.start('ctl', 'aitsm_control.nodes.controller',
                ['--params-file', str(CONFIG / 'aitsm.yaml'), *arg, '-p', f'timer:={timer}'])
    try:
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline:
            running = [v for _, v, _, _ in listener.timing() if int(v['ticks_total']) > 0]
            if len(running) >= 5 or procs.dead():
                break
            time.sleep(0.1)
    finally:
        codes = (procs.stop('ctl', STOP_S), procs.stop('sim', STOP_S))
        listener.close()
    logs = {p.name: p.read_text(errors='replace') for p in tmp_path.glob('*.log')}
    assert codes == (0, 0), logs
    assert 'published zero effort' in logs['ctl.log']
    from diagnostic_msgs.msg import DiagnosticStatus

    timing_msgs = listener.timing()
    running = [(t, v, level) for t, v, level, _ in timing_msgs if int(v['ticks_total']) > 0]
    assert len(running) >= 5, logs
    for _, values, level, text in timing_msgs:
        assert set(TIMING_KEYS) <= set(values), sorted(values)
        assert values['executor'] == executor
        assert level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
        assert text
    # About 1 Hz, from the stamps (the publisher's clock; arrival times in this process
    # would add its own scheduling delays on a busy machine)
    gaps = np.diff([t for t, _, _, _ in timing_msgs])
    assert 0.7 < float(np.median(gaps)) < 1.3, gaps
    ticks = [int(v['ticks_total']) for _, v, _ in running]
    assert ticks == sorted(ticks) and ticks[-1] > ticks[0]   # the loop runs
    last = running[-1][1]
    assert float(last['rate_hz']) > 0.0       # a number; how fast is bench/, not a test
    assert float(last['nominal_rate_hz']) == 1000.0


@pytest.mark.slow
@pytest.mark.parametrize('module, params, arg, phrase', [
    ('aitsm_control.nodes.controller', 'aitsm.yaml', 'executor:=multi', 'events, single'),
    ('aitsm_control.nodes.simulator', 'simulator.yaml', 'executor:=multi', 'events, single'),
    ('aitsm_control.nodes.controller', 'aitsm.yaml', 'timer:=fast', 'loop, ros'),
    ('aitsm_control.nodes.controller', 'aitsm.yaml', 'loop_spin_us:=1000.0', 'loop_spin_us'),
    ('aitsm_control.nodes.simulator', 'simulator.yaml', 'thread_priority:=100',
     'must be in [0, 99]'),
    ('aitsm_control.nodes.simulator', 'simulator.yaml', 'cpu_affinity:=[4096]',
     'core(s) [4096] not among the cores this process may run on'),
])
def test_bad_loop_parameters_are_refused(tmp_path, module, params, arg, phrase):
    procs = RunProcesses('/tm_bad', domain_ids(1)[0], tmp_path)
    proc = procs.start('x', module, ['--params-file', str(CONFIG / params), '-p', arg])
    try:
        proc.popen.wait(60.0)
    finally:
        code = procs.stop('x', STOP_S)
    text = (tmp_path / 'x.log').read_text(errors='replace')
    assert code == 1, text
    assert arg.split(':=')[0] in text and phrase in text, text


# ============================================================ the deadline loop (timer: loop)
class _FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _run_deadlines(durations, event_every=None, n=8, spin=0.0, timeouts=None):
    """spin_with_deadlines on a fake clock: callbacks take durations[i] s; returns the
    times the callbacks started at."""
    from aitsm_control.ros import spinning

    clock = _FakeClock()
    starts = []
    stop = SimpleNamespace(requested=False)

    class Executor:
        def spin_once(self, timeout_sec):
            if timeouts is not None:
                timeouts.append(timeout_sec)
            # an event (e.g. a JointState) every event_every s, else the wait times out;
            # a poll (timeout 0) costs 10 us
            step = timeout_sec if event_every is None else min(timeout_sec, event_every)
            clock.t += step if timeout_sec > 0 else 10e-6

    def callback():
        starts.append(clock.t)
        clock.t += durations[min(len(starts) - 1, len(durations) - 1)]
        if len(starts) >= n:
            stop.requested = True

    context = SimpleNamespace(ok=lambda: True)
    spinning.spin_with_deadlines(Executor(), context, stop, callback, DT, spin=spin,
                                 clock=clock)
    return np.array(starts) - 100.0


def test_deadlines_are_absolute_and_do_not_drift():
    starts = _run_deadlines([0.3e-3], event_every=0.37e-3)
    np.testing.assert_allclose(np.diff(starts), DT, atol=1e-9)
    np.testing.assert_allclose(starts, DT * np.arange(1, 9), atol=1e-9)


def _drain_s():
    """A late call first takes what is waiting: DRAIN_EVENTS polls of 10 us each."""
    from aitsm_control.ros import spinning

    return 10e-6 * spinning.DRAIN_EVENTS


def test_a_late_call_does_not_move_the_next_deadline():
    # call 2 takes 1.4 ms: call 3 (due at 3 ms) starts late at 3.4 ms (after taking what
    # is waiting), call 4 at 4 ms
    starts = _run_deadlines([0.1e-3, 1.4e-3, 0.1e-3])
    np.testing.assert_allclose(starts[:5], [1e-3, 2e-3, 3.4e-3 + _drain_s(), 4e-3, 5e-3],
                               atol=1e-9)


def test_deadlines_more_than_a_period_old_are_skipped_not_bunched():
    # call 2 takes 3.5 ms (ends at 5.5 ms): 3 and 4 ms are skipped, 5 ms runs at once
    starts = _run_deadlines([0.1e-3, 3.5e-3, 0.1e-3])
    np.testing.assert_allclose(starts[:4], [1e-3, 2e-3, 5.5e-3 + _drain_s(), 6e-3], atol=1e-9)


def test_a_late_call_takes_the_waiting_events_first_and_an_on_time_one_does_not():
    from aitsm_control.ros import spinning

    timeouts = []
    _run_deadlines([0.1e-3, 1.4e-3, 0.1e-3], n=4, timeouts=timeouts)
    # Calls 1, 2 and 4 come after a wait; call 3 right after call 2: the polls before it
    # are the drain, the only zero-timeout calls of the run.
    assert timeouts.count(0.0) == spinning.DRAIN_EVENTS


def test_the_last_part_before_a_deadline_polls_instead_of_sleeping():
    timeouts = []
    starts = _run_deadlines([0.1e-3], spin=0.3e-3, timeouts=timeouts)
    # on the grid, at most one 10 us poll late
    assert np.all(starts - DT * np.arange(1, 9) >= -1e-12)
    assert np.all(starts - DT * np.arange(1, 9) < 10e-6 + 1e-12)
    sleeps = [t for t in timeouts if t > 0]
    assert sleeps and max(sleeps) <= DT - 0.3e-3 + 1e-12  # never sleeps into the spin window
    assert sum(t == 0.0 for t in timeouts) >= 8 * 25       # ~30 polls per tick


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_spin_once_ends_the_spin_when_the_context_is_shut_down(kind):
    # Both real executors raise from spin_once on a context shut down under them (the
    # EventsExecutor ExternalShutdownException, which the nodes' main() handles; the
    # single-threaded one RCLError, a RuntimeError): spin_once reports the end instead.
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    from aitsm_control.ros import spinning

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('spin_once_shutdown', context=context)
    executor = spinning.make_executor(kind, context)
    executor.add_node(node)
    rclpy.shutdown(context=context)
    try:
        assert spinning.spin_once(executor, context, None, 0.01) is False
    except ExternalShutdownException:
        assert kind == 'events'


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_spin_once_lets_a_real_error_through(kind):
    import rclpy
    from rclpy.context import Context

    from aitsm_control.ros import spinning

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('spin_once_error', context=context)

        def broken():
            raise RuntimeError('broken callback')

        node.create_timer(0.001, broken)
        executor = spinning.make_executor(kind, context)
        executor.add_node(node)
        with pytest.raises(RuntimeError, match='broken callback'):
            for _ in range(100):
                spinning.spin_once(executor, context, None, 0.01)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
