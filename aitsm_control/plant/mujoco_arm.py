"""An arm given as a model file (MJCF or URDF), simulated by MuJoCo: `MujocoArm`.

The model file gives the dynamics: joints, masses, centres of mass, inertias, gravity,
the integration timestep, joint damping, armature and friction loss. `MujocoArm` adds what a
drive and its encoders add, with the conventions of
:class:`~aitsm_control.plant.FlexibleJointArm` (docs/simulator.md, "An arm from a model
file"):

- **Actuated joints.** In an MJCF file, the joints driven by ``motor`` actuators, in the
  actuators' order; their effort limit is the tightest of ``ctrlrange`` x gear,
  ``forcerange`` x gear and the joint's ``actuatorfrcrange``. A URDF gives MuJoCo no
  actuators: every non-fixed joint is actuated, in MuJoCo's joint order, limited by its
  ``<limit effort>`` (which MuJoCo keeps as ``actuatorfrcrange``). The key
  ``effort_limit`` overrides the model's. The plant applies the joint torque itself
  (``qfrc_applied``); the model's actuators stay at zero control.
- **Clamp and delay.** ``step`` clamps the command to +-effort_limit, pushes it into a
  delay line of ``actuation_delay_ticks`` ticks and applies the command that comes out,
  held over the control period; the effort reported is that applied torque.
- **Disturbance.** ``tau_d = d_0 + A sin(2 pi f t)`` per joint is subtracted on the link
  side (eq. (2)); ``t`` restarts at every reset.
- **Coulomb friction** (``coulomb_friction``, ``friction_velocity_scale``): the link
  friction ``f_c tanh(dq / v_s)`` of eq. (2), subtracted on the link side as
  ``FlexibleJointArm`` does, on top of the model's own damping and friction loss. It is
  evaluated at the rate at the start of every MuJoCo step (its slope ``f_c / v_s`` is
  stiff: once per control period would be neither stable nor accurate).
- **Encoder.** ``q_meas = round((q + n) / res) * res`` with n ~ N(0, position_noise_std^2)
  from ``numpy.random.default_rng(seed)``, re-seeded at every reset; ``dq_meas`` is the
  finite difference of ``q_meas`` over the control period (0 right after a reset).
- **Reset.** ``reset(q0)`` puts the actuated joints at ``q0`` at rest (the other degrees of
  freedom at the model's ``qpos0``) and fills the delay line with the holding torque
  :meth:`MujocoArm.gravity_torque` (q0), clamped: the drive was holding the arm before t = 0.
- **Elastic transmission** (``elastic_transmission: true``): each actuated joint is driven
  through a motor inertia behind a cable, the paper's eqs. (1) and (3)::

      I ddphi + d_m dphi = tau - tau_s,     tau_s = k_p (phi - q) + k_d (dphi - dq)

  with ``tau_s - tau_d`` applied to the link. The motor states live outside MuJoCo and are
  integrated in the same substeps as the links, by the semi-implicit (symplectic) Euler
  step MuJoCo's Euler integrator takes: the cable torque is evaluated at the state at the
  start of the substep, the rates are advanced with it and the angles with the new rates.
  The whole system so takes one symplectic Euler step, whose energy error stays bounded
  (of order ``h omega`` relative, no drift) instead of growing. (With another integrator in
  the model, the links take its step under the cable torque of the substep's start: the
  coupling stays first order.) At a reset the cable is preloaded,
  ``phi = q0 + g(q0) / k_p``.
- **Payload** (``payload_kg``, live): a point mass added to the inertial of the body that
  holds the model's site named ``payload`` at that site, else to the body of the last
  actuated joint at its centre of mass.
- **Blow-up.** When MuJoCo finds a step unstable it resets its data; the plant makes its
  state NaN instead, which every check of the state sees.

MuJoCo is imported here and only here; this module never imports rclpy.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from .model_params import MODEL_ARM_PARAMS, ModelArmParams, check_timestep

__all__ = ['MujocoArm', 'load_model']

_MOTOR = (int(mujoco.mjtGain.mjGAIN_FIXED), int(mujoco.mjtBias.mjBIAS_NONE),
          int(mujoco.mjtDyn.mjDYN_NONE))
_ACTUATED_TYPES = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_PAYLOAD = next(spec for spec in MODEL_ARM_PARAMS if spec.name == 'payload_kg')


# ---------------------------------------------------------------------- loading
def _urdf_for_mujoco(path: Path) -> str:
    """The URDF as MuJoCo should read it: inertials only (no visual / collision geometry,
    so missing meshes cannot stop the load), ``discardvisual`` set."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f'{path}: not a valid URDF (XML): {exc}') from None
    if root.tag != 'robot':
        raise ValueError(f'{path}: not a valid URDF: the root element is <{root.tag}>, '
                         'expected <robot>')
    for link in root.iter('link'):
        for tag in ('visual', 'collision'):
            for el in link.findall(tag):
                link.remove(el)
    ext = root.find('mujoco')
    if ext is None:
        ext = ET.SubElement(root, 'mujoco')
    compiler = ext.find('compiler')
    if compiler is None:
        compiler = ET.SubElement(ext, 'compiler')
    compiler.set('discardvisual', 'true')
    return ET.tostring(root, encoding='unicode')


