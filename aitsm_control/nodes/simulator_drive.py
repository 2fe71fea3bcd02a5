"""The drive the simulator node plays, between its topics and the plant (ROS-free).

What a real drive does with effort commands and time, in parts the node wires to its topics
and timer:

- :class:`EffortCommands`: the efforts of a command message in the arm's joint order, or why
  the message is dropped;
- :class:`HeldCommand`: the command applied every tick: held until the next valid one, none
  before the first (the arm held at its equilibrium), zero torque once ``command_timeout``
  has passed without one (:class:`aitsm_control.control.safety.Watchdog`);
- :class:`PlantClock`: how many plant ticks are due at a timer callback, so that simulated
  time keeps up with the clock (at most :data:`MAX_CATCH_UP_TICKS` at once);
- :class:`SimulatorStats` (the counters) and :func:`divergence_text` (a plant that blew up).

Every part takes plain values and times on the caller's clock; nothing here imports rclpy.
"""

import dataclasses
import math

import numpy as np

from aitsm_control.control import safety

__all__ = ['LATE_FACTOR', 'MAX_CATCH_UP_TICKS', 'EffortCommands', 'HeldCommand', 'PlantClock',
           'SimulatorDiverged', 'SimulatorStats', 'divergence_text']

#: Late callback: the gap since the previous timer callback exceeds this many periods.
LATE_FACTOR = 1.5
#: At most this many plant ticks are run in one callback to catch up with the clock (20 ms
#: at 1 kHz); the rest of a longer stall is skipped, the arm frozen over it: replaying a
#: long stall of the host at once throws the loop off (docs/simulator.md, "Timing").
MAX_CATCH_UP_TICKS = 20


class SimulatorDiverged(RuntimeError):
    """The integration blew up (non-finite or absurd state); the node stops."""


@dataclasses.dataclass
class SimulatorStats:
    """Counters of the running simulator (also logged when the node is destroyed)."""

    ticks: int = 0
    late_callbacks: int = 0
    missed_ticks: int = 0      # plant ticks a late callback ran to catch up with the clock
    skipped_ticks: int = 0     # ... and the ones beyond MAX_CATCH_UP_TICKS, not run
    commands_applied: int = 0
    commands_dropped: int = 0
    commands_clamped: int = 0
    command_timeouts: int = 0

    def summary(self):
        """The counters as the node's last log line."""
        return (f'stopping after {self.ticks} ticks: {self.late_callbacks} late callbacks '
                f'({self.missed_ticks} plant ticks caught up, {self.skipped_ticks} skipped), '
                f'{self.commands_applied} commands applied, '
                f'{self.commands_dropped} dropped, {self.commands_clamped} clamped, '
                f'{self.command_timeouts} command timeouts')


class EffortCommands:
    """Efforts of command messages, in the arm's joint order.

    Parameters
    ----------
    joint_names : sequence of str
        The arm's joints, in its order.
    """

    def __init__(self, joint_names):
        self.names = list(joint_names)
        self._index = {n: i for i, n in enumerate(self.names)}

    def from_joint_state(self, names, effort):
        """The efforts of a ``sensor_msgs/JointState``, matched by name.

        Other joints' entries are ignored; every joint of the arm must appear once.

        Returns
        -------
        effort : (n,) ndarray [N m] or None
        reason : str or None
            Why the message is dropped (``None`` if it is not).
        """
        names, eff = list(names), list(effort)
        if len(eff) != len(names):
            return None, f'JointState with {len(names)} names but {len(eff)} efforts'
        out = np.full(len(self.names), math.nan)
        seen = set()
        for n, e in zip(names, eff, strict=True):
            i = self._index.get(n)
            if i is None:
                continue
            if n in seen:
                return None, f'joint {n!r} named twice'
            seen.add(n)
            out[i] = e
        missing = [n for n in self.names if n not in seen]
        if missing:
            return None, f'JointState without joint(s) {missing}; got names {names}'
        if not np.all(np.isfinite(out)):
            return None, f'non-finite effort {out.tolist()}'
        return out, None

    def from_array(self, data):
        """The efforts of a ``std_msgs/Float64MultiArray``, in the arm's joint order.

        Returns
        -------
        effort : (n,) ndarray [N m] or None
        reason : str or None
        """
        data = list(data)
        if len(data) != len(self.names):
            return None, (f'Float64MultiArray with {len(data)} values, expected '
                          f'{len(self.names)} {self.names}')
        out = np.array(data, dtype=np.float64)
        if not np.all(np.isfinite(out)):
            return None, f'non-finite effort {data}'
        return out, None


