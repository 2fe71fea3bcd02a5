"""Safety rules of the controller and the simulator, ROS-free.

What a node between a driver and a 40 N m motor needs besides its control law:

- :class:`Watchdog`: a timeout on an input stream (the controller's ``joint_states``, the
  simulator's commands) as a small state machine ``waiting -> ok -> faulted -> ok``;
- :class:`StampOrder`: stamps must increase and not run ahead of the receiver's clock, so
  a stale or replayed message never reaches the law and one bad stamp never locks out the
  driver;
- :func:`seed_effort`: the reported effort the law starts from, unless it cannot be a
  holding torque;
- :func:`limit_rate`: an effort rate limit per joint [N m/s], as a per-tick step bound;
- :func:`position_limited`: joint position limits in the ros2_control ``joint_limits``
  manner (``compute_effort_limits``): at or beyond the lower limit and not moving back,
  negative effort is refused (clamped to 0); at or beyond the upper limit, positive effort;
- :func:`safe_command`: the last check before the motor, finite and within
  ``+-effort_limit``;
- :func:`limit_command`: the three above in the controller's order, in one compiled call
  per tick (the numpy functions are its reference);
- :func:`check_safety_values`: validation of the controller's safety parameters, with a
  message that names the parameter, the value and the rule, as the core's gains do;
- :func:`divergence`: the simulator's test for a numerically diverged plant.

Every function takes and returns plain numbers or numpy arrays; times are seconds on
whatever clock the caller feeds in (the caller decides which, see ``docs/safety.md``).

>>> w = Watchdog(0.01)
>>> w.feed(0.0)
>>> w.check(0.005), w.check(0.0101)
(None, 'tripped')
>>> w.faulted
True

Why one module of some 550 lines: the watchdog, the stamp order, the start-up seed and the
compiled output limits are the rules the docs' safety page lists, each small, kept side by
side with the one parameter table (:data:`SAFETY_PARAMS`) they are configured from.
"""

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from aitsm_control.core.schema import PER_JOINT, SCALAR, ParamSpec, by_name

__all__ = [
    'FAULT_IMPLAUSIBLE',
    'FAULT_LAW',
    'FAULT_NAMES',
    'FAULT_NONE',
    'FAULT_NONFINITE',
    'FAULT_REFERENCE',
    'FAULT_STATE_TIMEOUT',
    'SAFETY_PARAMS',
    'DEFAULT_EFFORT_RATE_LIMIT',
    'DEFAULT_FAULT_HOLD_TIME',
    'DIVERGED_POSITION',
    'DIVERGED_VELOCITY',
    'RECOVERED',
    'SAFETY_PARAM_NAMES',
    'TRIPPED',
    'SafetyValues',
    'STAMP_RELOCK',
    'STAMP_TOLERANCE_S',
    'StampOrder',
    'Watchdog',
    'check_safety_values',
    'divergence',
    'limit_command',
    'limit_rate',
    'position_limited',
    'safe_command',
    'seed_effort',
]

#: Fault codes of the controller's ``fault`` state row.
FAULT_NONE = 0
FAULT_STATE_TIMEOUT = 1
FAULT_NONFINITE = 2
FAULT_IMPLAUSIBLE = 3
FAULT_LAW = 4
FAULT_REFERENCE = 5
FAULT_NAMES = {
    FAULT_NONE: 'ok',
    FAULT_STATE_TIMEOUT: 'joint_states timeout: commanding zero effort',
    FAULT_NONFINITE: 'non-finite torque from the law: commanded zero this tick',
    FAULT_IMPLAUSIBLE: ('implausible or suspended joint_states (conflicting sources): '
                        'commanding zero effort'),
    FAULT_LAW: 'law state non-finite or absurd: commanded zero this tick, law reset',
    FAULT_REFERENCE: 'implausible reference: holding the last plausible one',
}

#: A simulated state beyond these is taken as numerical divergence [rad], [rad/s].
DIVERGED_POSITION = 1e3
DIVERGED_VELOCITY = 1e4

TRIPPED = 'tripped'
RECOVERED = 'recovered'


