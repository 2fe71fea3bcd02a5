"""The recorder's parameters, in the package's schema, and their checks.

All read-only: the recorder reads them once, at start-up. ``docs/recording.md`` holds
:func:`parameter_table_markdown`.
"""

from aitsm_control.core.schema import SCALAR, STRING, STRINGS, ParamSpec, markdown_table
from aitsm_control.ros.spinning import executor_param

__all__ = ['DEFAULT_CONTROLLER_NODE', 'DRAIN_IDLE_S', 'DRAIN_MAX_S', 'RECORDER_PARAMS',
           'TRIAL_TOPICS', 'check_parameters', 'parameter_table_markdown']

#: Topics recorded by default (relative names resolve in the recorder's namespace).
TRIAL_TOPICS = [
    'joint_states',
    'joint_commands',
    'controller/commands',
    'controller/state',
    'controller/reference',
    '/parameter_events',
    'diagnostics',
    '/clock',
]

DEFAULT_CONTROLLER_NODE = 'controller'
# On stop, keep taking delivered messages until none arrived for DRAIN_IDLE_S (parameter
# drain_idle_s), at most DRAIN_MAX_S (drain_max_s): publishers may still be running, and a
# sample a reliable publisher has to resend comes with its next heartbeat (Fast DDS: 3 s).
DRAIN_IDLE_S = 0.2
DRAIN_MAX_S = 2.0

RECORDER_PARAMS = (
    ParamSpec('output', STRING, '-', 'Bag directory to create; also the first command-line '
              "argument (given both ways, they must agree); '' = rosbag2_<date>-<time>, as "
              'ros2 bag record names it.', default='', read_only=True),
    ParamSpec('topics', STRINGS, '-', 'Topics to record (relative names resolve in the '
              "recorder's namespace); a topic is added when its first publisher appears.",
              default=TRIAL_TOPICS, read_only=True, rule='non-empty, names not empty'),
    ParamSpec('controller_node', STRING, '-', "Node whose parameters are snapshotted first; "
              "'' for none.", default=DEFAULT_CONTROLLER_NODE, read_only=True),
    ParamSpec('parameter_nodes', STRINGS, '-', "More nodes whose parameters are snapshotted "
              "after the controller's, e.g. \"[simulator]\" (its payload_kg tells report the "
              'payload).', default=(), read_only=True),
    ParamSpec('drain_max_s', SCALAR, 's', 'On stop, take delivered messages for at most this '
              'long.', lower=0.0, default=DRAIN_MAX_S, read_only=True),
    ParamSpec('drain_idle_s', SCALAR, 's', '... and stop once none came for this long '
              '(counted in spins that took nothing, so a descheduled process does not stop '
              'early).', lower=0.0, lower_open=True, default=DRAIN_IDLE_S, read_only=True),
    ParamSpec('take_period_s', SCALAR, 's', 'Take delivered messages in batches this often: '
              'the recorder sleeps between batches instead of waking for every message '
              '(each wake-up costs it a thread switch or two), and receive times lag by up '
              'to this much; 0 = take each message as it arrives, as ros2 bag record does.',
              lower=0.0, upper=1.0, default=0.0, read_only=True),
    executor_param('single', note="the recorder's default, with which the middleware's "
                   'lost-message reports are armed; events takes less CPU and has none '
                   '(docs/recording.md)'),
)


def check_parameters(values):
    """Parse the recorder's values; the topic list must name at least one topic.

    Parameters
    ----------
    values : mapping
        ``{name: plain value}`` of every name of :data:`RECORDER_PARAMS`.

    Returns
    -------
    dict
        Parsed values; ``parameter_nodes`` without empty names.

    Raises
    ------
    ValueError
        Naming the parameter, its value and the rule.
    """
    parsed = {spec.name: spec.parse(values[spec.name]) for spec in RECORDER_PARAMS}
    topics = parsed['topics']
    if not topics or not all(topics):
        raise ValueError(f'parameter {"topics"!r} = {list(topics)!r} is out of range: must be '
                         'a non-empty list of topic names')
    parsed['parameter_nodes'] = [n for n in parsed['parameter_nodes'] if n]
    return parsed


def parameter_table_markdown():
    """The recorder's parameter table of ``docs/recording.md``."""
    return markdown_table(RECORDER_PARAMS)
