"""The ``pid`` and ``tdc`` laws against hand-computed steps, and the law registry.

The PID cases follow control_toolbox's ``Pid::compute_command`` (Jazzy): ``dt == 0`` returns
the previous command and changes nothing, the integral term is clamped in every strategy,
back calculation feeds ``(cmd - cmd_unsat) / tracking_time_constant`` back, conditional
integration holds while saturated in the error's direction, an error of exactly 0 does not
integrate, a non-finite error gives NaN.
"""

import math

import numpy as np
import pytest

from aitsm_control.core import LAWS, get_law, make_controller, make_gains
from aitsm_control.core.law_pid import (
    BACK_CALCULATION,
    CONDITIONAL_INTEGRATION,
    NONE,
    pid_compute,
    tracking_time_constant,
)
from aitsm_control.core.laws import LAW_NONFINITE, LAW_OK

INF = math.inf


def _pid(error, error_dot, dt, i_term=0.0, cmd_prev=0.0, p=2.0, i=3.0, d=0.5, i_max=INF,
         i_min=-INF, u_max=10.0, u_min=-10.0, strategy=NONE, trk=1.0):
    return pid_compute(p, i, d, i_max, i_min, u_max, u_min, strategy, trk, error, error_dot,
                       dt, i_term, cmd_prev)


# ----------------------------------------------------------------------------- pid_compute


def test_a_step_uses_the_integral_term_before_its_update():
    # cmd = 2 * 0.1 + 0.4 + 0.5 * -0.2 = 0.5; i_term += 0.01 * 3 * 0.1.
    cmd, unsat, i_term = _pid(0.1, -0.2, 0.01, i_term=0.4)
    np.testing.assert_allclose([cmd, unsat, i_term], [0.5, 0.5, 0.403], rtol=0, atol=1e-15)


def test_dt_zero_returns_the_previous_command_and_changes_nothing():
    assert _pid(0.1, -0.2, 0.0, i_term=0.4, cmd_prev=1.25) == (1.25, 1.25, 0.4)


def test_negative_dt_is_an_error():
    with pytest.raises(ValueError, match='negative dt'):
        _pid(0.1, 0.0, -0.001)


def test_the_integral_clamp_acts_in_every_strategy():
    for strategy in (NONE, BACK_CALCULATION, CONDITIONAL_INTEGRATION):
        _, _, up = _pid(0.1, 0.0, 0.01, i_term=0.4, i_max=0.401, strategy=strategy)
        _, _, down = _pid(-0.1, 0.0, 0.01, i_term=-0.4, i_min=-0.401, strategy=strategy)
        assert (up, down) == (0.401, -0.401)


def test_the_output_clamp():
    cmd, unsat, _ = _pid(10.0, 0.0, 0.01, u_max=1.0)
    assert (cmd, unsat) == (1.0, 20.0)


def test_back_calculation_feeds_the_saturation_back():
    # p = 10, i = 2, d = 0: cmd_unsat = 5, cmd = 1; i_term = 0.1 (2 * 0.5 + (1 - 5) / 5).
    trk = float(tracking_time_constant(_Gains(p=10.0, i=2.0, d=0.0))[0])
    assert trk == 5.0  # p / i where d = 0
    cmd, unsat, i_term = _pid(0.5, 0.0, 0.1, p=10.0, i=2.0, d=0.0, u_max=1.0,
                              strategy=BACK_CALCULATION, trk=trk)
    assert (cmd, unsat) == (1.0, 5.0)
    np.testing.assert_allclose(i_term, 0.02, rtol=0, atol=1e-15)
    # Not saturated: the plain integral.
    _, _, i_term = _pid(0.05, 0.0, 0.1, p=10.0, i=2.0, d=0.0, u_max=1.0,
                        strategy=BACK_CALCULATION, trk=trk)
    np.testing.assert_allclose(i_term, 0.01, rtol=0, atol=1e-15)


def test_back_calculation_default_time_constant_with_d():
    assert float(tracking_time_constant(_Gains(p=1.0, i=4.0, d=9.0))[0]) == 1.5  # sqrt(d/i)
    assert float(tracking_time_constant(_Gains(p=1.0, i=4.0, d=9.0, tc=0.3))[0]) == 0.3


def test_conditional_integration_holds_while_saturated_in_the_error_direction():
    held = _pid(0.5, 0.0, 0.1, p=10.0, i=2.0, d=0.0, u_max=1.0,
                strategy=CONDITIONAL_INTEGRATION, i_term=0.25)
    assert held[2] == 0.25
    # Saturated but the error points back: integrates (cmd_unsat = 10 * -0.5 + 8 = 3 > 1).
    back = _pid(-0.5, 0.0, 0.1, p=10.0, i=2.0, d=0.0, u_max=1.0,
                strategy=CONDITIONAL_INTEGRATION, i_term=8.0)
    assert back[:2] == (1.0, 3.0)
    np.testing.assert_allclose(back[2], 8.0 + 0.1 * 2.0 * -0.5, rtol=0, atol=1e-15)


