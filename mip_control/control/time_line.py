"""Which times of a clock stream to believe (no rclpy).

A node on sim time takes its clock from ``/clock``. One message stamped an hour ahead --
a stray publisher, a replayed bag -- would make every sample stale at once (the
estimator and the controller disarm) and, an instant later, when the simulation's next
``/clock`` sets it back, look like a restarted plant. :class:`TimeLine` decides each
message as :class:`~mip_control.control.pairing.StampPairer` decides a stamp:

- within ``tolerance_ns`` of the last time believed, either way: ``'ok'`` (the clock
  follows; small steps back are reordered messages);
- further away: dropped (``'future'`` or ``'past'``, counted in :attr:`TimeLine.dropped`)
  -- unless it is a new time line: :data:`~mip_control.control.pairing.RESTART_RUN`
  such messages in a row, each ahead of the one before by less than ``tolerance_ns`` (a
  restarted simulation, whose clock starts again at 0): ``'restart'``, believed from then
  on and counted in :attr:`TimeLine.restarts`. A stray message between two good ones
  breaks no run of good ones, and a stray publisher interleaved with the simulation never
  makes a run of its own.
"""
from __future__ import annotations

from mip_control.control.pairing import RESTART_RUN

__all__ = ['TimeLine']


class TimeLine:
    """The times of one clock stream to believe (module docstring).

    Parameters
    ----------
    tolerance_ns : int
        How far (ns) a time may be from the last one believed (``stamp_tolerance``).
    run : int
        Consecutive consistent messages that make a new time line.
    """

    def __init__(self, tolerance_ns: int, run: int = RESTART_RUN):
        self.tolerance_ns = int(tolerance_ns)
        self.run = int(run)
        self.last: int | None = None          # the last time believed (ns)
        self.dropped = {'future': 0, 'past': 0}
        self.restarts = 0
        self._candidate: tuple[int, int] | None = None   # (last time, count) of a new line

    def check(self, t_ns: int) -> str:
        """``'ok'``, ``'restart'``, ``'future'`` or ``'past'`` for the time ``t_ns``; the
        first two are believed (:attr:`last` becomes ``t_ns``)."""
        last = self.last
        if last is None or abs(t_ns - last) <= self.tolerance_ns:
            self.last, self._candidate = t_ns, None
            return 'ok'
        previous, count = self._candidate or (None, 0)
        rising = previous is not None and 0 < t_ns - previous <= self.tolerance_ns
        count = count + 1 if rising else 1
        if count >= self.run:
            self.last, self._candidate = t_ns, None
            self.restarts += 1
            return 'restart'
        self._candidate = (t_ns, count)
        verdict = 'future' if t_ns > last else 'past'
        self.dropped[verdict] += 1
        return verdict
