"""``colcon build`` of the package in a temporary workspace, and what ``ros2 run`` relies on.

``ros2 run aitsm_control <exe>`` finds the package through the ament index under
``AMENT_PREFIX_PATH`` and runs ``<prefix>/lib/aitsm_control/<exe>``; ``install/setup.bash``
sets ``AMENT_PREFIX_PATH`` and ``PYTHONPATH`` (``install/aitsm_control/lib/python3.X/
site-packages``). Both a plain build (what a robot gets) and ``--symlink-install`` (a
developer's) are built; neither needs PYTHONPATH set by hand.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.conformance import JointStateCollector

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'aitsm_control'
EXECUTABLES = ('controller', 'simulator', 'trial')
# What the package needs to build, if git cannot list the files.
NEEDED = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'aitsm_control', 'config',
          'launch', 'README.md', 'LICENSE')
# Variables that would let the build or the executables see this source tree instead of
# the install space.
SCRUB = ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH')


def colcon_command():
    exe = Path(sys.executable).parent / 'colcon'
    if exe.is_file():
        return [str(exe)]
    found = shutil.which('colcon')
    if found is None:
        pytest.fail('colcon not found next to the interpreter nor on PATH '
                    '(pip install colcon-core colcon-ros colcon-bash)')
    return [found]


def package_files():
    """Git-tracked files plus untracked, non-ignored ones, relative to REPO."""
    try:
        out = subprocess.run(
            ['git', 'ls-files', '--cached', '--others', '--exclude-standard', '-z'],
            cwd=REPO, capture_output=True, check=True, timeout=60).stdout
        files = [f for f in out.decode().split('\0') if f]
    except (OSError, subprocess.SubprocessError):
        files = []
    if not files:
        files = [str(p.relative_to(REPO)) for top in NEEDED if (REPO / top).exists()
                 for p in ([REPO / top] if (REPO / top).is_file()
                           else (REPO / top).rglob('*'))
                 if p.is_file() and '__pycache__' not in p.parts]
    return [f for f in files if (REPO / f).is_file()]


def clean_env(domain=None):
    env = {k: v for k, v in os.environ.items() if k not in SCRUB}
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Workspace:
    def __init__(self, root):
        self.root = root
        self.install = root / 'install'
        self.prefix = self.install / PACKAGE
        self.lib = self.prefix / 'lib' / PACKAGE
        self.share = self.prefix / 'share' / PACKAGE

    def sourced(self, *cmd):
        """``cmd`` run by bash after ``source install/setup.bash`` (exec: same pid)."""
        return ['bash', '-c', 'source install/setup.bash && exec "$@"', 'bash', *cmd]


def build(tmp_root, *extra):
    ws = Workspace(tmp_root)
    src = tmp_root / 'src' / PACKAGE
    for f in package_files():
        dst = src / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, dst)
    r = subprocess.run(colcon_command() + ['build', '--base-paths', 'src', *extra],
                       cwd=tmp_root, env=clean_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, f'colcon build failed:\n{r.stdout}\n{r.stderr}'
    return ws


@pytest.fixture(scope='module')
def ws(tmp_path_factory):
    return build(tmp_path_factory.mktemp('ws'))


@pytest.fixture(scope='module')
def ws_symlink(tmp_path_factory):
    return build(tmp_path_factory.mktemp('ws_symlink'), '--symlink-install')


class Probe(BackgroundNode):
    """A node in this process in the test's domain, spun on a thread of its own."""

    def __init__(self, domain):
        super().__init__('build_probe', domain_id=domain)
        self.col = JointStateCollector(self.node)
        self.start()

    def spin_until(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.05)
        return pred()


