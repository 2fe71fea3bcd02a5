"""Processes of the package's nodes for trials and tests: start, watch, stop (ROS-free).

:class:`RunProcesses` starts ``python -m <module>`` processes on one ROS domain and in one
namespace, each with its log; :func:`wait_for_processes` waits for a condition while
watching that none of them died; :func:`domain_ids` hands out ROS domain ids. The trials
through the nodes (:mod:`aitsm_control.trials.trial_nodes`) and the process tests use these
and nothing else to run a node.

This module never imports rclpy (the nodes run in their own processes).
"""

import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ['STOP_GRACE_S', 'NodeProcess', 'NodeRunError', 'RunProcesses', 'domain_ids',
           'wait_for_processes']

#: How long a process may take to stop after SIGINT before it is killed [s].
STOP_GRACE_S = 20.0


class NodeRunError(RuntimeError):
    """A run through the nodes failed; the message names the process and its log."""


def domain_ids(count, rng=None):
    """``count`` distinct ROS domain ids in 1..101 (the range every RMW accepts)."""
    rng = rng or random.SystemRandom()
    return rng.sample(range(1, 102), count)


def _package_root():
    return Path(__file__).resolve().parents[2]


@dataclass
class NodeProcess:
    """One process started by :class:`RunProcesses`, its output going to ``log_path``."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    log: object

    def text(self):
        """Everything the process has printed so far."""
        try:
            return self.log_path.read_text(errors='replace')
        except OSError:
            return ''

    def tail(self, lines=15):
        """Its last ``lines`` lines."""
        return '\n'.join(self.text().splitlines()[-lines:])

    def wait_for(self, text, timeout_s):
        """Wait until the process has printed ``text``; returns whether it has.

        Stops early (False) when the process exits without having printed it.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.text():
                return True
            if self.popen.poll() is not None:
                return text in self.text()
            time.sleep(0.05)
        return text in self.text()


@dataclass
class RunProcesses:
    """Processes of the package (``python -m <module>``) on one ROS domain, in one namespace.

    What the trials start the nodes with, and the tests too: each process gets this
    source tree on its ``PYTHONPATH``, the domain, unbuffered output into
    ``log_dir/<name>.log``, and ``-r __ns:=<namespace>`` unless the namespace is empty.

    Parameters
    ----------
    namespace : str
        ``''`` for none (the nodes' own names and topics as they are).
    domain_id : int
    log_dir : Path
    cwd : Path, optional
        Working directory of the processes (default: this one's).
    """

    namespace: str
    domain_id: int
    log_dir: Path
    procs: dict = field(default_factory=dict)
    cwd: Path | None = None

    def start(self, name, module, ros_args, extra_args=(), env_extra=None):
        """Start ``python -m module *extra_args --ros-args [-r __ns:=...] *ros_args``.

        Returns
        -------
        NodeProcess
        """
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id), PYTHONUNBUFFERED='1',
                   RCUTILS_LOGGING_BUFFERED_STREAM='0')
        env.update(env_extra or {})
        root = str(_package_root())
        env['PYTHONPATH'] = os.pathsep.join(
            [root] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'wb')  # noqa: SIM115 - closed in stop()
        remap = ['-r', f'__ns:={self.namespace}'] if self.namespace else []
        cmd = [sys.executable, '-m', module, *map(str, extra_args), '--ros-args', *remap,
               *map(str, ros_args)]
        popen = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True, cwd=self.cwd)
        self.procs[name] = NodeProcess(name, popen, log_path, log)
        return self.procs[name]

    def cpu_seconds(self):
        """CPU time (user + system) each live process has used so far [s] (Linux /proc)."""
        out = {}
        tick = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
        for name, p in self.procs.items():
            try:
                fields = Path(f'/proc/{p.popen.pid}/stat').read_text().rsplit(')', 1)[1].split()
                out[name] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                out[name] = None
        return out

    def dead(self):
        """Names of the processes that have exited."""
        return [n for n, p in self.procs.items() if p.popen.poll() is not None]

    def stop(self, name, grace_s=STOP_GRACE_S, interrupt=True):
        """SIGINT (unless ``interrupt`` is false: already sent; a second SIGINT would cut
        a node's clean stop short), then SIGKILL after ``grace_s``; returns the exit status.
        """
        p = self.procs.get(name)
        if p is None:
            return None
        if p.popen.poll() is None:
            try:
                if interrupt:
                    p.popen.send_signal(signal.SIGINT)
                p.popen.wait(grace_s)
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()
        if not p.log.closed:
            p.log.close()
        return p.popen.returncode

    def stop_all(self, order=(('controller', 'simulator'), ('recorder',)), grace_s=None):
        """Stop the processes group after group (SIGINT to a whole group at once).

        ``grace_s`` maps a name to its grace period.
        """
        grace_s = grace_s or {}
        statuses = {}
        for group in order:
            names = [n for n in group if n in self.procs]
            for name in names:
                p = self.procs[name].popen
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for name in names:
                statuses[name] = self.stop(name, grace_s.get(name, STOP_GRACE_S),
                                           interrupt=False)
        return statuses


def wait_for_processes(procs, predicate, timeout_s, what,
                       watch=('simulator', 'controller', 'recorder'), poll_s=0.1, on_poll=None):
    """Wait until ``predicate()`` is true; ``NodeRunError`` if a watched process exits first
    (naming it and the end of its log) or after ``timeout_s``. ``on_poll`` runs between
    polls. Returns the predicate's value."""
    deadline = time.monotonic() + timeout_s
    while True:
        result = predicate()
        if result:
            return result
        dead = [n for n in procs.dead() if n in watch]
        if dead:
            name = dead[0]
            p = procs.procs[name]
            raise NodeRunError(f'{name} exited with status {p.popen.returncode} while waiting '
                               f'for {what}; its log ({p.log_path}) ends:\n{p.tail()}')
        if time.monotonic() > deadline:
            raise NodeRunError(f'timed out after {timeout_s:.0f} s waiting for {what}; logs in '
                               f'{procs.log_dir}')
        if on_poll is not None:
            on_poll()
        time.sleep(poll_s)