def test_an_error_of_zero_does_not_integrate():
    # control_toolbox's error dead band (machine epsilon): even back calculation holds.
    cmd, unsat, i_term = _pid(0.0, 0.0, 0.1, i_term=20.0, u_max=1.0,
                              strategy=BACK_CALCULATION)
    assert (cmd, unsat, i_term) == (1.0, 20.0, 20.0)


def test_a_non_finite_error_gives_nan_and_keeps_the_integral():
    cmd, unsat, i_term = _pid(math.nan, 0.0, 0.01, i_term=0.4)
    assert math.isnan(cmd) and math.isnan(unsat) and i_term == 0.4


class _Gains:
    def __init__(self, p, i, d, tc=0.0):
        self.p, self.i, self.d = (np.array([x]) for x in (p, i, d))
        self.tracking_time_constant = np.array([tc])


# ----------------------------------------------------------------------------- the pid law


def _pid_params(**changes):
    params = LAWS['pid'].defaults(['j1', 'j2'])
    params.update(p=[2.0, 4.0], i=[3.0, 0.0], d=[0.5, 0.25], velocity_cutoff_hz=0.0,
                  ff_velocity_scale=[0.1, 0.0], effort_limit=[100.0, 100.0])
    params.update(changes)
    return params


def test_pid_law_steps_as_jtc_computes_them():
    dt = 0.01
    law = make_controller('pid', _pid_params(), dt)
    # Tick 0: dq = 0 (first tick), e = (0.1, -0.2), de = dqd = (0.2, 0.4).
    tau = law.step([0.0, 0.0], [0.1, -0.2], [0.2, 0.4], [0.0, 0.0])
    expected0 = [0.1 * 0.2 + 2.0 * 0.1 + 0.5 * 0.2, 4.0 * -0.2 + 0.25 * 0.4]
    np.testing.assert_allclose(tau, expected0, rtol=0, atol=1e-15)
    diag = law.diagnostics()
    np.testing.assert_allclose(diag['integral'], [dt * 3.0 * 0.1, 0.0], rtol=0, atol=1e-15)
    # Tick 1: dq = (q1 - q0) / dt = (1, -1); the integral term of tick 0 in the command.
    tau = law.step([0.01, -0.01], [0.1, -0.2], [0.2, 0.4], [5.0, 5.0])
    e, de = np.array([0.09, -0.19]), np.array([0.2 - 1.0, 0.4 + 1.0])
    expected1 = (np.array([0.1 * 0.2, 0.0]) + np.array([2.0, 4.0]) * e
                 + np.array([dt * 3.0 * 0.1, 0.0]) + np.array([0.5, 0.25]) * de)
    np.testing.assert_allclose(tau, expected1, rtol=0, atol=1e-14)
    assert law.status == LAW_OK


def test_pid_reset_with_the_drive_torque_is_bumpless_and_plain_reset_is_pid_reset():
    law = make_controller('pid', _pid_params(i_clamp_max=[2.0, 40.0]), 0.01)
    law.reset([0.0, 0.0], tau0=[3.0, -1.5])
    # The integral term starts at tau0, within its clamp: 2 on joint 1.
    np.testing.assert_allclose(law.step([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]),
                               [2.0, -1.5], rtol=0, atol=0)
    law.reset([0.0, 0.0])
    np.testing.assert_array_equal(law.step([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]),
                                  [0.0, 0.0])


