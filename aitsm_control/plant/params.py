"""Parameters of the simulated cable-driven arm (values and their sources: docs/simulator.md).

`ArmParams` is a frozen dataclass holding every number of the plant model of Wang et al.
(2018), eqs. (1)-(3). It validates itself on construction, so ``ArmParams(...)``,
``ArmParams.from_mapping(...)``, ``p.replace(...)`` and ``dataclasses.replace(p, ...)`` all
raise `ValueError` naming the key, the bad value and the valid range.

This module never imports rclpy.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from typing import Any, Mapping

import numpy as np

from ..core.schema import INTEGER, NAMES, PER_JOINT, SCALAR, ParamSpec, unknown_keys_text

__all__ = ['ARM_PARAMS', 'ArmParams', 'IGNORED_KEYS', 'N_JOINTS', 'load_simulator_params']

#: Keys accepted in a parameter mapping but not used by the plant: ROS's own, and the
#: simulator node's settings, which live in the same params file.
IGNORED_KEYS = frozenset({'use_sim_time', 'hold_until_first_command', 'command_topic',
                          'commands_array_topic', 'lockstep', 'lockstep_timeout_s',
                          'lockstep_steps', 'start_subscribers', 'start_topic', 'executor',
                          'thread_priority', 'lock_memory', 'cpu_affinity'})

#: Joints of the arm model (a 2-link arm, eqs. (1)-(3)).
N_JOINTS = 2


@dataclasses.dataclass(frozen=True)
class ArmParams:
    """All parameters of the simulated 2-link flexible-joint (Spong) arm.

    Per-joint values are ``(joint1, joint2)`` tuples. The paper (Wang et al. 2018, Sec. IV)
    fixes only the link masses, the reductions, the motor torque, the 0.045 deg encoder
    resolution and the 1 ms sampling time; every other default is a plausible stand-in
    (docs/simulator.md, "Where the assumed values come from").

    Attributes
    ----------
    joint_names : (2,) tuple of str
    link_lengths : (2,) tuple [m]
        l1, l2 (link 2 length = distance from joint 2 to the tip / payload).
    link_com : (2,) tuple [m]
        Distance from each joint to its link's centre of mass, 0 <= lc_i <= l_i.
    link_masses : (2,) tuple [kg]
    link_inertias : (2,) tuple [kg m^2]
        Link inertia about its centre of mass.
    motor_inertia : (2,) tuple [kg m^2]
        Reflected motor inertia I of eq. (1), in joint coordinates.
    motor_damping : (2,) tuple [N m s/rad]
        d_m of eq. (1).
    cable_stiffness : (2,) tuple [N m/rad]
        k_p of eq. (3).
    cable_damping : (2,) tuple [N m s/rad]
        k_d of eq. (3).
    coulomb_friction : (2,) tuple [N m]
        f_c in f(dq) = f_c tanh(dq / v_s) + f_v dq (eq. (2)).
    viscous_friction : (2,) tuple [N m s/rad]
        f_v.
    friction_velocity_scale : float [rad/s]
        v_s, tanh smoothing of the Coulomb term.
    gravity : float [m/s^2]
        Along -y; the arm moves in a vertical plane, q1 from the horizontal.
    payload_kg : float [kg]
        Point mass at the tip of link 2.
    effort_limit : (2,) tuple [N m]
        Symmetric clamp of the applied motor torque.
    integration_dt : float [s]
        RK4 step; must divide the control period 1 / rate_hz.
    encoder_resolution_deg : float [deg]
        Joint-side quantization; 0 disables it.
    position_noise_std : float [rad]
        Gaussian noise added to the true position before quantization; 0 disables it.
    actuation_delay_ticks : int
        Control ticks between a command and its application (1 = a servo drive's
        one-sample delay).
    disturbance_torque : (2,) tuple [N m]
        Constant part of tau_d (eq. (2), subtracted on the link side).
    disturbance_amplitude : (2,) tuple [N m]
        Amplitude of the sinusoidal part of tau_d.
    disturbance_frequency_hz : (2,) tuple [Hz]
        Frequency of the sinusoidal part of tau_d.
    initial_positions : (2,) tuple [rad]
        Default q0 of `reset`.
    seed : int
        Seed of the measurement-noise generator.
    rate_hz : float [Hz]
        Control rate (1 / control period).
    """

    joint_names: tuple[str, str] = ('joint1', 'joint2')
    link_lengths: tuple[float, float] = (0.35, 0.30)
    link_com: tuple[float, float] = (0.175, 0.15)
    link_masses: tuple[float, float] = (2.5, 1.2)
    link_inertias: tuple[float, float] = (0.0255, 0.009)
    motor_inertia: tuple[float, float] = (0.033, 0.033)
    motor_damping: tuple[float, float] = (0.3, 0.3)
    cable_stiffness: tuple[float, float] = (1500.0, 800.0)
    cable_damping: tuple[float, float] = (0.7, 0.4)
    coulomb_friction: tuple[float, float] = (0.3, 0.15)
    viscous_friction: tuple[float, float] = (0.1, 0.05)
    friction_velocity_scale: float = 0.01
    gravity: float = 9.81
    payload_kg: float = 0.0
    effort_limit: tuple[float, float] = (40.0, 40.0)
    integration_dt: float = 0.0001
    encoder_resolution_deg: float = 0.045
    position_noise_std: float = 0.0
    actuation_delay_ticks: int = 0
    disturbance_torque: tuple[float, float] = (0.0, 0.0)
    disturbance_amplitude: tuple[float, float] = (0.0, 0.0)
    disturbance_frequency_hz: tuple[float, float] = (0.0, 0.0)
    initial_positions: tuple[float, float] = (0.0872665, -0.0872665)
    seed: int = 0
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        for spec in ARM_PARAMS:
            v = spec.parse(getattr(self, spec.name), N_JOINTS)
            if isinstance(v, np.ndarray):
                v = tuple(v.tolist())
            object.__setattr__(self, spec.name, v)
        if any(c > length for c, length in zip(self.link_com, self.link_lengths, strict=True)):
            raise ValueError(
                f"parameter 'link_com' = {list(self.link_com)!r} is out of range: must satisfy "
                f'link_com <= link_lengths per joint (link_lengths = '
                f'{list(self.link_lengths)!r}) [m]'
            )
        n_substeps(self.integration_dt, 1.0 / self.rate_hz)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None) -> ArmParams:
        """Build from a ``ros__parameters`` dict; missing keys take the defaults.

        Parameters
        ----------
        mapping : Mapping[str, Any] or None
            Keys are the field names (see the class docstring). ``use_sim_time`` is
            accepted and ignored.

        Raises
        ------
        ValueError
            Unknown keys (all named), or a value of the wrong length / type / range.
        """
        if mapping is None:
            mapping = {}
        if not isinstance(mapping, Mapping):
            raise ValueError(f'parameters must be a mapping, got {type(mapping).__name__}')
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in mapping if k not in known and k not in IGNORED_KEYS)
        if unknown:
            raise ValueError(
                f'unknown simulator parameter(s): {", ".join(unknown)}; '
                f'valid keys: {", ".join(sorted(known))}'
            )
        return cls(**{k: v for k, v in mapping.items() if k in known})

    def replace(self, **changes: Any) -> ArmParams:
        """Return a validated copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def to_mapping(self) -> dict[str, Any]:
        """Return a ``ros__parameters``-style dict (tuples become lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @property
    def control_dt(self) -> float:
        """Control period 1 / rate_hz [s]."""
        return 1.0 / self.rate_hz


def _arm(name: str, kind: str, unit: str, description: str, paper: Any = None,
         note: str = 'assumed', **rule: Any) -> ParamSpec:
    """A spec of one ArmParams field; its default is the field's."""
    default = ArmParams.__dataclass_fields__[name].default
    if isinstance(default, tuple):
        default = list(default)
    return ParamSpec(name, kind, unit, description, paper=paper,
                     note='' if paper is not None else note, default=default,
                     read_only=name != 'payload_kg', **rule)


