"""The search space of ``tune``: built from the spec table, every sample a valid gain set."""

import math
from pathlib import Path

import numpy as np
import optuna
import pytest

from aitsm_control.core import LAWS, SPECS, load_params_file, make_gains
from aitsm_control.core.gains import PER_JOINT, ParamSpec
from aitsm_control.tuning.space import (
    FIXED_BY_DEFAULT,
    RANGE_FACTOR,
    STRUCTURAL,
    SearchSpace,
    SpaceError,
    default_range,
)

REPO_ROOT = str(Path(__file__).resolve().parents[1])

optuna.logging.set_verbosity(optuna.logging.WARNING)
KINDS = ('aitsm', 'itsm', 'pid', 'tdc')


def _base(kind):
    return load_params_file(f'{REPO_ROOT}/config/{kind}.yaml')


def _samples(space, n, seed):
    """``n`` points drawn by optuna's random sampler through ``space.suggest``."""
    study = optuna.create_study(directions=['minimize'],
                                sampler=optuna.samplers.RandomSampler(seed=seed))
    out = []
    for _ in range(n):
        trial = study.ask()
        out.append(space.suggest(trial))
        study.tell(trial, 0.0)
    return out


@pytest.mark.parametrize('kind', KINDS)
def test_every_gain_but_the_fixed_ones_is_searched_per_joint(kind):
    space = SearchSpace(kind, _base(kind))
    gains = {s.name: s for s in SPECS[kind] if s.kind not in ('names', 'string')}
    held = FIXED_BY_DEFAULT + LAWS[kind].tune_held
    expected = [n for n in gains if n not in STRUCTURAL and n not in held]
    assert space.searched == expected
    dims = [(d.gain, d.joint) for d in space.dimensions]
    for name in expected:
        joints = [j for g, j in dims if g == name]
        assert joints == ([0, 1] if gains[name].kind == PER_JOINT else [None])


@pytest.mark.parametrize('kind', KINDS)
def test_default_ranges_are_a_factor_each_way_of_the_paper_value(kind):
    base = _base(kind)
    space = SearchSpace(kind, base)
    specs = {s.name: s for s in SPECS[kind]}
    for d in space.dimensions:
        if d.share:
            assert (d.lo, d.hi, d.log) == (0.0, 1.0, False)
            continue
        spec = specs[d.gain]
        paper = base[d.gain] if d.joint is None else base[d.gain][d.joint]
        if d.gain in LAWS[kind].tune_ranges:  # the law's own default range
            assert (d.lo, d.hi, d.log) == LAWS[kind].tune_ranges[d.gain]
        elif (spec.lower, spec.upper) == (0.0, 1.0):  # a fractional power: 5 % in from each end
            assert (d.lo, d.hi, d.log) == pytest.approx((0.05, 0.95, False))
        else:
            assert d.log
            assert d.lo == pytest.approx(max(paper / RANGE_FACTOR, spec.lower or 0.0))
            assert d.hi == pytest.approx(paper * RANGE_FACTOR if spec.upper is None
                                         else min(paper * RANGE_FACTOR, spec.upper))
        assert spec.in_range(np.array([d.lo, d.hi])).all(), d


def test_a_spec_upper_bound_caps_the_default_range():
    spec = ParamSpec('k3', PER_JOINT, 'rad/s^2', 'x', [0.5, 0.5], lower=0.0, upper=2.0)
    r = default_range(spec, 0.5)
    assert (r.lo, r.hi, r.log) == (0.05, 2.0, True)
    open_top = ParamSpec('k3', PER_JOINT, 'rad/s^2', 'x', [0.5, 0.5], lower=0.0, upper=2.0,
                         upper_open=True)
    assert default_range(open_top, 0.5).hi == math.nextafter(2.0, 0.0)


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('space_args, fix_args', [
    ({}, {}),
    ({'mu1': '1:40', 'mu2': '2:50'}, {}),
    ({}, {'mu1': 20.0}),          # mu2 must then be sampled above 20
    ({}, {'mu2': [3.0, 5.0]}),    # mu1 below 3 and 5
    ({}, {'theta_max': 0.05}),    # theta0 below 0.05
    ({'theta0': '0.1:0.5'}, {}),  # theta_max at least 0.1
    ({'velocity_cutoff_hz': '2:100', 'acceleration_cutoff_hz': '2:40'}, {}),
    ({}, {'effort_limit': 2.0}),  # the switching rule caps k3 on most samples
])
def test_every_sample_is_a_valid_gain_set(kind, space_args, fix_args):
    names = {s.name for s in SPECS[kind]}
    space_args = {k: v for k, v in space_args.items() if k in names}
    fix_args = {k: v for k, v in fix_args.items() if k in names}
    space = SearchSpace(kind, _base(kind), space_args, fix_args)
    for gains in _samples(space, 200, seed=7):
        params = space.to_params(gains, check=False)
        make_gains(kind, params, 1e-3)  # raises on any refusal
        for name, value in fix_args.items():
            np.testing.assert_allclose(params[name], value)
        if kind in ('aitsm', 'itsm'):
            # The switching term within the drive: m_bar k3 (1 + k4 theta) <= effort_limit.
            theta = params['theta_max' if kind == 'aitsm' else 'theta0']
            amplitude = np.multiply(params['m_bar'], params['k3']) * (
                1.0 + np.multiply(params['k4'], theta))
            assert np.all(amplitude <= np.asarray(params['effort_limit'])), amplitude
        for d in space.dimensions:
            if d.share:
                continue
            x = gains[d.gain] if d.joint is None else gains[d.gain][d.joint]
            assert d.lo <= x <= d.hi


