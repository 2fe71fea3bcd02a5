"""The simulator node's parameters: the arm's schema and the node's own settings.

The node simulates one of two kinds of plant, chosen by ``model_file`` (:data:`MODEL_FILE`,
declared first):

- ``model_file`` empty: the paper's 2-joint flexible-joint arm. Its schema is
  :data:`aitsm_control.plant.params.ARM_PARAMS`, validated by :class:`ArmParams`;
  :data:`SIMULATOR_PARAMS` is it followed by the node's settings (:data:`SETTINGS`).
- ``model_file`` set: an arm given as an MJCF or URDF model, simulated with MuJoCo; its
  schema is the plant's (:func:`plant_schema`), and the joints come from the model.

The node declares the schema (:func:`aitsm_control.ros.parameters.declare_parameters`),
:func:`read_settings` checks the settings, :func:`make_plant` builds the plant from the
arm's values, and ``docs/simulator.md`` holds :func:`parameter_table_markdown`. Only
``payload_kg`` is live.
"""

import os
from pathlib import Path

from aitsm_control.control.realtime import REALTIME_PARAMS, parse_settings
from aitsm_control.core.schema import (
    BOOL,
    INTEGER,
    SCALAR,
    STRING,
    ParamSpec,
    by_name,
    markdown_table,
)
from aitsm_control.plant import ArmParams, FlexibleJointArm
from aitsm_control.plant.params import ARM_PARAMS
from aitsm_control.ros.spinning import executor_param

__all__ = ['MODEL_FILE', 'PARAMETERS', 'SETTINGS', 'SIMULATOR_PARAMS', 'ModelFileError',
           'SimulatorConfigError', 'make_plant', 'model_file_base_dir',
           'parameter_table_markdown', 'plant_schema', 'read_parameters', 'read_settings',
           'resolve_model_file']


class SimulatorConfigError(ValueError):
    """A parameter of the simulator node is missing, of the wrong type or out of range."""


class ModelFileError(SimulatorConfigError):
    """``model_file`` names no file, or one the simulator cannot load (the node exits 2)."""


#: The arm to simulate; declared before everything else, since it decides the schema.
MODEL_FILE = ParamSpec(
    'model_file', STRING, '-', 'MJCF (.xml) or URDF (.urdf) model of the arm, simulated with '
    'MuJoCo; the joint names, effort limits and dynamics come from the model. A relative '
    'path is relative to the directory of the params file (--params-file) that sets it; set '
    'otherwise (-p, or no params file), relative to the working directory. Empty: the '
    "paper's 2-joint cable-driven arm of the parameters below.", default='', read_only=True,
    rule='empty, or an MJCF or URDF file')

#: The node's own settings (read-only), after the arm's parameters.
SETTINGS = (
    ParamSpec('hold_until_first_command', BOOL, '-', 'true: hold the arm still at its static '
              'equilibrium until the first valid command, as a drive holding position does, '
              'reporting the holding torque g(q0) as effort; false: integrate with zero torque '
              'from the start (the arm falls under gravity).', default=True, read_only=True),
    ParamSpec('command_topic', STRING, '-', 'sensor_msgs/JointState effort command topic (a '
              'relative name follows the namespace).', default='joint_commands',
              read_only=True, rule='a ROS topic name'),
    ParamSpec('commands_array_topic', STRING, '-', 'std_msgs/Float64MultiArray effort command '
              'topic, efforts in joint_names order.', default='controller/commands',
              read_only=True, rule='a ROS topic name'),
    # Lockstep simulation time and the start gate (aitsm_control.ros.lockstep, docs/trials.md).
    ParamSpec('lockstep', BOOL, '-', 'true: publish /clock and step only when the command '
              'stamped with the current step has arrived (deterministic simulation time); '
              'false: the plant keeps up with the wall clock, one step per tick due (Timing, '
              'below).', default=False, read_only=True),
    ParamSpec('lockstep_timeout_s', SCALAR, 's', 'lockstep: wall time to wait for a step '
              'command; then the step is taken with the held command and counted as missed.',
              lower=0.0, lower_open=True, default=0.5, read_only=True),
    ParamSpec('lockstep_steps', INTEGER, '-', 'lockstep: stop after this many steps and go '
              'idle (0 = no limit).', lower=0.0, default=0, read_only=True),
    # Safety (aitsm_control.control.safety, docs/safety.md).
    ParamSpec('command_timeout', SCALAR, 's', 'No valid command for this long (steady clock) '
              'after the first one: apply zero torque, counted and logged, until commands '
              'return; 0 = off.', lower=0.0, default=0.05, read_only=True),
    ParamSpec('start_subscribers', INTEGER, '-', 'Hold the first tick until joint_states has '
              'this many subscriptions (lockstep: at least 1, and a command publisher), then '
              '0.5 s more; 0 = start at once.', lower=0.0, default=0, read_only=True),
    ParamSpec('start_topic', STRING, '-', 'Also hold the first tick until this topic has a '
              'subscription (e.g. a recorder on controller/state); empty = no such condition.',
              default='', read_only=True),
    # Loop timing (aitsm_control.ros.spinning, docs/performance.md), and the real-time
    # settings of the spinning thread (aitsm_control.control.realtime).
    executor_param(),
) + REALTIME_PARAMS

