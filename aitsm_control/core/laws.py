"""The discrete-time TDE-AITSM law and Controller 2, step by step as docs/law.md gives them.

The law object :class:`_TdeLaw` and the compiled helpers here (velocity, TDE back end,
health check, fault output) are also what ``core/law_pid.py`` and ``core/law_tdc.py`` are
built from; every law is one entry of :data:`aitsm_control.core.registry.LAWS`.

Both paper laws share the parts that are not the paper's contribution: the finite-difference
velocity, the time-delay estimate (14) with its history buffers, the optional low-pass
filters, the output clip, and two guards that never act in normal operation: a clamp on
the manifold integral (anti-windup) and a health check of every tick. They differ in the
manifold gain, the adaptive law and the reaching law.

The guards (docs/law.md, "Bounded state"):

- **Anti-windup: the integral is clamped**, ``|I| <= INTEGRAL_TERM_LIMIT / k_hat_max``
  per joint, with ``k_hat_max`` the largest manifold gain the gains allow
  (``k1 (1 + k2 theta_max)``; ``k1`` for Controller 2), so that the integral's share
  ``k_hat I`` of the manifold never asks for more than 2 rad/s of velocity error. A clamp,
  not conditional integration (stop integrating while the command is saturated): a single
  absurd sample moves the integral by ``dt g`` in one tick, before any saturation is seen,
  and only a clamp bounds that; and it is a pure function of the state, so it cannot act
  while tracking is normal (the paper matrix peaks at ``k_hat |I|`` = 0.10 rad/s).
- **Health check**: a tick whose ``s``, integral or raw torque is not finite
  (:data:`LAW_NONFINITE`), or whose ``|s|`` exceeds one radian per sample
  (``MANIFOLD_LIMIT_PER_SAMPLE / dt``), whose raw torque exceeds ``RAW_TORQUE_FACTOR``
  times ``effort_limit``, or whose switching term alone (``m_bar rho3_hat``) exceeds
  ``effort_limit`` (:data:`LAW_ABSURD`), commands zero on every joint, stores zero as the
  applied torque and returns the code. The law's state is then meaningless: the caller
  logs and counts the fault and resumes with :meth:`~_TdeLaw.reset` (bumpless: at the
  current sample, with the torque applied at the last healthy tick).

The per-tick arithmetic is written joint by joint in scalar form and compiled with numba:
on a 2-joint arm a tick is some 80 element-wise operations, and numpy's per-call overhead
(about 0.25 us each on 2-element arrays) would make it 25-30 us; compiled, it is a few
microseconds, which leaves the 1 kHz loop its slack. ``test/reference_law.py`` is an
independent plain-numpy transcription of docs/law.md that the tests compare against.

The core takes values and a sample period and returns values; it knows nothing of ROS.

Why one module of some 600 lines: it is the law table of docs/law.md in code, read top to
bottom: both laws share the compiled scalar helpers (the ring-buffer slots, the TDE back
end, the health check) and the host class that packs their gains and state.
"""

import math

import numpy as np
from numba import njit

from .functions import lowpass_coefficient
from .gains import AitsmGains, ItsmGains

# Rows of the packed state array S (n_state, n).
_S_INTEGRAL, _S_THETA, _S_DQ_FILT, _S_DDQ_FILT = range(4)

# Rows of the packed diagnostics array D (len(DIAGNOSTIC_NAMES), n), written every tick.
DIAGNOSTIC_NAMES = ('e', 'de', 's', 'theta', 'k_hat', 'rho3_hat', 'k_hat_dot', 'psi', 'u',
                    'w_hat', 'ddq_delayed', 'tau_raw', 'tau', 'integral')
(_D_E, _D_DE, _D_S, _D_THETA, _D_K_HAT, _D_RHO3, _D_K_HAT_DOT, _D_PSI, _D_U, _D_W_HAT,
 _D_DDQ, _D_TAU_RAW, _D_TAU, _D_INTEGRAL) = range(len(DIAGNOSTIC_NAMES))

# Rows of the packed gain arrays (n_gains, n); scalars are passed separately.
# 'integral_limit' is not a gain but derived from them (:func:`integral_limit`).
_COMMON_ROWS = ('alpha', 'beta', 'rho1', 'm_bar', 'effort_limit', 'boundary', 'k1', 'k3',
                'k4', 'delta', 'integral_limit')
