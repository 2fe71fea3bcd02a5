"""Scoring a gain set for ``tune``: the objectives, the penalty and the arm set."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from aitsm_control.core import load_params_file, trial_metrics
from aitsm_control.plant import load_simulator_params
from aitsm_control.simulation.closed_loop import run_metrics
from aitsm_control.trials.offline import run_offline
from aitsm_control.trials.scenarios import RunSpec
from aitsm_control.tuning.evaluation import (
    PENALTY,
    ROBUST_FIELDS,
    _failure,
    evaluate,
    nudged_spread,
    offline_metrics,
    replica_params,
    robust_arms,
    scenario_set,
)

REPO_ROOT = str(Path(__file__).resolve().parents[1])

ARM = load_simulator_params(f'{REPO_ROOT}/config/simulator.yaml')
PARAMS = {kind: load_params_file(f'{REPO_ROOT}/config/{kind}.yaml') for kind in ('aitsm', 'itsm')}
# Short runs (T = 8 and 6 s): the paper's matrix with every period times 0.2.
SHORT = {kind: scenario_set(kind, periods=[40, 30], scenarios=['one'], period_scale=0.2)
         for kind in PARAMS}


def test_the_scenario_set_is_the_papers_matrix_by_default():
    specs = scenario_set('aitsm')
    assert [(s.scenario, s.period_s, s.payload_kg) for s in specs] == [
        ('one', 40.0, 0.0), ('one', 30.0, 0.0), ('one', 20.0, 0.0), ('two', 40.0, 0.5)]
    assert all(s.controller == 'aitsm' and s.n_periods == 2 for s in specs)
    assert [s.period_s for s in SHORT['itsm']] == [8.0, 6.0]


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_objectives_are_the_means_of_the_trial_metrics(kind):
    # Reference: the per-tick offline run and the trial's metric function, by hand.
    rmse, chat, maxe = [], [], []
    for spec in SHORT[kind]:
        r = run_offline(spec, PARAMS[kind], ARM)
        m = trial_metrics(r.series['t'], r.series['q'], r.series['qd'], r.series['tau'],
                          *spec.window_s)
        rmse.append(m['rmse_deg'])
        chat.append(m['chattering'])
        maxe.append(m['maxe_deg'])
    ev = evaluate(PARAMS[kind], SHORT[kind], robust_arms(ARM, 0.0, 0))
    assert not ev.penalized
    np.testing.assert_allclose(ev.values, (np.mean(rmse), np.mean(chat)), rtol=1e-9)
    np.testing.assert_allclose(ev.maxe, np.mean(maxe), rtol=1e-9)
    assert [e['run'] for e in ev.runs] == [s.name for s in SHORT[kind]]
    np.testing.assert_allclose([e['rmse_deg'] for e in ev.runs], rmse, rtol=1e-9)


def test_the_compiled_loop_and_the_offline_run_score_alike():
    spec = SHORT['aitsm'][1]
    fused, slow = run_metrics(spec, PARAMS['aitsm'], ARM), offline_metrics(spec,
                                                                           PARAMS['aitsm'], ARM)
    for key in ('rmse_deg', 'maxe_deg', 'chattering', 'effort_rms', 'saturated_fraction'):
        np.testing.assert_allclose(fused[key], slow[key], rtol=1e-9, atol=1e-12, err_msg=key)
    assert fused['finite'] and slow['finite'] and not fused['diverged']


@pytest.mark.parametrize('change, phrase', [
    # Both filters off: joint 2's cable mode makes the TDE loop unstable (README "Filters").
    ({'velocity_cutoff_hz': 0.0, 'acceleration_cutoff_hz': 0.0}, 'one_aitsm_T8: lost tracking'),
    # m_bar at its bound, 8 times the paper's, breaks the TDE condition m_bar < 2 M(q).
    ({'m_bar': [0.1, 0.1]}, 'one_aitsm_T8: lost tracking'),
    ({'gamma1': 1.5}, "refused: parameter 'gamma1' = 1.5 is out of range"),
])
def test_a_failed_run_scores_the_finite_penalty(change, phrase):
    ev = evaluate(dict(PARAMS['aitsm'], **change), SHORT['aitsm'], [ARM])
    assert ev.values == (PENALTY, PENALTY) and ev.maxe == PENALTY
    assert np.isfinite(ev.values).all()
    assert phrase in ev.failure
    assert len(ev.runs) <= 1  # it stopped at the first failed run


def _metrics(**changes):
    m = {'rmse_deg': np.array([0.1, 0.1]), 'maxe_deg': np.array([0.3, 0.3]),
         'chattering': np.array([0.2, 0.2]), 'saturated_fraction': np.array([0.0, 0.0]),
         'finite': True, 'diverged': False}
    m.update(changes)
    return m


@pytest.mark.parametrize('changes, phrase', [
    ({}, ''),
    ({'finite': False}, 'non-finite command or state'),
    ({'diverged': True}, 'diverged'),
    ({'chattering': np.array([np.nan, 0.1])}, 'a non-finite metric'),
    ({'maxe_deg': np.array([0.3, 15.01])}, 'lost tracking (MAXE 15 deg'),
    ({'maxe_deg': np.array([14.99, 0.3])}, ''),
    ({'saturated_fraction': np.array([0.0, 0.011])}, 'at the effort limit on 1.1% of the ticks'),
    ({'saturated_fraction': np.array([0.01, 0.0])}, ''),
])
def test_failure_rules(changes, phrase):
    spec = RunSpec('aitsm', 'one', 40.0)  # amplitude 30 deg: lost tracking above 15 deg
    got = _failure(spec, _metrics(**changes))
    assert (phrase in got) if phrase else got == ''


def test_robust_arms_are_seeded_and_within_the_spread():
    arms = robust_arms(ARM, 0.2, 3, seed=5)
    again = robust_arms(ARM, 0.2, 3, seed=5)
    assert len(arms) == 4 and arms[0] == (ARM, {})
    assert [a for a, _ in arms] == [a for a, _ in again]
    assert robust_arms(ARM, 0.2, 3, seed=6)[1][0] != arms[1][0]
    for arm, factors in arms[1:]:
        assert set(factors) == set(ROBUST_FIELDS)
        for name in ROBUST_FIELDS:
            f = np.asarray(factors[name])
            assert np.all((f >= 0.8) & (f <= 1.2))
            np.testing.assert_allclose(getattr(arm, name), np.asarray(getattr(ARM, name)) * f)
        # A link's inertia scales with its mass; nothing else changes.
        np.testing.assert_allclose(arm.link_inertias, np.asarray(ARM.link_inertias)
                                   * np.asarray(factors['link_masses']))
        same = {f.name for f in dataclasses.fields(ARM)} - set(ROBUST_FIELDS) - {'link_inertias'}
        assert all(getattr(arm, n) == getattr(ARM, n) for n in same)
    assert robust_arms(ARM, 0.0, 3) == [(ARM, {})]


def test_an_arm_set_scores_the_worst_case():
    arms = robust_arms(ARM, 0.3, 2, seed=1)
    one = [evaluate(PARAMS['itsm'], SHORT['itsm'][:1], [arm]) for arm, _ in arms]
    together = evaluate(PARAMS['itsm'], SHORT['itsm'][:1], arms)
    assert together.tracking == max(e.tracking for e in one)
    assert together.smoothness == max(e.smoothness for e in one)
    assert together.maxe == max(e.maxe for e in one)
    assert [e['arm'] for e in together.runs] == [0, 1, 2]
    assert len({e.tracking for e in one}) == 3  # the arms really differ


def test_nudged_gains_move_the_chattering_index_more_than_the_tracking():
    params, specs = PARAMS['itsm'], SHORT['itsm'][:1]
    exact = evaluate(params, specs, [ARM])
    nudged = np.array(nudged_spread('itsm', params, specs, [ARM], rel=1e-10, samples=3))
    assert nudged.shape == (3, 2)
    np.testing.assert_allclose(nudged[:, 0], exact.tracking, rtol=0.05)  # tracking: a hair
    assert not np.all(nudged == np.array(exact.values))  # the nudges did change the run
    again = np.array(nudged_spread('itsm', params, specs, [ARM], rel=1e-10, samples=3))
    np.testing.assert_array_equal(nudged, again)  # seeded


def test_replicas_score_the_mean_over_nudged_copies_of_the_gains():
    params, specs = PARAMS['aitsm'], SHORT['aitsm'][:1]
    copy = replica_params(params, 'aitsm', 1)
    factor = copy['k3'][0] / params['k3'][0]
    assert 0 < abs(factor - 1.0) <= 1e-10
    for name in ('alpha', 'mu1', 'mu2', 'theta_max', 'm_bar', 'gamma1'):  # one common factor
        np.testing.assert_allclose(np.divide(copy[name], params[name]), factor, rtol=1e-15)
    assert copy['eta'] == params['eta'] and copy['effort_limit'] == params['effort_limit']
    assert replica_params(params, 'aitsm', 0) is params
    one = evaluate(params, specs, [ARM])
    other = evaluate(copy, specs, [ARM])
    both = evaluate(params, specs, [ARM], replicas=2)
    np.testing.assert_allclose(both.values, np.mean([one.values, other.values], axis=0),
                               rtol=1e-12)
    assert [e['replica'] for e in both.runs] == [0, 1]
    # A gain set on the edge of a rule stays valid in every replica: theta0 = theta_max.
    edge = dict(params, theta0=list(params['theta_max']))
    assert not evaluate(edge, specs, [ARM], replicas=3).penalized