_POS = {'lower': 0.0, 'lower_open': True}
_NONNEG = {'lower': 0.0}

#: The schema of the arm model, in the order of ``config/simulator.yaml``: unit, source
#: (``paper`` value, else ``note`` 'assumed': a stand-in for a value the paper does not give)
#: and range of every field of :class:`ArmParams`.
ARM_PARAMS = (
    _arm('joint_names', NAMES, '-', 'Names of the two joints in JointState messages.'),
    _arm('link_lengths', PER_JOINT, 'm', 'Link lengths l1, l2 (joint to next joint / joint 2 '
         'to tip).', **_POS),
    _arm('link_com', PER_JOINT, 'm', 'Distance from each joint to its link centre of mass '
         '(mid-link).', **_NONNEG, rule='<= link_lengths'),
    _arm('link_masses', PER_JOINT, 'kg', 'Link masses.', paper=[2.5, 1.2], **_POS),
    _arm('link_inertias', PER_JOINT, 'kg*m^2', 'Link inertias about their centres of mass '
         '(m*l^2/12).', **_POS),
    _arm('motor_inertia', PER_JOINT, 'kg*m^2', 'Reflected motor inertia I of eq. (1), joint '
         'coordinates (rotor x 33^2).', **_POS),
    _arm('motor_damping', PER_JOINT, 'N*m*s/rad', 'Motor viscous damping d_m of eq. (1).',
         **_NONNEG),
    _arm('cable_stiffness', PER_JOINT, 'N*m/rad', 'Cable (joint) stiffness k_p of eq. (3).',
         **_POS),
    _arm('cable_damping', PER_JOINT, 'N*m*s/rad', 'Cable (joint) damping k_d of eq. (3).',
         **_NONNEG),
    _arm('coulomb_friction', PER_JOINT, 'N*m', 'Link Coulomb friction f_c, smoothed as '
         'f_c*tanh(dq/v_s).', **_NONNEG),
    _arm('viscous_friction', PER_JOINT, 'N*m*s/rad', 'Link viscous friction f_v.', **_NONNEG),
    _arm('friction_velocity_scale', SCALAR, 'rad/s', 'tanh smoothing velocity v_s of the '
         'Coulomb friction.', **_POS),
    _arm('gravity', SCALAR, 'm/s^2', 'Gravitational acceleration along -y (the arm moves in a '
         'vertical plane).', **_NONNEG),
    _arm('payload_kg', SCALAR, 'kg', 'Point payload at the tip of link 2; live: takes effect '
         'at the next tick.', note="the paper's scenario two carries 0.5 kg", **_NONNEG),
    _arm('effort_limit', PER_JOINT, 'N*m', 'Clamp of the applied motor torque, joint side '
         '(1.27 N*m x 33, less losses).', **_POS),
    _arm('integration_dt', SCALAR, 's', 'RK4 integration step.', **_POS,
         rule='divides 1/rate_hz'),
    _arm('encoder_resolution_deg', SCALAR, 'deg', 'Encoder quantization on the joint side '
         '(2000 P/R through the reductions); 0 = off.', paper=0.045, **_NONNEG),
    _arm('position_noise_std', SCALAR, 'rad', 'Std of Gaussian position noise added before '
         'quantization; 0 = off.', **_NONNEG),
    _arm('actuation_delay_ticks', INTEGER, 'ticks', 'Command-to-application delay; 1 = a '
         'servo drive one-sample delay.', **_NONNEG),
    _arm('disturbance_torque', PER_JOINT, 'N*m', 'Constant disturbance torque tau_d of eq. '
         '(2), subtracted on the link side.'),
    _arm('disturbance_amplitude', PER_JOINT, 'N*m', 'Amplitude of the sinusoidal part of '
         'tau_d.'),
    _arm('disturbance_frequency_hz', PER_JOINT, 'Hz', 'Frequency of the sinusoidal part of '
         'tau_d (its time starts when the arm is released).', **_NONNEG),
    _arm('initial_positions', PER_JOINT, 'rad', 'Initial link angles q0, the static '
         'equilibrium the arm starts in ((5, -5) deg, the paper non-zero initial position).',
         paper=[0.0872665, -0.0872665]),
    _arm('seed', INTEGER, '-', 'Seed of the measurement-noise generator.', **_NONNEG),
    _arm('rate_hz', SCALAR, 'Hz', 'Simulation and joint_states rate: one plant tick and one '
         'sample per period, kept with the clock (1 ms sampling).', paper=1000.0, **_POS),
)


