"""Identification of the simulated arm from recorded joint data (``identify``).

- :mod:`.excitation`: a band-limited multi-sine reference within position and velocity
  limits, with a smooth start from the current pose, and its dense trajectory points;
- :mod:`.model`: the base parameters joint-side data determines, and their regressor;
- :mod:`.data`: joint data from rosbag2 bags (JointState or controller/state), and
  JointState bags written from offline runs;
- :mod:`.fit`: least squares, physical values, the friction's velocity scale, output error;
- :mod:`.friction`: the velocity scale's search on the reversals; :mod:`.ranges`: every
  written value within its range in the simulator's schema;
- :mod:`.validate`, :mod:`.report`, :mod:`.cli`: the prediction of held-out data, the
  outputs, the command.

ROS-free: nothing here imports rclpy. The method is in ``docs/identification.md``.
"""

from .data import IdentificationInputError, JointData, read_bag, write_joint_states_bag
from .excitation import (
    ExcitationRun,
    FourierExcitation,
    TrajectoryPoints,
    design_excitation,
    trajectory_points,
)
from .fit import FitOptions, IdentificationResult, identify, parse_fix
from .model import BASE_NAMES, base_parameters, regressor

__all__ = [
    'BASE_NAMES', 'ExcitationRun', 'FitOptions', 'FourierExcitation', 'IdentificationInputError',
    'IdentificationResult', 'JointData', 'TrajectoryPoints', 'base_parameters',
    'design_excitation', 'identify', 'parse_fix', 'read_bag', 'regressor', 'trajectory_points',
    'write_joint_states_bag',
]
