"""At most one log line of a kind per period, ROS-free.

A loop that can fail on every tick (a driver sending garbage at 1 kHz) must not write a
thousand lines a second. :class:`Throttle` answers "may I log now?" before the message is
built, so a throttled warning costs one clock read and no string formatting; rclpy's
``throttle_duration_sec`` builds the message first and inspects the caller's frame on every
call.

>>> t = Throttle(2.0)
>>> t.ready(), t.ready()
(True, False)
"""

import math
import time

__all__ = ['Throttle']


class Throttle:
    """True at most once per ``period`` seconds of ``time.monotonic``.

    Parameters
    ----------
    period : float [s]
    """

    __slots__ = ('period', '_last')

    def __init__(self, period):
        self.period = float(period)
        self._last = -math.inf

    def ready(self):
        """Whether ``period`` has passed since the last True; if so, start a new period."""
        now = time.monotonic()
        if now - self._last >= self.period:
            self._last = now
            return True
        return False
