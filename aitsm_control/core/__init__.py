"""ROS-free core of aitsm_control: the control laws, their gains, reference and metrics.

Nothing here imports rclpy. The ROS node wraps :func:`make_controller` the way
control_toolbox's ``PidROS`` wraps ``Pid``.
"""

from pathlib import Path

import yaml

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


def load_params_file(path, node_name=None):
    """Read the ``ros__parameters`` of one node from a ROS 2 params file.

    Parameters
    ----------
    path : str or Path
    node_name : str, optional
        Node whose parameters to read; entries for ``name``, ``/name``, ``/**/name`` and
        ``/**`` all apply, as in ROS. Default: the file's only top-level entry.

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        Naming the path.
    ValueError
        If the file is not a params file of that form (the message names the path).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'params file not found: {path}')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f'{path}: expected a mapping "<node>: ros__parameters: ..."')
    if node_name is None:
        if len(data) != 1:
            raise ValueError(f'{path}: holds nodes {sorted(data)}; name the one to read')
        node_name = next(iter(data))
        keys = [node_name]
    else:
        # ROS matches 'name', '/name', '/**/name' (any namespace) and '/**' (every node);
        # the more specific entry wins where they overlap.
        bare = node_name.rsplit('/', 1)[-1]
        order = ['/**', f'/**/{bare}', bare, f'/{bare}', node_name]
        keys = sorted((k for k in data if k in order), key=order.index)
    if not keys:
        raise ValueError(f'{path}: no entry for node {node_name!r} (has {sorted(data)})')
    params = {}
    for key in keys:
        entry = data[key]
        if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
            raise ValueError(f'{path}: {key!r} has no "ros__parameters" mapping')
        params.update(entry['ros__parameters'])
    return params


__all__ = [
    'AITSM_SPECS', 'CONTROLLER_KINDS', 'GAIN_CLASSES', 'ITSM_SPECS', 'SPECS',
    'AitsmController', 'AitsmGains', 'ItsmController', 'ItsmGains', 'ParamSpec',
    'SinusoidReference', 'chattering_index', 'effort_rms', 'load_params_file',
    'lowpass_coefficient', 'make_controller', 'make_gains', 'maxe_deg', 'rmse_deg', 'sat',
    'sig', 'trial_metrics', 'window_mask',
]
