"""The plant a simulator params file describes: :func:`make_plant`, :func:`plant_from_params`.

A params file (or mapping) with a ``model_file`` key describes an arm given as a model file,
simulated by MuJoCo (:class:`~aitsm_control.plant.mujoco_arm.MujocoArm`, keys
:data:`~aitsm_control.plant.model_params.MODEL_ARM_PARAMS`); without it, the paper's 2-joint
flexible-joint arm (:class:`~aitsm_control.plant.FlexibleJointArm`, keys
:data:`~aitsm_control.plant.params.ARM_PARAMS`), exactly as before.

This module never imports rclpy; it imports mujoco only for a ``model_file`` arm.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Mapping

from .arm import FlexibleJointArm
from .params import IGNORED_KEYS, ArmParams, load_simulator_params
from .protocol import Plant

__all__ = ['make_plant', 'plant_from_params', 'is_model_arm']


def is_model_arm(params: Mapping[str, Any]) -> bool:
    """Whether simulator parameters describe a model-file arm (they hold ``model_file``)."""
    return 'model_file' in params


def plant_from_params(params: Mapping[str, Any], base_dir: str | os.PathLike | None = None,
                      dt: float | None = None) -> Plant:
    """The plant that simulator parameters describe.

    Parameters
    ----------
    params : Mapping[str, Any]
        ``ros__parameters`` of the simulator: with ``model_file``, the keys of
        :data:`~aitsm_control.plant.model_params.MODEL_ARM_PARAMS`; without it, those of
        :class:`~aitsm_control.plant.ArmParams`. The simulator node's own settings
        (:data:`~aitsm_control.plant.params.IGNORED_KEYS`) are ignored.
    base_dir : str or PathLike, optional
        Directory a relative ``model_file`` is relative to: that of the params file the
        values come from. Default the current directory.
    dt : float [s], optional
        Control period; default ``1 / rate_hz``.

    Returns
    -------
    Plant
        A :class:`~aitsm_control.plant.mujoco_arm.MujocoArm` or a
        :class:`~aitsm_control.plant.FlexibleJointArm`, reset to its initial positions.

    Raises
    ------
    ValueError
        Unknown keys, bad values, or a model file that cannot be loaded (naming the file
        and quoting MuJoCo).
    """
    if not isinstance(params, Mapping):
        raise ValueError(f'parameters must be a mapping, got {type(params).__name__}')
    if is_model_arm(params):
        from .model_params import ModelArmParams
        from .mujoco_arm import MujocoArm

        return MujocoArm(ModelArmParams.from_mapping(params, base_dir), dt=dt)
    return FlexibleJointArm(ArmParams.from_mapping(params), dt=dt)


def make_plant(path: str | os.PathLike, dt: float | None = None) -> Plant:
    """The plant a simulator params file (``simulator: ros__parameters: ...``) describes.

    Keys the arm does not have are ignored with a ``UserWarning`` naming them, as the
    simulator node does; a relative ``model_file`` is relative to the file's directory.

    Parameters
    ----------
    path : str or PathLike
    dt : float [s], optional
        Control period; default ``1 / rate_hz``.

    Raises
    ------
    FileNotFoundError
        The params file does not exist.
    ValueError
        Unparsable file, bad parameters or a bad model file; the message starts with the
        params file's path.
    """
    from ..core.params_file import load_params_file
    from ..core.schema import unknown_keys_text

    params = load_params_file(path, 'simulator')
    if not is_model_arm(params):
        arm = load_simulator_params(path)
        return FlexibleJointArm(arm, dt=dt)
    from .model_params import MODEL_ARM_PARAMS

    known = [spec.name for spec in MODEL_ARM_PARAMS]
    unknown = [k for k in params if k not in known and k not in IGNORED_KEYS]
    if unknown:
        warnings.warn(f'{path}: ' + unknown_keys_text(unknown, known + sorted(IGNORED_KEYS),
                                                       'the simulated arm'), stacklevel=2)
    values = {k: v for k, v in params.items() if k not in unknown}
    try:
        return plant_from_params(values, base_dir=Path(path).resolve().parent, dt=dt)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from exc
