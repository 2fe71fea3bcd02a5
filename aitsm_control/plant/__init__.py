"""ROS-free plant model of the cable-driven arm (Wang et al. 2018, eqs. (1)-(3)).

Pure numpy + numba; importing this package never imports rclpy.

>>> from aitsm_control.plant import ArmParams, FlexibleJointArm
>>> arm = FlexibleJointArm(ArmParams(), dt=0.001)
>>> arm.step(arm.gravity_torque())
>>> q_meas, dq_meas, effort = arm.measure()

An arm given as a model file (MJCF or URDF) is a :class:`MujocoArm`; :func:`make_plant`
returns the plant a simulator params file describes. ``MujocoArm`` and ``ModelArmParams``
are imported on first use, so that importing this package does not import mujoco.
"""

from .arm import ArmBatch, FlexibleJointArm
from .factory import make_plant, plant_from_params
from .params import ArmParams, load_simulator_params
from .protocol import Plant

__all__ = ['ArmParams', 'FlexibleJointArm', 'ArmBatch', 'ModelArmParams', 'MujocoArm', 'Plant',
           'load_simulator_params', 'make_plant', 'plant_from_params']


def __getattr__(name):
    # MujocoArm imports mujoco; load it only when it is asked for.
    if name == 'MujocoArm':
        from .mujoco_arm import MujocoArm

        return MujocoArm
    if name == 'ModelArmParams':
        from .model_params import ModelArmParams

        return ModelArmParams
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