class Watchdog:
    """Timeout on a stream of valid messages.

    States: ``waiting`` (nothing received yet: the stream has not started, nothing to
    watch), ``ok``, ``faulted``. :meth:`feed` is called for every valid message,
    :meth:`check` once per tick; both take the current time on the caller's clock.

    - ``ok -> faulted`` at the first check that finds the newest message older than
      ``timeout``; :meth:`check` returns ``'tripped'`` once. With ``late=True`` (the
      caller's own tick was late, so a message may be waiting unprocessed in its queue) the
      trip is deferred by one check, once.
    - ``faulted -> ok`` once messages have arrived again, without a gap longer than
      ``timeout``, for at least ``recovery_time``; :meth:`check` returns ``'recovered'``
      once. A single stray message does not end a fault unless ``recovery_time`` is 0.

    Parameters
    ----------
    timeout : float [s]
        > 0.
    recovery_time : float [s], optional
        >= 0; default 0 (the first new message ends the fault).
    """

    def __init__(self, timeout, recovery_time=0.0):
        self.timeout = timeout
        self.recovery_time = recovery_time
        self.state = 'waiting'
        self.trips = 0
        self.last_rx = None
        self.tripped_at = None
        self.detection_age = None   # age of the newest message when the last trip fired [s]
        self.last_fault_duration = None
        self.trip_deferred = False  # the last trip came one check late (a late tick)
        self.check_gap = None       # at the last trip: time since the last check in time [s]
        self._deferred = False
        self._last_ok = None        # the last check that found the newest message in time
        self._back_since = None     # first message after the trip, if the stream is back

    @property
    def faulted(self):
        """bool: in the faulted state."""
        return self.state == 'faulted'

    def feed(self, now):
        """A valid message arrived at ``now``."""
        if self.state == 'waiting':
            self.state = 'ok'
        elif self.state == 'faulted':
            if self._back_since is None or now - self.last_rx > self.timeout:
                self._back_since = now
        self.last_rx = now

    def age(self, now):
        """Age of the newest message [s], ``None`` before the first."""
        return None if self.last_rx is None else now - self.last_rx

    def check(self, now, late=False):
        """Advance the state machine at ``now``.

        Returns
        -------
        {None, 'tripped', 'recovered'}
            A transition, or ``None``.
        """
        if self.state == 'ok':
            age = now - self.last_rx
            if age <= self.timeout:
                self._deferred = False
                self._last_ok = now
                return None
            if late and not self._deferred:
                self._deferred = True
                return None
            self.trip_deferred, self._deferred = self._deferred, False
            # age <= timeout + check_gap: the trip comes at the first check after the
            # deadline (the second after a late one).
            self.check_gap = now - (self.last_rx if self._last_ok is None
                                    else max(self._last_ok, self.last_rx))
            self.state = 'faulted'
            self.trips += 1
            self.tripped_at = now
            self.detection_age = age
            self._back_since = None
            return TRIPPED
        if self.state == 'faulted' and self._back_since is not None:
            if now - self.last_rx > self.timeout:
                self._back_since = None     # the stream stopped again
            elif self.last_rx - self._back_since >= self.recovery_time:
                self.state = 'ok'
                self.last_fault_duration = now - self.tripped_at
                self._back_since = None
                return RECOVERED
        return None

    def trip_text(self, what, timeout_name):
        """The last trip, for a log line: ``no valid <what> for X ms (<timeout_name> T ms,
        checked G ms after the last check in time[, after a late tick])``.

        The wording both nodes log (``bench/fault_injection.py`` reads X from it).
        """
        late = ', after a late tick' if self.trip_deferred else ''
        return (f'no valid {what} for {self.detection_age * 1e3:.1f} ms ({timeout_name} '
                f'{self.timeout * 1e3:g} ms, checked {self.check_gap * 1e3:.1f} ms after the '
                f'last check in time{late})')


#: Default of how far a stamp may be ahead of the receiver's clock [s]: hosts synchronised
#: by NTP on one network agree within a few ms; a simulation-time driver is ahead of the
#: receiver's clock by at most one step.
STAMP_TOLERANCE_S = 0.05
#: Default length of a run of increasing stamps behind the last accepted one that is
#: taken up as the stream (3 samples: 3 ms at 1 kHz, well within state_timeout).
STAMP_RELOCK = 3