def start_and_stop(ws, domain, cmd, ready, tmp_path, timeout=60.0):
    """Start ``cmd`` in the sourced environment, wait for ``ready(probe)``, SIGINT it;
    return (exit code, output)."""
    log = tmp_path / f'{Path(cmd[0]).name}.log'
    probe = Probe(domain)
    with open(log, 'w') as fh:
        proc = subprocess.Popen(ws.sourced(*cmd), cwd=ws.root, env=clean_env(domain),
                                stdout=fh, stderr=subprocess.STDOUT)
        try:
            ok = probe.spin_until(lambda: proc.poll() is not None or ready(probe), timeout)
            assert ok and proc.poll() is None, f'{cmd[0]} did not come up:\n{log.read_text()}'
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            probe.close()
    return code, log.read_text()


# ---------------------------------------------------------------------- layout
@pytest.mark.parametrize('which', ['plain', 'symlink'])
def test_install_layout(which, request):
    ws = request.getfixturevalue('ws' if which == 'plain' else 'ws_symlink')
    for exe in EXECUTABLES:
        path = ws.lib / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    marker = ws.prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    assert (ws.share / 'package.xml').is_file()
    for name in ('aitsm.yaml', 'itsm.yaml', 'simulator.yaml', 'simulator_panda.yaml',
                 'simulator_paper_mjcf.yaml', 'models/paper_arm.xml', 'models/panda/panda.urdf',
                 'models/panda/LICENSE', 'models/panda/README.md'):
        assert (ws.share / 'config' / name).is_file(), name
    for name in ('sim_and_controller.launch.py', 'controller.launch.py'):
        assert (ws.share / 'launch' / name).is_file(), name
    assert (ws.install / 'setup.bash').is_file()


@pytest.mark.parametrize('which', ['plain', 'symlink'])
def test_sourced_environment_finds_the_installed_package(which, request):
    ws = request.getfixturevalue('ws' if which == 'plain' else 'ws_symlink')
    code = ('import aitsm_control; from ament_index_python.packages import '
            'get_package_share_directory as g; print(g("aitsm_control")); '
            'print(aitsm_control.__file__)')
    r = subprocess.run(ws.sourced(sys.executable, '-c', code), cwd=ws.root,
                       env=clean_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    share, module = r.stdout.split()
    assert Path(share).resolve() == ws.share.resolve()
    # The package is imported from the workspace, not from this source tree.
    assert Path(module).resolve().is_relative_to(ws.root.resolve()), module


# ---------------------------------------------------------------------- executables
def test_simulator_executable_runs_and_publishes(ws, domain, tmp_path):
    cmd = [str(ws.lib / 'simulator'), '--ros-args', '--params-file',
           str(ws.share / 'config' / 'simulator.yaml')]
    code, out = start_and_stop(ws, domain, cmd, lambda p: len(p.col.samples) > 10, tmp_path)
    assert code == 0, out
    assert 'Traceback' not in out


def test_simulator_executable_symlink_install(ws_symlink, domain, tmp_path):
    cmd = [str(ws_symlink.lib / 'simulator')]
    code, out = start_and_stop(ws_symlink, domain, cmd, lambda p: len(p.col.samples) > 10,
                               tmp_path)
    assert code == 0, out


@pytest.mark.parametrize('config', ['aitsm.yaml', 'itsm.yaml'])
def test_controller_executable_starts(ws, domain, tmp_path, config):
    cmd = [str(ws.lib / 'controller'), '--ros-args', '--params-file',
           str(ws.share / 'config' / config)]

    def up(probe):
        return 'controller' in probe.node.get_node_names()

    code, out = start_and_stop(ws, domain, cmd, up, tmp_path)
    assert code == 0, out
    assert 'Traceback' not in out


def test_trial_executable_help(ws):
    r = subprocess.run(ws.sourced(str(ws.lib / 'trial'), '--help'), cwd=ws.root,
                       env=clean_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'usage' in r.stdout.lower()


def test_bad_parameter_exit_code_through_the_executable(ws, domain):
    r = subprocess.run(
        ws.sourced(str(ws.lib / 'simulator'), '--ros-args', '-p', 'payload_kg:=-2.0'),
        cwd=ws.root, env=clean_env(domain), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'payload_kg' in r.stderr and 'Traceback' not in r.stderr
