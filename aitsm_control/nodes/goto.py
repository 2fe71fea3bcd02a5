"""``goto``: move the arm with one command, through the controller's trajectory interface.

Run::

    ros2 run aitsm_control goto 0.3 -0.2 --duration 2       # both joints to (0.3, -0.2) rad
    ros2 run aitsm_control goto --deg 20 -10 --duration 3    # the same in degrees
    ros2 run aitsm_control goto --file points.yaml           # a multi-point trajectory

``goto`` waits for the controller (its ``~/state`` topic), sends one
``trajectory_msgs/JointTrajectory`` on ``<controller>/joint_trajectory``, follows the motion
on ``<controller>/state`` and reports the final error when the trajectory has ended and the
arm has had ``--settle`` seconds to arrive, on the controller's clock (a simulation's time
in a simulation). A move to given angles is one point with zero
velocity and acceleration: the controller runs it as a quintic from its current desired
state, with zero end velocity and acceleration (docs/controller.md, "Trajectories").

A points file (YAML)::

    joint_names: [joint1, joint2]     # optional: default the controller's joints, in order
    degrees: false                    # optional: positions (and rates) in degrees
    points:
      - {time: 1.0, positions: [0.2, 0.1]}
      - {time: 2.5, positions: [0.4, -0.1], velocities: [0, 0], accelerations: [0, 0]}

``time`` is ``time_from_start`` [s]. The file is checked with the controller's own rules
(:func:`aitsm_control.control.trajectory.validate_trajectory`) before anything is sent; the
controller also checks it against its joint limits and says on ``diagnostics`` why it refused
one.

Exit status: 0 the final error is within ``--tolerance``; 1 it is not, or the controller
refused the trajectory; 2 bad arguments or file; 3 no controller answered within ``--wait``.
"""

import argparse
import math
import sys
import time

import numpy as np
import rclpy
import yaml
from builtin_interfaces.msg import Duration as DurationMsg
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from aitsm_control.control.state_layout import decode_state, parse_labels
from aitsm_control.control.trajectory import TrajectoryRejected, validate_trajectory
from aitsm_control.ros.qos import reference_qos, state_qos

NODE_NAME = 'goto'
#: Diagnostics key with the controller's count of refused trajectories.
REJECTED_KEY = 'trajectories_rejected'
#: Diagnostics key with the reason of the last refusal.
REJECTION_KEY = 'last_trajectory_rejection'

EXIT_OK, EXIT_NOT_REACHED, EXIT_USAGE, EXIT_NO_CONTROLLER = 0, 1, 2, 3


class GotoError(ValueError):
    """A bad argument or points file; the message says which and why."""


def _numbers(values, what):
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        raise GotoError(f'{what}: expected a list of numbers, got {values!r}') from None
    return out