def test_the_ordered_pairs_span_their_ranges():
    space = SearchSpace('aitsm', _base('aitsm'))
    points = _samples(space, 400, seed=3)
    mu1 = np.array([p['mu1'] for p in points])
    mu2 = np.array([p['mu2'] for p in points])
    theta0 = np.array([p['theta0'] for p in points])
    theta_max = np.array([p['theta_max'] for p in points])
    assert np.all(mu2 > mu1) and np.all(theta0 <= theta_max) and np.all(theta0 >= 0)
    # mu2 reaches the top of its default range, 10 x the paper's (9, 12).
    assert np.all(mu2 <= [90.0, 120.0]) and np.any(mu2[:, 0] > 45.0)
    assert np.any(theta0 / theta_max > 0.9) and np.any(theta0 / theta_max < 0.1)


@pytest.mark.parametrize('kind', KINDS)
def test_the_paper_point_round_trips(kind):
    base = _base(kind)
    space = SearchSpace(kind, base)
    values = space.encode({})
    assert set(values) == {d.param_name for d in space.dimensions}
    gains = space.gains_from(values)
    for name, value in gains.items():  # to the last bit: the loop is sensitive to it
        assert value == base[name], name


def test_fixed_and_narrowed_gains():
    space = SearchSpace('aitsm', _base('aitsm'), {'rho1': '0.1:1,0.2:2', 'k3': '0.1:2'},
                        {'m_bar': 0.01, 'k4': [1.5, 2.5]})
    assert 'm_bar' not in space.searched and 'k4' not in space.searched
    rho1 = [d for d in space.dimensions if d.gain == 'rho1']
    assert [(d.lo, d.hi, d.log) for d in rho1] == [(0.1, 1.0, True), (0.2, 2.0, True)]
    # k3 is sampled within its range, below the cap of the switching rule (far above 2 here).
    assert [(r.lo, r.hi) for r in space.ranges['k3']] == [(0.1, 2.0), (0.1, 2.0)]
    values = space.encode({'k3': [0.5, 0.5], 'rho1': [0.3, 0.4]})
    assert values['k3[1]:u'] == pytest.approx(np.log(0.5 / 0.1) / np.log(2.0 / 0.1))
    params = space.to_params(space.gains_from(values))
    np.testing.assert_allclose(params['k3'], [0.5, 0.5])
    assert params['m_bar'] == [0.01, 0.01] and params['k4'] == [1.5, 2.5]
    assert params['effort_limit'] == [40.0, 40.0]  # a safety limit: never searched


def test_the_switching_rule_caps_k3():
    # effort_limit 0.02 N m: m_bar k3 (1 + k4 theta0) <= 0.02 leaves k3 below its range.
    space = SearchSpace('itsm', _base('itsm'), {}, {'effort_limit': 0.02, 'm_bar': 0.01,
                                                     'k4': 1.0, 'theta0': 3.0})
    gains = space.gains_from({d.param_name: 1.0 for d in space.dimensions})
    np.testing.assert_allclose(gains['k3'], 0.02 * (1 - 1e-6) / (0.01 * 4.0))


@pytest.mark.parametrize('space_args, fix_args, phrase', [
    ({'k9': '0:1'}, {}, "--space k9: not a gain of controller_type 'aitsm'"),
    ({}, {'mu': 0.1}, "--fix mu: not a gain of controller_type 'aitsm'"),
    ({'eta': '0.001:0.004'}, {}, '--space eta: structural'),
    ({}, {'joint_names': ['a', 'b']}, '--fix joint_names: not a gain'),
    ({'effort_limit': '10:40'}, {}, '--space effort_limit: a safety limit, not a gain'),
    ({'gamma1': '0.5:1.5'}, {}, '--space gamma1=0.5:1.5 is outside the valid range: gamma1 '
     'must be in (0, 1)'),
    ({'k1': '-1:1'}, {}, '--space k1=-1:1 is outside the valid range: k1 must be in '),
    ({'k3': '0:1'}, {}, 'k3 is searched log-uniformly, so LO must be > 0'),
    ({'k3': '2:1'}, {}, '--space k3=2:1: need finite LO < HI'),
    ({'k3': 'a:b'}, {}, '--space k3=a:b: LO and HI must be numbers'),
    ({'k3': '1-2'}, {}, '--space k3=1-2: expected LO:HI'),
    ({'gamma1': '0.2:0.4,0.3:0.5'}, {}, '--space gamma1: a scalar gain takes one LO:HI'),
    ({'velocity_cutoff_hz': '1:600'}, {}, 'below the Nyquist frequency 500 Hz'),
    ({'k3': '0.1:1'}, {'k3': 0.5}, 'k3: given to both --space and --fix'),
    ({}, {'gamma1': 2.0}, "--fix gamma1: parameter 'gamma1' = 2.0 is out of range"),
    ({}, {'k1': [0.1, 0.2, 0.3]}, "--fix k1: parameter 'k1' = [0.1, 0.2, 0.3] has 3 values"),
    ({'mu2': '1:5'}, {'mu1': 6.0}, 'has no value above the fixed mu1 = 6'),
    ({'mu1': '10:40'}, {'mu2': 5.0}, 'leaves no room below mu2 <= 5'),
    ({}, {'theta0': 0.5, 'theta_max': 0.2}, 'must satisfy 0 <= theta0 <= theta_max'),
])
def test_bad_entries_are_refused_with_the_rule(space_args, fix_args, phrase):
    with pytest.raises(SpaceError) as info:
        SearchSpace('aitsm', _base('aitsm'), space_args, fix_args)
    assert phrase in str(info.value)
