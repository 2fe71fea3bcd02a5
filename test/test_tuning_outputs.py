"""The front, the pick rules, the params file and the comparison tables of ``tune``."""

from pathlib import Path

import numpy as np
import pytest
from optuna.distributions import FloatDistribution
from optuna.trial import create_trial

from aitsm_control.core import make_gains
from aitsm_control.trials.trial import load_controller_params
from aitsm_control.tuning.evaluation import PENALTY
from aitsm_control.tuning.outputs import (
    comparison_markdown,
    front_lines,
    pareto_front,
    parse_pick,
    pick_point,
    target_lines,
    tuned_params,
    write_params_file,
)

REPO_ROOT = Path(__file__).resolve().parents[1]


def _runs(rmse, chat):
    """Per-run entries of two runs (T = 40 and 20 s), two joints each."""
    return [{'run': f'one_aitsm_T{t}', 'arm': 0, 'rmse_deg': list(r), 'chattering': list(c)}
            for t, r, c in zip((40, 20), rmse, chat, strict=True)]


def _trial(number, tracking, smoothness, runs=None):
    t = create_trial(values=[tracking, smoothness],
                     params={'x': 0.5}, distributions={'x': FloatDistribution(0, 1)},
                     user_attrs={'runs': runs or [], 'maxe_deg': 2 * tracking,
                                 'gains': {'k3': [0.5, 0.5]}})
    t.number = number
    return t


REFERENCE = _runs(rmse=[(0.03, 0.015), (0.05, 0.018)], chat=[(0.3, 1.2), (0.1, 0.2)])
TRIALS = [
    _trial(0, 0.040, 0.60),                    # dominated by 2
    _trial(1, 0.010, 0.90),                    # most accurate, rough
    _trial(2, 0.020, 0.50),                    # on the front
    _trial(3, 0.030, 0.20, _runs([(0.02, 0.014), (0.04, 0.017)],
                                 [(0.2, 1.0), (0.09, 0.1)])),   # beats REFERENCE in 4/4
    _trial(4, 0.050, 0.10),                    # smoothest
    _trial(5, PENALTY, PENALTY),               # failed
    _trial(6, 0.025, 0.45, _runs([(0.02, 0.016), (0.04, 0.017)],
                                 [(0.2, 1.0), (0.2, 0.1)])),    # 2 of 4
]


def test_the_front_is_the_non_dominated_unpenalised_trials_by_tracking():
    assert [t.number for t in pareto_front(TRIALS)] == [1, 2, 6, 3, 4]


@pytest.mark.parametrize('rule, reference, number, phrase', [
    ('reference', 0.55, 2, 'no higher than the paper-gain Controller 2'),
    ('reference', 0.95, 1, 'no higher than'),
    ('reference', 0.05, 4, 'no point of the front has'),
    ('tracking', None, 1, 'most accurate point of the front'),
    ('smoothness', None, 4, 'smoothest point'),
    ('chattering=0.3', None, 3, 'chattering index <= 0.3 N m'),
    ('trial=6', None, 6, 'trial 6, as asked'),
    ('cells', None, 3, '(4 of 4; lower RMSE in 4, chattering no higher in 4)'),
])
def test_pick_rules(rule, reference, number, phrase):
    trial, why = pick_point(TRIALS, parse_pick(rule), reference, REFERENCE)
    assert trial.number == number
    assert phrase in why


def test_pick_without_an_unpenalised_trial():
    trial, why = pick_point([_trial(0, PENALTY, PENALTY)], parse_pick('reference'), 0.5)
    assert trial is None and 'no trial scored without a penalty' in why
    assert pick_point(TRIALS, parse_pick('trial=42'), 0.5)[0] is None


@pytest.mark.parametrize('text', ['best', 'chattering=-1', 'chattering=x', 'trial=-2', ''])
def test_bad_pick_rules_are_refused(text):
    with pytest.raises(ValueError, match='expected one of reference, cells, tracking'):
        parse_pick(text)


def test_the_params_file_holds_every_parameter_and_reads_back(tmp_path):
    base = load_controller_params(REPO_ROOT / 'config' / 'itsm.yaml', 'itsm')
    gains = {'k3': [0.123456789012345, 0.7], 'gamma1': 0.61234567891234}
    path = tmp_path / 'itsm_tuned.yaml'
    write_params_file(path, tuned_params(base, gains), ['line one', 'line two'])
    text = path.read_text()
    assert text.startswith('# line one\n# line two\n')
    back = load_controller_params(path, 'itsm')
    assert list(back) == list(base)  # every parameter, in the base file's order
    assert back['k3'] == gains['k3'] and back['gamma1'] == gains['gamma1']  # every bit
    assert {k: v for k, v in back.items() if k not in gains} == \
        {k: v for k, v in base.items() if k not in gains}
    make_gains('itsm', back, 1e-3)


def _entry(kind, scenario, period, payload, rmse, chat, maxe=(0.1, 0.1)):
    return {'controller': kind, 'scenario': scenario, 'period_s': period,
            'payload_kg': payload, 'rmse_deg': list(rmse), 'maxe_deg': list(maxe),
            'chattering': list(chat)}


def test_comparison_tables_and_the_target_line():
    runs = {
        ('aitsm', 'tuned'): [_entry('aitsm', 'one', 40.0, 0.0, (0.010, 0.020), (0.2, 0.3)),
                             _entry('aitsm', 'two', 40.0, 0.5, (0.011, 0.012), (0.2, 0.5))],
        ('itsm', 'paper'): [_entry('itsm', 'one', 40.0, 0.0, (0.020, 0.015), (0.3, 0.3)),
                            _entry('itsm', 'two', 40.0, 0.5, (0.022, 0.015), (0.3, 0.4))],
    }
    text = comparison_markdown(runs, level=3)
    assert '| gains | joint | T = 40 s | T = 40 s, 0.5 kg |' in text
    assert '| Proposed, tuned | 1 | 0.010 | 0.011 |' in text
    assert '| Controller 2, paper gains | 2 | 0.300 | 0.400 |' in text  # chattering table
    (line,) = target_lines(runs)
    assert 'lower RMSE in 3 of 4 joint-cells, chattering index no higher in 3 of 4' in line
    assert 'T = 40 s joint 2: RMSE 0.020 vs 0.015 deg (+33%)' in line
    assert 'T = 40 s, 0.5 kg joint 2: RMSE 0.012 vs 0.015 deg (-20%), chattering 0.500' in line


def test_which_law_wins_where_is_read_off_both_fronts():
    fronts = {'aitsm': [_trial(1, 0.02, 0.5), _trial(2, 0.03, 0.2)],
              'itsm': [_trial(1, 0.015, 0.6), _trial(2, 0.05, 0.1)]}
    lines = front_lines(fronts, {'aitsm': (0.08, 0.2), 'itsm': (0.025, 0.58)})
    assert '1 of them dominate the paper' in lines[0]  # (0.03, 0.2) vs (0.08, 0.2)
    where = lines[-1]
    assert where.startswith('- Which law wins where')
    assert 'chattering index 0.1000-0.1000 N·m: Controller 2 (Proposed has no point' in where
    assert 'chattering index 0.2000-0.5000 N·m: Proposed (0.0300 vs 0.0500 deg' in where
    assert 'chattering index 0.6000-0.6000 N·m: Controller 2 (0.0150 vs 0.0200 deg' in where
    np.testing.assert_equal(len(lines), 3)
