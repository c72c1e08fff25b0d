"""Exact-stamp pairing of message streams, as a lockstep stage needs it (no rclpy).

A stage of the loop computes one output per sample stamp from inputs that arrive on
separate topics: the estimator pairs ``imu`` with ``joint_states``, the balance
controller ``odom`` with ``steering_cmd``, the steering controller takes ``odom`` alone
(a pairer of one stream). :class:`StampPairer` keeps the unmatched halves per stream,
hands out a complete set once every stream has delivered the same ``header.stamp``, and
says what an out-of-order message is:

- ``'paired'``: the set for a new stamp is complete (``values`` holds it);
- ``'repeat'``: the stamp of the last set again (a lockstep plant re-sending a sample
  nobody answered): the caller answers again with its last output;
- ``'old'``: older than the last set: too late to matter, dropped;
- ``'bad'``: a stamp the node's clock says cannot be right -- zero, far in the past or
  far in the future (more than ``tolerance_ns`` from the clock): dropped, counted in
  :attr:`StampPairer.dropped`, and never stored, so it can neither evict good samples nor
  block the pairing;
- ``'stored'``: waiting for the other streams.

A stamp at least ``jump_back_ns`` behind the last set is a restart of the time source (a
simulation restarted at 0) when the node's clock went back with it (within
``tolerance_ns``; without a clock, any such stamp). The clock may also lag: a restarted
simulation's samples can arrive before its first ``/clock`` does. So ``RESTART_RUN``
messages of one stream in a row that are all "far past" yet rising by less than
``jump_back_ns`` each are a new time line too (a stray old stamp, or a stream stuck at
zero, never is). On a restart the pairer forgets everything, reports ``restarted =
True`` and takes the message as the first of the new time line.
"""
from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ['Pairing', 'StampPairer', 'RESTART_RUN']

#: Consecutive far-past, steadily rising stamps of one stream that are a new time line.
RESTART_RUN = 10


class Pairing(NamedTuple):
    """What :meth:`StampPairer.add` made of one message (a tuple: made every message).

    Attributes
    ----------
    kind : {'paired', 'repeat', 'old', 'bad', 'stored'}
    stamp : int
        The message's stamp (ns).
    values : dict or None
        For ``'paired'``: ``{stream: value}`` of the complete set.
    previous : int or None
        For ``'paired'``: the stamp of the set before (``None`` for the first).
    restarted : bool
        The stamp jumped back past ``jump_back_ns``: everything before was forgotten.
    """

    kind: str
    stamp: int
    values: dict[str, Any] | None = None
    previous: int | None = None
    restarted: bool = False


class StampPairer:
    """Pair messages of ``streams`` by exact stamp (module docstring).

    Parameters
    ----------
    streams : sequence of str
        Names of the input streams (a single one pairs every message at once).
    capacity : int
        Unmatched messages kept per stream; the oldest is dropped beyond it.
    jump_back_ns : int, optional
        A stamp this far (ns) or more behind the last set restarts the pairer; ``None``:
        never (every older stamp is ``'old'``).
    tolerance_ns : int, optional
        How far (ns) a stamp may be from the clock passed to :meth:`add`; ``None``: no
        check against a clock.
    """

    def __init__(self, streams, capacity: int = 20, jump_back_ns: int | None = None,
                 tolerance_ns: int | None = None):
        self.streams = tuple(streams)
        if not self.streams:
            raise ValueError('a pairer needs at least one stream')
        self.capacity = max(1, int(capacity))
        self.jump_back_ns = jump_back_ns
        self.tolerance_ns = tolerance_ns
        self.dropped: dict[str, int] = {'zero': 0, 'past': 0, 'future': 0, 'old': 0}
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget the unmatched messages and the last stamp."""
        self._waiting: dict[str, dict[int, Any]] = {s: {} for s in self.streams}
        self.last_stamp: int | None = None
        self._run: dict[str, tuple[int, int]] = {}     # stream -> (last past stamp, count)
        self._clock_lags = getattr(self, '_clock_lags', False)

    def restart(self) -> None:
        """The time line started over (noticed elsewhere, e.g. the clock went back)."""
        self.reset()
        self._clock_lags = False
        self.restarts += 1

    def waiting(self, stream: str) -> dict[int, Any]:
        """The unmatched messages of ``stream`` (stamp -> value); do not modify."""
        return self._waiting[stream]

    def _new_time_line(self, stream: str, stamp: int) -> bool:
        previous, count = self._run.get(stream, (None, 0))
        rising = previous is not None and 0 < stamp - previous < (self.jump_back_ns or 0)
        count = count + 1 if rising else 1
        self._run[stream] = (stamp, count)
        return self.jump_back_ns is not None and count >= RESTART_RUN

    def check(self, stamp: int, now: int | None) -> str | None:
        """Why ``stamp`` is implausible on the clock ``now`` (ns): 'zero', 'past', 'future'."""
        tol = self.tolerance_ns
        if now is None or tol is None:
            return None
        if stamp <= 0 and now > tol:
            return 'zero'
        if stamp > now + tol:
            return 'future'
        if stamp < now - tol:
            return 'past'
        return None

    def add(self, stream: str, stamp: int, value: Any, now: int | None = None) -> Pairing:
        """Take one message of ``stream`` stamped ``stamp`` (ns); ``now``: the node's clock."""
        bad = self.check(stamp, now)
        restarted = False
        if bad == 'past' and self._clock_lags:
            pass                    # the new time line goes on while the clock catches up
        elif bad == 'past' and self._new_time_line(stream, stamp):
            self.restart()
            self._clock_lags = True
            restarted = True
        elif bad is not None:
            self.dropped[bad] += 1
            return Pairing('bad', stamp)
        else:
            if self._run:
                self._run.pop(stream, None)
            self._clock_lags = False
        last = self.last_stamp
        if last is not None and stamp <= last:
            if stamp == last:
                return Pairing('repeat', stamp)
            if self.jump_back_ns is None or last - stamp < self.jump_back_ns:
                self.dropped['old'] += 1
                return Pairing('old', stamp)
            self.restart()
            restarted, last = True, None
        buffer = self._waiting[stream]
        buffer[stamp] = value
        while len(buffer) > self.capacity:
            del buffer[min(buffer)]
        waiting = self._waiting
        for s in self.streams:
            if stamp not in waiting[s]:
                return Pairing('stored', stamp, None, None, restarted)
        values = {s: waiting[s].pop(stamp) for s in self.streams}
        for s in self.streams:                       # older halves can never pair now
            w = waiting[s]
            if w:
                for old in [t for t in w if t < stamp]:
                    del w[old]
        self.last_stamp = stamp
        return Pairing('paired', stamp, values, last, restarted)
