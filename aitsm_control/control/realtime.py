"""Real-time settings of the thread that spins a node: SCHED_FIFO, locked memory, CPU cores.

ros2_control's ``ros2_control_node`` has three parameters for the thread that runs its
update loop, and the ``controller`` and the ``simulator`` take the same three
(:data:`REALTIME_PARAMS`, read-only) for the thread that spins them, which is the thread
that runs their loop (the main thread; ``aitsm_control.ros.spinning``):

- ``thread_priority``: :func:`configure_sched_fifo`, ``sched_setscheduler(SCHED_FIFO)`` of
  the calling thread; 0 leaves the scheduler as it is (e.g. as ``chrt`` left it);
- ``lock_memory``: :func:`lock_memory`, ``mlockall(MCL_CURRENT | MCL_FUTURE)``: every page
  of the process stays in RAM, none is paged in (or out) during a tick;
- ``cpu_affinity``: :func:`set_cpu_affinity`, ``sched_setaffinity`` of the calling thread;
  empty leaves it as it is.

Each function returns an :class:`Outcome`: what is in force afterwards, or why the OS
refused it and how to allow it (the ``rtprio`` and ``memlock`` limits of
``/etc/security/limits.conf``; ``--cap-add=sys_nice --ulimit rtprio=99 --ulimit
memlock=-1`` for a container). A refusal is never an error: :func:`apply` logs a warning
that names the fix and the node runs on, as ``ros2_control_node`` does. A value that can
never work (a priority outside 0..99, a core this process may not run on) is a parameter
error instead, refused at start by :func:`parse_settings`.

The settings are per thread: threads that exist already (the middleware's, created with the
node) keep their policy and cores; threads the spinning thread starts afterwards inherit
them (the EventsExecutor's timer thread, started at its first ``spin_once``). Memory
locking is per process. ``docs/performance.md`` ("Real-time settings") has the
measurements behind the defaults.

This module never imports rclpy.
"""

import contextlib
import ctypes
import errno
import os
import platform
import resource
import sys
from collections import namedtuple
from dataclasses import dataclass

from aitsm_control.core.schema import BOOL, INTEGER, INTEGERS, ParamSpec, format_value

__all__ = ['APPLIED', 'DEFAULT_CPU_AFFINITY', 'DEFAULT_LOCK_MEMORY', 'DEFAULT_THREAD_PRIORITY',
           'REALTIME_PARAMS', 'REALTIME_PARAM_NAMES', 'REFUSED', 'THREAD_PRIORITY_MAX',
           'UNCHANGED', 'Outcome', 'Settings', 'allowed_cores', 'apply', 'configure_sched_fifo',
           'lock_memory', 'parse_settings', 'scheduled', 'set_cpu_affinity', 'thread_policy']

#: Highest SCHED_FIFO priority on Linux (``sched_get_priority_max``).
THREAD_PRIORITY_MAX = 99
#: Defaults (docs/performance.md, "Real-time settings": measured on a 2-core machine).
#: ros2_control_node's priority is 50; here the loop's data comes through the middleware's
#: threads, which a priority for the spinning thread alone starves (docs/performance.md).
DEFAULT_THREAD_PRIORITY = 0
DEFAULT_LOCK_MEMORY = False
DEFAULT_CPU_AFFINITY = ()

#: Outcome statuses.
APPLIED, UNCHANGED, REFUSED = 'applied', 'unchanged', 'refused'

_CAP_IPC_LOCK = 14
_CAP_SYS_NICE = 23
_ON_LINUX = sys.platform.startswith('linux')