class HeldCommand:
    """The command a drive applies every tick.

    Parameters
    ----------
    effort_limit : (n,) array_like [N m]
        Commands beyond it are counted as clamped (the plant clamps them).
    command_timeout : float [s]
        No valid command for this long after one: zero torque until they return; 0 = off.
    released : bool
        False: the arm is held until the first valid command (``hold_until_first_command``).
    stats : SimulatorStats
        Counts applied, clamped and timed-out commands.
    """

    def __init__(self, effort_limit, command_timeout, released, stats):
        self.limit = np.asarray(effort_limit, dtype=float)
        self.effort = np.zeros(self.limit.shape)
        self.released = released
        self.stats = stats
        self.watchdog = safety.Watchdog(command_timeout) if command_timeout > 0.0 else None
        self._zero = np.zeros(self.limit.shape)

    def accept(self, effort, now):
        """A valid command arrived at ``now``.

        Returns
        -------
        clamped : bool
            Beyond ``effort_limit`` on some joint.
        first : bool
            It released the held arm.
        """
        clamped = bool(np.any(np.abs(effort) > self.limit))
        if clamped:
            self.stats.commands_clamped += 1
        self.effort = effort
        self.stats.commands_applied += 1
        if self.watchdog is not None:
            self.watchdog.feed(now)
        first = not self.released
        self.released = True
        return clamped, first

    def for_tick(self, now, late=False):
        """The effort to apply this tick, and the watchdog's transition (or ``None``).

        ``late``: the tick itself came late (a stalled process), so a command may be waiting
        behind it: a trip waits one tick (once).
        """
        w = self.watchdog
        if w is None:
            return self.effort, None
        event = w.check(now, late=late)
        if event == safety.TRIPPED:
            self.stats.command_timeouts += 1
        return (self._zero if w.faulted else self.effort), event


class PlantClock:
    """Plant ticks due at each timer callback, so that simulated time is the clock's.

    Plant tick k is due at ``origin + k * period``; the origin is one period before the
    first callback, whose own wake-up delay thus sets the phase (later callbacks may wake up
    to half a period earlier or later than it without a tick too many or too few).

    Parameters
    ----------
    period : float [s]
    stats : SimulatorStats
        Counts late callbacks, ticks caught up and ticks skipped.
    max_catch_up : int
        Most ticks run at one callback; the rest of a longer stall is skipped.
    """

    def __init__(self, period, stats, max_catch_up=MAX_CATCH_UP_TICKS):
        self.period = period
        self.stats = stats
        self.max_catch_up = max_catch_up
        self.origin = None   # clock time of plant tick 0
        self.ticks = 0       # plant ticks since the origin, run or skipped
        self._last = None    # clock time of the previous callback

    @property
    def started(self):
        """bool: the first callback has come (the origin is set)."""
        return self.origin is not None

    def callback(self, now):
        """A timer callback at ``now``.

        Returns
        -------
        due : int
            Plant ticks to run now (0 right after a catch-up).
        gap : float [s]
            Time since the previous callback (0 for the first).
        late : bool
            ``gap`` exceeds :data:`LATE_FACTOR` periods (counted).
        """
        gap = 0.0 if self._last is None else now - self._last
        late = self._last is not None and gap > LATE_FACTOR * self.period
        if late:
            self.stats.late_callbacks += 1
        self._last = now
        if self.origin is None:
            self.origin = now - self.period
        due = int((now - self.origin) / self.period + 0.5) - self.ticks
        if due <= 0:
            return 0, gap, late
        if due > 1:
            self.stats.missed_ticks += min(due, self.max_catch_up) - 1
        if due > self.max_catch_up:
            self.stats.skipped_ticks += due - self.max_catch_up
            self.ticks += due - self.max_catch_up
            due = self.max_catch_up
        self.ticks += due
        return due, gap, late


def divergence_text(plant):
    """Why the simulated plant's state is not sane any more, or ``None``.

    The state checked is the plant's true one where it shows it (link angles and rates
    ``q``, ``dq``, and the motor side ``phi``, ``dphi`` of an elastic transmission), else
    the measured one (:meth:`~aitsm_control.plant.Plant.measure`).

    Parameters
    ----------
    plant : aitsm_control.plant.Plant
    """
    positions, rates, names = [], [], []
    # Every tick: the sane case in a few array operations (a NaN fails every comparison).
    sane = True
    for pos, rate in (('q', 'dq'), ('phi', 'dphi')):
        if hasattr(plant, pos) and hasattr(plant, rate):
            sane = sane and bool(np.abs(getattr(plant, pos)).max() <= safety.DIVERGED_POSITION
                                 and np.abs(getattr(plant, rate)).max()
                                 <= safety.DIVERGED_VELOCITY)
    if sane and hasattr(plant, 'q'):
        return None
    for pos, rate, what in (('q', 'dq', 'link'), ('phi', 'dphi', 'motor')):
        if hasattr(plant, pos) and hasattr(plant, rate):
            positions.append(np.ravel(getattr(plant, pos)))
            rates.append(np.ravel(getattr(plant, rate)))
            names.append(what)
    if positions:
        what = ' and '.join(f'{n} angles and rates' for n in names)
    else:
        measured_q, measured_dq, _ = plant.measure()
        positions, rates, what = [measured_q], [measured_dq], 'measured angles and rates'
    reason = safety.divergence(np.concatenate(positions), np.concatenate(rates))
    if reason is None:
        return None
    return (f'numerical divergence at plant tick {plant.tick} (t = {plant.t:.4f} s): {reason}; '
            f'stopping instead of publishing it (q, dq are the {what}, in that order)')
