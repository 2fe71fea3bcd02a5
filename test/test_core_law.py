"""The control laws against hand-computed values, an independent transcription and properties.

Hand-computed cases use one joint and gains chosen so that the fractional powers come out
round: gamma1 = 2/3 gives gamma2 = 1/2, and 0.008^(2/3) = 0.04, 0.04^(1/2) = 0.2.
"""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_law import ReferenceLaw

from aitsm_control.core import AITSM_SPECS, ITSM_SPECS, make_controller, make_gains
from aitsm_control.core.laws import (
    INTEGRAL_TERM_LIMIT,
    LAW_ABSURD,
    LAW_NONFINITE,
    LAW_OK,
    LAW_STATUS_NAMES,
)

DT = 0.01  # a coarse step keeps the hand arithmetic readable; eta = 2 dt gives d = 2


def one_joint_aitsm(**over):
    p = {'joint_names': ['j'], 'alpha': [1.0], 'beta': [1.0], 'gamma1': 2.0 / 3.0,
         'rho1': [2.0], 'rho2': [1.0], 'lambda': 0.5, 'mu1': [1.0], 'mu2': [2.0],
         'theta_max': [0.2], 'delta': [0.1], 'theta0': [0.1], 'k1': [1.0], 'k2': [5.0],
         'k3': [0.5], 'k4': [1.0], 'm_bar': [0.01], 'eta': 2 * DT, 'boundary': [0.5],
         'effort_limit': [100.0], 'velocity_cutoff_hz': 0.0, 'acceleration_cutoff_hz': 0.0}
    p.update(over)
    return p


def one_joint_itsm(**over):
    p = one_joint_aitsm()
    for key in ('rho2', 'lambda', 'mu1', 'mu2', 'theta_max', 'k2'):
        del p[key]
    p.update({'mu': [3.0], 'delta': [0.01], 'theta0': [4.0]})
    p.update(over)
    return p


def first_tick(ctrl):
    # q = q0 = 0, e = 0.04, de = dqd = 0.008 (dq = 0 on the first tick), no acceleration.
    ctrl.reset([0.0])
    return ctrl.step([0.0], [0.04], [0.008], [0.0])[0], ctrl.diagnostics()


def test_aitsm_first_tick_by_hand():
    tau, d = first_tick(make_controller('aitsm', one_joint_aitsm(), DT))
    g = 1.0 * 0.04 + 1.0 * 0.2  # alpha sig(de)^gamma1 + beta sig(e)^gamma2 = 0.24
    integral = DT * g  # 0.0024
    s = 0.008 + 1.0 * (1.0 + 5.0 * 0.1) * integral  # k_hat_prev = 1.5: s = 0.0116
    theta = 0.1 - DT * 2.0 * s  # interior, |s| <= delta: decay at mu2
    k_hat = 1.0 * (1.0 + 5.0 * theta)
    rho3_hat = 0.5 * (1.0 + 1.0 * theta)
    k_hat_dot = 1.0 * 5.0 * (theta - 0.1) / DT
    psi = k_hat * g + k_hat_dot * integral
    u = psi + 2.0 * s + 1.0 * np.sqrt(s) + rho3_hat * (s / 0.5)
    expected = {'e': 0.04, 'de': 0.008, 'integral': integral, 's': s, 'theta': theta,
                'k_hat': k_hat, 'rho3_hat': rho3_hat, 'k_hat_dot': k_hat_dot, 'psi': psi,
                'u': u, 'w_hat': 0.0, 'tau': 0.01 * u}
    for key, value in expected.items():
        np.testing.assert_allclose(d[key], [value], rtol=1e-12, atol=1e-15, err_msg=key)
    assert tau == pytest.approx(0.01 * u, rel=1e-12)


def test_itsm_first_tick_by_hand():
    tau, d = first_tick(make_controller('itsm', one_joint_itsm(), DT))
    g = 0.24
    integral = DT * g
    s = 0.008 + 1.0 * integral  # constant k1 = 1: s = 0.0104 > delta = 0.01
    theta = 4.0 + DT * 3.0 * s  # grows at mu
    a_hat = 0.5 * (1.0 + theta)
    u = 1.0 * g + 2.0 * s + a_hat * (s / 0.5)
    for key, value in {'s': s, 'theta': theta, 'rho3_hat': a_hat, 'k_hat': 1.0, 'u': u,
                       'tau': 0.01 * u}.items():
        np.testing.assert_allclose(d[key], [value], rtol=1e-12, err_msg=key)
    assert tau == pytest.approx(0.01 * u, rel=1e-12)


