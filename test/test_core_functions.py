"""Hand-computable checks of the paper's element-wise notation, the reference and metrics."""

import math
import subprocess
import sys

import numpy as np
import pytest

from aitsm_control.core import (
    SinusoidReference,
    chattering_index,
    effort_rms,
    lowpass_coefficient,
    maxe_deg,
    rmse_deg,
    sat,
    sig,
    trial_metrics,
    window_mask,
)


def test_sig_hand_values():
    np.testing.assert_allclose(sig(np.array([8.0, -8.0, 0.0]), 1.0 / 3.0), [2.0, -2.0, 0.0],
                               rtol=1e-12)
    np.testing.assert_allclose(sig(np.array([0.04, -0.25]), 0.5), [0.2, -0.5], rtol=1e-12)


def test_sig_is_odd_and_power_one_is_identity():
    x = np.random.default_rng(0).normal(size=50)
    np.testing.assert_allclose(sig(-x, 0.7), -sig(x, 0.7), rtol=0, atol=0)
    np.testing.assert_allclose(sig(x, 1.0), x, rtol=1e-15)


def test_sat_clips_to_unit_interval():
    np.testing.assert_array_equal(sat(np.array([-3.0, -0.5, 0.0, 0.25, 7.0])),
                                  [-1.0, -0.5, 0.0, 0.25, 1.0])


def test_lowpass_coefficient():
    assert lowpass_coefficient(0.0, 0.001) == 1.0
    # fc = 1/(2 pi) Hz gives a time constant of 1 s: a = dt / (dt + 1).
    assert lowpass_coefficient(1.0 / (2.0 * math.pi), 0.5) == pytest.approx(0.5 / 1.5, rel=1e-12)


def test_reference_values_and_derivatives():
    ref = SinusoidReference([0.5, -0.2], [40.0, 20.0], offset=[0.1, 0.0])
    qd, dqd, ddqd = ref.sample(10.0)
    # A quarter of joint 1's period, half of joint 2's.
    np.testing.assert_allclose(qd, [0.6, 0.0], atol=1e-12)
    np.testing.assert_allclose(dqd, [0.0, 0.2 * 2 * np.pi / 20.0], atol=1e-12)
    np.testing.assert_allclose(ddqd, [-0.5 * (2 * np.pi / 40.0) ** 2, 0.0], atol=1e-12)
    # Central differences agree with the analytic derivatives.
    t = np.linspace(0.0, 40.0, 401)
    h = 1e-4
    q_plus, dq_plus, _ = ref.sample(t + h)
    q_minus, dq_minus, _ = ref.sample(t - h)
    _, dq_t, ddq_t = ref.sample(t)
    np.testing.assert_allclose((q_plus - q_minus) / (2 * h), dq_t, atol=1e-8)
    np.testing.assert_allclose((dq_plus - dq_minus) / (2 * h), ddq_t, atol=1e-8)


def test_reference_rejects_bad_period():
    with pytest.raises(ValueError, match='period'):
        SinusoidReference([0.5], [0.0])
    with pytest.raises(ValueError, match='amplitude'):
        SinusoidReference([np.nan], [1.0])


def test_metrics_hand_values():
    err = np.radians(np.array([[1.0, -2.0], [-1.0, 2.0], [1.0, 2.0], [-1.0, -2.0]]))
    np.testing.assert_allclose(rmse_deg(err), [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(maxe_deg(err), [1.0, 2.0], rtol=1e-12)
    effort = np.array([[3.0, 0.0], [-3.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(effort_rms(effort), [3.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(chattering_index(effort), [6.0, 0.0], rtol=1e-12)


def test_trial_metrics_uses_the_window_only():
    t = np.arange(0.0, 2.0, 0.001)
    q = np.zeros((t.size, 2))
    qd = np.zeros_like(q)
    qd[t < 1.0] = 1.0  # large errors in the first second, none in the second
    qd[t >= 1.0] = np.radians(0.5)
    m = trial_metrics(t, q, qd, np.ones_like(q), 1.0, 2.0)
    np.testing.assert_allclose(m['rmse_deg'], [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(m['maxe_deg'], [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(m['chattering'], [0.0, 0.0], atol=0)
    with pytest.raises(ValueError, match='no samples'):
        window_mask(t, 5.0, 6.0)


def test_core_and_plant_do_not_load_rclpy():
    code = ('import sys, aitsm_control.core, aitsm_control.plant; '
            'assert "rclpy" not in sys.modules, "rclpy was imported"; print("clean")')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=__file__.rsplit('/test/', 1)[0], timeout=120)
    assert out.returncode == 0, out.stderr
    assert 'clean' in out.stdout
