"""The compensations' settings and their design rules (no rclpy).

One parameter snapshot of the balance_controller's ``compensation.*`` becomes an immutable
:class:`CompensationConfig` (:func:`compensation_config`): the trim's time constant and
prior (:func:`trim_time`), the integral action's time (:func:`integral_time`, on the loop
of :func:`integral_loop`), the design model's rows the one-period prediction uses. What
each part does, and why its rule: :mod:`mip_control.control.compensation`, whose
:class:`~mip_control.control.compensation.Compensation` runs them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from mip_control.control.design import BalanceDesign, DesignError
from mip_control.control.traction import contact_force_map, translating_mass

__all__ = ['TRIM_STILL_SPEED', 'TRIM_PITCH_BAND', 'TRIM_REST_BAND', 'CompensationConfig',
           'compensation_config', 'trim_time', 'integral_time', 'integral_loop']


#: The trim learns only while the reference speed is below this (m/s): driving, the
#: estimator's filtered samples follow the model's one-period map less closely than at rest
#: (its corrections are larger), and the trim would take them for an offset.
TRIM_STILL_SPEED = 0.01
#: ... and while the trimmed pitch is within this (rad) of upright, where the linear
#: model's prediction holds (at 0.2 rad its sin(phi) is 0.7 % off, a residual the trim would
#: take for an offset).
TRIM_PITCH_BAND = 0.05
#: ... at rest (``compensation.trim_at_rest``) within this (rad): a crooked IMU of up to
#: 5.7 deg is learnt at rest (the 3 deg of ``mip trials``' crooked IMU reads 0.052 rad,
#: outside :data:`TRIM_PITCH_BAND`); the linear model's sin(phi) is 0.17 % off there.
TRIM_REST_BAND = 0.1


def trim_time(model_poles, slowdown: float) -> float:
    """``tau_trim`` (s): ``slowdown`` times ``1 / p``, ``p`` the fastest unstable
    open-loop pole (1/s) of the balance subsystem (module docstring).

    Raises
    ------
    DesignError
        The subsystem has no unstable pole (nothing sets the rule's time scale).
    """
    p = np.real(np.asarray(model_poles, complex))
    if not np.any(p > 0):
        raise DesignError('compensation.trim: the balance subsystem has no unstable pole '
                          'to set the trim time constant')
    return float(slowdown / p.max())


@dataclass(frozen=True)
class CompensationConfig:
    """The compensations' settings (module docstring), from one parameter snapshot.

    ``trim_gain``: ``gamma = dt / tau_trim`` (0: no trim), ``trim_time`` ``tau_trim``,
    ``trim_prior`` ``k0`` (samples);
    ``integral_gain``: input units per (m s) of integrated position error (0: none);
    ``rows``: rows ``x_dot`` and ``phi_dot`` of ``[Ad | Bd]`` of the design, columns
    ``x_dot, phi, phi_dot, u``; ``rest_samples``: the samples at rest arming waits for
    (``arm_hold_time / dt``) with ``trim_at_rest``; ``traction_force``: the contact force
    the command may ask for (N, ``mu m_t g``; inf: no traction control) and
    ``force_map`` the force of a command (:mod:`mip_control.control.traction`).
    """

    dt: float
    trim_gain: float = 0.0
    trim_time: float = math.inf
    trim_prior: float = 1.0
    trim_limit: float = 0.0
    integral_gain: float = 0.0
    integral_limit: float = 0.0
    deadzone: float = 0.0
    deadzone_band: float = 0.0
    battery_nominal: float = 0.0
    slip_threshold: float = 0.0
    slip_filter: float = 0.02
    slip_hold: float = 0.2
    slip_backoff: float = 0.5
    rows: tuple = ((0.0,) * 4, (0.0,) * 4)
    input_offset: bool = False
    input_offset_limit: float = 0.0
    trim_at_rest: bool = False
    rest_samples: float = 0.0
    traction_force: float = math.inf
    force_map: tuple = (0.0,) * 4

    @property
    def traction(self) -> bool:
        """Traction control is on (``compensation.traction_grip`` > 0)."""
        return math.isfinite(self.traction_force)

    @property
    def predicts(self) -> bool:
        """The trim or the slip detection needs the one-period prediction."""
        return bool(self.trim_gain) or self.slip_threshold > 0.0


def compensation_config(model_poles, design: BalanceDesign, params: Mapping[str, Any],
                        model=None) -> CompensationConfig:
    """The :class:`CompensationConfig` of a balance_controller snapshot for ``design``
    (``model_poles``: the open-loop poles of the balance subsystem, 1/s; ``model``: the
    design model, for traction control's masses).

    Raises
    ------
    DesignError
        The trim without an unstable pole, the integral without a position gain, traction
        control without a model that has a translating mass.
    """
    dt = design.dt
    gamma, tau, prior = 0.0, math.inf, 1.0
    if params['compensation.trim']:
        slowdown = params['compensation.trim_slowdown']
        tau = trim_time(model_poles, slowdown)
        gamma = dt / tau
        prior = tau / slowdown ** 2 / dt          # k0 dt = 1 / (slowdown p)
        if params['compensation.trim_prior'] > 0.0:
            prior = params['compensation.trim_prior'] / dt
    input_offset = bool(params['compensation.input_offset'])
    if input_offset and not params['compensation.trim']:
        raise DesignError('compensation.input_offset is a part of the trim\'s observer: it '
                          'needs compensation.trim: true')
    at_rest = bool(params['compensation.trim_at_rest'])
    if at_rest and not params['compensation.trim']:
        raise DesignError('compensation.trim_at_rest is a part of the trim\'s observer: it '
                          'needs compensation.trim: true')
    integral_gain = 0.0
    if params['compensation.integral']:
        integral_gain = -design.gains[0] / integral_time(design,
                                                         params['compensation.integral_time'])
    rows = tuple((*(float(a) for a in design.Ad[i, 1:]), float(design.Bd[i, 0]))
                 for i in (1, 3))
    force, force_map = math.inf, (0.0,) * 4
    grip = params['compensation.traction_grip']
    if grip > 0.0:
        if model is None:
            raise DesignError('compensation.traction_grip needs the design model')
        m_t, a = translating_mass(model)
        force, force_map = grip * m_t * model.gravity, contact_force_map(design, m_t, a)
    return CompensationConfig(
        dt, gamma, tau, prior, params['compensation.trim_limit'], integral_gain,
        params['compensation.integral_limit'], params['compensation.deadzone'],
        params['compensation.deadzone_band'], params['compensation.battery_nominal'],
        params['compensation.slip_threshold'], params['compensation.slip_filter'],
        params['compensation.slip_hold'], params['compensation.slip_backoff'], rows,
        input_offset, params['compensation.input_offset_limit'], at_rest,
        params['arm_hold_time'] / dt, force, force_map)


def _radius(design: BalanceDesign, ti: float) -> float:
    A, B, G = integral_loop(design, -design.gains[0] / ti, design.dt)
    return float(np.max(np.abs(np.linalg.eigvals(A - B @ G))))


def integral_time(design: BalanceDesign, ti: float = 0.0) -> float:
    """``T_i`` (s) of the integral action: ``ti``, or for ``ti = 0`` the one that makes the
    slowest closed-loop pole of :func:`integral_loop` fastest (the spectral radius least:
    a scan of 0.05 to 100 s, refined by Brent's method).

    Raises
    ------
    DesignError
        The design has no position gain, or the loop with ``T_i`` is not stable.
    """
    if design.gains[0] == 0.0:
        raise DesignError('compensation.integral needs a design with a position gain '
                          f'(K = {list(design.gains)})')
    if ti <= 0.0:
        grid = np.linspace(math.log(0.05), math.log(100.0), 200)
        radii = [_radius(design, math.exp(g)) for g in grid]
        i = int(np.clip(np.argmin(radii), 1, grid.size - 2))
        # imported here, not on top: it is most of a balance_controller's import time
        import scipy.optimize
        best = scipy.optimize.minimize_scalar(lambda g: _radius(design, math.exp(g)),
                                              bracket=(grid[i - 1], grid[i], grid[i + 1]))
        ti = math.exp(float(best.x))
    rho = _radius(design, ti)
    if not rho < 1.0:
        raise DesignError(f'compensation.integral_time {ti:g} s does not leave a stable '
                          f'balance loop (spectral radius {rho:.4f} >= 1)')
    return ti


def integral_loop(design: BalanceDesign, integral_gain: float, dt: float):
    """``(A, B, G)``: the balance loop on the ZOH model with the integral action.

    State ``[x_dot, phi, phi_dot, p, z]``: ``p`` the law's position error (``p+ = p +
    x_dot dt``, as the law sums the speed error), ``z`` its sum (``z+ = z + p+ dt``, as
    :meth:`~mip_control.control.compensation.Compensation.update` sums it); the period's
    command is ``u = -K [p+, x_dot, phi, phi_dot] + integral_gain z`` (``z`` before this
    period's sum), i.e. ``u = -G x``; the closed loop is ``A - B G``.
    """
    k0, k1, k2, k3 = design.gains
    A = np.zeros((5, 5))
    A[:3, :3] = design.Ad[1:, 1:]
    A[3] = [dt, 0.0, 0.0, 1.0, 0.0]
    A[4] = [dt * dt, 0.0, 0.0, dt, 1.0]
    B = np.zeros((5, 1))
    B[:3, 0] = design.Bd[1:, 0]
    G = np.array([[k0 * dt + k1, k2, k3, k0, -integral_gain]])
    return A, B, G