def test_itsm_theta_holds_inside_the_dead_zone():
    _, d = first_tick(make_controller('itsm', one_joint_itsm(delta=[0.02]), DT))
    np.testing.assert_array_equal(d['theta'], [4.0])


def test_adaptive_law_all_branches():
    # Four joints, one per branch of (9), all seeing the same s = 0.0116 of the first tick
    # (theta enters s through k_hat_prev, so k2 = 0 keeps s equal across joints).
    theta0 = [0.1, 0.1, 0.0, 0.2]
    delta = [0.001, 0.1, 0.1, 0.1]
    p = one_joint_aitsm()
    p = {k: (v * 4 if isinstance(v, list) else v) for k, v in p.items()}
    p.update({'joint_names': ['grow', 'decay', 'lower', 'upper'], 'theta0': theta0,
              'delta': delta, 'k2': [0.0] * 4})
    ctrl = make_controller('aitsm', p, DT)
    ctrl.reset(np.zeros(4))
    ctrl.step(np.zeros(4), np.full(4, 0.04), np.full(4, 0.008), np.zeros(4))
    s = 0.008 + 1.0 * DT * 0.24
    expected = [0.1 + DT * 1.0 * s,  # interior, |s| > delta: +mu1|s|
                0.1 - DT * 2.0 * s,  # interior, |s| <= delta: -mu2|s|
                0.0 + DT * 1.0 * s,  # at 0: mu1|s| sign(0.1 - 0) = +mu1|s|
                0.2 - DT * 1.0 * s]  # at theta_max: mu1|s| sign(0.1 - 0.2) = -mu1|s|
    np.testing.assert_allclose(ctrl.diagnostics()['theta'], expected, rtol=1e-12)


def test_theta_is_clipped_to_theta_max():
    # theta just below theta_max with a huge |s| would overshoot: it stops at theta_max.
    ctrl = make_controller('aitsm', one_joint_aitsm(theta0=[0.1999], delta=[1e-6]), DT)
    ctrl.reset([0.0])
    ctrl.step([0.0], [1.0], [5.0], [0.0])
    np.testing.assert_array_equal(ctrl.diagnostics()['theta'], [0.2])


def test_tde_term_with_d_2_on_a_parabola():
    # q = c k^2 has the exact second difference 2c/dt^2 over any delay: the TDE
    # acceleration must equal it once the history holds real samples (k >= 4).
    c = 1e-4
    ctrl = make_controller('aitsm', one_joint_aitsm(), DT)
    ctrl.reset([0.0])
    taus = []
    for k in range(10):
        taus.append(ctrl.step([c * k * k], [0.0], [0.0], [0.0])[0])
        d = ctrl.diagnostics()
        if k >= 4:
            np.testing.assert_allclose(d['ddq_delayed'], [2 * c / DT ** 2], rtol=1e-9)
            np.testing.assert_allclose(d['w_hat'], [taus[k - 2] - 0.01 * 2 * c / DT ** 2],
                                       rtol=1e-9)
    # Before that, q[k<0] = q0 = 0: at k = 1, (q1 - 2 q[-1] + q[-3]) = c.
    ctrl.reset([0.0])
    ctrl.step([0.0], [0.0], [0.0], [0.0])
    ctrl.step([c], [0.0], [0.0], [0.0])
    np.testing.assert_allclose(ctrl.diagnostics()['ddq_delayed'], [c / (2 * DT) ** 2],
                               rtol=1e-12)


def test_output_clip_and_the_clipped_torque_is_what_tde_remembers():
    ctrl = make_controller('aitsm', one_joint_aitsm(effort_limit=[0.02]), DT)
    ctrl.reset([0.0])
    q = [0.0]
    taus = [ctrl.step(q, [10.0], [0.0], [0.0])[0] for _ in range(3)]
    assert taus[0] == 0.02
    d = ctrl.diagnostics()
    assert d['saturated'][0] and d['tau_raw'][0] > 0.02
    # q constant: ddq = 0, so w_hat at tick 2 is exactly the clipped tau of tick 0.
    np.testing.assert_array_equal(d['w_hat'], [0.02])
    ctrl.reset([0.0])
    assert ctrl.step(q, [-10.0], [0.0], [0.0])[0] == -0.02


