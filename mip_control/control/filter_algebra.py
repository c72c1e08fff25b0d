"""The estimator's small matrices as lists, written out (no numpy, no rclpy).

Each entry is a float (one robot) or an ``(N,)`` array (a batch of robots,
:mod:`mip_control.control.estimator`): only arithmetic, so the same lines serve both.
"""
from __future__ import annotations

__all__ = ['zeros', 'diag', 'pitch_covariance_predict', 'kf_update']


def zeros(n: int) -> list[list[float]]:
    """An ``n`` x ``n`` matrix of zeros."""
    return [[0.0] * n for _ in range(n)]


def diag(values) -> list[list[float]]:
    """The diagonal matrix of ``values``."""
    out = zeros(len(values))
    for i, v in enumerate(values):
        out[i][i] = v
    return out


def pitch_covariance_predict(P, dt: float, a: float, b: float) -> list[list[float]]:
    """``F P F^T`` for the pitch/travel transition of the estimator::

        F = [[1,          -dt,        0,  0],
             [0,           1,         0,  0],
             [a,           b,         1,  0],
             [dt a / 2,    dt b / 2,  dt, 1]]
    """
    c, d = 0.5 * dt * a, 0.5 * dt * b
    P0, P1, P2, P3 = P
    FP = ([u - dt * v for u, v in zip(P0, P1)], P1,
          [a * u + b * v + w for u, v, w in zip(P0, P1, P2)],
          [c * u + d * v + dt * w + z for u, v, w, z in zip(P0, P1, P2, P3)])
    return [[r0 - dt * r1, r1, a * r0 + b * r1 + r2, c * r0 + d * r1 + dt * r2 + r3]
            for r0, r1, r2, r3 in FP]


def kf_update(x, P, PH, S: float, innovation: float):
    """Scalar-measurement Kalman update on lists, given ``P H^T`` and ``S = H P H^T + R``.

    ``x + K innovation`` and ``P - (P H^T)(P H^T)^T / S`` with ``K = P H^T / S``: the
    Joseph form ``(I - K H) P (I - K H)^T + K R K^T`` is the same for this optimal gain,
    and the correction ``(P H^T)_i (P H^T)_j / S`` is the same float for ``(i, j)`` and
    ``(j, i)``, so a symmetric ``P`` stays symmetric.
    """
    return ([xi + v * innovation / S for xi, v in zip(x, PH)],
            [[pij - phi * phj / S for pij, phj in zip(row, PH)] for row, phi in zip(P, PH)])