def _without_meshes(path: Path) -> mujoco.MjModel:
    """The MJCF at ``path`` compiled with its mesh geoms and mesh assets removed."""
    spec = mujoco.MjSpec.from_file(str(path))
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    return spec.compile()


def load_model(model_file: str | Path) -> mujoco.MjModel:
    """Load an MJCF (``.xml``) or URDF (``.urdf``) file into a MuJoCo model.

    A URDF is read for its inertials only: its ``<visual>`` and ``<collision>`` elements are
    dropped before MuJoCo sees it. An MJCF whose mesh files cannot be read is loaded
    again without its mesh geoms (with a ``UserWarning``), if it then compiles.

    Parameters
    ----------
    model_file : str or Path

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    ValueError
        Missing file, another suffix, or MuJoCo's error; the message names the file and
        quotes MuJoCo.
    """
    path = Path(model_file)
    if not path.is_file():
        raise ValueError(f'model_file {str(path)!r}: no such file')
    suffix = path.suffix.lower()
    if suffix not in ('.xml', '.urdf'):
        raise ValueError(f"model_file {str(path)!r}: expected an MJCF '.xml' or a URDF "
                         "'.urdf' file")
    try:
        if suffix == '.urdf':
            return mujoco.MjModel.from_xml_string(_urdf_for_mujoco(path))
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        message = str(exc).strip()
        if suffix == '.xml' and ('mesh' in message.lower() or 'opening file' in message):
            try:
                model = _without_meshes(path)
            except Exception:  # noqa: BLE001 - the first error is the one to report
                model = None
            if model is not None:
                warnings.warn(f'{path}: loaded without its mesh geoms ({message})',
                              stacklevel=2)
                return model
        raise ValueError(f'{path}: MuJoCo cannot load the model: {message}') from None


def _actuated_joints(model: mujoco.MjModel, path: str, urdf: bool):
    """(joint ids, effort limits or nan) of the actuated joints, in the plant's order."""
    if model.nu == 0 and not urdf:
        raise ValueError(f'{path}: no actuated joints: the model has no motor actuators')
    joints, limits = [], []
    if urdf:
        candidates = [(j, math.inf) for j in range(model.njnt)
                      if int(model.jnt_type[j]) in _ACTUATED_TYPES]
        if not candidates:
            raise ValueError(f'{path}: no actuated joints: the URDF has no revolute, '
                             'continuous or prismatic joint')
    else:
        candidates = []
        for a in range(model.nu):
            name = model.actuator(a).name or f'#{a}'
            kind = (int(model.actuator_gaintype[a]), int(model.actuator_biastype[a]),
                    int(model.actuator_dyntype[a]))
            if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or \
                    kind != _MOTOR:
                raise ValueError(f'{path}: actuator {name!r} is not a motor on a joint; the '
                                 'plant drives joints with <motor joint=...> actuators only')
            j = int(model.actuator_trnid[a, 0])
            if int(model.jnt_type[j]) not in _ACTUATED_TYPES:
                raise ValueError(f'{path}: actuator {name!r} drives joint '
                                 f'{model.joint(j).name!r}, which is not a hinge or slide')
            gear = abs(float(model.actuator_gear[a, 0]) * float(model.actuator_gainprm[a, 0]))
            limit = math.inf
            if model.actuator_ctrllimited[a]:
                lo, hi = model.actuator_ctrlrange[a]
                limit = min(limit, gear * min(-lo, hi))
            if model.actuator_forcelimited[a]:
                lo, hi = model.actuator_forcerange[a]
                limit = min(limit, abs(float(model.actuator_gear[a, 0])) * min(-lo, hi))
            candidates.append((j, limit))
    for j, limit in candidates:
        if j in joints:
            raise ValueError(f'{path}: joint {model.joint(j).name!r} is driven by more than '
                             'one actuator')
        if model.jnt_actfrclimited[j]:
            lo, hi = model.jnt_actfrcrange[j]
            limit = min(limit, min(-lo, hi))
        joints.append(j)
        limits.append(limit if math.isfinite(limit) and limit > 0.0 else math.nan)
    return np.array(joints, dtype=np.int64), np.array(limits)


