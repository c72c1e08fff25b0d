"""The estimator's small matrices for a batch, on stacked arrays (no rclpy).

:mod:`mip_control.control.filter_algebra` writes the pitch/travel filter's algebra on
lists, each entry a float or an ``(N,)`` array; for a batch that is one numpy call per
entry and per operation. Here the same expressions act on a ``(4, 4, N)`` covariance and
``(4, N)`` vectors: a row or a column at a time, each element's operations (and so its
value) those of the list form bit for bit (``a * u + b * v + w`` per element, the same
order), in a few calls.
"""
from __future__ import annotations

import numpy as np

__all__ = ['square', 'pitch_covariance_predict', 'kf_update']


def square(P, shape) -> np.ndarray:
    """A covariance of the list form (floats or arrays of ``shape``, ``(N,)``) as a
    ``(n, n, N)`` array; an array as it is."""
    if isinstance(P, np.ndarray):
        return P
    out = np.empty((len(P), len(P)) + tuple(shape))
    for i, row in enumerate(P):
        for j, v in enumerate(row):
            out[i, j] = v
    return out


def pitch_covariance_predict(P, dt: float, a, b) -> np.ndarray:
    """:func:`~mip_control.control.filter_algebra.pitch_covariance_predict` on a
    ``(4, 4, N)`` ``P`` (or the list form, :func:`square`; ``a``: ``(N,)``): ``F P F^T``
    (a new array)."""
    P = square(P, np.shape(a))
    c, d = 0.5 * dt * a, 0.5 * dt * b
    FP = np.empty_like(P)
    FP[0] = P[0] - dt * P[1]
    FP[1] = P[1]
    FP[2] = a * P[0] + b * P[1] + P[2]
    FP[3] = c * P[0] + d * P[1] + dt * P[2] + P[3]
    r0, r1, r2, r3 = FP[:, 0], FP[:, 1], FP[:, 2], FP[:, 3]
    out = np.empty_like(P)
    out[:, 0] = r0 - dt * r1
    out[:, 1] = r1
    out[:, 2] = a * r0 + b * r1 + r2
    out[:, 3] = c * r0 + d * r1 + dt * r2 + r3
    return out


def kf_update(x, P: np.ndarray, PH: np.ndarray, S, innovation):
    """:func:`~mip_control.control.filter_algebra.kf_update` on ``(n, N)`` ``x`` and
    ``PH`` and ``(n, n, N)`` ``P``: ``(x + PH innovation / S, P - PH PH^T / S)`` (``x``
    may be the list form, its entries floats or ``(N,)`` arrays)."""
    X = np.empty_like(PH)
    for i, v in enumerate(x):
        X[i] = v
    return X + PH * innovation / S, P - PH[:, None] * PH[None, :] / S
