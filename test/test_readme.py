"""The README's generated sections match the code and what the trial prints today."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _updater():
    spec = importlib.util.spec_from_file_location('update_readme',
                                                  REPO / 'scripts' / 'update_readme.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parameter_table_matches_the_spec_table():
    from aitsm_control.ros.parameters import parameter_table_markdown

    up = _updater()
    assert up.section(up.README.read_text(), up.PARAMS_MARKERS) == \
        parameter_table_markdown('aitsm'), 'run: python scripts/update_readme.py'


def test_quick_start_commands_are_the_ones_ci_runs():
    readme = (REPO / 'README.md').read_text()
    ci = (REPO / '.ci' / 'run').read_text()
    test_command = 'bash scripts/setup.sh && .venv/bin/python -m pytest'
    assert test_command in readme
    assert test_command in ci
    assert 'bash scripts/setup.sh && .venv/bin/trial --mode lockstep --out results' in readme


@pytest.mark.slow
def test_results_section_matches_a_fresh_offline_trial(tmp_path):
    out = tmp_path / 'trial'
    run = subprocess.run([sys.executable, '-m', 'aitsm_control.trials.trial', '--mode', 'offline',
                          '--out', str(out), '--no-plots'], cwd=REPO, capture_output=True,
                         text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    up = _updater()
    results = json.loads((out / 'results.json').read_text())
    assert up.section(up.README.read_text(), up.RESULTS_MARKERS) == \
        up.results_section(results), (
            'README results are stale: python scripts/update_readme.py --results '
            'results/results.json')
