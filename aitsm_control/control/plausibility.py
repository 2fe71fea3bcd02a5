"""Plausibility of samples and reference points before they reach the law (ROS-free).

A finite number is not yet a measurement. :class:`PlausibilityChecker` refuses the finite
but impossible ones that :mod:`.joint_state_check` lets through:

- **Envelope**: every position within ``[position_min, position_max]`` per joint. The
  default envelope is two turns either way (:data:`DEFAULT_ENVELOPE_RAD`): a cable-driven
  joint winds its cables long before that. ``-inf`` / ``inf`` turn a side off (a
  continuous joint).
- **Jump**: between the last accepted point and this one, no joint moves further than
  ``max_velocity * dt + encoder_step``, with ``dt`` the time between their stamps. The
  encoder step is there because a quantized position jumps by a count at any speed; the
  allowance grows with ``dt``, so a joint that moved while samples were dropped is still
  accepted once it is back. A point that fits that allowance but also continues two or more
  points dropped since the last accepted one, and is nearer to them, is dropped with them:
  it is their source speaking (a second publisher whose samples starved the driver's for a few
  milliseconds), not the arm.
- For reference points also ``|dqd| <= max_velocity`` and ``|ddqd| <= max_acceleration``.
  A reference is usually checked without the jump rule (``jumps=False``): a new set-point
  is a command, not a measurement, and may step.

An implausible point is dropped and counted; ``implausible_limit`` in a row are a fault
(``faulted``; :meth:`PlausibilityChecker.check` reports ``'faulted'`` once). The fault ends
after ``recovery_points`` plausible points in a row (``'recovered'`` once). One bad point
never locks out the real source: while points are being dropped, the checker follows the
chain of dropped points that are plausible among themselves (within the envelope, each a
plausible jump from the one before). When the source that gave the accepted point has
been silent for ``implausible_limit`` points (a fault) and such a chain is
``recovery_points`` long and spans ``reacquire_time`` (50 ms) with no accepted point in
it, it becomes the new reference of the jump check: a bogus first sample, or an arm that
really moved while its driver's samples were held back, is re-acquired instead of
faulting forever. Two sources that disagree (a second publisher with other positions)
never form a chain for long: every accepted point of the one breaks the other's, and the
fault stays.

- **Breaks**: two sources interleaved on one topic also break the stream itself: a point
  that jumps from the point received just before it (whatever became of that one) is a
  break. A real driver's stream never breaks; a single bogus point (or a short burst of
  them) breaks it twice, in and out. ``2 * implausible_limit`` breaks within
  :data:`BREAK_WINDOW_S` are a fault too (``'conflicting sources'``), even when the
  second source's points are the ones accepted (a second publisher at a higher rate, whose
  jumps fit the allowance of a driver held back for a few milliseconds). The fault then
  ends only once no point has broken the stream for :data:`BREAK_WINDOW_S`, after
  ``recovery_points`` plausible points in a row (or a chain taken up).

One check is a few comparisons per joint in one compiled call (about 1 us), cheap enough
for every message of a 1 kHz driver.

>>> import numpy as np
>>> check = PlausibilityChecker(PlausibilityLimits.default(1))
>>> check.check(np.array([0.1]), 0.000) is None
True
>>> check.check(np.array([1e6]), 0.001)
'joint1 q = 1e+06 rad outside [-12.57, 12.57]'
>>> check.check(np.array([0.2]), 0.002)     # 0.1 rad in 2 ms: 50 rad/s
'joint1 jumped 0.1 rad in 2 ms (max_velocity 20 rad/s and encoder_step allow 0.0408 rad)'
>>> check.dropped, check.consecutive, check.faulted
(2, 2, False)
"""

import collections
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from aitsm_control.core.schema import INTEGER, PER_JOINT, ParamSpec

__all__ = [
    'BREAK_WINDOW_S',
    'DEFAULT_ENCODER_STEP_RAD',
    'DEFAULT_ENVELOPE_RAD',
    'DEFAULT_IMPLAUSIBLE_LIMIT',
    'DEFAULT_MAX_ACCELERATION',
    'DEFAULT_MAX_VELOCITY',
    'DEFAULT_REACQUIRE_TIME_S',
    'DEFAULT_RECOVERY_POINTS',
    'ENVELOPE_MARGIN_RAD',
    'FAULTED',
    'PLAUSIBILITY_PARAMS',
    'RECOVERED',
    'PlausibilityChecker',
    'PlausibilityLimits',
    'envelope',
    'limits_from',
]

