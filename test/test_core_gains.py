"""Validation of gain sets and params files: every bad value is refused, naming the key."""

from pathlib import Path

import numpy as np
import pytest

from aitsm_control.core import (
    AITSM_SPECS,
    ITSM_SPECS,
    SPECS,
    AitsmGains,
    ItsmGains,
    load_params_file,
    make_controller,
    make_gains,
)

CONFIG = Path(__file__).resolve().parent.parent / 'config'
DT = 0.001


@pytest.fixture
def aitsm_params():
    return load_params_file(CONFIG / 'aitsm.yaml')


@pytest.fixture
def itsm_params():
    return load_params_file(CONFIG / 'itsm.yaml')


def test_shipped_aitsm_file_holds_the_papers_gains(aitsm_params):
    g = make_gains('aitsm', aitsm_params, DT)
    assert isinstance(g, AitsmGains)
    paper = {
        'alpha': [2, 2], 'beta': [1, 2], 'rho1': [1.8, 1.2], 'rho2': [0.35, 0.25],
        'mu1': [4.5, 9], 'mu2': [9, 12], 'theta_max': [0.2, 0.2], 'delta': [0.025, 0.03],
        'k1': [0.2, 0.4], 'k2': [5, 2.5], 'k3': [0.5, 0.5], 'k4': [1, 1],
        'm_bar': [0.012, 0.012], 'theta0': [0, 0], 'boundary': [0.06, 0.06],
    }
    for name, value in paper.items():
        np.testing.assert_allclose(getattr(g, name), value, rtol=0, err_msg=name)
    assert g.gamma1 == 0.8 and g.lam == 0.8 and g.eta == 0.002
    assert g.delay_ticks == 2
    assert g.gamma2 == pytest.approx(0.8 / 1.2, rel=1e-15)
    # The spec table's paper values are the same numbers.
    for spec in AITSM_SPECS:
        if spec.name in paper:
            np.testing.assert_allclose(spec.paper, paper[spec.name], err_msg=spec.name)


def test_shipped_itsm_file_holds_controller_2_gains(itsm_params):
    g = make_gains('itsm', itsm_params, DT)
    assert isinstance(g, ItsmGains)
    np.testing.assert_allclose(g.mu, [0.02, 0.1])
    np.testing.assert_allclose(g.delta, [0.035, 0.04])
    np.testing.assert_allclose(g.theta0, [4.0, 3.0])
    np.testing.assert_allclose(g.k1, [0.2, 0.4])


def test_spec_defaults_build_valid_gains():
    for kind, specs in SPECS.items():
        make_gains(kind, {s.name: s.default for s in specs}, DT)


@pytest.mark.parametrize('key, value, fragment', [
    ('gamma1', 1.0, r"'gamma1' = 1.0 is out of range: must be in \(0, 1\)"),
    ('gamma1', 0.0, r"'gamma1'.*\(0, 1\)"),
    ('lambda', 1.2, r"'lambda'.*\(0, 1\)"),
    ('alpha', [2.0], r"'alpha'.* has 1 values, expected 2"),
    ('alpha', [2.0, 2.0, 2.0], r"'alpha'.* has 3 values, expected 2"),
    ('beta', [1.0, -2.0], r"'beta'.*in \(0, 100\]"),
    ('mu1', [4.5, 0.0], r"'mu1'.*in \(0, 1000\]"),
    ('mu2', [9.0, 5.0], r"'mu2'.*mu2 > mu1"),
    ('mu2', [4.5, 12.0], r"'mu2'.*mu2 > mu1"),
    ('theta_max', [0.2, 0.0], r"'theta_max'.*in \(0, 10\]"),
    ('theta0', [0.3, 0.0], r"'theta0'.*theta0 <= theta_max"),
    ('theta0', [-0.1, 0.0], r"'theta0'.*in \[0, 10\]"),
    ('boundary', [0.0, 0.06], r"'boundary'.*in \(0, 100\]"),
    ('effort_limit', [40.0, -1.0], r"'effort_limit'.*in \(0, 10000\]"),
    ('m_bar', [0.012, 0.0], r"'m_bar'.*in \(0, 1000\]"),
    ('eta', 0.0025, r"'eta'.*whole multiple"),
    ('eta', 0.0, r"'eta'.*in \(0, 0.1\]"),
    # Upper bounds: a finite but absurd value is refused, naming the rule.
    ('alpha', [1e300, 2.0], r"'alpha' = \[1e\+300, 2.0\] is out of range.*\(0, 100\]"),
    ('rho1', [1e6, 1.2], r"'rho1'.*\[0, 1000\]"),
    ('m_bar', [2000.0, 0.012], r"'m_bar'.*\(0, 1000\]"),
    ('k1', [11.0, 0.4], r"'k1'.*\(0, 10\]"),
    ('effort_limit', [1e300, 40.0], r"'effort_limit'.*\(0, 10000\]"),
    ('eta', 1e300, r"'eta'.*\(0, 0.1\]"),
    ('mu2', [9.0, 1001.0], r"'mu2'.*\(0, 1000\]"),
    ('k3', [10.5, 0.5], r"'k3'.*\[0, 10\]"),
    # The switching term alone beyond the drive: 0.012 * 0.5 * (1 + 0.2) = 0.0072 > 0.007 N m.
    ('effort_limit', [0.007, 40.0], r"'k3'.*m_bar k3 \(1 \+ k4 theta_max\) <= effort_limit"),
    ('velocity_cutoff_hz', 500.0, r"'velocity_cutoff_hz'.*Nyquist"),
    ('acceleration_cutoff_hz', -1.0, r"'acceleration_cutoff_hz'.*>= 0"),
    ('alpha', 'abc', r"'alpha' = 'abc': expected a list of 2 numbers"),
    ('alpha', ['2', 2.0], r"'alpha'.*expected a list of 2 numbers"),
    ('gamma1', 'fast', r"'gamma1' = 'fast': expected a number"),
    ('gamma1', True, r"'gamma1' = True: expected a number"),
    ('k1', [np.nan, 0.4], r"'k1'.*out of range"),
    ('joint_names', ['j1', 'j1'], r"'joint_names'.*distinct"),
    ('joint_names', 'joint1', r"'joint_names'.*list of joint names"),
])
def test_bad_aitsm_values_are_refused_naming_the_key(aitsm_params, key, value, fragment):
    aitsm_params[key] = value
    with pytest.raises(ValueError, match=fragment):
        make_gains('aitsm', aitsm_params, DT)


