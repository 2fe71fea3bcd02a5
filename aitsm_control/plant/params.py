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
import numbers
import os
from typing import Any, Mapping

__all__ = ['ArmParams', 'load_simulator_params', 'IGNORED_KEYS']

#: Keys accepted in a parameter mapping but not used by the plant: ROS's own, and the
#: simulator node's settings, which live in the same params file.
IGNORED_KEYS = frozenset({'use_sim_time', 'hold_until_first_command', 'command_topic',
                          'commands_array_topic', 'lockstep', 'lockstep_timeout_s',
                          'lockstep_steps', 'start_subscribers', 'start_topic', 'executor'})

# Validation rules: key -> (kind, rule). kind: 'pair' (2 floats), 'float', 'int', 'names'.
# rule: one of 'pos' (> 0), 'nonneg' (>= 0), 'any' (finite).
_RULES: dict[str, tuple[str, str]] = {
    'joint_names': ('names', ''),
    'link_lengths': ('pair', 'pos'),
    'link_com': ('pair', 'nonneg'),
    'link_masses': ('pair', 'pos'),
    'link_inertias': ('pair', 'pos'),
    'motor_inertia': ('pair', 'pos'),
    'motor_damping': ('pair', 'nonneg'),
    'cable_stiffness': ('pair', 'pos'),
    'cable_damping': ('pair', 'nonneg'),
    'coulomb_friction': ('pair', 'nonneg'),
    'viscous_friction': ('pair', 'nonneg'),
    'friction_velocity_scale': ('float', 'pos'),
    'gravity': ('float', 'nonneg'),
    'payload_kg': ('float', 'nonneg'),
    'effort_limit': ('pair', 'pos'),
    'integration_dt': ('float', 'pos'),
    'encoder_resolution_deg': ('float', 'nonneg'),
    'position_noise_std': ('float', 'nonneg'),
    'actuation_delay_ticks': ('int', 'nonneg'),
    'disturbance_torque': ('pair', 'any'),
    'disturbance_amplitude': ('pair', 'any'),
    'disturbance_frequency_hz': ('pair', 'nonneg'),
    'initial_positions': ('pair', 'any'),
    'seed': ('int', 'nonneg'),
    'rate_hz': ('float', 'pos'),
}

_RANGE_TEXT = {
    'pos': 'a finite number > 0',
    'nonneg': 'a finite number >= 0',
    'any': 'a finite number',
}


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _check_scalar(key: str, v: Any, rule: str, where: str = '') -> float:
    """Return ``float(v)`` or raise ValueError naming key, value and valid range."""
    if not _is_number(v) or not math.isfinite(float(v)):
        raise ValueError(f'{key}{where}: bad value {v!r}; valid range: {_RANGE_TEXT[rule]}')
    f = float(v)
    if (rule == 'pos' and not f > 0.0) or (rule == 'nonneg' and not f >= 0.0):
        raise ValueError(f'{key}{where}: bad value {v!r}; valid range: {_RANGE_TEXT[rule]}')
    return f


def _check_pair(key: str, v: Any, rule: str) -> tuple[float, float]:
    if isinstance(v, (str, bytes)) or not hasattr(v, '__len__') or len(v) != 2:
        raise ValueError(
            f'{key}: bad value {v!r}; valid range: a list of 2 values, each '
            f'{_RANGE_TEXT[rule]}'
        )
    return tuple(_check_scalar(key, x, rule, f'[{i}]') for i, x in enumerate(v))


def _check_int(key: str, v: Any, rule: str) -> int:
    ok = _is_number(v) and math.isfinite(float(v)) and float(v).is_integer()
    if not ok or (rule == 'nonneg' and v < 0):
        raise ValueError(f'{key}: bad value {v!r}; valid range: an integer >= 0')
    return int(v)


def _check_names(key: str, v: Any) -> tuple[str, str]:
    if (
        isinstance(v, (str, bytes))
        or not hasattr(v, '__len__')
        or len(v) != 2
        or not all(isinstance(n, str) and n for n in v)
        or v[0] == v[1]
    ):
        raise ValueError(
            f'{key}: bad value {v!r}; valid range: a list of 2 distinct non-empty strings'
        )
    return (str(v[0]), str(v[1]))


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
        for key, (kind, rule) in _RULES.items():
            v = getattr(self, key)
            if kind == 'pair':
                v = _check_pair(key, v, rule)
            elif kind == 'float':
                v = _check_scalar(key, v, rule)
            elif kind == 'int':
                v = _check_int(key, v, rule)
            else:
                v = _check_names(key, v)
            object.__setattr__(self, key, v)
        for i in range(2):
            if self.link_com[i] > self.link_lengths[i]:
                raise ValueError(
                    f'link_com[{i}]: bad value {self.link_com[i]!r}; valid range: '
                    f'0 <= link_com[{i}] <= link_lengths[{i}] = {self.link_lengths[i]!r}'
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


def n_substeps(integration_dt: float, dt: float) -> int:
    """Number of RK4 substeps per control period; ValueError if it does not divide.

    Parameters
    ----------
    integration_dt : float [s]
    dt : float [s]
        Control period.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt: bad value {dt!r}; valid range: a finite number > 0')
    n = round(dt / integration_dt)
    if n < 1 or abs(n * integration_dt - dt) > 1e-9 * dt:
        raise ValueError(
            f'integration_dt: bad value {integration_dt!r}; valid range: > 0 and dividing '
            f'the control period {dt!r} s into a whole number of substeps'
        )
    return int(n)


def load_simulator_params(path: str | os.PathLike) -> ArmParams:
    """Read a ROS 2 params file (``simulator: ros__parameters: ...``) into `ArmParams`.

    The entries for ``simulator``, ``/simulator``, ``/**/simulator`` and ``/**`` apply, as in
    ROS; the simulator node's own settings (:data:`IGNORED_KEYS`) are skipped.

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
    try:
        return ArmParams.from_mapping(params)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from exc