class StampOrder:
    """Stamps of a stream must increase and must not run ahead of the receiver's clock.

    - With a ``tolerance``, a stamp more than ``tolerance`` [s] ahead of ``now_ns`` (the
      receiver's clock, on the clock the stamps are on) is refused and not remembered
      (``ahead``): a message stamped in the future never locks out the stream.
    - A stamp not later than the last accepted one is refused (``not_later``), except the
      ``relock``-th of a run of refused stamps that increase among themselves: that run is
      the stream, behind an outlier that was accepted (a stamp ahead by less than the
      tolerance) or after a restart of the driver's clock, and it is accepted
      (``relocks``). A single stray stamp costs at most ``relock - 1`` samples.

    :meth:`forget` drops the memory of the last stamp (after a timeout: a restarted driver
    whose clock starts over, such as a simulation clock, is then accepted at once).

    Parameters
    ----------
    tolerance : float [s], optional
        None: no clock check (``now_ns`` is ignored).
    relock : int, optional
        >= 1; 1 accepts every stamp that is not ahead (no order check in effect).

    Attributes
    ----------
    last : int or None
        The last accepted stamp [ns].
    ahead, not_later, relocks : int
        Stamps refused for each reason, and runs taken up, since construction.
    reason : str or None
        Why the last refused stamp was refused.
    """

    def __init__(self, tolerance=None, relock=STAMP_RELOCK):
        if tolerance is not None and not (math.isfinite(tolerance) and tolerance >= 0.0):
            raise ValueError(f'stamp tolerance = {tolerance!r}: must be finite and >= 0 [s]')
        if isinstance(relock, bool) or not isinstance(relock, int) or relock < 1:
            raise ValueError(f'stamp relock = {relock!r}: must be an integer >= 1')
        self.tolerance_ns = None if tolerance is None else round(tolerance * 1e9)
        self.relock = relock
        self.last = None
        self.ahead = self.not_later = self.relocks = 0
        self.reason = None
        self._run_last = None
        self._run_len = 0

    def accept(self, stamp_ns, now_ns=None):
        """Whether ``stamp_ns`` is accepted; if so, it is the last stamp from now on
        (:meth:`admit`, then :meth:`commit`).

        Parameters
        ----------
        stamp_ns : int [ns]
        now_ns : int [ns], optional
            The receiver's clock, for the tolerance.
        """
        if not self.admit(stamp_ns, now_ns):
            return False
        self.commit(stamp_ns)
        return True

    def admit(self, stamp_ns, now_ns=None):
        """Whether ``stamp_ns`` passes the order and the tolerance, without remembering it.

        The caller :meth:`commit` s the stamp once the sample has passed its other checks
        too: a sample dropped later (implausible, from a second publisher) must not
        advance the order, or its stamp, fresher than the driver's, would lock the driver
        out. A refusal is counted here.
        """
        if (self.tolerance_ns is not None and now_ns is not None
                and stamp_ns - now_ns > self.tolerance_ns):
            self.ahead += 1
            self.reason = (f'{(stamp_ns - now_ns) * 1e-9:.6g} s ahead of the clock (tolerance '
                           f'{self.tolerance_ns * 1e-9:g} s)')
            return False
        if self.last is not None and stamp_ns <= self.last:
            if self._run_len and stamp_ns > self._run_last:
                self._run_len += 1
            else:
                self._run_len = 1
            self._run_last = stamp_ns
            if self._run_len < self.relock:
                self.not_later += 1
                self.reason = 'not later than the last accepted one'
                return False
        return True

    def commit(self, stamp_ns):
        """Remember ``stamp_ns`` (admitted by :meth:`admit`) as the last accepted stamp."""
        if self.last is not None and stamp_ns <= self.last:
            self.relocks += 1
        self._run_len = 0
        self.last = stamp_ns

    def forget(self):
        self.last = None
        self._run_len = 0