def load_points_file(path):
    """Read a points file (module docstring) into trajectory arrays.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``joint_names`` (list of str or None), ``time_from_start`` (m,) [s], ``positions``,
        ``velocities``, ``accelerations``: lists of m per-point lists (empty where a point
        gives none), in radians.

    Raises
    ------
    GotoError
        Missing or unreadable file, or a field of the wrong form (the message names it).
    """
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise GotoError(f'cannot read points file {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise GotoError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(data, dict) or not isinstance(data.get('points'), list):
        raise GotoError(f'{path}: expected a mapping with a "points" list')
    unknown = sorted(set(data) - {'joint_names', 'degrees', 'points'})
    if unknown:
        raise GotoError(f'{path}: unknown key(s) {unknown}; expected joint_names, degrees, '
                        'points')
    scale = math.pi / 180.0 if data.get('degrees', False) else 1.0
    names = data.get('joint_names')
    if names is not None and (not isinstance(names, list)
                              or not all(isinstance(n, str) for n in names)):
        raise GotoError(f'{path}: joint_names must be a list of names')
    out = {'joint_names': names, 'time_from_start': [], 'positions': [], 'velocities': [],
           'accelerations': []}
    for i, point in enumerate(data['points']):
        if not isinstance(point, dict) or 'time' not in point or 'positions' not in point:
            raise GotoError(f'{path}: point {i} needs "time" and "positions"')
        extra = sorted(set(point) - {'time', 'positions', 'velocities', 'accelerations'})
        if extra:
            raise GotoError(f'{path}: point {i} has unknown key(s) {extra}')
        try:
            out['time_from_start'].append(float(point['time']))
        except (TypeError, ValueError):
            raise GotoError(f'{path}: point {i}: time {point["time"]!r} is not a number'
                            ) from None
        for key in ('positions', 'velocities', 'accelerations'):
            values = _numbers(point.get(key, []), f'{path}: point {i} {key}')
            out[key].append([v * scale for v in values])
    return out


class GotoNode(Node):
    """Sends one trajectory to the controller and watches it run.

    Parameters
    ----------
    controller : str
        The controller node's name or fully qualified name (``controller``, ``/arm/controller``).
    """

    def __init__(self, controller='controller'):
        super().__init__(NODE_NAME)
        self.state = None          # decoded newest ~/state message
        self.joint_names = None
        self.rejected = None       # refusals counted on diagnostics, newest
        self.rejection = ''
        self.max_error = None      # largest |e| [rad] per joint since the send
        self._sent = False
        base = controller.rstrip('/')
        self._controller = base.rsplit('/', 1)[-1]
        self.create_subscription(Float64MultiArray, f'{base}/state', self._on_state,
                                 state_qos())
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, 10)
        self._pub = self.create_publisher(JointTrajectory, f'{base}/joint_trajectory',
                                          reference_qos())

    def _on_state(self, msg):
        if self.joint_names is None:
            try:
                self.joint_names = parse_labels(msg.layout)[1]
            except ValueError:
                return
        self.state = decode_state(msg.data, msg.layout)
        if self._sent:
            e = np.abs(self.state['e'])
            self.max_error = e if self.max_error is None else np.maximum(self.max_error, e)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if not status.name.split(':')[0].endswith(self._controller):
                continue
            values = {kv.key: kv.value for kv in status.values}
            if REJECTED_KEY in values:
                self.rejected = int(values[REJECTED_KEY])
                self.rejection = values.get(REJECTION_KEY, '')

    def ready(self):
        """True once the controller publishes its state and listens for trajectories."""
        return self.state is not None and self._pub.get_subscription_count() > 0

    def send(self, trajectory):
        """Publish ``trajectory`` (a validated :class:`Trajectory`) to start now."""
        msg = JointTrajectory()
        msg.joint_names = list(trajectory.joint_names)
        for k in range(trajectory.n_points):
            ns = int(trajectory.time_from_start_ns[k])
            point = JointTrajectoryPoint(
                positions=trajectory.positions[k].tolist(),
                time_from_start=DurationMsg(sec=ns // 1_000_000_000,
                                            nanosec=ns % 1_000_000_000))
            if trajectory.velocities is not None:
                point.velocities = trajectory.velocities[k].tolist()
            if trajectory.accelerations is not None:
                point.accelerations = trajectory.accelerations[k].tolist()
            msg.points.append(point)
        self._pub.publish(msg)
        self._sent = True
        self.max_error = None


def _parser():
    p = argparse.ArgumentParser(
        prog='goto', description='Move the arm through the controller: to given joint angles '
        'along a quintic, or along a trajectory from a points file.')
    p.add_argument('positions', nargs='*', type=float, metavar='Q',
                   help="target angle per joint, in the controller's joint order [rad]")
    p.add_argument('--deg', action='store_true', help='the target angles are in degrees')
    p.add_argument('--duration', type=float, default=2.0,
                   help='time to reach the target [s] (default 2)')
    p.add_argument('--file', help='points file (YAML) instead of target angles')
    p.add_argument('--controller', default='controller',
                   help='controller node name or fully qualified name (default controller)')
    p.add_argument('--wait', type=float, default=10.0,
                   help='how long to wait for the controller [s] (default 10)')
    p.add_argument('--settle', type=float, default=0.5,
                   help='time after the end of the trajectory before the final error is '
                   'read [s] (default 0.5)')
    p.add_argument('--tolerance', type=float, default=0.5,
                   help='final error accepted, per joint [deg] (default 0.5)')
    return p