def random_params(kind, n, rng, filters):
    specs = AITSM_SPECS if kind == 'aitsm' else ITSM_SPECS
    p = {}
    for s in specs:
        if s.kind == 'per_joint':
            base = np.asarray(s.default, float).mean()
            p[s.name] = (base * rng.uniform(0.5, 1.5, n)).tolist()
        else:
            p[s.name] = s.default
    p['joint_names'] = [f'j{i}' for i in range(n)]
    if kind == 'aitsm':
        p['mu2'] = (np.asarray(p['mu1']) * rng.uniform(1.2, 3.0, n)).tolist()
        p['theta0'] = (np.asarray(p['theta_max']) * rng.uniform(0, 1, n)).tolist()
    p['velocity_cutoff_hz'], p['acceleration_cutoff_hz'] = (40.0, 25.0) if filters else (0.0, 0.0)
    return p


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
@pytest.mark.parametrize('n', [1, 2, 6])
@pytest.mark.parametrize('filters', [False, True])
def test_agrees_with_independent_transcription(kind, n, filters):
    rng = np.random.default_rng(1000 * n + filters)
    params = random_params(kind, n, rng, filters)
    dt = 0.001
    ctrl = make_controller(kind, params, dt)
    gains = make_gains(kind, params, dt)
    ref = ReferenceLaw(kind, {k: (np.asarray(v) if isinstance(v, list) else v)
                              for k, v in gains.to_mapping().items()}, dt)
    q0 = rng.normal(0, 0.1, n)
    ctrl.reset(q0)
    ref.reset(q0)
    q = q0.copy()
    for k in range(600):
        t = k * dt
        qd = 0.3 * np.sin(2 * np.pi * t / 2.0 + np.arange(n))
        dqd = 0.3 * 2 * np.pi / 2.0 * np.cos(2 * np.pi * t / 2.0 + np.arange(n))
        ddqd = -(2 * np.pi / 2.0) ** 2 * qd
        tau = ctrl.step(q, qd, dqd, ddqd)
        tau_ref = ref.step(q, qd, dqd, ddqd)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-9, atol=1e-12, err_msg=f'tick {k}')
        d = ctrl.diagnostics()
        for key in ('s', 'theta', 'k_hat', 'rho3_hat', 'w_hat', 'integral'):
            np.testing.assert_allclose(d[key], ref.last[key], rtol=1e-9, atol=1e-12,
                                       err_msg=f'{key} at tick {k}')
        # A crude plant: the joint follows the reference with noise, so every branch of
        # the adaptive law is visited.
        q = qd + rng.normal(0, 0.01, n)


finite = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False, allow_infinity=False)
moderate = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(['aitsm', 'itsm']),
       inputs=st.lists(st.tuples(finite, finite, finite, finite), min_size=1, max_size=8))
