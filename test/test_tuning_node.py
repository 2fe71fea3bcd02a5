"""A tuned params file through the real nodes: the controller takes it, lockstep agrees.

- the controller node, started with ``--ros-args --params-file <law>_tuned.yaml`` (one a
  small study wrote, and the shipped ``config/<law>_tuned.yaml``) in a process of its own,
  comes up and reports every gain of the file through ``controller/get_parameters`` (the
  node's own parameter validation accepted it);
- ``trial --mode lockstep --aitsm-params <tuned file>`` (simulator, controller and recorder
  as three processes, numbers read back from the bag) gives the offline numbers that
  ``tune`` reported for the same run.
"""

import json
import secrets
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from aitsm_control.core import SPECS
from aitsm_control.ros.spinning import BackgroundNode
from aitsm_control.trials.trial import load_controller_params
from aitsm_control.trials.trial_nodes import RunProcesses, domain_ids
from aitsm_control.tuning.cli import main as tune_main

REPO_ROOT = str(Path(__file__).resolve().parents[1])

SHORT = ['--run-scale', '0.2', '--period', '40', '--scenario', 'one', '--no-plots']
START_TIMEOUT_S = 120.0


@pytest.fixture(scope='module')
def tuned(tmp_path_factory):
    """A small study of both laws (T = 8 s runs) and its output directory."""
    out = tmp_path_factory.mktemp('tuned')
    assert tune_main(['--law', 'aitsm,itsm', '--trials', '3', '--out', str(out),
                      '--workers', '1', *SHORT]) == 0
    return out


def _get_parameters(domain, namespace, names):
    probe = BackgroundNode('probe', namespace, domain)
    try:
        client = probe.node.create_client(GetParameters, 'controller/get_parameters')
        probe.start()
        assert client.wait_for_service(timeout_sec=START_TIMEOUT_S), 'controller not up'
        future = client.call_async(GetParameters.Request(names=list(names)))
        deadline = time.monotonic() + 30.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert future.done(), 'get_parameters: no response'
        values = future.result().values
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
    finally:
        probe.close()


@pytest.mark.slow
@pytest.mark.parametrize('source', ['study', 'shipped'])
@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_the_controller_node_starts_with_the_tuned_file(tuned, tmp_path, kind, source):
    # 'study': the file a small study just wrote; 'shipped': config/<kind>_tuned.yaml.
    path = (tuned if source == 'study' else Path(REPO_ROOT) / 'config') / f'{kind}_tuned.yaml'
    params = load_controller_params(path, kind)
    gains = [s.name for s in SPECS[kind]]
    domain, namespace = domain_ids(1)[0], f'/t{secrets.token_hex(4)}'
    procs = RunProcesses(namespace, domain, tmp_path)
    procs.start('controller', 'aitsm_control.nodes.controller', ['--params-file', str(path)])
    try:
        got = _get_parameters(domain, namespace, ['controller_type', *gains])
        assert got['controller_type'] == kind
        for name in gains:
            if name == 'joint_names':
                assert list(got[name]) == list(params[name])
                continue
            np.testing.assert_allclose(np.asarray(got[name], dtype=float),
                                       np.asarray(params[name], dtype=float), rtol=0,
                                       err_msg=name)
    finally:
        code = procs.stop('controller')
    log = procs.procs['controller'].text()
    assert code == 0, log
    assert 'invalid parameters' not in log and 'ignoring parameter' not in log
    assert f'{kind} law on joints' in log


@pytest.mark.slow
def test_lockstep_through_the_nodes_reproduces_the_offline_numbers(tuned, tmp_path):
    tuned_run = next(r for r in json.loads((tuned / 'tune.json').read_text())['runs']
                     if r['controller'] == 'aitsm' and r['gains'] == 'tuned')['runs'][0]
    out = tmp_path / 'lockstep'
    run = subprocess.run(
        [sys.executable, '-m', 'aitsm_control.trials.trial', '--mode', 'lockstep', '--out',
         str(out), '--aitsm-params', str(tuned / 'aitsm_tuned.yaml'), '--scenario', 'one',
         '--period', '40', '--controller', 'aitsm', '--run-period', '8', '--no-plots'],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout + run.stderr
    got = json.loads((out / 'results.json').read_text())['runs'][0]
    for key in ('rmse_deg', 'maxe_deg', 'chattering', 'effort_rms'):
        np.testing.assert_allclose(got[key], tuned_run[key], rtol=1e-12, err_msg=key)
