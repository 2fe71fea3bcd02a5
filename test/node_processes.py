"""Start and stop the package's nodes as real processes, for the process tests."""

import os
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def start_node(module, params_file, domain, namespace, log_path, extra_args=()):
    """``python -m <module> --ros-args --params-file ... -r __ns:=...``, logging to a file.

    Returns ``(process, log file)``, for :func:`stop_node`.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]).rstrip(
        os.pathsep)
    log = open(log_path, 'wb')  # noqa: SIM115 - closed by stop_node
    proc = subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '--params-file', str(params_file),
         '-r', f'__ns:={namespace}', *extra_args],
        cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    return proc, log


def stop_node(proc, log, timeout=15.0):
    """SIGINT, then SIGKILL after ``timeout`` [s]; returns the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    log.close()
    return proc.returncode