def seed_effort(effort, effort_limit, holding_max=None):
    """The torque to start the law's TDE history from, or zero and why.

    The effort a driver reports at take-over is the torque it applies: a holding torque
    against gravity, which makes the start bumpless (:meth:`reset` of the laws). An effort
    at or beyond the effort limit, or above the largest holding torque of the arm, is not
    one (a drive at its limit is not holding an arm at rest; 1000 for 40 N m is wrong
    units): seeding with it would command that torque at once. Then every joint starts
    from zero.

    Parameters
    ----------
    effort : (n,) array_like [N m] or None
        The reported effort; None or empty if the driver reports none.
    effort_limit : (n,) array_like [N m]
    holding_max : (n,) array_like [N m], optional
        The largest torque the arm needs to hold itself still in any pose with its
        heaviest payload (``inf`` or None: no such bound).

    Returns
    -------
    tau0 : (n,) ndarray [N m]
        ``effort``, or zeros.
    reason : str or None
        Why the seed is zero (a sentence for the log), None if ``effort`` is the seed.
    """
    limit = np.asarray(effort_limit, dtype=float)
    zero = np.zeros_like(limit)
    if effort is None or len(effort) == 0:
        return zero, 'the driver reports no effort: TDE starts from zero torque'
    tau = np.asarray(effort, dtype=float)
    if tau.shape != limit.shape:
        return zero, (f'the reported effort has {tau.size} values for {limit.size} joints: '
                      'TDE starts from zero torque')
    if not np.all(np.isfinite(tau)):
        return zero, (f'the reported effort {tau.tolist()!r} is not finite: TDE starts '
                      'from zero torque')
    over = np.abs(tau) >= limit
    if over.any():
        return zero, (f'the reported effort {tau.tolist()!r} N m is at or beyond '
                      f'effort_limit {limit.tolist()!r} (wrong units, or a drive at its '
                      'limit): TDE starts from zero torque')
    if holding_max is not None:
        hold = np.asarray(holding_max, dtype=float)
        if np.any(np.abs(tau) > hold):
            return zero, (f'the reported effort {tau.tolist()!r} N m is above the largest '
                          f'holding torque {hold.tolist()!r}: not a torque that holds the '
                          'arm still; TDE starts from zero torque')
    return tau.copy(), None


def limit_rate(tau, previous, max_step):
    """Bound the change of effort per tick.

    Parameters
    ----------
    tau, previous : (n,) ndarray [N m]
        Proposed effort and the effort applied at the previous tick.
    max_step : (n,) ndarray [N m]
        ``effort_rate_limit * dt`` per joint; ``inf`` where the limit is off.

    Returns
    -------
    tau : (n,) ndarray
        ``clip(tau, previous - max_step, previous + max_step)``.
    limited : (n,) bool ndarray
        Joints whose effort was changed.
    """
    out = np.clip(tau, previous - max_step, previous + max_step)
    return out, out != tau


def position_limited(tau, q, dq, lower, upper):
    """The ros2_control ``joint_limits`` effort rule at position limits.

    At or beyond ``lower`` with ``dq <= 0``, negative effort (pushing further out) is
    clamped to 0; at or beyond ``upper`` with ``dq >= 0``, positive effort is clamped to 0.
    Effort back towards the range is always allowed, and so is any effort while the joint is
    already moving back in.

    Parameters
    ----------
    tau, q, dq, lower, upper : (n,) ndarray
        Effort [N m], position [rad], velocity [rad/s] (0 if unknown), limits [rad] (``-inf``
        / ``inf`` for none).

    Returns
    -------
    tau : (n,) ndarray
    limited : (n,) bool ndarray
        Joints whose effort was changed.
    """
    low = (q <= lower) & (dq <= 0.0) & (tau < 0.0)
    high = (q >= upper) & (dq >= 0.0) & (tau > 0.0)
    limited = low | high
    if not limited.any():
        return tau, limited
    return np.where(limited, 0.0, tau), limited


def safe_command(tau, limit):
    """Finite and within ``+-limit``: the last line before the motor.

    Returns
    -------
    tau : (n,) ndarray
        Zero if any entry was not finite, else clipped.
    nonfinite : bool
    """
    tau = np.asarray(tau, dtype=float)
    if not np.all(np.isfinite(tau)):
        return np.zeros_like(tau), True
    return np.clip(tau, -limit, limit), False


