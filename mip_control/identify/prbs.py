"""Pseudo-random binary input for motor identification (document 000, section 4.2; no rclpy).

Section 4.2 drives the motor with a PRBS voltage; :class:`LfsrBits` is the maximum-length
Fibonacci LFSR that generates it, :func:`prbs` the sequence of levels ``+-amplitude``.
"""
from __future__ import annotations

import numpy as np

__all__ = ['LFSR_TAPS', 'LfsrBits', 'prbs']

# Fibonacci LFSR feedback taps (1-based bit positions) of maximal length 2^m - 1
# (primitive polynomials; Xilinx XAPP052 table).
LFSR_TAPS = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
    14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11),
    19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17), 25: (25, 22), 26: (26, 6, 2, 1), 27: (27, 5, 2, 1), 28: (28, 25),
    29: (29, 27), 30: (30, 6, 4, 1), 31: (31, 28), 32: (32, 22, 2, 1),
}


class LfsrBits:
    """Maximum-length Fibonacci LFSR: :meth:`next` gives bits of period ``2^order - 1``.

    ``seed`` selects the initial register state (``seed mod (2^order - 1) + 1``, never the
    all-zero lock-up state), i.e. the phase of the sequence.
    """

    def __init__(self, order: int = 11, seed: int = 0):
        if order not in LFSR_TAPS:
            raise ValueError(f'LFSR order must be 2..32, got {order}')
        self.order = int(order)
        self.period = (1 << self.order) - 1
        self._shifts = [self.order - tap for tap in LFSR_TAPS[self.order]]
        self.state = int(seed) % self.period + 1

    def next(self) -> int:
        """The next bit (0 or 1)."""
        s = self.state
        fb = 0
        for sh in self._shifts:
            fb ^= (s >> sh) & 1
        self.state = (s >> 1) | (fb << (self.order - 1))
        return s & 1


def prbs(n: int, *, seed: int = 0, amplitude: float = 1.0, hold: int = 1,
         order: int | None = None) -> np.ndarray:
    """Pseudo-random binary sequence: a maximum-length LFSR sequence of levels ``+-amplitude``.

    Parameters
    ----------
    n : int
        Number of output samples.
    seed : int
        Selects the register's initial (non-zero) state, i.e. the phase of the sequence.
    amplitude : float
        Levels are ``+amplitude`` (bit 1) and ``-amplitude`` (bit 0).
    hold : int
        Each LFSR bit is held for ``hold`` samples (a PRBS clocked every ``hold`` samples).
    order : int, optional
        Register length ``m`` (2..32); the period is ``2^m - 1`` bits. Default: the
        smallest ``m >= 5`` whose period covers the ``ceil(n / hold)`` bits needed, so the
        sequence does not repeat within the experiment.

    Returns
    -------
    ndarray of shape (n,)
    """
    if n < 0 or hold < 1:
        raise ValueError(f'need n >= 0 and hold >= 1, got n={n}, hold={hold}')
    bits_needed = max(1, -(-n // hold))
    if order is None:
        order = 5
        while (1 << order) - 1 < bits_needed and order < 32:
            order += 1
    gen = LfsrBits(order, seed)
    bits = np.fromiter((gen.next() for _ in range(bits_needed)), dtype=np.int8,
                       count=bits_needed)
    levels = np.where(bits == 1, float(amplitude), -float(amplitude))
    return np.repeat(levels, hold)[:n]
