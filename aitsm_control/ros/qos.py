"""Quality-of-service settings of the package's topics, in one place for both nodes.

DDS matches a publisher and a subscription only if the publisher offers at least what the
subscription asks for. A RELIABLE publisher therefore serves both RELIABLE and BEST_EFFORT
subscriptions, while a BEST_EFFORT publisher and a RELIABLE subscription exchange nothing
(silently: no error, no data). So:

- every publisher of the package is RELIABLE, KEEP_LAST 1000, VOLATILE
  (:func:`publisher_qos`): ``ros2 topic echo``, ``ros2 bag record`` and any driver can
  subscribe with either reliability, and a recorder that stalls for up to a second (1000
  samples at 1 kHz) still gets every message; a shallower history silently loses what a
  slow reliable reader has not fetched yet, and KEEP_ALL would block ``publish()``;
- the loop's own subscriptions to ``joint_states`` and ``joint_commands`` are BEST_EFFORT,
  KEEP_LAST 1 (:func:`state_qos`, :func:`command_qos`): a control loop wants the newest
  sample, never a queue of old ones or a retransmission that arrives a tick late; and they
  also match a driver that publishes best effort (the ``SensorDataQoS`` habit);
- the controller's ``~/reference`` subscription is RELIABLE, KEEP_LAST 10
  (:func:`reference_qos`): set-points are rare and must not be lost; ``ros2 topic pub`` and
  rclpy publishers are reliable by default.

Each endpoint is created with :func:`overriding_options`, so its history, depth and
reliability can be changed from a params file without code, e.g.::

    controller:
      ros__parameters:
        qos_overrides:
          /joint_states:
            subscription:
              reliability: reliable
              depth: 5
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

#: History depth of every publisher: one second of samples at 1 kHz.
PUBLISHER_DEPTH = 1000


def publisher_qos():
    """RELIABLE, KEEP_LAST 1000, VOLATILE: what every publisher of the package uses."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=PUBLISHER_DEPTH, durability=DurabilityPolicy.VOLATILE)


def _latest_sample_qos():
    return QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                      history=HistoryPolicy.KEEP_LAST, depth=1,
                      durability=DurabilityPolicy.VOLATILE)


def state_qos():
    """Subscription to ``joint_states``: BEST_EFFORT, KEEP_LAST 1 (the newest sample only)."""
    return _latest_sample_qos()


def command_qos():
    """Subscription to ``joint_commands``: BEST_EFFORT, KEEP_LAST 1 (the newest sample only)."""
    return _latest_sample_qos()


def reference_qos():
    """Subscription to ``~/reference``: RELIABLE, KEEP_LAST 10 (set-points must arrive)."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10, durability=DurabilityPolicy.VOLATILE)


def overriding_options():
    """``QoSOverridingOptions`` that expose history, depth and reliability as parameters.

    The parameters are ``qos_overrides.<fully qualified topic>.<publisher|subscription>.
    <policy>``, read-only, set at start-up (params file or ``-p``).
    """
    return QoSOverridingOptions.with_default_policies()
