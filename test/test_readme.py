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


def test_loop_parameter_table_matches_the_spec_table():
    up = _updater()
    assert up.section(up.CONTROLLER_DOC.read_text(), up.LOOP_MARKERS) == up.loop_section(), \
        'run: python scripts/update_readme.py'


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
    stale = 'results are stale: python scripts/update_readme.py --results results/results.json'
    assert up.section(up.README.read_text(), up.RESULTS_MARKERS) == \
        up.results_section(results), f'README {stale}'
    assert up.section(up.RESULTS_DOC.read_text(), up.RESULTS_DOC_MARKERS) == \
        up.results_doc_section(results), f'docs/results.md {stale}'


@pytest.mark.slow
def test_tuned_gains_table_matches_the_shipped_tuned_files():
    # The matrix re-run with config/aitsm_tuned.yaml, config/itsm.yaml, config/itsm_tuned.yaml.
    up = _updater()
    assert up.section(up.README.read_text(), up.TUNED_MARKERS) == up.tuned_section(), (
        'README tuned-gains table is stale: python scripts/update_readme.py --tuned')


@pytest.mark.slow
def test_four_laws_table_matches_the_shipped_tuned_files():
    # The matrix re-run with each law's gains from tune: README and docs/results.md.
    up = _updater()
    four = up.four_laws_section()
    assert up.section(up.README.read_text(), up.FOUR_LAWS_MARKERS) == four, (
        'README four-laws table is stale: python scripts/update_readme.py --tuned')
    assert up.section(up.RESULTS_DOC.read_text(), up.FOUR_LAWS_MARKERS) == four, (
        'docs/results.md four-laws table is stale: python scripts/update_readme.py --tuned')


def test_readme_results_table_is_table_1_of_the_results_page():
    # The README shows one table; it must be the results page's Table 1, digit for digit.
    up = _updater()
    readme = up.section(up.README.read_text(), up.RESULTS_MARKERS).splitlines()
    doc = up.section(up.RESULTS_DOC.read_text(), up.RESULTS_DOC_MARKERS).splitlines()
    assert readme[0] == '### Table 1. RMSE of the steady control errors'
    assert doc[0] == '## Table 1. RMSE of the steady control errors'
    table = [line for line in readme if line.startswith('|')]
    assert len(table) == 8
    assert doc[1:1 + len(readme) - 1] == readme[1:]


def test_update_readme_refuses_a_missing_results_file(tmp_path):
    run = subprocess.run([sys.executable, str(REPO / 'scripts' / 'update_readme.py'),
                          '--results', str(tmp_path / 'nothing.json')],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert 'nothing.json' in run.stderr and 'results.json of a trial' in run.stderr
