"""``controller_type: pid``: joint_trajectory_controller's effort PID, per joint.

What ros2_controllers' ``joint_trajectory_controller`` (Jazzy) computes for an ``effort``
command interface, per joint, at every update with the update's period::

    cmd = ff_velocity_scale * v_des + pid.compute_command(e, de, period)

with ``e = qd - q`` and ``de = dqd - dq`` (desired minus measured position and velocity)
and one ``control_toolbox::Pid`` per joint (its ``gains.<joint>.p``, ``i``, ``d``,
``i_clamp_max``, ``i_clamp_min``, ``ff_velocity_scale``, ``antiwindup_strategy``). No model
of the arm and no gravity feedforward: JTC has none. :func:`pid_compute` is
``Pid::compute_command(error, error_dot, dt)`` of control_toolbox 4.x (Jazzy),
``src/pid.cpp``, for the strategies it documents:

- ``dt == 0`` (``is_zero(dt)``, within machine epsilon): nothing is updated, the previous
  command is returned; ``dt < 0`` is an error;
- a non-finite error returns NaN (the law's health check then faults the tick);
- ``p_term = p e``, ``d_term = d de``, ``cmd_unsat = p_term + i_term + d_term`` with the
  integral term *before* this call's update, ``cmd = clamp(cmd_unsat, u_min, u_max)``;
- then, unless ``|e|`` is within ``error_deadband`` (machine epsilon by default), the
  integral term is updated by the strategy:

  - ``none``: ``i_term += dt i e``;
  - ``back_calculation`` (only with ``i != 0``): ``i_term += dt (i e + (cmd - cmd_unsat) /
    tracking_time_constant)``, the time constant ``sqrt(d / i)`` (``d != 0``) or ``p / i``
    (``d == 0``) where it is given as 0;
  - ``conditional_integration``: ``i_term += dt i e`` unless the command is saturated
    (``|cmd_unsat - cmd| > eps``) and ``e cmd_unsat > 0``;

- finally ``i_term = clamp(i_term, i_clamp_min, i_clamp_max)`` whatever the strategy.

control_toolbox's deprecated ``legacy`` strategy is not offered. The PID's output clamp
``u_clamp`` is ``+-effort_limit`` (JTC's default is none, which leaves both anti-windup
strategies nothing to act on; the drive's limit is the saturation they are for); the sum
with the velocity feedforward is then clipped to ``effort_limit`` as every law's command
is. ``dt`` is the loop's period, ``1 / rate_hz``, as for the other laws.

The velocity ``dq`` is the one every law of the package uses: the differenced position,
low-passed at ``velocity_cutoff_hz`` (JTC reads the drive's velocity interface; the
simulated arm and the paper's drives report none worth using). A reset with the torque the
drive applies (``reset(q0, tau0)``) starts the integral term at ``tau0`` (within its clamp),
so that taking over an arm that holds itself against gravity is bumpless; ``tau0 = 0`` is
``Pid::reset()``, an integral term of 0.

This module never imports rclpy.
"""

import math

import numpy as np
from numba import njit

from .gains import _COMMON_TAIL, _JOINT_NAMES, SpecGains, _spec, check_common
from .law_interface import Law
from .laws import (
    _D_DE,
    _D_E,
    _D_INTEGRAL,
    _D_TAU,
    _D_TAU_RAW,
    _D_U,
    LAW_OK,
    MANIFOLD_LIMIT_PER_SAMPLE,
    _fault_zero,
    _health,
    _slots,
    _TdeLaw,
    _velocity,
)
from .schema import PER_JOINT, STRING

__all__ = ['ANTIWINDUP_STRATEGIES', 'LAW', 'PID_SPECS', 'PidController', 'PidGains',
           'pid_compute']

#: ``antiwindup_strategy`` values, as control_toolbox names them, and their codes.
ANTIWINDUP_STRATEGIES = ('none', 'back_calculation', 'conditional_integration')
NONE, BACK_CALCULATION, CONDITIONAL_INTEGRATION = range(3)

#: control_toolbox's ``is_zero`` tolerance and default ``error_deadband``.
EPSILON = np.finfo(np.float64).eps

