"""The recorder's parameter snapshots: each node's parameter values, once, when it answers.

For every node named (the controller first, then ``parameter_nodes``, one at a time) the
recorder lists and gets its parameters through the node's own services and writes them as
one ``rcl_interfaces/msg/ParameterEvent`` (every parameter "new") on
``~/initial_parameters``; later changes are in the recorded ``/parameter_events``. A change
the node announces while a request is in flight makes the answer suspect (it may predate the
change, and written after it, it would undo the change on playback): the request is made
again. An unanswered request is abandoned and sent again after
:data:`PARAMETER_REQUEST_TIMEOUT_S`.
"""

import enum
import time

from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.serialization import deserialize_message

from aitsm_control.recording.bag_writer import serialize_parameter_snapshot

__all__ = ['PARAMETER_REQUEST_TIMEOUT_S', 'ParameterSnapshots', 'SnapshotState']

#: A parameter request unanswered this long is abandoned and sent again [s].
PARAMETER_REQUEST_TIMEOUT_S = 5.0
#: Depth value of rcl_interfaces/srv/ListParameters meaning "all prefixes, any depth".
LIST_PARAMETERS_RECURSIVE = 0


class SnapshotState(enum.Enum):
    """Where the snapshot of the node in progress stands."""

    OFF = 'off'            # no node to snapshot
    WAITING = 'waiting'    # for the node's parameter services
    LISTING = 'listing'    # list_parameters sent
    GETTING = 'getting'    # get_parameters sent
    DONE = 'done'          # every node's snapshot is written


class ParameterSnapshots:
    """Snapshots of the parameters of ``targets``, one node after the other.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder: its clients, clock and logger are used.
    targets : list of str
        Fully qualified node names, in order (the first is the one ``bag_io`` takes as the
        default node).
    write : callable
        ``write(data, stamp_ns)``: record one serialized ``ParameterEvent``.
    topic : str
        Where ``write`` records it (for the log).
    """

    def __init__(self, node, targets, write, topic):
        self._node = node
        self._write = write
        self._topic = topic
        self._queue = list(targets)
        self.state = SnapshotState.OFF
        self.target = None        # the node whose snapshot is in progress
        self._events = 0          # parameter events of the target seen so far
        self._events_at_request = 0
        self._pending_future = None
        self._pending_since = 0.0
        self._pending_names = []
        if self._queue:
            self._start(self._queue.pop(0))

    @property
    def in_flight(self):
        """bool: a request is out, so the target's parameter events are being counted."""
        return self.state in (SnapshotState.LISTING, SnapshotState.GETTING)

    @property
    def finished(self):
        """bool: nothing was asked for, or every snapshot is written."""
        return self.state in (SnapshotState.OFF, SnapshotState.DONE)

    def _start(self, target):
        node = self._node
        self.target = target
        self._list_client = node.create_client(ListParameters, f'{target}/list_parameters')
        self._get_client = node.create_client(GetParameters, f'{target}/get_parameters')
        self.state = SnapshotState.WAITING
        self._pending_future = None
        self._pending_since = 0.0
        self._events = 0
        self._events_at_request = 0
        node.get_logger().info(f'parameters of {target} will be recorded when it answers')

    def note_event(self, data):
        """A message of ``/parameter_events`` (serialized) arrived."""
        if deserialize_message(data, ParameterEvent).node == self.target:
            self._events += 1

    def advance(self):
        """Ask again what is unanswered for too long, or start when the services are up."""
        if self.finished:
            return
        if self.state != SnapshotState.WAITING:
            if time.monotonic() - self._pending_since < PARAMETER_REQUEST_TIMEOUT_S:
                return
            client = (self._list_client if self.state == SnapshotState.LISTING
                      else self._get_client)
            client.remove_pending_request(self._pending_future)
            self._node.get_logger().warn(
                f'{self.target} did not answer a parameter request in '
                f'{PARAMETER_REQUEST_TIMEOUT_S:.0f} s; asking again'
            )
            self.state = SnapshotState.WAITING
        if not (self._list_client.service_is_ready() and self._get_client.service_is_ready()):
            return
        self._events_at_request = self._events
        request = ListParameters.Request(depth=LIST_PARAMETERS_RECURSIVE)
        self._send(self._list_client, request, SnapshotState.LISTING, self._on_names)

    def _send(self, client, request, state, callback):
        self.state = state
        self._pending_since = time.monotonic()
        self._pending_future = client.call_async(request)
        self._pending_future.add_done_callback(callback)

    def _on_names(self, future):
        if future is not self._pending_future or self.state != SnapshotState.LISTING:
            return
        names = list(future.result().result.names)
        self._pending_names = names
        self._send(self._get_client, GetParameters.Request(names=names),
                   SnapshotState.GETTING, self._on_values)

    def _on_values(self, future):
        if future is not self._pending_future or self.state != SnapshotState.GETTING:
            return
        if self._events != self._events_at_request:
            # A change arrived while the request was in flight: ask again.
            self.state = SnapshotState.WAITING
            self.advance()
            return
        values = future.result().values
        stamp_ns = self._node.get_clock().now().nanoseconds
        self._write(serialize_parameter_snapshot(self.target, stamp_ns, self._pending_names,
                                                 values), stamp_ns)
        self.state = SnapshotState.DONE
        self._node.get_logger().info(
            f'recorded {len(values)} parameter values of {self.target} on {self._topic}')
        if self._queue:
            self._start(self._queue.pop(0))