_AITSM_ROWS = _COMMON_ROWS + ('rho2', 'mu1', 'mu2', 'theta_max', 'k2')
_ITSM_ROWS = _COMMON_ROWS + ('mu',)
(_G_ALPHA, _G_BETA, _G_RHO1, _G_M_BAR, _G_LIMIT, _G_BOUNDARY, _G_K1, _G_K3, _G_K4,
 _G_DELTA, _G_INTEGRAL_LIMIT) = range(len(_COMMON_ROWS))
_G_RHO2, _G_MU1, _G_MU2, _G_THETA_MAX, _G_K2 = range(len(_COMMON_ROWS), len(_AITSM_ROWS))
_G_MU = len(_COMMON_ROWS)

#: Largest velocity error [rad/s] the integral may ask for through ``k_hat I``: the
#: anti-windup clamp. 20 times the largest value of the paper matrix (0.10 rad/s); on the
#: sliding manifold an error e is removed at about ``e^(gamma2/gamma1)`` rad/s, so the
#: clamp only slows the correction of errors beyond about 2 rad.
INTEGRAL_TERM_LIMIT = 2.0

#: ``|s| dt`` beyond this [rad] is absurd: a velocity error that moves a joint more than a
#: radian in one sample is no measurement of an arm (1000 rad/s at 1 kHz; the paper matrix
#: peaks at 0.18 rad/s).
MANIFOLD_LIMIT_PER_SAMPLE = 1.0

#: A raw torque beyond this many times ``effort_limit`` is absurd: no working law asks
#: for a hundred times what the drive can give (the matrix peaks at 0.37 times; the
#: unstable filters-off loop at 10 times).
RAW_TORQUE_FACTOR = 100.0

#: Status codes of a tick, returned by the kernels and kept in ``status``.
LAW_OK = 0
LAW_NONFINITE = 1
LAW_ABSURD = 2
LAW_STATUS_NAMES = {LAW_OK: 'ok', LAW_NONFINITE: 'non-finite law state',
                    LAW_ABSURD: 'absurd law state'}


@njit(cache=True, inline='always')
def _sig(x, p):
    # sig(x)^p = |x|^p sign(x), notation below (6).
    return math.copysign(abs(x) ** p, x) if x != 0.0 else 0.0


@njit(cache=True, inline='always')
def _sat(x):
    return min(max(x, -1.0), 1.0)


@njit(cache=True, inline='always')
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, inline='always')
def _slots(k, d, dt):
    """Ring-buffer slots of q[k-1], q[k-d], q[k-2d] (length 2d), tau[k-d] (length d)."""
    n2 = 2 * d
    return (k - 1) % n2, (k - d) % n2, k % n2, k % d, 1.0 / ((d * dt) * (d * dt))


@njit(cache=True, inline='always')
def _velocity(j, q, S, q_hist, i1, first, a_vel, dt):
    """Step 2 for joint j: the differenced, low-passed velocity [rad/s] (every law's)."""
    dq = 0.0 if first else (q[j] - q_hist[i1, j]) / dt
    if a_vel != 1.0:  # a = 1 means the filter is off: y = x exactly
        dq = S[_S_DQ_FILT, j] + a_vel * (dq - S[_S_DQ_FILT, j])
    S[_S_DQ_FILT, j] = dq
    return dq


@njit(cache=True, inline='always')
def _front(j, q, qd, dqd, G, S, D, q_hist, i1, first, a_vel, dt, gamma1, gamma2):
    """Steps 1-3 for joint j: errors, velocity, integrand and its integral."""
    e = qd[j] - q[j]
    de = dqd[j] - _velocity(j, q, S, q_hist, i1, first, a_vel, dt)
    integrand = G[_G_ALPHA, j] * _sig(de, gamma1) + G[_G_BETA, j] * _sig(e, gamma2)
    # Anti-windup: a clamp (NaN passes through to the health check).
    limit = G[_G_INTEGRAL_LIMIT, j]
    integral = min(max(S[_S_INTEGRAL, j] + dt * integrand, -limit), limit)
    S[_S_INTEGRAL, j] = integral
    D[_D_E, j] = e
    D[_D_DE, j] = de
    D[_D_INTEGRAL, j] = integral
    return de, integrand, integral