@njit(cache=True)
def _limit_command(tau, previous, max_step, q, dq, lower, upper, limit, out, flags):
    n = tau.shape[0]
    finite = True
    for j in range(n):
        t = tau[j]
        lo = previous[j] - max_step[j]
        hi = previous[j] + max_step[j]
        u = min(max(t, lo), hi)  # np.clip(tau, previous - step, previous + step)
        flags[j] = 1.0 if u != t else 0.0
        if (q[j] <= lower[j] and dq[j] <= 0.0 and u < 0.0) or \
                (q[j] >= upper[j] and dq[j] >= 0.0 and u > 0.0):
            u = 0.0
            flags[j] += 2.0
        out[j] = u
        if not math.isfinite(u):
            finite = False
    for j in range(n):
        out[j] = min(max(out[j], -limit[j]), limit[j]) if finite else 0.0
    return finite


def limit_command(tau, previous, max_step, q, dq, lower, upper, limit, out, flags):
    """Rate limit, position limits and the final check of one tick, compiled.

    The same result as :func:`limit_rate`, then :func:`position_limited`, then
    :func:`safe_command`, without their dozen small numpy calls (about 29 us per tick
    for 2 joints, against 1 us here; ``test/test_safety.py`` checks the two agree).

    Parameters
    ----------
    tau, previous, max_step : (n,) ndarray [N m]
        The law's effort, the effort applied at the previous tick, and the per-tick step
        bound (``inf`` where the rate limit is off).
    q, dq, lower, upper : (n,) ndarray [rad, rad/s, rad, rad]
        Position, velocity (0 if unknown) and limits (``-inf`` / ``inf`` for none).
    limit : (n,) ndarray [N m]
        ``effort_limit``.
    out : (n,) ndarray, written
        The effort to apply: finite and within ``+-limit``; zero for every joint if any
        entry came out non-finite.
    flags : (n,) ndarray, written
        Per joint 1 (the rate limit changed it) + 2 (a position limit zeroed it).

    Returns
    -------
    bool
        False if the effort was not finite (``out`` is then zero).
    """
    return _limit_command(tau, previous, max_step, q, dq, lower, upper, limit, out, flags)


#: Default ``effort_rate_limit`` [N m/s]: the largest change of the command from one tick
#: to the next over the trial matrix (every run, both laws, paper and tuned gains, offline)
#: is 2009 N m/s (Controller 2, joint 2); 5x that never acts there, and still bounds a
#: command that a bad sample or a late tick would make jump.
DEFAULT_EFFORT_RATE_LIMIT = 10_000.0

#: Default ``fault_hold_time`` [s].
DEFAULT_FAULT_HOLD_TIME = 0.2

#: The controller's safety parameters (live), in the package's parameter schema.
SAFETY_PARAMS = (
    ParamSpec('state_timeout', SCALAR, 's',
              'No valid joint_states for this long: a fault (the last healthy command for '
              'fault_hold_time, then zero effort), reported, the law restarted on recovery '
              '(steady clock; simulation time with use_sim_time). At most 10 s: a watchdog '
              'that waits longer is off.',
              default=0.01, upper=10.0, rule='>= 2/rate_hz'),
    ParamSpec('fault_hold_time', SCALAR, 's',
              'During a fault (joint_states missing or implausible, the law faulted) the '
              'last healthy command is sent for this long, then zero effort: a drive holds '
              'its last command anyway, and zeros against gravity drop the arm at once. '
              '0 = zero effort at once.', default=DEFAULT_FAULT_HOLD_TIME, lower=0.0,
              upper=1.0,
              note='not in the paper: the longest gap of a loaded machine measured here '
              '(docs/safety.md, "Faults and restarts"), with margin'),
    ParamSpec('resume_max_fault', SCALAR, 's',
              'A fault at most this long resumes the setpoint in force (hold target, '
              'trajectory) if the arm is within resume_max_error of it; a longer one holds '
              'where the arm is. The law always restarts from the last healthy command.',
              default=1.0, lower=0.0, upper=60.0),
    ParamSpec('resume_max_error', SCALAR, 'rad',
              'Largest |qd - q| on any joint at which a fault of at most resume_max_fault '
              'resumes the setpoint in force; farther, the arm is held where it is.',
              default=0.05, lower=0.0, upper=math.pi),
    ParamSpec('effort_rate_limit', PER_JOINT, 'N m/s',
              'Largest change of the commanded effort per second, applied after the law; '
              '0 = off. Zero commands of a fault are not ramped.', lower=0.0,
              default=DEFAULT_EFFORT_RATE_LIMIT,
              note='not in the paper: 5x the largest step of the trial matrix (2009 N m/s, '
              'paper and tuned gains of both laws), so it never acts there; +-40 N m to '
              'the other sign takes 8 ms'),
    ParamSpec('position_limits_lower', PER_JOINT, 'rad',
              'Lower joint limit: at or below it (and not moving back), negative effort is '
              'set to 0 (ros2_control joint_limits rule); -inf = none.', default=-math.inf,
              finite=False, rule='< position_limits_upper'),
    ParamSpec('position_limits_upper', PER_JOINT, 'rad',
              'Upper joint limit: at or above it (and not moving back), positive effort is '
              'set to 0; inf = none.', default=math.inf, finite=False,
              rule='> position_limits_lower'),
)
SAFETY_PARAM_NAMES = tuple(p.name for p in SAFETY_PARAMS)
_SAFETY_BY_NAME = by_name(SAFETY_PARAMS)