#: Default envelope [rad]: two turns either way of zero.
DEFAULT_ENVELOPE_RAD = 4.0 * math.pi
#: Default bound of a joint's speed [rad/s]: a motor at 6000 rpm through a 33:1 reduction
#: (the paper's arm: 10 x 3.3) turns its joint at 19 rad/s; the paper's references need
#: at most 0.16 rad/s, and an arm falling with zero torque stays below 20.
DEFAULT_MAX_VELOCITY = 20.0
#: Default bound of a reference acceleration [rad/s^2]: m_bar x 1000 = 12 N m of
#: feed-forward with the paper's m_bar; the paper's references need 0.05.
DEFAULT_MAX_ACCELERATION = 1000.0
#: Default encoder step [rad]: one count of the paper's 0.045 deg encoder.
DEFAULT_ENCODER_STEP_RAD = math.radians(0.045)
#: Default number of implausible points in a row that is a fault (5 ms at 1 kHz, half the
#: default state_timeout).
DEFAULT_IMPLAUSIBLE_LIMIT = 5
#: Default number of plausible points in a row that ends a fault (10 ms at 1 kHz).
DEFAULT_RECOVERY_POINTS = 10
#: Default time a chain of dropped points must span, with no accepted point in it, before
#: it is taken up as the source [s]. A second publisher whose samples overwrite the
#: driver's in a keep-last-1 queue starves the driver for a few samples at a time, not for
#: 50 ms; a driver whose first sample was bogus is taken up 50 ms later.
DEFAULT_REACQUIRE_TIME_S = 0.05

#: Window over which breaks of the stream are counted [s].
BREAK_WINDOW_S = 0.1

FAULTED = 'faulted'
RECOVERED = 'recovered'

#: Margin of the envelope beyond a finite joint limit [rad]: a sample just past a soft limit
#: is an arm that overshot, not a broken driver.
ENVELOPE_MARGIN_RAD = 0.1

#: Default ``max_velocity`` of the controller node [rad/s]. Measured: with 20 rad/s a
#: 22 rad/s transient of the simulated arm's joint 2 on a loaded machine was dropped as
#: implausible, and the zero effort of the fault made it worse; 100 rad/s still refuses a
#: sample that jumps 0.1 rad in a millisecond.
NODE_MAX_VELOCITY = 100.0

#: The controller's plausibility parameters (read-only), from which :func:`limits_from`
#: builds the limits.
PLAUSIBILITY_PARAMS = (
    ParamSpec('max_velocity', PER_JOINT, 'rad/s', 'Plausibility: no joint moves faster '
              'between two samples (plus encoder_step); a faster jump, or a reference '
              'velocity above it, is dropped and counted. The envelope is the joint limits '
              f'widened by {ENVELOPE_MARGIN_RAD:g} rad, or +-4 pi rad where a limit is unset.',
              default=NODE_MAX_VELOCITY, lower=0.0, lower_open=True, upper=1000.0,
              read_only=True, note='not in the paper: 5x what a 6000 rpm motor through 33:1 '
              'gives (19 rad/s), so that a violent transient of a real arm is never taken '
              'for a broken driver'),
    ParamSpec('encoder_step', PER_JOINT, 'rad', 'Plausibility: one encoder count, added to '
              'the jump a sample may make.', default=DEFAULT_ENCODER_STEP_RAD, lower=0.0,
              upper=0.1, read_only=True, note="the paper's 0.045 deg encoder"),
    ParamSpec('implausible_limit', INTEGER, '-', 'Plausibility: this many implausible samples '
              'in a row are a fault (the last healthy command for fault_hold_time, then '
              'zero effort, until plausible samples are back).',
              default=DEFAULT_IMPLAUSIBLE_LIMIT, lower=1.0, upper=1000.0, read_only=True),
)