def n_substeps(integration_dt: float, dt: float) -> int:
    """Number of RK4 substeps per control period; ValueError if it does not divide.

    Parameters
    ----------
    integration_dt : float [s]
    dt : float [s]
        Control period.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'control period dt = {dt!r}: must be a finite number > 0 [s]')
    n = round(dt / integration_dt)
    if n < 1 or abs(n * integration_dt - dt) > 1e-9 * dt:
        raise ValueError(
            f"parameter 'integration_dt' = {integration_dt!r} is out of range: must be > 0 "
            f'and dividing the control period {dt!r} s into a whole number of substeps [s]'
        )
    return int(n)


def load_simulator_params(path: str | os.PathLike) -> ArmParams:
    """Read a ROS 2 params file (``simulator: ros__parameters: ...``) into `ArmParams`.

    The entries for ``simulator``, ``/simulator``, ``/**/simulator`` and ``/**`` apply, as in
    ROS; the simulator node's own settings (:data:`IGNORED_KEYS`) are skipped, and any
    other key is ignored with a warning (``UserWarning``) that names it.

    Parameters
    ----------
    path : str or PathLike

    Raises
    ------
    FileNotFoundError
        The file does not exist (message names the path).
    ValueError
        Unparsable YAML, missing ``simulator/ros__parameters``, or bad parameters; the
        message starts with the path.
    """
    from ..core.params_file import load_params_file

    params = load_params_file(path, 'simulator')
    known = [spec.name for spec in ARM_PARAMS]
    unknown = [k for k in params if k not in known and k not in IGNORED_KEYS]
    if unknown:
        # A key the arm does not have is ignored with a warning, as the simulator node does.
        warnings.warn(f'{path}: ' + unknown_keys_text(unknown, known + sorted(IGNORED_KEYS),
                                                       'the simulated arm'), stacklevel=2)
    try:
        return ArmParams.from_mapping({k: v for k, v in params.items() if k not in unknown})
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from exc
