"""An independent, plain-numpy transcription of the laws of docs/law.md, for tests only.

Written step by step from the tables of docs/law.md, with lists for the history instead of ring
buffers, so that it shares no code with ``aitsm_control.core.laws``. The package's
compiled law must agree with it to rounding error.
"""

import numpy as np

# The guards of the law, as docs/law.md states them: k_hat |I| <= 2 rad/s through a clamp on
# I; |s| dt <= 1 rad, |tau_raw| <= 100 effort_limit and m_bar rho3_hat <= effort_limit, or
# the tick is a fault with zero effort on every joint (status 1 non-finite, 2 absurd).
INTEGRAL_TERM = 2.0
S_PER_SAMPLE = 1.0
RAW_FACTOR = 100.0


def _sig(x, p):
    return np.abs(x) ** p * np.sign(x)


def _lowpass(y, x, fc, dt):
    if fc == 0.0:
        return x
    a = dt / (dt + 1.0 / (2.0 * np.pi * fc))
    return y + a * (x - y)


class ReferenceLaw:
    """``kind`` 'aitsm' or 'itsm'; ``p`` a dict of gains (numpy arrays / floats)."""

    def __init__(self, kind, p, dt):
        self.kind, self.p, self.dt = kind, p, dt
        self.d = int(round(p['eta'] / dt))

    def reset(self, q0):
        n = len(q0)
        self.q_past = [np.array(q0, float)] * (2 * self.d)  # q[k-1], q[k-2], ...
        self.tau_past = [np.zeros(n)] * self.d  # tau[k-1], tau[k-2], ...
        self.integral = np.zeros(n)
        self.theta = np.array(self.p['theta0'], float)
        self.vel_f = np.zeros(n)
        self.acc_f = np.zeros(n)
        self.first = True

    def step(self, q, qd, dqd, ddqd):
        p, dt, d = self.p, self.dt, self.d
        q = np.asarray(q, float)
        e = qd - q
        dq = np.zeros_like(q) if self.first else (q - self.q_past[0]) / dt
        self.first = False
        self.vel_f = _lowpass(self.vel_f, dq, p['velocity_cutoff_hz'], dt)
        de = dqd - self.vel_f
        gamma1 = p['gamma1']
        gamma2 = gamma1 / (2.0 - gamma1)
        g = p['alpha'] * _sig(de, gamma1) + p['beta'] * _sig(e, gamma2)
        k_hat_max = p['k1'] * (1.0 + p['k2'] * p['theta_max']) if self.kind == 'aitsm' \
            else p['k1']
        bound = INTEGRAL_TERM / k_hat_max
        self.integral = np.clip(self.integral + dt * g, -bound, bound)
        integral = self.integral
        theta_prev = self.theta
        if self.kind == 'aitsm':
            k_hat_prev = p['k1'] * (1.0 + p['k2'] * theta_prev)
            s = de + k_hat_prev * integral
            theta_dot = np.empty_like(s)
            for j in range(len(s)):
                if theta_prev[j] >= p['theta_max'][j] or theta_prev[j] <= 0.0:
                    theta_dot[j] = (p['mu1'][j] * abs(s[j])
                                    * np.sign(p['theta_max'][j] / 2.0 - theta_prev[j]))
                elif abs(s[j]) > p['delta'][j]:
                    theta_dot[j] = p['mu1'][j] * abs(s[j])
                else:
                    theta_dot[j] = -p['mu2'][j] * abs(s[j])
            theta = np.clip(theta_prev + dt * theta_dot, 0.0, p['theta_max'])
            k_hat = p['k1'] * (1.0 + p['k2'] * theta)
            rho3_hat = p['k3'] * (1.0 + p['k4'] * theta)
            k_hat_dot = p['k1'] * p['k2'] * (theta - theta_prev) / dt
            psi = k_hat * g + k_hat_dot * integral
            u = (ddqd + psi + p['rho1'] * s + p['rho2'] * _sig(s, p['lambda'])
                 + rho3_hat * np.clip(s / p['boundary'], -1.0, 1.0))
        else:
            s = de + p['k1'] * integral
            theta = theta_prev + dt * np.where(np.abs(s) > p['delta'], p['mu'] * np.abs(s), 0.0)
            k_hat = p['k1']
            rho3_hat = p['k3'] * (1.0 + p['k4'] * theta)
            u = (ddqd + p['k1'] * g + p['rho1'] * s
                 + rho3_hat * np.clip(s / p['boundary'], -1.0, 1.0))
        self.theta = theta
        ddq = (q - 2.0 * self.q_past[d - 1] + self.q_past[2 * d - 1]) / (d * dt) ** 2
        self.acc_f = _lowpass(self.acc_f, ddq, p['acceleration_cutoff_hz'], dt)
        w_hat = self.tau_past[d - 1] - p['m_bar'] * self.acc_f
        raw = p['m_bar'] * u + w_hat
        limit = p['effort_limit']
        with np.errstate(invalid='ignore'):
            if not np.all(np.isfinite(s) & np.isfinite(integral) & np.isfinite(raw)):
                self.status = 1
            elif (np.any(np.abs(s) * dt > S_PER_SAMPLE) or np.any(np.abs(raw) > RAW_FACTOR * limit)
                  or np.any(p['m_bar'] * rho3_hat > limit)):
                self.status = 2
            else:
                self.status = 0
        tau = np.zeros_like(q) if self.status else np.clip(raw, -limit, limit)
        self.q_past = [q] + self.q_past[:-1]
        self.tau_past = [tau] + self.tau_past[:-1]
        self.last = {'e': e, 'de': de, 's': s, 'theta': theta, 'k_hat': k_hat,
                     'rho3_hat': rho3_hat, 'w_hat': w_hat, 'u': u, 'integral': integral}
        return tau