#: The simulator node's schema for the paper's arm, in the order of ``config/simulator.yaml``
#: and the docs (``model_file`` empty).
SIMULATOR_PARAMS = (MODEL_FILE,) + tuple(ARM_PARAMS) + SETTINGS
#: ``{name: spec}`` of :data:`SIMULATOR_PARAMS`.
PARAMETERS = by_name(SIMULATOR_PARAMS)
_ARM_KEYS = tuple(spec.name for spec in ARM_PARAMS)


def read_settings(values):
    """Check the node's own settings.

    Parameters
    ----------
    values : mapping
        ``{name: plain value}`` holding every name of :data:`SETTINGS`.

    Returns
    -------
    dict
        The parsed settings (bool, str, float, int; ``realtime``: the
        :class:`~aitsm_control.control.realtime.Settings` of the last three).

    Raises
    ------
    SimulatorConfigError
        Naming the parameter, its value and the rule.
    """
    try:
        settings = {spec.name: spec.parse(values[spec.name]) for spec in SETTINGS}
        settings['realtime'] = parse_settings(values)
    except ValueError as exc:
        raise SimulatorConfigError(str(exc)) from None
    return settings


def read_parameters(values):
    """Check the paper's arm's values as :class:`ArmParams`, and the settings.

    Parameters
    ----------
    values : mapping
        ``{name: plain value}`` of every name of :data:`SIMULATOR_PARAMS`.

    Returns
    -------
    params : ArmParams
    settings : dict
        As :func:`read_settings`.

    Raises
    ------
    SimulatorConfigError
        Naming the parameter, its value and the rule.
    """
    try:
        params = ArmParams.from_mapping({k: values[k] for k in _ARM_KEYS if k in values})
    except ValueError as exc:
        raise SimulatorConfigError(str(exc)) from None
    return params, read_settings(values)


def model_file_base_dir(argv, node_name='simulator', cwd=None):
    """The directory a relative ``model_file`` is relative to.

    It is the directory of the last ``--params-file`` of the ROS arguments whose entry for
    the node sets ``model_file`` (a later file overrides an earlier one, as in ROS); the
    working directory if none does or a ``-p model_file:=...`` overrides them.

    Parameters
    ----------
    argv : sequence of str
        The process's arguments (``sys.argv``, or what ``rclpy.init`` was given).
    node_name : str
    cwd : str or Path, optional
        Default: :func:`os.getcwd`.

    Returns
    -------
    Path
    """
    from aitsm_control.core.params_file import load_params_file

    base = Path(cwd if cwd is not None else os.getcwd())
    argv = list(argv or ())
    if '--ros-args' not in argv:
        return base
    found = base
    i = argv.index('--ros-args') + 1
    while i < len(argv):
        arg = argv[i]
        if arg == '--':
            break
        if arg == '--ros-args':
            i += 1
            continue
        if arg == '--params-file' and i + 1 < len(argv):
            path = Path(argv[i + 1]).expanduser()
            path = path if path.is_absolute() else base / path
            try:
                if 'model_file' in load_params_file(path, node_name):
                    found = path.parent
            except (OSError, ValueError):
                pass  # rclpy reports an unreadable params file itself
            i += 2
            continue
        if arg in ('-p', '--param') and i + 1 < len(argv):
            if argv[i + 1].split(':=', 1)[0].split(':', 1)[-1] == 'model_file':
                found = base
            i += 2
            continue
        i += 1
    return found