def test_tau_is_finite_and_within_limits_for_any_finite_input(kind, inputs):
    params = {s.name: s.default for s in (AITSM_SPECS if kind == 'aitsm' else ITSM_SPECS)}
    ctrl = make_controller(kind, params, 0.001)
    ctrl.reset([0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        for q, qd, dqd, ddqd in inputs:
            tau = ctrl.step([q, -q], [qd, qd], [dqd, -dqd], [ddqd, ddqd])
            assert np.all(np.isfinite(tau))
            assert np.all(np.abs(tau) <= ctrl.gains.effort_limit)


@settings(max_examples=60, deadline=None)
@given(inputs=st.lists(st.tuples(moderate, moderate, moderate, moderate), min_size=1,
                       max_size=30),
       theta0=st.floats(0.0, 0.2))
def test_theta_stays_within_bounds(inputs, theta0):
    params = {s.name: s.default for s in AITSM_SPECS}
    params['theta0'] = [theta0, 0.2 - theta0]
    ctrl = make_controller('aitsm', params, 0.001)
    ctrl.reset([0.0, 0.0])
    for q, qd, dqd, ddqd in inputs:
        ctrl.step([q, 0.1 * q], [qd, -qd], [dqd, 0.0], [ddqd, 0.0])
        theta = ctrl.diagnostics()['theta']
        assert np.all(theta >= 0.0) and np.all(theta <= 0.2)


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(['aitsm', 'itsm']),
       inputs=st.lists(st.tuples(moderate, moderate, moderate, moderate), min_size=1,
                       max_size=20))
def test_negating_every_input_negates_tau(kind, inputs):
    params = {s.name: s.default for s in (AITSM_SPECS if kind == 'aitsm' else ITSM_SPECS)}
    plus = make_controller(kind, params, 0.001)
    minus = make_controller(kind, params, 0.001)
    plus.reset([0.0, 0.0])
    minus.reset([0.0, 0.0])
    for q, qd, dqd, ddqd in inputs:
        x = [np.array([q, 0.5 * q]), np.array([qd, qd]), np.array([dqd, -dqd]),
             np.array([ddqd, 0.0])]
        tau_plus = plus.step(*x)
        tau_minus = minus.step(*[-v for v in x])
        np.testing.assert_array_equal(tau_minus, -tau_plus)


def run(ctrl, ticks, start=0):
    out = []
    for k in range(start, start + ticks):
        t = k * 0.001
        q = np.array([0.1 * np.sin(t), -0.05 * np.cos(2 * t)])
        out.append(ctrl.step(q, q + 0.01, [0.02, -0.01], [0.0, 0.0]))
    return np.array(out)


def defaults(kind):
    return {s.name: s.default for s in (AITSM_SPECS if kind == 'aitsm' else ITSM_SPECS)}


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_gain_swap_keeps_state(kind):
    a = make_controller(kind, defaults(kind), 0.001)
    b = make_controller(kind, defaults(kind), 0.001)
    a.reset([0.0, -0.05])
    b.reset([0.0, -0.05])
    run(a, 200)
    run(b, 200)
    # Swapping in an equal gain set changes nothing: the state carries over bit for bit.
    b.set_gains(make_gains(kind, defaults(kind), 0.001))
    np.testing.assert_array_equal(run(a, 50, 200), run(b, 50, 200))
    # Changing rho1 changes the next torque by exactly m_bar * delta_rho1 * s.
    a.set_gains(a.gains.replace(rho1=[2.8, 1.2]))
    tau_a = run(a, 1, 250)[0]
    tau_b = run(b, 1, 250)[0]
    s_before = b.diagnostics()['s']
    np.testing.assert_allclose(tau_a - tau_b, 0.012 * np.array([1.0, 0.0]) * s_before,
                               rtol=1e-9, atol=1e-15)


def test_gain_swap_refuses_structure_changes():
    ctrl = make_controller('aitsm', defaults('aitsm'), 0.001)
    with pytest.raises(ValueError, match="'eta' cannot change"):
        ctrl.set_gains(ctrl.gains.replace(eta=0.003))
    with pytest.raises(ValueError, match="'joint_names' cannot change"):
        ctrl.set_gains(ctrl.gains.replace(joint_names=['a', 'b']))
    with pytest.raises(TypeError):
        ctrl.set_gains(make_gains('itsm', defaults('itsm'), 0.001))


def test_smaller_theta_max_pulls_theta_inside():
    ctrl = make_controller('aitsm', defaults('aitsm'), 0.001)
    ctrl.reset([0.0, 0.0])
    for _ in range(500):  # large errors drive theta to theta_max
        ctrl.step([0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.0, 0.0])
    assert np.all(ctrl.diagnostics()['theta'] > 0.15)
    ctrl.set_gains(ctrl.gains.replace(theta_max=[0.1, 0.1], theta0=[0.0, 0.0]))
    ctrl.step([0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.0, 0.0])
    assert np.all(ctrl.diagnostics()['theta'] <= 0.1)


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_reset_restores_the_initial_behaviour(kind):
    ctrl = make_controller(kind, defaults(kind), 0.001)
    ctrl.reset([0.0, 0.0])
    first = run(ctrl, 100)
    run(ctrl, 300, 100)
    ctrl.reset([0.0, 0.0])
    np.testing.assert_array_equal(run(ctrl, 100), first)


def test_wrong_shapes_are_refused():
    ctrl = make_controller('aitsm', defaults('aitsm'), 0.001)
    with pytest.raises(ValueError, match=r'q0 has shape \(3,\)'):
        ctrl.reset([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'qd has shape \(1,\)'):
        ctrl.step([0.0, 0.0], [0.0], [0.0, 0.0], [0.0, 0.0])


def test_diagnostics_has_the_contract_keys():
    ctrl = make_controller('itsm', defaults('itsm'), 0.001)
    ctrl.reset([0.0, 0.0])
    ctrl.step([0.0, 0.0], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])
    d = ctrl.diagnostics()
    for key in ('s', 'theta', 'k_hat', 'rho3_hat', 'w_hat', 'tau'):
        assert d[key].shape == (2,)
    np.testing.assert_array_equal(d['k_hat'], [0.2, 0.4])


def test_reset_with_a_holding_torque_starts_bumpless():
    # With q constant and no error, the first command equals the torque the history was
    # filled with: the law takes over the drive's holding torque instead of dropping to 0.
    ctrl = make_controller('aitsm', defaults('aitsm'), 0.001)
    hold = np.array([10.15, 1.77])
    q0 = np.array([0.1, -0.1])
    ctrl.reset(q0, tau0=hold)
    np.testing.assert_allclose(ctrl.step(q0, q0, [0.0, 0.0], [0.0, 0.0]), hold, rtol=1e-12)
    ctrl.reset(q0)  # the plain reset: tau[k<0] = 0
    np.testing.assert_allclose(ctrl.step(q0, q0, [0.0, 0.0], [0.0, 0.0]), [0.0, 0.0],
                               atol=1e-12)
    ctrl.reset(q0, tau0=[100.0, -100.0])  # clipped to the limit
    np.testing.assert_allclose(ctrl.step(q0, q0, [0.0, 0.0], [0.0, 0.0]), [40.0, -40.0])
    with pytest.raises(ValueError, match='finite'):
        ctrl.reset(q0, tau0=[np.nan, 0.0])


# ----------------------------------------------------------------------------- guards


def test_integral_limit_by_hand():
    # INTEGRAL_TERM_LIMIT / k_hat_max: 2 / (k1 (1 + k2 theta_max)) and 2 / k1.
    aitsm = make_controller('aitsm', defaults('aitsm'), 0.001)
    np.testing.assert_allclose(aitsm.integral_limit, [2.0 / (0.2 * 2.0), 2.0 / (0.4 * 1.5)],
                               rtol=1e-15)
    itsm = make_controller('itsm', defaults('itsm'), 0.001)
    np.testing.assert_allclose(itsm.integral_limit, [2.0 / 0.2, 2.0 / 0.4], rtol=1e-15)


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_sustained_error_winds_the_integral_only_to_its_clamp(kind):
    # A joint held 1 rad away (a blocked arm) winds the integral up by dt*g every tick;
    # the clamp stops it at the bound, exactly, and the law stays healthy.
    ctrl = make_controller(kind, defaults(kind), 0.001)
    ctrl.reset([0.0, 0.0])
    bound = ctrl.integral_limit
    for _ in range(20000):
        ctrl.step([0.0, 0.0], [1.0, -1.0], [0.0, 0.0], [0.0, 0.0])
        assert ctrl.status == LAW_OK
    d = ctrl.diagnostics()
    np.testing.assert_array_equal(d['integral'], [bound[0], -bound[1]])
    assert d['integral_clamped'].all()
    assert np.all(np.abs(d['k_hat'] * d['integral']) <= INTEGRAL_TERM_LIMIT * (1 + 1e-12))


def test_clamp_releases_when_the_integrand_turns():
    ctrl = make_controller('aitsm', defaults('aitsm'), 0.001)
    ctrl.reset([0.0, 0.0])
    for _ in range(20000):
        ctrl.step([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    bound = ctrl.integral_limit
    # Error reversed: the integral leaves the bound by dt*g in the first tick.
    ctrl.step([0.0, 0.0], [-1.0, -1.0], [0.0, 0.0], [0.0, 0.0])
    d = ctrl.diagnostics()
    g = -np.array([1.0, 2.0])  # de = 0 (q constant), e = -1: beta sig(e)^gamma2 = -beta
    np.testing.assert_allclose(d['integral'], bound + 0.001 * g, rtol=1e-12)
    assert not d['integral_clamped'].any()


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
@pytest.mark.parametrize('q_bad, status', [(1e6, LAW_ABSURD), (1e308, LAW_NONFINITE)])
def test_absurd_sample_is_reported_zeroed_and_a_reset_resumes(kind, q_bad, status):
    ctrl = make_controller(kind, defaults(kind), 0.001)
    hold = np.array([10.0, 1.5])
    q0 = np.array([0.1, -0.1])
    ctrl.reset(q0, tau0=hold)
    for _ in range(5):
        tau = ctrl.step(q0, q0, [0.0, 0.0], [0.0, 0.0])
    assert ctrl.status == LAW_OK
    last_good = tau.copy()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        tau = ctrl.step([q_bad, 0.1], q0, [0.0, 0.0], [0.0, 0.0])
    assert ctrl.status == status
    np.testing.assert_array_equal(tau, [0.0, 0.0])
    np.testing.assert_array_equal(ctrl.diagnostics()['tau'], [0.0, 0.0])
    text = ctrl.status_text()
    assert text.startswith(LAW_STATUS_NAMES[status]) and 'joint1 s = ' in text
    assert 'joint2' not in text
    # The bumpless resume: reset at the current sample with the last healthy torque gives
    # the same command as a law that never saw the bad sample.
    ctrl.reset(q0, tau0=last_good)
    fresh = make_controller(kind, defaults(kind), 0.001)
    fresh.reset(q0, tau0=last_good)
    for _ in range(3):
        np.testing.assert_array_equal(ctrl.step(q0, q0, [0.0, 0.0], [0.0, 0.0]),
                                      fresh.step(q0, q0, [0.0, 0.0], [0.0, 0.0]))
        assert ctrl.status == LAW_OK


def test_raw_torque_beyond_a_hundred_limits_is_absurd():
    # One joint, k3 = 0 (no switching term): the first tick by hand commands
    # m_bar u = 0.01 * (psi + rho1 s + rho2 sqrt(s)); with effort_limit below 1/100 of it
    # the tick is a fault, and just above it is the clip.
    p = one_joint_aitsm(k3=[0.0])
    tau, d = first_tick(make_controller('aitsm', p, DT))
    raw = d['tau_raw'][0]
    assert raw > 0.0 and tau == raw
    over = make_controller('aitsm', one_joint_aitsm(k3=[0.0], effort_limit=[raw / 99.0]), DT)
    assert first_tick(over)[0] == raw / 99.0 and over.status == LAW_OK
    absurd = make_controller('aitsm', one_joint_aitsm(k3=[0.0], effort_limit=[raw / 101.0]),
                             DT)
    assert first_tick(absurd)[0] == 0.0 and absurd.status == LAW_ABSURD
    assert 'tau_raw' in absurd.status_text()


def test_itsm_switching_gain_beyond_the_drive_is_absurd():
    # Controller 2's theta only grows: under a sustained error A_hat rises until the
    # switching term alone, m_bar A_hat, exceeds the effort limit. That tick is a fault;
    # after the reset theta is theta0 again and the law is healthy.
    p = one_joint_itsm(effort_limit=[0.05], mu=[50.0])  # m_bar A_hat = 0.025 at theta0 = 4
    ctrl = make_controller('itsm', p, DT)
    ctrl.reset([0.0])
    for _ in range(10000):
        tau = ctrl.step([0.0], [1.0], [0.0], [0.0])
        if ctrl.status != LAW_OK:
            break
    assert ctrl.status == LAW_ABSURD and tau[0] == 0.0
    assert 'm_bar*rho3_hat' in ctrl.status_text()
    assert 0.01 * ctrl.diagnostics()['rho3_hat'][0] > 0.05
    ctrl.reset([0.0])
    ctrl.step([0.0], [1.0], [0.0], [0.0])
    assert ctrl.status == LAW_OK


@pytest.mark.parametrize('kind', ['aitsm', 'itsm'])
def test_guards_agree_with_the_independent_transcription(kind):
    # Bursts of absurd samples between sane ones, with a reset after every fault: the
    # compiled law and the transcription give the same status and torque on every tick.
    rng = np.random.default_rng(7)
    params = random_params(kind, 2, rng, filters=True)
    dt = 0.001
    ctrl = make_controller(kind, params, dt)
    ref = ReferenceLaw(kind, {k: (np.asarray(v) if isinstance(v, list) else v)
                              for k, v in make_gains(kind, params, dt).to_mapping().items()},
                       dt)
    ctrl.reset([0.0, 0.0])
    ref.reset([0.0, 0.0])
    faults = 0
    for k in range(3000):
        qd = np.array([0.3 * np.sin(k * dt), 2.5 * np.cos(k * dt / 3)])
        q = qd + rng.normal(0.0, 0.01, 2)
        if k % 500 in (100, 101):
            q = q + np.array([1e4, -3.0])  # an absurd burst: |s| dt > 1 rad on joint 1
        tau = ctrl.step(q, qd, [0.0, 0.0], [0.0, 0.0])
        tau_ref = ref.step(q, qd, np.zeros(2), np.zeros(2))
        assert ctrl.status == ref.status, f'tick {k}'
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-9, atol=1e-12, err_msg=f'tick {k}')
        np.testing.assert_allclose(ctrl.diagnostics()['integral'], ref.last['integral'],
                                   rtol=1e-9, atol=1e-12, err_msg=f'tick {k}')
        if ctrl.status != LAW_OK:
            faults += 1
            ctrl.reset(q)
            ref.reset(q)
    assert faults >= 12  # two bad samples and the step back, six bursts
