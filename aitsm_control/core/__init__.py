"""ROS-free core of aitsm_control: the control laws, their gains, reference and metrics.

Nothing here imports rclpy. The ROS node wraps :func:`make_controller` the way
control_toolbox's ``PidROS`` wraps ``Pid``.
"""

from .functions import lowpass_coefficient, sat, sig
from .gains import AITSM_SPECS, ITSM_SPECS, AitsmGains, ItsmGains, ParamSpec
from .law_interface import Law
from .law_pid import PidController, PidGains
from .law_tdc import TdcController, TdcGains
from .laws import AitsmController, ItsmController
from .metrics import chattering_index, effort_rms, maxe_deg, rmse_deg, trial_metrics, window_mask
from .params_file import load_params_file
from .reference import SinusoidReference
from .registry import LAWS, get_law

#: The ``controller_type`` s, in the registry's order.
CONTROLLER_KINDS = tuple(LAWS)
#: Spec table, gain class and law class of each ``controller_type`` (views of :data:`LAWS`).
SPECS = {kind: list(law.specs) for kind, law in LAWS.items()}
GAIN_CLASSES = {kind: law.gains_class for kind, law in LAWS.items()}
CONTROLLER_CLASSES = {kind: law.controller_class for kind, law in LAWS.items()}


def make_gains(kind, params, dt):
    """Validated gains of controller ``kind`` from a ``ros__parameters`` mapping."""
    return get_law(kind).make_gains(params, dt)


def make_controller(kind, params, dt):
    """Build a control law from a parameter mapping.

    Parameters
    ----------
    kind : str
        A ``controller_type`` of :data:`LAWS`: ``aitsm`` (the proposed TDE-AITSM law),
        ``itsm`` (Controller 2), ``pid`` (JTC's effort PID), ``tdc`` (plain TDC).
    params : mapping
        The keys of a params file's ``ros__parameters`` (see :data:`SPECS`); keys the law
        does not use are ignored.
    dt : float
        Sample period [s].

    Returns
    -------
    AitsmController, ItsmController, PidController or TdcController

    Raises
    ------
    ValueError
        Unknown kind, or a missing or invalid parameter (the message names it).
    """
    return get_law(kind).make_controller(params, dt)


__all__ = [
    'AITSM_SPECS', 'CONTROLLER_CLASSES', 'CONTROLLER_KINDS', 'GAIN_CLASSES', 'ITSM_SPECS',
    'LAWS', 'SPECS', 'AitsmController', 'AitsmGains', 'ItsmController', 'ItsmGains', 'Law',
    'ParamSpec', 'PidController', 'PidGains', 'SinusoidReference', 'TdcController', 'TdcGains',
    'get_law', 'chattering_index', 'effort_rms', 'load_params_file',
    'lowpass_coefficient', 'make_controller', 'make_gains', 'maxe_deg', 'rmse_deg', 'sat',
    'sig', 'trial_metrics', 'window_mask',
]