#: The three parameters, as both nodes declare them (read-only).
REALTIME_PARAMS = (
    ParamSpec('thread_priority', INTEGER, '-', 'SCHED_FIFO priority that main() gives the '
              'thread that spins the node and runs its loop, before spinning; 0 = leave the '
              'scheduler as it is. If the OS refuses (no rtprio limit, no CAP_SYS_NICE), a '
              'warning names the fix and the node runs on.', lower=0.0,
              upper=float(THREAD_PRIORITY_MAX), default=DEFAULT_THREAD_PRIORITY,
              read_only=True, note='ros2_control_node: 50; with the spinning thread alone at '
              "SCHED_FIFO the middleware's threads starved here, docs/performance.md"),
    ParamSpec('lock_memory', BOOL, '-', 'mlockall(MCL_CURRENT | MCL_FUTURE) in main() before '
              'spinning: the whole process stays in RAM, no page fault in a tick. If the OS '
              'refuses (memlock limit), a warning names the fix and the node runs on.',
              default=DEFAULT_LOCK_MEMORY, read_only=True,
              note='ros2_control_node: true on a PREEMPT_RT kernel; measured worse here, and '
              'it locks about 1 GB per node: docs/performance.md'),
    ParamSpec('cpu_affinity', INTEGERS, '-', 'Cores (one, or a list) that main() pins the '
              'thread that spins the node to, before spinning; empty = leave it as it is. '
              "The middleware's threads are not moved.", lower=0.0,
              default=list(DEFAULT_CPU_AFFINITY), read_only=True,
              rule='cores this process may run on (os.sched_getaffinity)'),
)
REALTIME_PARAM_NAMES = tuple(spec.name for spec in REALTIME_PARAMS)

#: What :func:`parse_settings` returns and :func:`apply` takes.
Settings = namedtuple('Settings', REALTIME_PARAM_NAMES)

_FIX_RTPRIO = ('allow it with an rtprio limit for the user (e.g. "@realtime - rtprio 99" in '
               '/etc/security/limits.conf, then log in again) or CAP_SYS_NICE; in a '
               'container: --cap-add=sys_nice --ulimit rtprio=99')
_FIX_RT_BUDGET = ('give the cgroup a real-time budget (cpu.rt_runtime_us; docker: '
                  '--cpu-rt-runtime)')
_FIX_MEMLOCK = ('allow it with an unlimited memlock limit for the user (e.g. "@realtime - '
                'memlock unlimited" in /etc/security/limits.conf, then log in again) or '
                'CAP_IPC_LOCK; in a container: --ulimit memlock=-1')


@dataclass(frozen=True)
class Outcome:
    """What one setting did.

    Attributes
    ----------
    name : str
        The parameter: ``thread_priority``, ``lock_memory`` or ``cpu_affinity``.
    requested : object
        The value asked for.
    status : str
        :data:`APPLIED`, :data:`UNCHANGED` (not asked for) or :data:`REFUSED`.
    detail : str
        Applied or unchanged: what is in force (``'SCHED_FIFO 50'``, ``'[0]'``,
        ``'locked, 210 MiB'``); refused: the reason, with the OS error.
    fix : str
        Refused by a limit that can be raised: how; else empty.
    """

    name: str
    requested: object
    status: str
    detail: str
    fix: str = ''

    @property
    def refused(self):
        """Whether the OS (or this module, for a value that cannot work) refused it."""
        return self.status == REFUSED

    def value(self):
        """The ``<name>_applied`` value on ``diagnostics``: ``'SCHED_FIFO 50'``,
        ``'unchanged: SCHED_OTHER'``, ``'refused: <reason>'``."""
        return self.detail if self.status == APPLIED else f'{self.status}: {self.detail}'

    def warning(self):
        """The start-up warning of a refusal: the value, the reason, the fix."""
        text = (f'{self.name} {format_value(_plain(self.requested))} refused: {self.detail}; '
                'running on without it')
        return text + (f'. To allow it: {self.fix} (docs/performance.md)' if self.fix else '')


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def _refused(name, requested, reason, fix=''):
    return Outcome(name, requested, REFUSED, reason, fix)


def _capable(bit):
    """Whether the effective capabilities of this process hold capability ``bit``."""
    try:
        with open('/proc/self/status') as f:
            for line in f:
                if line.startswith('CapEff:'):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except OSError:
        pass
    return False


def _limit_text(limit):
    return 'unlimited' if limit == resource.RLIM_INFINITY else str(limit)


def _os_error(call, exc):
    return f'{call}: {os.strerror(exc.errno) if exc.errno else exc}'


# ---------------------------------------------------------------------- thread_priority
def thread_policy(tid=0):
    """The scheduling policy of thread ``tid`` (0 = the calling one) in words, e.g.
    ``'SCHED_FIFO 50'`` or ``'SCHED_OTHER'``."""
    policy = os.sched_getscheduler(tid)
    names = {getattr(os, n): n for n in ('SCHED_OTHER', 'SCHED_BATCH', 'SCHED_IDLE',
                                         'SCHED_FIFO', 'SCHED_RR') if hasattr(os, n)}
    name = names.get(policy, f'policy {policy}')
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        return f'{name} {os.sched_getparam(tid).sched_priority}'
    return name


