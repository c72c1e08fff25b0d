"""Fixed-step RK4 integration of the nonlinear plant, disturbances, ground contact (no rclpy).

Plant state, 8 wide (the state order of ``docs/interface.md`` plus the world position of
document 003, eq. 4)::

    [x, x_dot, phi, phi_dot, delta, delta_dot, X, Y]

The equations of motion are the model's own :meth:`PlantModel.accelerations` (one copy of
the equations; this module only adds the world position, external wrenches and the
ground contact), written once on an ``xp`` namespace (:mod:`mip_control.control.ops`):
one robot on Python floats, ``N`` robots on numpy columns, the same operations in the same
order, so robot ``k`` of ``N`` is its one-robot run bit for bit. :class:`Plant` is the
simulated robot or robots. The array functions take leading batch dimensions: ``N``
robots are ``state`` of shape ``(N, 8)``, one robot shape ``(8,)``.

External wrench (``disturbance`` topic): a force ``F = (F_x, F_y, F_z)`` at the centre of
mass and a torque ``tau = (tau_x, tau_y, tau_z)``, both in ``base_link``. With the
centre of mass at ``(x + L sin phi, L cos phi)`` in the vertical plane of the heading and
the body rates ``omega_b = (-delta' sin phi, phi', delta' cos phi)``, the virtual work
gives the generalised forces on ``q = [x, phi, delta]``::

    Q_x     = F_x cos phi + F_z sin phi
    Q_phi   = L F_x + tau_y
    Q_delta = tau_z cos phi - tau_x sin phi

(``F_y`` does no work in this planar-plus-yaw model and is ignored). The extra
accelerations are ``M(phi)^-1 Q`` with the model's mass matrix ``M(phi)`` (from
:meth:`PlantModel.mechanical_linearization`).

Ground contact: at ``|phi| >= ground_pitch_limit`` with the pitch acceleration pushing
further, the body rests on the ground. The pitch is then held (``phi' = phi'' = 0``) by a
constraint force on the pitch coordinate only, so the wheels keep rolling freely:
``x'' = x''_free + M_12 / M_11 phi''_free``. After each step ``phi`` is clamped to the
limit and an outward ``phi'`` is zeroed (an inelastic contact).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mip_control.control.ops import ARRAY, FLOAT, namespace
from mip_control.models.base import PlantModel
from mip_control.parameters.tables import STATE8_NAMES
from mip_sim.drive import Drive
from mip_sim.rk4_arrays import rk4_stacked
from mip_sim.rk4_floats import pushed, rates_floats, rk4_floats

__all__ = ['STATE8_NAMES', 'MassMatrix', 'Wrench', 'generalized_wrench', 'rates',
           'rate_inputs', 'derivative8', 'rk4_step', 'rk4_step_floats', 'stack_models',
           'Plant']

_MASS_TERMS = ('m11', 'm22', 'a', 'b', 'j0', 'jh')
_READ, _READ_WHEEL = (1, 2, 3, 4, 5), (1, 2, 3, 4, 5, 9)    # what the rates read of z


class MassMatrix:
    """Vectorised ``M(phi)`` of ``M q'' = f`` for ``q = [x, phi, delta]``.

    Both models have ``M_11``, ``M_22`` constant, ``M_12 = a cos phi + b`` and a yaw
    inertia ``J(phi) = J(0) cos^2 phi + J(pi/2) sin^2 phi``; the coefficients are read
    from :meth:`PlantModel.generalized_mass` at 0, pi/2 and pi and checked against it at
    another pitch, so the model stays the only source of the equations. A sequence of
    ``N`` models gives ``N`` robots' (each coefficient an ``(N,)`` array of theirs).
    """

    def __init__(self, model):
        if not isinstance(model, PlantModel):
            each = [MassMatrix(m) for m in model]
            for name in _MASS_TERMS:
                setattr(self, name, np.array([getattr(m, name) for m in each], float))
            return
        M0 = model.generalized_mass(0.0)
        Mh = model.generalized_mass(math.pi / 2)
        Mpi = model.generalized_mass(math.pi)
        self.m11 = float(M0[0, 0])
        self.m22 = float(M0[1, 1])
        self.a = float(0.5 * (M0[0, 1] - Mpi[0, 1]))
        self.b = float(0.5 * (M0[0, 1] + Mpi[0, 1]))
        self.j0 = float(M0[2, 2])
        self.jh = float(Mh[2, 2])
        test = 0.7
        Mt = model.generalized_mass(test)
        m12, jy = self.m12(test), self.yaw(test)
        if not (np.isclose(Mt[0, 1], m12, rtol=1e-9, atol=1e-12)
                and np.isclose(Mt[2, 2], jy, rtol=1e-9, atol=1e-12)
                and np.isclose(Mt[0, 0], self.m11) and np.isclose(Mt[1, 1], self.m22)):
            raise ValueError(f'model {model.name!r}: mass matrix is not of the form '
                             'M_12 = a cos(phi) + b, J = J0 cos^2 + J1 sin^2')

    def m12(self, phi, xp=np):
        """Coupling term ``M_12(phi)``."""
        return self.a * xp.cos(phi) + self.b

    def yaw(self, phi, xp=np):
        """Yaw inertia ``J(phi)`` (kg m^2)."""
        c = xp.cos(phi)
        return self.j0 * c * c + self.jh * (1.0 - c * c)


@dataclass
class Wrench:
    """Force (N) at the centre of mass and torque (N m), ``base_link`` frame."""

    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def is_zero(self) -> bool:
        """True when the wrench does nothing."""
        return not (np.count_nonzero(self.force) or np.count_nonzero(self.torque))


def generalized_wrench(phi, wrench: Wrench, L: float, xp=np):
    """Generalised forces ``(Q_x, Q_phi, Q_delta)`` of a body-frame wrench (module doc)."""
    F, T = wrench.force, wrench.torque
    s, c = xp.sin(phi), xp.cos(phi)
    Fx, Fz = F[..., 0], F[..., 2]
    return (Fx * c + Fz * s, L * Fx + T[..., 1], T[..., 2] * c - T[..., 0] * s)


def rates(xp, model: PlantModel, z, u_l, u_r, wrench: Optional[Wrench], mass: 'MassMatrix',
          L: float, ground_pitch_limit: Optional[float], ground=None):
    """Derivative of the 8-wide state ``z`` as 8 components (floats, or arrays of a batch).

    The model's :meth:`~PlantModel.accelerations`, the world position of document 003
    eq. (4), an external wrench through ``M(phi)^-1 Q`` and the ground contact (module
    docstring); ``xp`` is :data:`~mip_control.control.ops.FLOAT` for one robot on floats
    (five to ten times faster than numpy on 8 elements), ``ARRAY`` (or numpy) for arrays.
    ``ground``: a slope or a traction limit (:class:`mip_sim.ground.Ground`; with
    traction ``z`` has 10 components, the wheel's last).
    """
    if ground is not None:
        return ground.rates(xp, model, z, u_l, u_r, wrench, mass, L, ground_pitch_limit)
    if wrench is not None and (acc := pushed(xp, model.accelerations, mass, L, wrench)):
        return tuple(rates_floats(model, mass, z, u_l, u_r, ground_pitch_limit, None, acc))
    x_dot, phi, phi_dot, delta, delta_dot = z[1], z[2], z[3], z[4], z[5]
    x_dd, phi_dd, delta_dd = model.accelerations(xp, x_dot, phi, phi_dot, delta_dot,
                                                 u_l, u_r)
    if wrench is not None:
        qx, qp, qd = generalized_wrench(phi, wrench, L, xp)
        m12 = mass.m12(phi, xp)
        det = mass.m11 * mass.m22 - m12 * m12
        x_dd = x_dd + (mass.m22 * qx - m12 * qp) / det
        phi_dd = phi_dd + (mass.m11 * qp - m12 * qx) / det
        delta_dd = delta_dd + qd / mass.yaw(phi, xp)
    phi_rate = phi_dot
    if ground_pitch_limit is not None and xp.any(xp.abs(phi) >= ground_pitch_limit):
        sg = xp.sign(phi)
        contact = ((xp.abs(phi) >= ground_pitch_limit) & (sg * phi_dd >= 0)
                   & (sg * phi_dot >= 0))
        if xp.any(contact):
            x_dd = xp.where(contact, x_dd + mass.m12(phi, xp) / mass.m11 * phi_dd, x_dd)
            phi_rate = xp.where(contact, 0.0 * phi_dot, phi_dot)
            phi_dd = xp.where(contact, 0.0 * phi_dd, phi_dd)
    return (x_dot, x_dd, phi_rate, phi_dd, delta_dot, delta_dd,
            x_dot * xp.cos(delta), x_dot * xp.sin(delta))


def rate_inputs(model, wrench, mass, L, ground_pitch_limit):
    """``(wrench, mass, L)`` as :func:`rates` wants them: no wrench for a zero one, the
    mass matrix for a wrench or the ground, the height of a wrench (given ones kept)."""
    if wrench is not None and wrench.is_zero():
        wrench = None
    if mass is None and (wrench is not None or ground_pitch_limit is not None):
        mass = MassMatrix(model)
    if L is None and wrench is not None:
        L = model.center_of_mass_height
    return wrench, mass, L


def derivative8(model: PlantModel, state, u, wrench: Optional[Wrench] = None,
                mass: Optional[MassMatrix] = None, L: Optional[float] = None,
                ground_pitch_limit: Optional[float] = None, held: bool = False):
    """Derivative of the 8-wide plant state, shape ``(..., 8)`` (arrays: :func:`rates`).

    Parameters
    ----------
    model : PlantModel
        Supplies the equations of motion (``accelerations``) and ``M(phi)``.
    state : (..., 8) array
    u : (..., 2) array
        Per-wheel actuator input (already saturated).
    wrench : Wrench, optional
        External wrench (broadcast against the batch).
    mass, L : optional
        Cached :class:`MassMatrix` and centre-of-mass height (computed when missing).
    ground_pitch_limit : float, optional
        Apply the ground contact constraint at this ``|phi|`` (rad).
    held : bool
        Body held in the air, wheels free (:meth:`PlantModel.held_derivative`); the base
        does not move, so ``X, Y`` stay and wrench and ground do not apply.
    """
    state = np.asarray(state, float)
    u = np.asarray(u, float)
    if held:
        d = np.empty(state.shape)
        d[..., :6] = model.held_derivative(state[..., :6], u)
        d[..., 6:] = 0.0
        return d
    wrench, mass, L = rate_inputs(model, wrench, mass, L, ground_pitch_limit)
    z = [state[..., i] for i in range(8)]
    out = rates(ARRAY, model, z, u[..., 0], u[..., 1], wrench, mass, L, ground_pitch_limit)
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def _clamp(xp, phi, phi_dot, limit: float):
    """Ground contact after a step: ``phi`` held at ``+-limit``, an outward rate zeroed."""
    out = xp.abs(phi) >= limit
    if not xp.any(out):
        return phi, phi_dot
    sg = xp.sign(phi)
    return (xp.where(out, sg * limit, phi),
            xp.where(out & (sg * phi_dot > 0), 0.0, phi_dot))


def _stage(z, k, h: float, read) -> list:
    """``z + h k``, formed only for the components ``read`` (``None``: all), ``z``'s
    standing in for the others (a derivative that does not read them)."""
    if read is None:
        return [a + h * b for a, b in zip(z, k)]
    s = list(z)
    for i in read:
        s[i] = z[i] + h * k[i]
    return s


def _rk4(f, z, dt: float, read=None) -> list:
    """One classical Runge-Kutta step of ``z' = f(z)`` on a list of components (floats,
    or arrays of a batch: the same sums in the same order either way); ``read``: the
    components ``f`` reads (:func:`_stage`)."""
    h2, h6 = 0.5 * dt, dt / 6.0
    k1 = f(z)
    k2 = f(_stage(z, k1, h2, read))
    k3 = f(_stage(z, k2, h2, read))
    k4 = f(_stage(z, k3, dt, read))
    return [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(z, k1, k2, k3, k4)]


def rk4_step_components(xp, model: PlantModel, z, u_l, u_r, dt: float,
                        wrench: Optional[Wrench], mass: 'MassMatrix', L: float,
                        ground_pitch_limit: Optional[float], ground=None) -> list:
    """One RK4 step of :func:`rates` on the state components ``z``: ``xp = FLOAT`` on
    floats (one robot; without a slope or a slip the same step written out,
    :mod:`mip_sim.rk4_floats`, a wrench's through :func:`~mip_sim.rk4_floats.pushed`),
    ``ARRAY`` on ``(N,)`` arrays (one stacked array, :func:`mip_sim.rk4_arrays.rk4_stacked`)."""
    acc = None if wrench is None else pushed(xp, model.accelerations, mass, L, wrench)
    if not xp.batch and (wrench is None or acc) and (ground is None or ground.grips_flat):
        first = None if ground is None else ground.first_rates(z, u_l, u_r)
        new = rk4_floats(model, mass if ground is None else ground.mass, z, u_l, u_r, dt,
                         ground_pitch_limit, first, acc)
    else:   # (rates reads x', phi, phi', delta, delta'; the ground's: without the dispatch)
        f = rates if ground is None else ground.rates
        new = (rk4_stacked if xp.batch else _rk4)(   # a batch: mip_sim.rk4_arrays
            lambda s: f(xp, model, s, u_l, u_r, wrench, mass, L, ground_pitch_limit), z, dt,
            _READ_WHEEL if len(z) > 8 else _READ)
    if ground_pitch_limit is not None:
        new[2], new[3] = _clamp(xp, new[2], new[3], ground_pitch_limit)
    return new


def rk4_step(model: PlantModel, state, u, dt: float, wrench: Optional[Wrench] = None,
             ground_pitch_limit: Optional[float] = None, mass: Optional[MassMatrix] = None,
             L: Optional[float] = None, held: bool = False):
    """One classical fixed-step Runge-Kutta (RK4) step of :func:`derivative8`: ``state``
    ``(..., 8)``, ``u`` ``(..., 2)`` and ``wrench`` held over the step ``dt`` (s), the ground
    contact at ``ground_pitch_limit`` (rad; ``None``: none); the new ``(..., 8)`` state (a
    new array)."""
    state = np.asarray(state, float)
    u = np.asarray(u, float)
    if held:
        return _rk4(lambda s: [derivative8(model, s[0], u, held=True)], [state], dt)[0]
    wrench, mass, L = rate_inputs(model, wrench, mass, L, ground_pitch_limit)
    z = [state[..., i] for i in range(8)]
    new = rk4_step_components(ARRAY, model, z, u[..., 0], u[..., 1], dt, wrench, mass, L,
                              ground_pitch_limit)
    return np.stack(np.broadcast_arrays(*new), axis=-1)


def rk4_step_floats(model: PlantModel, z, u_l: float, u_r: float, dt: float, wrench,
                    mass: 'MassMatrix', L: float, ground_pitch_limit) -> list[float]:
    """:func:`rk4_step_components` for one robot on Python floats (``z``: 8 floats)."""
    return rk4_step_components(FLOAT, model, z, u_l, u_r, dt, wrench, mass, L, ground_pitch_limit)


def stack_models(models) -> PlantModel:
    """One model of the class of ``models[0]`` whose parameters are ``(N,)`` arrays where the
    robots differ (each model already validated; the equations take floats or arrays)."""
    cls = type(models[0])
    if any(type(m) is not cls for m in models):
        raise ValueError('every robot of a batch must have the same model')
    params = {}
    for name, first in models[0].params.items():
        values = [m.params[name] for m in models]
        if all(v == first for v in values):
            params[name] = first
        elif isinstance(first, str):
            raise ValueError(f"'{name}' must be the same for every robot of a batch")
        else:
            params[name] = np.array(values, float)
    return cls(params)


class Plant:
    """One simulated robot, or ``N``: state, sim time, command hold and timeout, pushes.

    One robot (``initial_state`` of shape ``(8,)``) steps on Python floats, ``N`` robots
    (shape ``(N, 8)``) on ``(N,)`` numpy columns, through the same lines (``xp``:
    :mod:`mip_control.control.ops`), so robot ``k`` of ``N`` is its own one-robot plant.
    Time is kept in integer nanoseconds so that sensor stamps are exact multiples of the
    sensor period; ``N`` robots share the clock and the time a command arrives (its values
    are per robot).

    Parameters
    ----------
    model : PlantModel or sequence of PlantModel
        One model for every robot, or one per robot (:func:`stack_models`).
    physics_rate, sensor_rate : float
        RK4 rate and control/sensor rate (Hz); ``physics_rate / sensor_rate`` is rounded
        to an integer number of substeps (at least 1).
    command_timeout : float
        A command older than this (sim s) is replaced by zero input (0 V for the
        voltage-driven model: the back-emf still brakes). 0 disables the timeout.
    ground_pitch_limit : float
        Pitch (rad) at which the body meets the ground; ``>= pi`` (or ``None``) turns the
        ground off (a free pendulum, e.g. document 000's hanging experiments).
    disturbance_duration : float or (N,) array
        How long (sim s) a disturbance wrench is applied.
    initial_state : (8,) or (N, 8) array
    held : bool
        The body is held upright in the air and the wheels spin free (a motor
        identification experiment, document 000 section 4.2); ``x`` and ``delta`` then
        carry the wheel angles (:meth:`PlantModel.held_derivative`).

    A slope or a traction limit is attached by :func:`mip_sim.ground.attach_ground`
    (``ground``; ``None``: the flat, no-slip ground of the documents).
    drive : DriveConfig, optional
        The non-ideal drive (friction, battery, PWM: :mod:`mip_sim.drive`), kept in
        :attr:`drive` beside the 8-wide state; ``None`` (default) is the ideal drive.
    """

    def __init__(self, model, physics_rate: float = 1000.0, sensor_rate: float = 200.0,
                 command_timeout: float = 0.1, ground_pitch_limit: float = 1.55,
                 disturbance_duration=0.1, initial_state=None, held: bool = False,
                 drive=None):
        state = np.zeros(8) if initial_state is None else np.asarray(initial_state, float)
        self.robots = None if state.ndim == 1 else len(state)
        self.xp = namespace(self.robots)
        self.model = model if isinstance(model, PlantModel) else stack_models(model)
        self.held = held
        self.mass = MassMatrix(model)
        self.L = self.model.center_of_mass_height
        self.period_ns = int(round(1e9 / sensor_rate))
        self.substeps = max(1, int(round(physics_rate / sensor_rate)))
        self.dt = self.period_ns * 1e-9 / self.substeps
        self.command_timeout_ns = int(round(command_timeout * 1e9))
        self.ground_pitch_limit = (None if ground_pitch_limit is None
                                   or ground_pitch_limit >= math.pi
                                   else float(ground_pitch_limit))
        duration_ns = np.round(np.asarray(disturbance_duration, float) * 1e9).astype(np.int64)
        self.disturbance_duration_ns = duration_ns if duration_ns.ndim else int(duration_ns)
        self.t_ns = 0
        self.command_timeouts = 0       # transitions fresh -> timed out
        self.saturated = False
        self.ground = None
        self.drive = None
        if drive is not None:
            self.drive = Drive(drive, self.model, self.xp, self.robots,
                               (rk4_step_components, rates, rk4_step))
        self.reset(state)

    @property
    def t(self) -> float:
        """Sim time (s)."""
        return self.t_ns * 1e-9

    def reset(self, initial_state) -> None:
        """State back to ``initial_state``; clears command and disturbance (time runs on)."""
        self.state = np.array(initial_state, float)
        if self.state.shape != ((8,) if self.robots is None else (self.robots, 8)):
            raise ValueError(f'initial state must be 8 wide for each of {self.robots or 1} '
                             f'robot(s), got shape {self.state.shape}')
        self.u_cmd = None
        self.cmd_time_ns = None
        self.timed_out = False
        shape = self.state.shape[:-1]
        self.wrench = Wrench(np.zeros(shape + (3,)), np.zeros(shape + (3,)))
        self.wrench_end_ns = -1 if self.robots is None else np.full(shape, -1, np.int64)
        self._u = (0.0, 0.0)
        self.accel = self.model.derivative(self.state[..., :6], np.zeros(shape + (2,)))
        if self.ground is not None:
            self.accel = self.ground.reset(self.xp, self, rates)
        if self.drive is not None:
            self.drive.reset(self.xp.unstack(self.state))

    def set_command(self, u) -> None:
        """New actuator command ``(left, right)`` (model units), received at the current
        sim time: two floats, or for ``N`` robots two ``(N,)`` arrays (or floats: all)."""
        left, right = u
        if self.robots is None:
            self.u_cmd = (float(left), float(right))
        else:
            self.u_cmd = (np.array(left, float), np.array(right, float))
        self.cmd_time_ns = self.t_ns

    def apply_disturbance(self, force, torque, robots=None) -> None:
        """A body-frame wrench (force at the centre of mass, torque) from now for
        ``disturbance_duration``; ``robots``: which of ``N`` (a mask; default all)."""
        w, end = self.wrench, self.t_ns + self.disturbance_duration_ns
        if self.robots is None:
            self.wrench = Wrench(np.array(force, float), np.array(torque, float))
            self.wrench_end_ns = end
            return
        on = np.ones(self.robots, bool) if robots is None else np.asarray(robots, bool)
        self.wrench = Wrench(np.where(on[:, None], force, w.force),
                             np.where(on[:, None], torque, w.torque))
        self.wrench_end_ns = np.where(on, end, self.wrench_end_ns)

    def current_input(self):
        """``(left, right)`` input applied now: saturated at the actuator limit, zero when
        missing or timed out."""
        stale = (self.u_cmd is None or (self.command_timeout_ns > 0
                 and self.t_ns - self.cmd_time_ns > self.command_timeout_ns))
        if stale:
            if not self.timed_out and self.u_cmd is not None:
                self.command_timeouts += 1
            self.timed_out = True
            self.saturated = False
            return 0.0, 0.0
        self.timed_out = False
        xp, lim = self.xp, self.model.input_limit
        a, b = self.u_cmd
        self.saturated = bool(xp.any((xp.abs(a) > lim) | (xp.abs(b) > lim)))
        return xp.minimum(xp.maximum(a, -lim), lim), xp.minimum(xp.maximum(b, -lim), lim)

    @property
    def u_applied(self) -> np.ndarray:
        """The input of the last period, ``[left, right]`` (shape ``(2,)`` or ``(N, 2)``)."""
        if self.robots is None:
            return np.array(self._u)
        u = np.empty((self.robots, 2))
        u[:, 0], u[:, 1] = self._u
        return u

    def active_wrench(self, t_ns: int) -> Optional[Wrench]:
        """The wrench acting at ``t_ns`` (``None`` when none; zero for robots without)."""
        on = t_ns < self.wrench_end_ns
        if self.robots is None:
            return self.wrench if on and not self.wrench.is_zero() else None
        if not on.any():
            return None
        w = Wrench(self.wrench.force * on[:, None], self.wrench.torque * on[:, None])
        return None if w.is_zero() else w

    def step_control_period(self) -> None:
        """Advance one sensor period: ``substeps`` RK4 steps with the held input and the
        wrench of each substep's start, then the accelerations at the new sample (for the
        accelerometer).

        One robot on Python floats, ``N`` on numpy columns, both through
        :func:`rk4_step_components` (the same equations, :func:`rates`, and the same sums).
        """
        u_l, u_r = self._u = self.current_input()
        t0 = self.t_ns
        step_ns = self.period_ns // self.substeps
        g, drive, dt = self.ground, self.drive, self.dt     # mip_sim.ground, mip_sim.drive
        z = self.xp.unstack(self.state) if g is None else g.components(self.xp, self.state)
        if drive is not None:               # the driver's volts, held over the period
            u_l, u_r = drive.deliver(z, u_l, u_r, self.period_ns * 1e-9)
        if self.held:
            u = self.u_applied
            for _ in range(self.substeps):
                self.state = (rk4_step(self.model, self.state, u, self.dt, held=True)
                              if self.drive is None else self.drive.held_step(self, u_l, u_r))
            self.t_ns = t0 + self.period_ns
            self.accel = np.zeros(self.state.shape[:-1] + (6,))  # the body rests: the IMU too
            return
        xp, model = self.xp, self.model
        args = (self.mass, self.L, self.ground_pitch_limit)
        pushed = xp.any(t0 < self.wrench_end_ns)   # else no wrench in the whole period
        for i in range(self.substeps):
            wrench = self.active_wrench(t0 + i * step_ns) if pushed else None
            if drive is not None:           # the ground through the drive's steps
                z = drive.free_step(z, u_l, u_r, dt, wrench, args + (g,))
            elif g is None:
                z = rk4_step_components(xp, model, z, u_l, u_r, dt, wrench, *args)
            else:
                z = g.step(xp, model, z, u_l, u_r, dt, wrench, *args)
        self.t_ns = t0 + self.period_ns
        wrench = self.active_wrench(self.t_ns) if pushed else None
        ul, ur = (u_l, u_r) if drive is None else drive.applied
        now = rates(xp, model, z, ul, ur, wrench, *args, g)[:6]
        self.state, self.accel = xp.stack(z[:8]), xp.stack(now)

    def on_ground(self):
        """True where the body rests on the ground."""
        if self.ground_pitch_limit is None:
            return np.zeros(self.state.shape[:-1], bool)
        return np.abs(self.state[..., 2]) >= self.ground_pitch_limit - 1e-12
