"""Parameters of a simulated arm given as a model file (MJCF or URDF, run by MuJoCo).

A simulator params file with a ``model_file`` key describes an arm whose dynamics come from
the model file: its joints, masses, inertias, gravity, timestep, damping, armature and
friction loss. The keys of :data:`MODEL_ARM_PARAMS` are what the simulator adds to the
model, as it adds them to the paper's arm (:class:`~aitsm_control.plant.ArmParams`):
encoder quantization, position noise, actuation delay, a disturbance torque, a smooth
Coulomb friction on the links (the tanh of eq. (2)), the initial positions, and an optional
elastic transmission per joint (the paper's cable model, eqs. (1) and (3)). The number of
joints is known only once the model is loaded, so a per-joint key takes one number for
every joint or a list of n; :meth:`ModelArmParams.per_joint` resolves it against n.

This module never imports rclpy (nor mujoco).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..core.schema import BOOL, INTEGER, PER_JOINT, SCALAR, STRING, ParamSpec, format_value
from .params import IGNORED_KEYS

__all__ = ['MODEL_ARM_PARAMS', 'ModelArmParams', 'TRANSMISSION_KEYS', 'check_timestep',
           'model_arm_table_markdown']

#: The per-joint keys of the elastic transmission, all required when it is on.
TRANSMISSION_KEYS = ('motor_inertia', 'motor_damping', 'cable_stiffness', 'cable_damping')

_POS = {'lower': 0.0, 'lower_open': True}
_NONNEG = {'lower': 0.0}


def _spec(name, kind, unit, description, default, note='', **rule):
    return ParamSpec(name, kind, unit, description, default=default, note=note, read_only=True,
                     **rule)


_FROM_MODEL = "[] = the model's"
_WITH_TRANSMISSION = 'required with elastic_transmission'


#: The schema of a model-file arm, in the order of ``config/simulator_panda.yaml``. A
#: per-joint default of one number means every joint; ``[]`` means "from the model" (or,
#: for the transmission, not set).
MODEL_ARM_PARAMS = (
    _spec('model_file', STRING, '-', 'MJCF (.xml) or URDF (.urdf) model of the arm, absolute '
          'or relative to the params file.', ''),
    _spec('rate_hz', SCALAR, 'Hz', 'Control rate (1 / control period): one plant step and one '
          'joint_states sample per period.', 1000.0, **_POS),
    _spec('timestep', SCALAR, 's', "MuJoCo integration step; 0 = the model's (its option "
          "timestep; a URDF without one has MuJoCo's 0.002).", 0.0, **_NONNEG,
          rule='divides 1/rate_hz'),
    _spec('effort_limit', PER_JOINT, 'N*m', "Clamp of the applied torque; default the model's "
          '(motor ctrlrange x gear, forcerange, actuatorfrcrange, URDF effort).', [],
          _FROM_MODEL, **_POS),
    _spec('encoder_resolution_deg', SCALAR, 'deg', 'Encoder quantization on the joint side; '
          '0 = off.', 0.045, **_NONNEG),
    _spec('position_noise_std', SCALAR, 'rad', 'Std of Gaussian position noise added before '
          'quantization; 0 = off.', 0.0, **_NONNEG),
    _spec('actuation_delay_ticks', INTEGER, 'ticks', 'Command-to-application delay; 1 = a '
          'servo drive one-sample delay.', 0, **_NONNEG),
    _spec('disturbance_torque', PER_JOINT, 'N*m', 'Constant disturbance torque tau_d of eq. '
          '(2), subtracted on the link side.', 0.0),
    _spec('disturbance_amplitude', PER_JOINT, 'N*m', 'Amplitude of the sinusoidal part of '
          'tau_d.', 0.0),
    _spec('disturbance_frequency_hz', PER_JOINT, 'Hz', 'Frequency of the sinusoidal part of '
          'tau_d.', 0.0, **_NONNEG),
    _spec('coulomb_friction', PER_JOINT, 'N*m', 'Link Coulomb friction f_c of eq. (2), smoothed '
          "as f_c*tanh(dq/v_s), added to the model's own friction; 0 = off.", 0.0, **_NONNEG),
    _spec('friction_velocity_scale', PER_JOINT, 'rad/s', 'tanh smoothing velocity v_s of the '
          'Coulomb friction.', 0.01, **_POS),
    _spec('initial_positions', PER_JOINT, 'rad', 'Initial joint positions q0, a static '
          "equilibrium held by the gravity torque; default the model's qpos0.", [],
          _FROM_MODEL),
    _spec('seed', INTEGER, '-', 'Seed of the measurement-noise generator.', 0, **_NONNEG),
    ParamSpec('payload_kg', SCALAR, 'kg', "Point payload at the model's site named payload "
              "(else at the centre of mass of the last actuated joint's body); live: takes "
              'effect at the next step.', default=0.0, **_NONNEG),
    _spec('elastic_transmission', BOOL, '-', 'Drive each joint through a motor inertia behind '
          'a cable (eqs. (1), (3)) instead of applying the torque to the joint.', False),
    _spec('motor_inertia', PER_JOINT, 'kg*m^2', 'Reflected motor inertia I of eq. (1), joint '
          'coordinates (elastic transmission).', [], _WITH_TRANSMISSION, **_POS),
    _spec('motor_damping', PER_JOINT, 'N*m*s/rad', 'Motor viscous damping d_m of eq. (1) '
          '(elastic transmission).', [], _WITH_TRANSMISSION, **_NONNEG),
    _spec('cable_stiffness', PER_JOINT, 'N*m/rad', 'Cable stiffness k_p of eq. (3) (elastic '
          'transmission).', [], _WITH_TRANSMISSION, **_POS),
    _spec('cable_damping', PER_JOINT, 'N*m*s/rad', 'Cable damping k_d of eq. (3) (elastic '
          'transmission).', [], _WITH_TRANSMISSION, **_NONNEG),
)

_SPECS = {s.name: s for s in MODEL_ARM_PARAMS}
_PER_JOINT_KEYS = tuple(s.name for s in MODEL_ARM_PARAMS if s.kind == PER_JOINT)


def _parse_per_joint(spec: ParamSpec, value):
    """One number (every joint) or a list; return a float, a tuple of floats, or None for
    ``None`` / ``[]`` (not set)."""
    if value is None or (isinstance(value, (list, tuple)) and len(value) == 0):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        try:
            return float(spec.parse([value])[0])
        except ValueError as exc:
            # say it of the number given, not of the list of one it was checked as
            text = str(exc).replace(format_value([value]), format_value(value), 1)
            raise ValueError(text.replace('each value ', '')) from None
    return tuple(spec.parse(value).tolist())


@dataclasses.dataclass(frozen=True)
class ModelArmParams:
    """What the simulator adds to an arm given as a model file (see :data:`MODEL_ARM_PARAMS`).

    Per-joint fields hold one float (every joint), a tuple of n floats, or ``None`` (from
    the model / not set). The fields are validated on construction (``ValueError`` naming
    key, value and rule); their length against the model's joints is checked by
    :meth:`per_joint` once the model is loaded.

    Attributes
    ----------
    model_file : str
        Path of the ``.xml`` (MJCF) or ``.urdf`` file; :meth:`from_mapping` makes a relative
        path absolute against its ``base_dir``.
    rate_hz : float [Hz]
    timestep : float [s]
        0 = the model's own.
    effort_limit : float, tuple or None [N m]
    encoder_resolution_deg : float [deg]
    position_noise_std : float [rad]
    actuation_delay_ticks : int
    disturbance_torque, disturbance_amplitude : float or tuple [N m]
    disturbance_frequency_hz : float or tuple [Hz]
    coulomb_friction : float or tuple [N m]
        f_c of the link friction ``-f_c tanh(dq / v_s)``; 0 = off.
    friction_velocity_scale : float or tuple [rad/s]
        v_s of the tanh.
    initial_positions : float, tuple or None [rad]
    seed : int
    payload_kg : float [kg]
        Point payload (the only key that may change while the arm runs).
    elastic_transmission : bool
    motor_inertia : float, tuple or None [kg m^2]
    motor_damping : float, tuple or None [N m s/rad]
    cable_stiffness : float, tuple or None [N m/rad]
    cable_damping : float, tuple or None [N m s/rad]
    """

    model_file: str
    rate_hz: float = 1000.0
    timestep: float = 0.0
    effort_limit: Any = None
    encoder_resolution_deg: float = 0.045
    position_noise_std: float = 0.0
    actuation_delay_ticks: int = 0
    disturbance_torque: Any = 0.0
    disturbance_amplitude: Any = 0.0
    disturbance_frequency_hz: Any = 0.0
    coulomb_friction: Any = 0.0
    friction_velocity_scale: Any = 0.01
    initial_positions: Any = None
    seed: int = 0
    payload_kg: float = 0.0
    elastic_transmission: bool = False
    motor_inertia: Any = None
    motor_damping: Any = None
    cable_stiffness: Any = None
    cable_damping: Any = None

    def __post_init__(self) -> None:
        for spec in MODEL_ARM_PARAMS:
            value = getattr(self, spec.name)
            if spec.kind == PER_JOINT:
                value = _parse_per_joint(spec, value)
            else:
                value = spec.parse(os.fspath(value) if spec.name == 'model_file' else value)
            object.__setattr__(self, spec.name, value)
        if not self.model_file:
            raise ValueError("parameter 'model_file' = '': expected the path of an MJCF "
                             '(.xml) or URDF (.urdf) file')
        if self.elastic_transmission:
            missing = [k for k in TRANSMISSION_KEYS if getattr(self, k) is None]
            if missing:
                raise ValueError(
                    f'parameter(s) {", ".join(missing)} missing: required when '
                    "'elastic_transmission' is true (one number for every joint or a list "
                    'of one per joint)')

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any],
                     base_dir: str | os.PathLike | None = None) -> ModelArmParams:
        """Build from a ``ros__parameters`` dict holding ``model_file``.

        Parameters
        ----------
        mapping : Mapping[str, Any]
            Keys of :data:`MODEL_ARM_PARAMS`; the simulator node's own settings
            (:data:`~aitsm_control.plant.params.IGNORED_KEYS`) are accepted and ignored.
        base_dir : str or PathLike, optional
            Directory a relative ``model_file`` is relative to (that of the params file);
            default the current directory.

        Raises
        ------
        ValueError
            Unknown keys (all named), a missing ``model_file``, or a bad value.
        """
        if not isinstance(mapping, Mapping):
            raise ValueError(f'parameters must be a mapping, got {type(mapping).__name__}')
        unknown = sorted(str(k) for k in mapping if k not in _SPECS and k not in IGNORED_KEYS)
        if unknown:
            raise ValueError(
                f'unknown simulator parameter(s) for a model-file arm: {", ".join(unknown)}; '
                f'valid keys: {", ".join(_SPECS)}')
        if 'model_file' not in mapping:
            raise ValueError("parameter 'model_file' missing: expected the path of an MJCF "
                             '(.xml) or URDF (.urdf) file')
        values = {k: v for k, v in mapping.items() if k in _SPECS}
        model_file = values['model_file']
        if isinstance(model_file, (str, os.PathLike)) and os.fspath(model_file):
            path = Path(os.fspath(model_file)).expanduser()
            if not path.is_absolute():
                path = Path(base_dir if base_dir is not None else os.getcwd()) / path
            values['model_file'] = str(path)
        return cls(**values)

    @property
    def control_dt(self) -> float:
        """Control period 1 / rate_hz [s]."""
        return 1.0 / self.rate_hz

    def per_joint(self, name: str, n_joints: int, default=None) -> np.ndarray | None:
        """The per-joint field ``name`` as an (n,) float array.

        Parameters
        ----------
        name : str
            A per-joint key of :data:`MODEL_ARM_PARAMS`.
        n_joints : int
            The model's number of actuated joints n.
        default : array_like, optional
            What an unset (``None``) field means; ``None`` returns ``None``.

        Raises
        ------
        ValueError
            A list whose length is not n, naming the key, the value and the model file.
        """
        if name not in _PER_JOINT_KEYS:
            raise KeyError(name)
        value = getattr(self, name)
        if value is None:
            return None if default is None else np.array(default, dtype=float)
        if isinstance(value, float):
            return np.full(n_joints, value)
        if len(value) != n_joints:
            raise ValueError(
                f'parameter {name!r} = {format_value(list(value))} has {len(value)} values, '
                f'expected one number for every joint or {n_joints} (one per joint of '
                f'{self.model_file})')
        return np.array(value, dtype=float)

    def to_mapping(self) -> dict[str, Any]:
        """Return a ``ros__parameters``-style dict (tuples become lists, unset keys left out)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def model_arm_table_markdown() -> str:
    """docs/simulator.md's table of the model-file arm's keys (:data:`MODEL_ARM_PARAMS`)."""
    from ..core.schema import markdown_table

    return markdown_table(MODEL_ARM_PARAMS)


def check_timestep(timestep: float, dt: float, model_file: str) -> int:
    """Number of MuJoCo steps per control period; ``ValueError`` if the step does not divide.

    Parameters
    ----------
    timestep : float [s]
        The model's integration step.
    dt : float [s]
        Control period.
    model_file : str
        Named in the message.
    """
    n = round(dt / timestep) if timestep > 0.0 else 0
    if n < 1 or abs(n * timestep - dt) > 1e-9 * dt or not math.isfinite(timestep):
        raise ValueError(
            f'{model_file}: timestep {timestep!r} s does not divide the control period '
            f'{dt!r} s (1/rate_hz) into a whole number of steps; set <option timestep=...> '
            "in the model or the simulator parameter 'timestep'")
    return int(n)