def configure_sched_fifo(priority):
    """Run the calling thread at SCHED_FIFO ``priority``.

    Parameters
    ----------
    priority : int
        1..99; 0 leaves the thread's policy as it is.

    Returns
    -------
    Outcome
        Applied: the policy read back (``'SCHED_FIFO 50'``); unchanged (0): the policy in
        force; refused: the OS error and, for EPERM, the limit to raise.
    """
    name = 'thread_priority'
    if not hasattr(os, 'sched_setscheduler'):
        return _refused(name, priority, f'not supported on {sys.platform}')
    if priority == 0:
        return Outcome(name, priority, UNCHANGED, thread_policy())
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, OverflowError, TypeError) as exc:
        call = f'sched_setscheduler(SCHED_FIFO, {priority})'
        code = getattr(exc, 'errno', None)
        if code == errno.EPERM:
            soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
            may = _capable(_CAP_SYS_NICE) or (soft == resource.RLIM_INFINITY
                                               or soft >= priority)
            if may:  # the limits allow it: the cgroup has no real-time time to give
                return _refused(name, priority, f'{_os_error(call, exc)} (the rtprio limit '
                                'allows it: no real-time budget in this cgroup)',
                                _FIX_RT_BUDGET)
            return _refused(name, priority, f'{_os_error(call, exc)} (rtprio limit '
                            f'{_limit_text(soft)}, no CAP_SYS_NICE)', _FIX_RTPRIO)
        if code == errno.EINVAL or not isinstance(exc, OSError):
            top = os.sched_get_priority_max(os.SCHED_FIFO)
            return _refused(name, priority, f'{call}: invalid priority (SCHED_FIFO '
                            f'priorities are 1 to {top})')
        return _refused(name, priority, _os_error(call, exc))
    return Outcome(name, priority, APPLIED, thread_policy())


# ---------------------------------------------------------------------- lock_memory
def _mcl_flags():
    """MCL_CURRENT | MCL_FUTURE of this architecture (sys/mman.h)."""
    if platform.machine().lower().startswith(('ppc', 'powerpc', 'sparc', 'alpha')):
        return 0x2000 | 0x4000
    return 1 | 2


def _status_kib(key):
    """A ``kB`` field of /proc/self/status (``VmLck``, ``VmSize``), or None."""
    try:
        with open('/proc/self/status') as f:
            for line in f:
                if line.startswith(key + ':'):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _locked_text():
    kib = _status_kib('VmLck')
    if not kib:
        return 'not locked'
    return f'locked, {kib / 1024:.0f} MiB'


def lock_memory():
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: lock every page of the process in RAM, now
    and from now on.

    Returns
    -------
    Outcome
        Applied: how much is locked (``VmLck``); refused: the OS error and, for EPERM or
        ENOMEM, the ``memlock`` limit next to the process's size. With a finite limit,
        memory the process maps later beyond it cannot be locked and the mapping fails: an
        unlimited limit (or CAP_IPC_LOCK) is the setting to use.
    """
    name = 'lock_memory'
    if not _ON_LINUX:
        return _refused(name, True, f'not supported on {sys.platform}')
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        result = libc.mlockall(ctypes.c_int(_mcl_flags()))
    except (OSError, AttributeError) as exc:
        return _refused(name, True, f'mlockall unavailable: {exc}')
    if result != 0:
        code = ctypes.get_errno()
        call = f'mlockall(MCL_CURRENT | MCL_FUTURE): {os.strerror(code)}'
        if code in (errno.EPERM, errno.ENOMEM, errno.EAGAIN):
            soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
            limit = 'unlimited' if soft == resource.RLIM_INFINITY else f'{soft / 2**20:g} MiB'
            size = _status_kib('VmSize')
            size = '' if size is None else f', process size {size / 1024:.0f} MiB'
            return _refused(name, True, f'{call} (memlock limit {limit}{size}, no '
                            'CAP_IPC_LOCK)', _FIX_MEMLOCK)
        return _refused(name, True, call)
    return Outcome(name, True, APPLIED, _locked_text())


# ---------------------------------------------------------------------- cpu_affinity
def allowed_cores():
    """The cores the calling thread may run on, sorted (``os.sched_getaffinity(0)``)."""
    return sorted(os.sched_getaffinity(0))


def _cores_refusal(cores):
    """Why ``cores`` cannot be the calling thread's cores, or None."""
    if not cores:
        return None
    allowed = set(os.sched_getaffinity(0))
    bad = [c for c in cores if c not in allowed]
    if bad:
        return (f'core(s) {bad} not among the cores this process may run on '
                f'{sorted(allowed)} (os.sched_getaffinity; {os.cpu_count()} on the machine)')
    return None