def _payload_place(model: mujoco.MjModel, last_joint: int):
    """(body, point in the body frame) where a payload sits: the site named ``payload``,
    else the centre of mass of the body of the last actuated joint."""
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, 'payload')
    if site >= 0:
        return int(model.site_bodyid[site]), model.site_pos[site].copy()
    body = int(model.jnt_bodyid[last_joint])
    return body, model.body_ipos[body].copy()


def _with_point_mass(m0, c0, inertia0, quat0, mass, point):
    """A body's inertial (mass, centre of mass, principal inertia, its frame's quaternion)
    with a point mass added at ``point``, all in the body frame (parallel-axis theorem)."""
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, quat0)
    rot = rot.reshape(3, 3)
    m = m0 + mass
    c = (m0 * c0 + mass * point) / m

    def shifted(mass_, r):
        return mass_ * (np.dot(r, r) * np.eye(3) - np.outer(r, r))

    tensor = rot @ np.diag(inertia0) @ rot.T + shifted(m0, c0 - c) + shifted(mass, point - c)
    inertia, axes = np.linalg.eigh(tensor)
    if np.linalg.det(axes) < 0.0:
        axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).ravel())
    return m, c, inertia, quat


# ---------------------------------------------------------------------- kernels
# Rows of the packed per-joint arrays the kernels take (fewer arrays: a cheaper call).
_ADR_QPOS, _ADR_DOF = 0, 1
_P_KP, _P_KD, _P_D0, _P_AMP, _P_OMEGA, _P_INERTIA, _P_DAMPING, _P_FC, _P_VS = range(9)
_S_PHI, _S_DPHI, _S_TAU_S, _S_U = range(4)


@njit(cache=True)
def _apply(cmd, lim, buf, slot_in, slot_out, js, qfrc, adr, jp, write_qfrc):
    """Clamp the command, push it into the delay line, pop the applied torque into
    ``js[_S_U]``; with ``write_qfrc`` also write ``u - d_0`` as the joint torque of the whole
    period. Returns -1, or the index of the first command that is not finite (then nothing
    was changed)."""
    n = cmd.shape[0]
    for j in range(n):
        if not math.isfinite(cmd[j]):
            return j
    for j in range(n):
        buf[slot_in, j] = min(max(cmd[j], -lim[j]), lim[j])
    for j in range(n):
        u = buf[slot_out, j]
        js[_S_U, j] = u
        if write_qfrc:
            qfrc[adr[_ADR_DOF, j]] = u - jp[_P_D0, j]
    return -1


@njit(cache=True)
def _substep(qpos, qvel, qfrc, adr, jp, js, h, t, elastic, advance, drive):
    """The arm's side of one MuJoCo substep.

    With ``advance`` (elastic transmission, after ``mj_step``): one symplectic Euler step of
    the motors, eq. (1), with the cable torque of the substep's start. With ``drive``:
    write the joint torque of the next substep, starting at ``t``, into ``qfrc``: the
    applied torque (rigid) or the cable torque of eq. (3) at the current state (elastic),
    less the disturbance ``tau_d(t)`` and the link's Coulomb friction
    ``f_c tanh(dq / v_s)`` of eq. (2) at the current rate (held over the substep).
    """
    for j in range(adr.shape[1]):
        if advance:
            dphi = js[_S_DPHI, j] + h * (js[_S_U, j] - jp[_P_DAMPING, j] * js[_S_DPHI, j]
                                         - js[_S_TAU_S, j]) / jp[_P_INERTIA, j]
            js[_S_DPHI, j] = dphi
            js[_S_PHI, j] += h * dphi
        if drive:
            if elastic:
                ts = (jp[_P_KP, j] * (js[_S_PHI, j] - qpos[adr[_ADR_QPOS, j]])
                      + jp[_P_KD, j] * (js[_S_DPHI, j] - qvel[adr[_ADR_DOF, j]]))
                js[_S_TAU_S, j] = ts
            else:
                ts = js[_S_U, j]
            td = jp[_P_D0, j]
            if jp[_P_AMP, j] != 0.0:
                td += jp[_P_AMP, j] * math.sin(jp[_P_OMEGA, j] * t)
            if jp[_P_FC, j] != 0.0:
                td += jp[_P_FC, j] * math.tanh(qvel[adr[_ADR_DOF, j]] / jp[_P_VS, j])
            qfrc[adr[_ADR_DOF, j]] = ts - td


