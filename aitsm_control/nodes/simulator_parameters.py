"""The simulator node's parameters: the arm's schema and the node's own settings.

:data:`SIMULATOR_PARAMS` is the node's whole schema: the simulated arm's
(:data:`aitsm_control.plant.params.ARM_PARAMS`, validated by :class:`ArmParams`) and then the
node's settings (:data:`SETTINGS`), which are not part of the plant model. The node declares
it (:func:`aitsm_control.ros.parameters.declare_parameters`), :func:`read_parameters` checks
the values and ``docs/simulator.md`` holds :func:`parameter_table_markdown`. Only
``payload_kg`` is live.
"""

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
from aitsm_control.plant import ArmParams
from aitsm_control.plant.params import ARM_PARAMS
from aitsm_control.ros.spinning import executor_param

__all__ = ['PARAMETERS', 'SETTINGS', 'SIMULATOR_PARAMS', 'SimulatorConfigError',
           'parameter_table_markdown', 'read_parameters']


class SimulatorConfigError(ValueError):
    """A parameter of the simulator node is missing, of the wrong type or out of range."""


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

#: The simulator node's schema, in the order of ``config/simulator.yaml`` and the docs.
SIMULATOR_PARAMS = tuple(ARM_PARAMS) + SETTINGS
#: ``{name: spec}`` of :data:`SIMULATOR_PARAMS`.
PARAMETERS = by_name(SIMULATOR_PARAMS)
_ARM_KEYS = tuple(spec.name for spec in ARM_PARAMS)


def read_parameters(values):
    """Check the node's values: the arm's as :class:`ArmParams`, the settings one by one.

    Parameters
    ----------
    values : mapping
        ``{name: plain value}`` of every name of :data:`SIMULATOR_PARAMS`.

    Returns
    -------
    params : ArmParams
    settings : dict
        The parsed settings (bool, str, float, int; ``realtime``: the
        :class:`~aitsm_control.control.realtime.Settings` of the last three).

    Raises
    ------
    SimulatorConfigError
        Naming the parameter, its value and the rule.
    """
    try:
        params = ArmParams.from_mapping({k: values[k] for k in _ARM_KEYS if k in values})
        settings = {spec.name: spec.parse(values[spec.name]) for spec in SETTINGS}
        settings['realtime'] = parse_settings(values)
    except ValueError as exc:
        raise SimulatorConfigError(str(exc)) from None
    return params, settings


def parameter_table_markdown(values=None):
    """The parameter table of ``docs/simulator.md`` (Markdown).

    Parameters
    ----------
    values : dict, optional
        Values to show in the ``value`` column (e.g. the ``ros__parameters`` of
        config/simulator.yaml); a key not given shows the node's default.
    """
    return markdown_table(SIMULATOR_PARAMS, values=values or {}).rstrip('\n')