def set_cpu_affinity(cores):
    """Pin the calling thread to ``cores``.

    Parameters
    ----------
    cores : sequence of int
        Core numbers; empty leaves the thread's cores as they are.

    Returns
    -------
    Outcome
        Applied: the cores read back (``'[0]'``); unchanged: the cores in force; refused:
        a core this process may not run on (or one that does not exist), or the OS error.
    """
    name = 'cpu_affinity'
    cores = tuple(cores)
    if not hasattr(os, 'sched_setaffinity'):
        return _refused(name, cores, f'not supported on {sys.platform}')
    if not cores:
        return Outcome(name, cores, UNCHANGED, str(allowed_cores()))
    reason = _cores_refusal(cores)
    if reason is not None:
        return _refused(name, cores, reason)
    try:
        os.sched_setaffinity(0, cores)
    except (OSError, ValueError, OverflowError) as exc:
        call = f'sched_setaffinity({list(cores)})'
        return _refused(name, cores, _os_error(call, exc) if isinstance(exc, OSError)
                        else f'{call}: {exc}')
    return Outcome(name, cores, APPLIED, str(allowed_cores()))


# ---------------------------------------------------------------------- both nodes
def parse_settings(values):
    """Check the three parameters at start-up.

    Parameters
    ----------
    values : mapping
        ``{name: plain value}`` holding :data:`REALTIME_PARAM_NAMES`.

    Returns
    -------
    Settings
        ``(thread_priority: int, lock_memory: bool, cpu_affinity: tuple of int)``.

    Raises
    ------
    ValueError
        Naming the parameter, its value and the rule, as the schema words it; also for a
        core this process may not run on.
    """
    parsed = {spec.name: spec.parse(values[spec.name]) for spec in REALTIME_PARAMS}
    reason = _cores_refusal(parsed['cpu_affinity'])
    if reason is not None:
        raise ValueError(f"parameter 'cpu_affinity' = {list(parsed['cpu_affinity'])!r} is out "
                         f'of range: {reason} [-]')
    return Settings(**parsed)


def apply(settings, logger=None):
    """Apply ``settings`` to the calling thread (and the process's memory).

    In ``ros2_control_node``'s order: lock the memory, then the cores, then SCHED_FIFO.
    Call it on the thread that will spin, before spinning.

    Parameters
    ----------
    settings : Settings
    logger : object, optional
        With ``info`` and ``warning`` methods (an rclpy or a ``logging`` logger): one info
        line with what is in force, one warning per refusal naming the fix.

    Returns
    -------
    tuple of Outcome
        In :data:`REALTIME_PARAM_NAMES` order.
    """
    memory = (lock_memory() if settings.lock_memory
              else Outcome('lock_memory', False, UNCHANGED, _locked_text()))
    cores = set_cpu_affinity(settings.cpu_affinity)
    fifo = configure_sched_fifo(settings.thread_priority)
    outcomes = (fifo, memory, cores)
    if logger is not None:
        logger.info('real-time settings: ' + ', '.join(f'{o.name} {o.value()}'
                                                        for o in outcomes))
        for o in outcomes:
            if o.refused:
                logger.warning(o.warning())
    return outcomes


@contextlib.contextmanager
def scheduled(priority):
    """Run the block with the calling thread at ``SCHED_FIFO priority``; restore it after.

    Processes and threads started in the block inherit the policy (Linux schedules per
    thread), as under ``chrt -f priority``: how the tests and the benchmarks start nodes at
    real-time priority. ``priority <= 0``, or an OS that refuses it, leaves the thread as it
    is; the block then gets ``False``, else ``True``.
    """
    if priority <= 0:
        yield False
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, before[0], before[1])