@njit(cache=True, inline='always')
def _back(j, u, q, m_bar, limit, S, D, q_hist, tau_hist, i_d, i_2d, i_tau, a_acc,
          inv_eta_sq):
    """Steps 9-10 for joint j: TDE (14) and the clipped torque (15); returns tau.

    Shared by every law with a time-delay estimate (aitsm, itsm, tdc): ``u`` is the law's
    acceleration demand [rad/s^2], ``m_bar`` and ``limit`` its joint's inertia estimate and
    effort limit."""
    ddq = (q[j] - 2.0 * q_hist[i_d, j] + q_hist[i_2d, j]) * inv_eta_sq
    if a_acc != 1.0:
        ddq = S[_S_DDQ_FILT, j] + a_acc * (ddq - S[_S_DDQ_FILT, j])
    S[_S_DDQ_FILT, j] = ddq
    w_hat = tau_hist[i_tau, j] - m_bar * ddq
    raw = m_bar * u + w_hat
    # Never NaN into the history; the health check of the tick reports it.
    tau = min(max(raw, -limit), limit) if math.isfinite(raw) else 0.0
    # The estimator must see the torque that was applied: the clipped value is stored.
    tau_hist[i_tau, j] = tau
    q_hist[i_2d, j] = q[j]
    D[_D_U, j] = u
    D[_D_W_HAT, j] = w_hat
    D[_D_DDQ, j] = ddq
    D[_D_TAU_RAW, j] = raw
    D[_D_TAU, j] = tau
    return tau


@njit(cache=True, inline='always')
def _health(s, integral, raw, switching, limit, s_limit):
    """Status of one joint at this tick: LAW_OK, LAW_NONFINITE or LAW_ABSURD.

    ``switching`` is the amplitude of the law's switching term [N m] (``m_bar rho3_hat``;
    0 for a law without one)."""
    if not (math.isfinite(s) and math.isfinite(integral) and math.isfinite(raw)):
        return LAW_NONFINITE
    if (abs(s) > s_limit or abs(raw) > RAW_TORQUE_FACTOR * limit
            or switching > limit):
        return LAW_ABSURD
    return LAW_OK


@njit(cache=True, inline='always')
def _fault_zero(status, i_tau, tau_hist, D, out):
    """On a faulted tick: zero effort on every joint, and zero is what was applied."""
    if status != LAW_OK:
        for j in range(out.shape[0]):
            out[j] = 0.0
            tau_hist[i_tau, j] = 0.0
            D[_D_TAU, j] = 0.0
    return status


@njit(cache=True)
def _aitsm_tick(q, qd, dqd, ddqd, G, S, D, q_hist, tau_hist, k, first, a_vel, a_acc, dt, d,
                gamma1, gamma2, lam, out):
    i1, i_d, i_2d, i_tau, inv_eta_sq = _slots(k, d, dt)
    s_limit = MANIFOLD_LIMIT_PER_SAMPLE / dt
    status = LAW_OK
    for j in range(q.shape[0]):
        de, integrand, integral = _front(j, q, qd, dqd, G, S, D, q_hist, i1, first, a_vel,
                                         dt, gamma1, gamma2)
        k1, k2, theta_max = G[_G_K1, j], G[_G_K2, j], G[_G_THETA_MAX, j]
        theta_prev = S[_S_THETA, j]
        # 4. Manifold (6) with the gain of the previous tick.
        s = de + k1 * (1.0 + k2 * theta_prev) * integral
        abs_s = abs(s)
        # 5. Adaptive law (9): at or beyond a bound, move towards theta_max / 2.
        if theta_prev >= theta_max or theta_prev <= 0.0:
            theta_dot = G[_G_MU1, j] * abs_s * _sign(0.5 * theta_max - theta_prev)
        elif abs_s > G[_G_DELTA, j]:
            theta_dot = G[_G_MU1, j] * abs_s
        else:
            theta_dot = -G[_G_MU2, j] * abs_s
        theta = min(max(theta_prev + dt * theta_dot, 0.0), theta_max)
        S[_S_THETA, j] = theta
        # 6. Adaptive gains (10) and the rate of k_hat.
        k_hat = k1 * (1.0 + k2 * theta)
        rho3_hat = G[_G_K3, j] * (1.0 + G[_G_K4, j] * theta)
        k_hat_dot = k1 * k2 * (theta - theta_prev) / dt
        # 7. psi (12).
        psi = k_hat * integrand + k_hat_dot * integral
        # 8. Combined reaching law (8) in (11); sat(s/boundary) replaces sgn(s).
        u = (ddqd[j] + psi + G[_G_RHO1, j] * s + G[_G_RHO2, j] * _sig(s, lam)
             + rho3_hat * _sat(s / G[_G_BOUNDARY, j]))
        D[_D_S, j] = s
        D[_D_THETA, j] = theta
        D[_D_K_HAT, j] = k_hat
        D[_D_RHO3, j] = rho3_hat
        D[_D_K_HAT_DOT, j] = k_hat_dot
        D[_D_PSI, j] = psi
        m_bar, limit = G[_G_M_BAR, j], G[_G_LIMIT, j]
        out[j] = _back(j, u, q, m_bar, limit, S, D, q_hist, tau_hist, i_d, i_2d, i_tau, a_acc,
                       inv_eta_sq)
        status = max(status, _health(s, integral, D[_D_TAU_RAW, j], m_bar * rho3_hat, limit,
                                     s_limit))
    return _fault_zero(status, i_tau, tau_hist, D, out)


