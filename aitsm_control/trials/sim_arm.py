"""The simulated arm of a trial: what a simulator params file describes, for the runs.

A simulator params file describes either the paper's 2-joint cable-driven arm
(:class:`~aitsm_control.plant.ArmParams`, no ``model_file`` key) or an arm given as an MJCF
or URDF model and simulated by MuJoCo
(:class:`~aitsm_control.plant.model_params.ModelArmParams`, ``model_file`` relative to the
params file). Both are frozen, picklable parameter sets with ``rate_hz``, ``control_dt``
and ``to_mapping()``; :func:`make_run_plant` builds a fresh plant of either for one run.
The trials pass these parameter sets around, never a joint count.

This module never imports rclpy.
"""

from pathlib import Path

from aitsm_control.core.params_file import load_params_file
from aitsm_control.plant import ArmParams, FlexibleJointArm, load_simulator_params

__all__ = ['arm_joint_names', 'is_model_file_arm', 'load_arm_params', 'make_run_plant',
           'runs_for_arm', 'run_metrics_for']


def is_model_file_arm(path):
    """Whether the simulator params file at ``path`` sets ``model_file`` (False if it cannot
    be read: :func:`load_arm_params` says why)."""
    try:
        return bool(load_params_file(path, 'simulator').get('model_file'))
    except (OSError, ValueError):
        return False


def load_arm_params(path):
    """The arm of a simulator params file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ArmParams or ModelArmParams
        The latter with ``model_file`` made absolute against the file's directory.

    Raises
    ------
    FileNotFoundError, ValueError
        A missing or malformed file, or bad parameters (the message names the file).
    """
    path = Path(path)
    params = load_params_file(path, 'simulator')
    if not params.get('model_file'):
        return load_simulator_params(path)
    from aitsm_control.plant.model_params import ModelArmParams

    try:
        return ModelArmParams.from_mapping(params, base_dir=path.resolve().parent)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from None


def arm_joint_names(arm_params):
    """The joints of the arm of ``arm_params`` (a model file's: from its model), a tuple."""
    if isinstance(arm_params, ArmParams):
        return tuple(arm_params.joint_names)
    return tuple(make_run_plant(arm_params).joint_names)


def make_run_plant(arm_params, payload_kg=0.0, dt=None):
    """A fresh plant of ``arm_params`` for one run, reset to its initial positions.

    Parameters
    ----------
    arm_params : ArmParams or ModelArmParams
    payload_kg : float [kg]
        Tip payload for the run (replaces ``arm_params.payload_kg``): the paper's arm's point
        mass at the tip of link 2, a model file's at its ``payload`` site.
    dt : float [s], optional
        Control period; default ``arm_params.control_dt``.

    Returns
    -------
    aitsm_control.plant.Plant

    Raises
    ------
    ValueError
        A model that does not load or fit the parameters, or a bad payload.
    """
    dt = arm_params.control_dt if dt is None else dt
    if isinstance(arm_params, ArmParams):
        plant = FlexibleJointArm(arm_params.replace(payload_kg=payload_kg), dt=dt)
    else:
        from aitsm_control.plant.mujoco_arm import MujocoArm

        plant = MujocoArm(arm_params, dt=dt)
        plant.payload_kg = payload_kg
    plant.reset()
    return plant


def runs_for_arm(specs, arm_params):
    """The runs ``specs`` as the arm of ``arm_params`` runs them.

    The paper's arm runs them as they are. On a model-file arm every run gets one amplitude
    per joint and the sinusoid's offset at the arm's ``initial_positions``, so that the
    reference starts where the arm is held (0 may be outside a real arm's joint range).

    Parameters
    ----------
    specs : sequence of RunSpec
    arm_params : ArmParams or ModelArmParams

    Returns
    -------
    tuple of RunSpec
    """
    import numpy as np

    specs = tuple(specs)
    if isinstance(arm_params, ArmParams):
        return specs
    plant = make_run_plant(arm_params)
    start_deg = np.degrees(plant.initial_positions)
    return tuple(s.for_joints(plant.n_joints, offset_deg=start_deg) for s in specs)


def run_metrics_for(arm_params):
    """``run_metrics(spec, controller_params, arm_params) -> dict`` for this kind of arm.

    The paper's arm: the compiled closed loop
    (:func:`aitsm_control.simulation.closed_loop.run_metrics`). A model-file arm: the
    closed loop of the law and the MuJoCo plant
    (:func:`aitsm_control.simulation.plant_loop.run_plant_metrics`) where the package has it,
    else :func:`aitsm_control.tuning.evaluation.offline_metrics`, the per-tick loop of
    the law's ``step`` and the plant (same definitions, slower).
    """
    if isinstance(arm_params, ArmParams):
        from aitsm_control.simulation.closed_loop import run_metrics
        return run_metrics
    try:
        from aitsm_control.simulation.plant_loop import run_plant_metrics as run_metrics
    except ImportError:
        from aitsm_control.tuning.evaluation import offline_metrics as run_metrics
    return run_metrics