_TAIL = {s.name: s for s in _COMMON_TAIL}

PID_SPECS = [
    _JOINT_NAMES,
    _spec('p', PER_JOINT, 'N m/rad', 'Proportional gain of control_toolbox Pid on e = qd - q '
          "(JTC's gains.<joint>.p). At most 1e6.", None, lower=0.0, upper=1e6, default=100.0,
          note="not in the paper: a starting point for an arm like the paper's, 10 N m at "
          '0.1 rad'),
    _spec('i', PER_JOINT, 'N m/(rad s)', 'Integral gain: i_term += dt i e (gains.<joint>.i). '
          'At most 1e6.', None, lower=0.0, upper=1e6, default=50.0,
          note='not in the paper: without gravity feedforward the integral holds the arm'),
    _spec('d', PER_JOINT, 'N m s/rad', 'Derivative gain on de = dqd - dq (gains.<joint>.d). '
          'At most 1e4.', None, lower=0.0, upper=1e4, default=5.0,
          note="not in the paper: about critical damping with p on the paper's arm"),
    _spec('i_clamp_max', PER_JOINT, 'N m', 'Upper bound of the integral term, in every '
          'anti-windup strategy (gains.<joint>.i_clamp_max); >= 0.', None, lower=0.0,
          upper=1e4, default=40.0, note='not in the paper: the default effort_limit'),
    _spec('i_clamp_min', PER_JOINT, 'N m', 'Lower bound of the integral term '
          '(gains.<joint>.i_clamp_min); <= 0.', None, lower=-1e4, upper=0.0, default=-40.0,
          note='not in the paper: minus the default effort_limit'),
    _spec('antiwindup_strategy', STRING, '-', "control_toolbox's anti-windup of the integral "
          'term: none (integrate, clamped), back_calculation (feed back cmd - cmd_unsat over '
          'tracking_time_constant), conditional_integration (hold while saturated in the '
          "error's direction); the PID's output saturates at +-effort_limit.", None,
          default='none', choices=ANTIWINDUP_STRATEGIES,
          note="not in the paper: control_toolbox's plain integrator"),
    _spec('tracking_time_constant', PER_JOINT, 's', 'Tracking time constant of '
          "back_calculation; 0 = control_toolbox's default, sqrt(d/i), or p/i where d = 0. "
          'At most 1e3.', None, lower=0.0, upper=1e3, default=0.0,
          note="not in the paper: control_toolbox's default"),
    _spec('ff_velocity_scale', PER_JOINT, 'N m s/rad', 'Velocity feedforward of JTC, '
          'cmd = ff_velocity_scale v_des + PID (gains.<joint>.ff_velocity_scale). At most '
          '1e4.', None, lower=0.0, upper=1e4, default=0.0,
          note="not in the paper: JTC's default"),
    _TAIL['effort_limit'],
    _TAIL['velocity_cutoff_hz'],
]

_STRATEGY_CODE = {name: float(code) for code, name in enumerate(ANTIWINDUP_STRATEGIES)}


def tracking_time_constant(gains):
    """The back-calculation time constant per joint [s], control_toolbox's defaults filled in.

    Returns
    -------
    (n,) ndarray
        ``tracking_time_constant`` where it is not 0; else ``sqrt(d / i)`` where ``d`` and
        ``i`` are not 0, ``p / i`` where ``d`` is 0 and ``i`` is not (``Pid::set_gains``),
        and ``inf`` where ``i`` is 0 (back calculation then does nothing).
    """
    given = np.asarray(gains.tracking_time_constant, dtype=np.float64)
    p, i, d = (np.asarray(x, dtype=np.float64) for x in (gains.p, gains.i, gains.d))
    with np.errstate(divide='ignore', invalid='ignore'):
        default = np.where(np.abs(d) > EPSILON, np.sqrt(d / i), p / i)
    default = np.where(np.abs(i) > EPSILON, default, np.inf)
    return np.where(np.abs(given) > EPSILON, given, default)