@njit(cache=True)
def _itsm_tick(q, qd, dqd, ddqd, G, S, D, q_hist, tau_hist, k, first, a_vel, a_acc, dt, d,
               gamma1, gamma2, lam, out):
    i1, i_d, i_2d, i_tau, inv_eta_sq = _slots(k, d, dt)
    s_limit = MANIFOLD_LIMIT_PER_SAMPLE / dt
    status = LAW_OK
    for j in range(q.shape[0]):
        de, integrand, integral = _front(j, q, qd, dqd, G, S, D, q_hist, i1, first, a_vel,
                                         dt, gamma1, gamma2)
        k1 = G[_G_K1, j]
        # Manifold (18) with the constant gain k1.
        s = de + k1 * integral
        abs_s = abs(s)
        # Monotone adaptation (17) with a dead zone: theta grows when |s| > delta, else holds.
        theta = S[_S_THETA, j]
        if abs_s > G[_G_DELTA, j]:
            theta = theta + dt * G[_G_MU, j] * abs_s
        S[_S_THETA, j] = theta
        a_hat = G[_G_K3, j] * (1.0 + G[_G_K4, j] * theta)
        psi = k1 * integrand
        u = ddqd[j] + psi + G[_G_RHO1, j] * s + a_hat * _sat(s / G[_G_BOUNDARY, j])
        D[_D_S, j] = s
        D[_D_THETA, j] = theta
        D[_D_K_HAT, j] = k1
        D[_D_RHO3, j] = a_hat
        D[_D_K_HAT_DOT, j] = 0.0
        D[_D_PSI, j] = psi
        m_bar, limit = G[_G_M_BAR, j], G[_G_LIMIT, j]
        out[j] = _back(j, u, q, m_bar, limit, S, D, q_hist, tau_hist, i_d, i_2d, i_tau, a_acc,
                       inv_eta_sq)
        status = max(status, _health(s, integral, D[_D_TAU_RAW, j], m_bar * a_hat, limit,
                                     s_limit))
    return _fault_zero(status, i_tau, tau_hist, D, out)


def k_hat_max(gains):
    """Largest manifold gain the gains allow [1/s], per joint.

    ``k1 (1 + k2 theta_max)`` for the proposed law (10), with theta in ``[0, theta_max]``;
    the constant ``k1`` for Controller 2 (18).
    """
    if gains.kind == 'aitsm':
        return gains.k1 * (1.0 + gains.k2 * gains.theta_max)
    return np.asarray(gains.k1, dtype=np.float64)


def integral_limit(gains):
    """Anti-windup bound of the manifold integral, ``INTEGRAL_TERM_LIMIT / k_hat_max``.

    Returns
    -------
    (n,) ndarray
        ``|I| <= integral_limit`` per joint, so that ``k_hat |I| <= INTEGRAL_TERM_LIMIT``
        [rad/s] whatever ``theta`` is (5 and 3.33 with the paper's gains).
    """
    return INTEGRAL_TERM_LIMIT / k_hat_max(gains)




@njit(cache=True)
def _store_clipped(out, tau, limit):
    """``out = clip(tau, -limit, limit)`` if every ``tau`` is finite (returns whether it
    was; ``out`` is left alone if not). One compiled call: it runs every tick with
    ``tde_torque: applied``."""
    for j in range(tau.shape[0]):
        if not np.isfinite(tau[j]):
            return False
    for j in range(tau.shape[0]):
        out[j] = min(max(tau[j], -limit[j]), limit[j])
    return True