def envelope(position_lower, position_upper, margin=0.0):
    """The positions a joint may have: its limits widened by ``margin``, or
    +-:data:`DEFAULT_ENVELOPE_RAD` where a limit is unset.

    Parameters
    ----------
    position_lower, position_upper : (n,) array_like [rad]
        The joint limits (``-inf`` / ``inf`` where unset).
    margin : float [rad], optional
        Added outside each finite limit (0: the limits themselves).

    Returns
    -------
    (lo, hi) : two (n,) ndarray [rad]
    """
    lower = np.asarray(position_lower, dtype=np.float64)
    upper = np.asarray(position_upper, dtype=np.float64)
    return (np.where(np.isfinite(lower), lower - margin, -DEFAULT_ENVELOPE_RAD),
            np.where(np.isfinite(upper), upper + margin, DEFAULT_ENVELOPE_RAD))


def limits_from(values, position_lower, position_upper):
    """The :class:`PlausibilityLimits` of the controller's parameters.

    Parameters
    ----------
    values : mapping
        Parsed :data:`PLAUSIBILITY_PARAMS` values.
    position_lower, position_upper : (n,) ndarray [rad]
        The joint limits (``-inf`` / ``inf`` where unset).
    """
    lo, hi = envelope(position_lower, position_upper, ENVELOPE_MARGIN_RAD)
    n = lo.shape[0]
    return PlausibilityLimits.default(
        n, position_min=lo, position_max=hi,
        max_velocity=np.asarray(values['max_velocity'], float),
        encoder_step=np.asarray(values['encoder_step'], float),
        implausible_limit=int(values['implausible_limit']))

# Codes of the compiled check, per point.
_OK, _OUTSIDE, _JUMP, _VELOCITY, _ACCELERATION = range(5)


@dataclass(frozen=True)
class PlausibilityLimits:
    """The rules of :class:`PlausibilityChecker`, per joint.

    Parameters
    ----------
    position_min, position_max : (n,) ndarray [rad]
        Envelope; ``-inf`` / ``inf`` for no bound on that side. ``position_min <
        position_max``.
    max_velocity : (n,) ndarray [rad/s]
        > 0, finite.
    encoder_step : (n,) ndarray [rad]
        >= 0, finite: allowed on top of ``max_velocity * dt``.
    max_acceleration : (n,) ndarray [rad/s^2]
        > 0, finite; applies to reference points only.
    implausible_limit : int
        >= 1: implausible points in a row that are a fault.
    recovery_points : int
        >= 1: plausible points in a row that end a fault or re-acquire a source.
    reacquire_time : float [s]
        >= 0, finite: the time a chain must span, with no accepted point in it, to be
        re-acquired as the source.
    """

    position_min: np.ndarray
    position_max: np.ndarray
    max_velocity: np.ndarray
    encoder_step: np.ndarray
    max_acceleration: np.ndarray
    implausible_limit: int = DEFAULT_IMPLAUSIBLE_LIMIT
    recovery_points: int = DEFAULT_RECOVERY_POINTS
    reacquire_time: float = DEFAULT_REACQUIRE_TIME_S

    def __post_init__(self):
        n = None
        for name in ('position_min', 'position_max', 'max_velocity', 'encoder_step',
                     'max_acceleration'):
            x = np.array(getattr(self, name), dtype=np.float64)
            if x.ndim != 1 or (n is not None and x.shape[0] != n):
                raise ValueError(f'plausibility limit {name!r} = {x.tolist()!r}: expected '
                                 f'one value per joint{"" if n is None else f" ({n})"}')
            n = x.shape[0]
            if np.any(np.isnan(x)):
                raise ValueError(f'plausibility limit {name!r} = {x.tolist()!r}: NaN is not '
                                 'a limit')
            if name not in ('position_min', 'position_max') and not np.all(np.isfinite(x)):
                raise ValueError(f'plausibility limit {name!r} = {x.tolist()!r}: must be '
                                 'finite')
            x.setflags(write=False)
            object.__setattr__(self, name, x)
        if not np.all(self.position_min < self.position_max):
            raise ValueError(f"plausibility limit 'position_min' = "
                             f'{self.position_min.tolist()!r} must be below position_max = '
                             f'{self.position_max.tolist()!r} per joint')
        for name in ('max_velocity', 'max_acceleration'):
            if np.any(getattr(self, name) <= 0.0):
                raise ValueError(f'plausibility limit {name!r} = '
                                 f'{getattr(self, name).tolist()!r}: must be > 0')
        if np.any(self.encoder_step < 0.0):
            raise ValueError(f"plausibility limit 'encoder_step' = "
                             f'{self.encoder_step.tolist()!r}: must be >= 0')
        for name in ('implausible_limit', 'recovery_points'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f'plausibility limit {name!r} = {v!r}: must be an integer '
                                 '>= 1')
            object.__setattr__(self, name, int(v))
        t = self.reacquire_time
        if (isinstance(t, bool) or not isinstance(t, (int, float, np.floating))
                or not math.isfinite(t) or t < 0.0):
            raise ValueError(f"plausibility limit 'reacquire_time' = {t!r}: must be finite "
                             'and >= 0 [s]')
        object.__setattr__(self, 'reacquire_time', float(t))

    @classmethod
    def default(cls, n_joints, **overrides):
        """The default limits for ``n_joints`` joints, with some replaced.

        Per-joint values in ``overrides`` may be one number (every joint) or a list.
        """
        values = {
            'position_min': -DEFAULT_ENVELOPE_RAD, 'position_max': DEFAULT_ENVELOPE_RAD,
            'max_velocity': DEFAULT_MAX_VELOCITY, 'encoder_step': DEFAULT_ENCODER_STEP_RAD,
            'max_acceleration': DEFAULT_MAX_ACCELERATION,
        }
        values.update(overrides)
        for name in ('position_min', 'position_max', 'max_velocity', 'encoder_step',
                     'max_acceleration'):
            v = values[name]
            values[name] = np.full(n_joints, float(v)) if np.ndim(v) == 0 else v
        return cls(**values)

    @property
    def n_joints(self):
        return self.max_velocity.shape[0]