@njit(cache=True)
def _measure(qpos, qadr, noise, res, qm, dqm, dt, first):
    """Encoder model of ``FlexibleJointArm``: quantize (q + noise), finite-difference it."""
    for j in range(qadr.shape[0]):
        v = qpos[qadr[j]] + noise[j]
        if res > 0.0:
            v = math.floor(v / res + 0.5) * res
        dqm[j] = 0.0 if first else (v - qm[j]) / dt
        qm[j] = v


# ---------------------------------------------------------------------- the plant
class MujocoArm:
    """An arm from an MJCF or URDF file, stepped one control period at a time.

    Implements :class:`~aitsm_control.plant.Plant`; conventions in the module docstring.

    Parameters
    ----------
    params : ModelArmParams
        The model file and what the simulator adds to it.
    dt : float [s], optional
        Control period; default ``1 / params.rate_hz``. The model's timestep (or
        ``params.timestep``) must divide it.

    Raises
    ------
    ValueError
        A model that cannot be loaded, has no actuated joints, a joint without an effort
        limit, a timestep that does not divide ``dt``, or a per-joint value of the wrong
        length; each message names the model file.
    """

    def __init__(self, params: ModelArmParams, dt: float | None = None) -> None:
        if not isinstance(params, ModelArmParams):
            raise ValueError(f'params: bad value {params!r}; expected a ModelArmParams')
        self._params = params
        path = params.model_file
        model = load_model(path)
        if params.timestep > 0.0:
            model.opt.timestep = params.timestep
        self._dt = float(params.control_dt if dt is None else dt)
        if not (math.isfinite(self._dt) and self._dt > 0.0):
            raise ValueError(f'control period dt = {dt!r}: must be a finite number > 0 [s]')
        self._nsub = check_timestep(float(model.opt.timestep), self._dt, path)
        self._h = float(model.opt.timestep)
        joints, model_limits = _actuated_joints(model, path, Path(path).suffix.lower() ==
                                                '.urdf')
        n = len(joints)
        self._n = n
        self._m = model
        self._names = tuple(model.joint(int(j)).name for j in joints)
        self._adr = np.ascontiguousarray([model.jnt_qposadr[joints], model.jnt_dofadr[joints]],
                                         dtype=np.int64)
        self._qadr = self._adr[_ADR_QPOS]
        self._vadr = self._adr[_ADR_DOF]
        limits = params.per_joint('effort_limit', n)
        if limits is None:
            missing = [self._names[i] for i in range(n) if not np.isfinite(model_limits[i])]
            if missing:
                raise ValueError(
                    f'{path}: joint(s) {", ".join(missing)} have no effort limit in the model '
                    '(ctrlrange / forcerange / actuatorfrcrange / URDF <limit effort>); set '
                    "the simulator parameter 'effort_limit'")
            limits = model_limits
        self._lim = np.ascontiguousarray(limits, dtype=np.float64)
        jp = np.zeros((9, n))
        jp[_P_D0] = params.per_joint('disturbance_torque', n)
        jp[_P_AMP] = params.per_joint('disturbance_amplitude', n)
        jp[_P_OMEGA] = 2.0 * math.pi * params.per_joint('disturbance_frequency_hz', n)
        sinusoid = bool(np.any(jp[_P_AMP] != 0.0))
        jp[_P_FC] = params.per_joint('coulomb_friction', n)
        jp[_P_VS] = params.per_joint('friction_velocity_scale', n)
        friction = bool(np.any(jp[_P_FC] != 0.0))
        # joint ranges of the actuated joints (-inf, inf where the model has none)
        limited = model.jnt_limited[joints].astype(bool)
        self._range = np.where(limited[:, None], model.jnt_range[joints],
                               np.array([-np.inf, np.inf]))
        self._q_init = params.per_joint('initial_positions', n,
                                        default=model.qpos0[self._qadr])
        self._check_range(self._q_init, "'initial_positions'" if
                          params.initial_positions is not None else
                          "the model's qpos0 (set 'initial_positions')")
        self._elastic = bool(params.elastic_transmission)
        if self._elastic:
            jp[_P_INERTIA] = params.per_joint('motor_inertia', n)
            jp[_P_DAMPING] = params.per_joint('motor_damping', n)
            jp[_P_KP] = params.per_joint('cable_stiffness', n)
            jp[_P_KD] = params.per_joint('cable_damping', n)
        self._jp = jp
        self._inertia, self._kp = jp[_P_INERTIA], jp[_P_KP]
        # rigid, no sinusoid, no Coulomb friction: one torque for the whole period, one
        # mj_step call. The friction's tanh is stiff (slope f_c / v_s): it is re-evaluated
        # at every MuJoCo step, as the cable torque and the sinusoid are.
        self._fused = not (self._elastic or sinusoid or friction)
        self._delay = int(params.actuation_delay_ticks)
        self._res = math.radians(params.encoder_resolution_deg)
        self._std = float(params.position_noise_std)
        self._d = mujoco.MjData(model)
        self._aux = mujoco.MjData(model)
        self._payload_body, self._payload_point = _payload_place(model, int(joints[-1]))
        # the body's own inertial, to which the payload is added
        b = self._payload_body
        self._body_inertial = (float(model.body_mass[b]), model.body_ipos[b].copy(),
                               model.body_inertia[b].copy(), model.body_iquat[b].copy())
        self._payload = 0.0
        self.payload_kg = params.payload_kg
        # Views into MjData's own buffers, taken once: the kernels read and write them.
        self._qpos = self._d.qpos
        self._qvel = self._d.qvel
        self._qfrc = self._d.qfrc_applied
        # MuJoCo's count of unstable steps (after which it resets the data itself)
        self._bad_qacc = self._d.warning[_BAD_QACC]
        self._bad_seen = 0
        # motor angle and rate, cable torque of the substep, applied torque
        self._js = np.zeros((4, n))
        self._phi, self._dphi, self._u = self._js[_S_PHI], self._js[_S_DPHI], self._js[_S_U]
        self._buf = np.zeros((self._delay + 1, n))
        self._noise = np.zeros(n)
        self._qm = np.zeros(n)
        self._dqm = np.zeros(n)
        self._tick = 0
        self._rng = None
        self.reset()

    # ------------------------------------------------------------------ properties
    @property
    def params(self) -> ModelArmParams:
        """The parameters the arm was built with."""
        return self._params

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (its ``opt.timestep`` is the integration step)."""
        return self._m

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo data of the simulated arm (true state; do not step it directly)."""
        return self._d

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, from the model."""
        return self._names

    @property
    def n_joints(self) -> int:
        """Number of actuated joints n."""
        return self._n

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._dt

    @property
    def n_substeps(self) -> int:
        """MuJoCo steps per control period."""
        return self._nsub

    @property
    def elastic(self) -> bool:
        """Whether the joints are driven through the elastic transmission."""
        return self._elastic

    @property
    def effort_limit(self) -> np.ndarray:
        """(n,) ndarray [N m], clamp of the applied torque (a copy)."""
        return self._lim.copy()

    @property
    def initial_positions(self) -> np.ndarray:
        """(n,) ndarray [rad], the default q0 of :meth:`reset` (a copy)."""
        return self._q_init.copy()

    @property
    def t(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._tick * self._dt

    @property
    def tick(self) -> int:
        """Control periods stepped since the last reset."""
        return self._tick

    @property
    def q(self) -> np.ndarray:
        """(n,) ndarray [rad], true positions of the actuated joints."""
        return self._qpos[self._qadr]

    @property
    def dq(self) -> np.ndarray:
        """(n,) ndarray [rad/s], true rates of the actuated joints."""
        return self._qvel[self._vadr]

    @property
    def phi(self) -> np.ndarray:
        """(n,) ndarray [rad], true motor angles (joint coordinates); ``q`` when rigid."""
        return self._phi.copy() if self._elastic else self.q

    @property
    def dphi(self) -> np.ndarray:
        """(n,) ndarray [rad/s], true motor rates; ``dq`` when rigid."""
        return self._dphi.copy() if self._elastic else self.dq

    # ------------------------------------------------------------------ helpers
    def _check_range(self, q: np.ndarray, what: str) -> None:
        """ValueError if a start position lies outside its joint's range (the joint limit
        would push the arm off the held equilibrium at once)."""
        lo, hi = self._range[:, 0], self._range[:, 1]
        outside = np.flatnonzero((q < lo) | (q > hi))
        if outside.size:
            j = int(outside[0])
            raise ValueError(
                f'{self._params.model_file}: {what} = {np.asarray(q).tolist()!r} puts joint '
                f'{self._names[j]!r} at {float(q[j])!r} rad, outside its range '
                f'[{float(lo[j])!r}, {float(hi[j])!r}]')

    def _vector(self, name: str, v) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (self._n,):
            raise ValueError(f'{name}: bad shape {a.shape}; expected ({self._n},)')
        if not np.all(np.isfinite(a)):
            raise ValueError(f'{name}: bad value {a.tolist()!r}; must be finite')
        return a

    # ------------------------------------------------------------------ API
    @property
    def payload_kg(self) -> float:
        """Point payload [kg] at the model's ``payload`` site (else at the centre of mass of
        the last actuated joint's body); settable, takes effect at the next step."""
        return self._payload

    @payload_kg.setter
    def payload_kg(self, value) -> None:
        mass = _PAYLOAD.parse(value)
        m0, c0, inertia0, quat0 = self._body_inertial
        b = self._payload_body
        if mass == 0.0:
            m, c, inertia, quat = m0, c0, inertia0, quat0
        else:
            m, c, inertia, quat = _with_point_mass(m0, c0, inertia0, quat0, mass,
                                                   self._payload_point)
        model = self._m
        model.body_mass[b] = m
        model.body_ipos[b] = c
        model.body_inertia[b] = inertia
        model.body_iquat[b] = quat
        # the model's derived constants (subtree masses, ...) at its qpos0; aux is scratch
        mujoco.mj_setConst(model, self._aux)
        self._payload = mass

    def reset(self, q0=None) -> None:
        """Put the arm at rest at ``q0`` (n,) [rad] (default ``initial_positions``), held by
        its gravity torque; time, delay line and noise generator restarted."""
        if q0 is None:
            q0 = self._q_init
        else:
            q0 = self._vector('q0', q0)
            self._check_range(q0, 'q0')
        mujoco.mj_resetData(self._m, self._d)  # warnings too
        self._bad_seen = 0
        self._qpos[self._qadr] = q0
        self._qfrc[:] = 0.0
        hold_exact = self.gravity_torque(q0)
        if self._elastic:
            self._phi[:] = q0 + hold_exact / self._kp
            self._dphi[:] = 0.0
        hold = np.clip(hold_exact, -self._lim, self._lim)
        self._buf[:] = hold
        self._u[:] = hold
        self._tick = 0
        self._rng = np.random.default_rng(self._params.seed)
        self._noise[:] = 0.0
        if self._std > 0.0:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self._std
        _measure(self._qpos, self._qadr, self._noise, self._res, self._qm, self._dqm,
                 self._dt, True)

    def step(self, tau) -> None:
        """Advance one control period with the command ``tau`` (n,) [N m], clamped to
        ``effort_limit``, delayed by ``actuation_delay_ticks``, held over the period.

        Raises ``ValueError`` for a wrong shape or a value that is not finite (then
        nothing was changed)."""
        a = np.asarray(tau, dtype=np.float64)
        if a.shape != (self._n,):
            raise ValueError(f'tau: bad shape {a.shape}; expected ({self._n},)')
        self._advance(a)

    def _advance(self, a: np.ndarray) -> None:
        """:meth:`step` on a float64 (n,) array, the shape already checked."""
        nbuf = self._delay + 1
        bad = _apply(a, self._lim, self._buf, (self._tick + self._delay) % nbuf,
                     self._tick % nbuf, self._js, self._qfrc, self._adr, self._jp,
                     self._fused)
        if bad >= 0:
            raise ValueError(f'tau[{bad}]: bad value {a.tolist()!r}; must be finite')
        if self._std > 0.0:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self._std
        if self._fused:
            # The torque is constant over the period: one call steps all the substeps.
            mujoco.mj_step(self._m, self._d, self._nsub)
        else:
            self._integrate()
        if self._bad_qacc.number != self._bad_seen:
            self._blown_up()
        self._tick += 1
        _measure(self._qpos, self._qadr, self._noise, self._res, self._qm, self._dqm,
                 self._dt, False)

    def _blown_up(self) -> None:
        """MuJoCo found the step unstable (accelerations not finite or huge) and reset its
        data to the model's initial state. The arm's state is lost: make it NaN, as a
        blown-up integration of the paper's arm is, so that every check of the state (the
        simulator's divergence check, the trial loops) sees it."""
        self._bad_seen = self._bad_qacc.number
        self._qpos[:] = np.nan
        self._qvel[:] = np.nan
        self._phi[:] = np.nan
        self._dphi[:] = np.nan

    def _integrate(self) -> None:
        """Advance the true state by one control period, substep by substep (elastic
        transmission, sinusoidal disturbance or Coulomb friction), with the applied torque
        ``_u``."""
        m, d, h, elastic = self._m, self._d, self._h, self._elastic
        qpos, qvel, qfrc, adr, jp, js = (self._qpos, self._qvel, self._qfrc, self._adr,
                                         self._jp, self._js)
        t0 = self._tick * self._dt
        _substep(qpos, qvel, qfrc, adr, jp, js, h, t0, elastic, False, True)
        last = self._nsub - 1
        for i in range(self._nsub):
            mujoco.mj_step(m, d)
            # the motors' step of this substep and the drive of the next, in one call
            _substep(qpos, qvel, qfrc, adr, jp, js, h, t0 + (i + 1) * h, elastic, elastic,
                     i < last)

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return copies of ``(q [rad], dq [rad/s], effort [N m])``, each (n,)."""
        return self._qm.copy(), self._dqm.copy(), self._u.copy()

    def gravity_torque(self, q=None) -> np.ndarray:
        """Static torque that holds the actuated joints at ``q`` (n,) [rad], (n,) [N m].

        MuJoCo's bias force at zero velocity less the passive (spring) force, at ``q`` and
        the other degrees of freedom at their current value: the inverse dynamics at zero
        velocity and acceleration, without constraint forces. Default: the current q.
        """
        q = self.q if q is None else self._vector('q', q)
        aux = self._aux
        aux.qpos[:] = self._qpos
        aux.qpos[self._qadr] = q
        aux.qvel[:] = 0.0
        mujoco.mj_forward(self._m, aux)
        return (aux.qfrc_bias - aux.qfrc_passive)[self._vadr]

    def mass_matrix(self, q=None) -> np.ndarray:
        """Joint-space inertia of the actuated joints at ``q`` (n,) [rad], (n, n) [kg m^2].

        MuJoCo's mass matrix (armature included) restricted to the actuated degrees of
        freedom, the others at their current value. Default: the current q.
        """
        q = self.q if q is None else self._vector('q', q)
        aux = self._aux
        aux.qpos[:] = self._qpos
        aux.qpos[self._qadr] = q
        mujoco.mj_kinematics(self._m, aux)
        mujoco.mj_comPos(self._m, aux)
        mujoco.mj_crb(self._m, aux)
        full = np.zeros((self._m.nv, self._m.nv))
        mujoco.mj_fullM(self._m, aux, full)
        return full[np.ix_(self._vadr, self._vadr)]

    def energy(self) -> float:
        """Mechanical energy [J]: MuJoCo's kinetic + potential (gravity, springs) energy
        of the model, plus, with the elastic transmission, the motors' kinetic and the
        cables' potential energy of eqs. (1), (3)."""
        m, aux = self._m, self._aux
        aux.qpos[:] = self._qpos
        aux.qvel[:] = self._qvel
        flags = m.opt.enableflags
        m.opt.enableflags = flags | int(mujoco.mjtEnableBit.mjENBL_ENERGY)
        try:
            mujoco.mj_forward(m, aux)
        finally:
            m.opt.enableflags = flags
        e = float(aux.energy[0] + aux.energy[1])
        if self._elastic:
            stretch = self._phi - self._qpos[self._qadr]
            e += 0.5 * float(np.sum(self._inertia * self._dphi ** 2))
            e += 0.5 * float(np.sum(self._kp * stretch ** 2))
        return e
