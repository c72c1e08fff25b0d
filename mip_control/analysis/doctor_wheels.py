"""The wheel checks of ``mip doctor --active``: one short pulse per wheel, wheels off the
ground (no rclpy).

A pulse of ``volts`` on one wheel (the other at 0) from node-clock time ``start``; the
wheel's chassis-relative angle answers, after a dead time ``d``, as the held wheel of the
motor model ``theta'' = a theta' + b u`` (document 000 section 4.2, eq. 4.14)::

    theta(s) = b V / a^2 (exp(a s) - 1) - b V s / a,   s = t - start - d > 0

fitted by least squares (scipy) for ``a``, ``b`` and ``d``. The checks: the named wheel is
the one that moved (``wheel_mapping``), it counted forward (``encoder_sign``), the dead
time against the design's delay margin (``dead_time``), the wheel speed per volt against
the model's within :data:`GAIN_TOLERANCE` (``speed_per_volt``): at the end of the pulse,
where the fit pins it down whatever the motor's time constant; the static ``-b/a``
(reached only after a few time constants, seconds for document 003's drive) is shown
beside it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from mip_control.analysis.doctor_checks import Check
from mip_control.conventions import WHEEL_JOINTS

__all__ = ['Pulse', 'step_response', 'fit_pulse', 'wheel_checks', 'GAIN_TOLERANCE']

#: Static speed per volt within this fraction of the model's.
GAIN_TOLERANCE = 0.30


@dataclass
class Pulse:
    """One wheel's pulse: ``wheel`` 0 (left) or 1 (right), ``volts`` (model input units),
    node-clock ``start_ns`` and ``end_ns`` of the command, and the ``joint_states``
    samples from before the start to the end: ``stamp`` (ns) and ``position``
    ``(n, 2)`` ``[left, right]`` (rad)."""

    wheel: int
    volts: float
    start_ns: int
    end_ns: int
    stamp: np.ndarray
    position: np.ndarray


def step_response(s, a: float, b: float, volts: float) -> np.ndarray:
    """``theta(s)`` of the held wheel after a step of ``volts`` at ``s = 0`` (zero before)."""
    s = np.maximum(np.asarray(s, float), 0.0)
    if abs(a) < 1e-9:
        return 0.5 * b * volts * s * s
    return b * volts / (a * a) * np.expm1(a * s) - b * volts * s / a


def fit_pulse(t: np.ndarray, theta: np.ndarray, volts: float, a0: float, b0: float
              ) -> tuple[float, float, float]:
    """``(a, b, d)`` of :func:`step_response` delayed by ``d`` fitted to ``theta(t)``
    (``t`` from the command, s); ``a0``, ``b0`` the starting guess (the model's)."""
    from scipy.optimize import least_squares  # (seconds to import: --active only)
    scale = max(float(np.max(np.abs(theta))), 1e-9)

    def residual(p):
        a, b, d = p
        return (step_response(t - d, a, b, volts) - theta) / scale

    lo, hi = [-1e3, 1e-9, 0.0], [-1e-6, 1e9, 1.0]
    start = [min(max(a0, lo[0]), hi[0]), min(max(abs(b0), 1e-6), hi[1]), 0.01]
    sol = least_squares(residual, start, bounds=(lo, hi), x_scale=[abs(start[0]), start[1],
                                                                   0.01])
    return tuple(float(v) for v in sol.x)


def _speed(a: float, b: float, s: float) -> float:
    """Wheel speed per input ``s`` seconds into a step (the derivative of
    :func:`step_response`)."""
    return b * s if abs(a) < 1e-9 else -b / a * -math.expm1(a * s)


def _trend(t: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(position at t = 0, rate)`` of each joint, a straight line through the samples
    before the pulse (the mean alone when they span no time)."""
    if len(t) < 3 or np.ptp(t) <= 0:
        return position.mean(axis=0), np.zeros(position.shape[1])
    rate, at0 = np.polyfit(t, position, 1)
    return at0, rate


def wheel_checks(pulses: Sequence[Pulse], model_ab: tuple[float, float],
                 delay_margin_ms: float | None, threshold: float) -> list:
    """The four wheel checks of the pulses (module docstring); ``model_ab`` the model's
    held-wheel ``(a, b)``, ``threshold`` the angle (rad) a wheel must turn to count as
    moved (a few encoder counts)."""
    a_m, b_m = model_ab
    k_model = -b_m / a_m if a_m < 0 else math.inf
    mapping, signs, dead, gains = [], [], [], []
    for p in pulses:
        named = WHEEL_JOINTS[p.wheel]
        before = p.stamp < p.start_ns
        if not before.any() or len(p.stamp) < 8:
            mapping.append((named, None, f'{named}: too few joint_states samples'))
            continue
        # each joint's motion against its own trend before the pulse (a wheel still
        # coasting from the other pulse keeps turning: that is not this pulse's doing)
        t = (p.stamp - p.start_ns) * 1e-9
        trend = _trend(t[before], p.position[before])
        drift = p.position - (trend[0] + np.outer(t, trend[1]))
        moved = drift[-1]
        j = int(np.argmax(np.abs(moved)))
        if abs(moved[j]) < threshold:
            mapping.append((named, None, f'{named}: no wheel moved ({abs(moved[j]):.4f} rad)'))
            continue
        mapping.append((named, WHEEL_JOINTS[j], ''))
        sign = 1.0 if moved[j] > 0 else -1.0
        signs.append((named, WHEEL_JOINTS[j], sign))
        after = ~before
        a, b, d = fit_pulse(t[after], sign * drift[after, j], p.volts, a_m, b_m)
        dead.append((named, 1e3 * d))
        length = (p.end_ns - p.start_ns) * 1e-9 - d
        gains.append((named, -b / a, _speed(a, b, length) / _speed(a_m, b_m, length)))
    out = []
    wrong = [(n, m, why) for n, m, why in mapping if m != n]
    if not mapping:
        return out
    if wrong:
        lines = [why or f'a pulse on {n} moved {m}' for n, m, why in wrong]
        swapped = all(m is not None and m != n for n, m, _ in mapping) and len(mapping) == 2
        out.append(Check('wheel_mapping', False, float(len(wrong)), '; '.join(lines) + (
            ': the wheels are swapped' if swapped else ''),
            'publish each encoder under its own joint name and apply wheel_cmd effort by '
            f"name ({', '.join(WHEEL_JOINTS)}; left is +y, REP-103)", 'wrong'))
        return out
    out.append(Check('wheel_mapping', True, 0.0, 'each pulse moved the named wheel, the other '
                     'stayed', unit='wrong'))
    backward = [n for n, _, s in signs if s < 0]
    out.append(Check('encoder_sign', not backward, float(len(backward)),
                     'forward volts count forward on both wheels' if not backward else
                     f"forward volts count backwards on {', '.join(backward)}: the encoder "
                     'is reversed', 'negate that encoder (position and velocity) in the '
                     'driver: forward rotation counts positive', 'reversed'))
    worst = max(ms for _, ms in dead)
    text = ', '.join(f'{n.split("_")[0]} {ms:.1f} ms' for n, ms in dead)
    if delay_margin_ms is None:
        out.append(Check('dead_time', True, worst, f'command -> encoder {text} (no delay '
                         'margin: the design has none)', unit='ms'))
    else:
        good = worst < delay_margin_ms
        out.append(Check('dead_time', good, worst, f'command -> encoder {text} against the '
                         f"design's delay margin {delay_margin_ms:.1f} ms" + (
                             '' if good else ': the loop would go unstable'),
                         'cut the driver latency (publish on arrival, no queues), or '
                         'detune the design (balance.max_deviation) for a larger margin; '
                         'wheel encoders behind a gear with free play also read the '
                         "motor's crossing of the gap as dead time",
                         'ms'))
    far = max((r for *_, r in gains), key=lambda r: abs(r - 1))
    text = ', '.join(f'{n.split("_")[0]} {g:.3g}' for n, g, _ in gains)
    good = abs(far - 1) <= GAIN_TOLERANCE
    out.append(Check('speed_per_volt', good, far, f'wheel speed per input at the end of the '
                     f'pulse {100 * (far - 1):+.0f} % against the model (static: {text} '
                     f'rad/s per input, the model {k_model:.3g})' +
                     ('' if good else ': the motor or gearbox differs from the params'),
                     'identify the motor (mip identify) and use its motor.* values, or '
                     'check the gear ratio and the supply voltage', 'ratio'))
    return out