@njit(cache=True)
def _check(q, dt, q_ref, has_ref, lo, hi, vmax, step, dq, ddq, amax, codes):
    """Per joint: _OK, or the first rule the point breaks; returns the worst code."""
    worst = _OK
    for j in range(q.shape[0]):
        c = _OK
        if not (lo[j] <= q[j] <= hi[j]):
            c = _OUTSIDE
        elif has_ref and abs(q[j] - q_ref[j]) > vmax[j] * dt + step[j]:
            c = _JUMP
        elif dq.shape[0] and abs(dq[j]) > vmax[j]:
            c = _VELOCITY
        elif ddq.shape[0] and abs(ddq[j]) > amax[j]:
            c = _ACCELERATION
        codes[j] = c
        if c > worst:
            worst = c
    return worst


_NONE = np.zeros(0)


class PlausibilityChecker:
    """Drop implausible points of one stream (a driver's samples, or a reference).

    Parameters
    ----------
    limits : PlausibilityLimits
    joint_names : sequence of str, optional
        For the messages (default ``joint1``, ``joint2``, ...).
    jumps : bool, optional
        Apply the jump rule (default True; False for a reference that may step).

    Attributes
    ----------
    state : {'waiting', 'ok', 'faulted'}
        ``waiting`` until the first accepted point.
    dropped, faults, recoveries, reacquired, breaks : int
        Points dropped, faults, ends of faults, times a new source was taken up, and
        breaks of the stream (a point that jumps from the one received before it), since
        construction.
    consecutive : int
        Points dropped in a row now.
    last_event : {None, 'faulted', 'recovered'}
        What the last :meth:`check` changed.
    last_reason : str or None
        Why the last dropped point was dropped.
    fault_reason : str or None
        Why the last fault began (the reason of the point that made it).
    """

    def __init__(self, limits, joint_names=None, jumps=True):
        self.limits = limits
        self.jumps = bool(jumps)
        n = limits.n_joints
        self.joint_names = (tuple(joint_names) if joint_names is not None
                            else tuple(f'joint{i + 1}' for i in range(n)))
        if len(self.joint_names) != n:
            raise ValueError(f'{len(self.joint_names)} joint names for {n} joints')
        self._codes = np.zeros(n, dtype=np.int64)
        self._chain_codes = np.zeros(n, dtype=np.int64)
        self._break_codes = np.zeros(n, dtype=np.int64)
        self._break_times = collections.deque()
        self.dropped = self.faults = self.recoveries = self.reacquired = self.breaks = 0
        self.last_event = None
        self.last_reason = self.fault_reason = None
        self.forget()

    @property
    def faulted(self):
        """bool: ``implausible_limit`` points in a row were dropped and no
        ``recovery_points`` plausible ones have come since."""
        return self.state == 'faulted'

    def forget(self):
        """Forget the last accepted point (after a restart of the source): the next point
        is only checked against the envelope. A fault stays until it has recovered."""
        self.state = 'faulted' if getattr(self, 'state', None) == 'faulted' else 'waiting'
        self._q = np.zeros(self.limits.n_joints)
        self._t = 0.0
        self._has_ref = False
        self.consecutive = 0
        self._good_run = 0
        self._chain_q = np.zeros(self.limits.n_joints)
        self._chain_t = self._chain_t0 = 0.0
        self._chain_len = 0
        self._seen_q = np.zeros(self.limits.n_joints)   # the point received last
        self._seen_t = 0.0
        self._has_seen = False
        self._break_times.clear()
        self._conflict = False   # breaks made a fault: no recovery until they stop

    def __call__(self, q, stamp_ns):
        """``check(q, stamp_ns * 1e-9)``: the form of a sample check of the control loop."""
        return self.check(q, stamp_ns * 1e-9)

    def check(self, q, t, dqd=None, ddqd=None):
        """Check one point; remember it if it is plausible.

        Parameters
        ----------
        q : (n,) ndarray [rad]
            Finite positions (a sample, or a reference ``qd``).
        t : float [s]
            Its time (the message stamp, or the reference time).
        dqd, ddqd : (n,) ndarray [rad/s, rad/s^2], optional
            A reference point's velocity and acceleration.

        Returns
        -------
        str or None
            Why the point is implausible (every joint that breaks a rule), or None if it is
            plausible. A plausible point during a fault is remembered but the fault holds
            until ``recovery_points`` of them in a row: read :attr:`faulted`.
        """
        lim = self.limits
        self.last_event = None
        q = np.asarray(q, dtype=np.float64)
        dq = _NONE if dqd is None else np.asarray(dqd, dtype=np.float64)
        ddq = _NONE if ddqd is None else np.asarray(ddqd, dtype=np.float64)
        dt = max(t - self._t, 0.0)
        worst = _check(q, dt, self._q, self._has_ref and self.jumps, lim.position_min,
                       lim.position_max,
                       lim.max_velocity, lim.encoder_step, dq, ddq,
                       lim.max_acceleration, self._codes)
        ambiguous = (worst == _OK and self.jumps and self._chain_len >= 2
                     and self._continues_chain(q, t))
        if ambiguous:
            worst = _JUMP
        broke = self.jumps and self._break(q, t)
        if self._conflict and t - self._break_times[-1] >= BREAK_WINDOW_S:
            self._conflict = False   # no break for BREAK_WINDOW_S: one source again
        if worst == _OK:
            self._accept(q, t, broke)
            return None
        reason = (self._reason(q, dt, dq, ddq) if not ambiguous else
                  f'the point continues the {self._chain_len} dropped before it, not the '
                  f'last accepted one ({dt * 1e3:.4g} ms ago): a second source')
        self.dropped += 1
        self.consecutive += 1
        self.last_reason = reason
        self._good_run = 0
        if self.consecutive >= lim.implausible_limit and self.state != 'faulted':
            self._fault(reason)
        if worst == _JUMP:
            if self._follow_chain(q, t, dq, ddq):
                return None
        else:
            self._chain_len = 0
        return reason

    def _continues_chain(self, q, t):
        """Whether ``q``, plausible from the last accepted point, is a plausible jump from
        the (two or more) points dropped since too, and nearer to them: then it is their source
        speaking (a second publisher whose point fits the allowance grown while it
        starved the driver), and it is dropped with them."""
        lim = self.limits
        if _check(q, max(t - self._chain_t, 0.0), self._chain_q, True, lim.position_min,
                  lim.position_max, lim.max_velocity, lim.encoder_step, _NONE, _NONE,
                  lim.max_acceleration, self._chain_codes) != _OK:
            return False
        return float(np.max(np.abs(q - self._chain_q))) < float(np.max(np.abs(q - self._q)))

    def observe(self, q, t):
        """A point refused before :meth:`check` (its stamp not later than the last accepted
        one) still counts for the breaks of the stream: a second source whose points won
        the stamp order must not hide the driver's, which then arrive as not later.

        Parameters
        ----------
        q : (n,) ndarray [rad]
        t : float [s]
        """
        if self.jumps and self._break(np.asarray(q, dtype=np.float64), t) and self.faulted:
            self._good_run = 0

    def _fault(self, reason):
        self.fault_reason = reason
        self.state = 'faulted'
        self.faults += 1
        self.last_event = FAULTED

    def _break(self, q, t):
        """Whether ``q`` jumps from the point received before it; enough breaks within
        BREAK_WINDOW_S are a fault (two sources on one stream). A point with a joint
        outside the envelope is not a break and is not remembered as the point received."""
        lim = self.limits
        codes = self._break_codes
        broke = _check(q, max(t - self._seen_t, 0.0), self._seen_q, self._has_seen,
                       lim.position_min, lim.position_max, lim.max_velocity, lim.encoder_step,
                       _NONE, _NONE, lim.max_acceleration, codes) == _JUMP
        if _OUTSIDE in codes.tolist():   # tolist: cheaper than numpy on a few joints
            return False
        self._seen_q[:] = q
        self._seen_t = t
        self._has_seen = True
        if not broke:
            return False
        self.breaks += 1
        times = self._break_times
        times.append(t)
        while times and times[0] < t - BREAK_WINDOW_S:
            times.popleft()
        if len(times) >= 2 * lim.implausible_limit:
            self._good_run = 0
            self._conflict = True
            if self.state != 'faulted':
                self._fault(f'conflicting sources: {len(times)} points jumped from the point '
                            f'before them within {BREAK_WINDOW_S:g} s')
        return True

    def _accept(self, q, t, broke=False):
        self._q[:] = q
        self._t = t
        self._has_ref = True
        self.consecutive = 0
        self._chain_len = 0
        if self.state == 'waiting':
            self.state = 'ok'
        elif self.state == 'faulted' and (broke or self._conflict):
            self._good_run = 0
        elif self.state == 'faulted':
            self._good_run += 1
            if self._good_run >= self.limits.recovery_points:
                self.state = 'ok'
                self._good_run = 0
                self.recoveries += 1
                self.last_event = RECOVERED

    def _follow_chain(self, q, t, dq, ddq):
        """A point inside the envelope that jumps from the accepted one: extend the chain
        of such points, and take it up once the old source has been silent long enough."""
        lim = self.limits
        codes = self._chain_codes
        chained = self._chain_len > 0 and _check(
            q, max(t - self._chain_t, 0.0), self._chain_q, True, lim.position_min,
            lim.position_max, lim.max_velocity, lim.encoder_step, dq, ddq,
            lim.max_acceleration, codes) == _OK
        self._chain_len = self._chain_len + 1 if chained else 1
        if not chained:
            self._chain_t0 = t
        self._chain_q[:] = q
        self._chain_t = t
        if (self.state == 'faulted' and not self._conflict
                and self._chain_len >= lim.recovery_points
                and t - self._chain_t0 >= lim.reacquire_time):
            # The old source has been silent long enough for a fault, and the chain is
            # recovery_points long and spans reacquire_time with no accepted point (each
            # one resets the chain): it is the source now.
            self.reacquired += 1
            self.recoveries += 1
            self.last_event = RECOVERED
            self._q[:] = q
            self._t = t
            self.consecutive = 0
            self._chain_len = 0
            self.state = 'ok'
            return True
        return False

    def _reason(self, q, dt, dq, ddq):
        lim, parts = self.limits, []
        for j, code in enumerate(self._codes.tolist()):
            name = self.joint_names[j]
            if code == _OUTSIDE:
                parts.append(f'{name} q = {q[j]:.4g} rad outside '
                             f'[{lim.position_min[j]:.4g}, {lim.position_max[j]:.4g}]')
            elif code == _JUMP:
                allow = lim.max_velocity[j] * dt + lim.encoder_step[j]
                parts.append(f'{name} jumped {abs(q[j] - self._q[j]):.4g} rad in '
                             f'{dt * 1e3:.4g} ms (max_velocity {lim.max_velocity[j]:g} rad/s '
                             f'and encoder_step allow {allow:.3g} rad)')
            elif code == _VELOCITY:
                parts.append(f'{name} velocity {dq[j]:g} rad/s beyond max_velocity '
                             f'{lim.max_velocity[j]:g}')
            elif code == _ACCELERATION:
                parts.append(f'{name} acceleration {ddq[j]:g} rad/s^2 beyond '
                             f'max_acceleration {lim.max_acceleration[j]:g}')
        return '; '.join(parts)
