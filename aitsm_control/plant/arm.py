"""Simulated cable-driven arm: `ArmBatch` (B arms) and `FlexibleJointArm` (one arm).

Flexible-joint 2-link arm of Wang et al. (2018), eqs. (1)-(3), integrated with fixed-step
RK4 (``integration_dt``, torque held over the control tick), with the practical effects a
real drive adds (effort clamp, actuation delay, measurement noise and encoder
quantization, disturbance torque), each a parameter so that trials can switch it on. One
control tick of all B arms is one jitted call.

Conventions
-----------
- ``tau`` is the motor-side command [N m]; ``step`` clamps it to +-effort_limit, pushes it
  into a delay line of ``actuation_delay_ticks`` ticks and applies the command that comes
  out (the current one when the delay is 0).
- ``reset`` puts the arm in static equilibrium: dq = dphi = 0, phi = q + g(q) / k_p
  (constant disturbance torque not included), and fills the delay line with the holding
  torque g(q0) (clamped), i.e. the drive was holding the arm before t = 0. A command equal
  to `gravity_torque` (q0) then keeps the arm at rest. The effort reported right after a
  reset is that holding torque.
- ``measure`` returns what an encoder driver reports at the end of the last tick:
  ``q_meas = round((q + n) / res) * res`` with n ~ N(0, position_noise_std^2) (``res`` =
  encoder_resolution_deg in rad; no rounding if 0), ``dq_meas`` = finite difference of
  ``q_meas`` over dt (0 right after a reset), and the effort applied during the tick.
- Noise comes from ``numpy.random.default_rng(seed)`` per arm, re-seeded at every reset,
  so a run is a pure function of the parameters, q0 and the commands.

This module never imports rclpy.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from . import dynamics as dyn
from .params import ARM_PARAMS, ArmParams, n_substeps

__all__ = ['ArmBatch', 'FlexibleJointArm']


# The payload rule is the schema's (also what the simulator node checks a live change with).
_PAYLOAD = next(spec for spec in ARM_PARAMS if spec.name == 'payload_kg')


def _payload_checked(v) -> float:
    return _PAYLOAD.parse(v)


class ArmBatch:
    """B independent simulated arms stepped together.

    Parameters
    ----------
    params : sequence of ArmParams, length B >= 1
        May differ per arm (payload, noise, delay, ...), but all must have the same
        ``integration_dt``.
    dt : float [s], optional
        Control period; default ``1 / params[0].rate_hz``. ``integration_dt`` must divide it.

    Raises
    ------
    ValueError
        Empty list, non-ArmParams entries, different integration_dt, or integration_dt
        not dividing dt.
    """

    def __init__(self, params: Sequence[ArmParams], dt: float | None = None) -> None:
        params = list(params)
        if not params:
            raise ValueError('params: bad value []; valid range: a list of >= 1 ArmParams')
        for i, p in enumerate(params):
            if not isinstance(p, ArmParams):
                raise ValueError(f'params[{i}]: bad value {p!r}; expected an ArmParams')
        if dt is None:
            dt = params[0].control_dt
        dt = float(dt)
        nsub = {n_substeps(p.integration_dt, dt) for p in params}
        if len(nsub) != 1:
            raise ValueError(
                'integration_dt: bad value '
                f'{sorted({p.integration_dt for p in params})!r}; valid range: the same '
                'value for all arms of a batch'
            )
        self._params = params
        self._dt = dt
        self._nsub = nsub.pop()
        nb = len(params)
        self._nb = nb
        self._p = np.ascontiguousarray(np.stack([dyn.params_vector(p) for p in params]))
        self._lim = np.array([p.effort_limit for p in params], dtype=np.float64)
        self._delay = np.array([p.actuation_delay_ticks for p in params], dtype=np.int64)
        self._res = np.array([math.radians(p.encoder_resolution_deg) for p in params])
        self._std = np.array([p.position_noise_std for p in params])
        self._noisy = [b for b in range(nb) if self._std[b] > 0.0]
        self._x = np.zeros((nb, 8))
        self._buf = np.zeros((nb, int(self._delay.max()) + 1, 2))
        self._noise = np.zeros((nb, 2))
        self._qm = np.zeros((nb, 2))
        self._dqm = np.zeros((nb, 2))
        self._eff = np.zeros((nb, 2))
        self._rngs = [None] * nb
        self._tick = 0
        self.reset()

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return self._nb

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._dt

    @property
    def n_substeps(self) -> int:
        """RK4 substeps per control tick."""
        return self._nsub

    @property
    def params(self) -> list[ArmParams]:
        """Current parameters of each arm (payload included)."""
        return list(self._params)

    @property
    def q(self) -> np.ndarray:
        """(B, 2) ndarray [rad], true link angles."""
        return self._x[:, 0:2].copy()

    @property
    def dq(self) -> np.ndarray:
        """(B, 2) ndarray [rad/s], true link rates."""
        return self._x[:, 2:4].copy()

    @property
    def phi(self) -> np.ndarray:
        """(B, 2) ndarray [rad], true motor angles (joint coordinates)."""
        return self._x[:, 4:6].copy()

    @property
    def dphi(self) -> np.ndarray:
        """(B, 2) ndarray [rad/s], true motor rates (joint coordinates)."""
        return self._x[:, 6:8].copy()

    @property
    def state(self) -> np.ndarray:
        """(B, 8) ndarray, ``[q1, q2, dq1, dq2, phi1, phi2, dphi1, dphi2]`` (copy)."""
        return self._x.copy()

    @property
    def t(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._tick * self._dt

    @property
    def tick(self) -> int:
        """Control ticks since the last reset."""
        return self._tick

    @property
    def payload_kg(self) -> np.ndarray:
        """(B,) ndarray [kg], tip payload per arm; settable (scalar or (B,)), live."""
        return self._p[:, dyn.P_MP].copy()

    @payload_kg.setter
    def payload_kg(self, value) -> None:
        vals = np.broadcast_to(np.asarray(value, dtype=object), (self._nb,))
        new = [_payload_checked(v) for v in vals]
        for b, m in enumerate(new):
            self._p[b, dyn.P_MP] = m
            self._params[b] = self._params[b].replace(payload_kg=m)

    # ------------------------------------------------------------------ helpers
    def _as_b2(self, name: str, v) -> np.ndarray:
        a = np.ascontiguousarray(v, dtype=np.float64)
        if a.shape != (self._nb, 2):
            raise ValueError(f'{name}: bad shape {a.shape}; expected ({self._nb}, 2)')
        return a

    def _draw_noise(self) -> None:
        for b in self._noisy:
            row = self._noise[b]
            self._rngs[b].standard_normal(out=row)
            row *= self._std[b]

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        return np.stack([dyn.gravity_vector(q[b], self._p[b]) for b in range(self._nb)])

    # ------------------------------------------------------------------ API
    def reset(self, q0=None) -> None:
        """Reset time, delay line, noise generators and put each arm at static equilibrium.

        Parameters
        ----------
        q0 : (B, 2) array_like [rad], optional
            Link angles; default each arm's ``initial_positions``.
        """
        if q0 is None:
            q0 = np.array([p.initial_positions for p in self._params], dtype=np.float64)
        q0 = self._as_b2('q0', q0)
        if not np.all(np.isfinite(q0)):
            raise ValueError(f'q0: bad value {q0.tolist()!r}; valid range: finite numbers')
        g = self._gravity(q0)
        kp = self._p[:, [dyn.P_KP1, dyn.P_KP2]]
        self._x[:, 0:2] = q0
        self._x[:, 2:4] = 0.0
        self._x[:, 4:6] = q0 + g / kp
        self._x[:, 6:8] = 0.0
        hold = np.clip(g, -self._lim, self._lim)
        self._buf[:] = hold[:, None, :]
        self._eff[:] = hold
        self._tick = 0
        self._rngs = [np.random.default_rng(p.seed) for p in self._params]
        self._noise[:] = 0.0
        self._draw_noise()
        dyn.measure_batch(self._x, self._noise, self._res, self._qm, self._dqm, self._dt, True)

    def set_state(self, q, dq=None, phi=None, dphi=None) -> None:
        """Overwrite the true state (time and delay line unchanged; measurement re-read).

        Parameters
        ----------
        q : (B, 2) array_like [rad]
        dq : (B, 2) array_like [rad/s], optional, default 0
        phi : (B, 2) array_like [rad], optional, default the static preload q + g(q)/k_p
        dphi : (B, 2) array_like [rad/s], optional, default 0
        """
        q = self._as_b2('q', q)
        dq = np.zeros((self._nb, 2)) if dq is None else self._as_b2('dq', dq)
        if phi is None:
            kp = self._p[:, [dyn.P_KP1, dyn.P_KP2]]
            phi = q + self._gravity(q) / kp
        phi = self._as_b2('phi', phi)
        dphi = np.zeros((self._nb, 2)) if dphi is None else self._as_b2('dphi', dphi)
        x = np.concatenate([q, dq, phi, dphi], axis=1)
        if not np.all(np.isfinite(x)):
            raise ValueError('state: bad value (not finite); valid range: finite numbers')
        self._x[:] = x
        self._draw_noise()
        dyn.measure_batch(self._x, self._noise, self._res, self._qm, self._dqm, self._dt, True)

    def _step(self, tau: np.ndarray) -> None:
        if self._noisy:
            self._draw_noise()
        bad = dyn.tick_batch(
            self._x, self._tick, self._dt, self._nsub, tau, self._buf, self._delay,
            self._lim, self._p, self._noise, self._res, self._qm, self._dqm, self._eff,
        )
        if bad >= 0:
            raise ValueError(f'tau[{bad}]: bad value {tau[bad].tolist()!r}; must be finite')
        self._tick += 1

    def step(self, tau) -> None:
        """Advance all arms by one control tick dt (eqs. (1)-(3), RK4).

        Parameters
        ----------
        tau : (B, 2) array_like [N m]
            Motor-side command per arm, held over the tick, clamped to effort_limit and
            delayed by actuation_delay_ticks.
        """
        self._step(self._as_b2('tau', tau))

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_meas [rad], dq_meas [rad/s], effort [N m]), each (B, 2), copies."""
        return self._qm.copy(), self._dqm.copy(), self._eff.copy()

    def energy(self) -> np.ndarray:
        """(B,) ndarray [J]: kinetic (links + motors) + gravity + cable potential energy."""
        return np.array([dyn.energy(self._x[b], self._p[b]) for b in range(self._nb)])

    def gravity_torque(self, q=None) -> np.ndarray:
        """Static joint torques g(q) incl. payload, (B, 2) [N m]; q (B, 2) [rad], default
        the current true q."""
        q = self._x[:, 0:2].copy() if q is None else self._as_b2('q', q)
        return self._gravity(q)

    def mass_matrix(self, q=None) -> np.ndarray:
        """Link inertia matrices M(q) incl. payload, (B, 2, 2) [kg m^2]; q (B, 2) [rad],
        default the current true q."""
        q = self._x[:, 0:2].copy() if q is None else self._as_b2('q', q)
        return np.stack([dyn.mass_matrix(q[b], self._p[b]) for b in range(self._nb)])