@dataclass(frozen=True)
class SafetyValues:
    """Validated safety parameters (see :func:`check_safety_values`)."""

    state_timeout: float
    effort_rate_limit: np.ndarray
    position_lower: np.ndarray
    position_upper: np.ndarray
    fault_hold_time: float = DEFAULT_FAULT_HOLD_TIME
    resume_max_fault: float = 1.0
    resume_max_error: float = 0.05

    def max_step(self, dt):
        """Per-tick effort step bound, ``inf`` where the rate limit is off."""
        r = self.effort_rate_limit
        return np.where(r > 0.0, r * dt, np.inf)


def check_safety_values(values, n_joints, dt):
    """Validate the safety parameters as a whole.

    Parameters
    ----------
    values : mapping
        Holds every name of :data:`SAFETY_PARAMS` (plain Python values).
    n_joints : int
    dt : float [s]
        Nominal control period.

    Returns
    -------
    SafetyValues

    Raises
    ------
    ValueError
        Naming the parameter, its value and the rule.
    """
    spec = _SAFETY_BY_NAME
    timeout = spec['state_timeout'].parse(values['state_timeout'])
    if timeout < 2.0 * dt:
        raise ValueError(f"parameter 'state_timeout' = {timeout!r} is out of range: must be "
                         f'finite and >= 2 control periods ({2.0 * dt:g} s) [s]')
    # Writeable copies: the compiled limits kernel is compiled for writeable arrays.
    rate, lower, upper = (np.array(spec[name].parse(values[name], n_joints)) for name in (
        'effort_rate_limit', 'position_limits_lower', 'position_limits_upper'))
    if not np.all(lower < upper):
        raise ValueError(f"parameter 'position_limits_lower' = {lower.tolist()!r} is out of "
                         'range: must satisfy position_limits_lower < position_limits_upper '
                         f'per joint (position_limits_upper = {upper.tolist()!r}) [rad]')
    return SafetyValues(timeout, rate, lower, upper,
                        *(spec[name].parse(values[name]) for name in (
                            'fault_hold_time', 'resume_max_fault', 'resume_max_error')))


def divergence(q, dq, position_bound=DIVERGED_POSITION, velocity_bound=DIVERGED_VELOCITY):
    """Why a simulated state has diverged, or ``None`` if it is sane.

    Parameters
    ----------
    q, dq : array_like
        Positions [rad] and velocities [rad/s] (any state vector may be passed as ``q``).

    Returns
    -------
    str or None
    """
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return f'non-finite state: q = {q.tolist()!r}, dq = {dq.tolist()!r}'
    if np.any(np.abs(q) > position_bound):
        return f'|q| > {position_bound:g} rad: q = {q.tolist()!r}'
    if np.any(np.abs(dq) > velocity_bound):
        return f'|dq| > {velocity_bound:g} rad/s: dq = {dq.tolist()!r}'
    return None