def test_missing_key_is_named(aitsm_params):
    del aitsm_params['k2']
    with pytest.raises(ValueError, match=r"missing parameter\(s\) 'k2'"):
        make_controller('aitsm', aitsm_params, DT)


def test_unknown_kind_is_refused(aitsm_params):
    with pytest.raises(ValueError, match="unknown controller kind 'lqr'"):
        make_controller('lqr', aitsm_params, DT)


def test_itsm_rules(itsm_params):
    itsm_params['mu'] = [0.02, -0.1]
    with pytest.raises(ValueError, match=r"'mu'.*\(0, 1000\]"):
        make_gains('itsm', itsm_params, DT)
    # Controller 2's switching term at theta0: 0.1 * 10 * (1 + 40) = 41 > 40 N m.
    itsm_params['mu'] = [0.02, 0.1]
    itsm_params.update(m_bar=[0.1, 0.012], k3=[10.0, 0.5], theta0=[40.0, 3.0])
    with pytest.raises(ValueError, match=r"'k3'.*m_bar k3 \(1 \+ k4 theta0\)"):
        make_gains('itsm', itsm_params, DT)
    itsm_params['theta0'] = [39.0, 3.0]  # 40 N m: accepted
    make_gains('itsm', itsm_params, DT)


def test_joint_count_follows_joint_names(aitsm_params):
    # Six joints: every per-joint list must then have six values.
    aitsm_params['joint_names'] = [f'j{i}' for i in range(6)]
    with pytest.raises(ValueError, match='expected 6'):
        make_gains('aitsm', aitsm_params, DT)
    for spec in AITSM_SPECS:
        if spec.kind == 'per_joint':
            aitsm_params[spec.name] = [aitsm_params[spec.name][0]] * 6
    assert make_gains('aitsm', aitsm_params, DT).n_joints == 6


def test_gains_are_immutable_and_replace_validates(aitsm_params):
    g = make_gains('aitsm', aitsm_params, DT)
    with pytest.raises(AttributeError):
        g.k1 = np.array([1.0, 1.0])
    with pytest.raises(ValueError):
        g.k1[0] = 5.0  # read-only array
    g2 = g.replace(k1=[0.3, 0.4])
    np.testing.assert_allclose(g2.k1, [0.3, 0.4])
    np.testing.assert_allclose(g.k1, [0.2, 0.4])
    with pytest.raises(ValueError, match='gamma1'):
        g.replace(gamma1=2.0)
    assert make_gains('aitsm', g.to_mapping(), DT).to_mapping() == g.to_mapping()


def test_spec_range_text():
    by_name = {s.name: s for s in AITSM_SPECS + ITSM_SPECS}
    assert by_name['gamma1'].range_text() == '(0, 1)'
    assert by_name['rho1'].range_text() == '[0, 1000]'
    assert by_name['k1'].range_text() == '(0, 10]'
    assert by_name['m_bar'].range_text() == '(0, 1000]'


def test_params_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match='nope.yaml'):
        load_params_file(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller: [unclosed\n')
    with pytest.raises(ValueError, match='bad.yaml: not valid YAML'):
        load_params_file(bad)
    flat = tmp_path / 'flat.yaml'
    flat.write_text('controller:\n  k1: [1, 2]\n')
    with pytest.raises(ValueError, match='ros__parameters'):
        load_params_file(flat)
    two = tmp_path / 'two.yaml'
    two.write_text('a:\n  ros__parameters: {}\nb:\n  ros__parameters: {}\n')
    with pytest.raises(ValueError, match='name the one'):
        load_params_file(two)
    assert load_params_file(two, 'b') == {}


def test_non_numeric_yaml_value_is_named(tmp_path):
    text = (CONFIG / 'aitsm.yaml').read_text().replace('k2: [5.0, 2.5]', 'k2: [five, 2.5]')
    path = tmp_path / 'typo.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=r"'k2' = \['five', 2.5\]"):
        make_controller('aitsm', load_params_file(path), DT)


def test_params_file_wildcard_node_names(tmp_path):
    path = tmp_path / 'wild.yaml'
    path.write_text('/**:\n  ros__parameters: {use_sim_time: true, k1: [1.0, 1.0]}\n'
                    '/**/controller:\n  ros__parameters: {k1: [0.2, 0.4]}\n'
                    'simulator:\n  ros__parameters: {payload_kg: 0.5}\n')
    assert load_params_file(path, 'controller') == {'use_sim_time': True, 'k1': [0.2, 0.4]}
    assert load_params_file(path, 'simulator') == {'use_sim_time': True, 'k1': [1.0, 1.0],
                                                   'payload_kg': 0.5}
    with pytest.raises(ValueError, match="no entry for node 'recorder'"):
        load_params_file(_write(tmp_path / 'one.yaml', 'simulator:\n  ros__parameters: {}\n'),
                         'recorder')


def _write(path, text):
    path.write_text(text)
    return path
