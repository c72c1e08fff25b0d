"""The plant's RK4 step for a batch on one stacked array (no rclpy).

:func:`mip_sim.integrator._rk4` on ``N`` robots keeps the state as a list of ``(N,)``
columns and forms each stage and the final sums column by column: a few dozen numpy
calls on small arrays per step, whose per-call overhead is most of a small batch's
cost. :func:`rk4_stacked` does the same sums in the same order on one ``(n, N)`` array
of the components (each element's operations, and so its value, are those of the
column-by-column step bit for bit): a stage is two calls, the final combination five.
A stage forms every component, where :func:`~mip_sim.integrator._stage` forms only the
ones the derivative reads; the others are never read, so the derivative's values are
the same.
"""
from __future__ import annotations

import numpy as np

__all__ = ['rk4_stacked']


def _rows(components, like: np.ndarray) -> np.ndarray:
    """``components`` (``(N,)`` arrays or floats, broadcast) as the rows of an array
    shaped as ``like``."""
    try:                    # all (N,) arrays: one call (else numpy refuses the ragged list)
        out = np.array(components, float)
        if out.shape == like.shape:
            return out
    except ValueError:
        pass
    out = np.empty_like(like)
    for i, c in enumerate(components):
        out[i] = c
    return out


def rk4_stacked(f, z, dt: float, read=None) -> list:
    """One classical Runge-Kutta step of ``z' = f(z)`` for a batch: ``z`` a list of ``n``
    ``(N,)`` components, ``f`` a derivative taking ``n`` components (``z`` itself at the
    first stage, the rows of an ``(n, N)`` array at the others) and returning ``n``; the
    new components (the rows of one new ``(n, N)`` array), the numbers of
    :func:`mip_sim.integrator._rk4` on the same ``z`` and ``read`` (module docstring:
    ``read`` is not needed, every component is formed)."""
    h2, h6 = 0.5 * dt, dt / 6.0
    try:
        Z = np.array(z, float)
    except ValueError:      # (a float among the components: every robot's value)
        Z = np.array(np.broadcast_arrays(*z), float)
    k1 = _rows(f(z), Z)
    k2 = _rows(f(Z + h2 * k1), Z)
    k3 = _rows(f(Z + h2 * k2), Z)
    k4 = _rows(f(Z + dt * k3), Z)
    return list(Z + h6 * (k1 + 2.0 * (k2 + k3) + k4))