def _trajectory(args, joint_names):
    """The validated trajectory the arguments ask for (raises GotoError)."""
    if args.file:
        data = load_points_file(args.file)
        names = data['joint_names'] or list(joint_names)
        try:
            return validate_trajectory(joint_names, names, data['time_from_start'],
                                       data['positions'], data['velocities'],
                                       data['accelerations'])
        except TrajectoryRejected as exc:
            raise GotoError(f'{args.file}: {exc}') from None
    if len(args.positions) != len(joint_names):
        raise GotoError(f'{len(args.positions)} target angle(s) given; the controller has '
                        f'{len(joint_names)} joints: {", ".join(joint_names)}')
    q = np.radians(args.positions) if args.deg else np.asarray(args.positions, dtype=float)
    try:
        return validate_trajectory(joint_names, joint_names, [args.duration], [q],
                                   [np.zeros(len(q))], [np.zeros(len(q))])
    except TrajectoryRejected as exc:
        raise GotoError(str(exc)) from None


def _check_arguments(parser, args):
    if args.file and args.positions:
        parser.error('give target angles or --file, not both')
    if not args.file and not args.positions:
        parser.error('give one target angle per joint, or --file')
    for name in ('duration', 'wait', 'settle', 'tolerance'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0.0):
            parser.error(f'--{name} {value!r}: must be a finite number > 0')


def _spin_until(node, predicate, timeout_s):
    """Spin ``node`` until ``predicate()`` or ``timeout_s`` of wall time; True if it held."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return predicate()


def run(node, args):
    """Send the trajectory and report; returns the exit status."""
    log = node.get_logger()
    if not _spin_until(node, node.ready, args.wait):
        log.error(f'no controller answered within {args.wait:g} s (no state on '
                  f'{args.controller}/state, or nobody subscribes to '
                  f'{args.controller}/joint_trajectory)')
        return EXIT_NO_CONTROLLER
    joint_names = node.joint_names
    try:
        trajectory = _trajectory(args, joint_names)
    except GotoError as exc:
        log.error(str(exc))
        return EXIT_USAGE
    # The refusal count before sending: a later increase means this one was refused.
    _spin_until(node, lambda: node.rejected is not None, 1.5)
    rejected_before = node.rejected
    node.send(trajectory)
    target = trajectory.positions[-1]
    duration = float(trajectory.time_from_start[-1])
    log.info(f'sent {trajectory.n_points} point(s) over {duration:g} s to '
             f'{", ".join(joint_names)}')
    # Wait on the controller's clock (the stamps of the samples it steps with), so that a
    # simulation running slower or faster than the wall clock is waited for correctly.
    sent_at = float(node.state['stamp'][0])
    until = sent_at + duration + args.settle
    give_up = time.monotonic() + args.wait + 20.0 * (duration + args.settle)
    while float(node.state['stamp'][0]) < until:
        if time.monotonic() > give_up:
            log.error('the controller clock did not reach the end of the trajectory in '
                      'time: is the controller (or the simulation) stalled?')
            return EXIT_NOT_REACHED
        rclpy.spin_once(node, timeout_sec=0.02)
        if rejected_before is not None and node.rejected is not None \
                and node.rejected > rejected_before:
            log.error(f'the controller refused the trajectory: {node.rejection}')
            return EXIT_NOT_REACHED
    error = np.degrees(target - node.state['q'])
    peak = np.degrees(node.max_error) if node.max_error is not None else np.full_like(error,
                                                                                      np.nan)
    lines = ', '.join(f'{name} {e:+.3f}' for name, e in zip(joint_names, error, strict=True))
    peaks = ', '.join(f'{name} {p:.3f}' for name, p in zip(joint_names, peak, strict=True))
    reached = bool(np.all(np.abs(error) <= args.tolerance))
    print(f'final error [deg]: {lines}; largest tracking error during the motion [deg]: '
          f'{peaks}; {"reached" if reached else "NOT reached"} within {args.tolerance:g} deg')
    return EXIT_OK if reached else EXIT_NOT_REACHED


def main(args=None):
    """Entry point of ``ros2 run aitsm_control goto``; returns the exit status."""
    argv = sys.argv if args is None else args
    parser = _parser()
    try:
        opts = parser.parse_args(remove_ros_args(argv)[1:])
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        _check_arguments(parser, opts)
    except SystemExit as exc:
        return int(exc.code or 0)
    if opts.file:
        try:
            load_points_file(opts.file)  # a bad file is refused before ROS starts
        except GotoError as exc:
            print(f'goto: {exc}', file=sys.stderr)
            return EXIT_USAGE
    rclpy.init(args=argv)
    node = None
    status = EXIT_NOT_REACHED
    try:
        node = GotoNode(opts.controller)
        status = run(node, opts)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