class _TdeLaw:
    """History, filters, TDE (14), the output clip and the guards shared by every law.

    The ROS-free law object of :class:`aitsm_control.core.law_interface.Law`: a subclass
    names its gain class, the rows its gains are packed into, the rows of its state and its
    compiled tick (the signature of :func:`_aitsm_tick`); the rest (history, reset,
    ``set_gains``, ``record_applied``, diagnostics) is shared. A law without a time-delay
    estimate (``pid``) uses the history for its velocity only (``d = 1``).

    Attributes
    ----------
    status : int
        Health of the last step: :data:`LAW_OK`, :data:`LAW_NONFINITE` or
        :data:`LAW_ABSURD` (see the module docstring); ``LAW_OK`` after a reset.
    """

    gains_class = None
    _rows = ()
    _tick = None
    #: Rows of the state array S; the first four are those of the paper's laws.
    _n_state = 4
    #: Rows packed from a function of the gains instead of a gain of that name.
    _derived = {}

    def __init__(self, gains):
        if not isinstance(gains, self.gains_class):
            raise TypeError(f'{type(self).__name__} needs {self.gains_class.__name__}, got '
                            f'{type(gains).__name__}')
        self.dt = gains.dt
        self.n_joints = n = gains.n_joints
        self.d = d = gains.delay_ticks
        # Ring buffers: q[k-1] .. q[k-2d] at slot (k-i) mod 2d, tau[k-1] .. tau[k-d] at
        # slot (k-i) mod d.
        self._q_hist = np.zeros((2 * d, n))
        self._tau_hist = np.zeros((d, n))
        self._state = np.zeros((self._n_state, n))
        self._diag = np.zeros((len(DIAGNOSTIC_NAMES), n))
        self._diag_view = self._diag.view()
        self._diag_view.flags.writeable = False
        self._install(gains)
        self.reset(np.zeros(n))

    def _install(self, gains):
        self._gains = gains
        self._packed = np.ascontiguousarray(np.stack([
            np.broadcast_to(self._derived[name](gains) if name in self._derived
                            else getattr(gains, name), (self.n_joints,))
            for name in self._rows]), dtype=np.float64)
        self._a_vel = lowpass_coefficient(gains.velocity_cutoff_hz, self.dt)
        self._a_acc = lowpass_coefficient(
            getattr(gains, 'acceleration_cutoff_hz', 0.0), self.dt)
        self._scalars = self._kernel_scalars(gains)

    @staticmethod
    def _kernel_scalars(gains):
        """``(gamma1, gamma2, lambda)``: the scalar gains the kernel takes (0 if unused)."""
        return (0.0, 0.0, 0.0)

    def kernel_arguments(self):
        """The arrays and numbers the compiled tick takes after the reference, in order.

        ``(G, S, D, q_hist, tau_hist, k, first, a_vel, a_acc, dt, d, gamma1, gamma2, lam)``:
        the law's own arrays (advanced in place by the tick), for a loop that calls the
        kernel itself (:mod:`aitsm_control.simulation.closed_loop`).
        """
        return (self._packed, self._state, self._diag, self._q_hist, self._tau_hist,
                self._k, self._first, self._a_vel, self._a_acc, self.dt, self.d) + \
            tuple(self._scalars)

    @property
    def kernel(self):
        """The compiled tick of this law (see :meth:`kernel_arguments`)."""
        return self._tick

    @property
    def gains(self):
        """The gain object in force (immutable; replace it with :meth:`set_gains`)."""
        return self._gains

    def set_gains(self, gains):
        """Swap in a new gain object between ticks; the law's state carries over.

        Parameters
        ----------
        gains : AitsmGains or ItsmGains
            Same kind, joint names, ``dt`` and ``eta`` as the gains in force: those fix the
            size of the history buffers.

        Raises
        ------
        TypeError, ValueError
            If the kind or the structure differs; the gains in force stay.
        """
        if not isinstance(gains, self.gains_class):
            raise TypeError(f'expected {self.gains_class.__name__}, got {type(gains).__name__}')
        old = self._gains
        for name in ('joint_names', 'dt', 'eta'):
            if getattr(gains, name, None) != getattr(old, name, None):
                raise ValueError(f'parameter {name!r} cannot change while running '
                                 f'({getattr(old, name)!r} -> {getattr(gains, name)!r})')
        self._install(gains)
        self._gains_swapped(gains)

    def _gains_swapped(self, gains):
        """Keep the state within what new gains allow (called by :meth:`set_gains`)."""

    def _reset_state(self):
        """The law's own state after a reset (the paper's laws: ``theta = theta0``)."""
        self._state[_S_THETA] = self._gains.theta0

    def _integral_bound(self):
        """Bound of the ``integral`` diagnostic per joint, or None for a law without one."""
        return self._packed[_G_INTEGRAL_LIMIT]

    def _switching(self, j):
        """Amplitude of joint j's switching term at the last step [N m] (0 if none)."""
        return self._gains.m_bar[j] * self._diag[_D_RHO3, j]

    @property
    def integral_limit(self):
        """The anti-windup bound of the integral per joint, (n,) ndarray (a copy)."""
        return np.array(self._integral_bound(), dtype=np.float64)

    def reset(self, q0, tau0=None):
        """Clear the history before the first tick (``docs/law.md``, the reset).

        ``q[k<0] = q0``, ``tau[k<0] = tau0`` (0 by default), integral 0, ``theta = theta0``,
        filter states 0; the first tick after a reset takes ``dq = 0``.

        Parameters
        ----------
        q0 : (n,) array_like [rad]
            Joint positions the history is filled with.
        tau0 : (n,) array_like [N m], optional
            Torque the history is filled with, clipped to ``effort_limit``. The plain reset
            is ``tau0 = 0``. Passing the torque the drive is applying when the law takes
            over (a holding torque against gravity) makes the start bumpless: with
            ``tau0 = 0`` the first ticks command almost nothing and an arm that needs
            10 N m to hold itself sags before TDE has caught up. After a faulted step
            (``status != LAW_OK``), resume with the current sample and the torque applied
            at the last healthy tick.
        """
        q0 = self._vector(q0, 'q0')
        tau0 = np.zeros(self.n_joints) if tau0 is None else self._vector(tau0, 'tau0')
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(tau0))):
            raise ValueError(f'reset needs finite values, got q0 = {q0.tolist()!r}, '
                             f'tau0 = {tau0.tolist()!r}')
        limit = self._gains.effort_limit
        self._q_hist[:] = q0
        self._tau_hist[:] = np.clip(tau0, -limit, limit)
        self._state[:] = 0.0
        self._reset_state()
        self._diag[:] = 0.0
        self._k = 0
        self._first = True
        self.status = LAW_OK

    def _vector(self, x, name):
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n_joints,):
            raise ValueError(f'{name} has shape {x.shape}, expected ({self.n_joints},)')
        return x

    def step(self, q, qd, dqd, ddqd):
        """Run one tick of the law.

        Parameters
        ----------
        q : (n,) array_like [rad]
            Measured joint positions q[k].
        qd, dqd, ddqd : (n,) array_like [rad, rad/s, rad/s^2]
            Reference position, velocity and acceleration at tick k.

        Returns
        -------
        tau : (n,) ndarray [N m]
            Joint torque command, finite and within ``+-effort_limit``; zero on every joint
            when the health check fails. ``status`` then says how (:data:`LAW_NONFINITE`,
            :data:`LAW_ABSURD`) and :meth:`status_text` where; the caller reports the fault
            and resumes with :meth:`reset`.

        Raises
        ------
        ValueError
            If an input does not have shape ``(n,)``.
        """
        tau = np.empty(self.n_joints)
        gamma1, gamma2, lam = self._scalars
        self.status = self._tick(
            self._vector(q, 'q'), self._vector(qd, 'qd'), self._vector(dqd, 'dqd'),
            self._vector(ddqd, 'ddqd'), self._packed, self._state, self._diag, self._q_hist,
            self._tau_hist, self._k, self._first, self._a_vel, self._a_acc, self.dt, self.d,
            gamma1, gamma2, lam, tau)
        self._k += 1
        self._first = False
        return tau

    def record_applied(self, tau):
        """Tell the law the torque actually applied at the last step, if not its own.

        A safety stage after the law (an effort rate limit, a position limit) may change
        the command. TDE (14) must see the torque that was applied, so this overwrites the
        history entry the last :meth:`step` stored (its clipped output) with ``tau``,
        clipped to ``effort_limit``. Call it after :meth:`step` and before the next one.

        Parameters
        ----------
        tau : (n,) array_like [N m]
            Finite.
        """
        tau = self._vector(tau, 'tau')
        if not _store_clipped(self._tau_hist[(self._k - 1) % self.d], tau,
                              self._gains.effort_limit):
            raise ValueError(f'record_applied needs finite values, got {tau.tolist()!r}')

    def bridge_gap(self, missed, q_next, tau_held=None):
        """Keep the history on the nominal sample grid across samples the law did not see.

        The law runs at the nominal period ``dt`` only: its differences divide by ``dt``
        and TDE (14) reads the sample and the torque ``d`` ticks back. When the driver
        published ``missed`` samples between the last step and the next one (a late tick
        takes only the newest sample), call this before ``step(q_next)``: it inserts the
        missed ticks into the history, with positions interpolated linearly between the
        last stepped sample and ``q_next`` and the torque ``tau_held`` (what the driver
        applied over the gap: the last command, which it holds). The next step then reads
        ``q[k-1]``, ``q[k-d]``, ``q[k-2d]`` and ``tau[k-d]`` at their true times, so the
        velocity is the mean velocity over the gap and the TDE acceleration carries no
        spike of ``(missed * dt * dq) / (d * dt)^2``. The integral and the adaptive
        variable are not advanced over the missed ticks (an error of ``missed * dt * g``
        in the integral). See ``docs/performance.md``, "Late and missed ticks": measured on
        the simulated arm it tracks worse than stepping on (``bench/late_ticks.py``), so the
        controller node does not use it; it is here for that comparison and for laws
        without TDE's two interleaved chains.

        Parameters
        ----------
        missed : int
            Samples missed; nothing happens for ``missed <= 0`` or before the first step
            after a reset.
        q_next : (n,) array_like [rad]
            The sample the next step will get.
        tau_held : (n,) array_like [N m], optional
            Torque applied over the gap, clipped to ``effort_limit``; default the torque the
            history holds for the last step.
        """
        m = int(missed)
        if m <= 0 or self._first:
            return
        q_next = self._vector(q_next, 'q_next')
        d, k = self.d, self._k
        n2 = 2 * d
        q_prev = self._q_hist[(k - 1) % n2].copy()
        if tau_held is None:
            tau = self._tau_hist[(k - 1) % d].copy()
        else:
            limit = self._gains.effort_limit
            tau = np.clip(self._vector(tau_held, 'tau_held'), -limit, limit)
        # Missed ticks are k .. k+m-1 and q_next is tick k+m; the history keeps 2d samples
        # and d torques, so only the last ones of a long gap are written.
        for r in range(max(0, m - n2), m):
            self._q_hist[(k + r) % n2] = q_prev + ((r + 1) / (m + 1)) * (q_next - q_prev)
        for r in range(max(0, m - d), m):
            self._tau_hist[(k + r) % d] = tau
        self._k = k + m

    def status_text(self):
        """What the health check found at the last step, for a log line.

        Returns
        -------
        str
            ``'ok'``, or e.g. ``"absurd law state: joint1 s = -1e+09 rad/s (limit +-1000)"``
            listing every joint and quantity that broke a rule.
        """
        if self.status == LAW_OK:
            return LAW_STATUS_NAMES[LAW_OK]
        d, g = self._diag, self._gains
        limit = g.effort_limit
        s_limit = MANIFOLD_LIMIT_PER_SAMPLE / self.dt
        problems = []
        for j, name in enumerate(g.joint_names):
            s, integral, raw = d[_D_S, j], d[_D_INTEGRAL, j], d[_D_TAU_RAW, j]
            switching = self._switching(j)
            for label, value, unit, bound in (
                    ('s', s, 'rad/s', s_limit), ('integral', integral, '', math.inf),
                    ('tau_raw', raw, 'N m', RAW_TORQUE_FACTOR * limit[j]),
                    ('m_bar*rho3_hat', switching, 'N m', limit[j])):
                if not math.isfinite(value) or abs(value) > bound:
                    unit_text = f' {unit}' if unit else ''
                    bound_text = '' if math.isinf(bound) else f' (limit +-{bound:g})'
                    problems.append(f'{name} {label} = {value:g}{unit_text}{bound_text}')
        return f'{LAW_STATUS_NAMES[self.status]}: ' + ', '.join(problems or ['(no detail)'])

    def diagnostic_array(self):
        """The live diagnostics array, ``(len(DIAGNOSTIC_NAMES), n)``, rows in that order.

        Read-only and updated in place by every step: no copies, for a tick that copies
        rows into its own message. :meth:`diagnostics` gives independent copies by name.
        """
        return self._diag_view

    def diagnostics(self):
        """Values after the last step (zeros before the first).

        Returns
        -------
        dict of str to (n,) ndarray
            ``e`` error [rad], ``de`` error rate [rad/s], ``s`` manifold [rad/s], ``theta``
            adaptive variable, ``k_hat`` manifold gain [1/s], ``rho3_hat`` switching gain
            [rad/s^2] (A_hat for Controller 2), ``k_hat_dot``, ``psi`` and ``u``
            [rad/s^2], ``integral``, ``ddq_delayed`` [rad/s^2], ``w_hat`` TDE estimate,
            ``tau_raw`` before the clip and ``tau`` after it [N m]; ``saturated`` (the clip
            was active), ``nonfinite`` (the raw torque overflowed) and ``integral_clamped``
            (the anti-windup clamp holds the integral at its bound) flags.
        """
        out = {name: self._diag[i].copy() for i, name in enumerate(DIAGNOSTIC_NAMES)}
        out['saturated'] = np.abs(out['tau_raw']) > self._gains.effort_limit
        out['nonfinite'] = ~np.isfinite(out['tau_raw'])
        bound = self._integral_bound()
        out['integral_clamped'] = (np.zeros(self.n_joints, dtype=bool) if bound is None
                                   else np.abs(out['integral']) >= bound)
        return out