class FlexibleJointArm:
    """One simulated arm (a batch of one); same conventions as `ArmBatch`, shapes (2,).

    Parameters
    ----------
    params : ArmParams
    dt : float [s], optional
        Control period; default ``1 / params.rate_hz``.
    """

    def __init__(self, params: ArmParams, dt: float | None = None) -> None:
        self._b = ArmBatch([params], dt=dt)
        self._qm = self._b._qm[0]
        self._dqm = self._b._dqm[0]
        self._eff = self._b._eff[0]

    @property
    def batch(self) -> ArmBatch:
        """The underlying batch of one."""
        return self._b

    @property
    def params(self) -> ArmParams:
        """Current parameters (payload included)."""
        return self._b._params[0]

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._b.dt

    @property
    def n_substeps(self) -> int:
        """RK4 substeps per control tick."""
        return self._b.n_substeps

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the two joints (:class:`~aitsm_control.plant.Plant`)."""
        return tuple(self._b._params[0].joint_names)

    @property
    def n_joints(self) -> int:
        """Number of joints, 2 (:class:`~aitsm_control.plant.Plant`)."""
        return 2

    @property
    def effort_limit(self) -> np.ndarray:
        """(2,) ndarray [N m], clamp of the applied motor torque (a copy)."""
        return self._b._lim[0].copy()

    @property
    def q(self) -> np.ndarray:
        """(2,) ndarray [rad], true link angles."""
        return self._b._x[0, 0:2].copy()

    @property
    def dq(self) -> np.ndarray:
        """(2,) ndarray [rad/s], true link rates."""
        return self._b._x[0, 2:4].copy()

    @property
    def phi(self) -> np.ndarray:
        """(2,) ndarray [rad], true motor angles (joint coordinates)."""
        return self._b._x[0, 4:6].copy()

    @property
    def dphi(self) -> np.ndarray:
        """(2,) ndarray [rad/s], true motor rates (joint coordinates)."""
        return self._b._x[0, 6:8].copy()

    @property
    def state(self) -> np.ndarray:
        """(8,) ndarray, ``[q1, q2, dq1, dq2, phi1, phi2, dphi1, dphi2]`` (copy)."""
        return self._b._x[0].copy()

    @property
    def t(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._b.t

    @property
    def tick(self) -> int:
        """Control ticks since the last reset."""
        return self._b.tick

    @property
    def payload_kg(self) -> float:
        """Tip payload [kg]; settable, takes effect at the next step."""
        return float(self._b._p[0, dyn.P_MP])

    @payload_kg.setter
    def payload_kg(self, value) -> None:
        self._b.payload_kg = value

    def reset(self, q0=None) -> None:
        """Reset to static equilibrium at q0 (2,) [rad], default ``initial_positions``."""
        self._b.reset(None if q0 is None else np.reshape(np.asarray(q0, float), (1, 2)))

    def set_state(self, q, dq=None, phi=None, dphi=None) -> None:
        """Overwrite the true state; each argument (2,), see `ArmBatch.set_state`."""

        def r(v):
            return None if v is None else np.reshape(np.asarray(v, float), (1, 2))

        self._b.set_state(r(q), r(dq), r(phi), r(dphi))

    def step(self, tau) -> None:
        """Advance one control tick; tau (2,) [N m] motor-side command."""
        a = np.asarray(tau, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f'tau: bad shape {a.shape}; expected (2,)')
        self._b._step(a.reshape(1, 2))

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (q_meas [rad], dq_meas [rad/s], effort [N m]), each (2,), copies."""
        return self._qm.copy(), self._dqm.copy(), self._eff.copy()

    def energy(self) -> float:
        """Kinetic (links + motors) + gravity + cable potential energy [J]."""
        return float(dyn.energy(self._b._x[0], self._b._p[0]))

    def gravity_torque(self, q=None) -> np.ndarray:
        """Static joint torques g(q) incl. payload, (2,) [N m]; q (2,) [rad], default the
        current true q."""
        q = self._b._x[0, 0:2].copy() if q is None else np.asarray(q, dtype=np.float64)
        if q.shape != (2,):
            raise ValueError(f'q: bad shape {q.shape}; expected (2,)')
        return dyn.gravity_vector(np.ascontiguousarray(q), self._b._p[0])

    def mass_matrix(self, q=None) -> np.ndarray:
        """Link inertia matrix M(q) incl. payload, (2, 2) [kg m^2]; q (2,) [rad]."""
        q = self._b._x[0, 0:2].copy() if q is None else np.asarray(q, dtype=np.float64)
        if q.shape != (2,):
            raise ValueError(f'q: bad shape {q.shape}; expected (2,)')
        return dyn.mass_matrix(np.ascontiguousarray(q), self._b._p[0])