class PidGains(SpecGains):
    """Gains of JTC's effort PID; the fields are :data:`PID_SPECS`' parameters."""

    kind = 'pid'
    specs = PID_SPECS

    @property
    def delay_ticks(self):
        """History length for the velocity: one sample (the PID has no time-delay estimate)."""
        return 1

    def check(self):
        """The velocity cutoff below the Nyquist frequency; back calculation with ``i > 0``
        needs a tracking time constant that is not 0 (given, or from ``d`` or ``p``)."""
        check_common(self, self.dt, eta=False, cutoffs=('velocity_cutoff_hz',))
        if self.antiwindup_strategy == 'back_calculation':
            tc = tracking_time_constant(self)
            bad = (self.i > EPSILON) & ~(tc > 0.0)
            if np.any(bad):
                raise ValueError(f"parameter 'tracking_time_constant' = "
                                 f'{self.tracking_time_constant.tolist()!r} is out of range: '
                                 'back_calculation with i > 0 needs it > 0, or p > 0 or d > 0 '
                                 'for its default (per joint)')


@njit(cache=True, inline='always')
def pid_compute(p, i, d, i_max, i_min, u_max, u_min, strategy, trk_tc, error, error_dot, dt,
                i_term, cmd_prev):
    """One ``control_toolbox::Pid::compute_command(error, error_dot, dt)`` (module docstring).

    Parameters
    ----------
    p, i, d : float
        Gains [N m/rad, N m/(rad s), N m s/rad].
    i_max, i_min : float
        Integral clamp [N m].
    u_max, u_min : float
        Output clamp [N m].
    strategy : int
        :data:`NONE`, :data:`BACK_CALCULATION` or :data:`CONDITIONAL_INTEGRATION`.
    trk_tc : float
        Back-calculation tracking time constant [s] (defaults filled in).
    error, error_dot : float
        ``e`` [rad] and ``de`` [rad/s].
    dt : float
        Period [s], >= 0.
    i_term, cmd_prev : float
        The integral term [N m] and the command of the previous call [N m].

    Returns
    -------
    cmd, cmd_unsat, i_term : float
        The command (clamped), the command before the clamp, and the integral term after
        the update [N m]. With ``dt == 0``: ``cmd_prev``, ``cmd_prev``, ``i_term``.
    """
    if abs(dt) <= EPSILON:
        return cmd_prev, cmd_prev, i_term  # don't update anything
    if dt < 0.0:
        raise ValueError('Pid is called with negative dt')
    if not (math.isfinite(error) and math.isfinite(error_dot)):
        return math.nan, math.nan, i_term
    cmd_unsat = p * error + i_term + d * error_dot
    cmd = min(max(cmd_unsat, u_min), u_max)
    if abs(error) > EPSILON:  # outside the error dead band
        if strategy == BACK_CALCULATION:
            if abs(i) > EPSILON:
                i_term += dt * (i * error + 1.0 / trk_tc * (cmd - cmd_unsat))
        elif strategy == CONDITIONAL_INTEGRATION:
            if not (abs(cmd_unsat - cmd) > EPSILON and error * cmd_unsat > 0.0):
                i_term += dt * i * error
        else:
            i_term += dt * i * error
    i_term = min(max(i_term, i_min), i_max)
    return cmd, cmd_unsat, i_term


# Rows of the packed gain array G ('antiwindup' and 'trk_tc' derived from the gains).
_ROWS = ('p', 'i', 'd', 'i_clamp_max', 'i_clamp_min', 'ff_velocity_scale', 'effort_limit',
         'antiwindup', 'trk_tc')
(_G_P, _G_I, _G_D, _G_I_MAX, _G_I_MIN, _G_FF, _G_LIMIT, _G_STRATEGY,
 _G_TRK) = range(len(_ROWS))
# Rows of the state array S: the integral term and the Pid's last command; the velocity
# filter in row 2 as for every law (laws._S_DQ_FILT).
_S_I_TERM, _S_CMD = 0, 1