class AitsmController(_TdeLaw):
    """TDE-based adaptive integral terminal sliding mode control, eqs. (6)-(15).

    Parameters
    ----------
    gains : AitsmGains

    Examples
    --------
    >>> from aitsm_control.core import make_controller, load_params_file
    >>> ctrl = make_controller('aitsm', load_params_file('config/aitsm.yaml'), 0.001)
    >>> ctrl.reset([0.0, 0.0])
    >>> tau = ctrl.step([0.0, 0.0], [0.01, 0.0], [0.0, 0.0], [0.0, 0.0])
    """

    gains_class = AitsmGains
    _rows = _AITSM_ROWS
    _tick = staticmethod(_aitsm_tick)
    _derived = {'integral_limit': integral_limit}

    @staticmethod
    def _kernel_scalars(gains):
        return (gains.gamma1, gains.gamma2, gains.lam)

    def _gains_swapped(self, gains):
        # A smaller theta_max must not leave theta outside the new bounds.
        np.clip(self._state[_S_THETA], 0.0, gains.theta_max, out=self._state[_S_THETA])


class ItsmController(_TdeLaw):
    """Controller 2: the ITSM law of [52] with TDE added, as ``docs/law.md`` reads it.

    Manifold (18) with the constant gain k1, ``s = de + k1*I``; ``u = ddqd + k1*g + rho1*s +
    A_hat*sat(s/boundary)`` with ``A_hat = k3*(1 + k4*theta)`` and ``theta_dot = mu*|s|``
    when ``|s| > delta``, else 0 (the monotone law (17) with a dead zone); then the same TDE
    and output clip as :class:`AitsmController`. ``diagnostics()['k_hat']`` is the constant
    k1 and ``'rho3_hat'`` is A_hat.

    Parameters
    ----------
    gains : ItsmGains
    """

    gains_class = ItsmGains
    _rows = _ITSM_ROWS
    _tick = staticmethod(_itsm_tick)
    _derived = {'integral_limit': integral_limit}

    @staticmethod
    def _kernel_scalars(gains):
        # lambda is unused by Controller 2; 0.5 is what it was always given.
        return (gains.gamma1, gains.gamma2, 0.5)


#: Rows of :data:`DIAGNOSTIC_NAMES` the paper's laws write, and their meaning.
_SMC_DIAGNOSTICS = {
    'e': 'position error qd - q [rad]', 'de': 'velocity error dqd - dq [rad/s]',
    's': 'sliding variable [rad/s]', 'theta': 'adaptive variable [-]',
    'k_hat': 'manifold gain [1/s]', 'rho3_hat': 'switching gain [rad/s^2]',
    'k_hat_dot': 'rate of k_hat [1/s^2]', 'psi': 'psi of (12) [rad/s^2]',
    'u': 'acceleration demand [rad/s^2]', 'w_hat': 'time-delay estimate (14) [N m]',
    'ddq_delayed': 'acceleration eta ago [rad/s^2]', 'tau_raw': 'torque before the clip [N m]',
    'tau': 'torque commanded [N m]', 'integral': 'manifold integral [rad]'}
AITSM_DIAGNOSTICS = dict(_SMC_DIAGNOSTICS)
ITSM_DIAGNOSTICS = dict(_SMC_DIAGNOSTICS, k_hat='the constant k1 [1/s]',
                        rho3_hat='A_hat = k3 (1 + k4 theta) [rad/s^2]', k_hat_dot='0 [1/s^2]')
