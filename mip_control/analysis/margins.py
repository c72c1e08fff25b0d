"""Stability margins of the designed discrete loops, with python-control (no rclpy).

Each loop is broken at the plant input, as designed: the discrete state feedback
``u = -K x`` on the ZOH model ``x+ = A_d x + B_d u`` gives the loop transfer function
``L(z) = K (z I - A_d)^-1 B_d`` (the controller as the design sees it: full state, no
estimator, no delay). :func:`loop_margins` reports what ``control.stability_margins``
finds on its frequency response -- the gain margins at the phase crossovers (an
open-loop unstable plant such as the balance subsystem also has a *lower* gain margin
below 1), the phase margin at the gain crossover -- and the delay margin ``PM / omega_c``:
the extra loop latency, in ms, that brings the phase margin to zero (the smallest over all
gain crossovers). A latency of ``n`` samples adds ``n`` sample periods of delay, so a loop
with ``latency`` below the delay margin is stable and one above it is not.
"""
from __future__ import annotations

import math

import control as ct
import numpy as np

from mip_control.control.pid import GAIN_NAMES, pid_loops
from mip_control.models.reporting import eig_list

__all__ = ['loop_transfer', 'frequency_grid', 'loop_margins', 'design_margins', 'pid_margins']


def loop_transfer(Ad, Bd, K, dt: float) -> ct.StateSpace:
    """``L(z) = K (z I - A_d)^-1 B_d`` as a discrete python-control system (period ``dt``)."""
    K = np.atleast_2d(np.asarray(K, float))
    return ct.ss(np.asarray(Ad, float), np.asarray(Bd, float), K, np.zeros((1, 1)), dt)


def _db(g: float) -> float:
    return 20.0 * math.log10(g) if g > 0 and math.isfinite(g) else math.inf


def frequency_grid(L, points: int = 1500) -> np.ndarray:
    """Frequencies (rad/s) for the margins and the Bode plot of ``L``: log-spaced from a
    thousandth of its slowest non-zero pole to the Nyquist frequency ``pi/dt`` (discrete)
    or a thousand times its fastest pole (continuous)."""
    poles = np.asarray(L.poles(), complex)
    if L.dt:
        rates = np.abs(np.log(poles + 0j)) / L.dt
    else:
        rates = np.abs(poles)
    rates = rates[rates > 1e-6]
    lo = 1e-3 * (rates.min() if rates.size else 1.0)
    hi = math.pi / L.dt if L.dt else 1e3 * (rates.max() if rates.size else 1.0)
    return np.logspace(math.log10(lo), math.log10(hi), points)


def loop_margins(L: ct.StateSpace) -> dict:
    """Margins of the discrete loop ``L`` (negative feedback), JSON-ready.

    Computed by ``control.stability_margins`` on the frequency response over
    :func:`frequency_grid` (the Bode plot shows the same): its analytic method for
    discrete systems finds spurious crossings here, where poles and zeros sit close to
    ``z = 1``. The Nyquist frequency, where ``L`` is real, is a phase crossover when
    ``L(-1) < 0``.

    Returns
    -------
    dict
        ``gain_margins``: every phase crossover as ``{'gain', 'db', 'omega'}``
        (``gain`` < 1: a lower margin); ``gain_margin_upper``/``_lower``: the nearest
        ones above and below 1 (``None`` when there is none); ``phase_margin_deg``,
        ``crossover_rad_s`` (the gain crossover that sets the delay margin);
        ``delay_margin_ms``; ``closed_loop_poles`` (``[re, im]`` of the discrete
        closed loop ``A_d - B_d K``); ``stable``.
    """
    omega = frequency_grid(L)
    response = ct.frequency_response(L, omega[:-1])
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(response, returnall=True)
    gm, wpc = list(np.atleast_1d(gm)), list(np.atleast_1d(wpc))
    pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
    nyquist = complex(L(-1.0)) if L.dt else 0j
    if nyquist.real < 0:
        gm.append(-1.0 / nyquist.real)
        wpc.append(omega[-1])
    crossings = [{'gain': float(g), 'db': _db(float(g)), 'omega': float(w)}
                 for g, w in sorted(zip(gm, wpc), key=lambda gw: gw[1]) if math.isfinite(g)]
    upper = [c['gain'] for c in crossings if c['gain'] > 1.0]
    lower = [c['gain'] for c in crossings if c['gain'] < 1.0]
    # a delay tau turns L(jw) by -w tau: at a gain crossover it reaches -1 after (PM mod 360)/w
    delays = [math.radians(p % 360.0) / w for p, w in zip(pm, wgc) if w > 0]
    k = int(np.argmin(delays)) if delays else None
    poles = np.linalg.eigvals(L.A - L.B @ L.C)
    return {
        'gain_margins': crossings,
        'gain_margin_upper': min(upper) if upper else None,
        'gain_margin_lower': max(lower) if lower else None,
        'phase_margin_deg': float(pm[k]) if k is not None else None,
        'crossover_rad_s': float(wgc[k]) if k is not None else None,
        'delay_margin_ms': 1e3 * delays[k] if k is not None else None,
        'closed_loop_poles': eig_list(poles),
        'stable': bool(np.max(np.abs(poles)) < 1.0),
        'dt': float(L.dt),
    }


def design_margins(balance, steering) -> dict:
    """``{'balance': ..., 'steering': ...}`` of :func:`loop_margins` for two designs
    (:class:`~mip_control.control.design.BalanceDesign`,
    :class:`~mip_control.control.design.SteeringDesign`; either may be ``None``)."""
    out = {}
    for name, d in (('balance', balance), ('steering', steering)):
        out[name] = None if d is None else loop_margins(loop_transfer(d.Ad, d.Bd, d.K, d.dt))
    return out


def pid_margins(d) -> dict:
    """:func:`loop_margins` of each loop of a PID design
    (:func:`mip_control.control.pid.pid_loops`: the pitch loop, the speed loop with the
    pitch loop closed, and both closed broken at the plant input), with its gains.

    Returns
    -------
    dict
        ``{'gains': {name: value}, 'rule': d.rule, 'inner': ..., 'outer': ...,
        'plant_input': ...}``, each loop's entry that of :func:`loop_margins`.
    """
    out: dict = {'gains': dict(zip(GAIN_NAMES, d.gains)), 'rule': d.rule}
    for name, (A, B, C) in pid_loops(d).items():
        out[name] = loop_margins(ct.ss(A, B, C, np.zeros((1, 1)), d.dt))
    return out