def test_pid_output_saturates_at_the_effort_limit_and_anti_windup_acts_on_it():
    params = _pid_params(effort_limit=[1.0, 1.0], antiwindup_strategy='conditional_integration',
                         ff_velocity_scale=[0.0, 0.0])
    law = make_controller('pid', params, 0.01)
    for _ in range(5):
        tau = law.step([0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    assert tau[0] == 1.0
    assert law.diagnostics()['integral'][0] == 0.0  # held while saturated
    plain = make_controller('pid', dict(params, antiwindup_strategy='none'), 0.01)
    for _ in range(5):
        plain.step([0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(plain.diagnostics()['integral'][0], 5 * 0.01 * 3.0, rtol=1e-15)


def test_pid_gains_swap_whole_and_keep_the_integral_within_new_clamps():
    law = make_controller('pid', _pid_params(), 0.01)
    for _ in range(3):
        law.step([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0])
    before = law.diagnostics()['integral'][0]
    np.testing.assert_allclose(before, 3 * 0.01 * 3.0, rtol=1e-15)
    law.set_gains(law.gains.replace(i_clamp_max=[0.05, 40.0]))
    tau = law.step([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(tau[0], 0.05, rtol=0, atol=1e-15)  # e = de = 0: i_term only


def test_pid_non_finite_sample_faults_with_zero_effort():
    law = make_controller('pid', _pid_params(), 0.01)
    tau = law.step([math.nan, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    assert law.status == LAW_NONFINITE
    np.testing.assert_array_equal(tau, [0.0, 0.0])


def test_pid_refuses_back_calculation_without_a_time_constant():
    with pytest.raises(ValueError, match="'tracking_time_constant'.*back_calculation"):
        make_gains('pid', _pid_params(p=[0.0, 4.0], d=[0.0, 0.25],
                                      antiwindup_strategy='back_calculation'), 0.01)
    with pytest.raises(ValueError, match="'antiwindup_strategy' = 'legacy'"):
        make_gains('pid', _pid_params(antiwindup_strategy='legacy'), 0.01)


# ----------------------------------------------------------------------------- the tdc law


def test_tdc_law_steps_by_hand():
    params = LAWS['tdc'].defaults(['j1'])
    params.update(kp=[100.0], kd=[20.0], m_bar=[0.5], eta=0.002, effort_limit=[1000.0],
                  velocity_cutoff_hz=0.0, acceleration_cutoff_hz=0.0)
    law = make_controller('tdc', params, 0.001)
    law.reset([0.0], tau0=[1.0])
    # Tick 0: dq = 0, e = 0.009, u = 0.5 + 100 * 0.009 = 1.4; ddq = 0.001 / 0.002^2 = 250;
    # w_hat = 1 - 0.5 * 250 = -124; tau = 0.5 * 1.4 - 124.
    tau = law.step([0.001], [0.01], [0.0], [0.5])
    np.testing.assert_allclose(tau, [0.7 - 124.0], rtol=1e-12)
    d = law.diagnostics()
    np.testing.assert_allclose([d['u'][0], d['ddq_delayed'][0], d['w_hat'][0]],
                               [1.4, 250.0, -124.0], rtol=1e-12)
    # Tick 1: dq = 1, de = -1, e = 0.008, u = 0.5 - 20 + 0.8; ddq = 0.002 / 4e-6 = 500,
    # tau(t - eta) = 1 (the reset's): w_hat = 1 - 250.
    tau = law.step([0.002], [0.01], [0.0], [0.5])
    np.testing.assert_allclose(tau, [0.5 * (0.5 - 20.0 + 0.8) - 249.0], rtol=1e-12)
    # Tick 2 reads the clipped torque of tick 0 and q[0] = 0.001: ddq = (q2 - 2 q0 + 0) / L^2.
    law.set_gains(law.gains.replace(effort_limit=[1000.0]))
    tau = law.step([0.002], [0.01], [0.0], [0.0])
    ddq = (0.002 - 2 * 0.001 + 0.0) / 4e-6
    u = 0.0 + 20.0 * (0.0 - 0.0) + 100.0 * 0.008
    np.testing.assert_allclose(tau, [0.5 * u + (0.7 - 124.0) - 0.5 * ddq], rtol=1e-12)


# ----------------------------------------------------------------------------- registry


@pytest.mark.parametrize('kind', list(LAWS))
def test_every_law_is_one_registry_entry_with_defaults_valid_for_seven_joints(kind):
    law = get_law(kind)
    names = [f'j{i}' for i in range(7)]
    ctrl = make_controller(kind, law.defaults(names), 0.001)
    assert ctrl.n_joints == 7 and ctrl.kernel is law.kernel
    tau = ctrl.step(np.zeros(7), np.full(7, 0.01), np.zeros(7), np.zeros(7))
    np.testing.assert_array_equal(tau, np.full(7, tau[0]))  # one default for every joint
    assert tau[0] > 0.0
    assert set(law.diagnostics) <= set(ctrl.diagnostics())
    assert law.specs[0].name == 'joint_names'


def test_one_value_for_a_per_joint_gain_applies_to_every_joint():
    params = LAWS['aitsm'].defaults(['a', 'b', 'c'])
    params['k1'] = 0.3
    gains = make_gains('aitsm', params, 0.001)
    np.testing.assert_array_equal(gains.k1, [0.3, 0.3, 0.3])
    with pytest.raises(ValueError, match="'k1' = \\[0.3, 0.3\\] has 2 values, expected 3"):
        make_gains('aitsm', dict(params, k1=[0.3, 0.3]), 0.001)