@njit(cache=True)
def _pid_tick(q, qd, dqd, ddqd, G, S, D, q_hist, tau_hist, k, first, a_vel, a_acc, dt, d,
              gamma1, gamma2, lam, out):
    i1, _, i_2d, i_tau, _ = _slots(k, d, dt)
    s_limit = MANIFOLD_LIMIT_PER_SAMPLE / dt
    status = LAW_OK
    for j in range(q.shape[0]):
        e = qd[j] - q[j]
        de = dqd[j] - _velocity(j, q, S, q_hist, i1, first, a_vel, dt)
        limit = G[_G_LIMIT, j]
        cmd, _, i_term = pid_compute(G[_G_P, j], G[_G_I, j], G[_G_D, j], G[_G_I_MAX, j],
                                     G[_G_I_MIN, j], limit, -limit, int(G[_G_STRATEGY, j]),
                                     G[_G_TRK, j], e, de, dt, S[_S_I_TERM, j], S[_S_CMD, j])
        S[_S_I_TERM, j] = i_term
        S[_S_CMD, j] = cmd
        raw = G[_G_FF, j] * dqd[j] + cmd
        tau = min(max(raw, -limit), limit) if math.isfinite(raw) else 0.0
        tau_hist[i_tau, j] = tau
        q_hist[i_2d, j] = q[j]
        D[_D_E, j] = e
        D[_D_DE, j] = de
        D[_D_U, j] = cmd
        D[_D_INTEGRAL, j] = i_term
        D[_D_TAU_RAW, j] = raw
        D[_D_TAU, j] = tau
        out[j] = tau
        status = max(status, _health(0.0, i_term, raw, 0.0, limit, s_limit))
    return _fault_zero(status, i_tau, tau_hist, D, out)


class PidController(_TdeLaw):
    """JTC's effort PID per joint: ``ff_velocity_scale dqd + Pid(e, de, dt)``.

    Parameters
    ----------
    gains : PidGains

    Examples
    --------
    >>> from aitsm_control.core import LAWS, make_controller
    >>> law = make_controller('pid', LAWS['pid'].defaults(['a']), 0.001)
    >>> law.step([0.0], [0.01], [0.0], [0.0]).tolist()
    [1.0]
    """

    gains_class = PidGains
    _rows = _ROWS
    _tick = staticmethod(_pid_tick)
    _derived = {
        'antiwindup': lambda g: _STRATEGY_CODE[g.antiwindup_strategy],
        'trk_tc': tracking_time_constant,
    }

    def _reset_state(self):
        # Bumpless: the integral term starts at the torque the drive applies (tau0 of the
        # reset, in the history), within its clamp; the Pid's last command is that too.
        g = self._gains
        tau0 = self._tau_hist[0]
        self._state[_S_I_TERM] = np.clip(tau0, g.i_clamp_min, g.i_clamp_max)
        self._state[_S_CMD] = self._state[_S_I_TERM]

    def _gains_swapped(self, gains):
        # Narrower clamps hold the integral term within them at once, as Pid::set_gains.
        np.clip(self._state[_S_I_TERM], gains.i_clamp_min, gains.i_clamp_max,
                out=self._state[_S_I_TERM])

    def _integral_bound(self):
        return None

    def _switching(self, j):
        return 0.0


LAW = Law(
    kind='pid', label='JTC PID',
    summary="pid = joint_trajectory_controller's effort PID (control_toolbox Pid, velocity "
            'feedforward, no model)',
    specs=tuple(PID_SPECS), gains_class=PidGains, controller_class=PidController,
    diagnostics={'e': 'position error qd - q [rad]', 'de': 'velocity error dqd - dq [rad/s]',
                 'u': 'Pid command, within +-effort_limit [N m]',
                 'integral': 'Pid integral term after the tick [N m]',
                 'tau_raw': 'ff_velocity_scale dqd + Pid command [N m]',
                 'tau': 'torque commanded [N m]'},
    tune_held=('i_clamp_max', 'i_clamp_min', 'antiwindup_strategy', 'tracking_time_constant'),
    tune_ranges={'ff_velocity_scale': (0.0, 1.0, False)},
    # config/pid.yaml holds gains from tune: there are no paper gains to ship beside them.
    config_file='pid.yaml', tuned_config_file='pid.yaml', color='tab:green')
