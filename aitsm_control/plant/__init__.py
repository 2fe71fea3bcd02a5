"""ROS-free plant model of the cable-driven arm (Wang et al. 2018, eqs. (1)-(3)).

Pure numpy + numba; importing this package never imports rclpy.

>>> from aitsm_control.plant import ArmParams, FlexibleJointArm
>>> arm = FlexibleJointArm(ArmParams(), dt=0.001)
>>> arm.step(arm.gravity_torque())
>>> q_meas, dq_meas, effort = arm.measure()
"""

from .arm import ArmBatch, FlexibleJointArm
from .params import ArmParams, load_simulator_params
from .protocol import Plant

__all__ = ['ArmParams', 'FlexibleJointArm', 'ArmBatch', 'Plant', 'load_simulator_params']
