"""``controller_type: tdc``: plain time-delay control with PD error dynamics.

The law both of the paper's laws build on (Hsia & Gao 1990; Youcef-Toumi & Ito 1990), per
joint, at tick k (``docs/law.md``, "TDC")::

    e = qd - q,  de = dqd - dq
    u = ddqd + Kd de + Kp e                                    [rad/s^2]
    tau = m_bar u + tau(t - L) - m_bar ddq(t - L)              [N m]

with ``L = eta``: the time-delay estimate ``w_hat = tau(t - L) - m_bar ddq(t - L)`` of the
lumped dynamics is the paper's (14), so that the error follows ``dde + Kd de + Kp e = 0``
as far as the estimate is right. Everything but ``u`` is the machinery of the paper's laws
(:mod:`aitsm_control.core.laws`): the same differenced and low-passed velocity, the same
TDE back end with its delayed acceleration and its filter, the clip to ``effort_limit``
with the clipped (or, with ``tde_torque: applied``, the applied) torque in the history,
and the same health check. No sliding manifold, no switching term, no adaptation.

This module never imports rclpy.
"""

from numba import njit

from .gains import _COMMON_TAIL, _JOINT_NAMES, PER_JOINT, SpecGains, _spec, check_common
from .law_interface import Law
from .laws import (
    _D_DE,
    _D_E,
    _D_TAU_RAW,
    LAW_OK,
    MANIFOLD_LIMIT_PER_SAMPLE,
    _back,
    _fault_zero,
    _health,
    _slots,
    _TdeLaw,
    _velocity,
)

__all__ = ['LAW', 'TDC_SPECS', 'TdcController', 'TdcGains']

_TAIL = {s.name: s for s in _COMMON_TAIL}

TDC_SPECS = [
    _JOINT_NAMES,
    _spec('kp', PER_JOINT, '1/s^2', 'Stiffness of the error dynamics dde + Kd de + Kp e = 0: '
          'u = ddqd + Kd de + Kp e. At most 1e5 (a 50 Hz natural frequency is 1e5).', None,
          lower=0.0, upper=1e5, default=100.0,
          note='not in the paper: a 1.6 Hz error dynamics, critically damped with kd = 20'),
    _spec('kd', PER_JOINT, '1/s', 'Damping of the error dynamics (see kp). At most 1000, one '
          'per sample at 1 kHz.', None, lower=0.0, upper=1000.0, default=20.0,
          note='not in the paper: 2 sqrt(kp)'),
    _TAIL['m_bar'],
    _TAIL['eta'],
    _TAIL['effort_limit'],
    _TAIL['velocity_cutoff_hz'],
    _TAIL['acceleration_cutoff_hz'],
]

# Rows of the packed gain array G.
_ROWS = ('kp', 'kd', 'm_bar', 'effort_limit')
_G_KP, _G_KD, _G_M_BAR, _G_LIMIT = range(len(_ROWS))


class TdcGains(SpecGains):
    """Gains of plain TDC; the fields are :data:`TDC_SPECS`' parameters."""

    kind = 'tdc'
    specs = TDC_SPECS

    def check(self):
        """``eta`` a whole multiple of ``dt``, the cutoffs below the Nyquist frequency."""
        check_common(self, self.dt)


@njit(cache=True)
def _tdc_tick(q, qd, dqd, ddqd, G, S, D, q_hist, tau_hist, k, first, a_vel, a_acc, dt, d,
              gamma1, gamma2, lam, out):
    i1, i_d, i_2d, i_tau, inv_eta_sq = _slots(k, d, dt)
    s_limit = MANIFOLD_LIMIT_PER_SAMPLE / dt
    status = LAW_OK
    for j in range(q.shape[0]):
        e = qd[j] - q[j]
        de = dqd[j] - _velocity(j, q, S, q_hist, i1, first, a_vel, dt)
        u = ddqd[j] + G[_G_KD, j] * de + G[_G_KP, j] * e
        D[_D_E, j] = e
        D[_D_DE, j] = de
        limit = G[_G_LIMIT, j]
        out[j] = _back(j, u, q, G[_G_M_BAR, j], limit, S, D, q_hist, tau_hist, i_d, i_2d,
                       i_tau, a_acc, inv_eta_sq)
        status = max(status, _health(0.0, 0.0, D[_D_TAU_RAW, j], 0.0, limit, s_limit))
    return _fault_zero(status, i_tau, tau_hist, D, out)


class TdcController(_TdeLaw):
    """Plain time-delay control, ``tau = m_bar (ddqd + Kd de + Kp e) + w_hat``.

    Parameters
    ----------
    gains : TdcGains

    Examples
    --------
    >>> from aitsm_control.core import LAWS, make_controller
    >>> law = make_controller('tdc', LAWS['tdc'].defaults(['a', 'b']), 0.001)
    >>> law.step([0.0, 0.0], [0.01, 0.0], [0.0, 0.0], [0.0, 0.0]).round(4).tolist()
    [0.012, 0.0]
    """

    gains_class = TdcGains
    _rows = _ROWS
    _tick = staticmethod(_tdc_tick)

    def _reset_state(self):
        pass

    def _integral_bound(self):
        return None

    def _switching(self, j):
        return 0.0


LAW = Law(
    kind='tdc', label='TDC',
    summary='tdc = plain time-delay control, tau = m_bar (ddqd + kd de + kp e) + the TDE of '
            '(14)',
    specs=tuple(TDC_SPECS), gains_class=TdcGains, controller_class=TdcController,
    diagnostics={'e': 'position error qd - q [rad]', 'de': 'velocity error dqd - dq [rad/s]',
                 'u': 'ddqd + kd de + kp e [rad/s^2]',
                 'w_hat': 'time-delay estimate tau(t - eta) - m_bar ddq(t - eta) [N m]',
                 'ddq_delayed': 'acceleration eta ago [rad/s^2]',
                 'tau_raw': 'torque before the clip [N m]', 'tau': 'torque commanded [N m]'},
    # config/tdc.yaml holds gains from tune: there are no paper gains to ship beside them.
    config_file='tdc.yaml', tuned_config_file='tdc.yaml', color='tab:purple')