def resolve_model_file(model_file, base_dir):
    """``model_file`` as an absolute path (relative: to ``base_dir``), checked to exist.

    Raises
    ------
    ModelFileError
        No such file (naming the parameter, the value and the path looked at).
    """
    path = Path(model_file).expanduser()
    if not path.is_absolute():
        path = Path(base_dir) / path
    if not path.is_file():
        raise ModelFileError(f'parameter {"model_file"!r} = {model_file!r}: no such file '
                             f'{str(path)!r}')
    return path


def plant_schema(model_file=''):
    """The arm's parameter specs for ``model_file`` (empty: the paper's arm's)."""
    if not model_file:
        return tuple(ARM_PARAMS)
    from aitsm_control.plant.model_params import MODEL_ARM_PARAMS

    return tuple(MODEL_ARM_PARAMS)


def make_plant(model_file, values, base_dir=None):
    """The plant the node simulates.

    Parameters
    ----------
    model_file : str
        Empty: the paper's arm (:class:`~aitsm_control.plant.FlexibleJointArm`) of
        ``values``; else the model file (relative: to ``base_dir``), simulated by
        :class:`~aitsm_control.plant.mujoco_arm.MujocoArm`.
    values : mapping
        ``{name: plain value}`` of the arm's schema (:func:`plant_schema`); other keys are
        ignored.
    base_dir : str or Path, optional
        Directory of a relative ``model_file`` (default: the working directory).

    Returns
    -------
    plant : aitsm_control.plant.Plant
        Reset to its initial positions.

    Raises
    ------
    ModelFileError
        The model file is missing or MuJoCo cannot load it (naming the file and MuJoCo's
        message).
    SimulatorConfigError
        A bad value of the arm's parameters, or one that does not fit the model.
    """
    keys = {spec.name for spec in plant_schema(model_file)}
    values = {k: v for k, v in values.items() if k in keys}
    if not model_file:
        try:
            params = ArmParams.from_mapping(values)
        except ValueError as exc:
            raise SimulatorConfigError(str(exc)) from None
        plant = FlexibleJointArm(params)
        plant.reset()
        return plant
    from aitsm_control.plant.model_params import ModelArmParams
    from aitsm_control.plant.mujoco_arm import MujocoArm, load_model

    path = resolve_model_file(model_file, base_dir or os.getcwd())
    try:
        params = ModelArmParams.from_mapping({**values, 'model_file': str(path)})
    except ValueError as exc:
        raise SimulatorConfigError(str(exc)) from None
    try:
        load_model(path)
    except ValueError as exc:
        raise ModelFileError(f'parameter {"model_file"!r} = {model_file!r}: {exc}') from None
    try:
        plant = MujocoArm(params)
    except ValueError as exc:
        raise SimulatorConfigError(str(exc)) from None
    plant.reset()
    return plant


def parameter_table_markdown(values=None):
    """The parameter table of ``docs/simulator.md`` (Markdown).

    Parameters
    ----------
    values : dict, optional
        Values to show in the ``value`` column (e.g. the ``ros__parameters`` of
        config/simulator.yaml); a key not given shows the node's default.
    """
    return markdown_table(SIMULATOR_PARAMS, values=values or {}).rstrip('\n')
