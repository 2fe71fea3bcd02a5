"""ROS-free core of aitsm_control: the control laws, their gains, reference and metrics.

Nothing here imports rclpy. The ROS node wraps :func:`make_controller` the way
control_toolbox's ``PidROS`` wraps ``Pid``.
"""

from .functions import lowpass_coefficient, sat, sig
from .gains import (
    AITSM_SPECS,
    GAIN_CLASSES,
    ITSM_SPECS,
    SPECS,
    AitsmGains,
    ItsmGains,
    ParamSpec,
    make_gains,
)
from .laws import CONTROLLER_CLASSES, AitsmController, ItsmController
from .metrics import chattering_index, effort_rms, maxe_deg, rmse_deg, trial_metrics, window_mask
from .params_file import load_params_file
from .reference import SinusoidReference

CONTROLLER_KINDS = tuple(CONTROLLER_CLASSES)


def make_controller(kind, params, dt):
    """Build a control law from a parameter mapping.

    Parameters
    ----------
    kind : {'aitsm', 'itsm'}
        The proposed TDE-AITSM law or Controller 2.
    params : mapping
        The keys of a params file's ``ros__parameters`` (see :data:`SPECS`); keys the law
        does not use are ignored.
    dt : float
        Sample period [s].

    Returns
    -------
    AitsmController or ItsmController

    Raises
    ------
    ValueError
        Unknown kind, or a missing or invalid parameter (the message names it).
    """
    gains = make_gains(kind, params, dt)
    return CONTROLLER_CLASSES[kind](gains)


__all__ = [
    'AITSM_SPECS', 'CONTROLLER_KINDS', 'GAIN_CLASSES', 'ITSM_SPECS', 'SPECS',
    'AitsmController', 'AitsmGains', 'ItsmController', 'ItsmGains', 'ParamSpec',
    'SinusoidReference', 'chattering_index', 'effort_rms', 'load_params_file',
    'lowpass_coefficient', 'make_controller', 'make_gains', 'maxe_deg', 'rmse_deg', 'sat',
    'sig', 'trial_metrics', 'window_mask',
]
