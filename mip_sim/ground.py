"""Ground of the simulated robot: a slope along the heading and a traction limit (no rclpy).

Both are plant parameters (``ground.slope``, ``ground.grip``), off by default: without
them :class:`~mip_sim.integrator.Plant` integrates the documents' flat, no-slip model
untouched. Written on an ``xp`` namespace (:mod:`mip_control.control.ops`) like the
integrator: one robot on floats, ``N`` robots on ``(N,)`` arrays, the same operations.

Slope
-----
The ground rises by ``alpha`` ahead of the robot, whichever way it heads (a slope in the
sagittal plane; its yaw turns about the slope normal). ``x`` is the distance rolled along
the slope, ``phi`` stays the pitch against the vertical (what the IMU, the estimator and
the controllers mean by pitch), so the body is pitched by ``psi = phi + alpha`` against
the slope normal. Everything kinematic -- the mass matrix, the centrifugal and yaw terms,
the motor, a pushing wrench -- is the model's own in the slope frame, evaluated at
``psi``; only gravity turns (the fallen body's ground contact stays at ``|phi| =
ground_pitch_limit``, the integrator's fall model, not the slope's surface). With the
potential ``U = m_t g sin(alpha) x + m g L cos(phi)`` (document 003, eq. 14, with ``g``
rotated; document 000's Newtonian (4.38)-(4.39) with the weight resolved along and across
the slope give the same) the generalised forces on ``q = [x, phi]`` beyond the flat
model's ``m g L sin(psi)`` are::

    Q_x   = -m_t g sin(alpha)
    Q_phi =  m g L (sin(phi) - sin(psi))

added through ``M(psi)^-1`` as an external wrench is (:mod:`mip_sim.integrator`).
``m_t`` is the mass the weight and the ground act on (body and both wheels, not the
rotors' reflected inertia), ``m g L`` the body's pendulum term (:func:`ground_masses`).

Traction
--------
The wheels (their common mode: both wheels together) grip while the tangential contact
force ``F`` stays within ``mu N``. The no-slip model is the constrained form of the
unconstrained one in ``[x, s, phi]``, ``s = r theta_w`` the distance the wheel surface
turned (:class:`~mip_sim.integrator.MassMatrix` ``M_12 = a cos + b``)::

    m_t x''  + a cos(psi) phi''            = a sin(psi) phi'^2 + Q_x + F
    J_s s''  + b phi''                      = C / r - F
    a cos(psi) x'' + b s'' + M_22 phi''     = f_phi

with ``J_s = M_11 - m_t`` (wheels and rotors turning), ``C`` the wheel torque sum and
``f_phi`` the model's pitch force, both read from the model's own accelerations at the
wheel speed ``s'`` (``C = r (f_1 - a sin(psi) phi'^2)``, ``f = M (x'', phi'')`` of the
model); with ``x = s`` the constraint force ``F`` cancels and the model is back. The
extra state is ``s, s'`` (the wheel apart from the travel); the encoders read the wheel.

Stick-slip in the fixed step: at the start of each RK4 step a sticking robot computes the
force that keeps it sticking (the model's no-slip accelerations in the first line above);
within ``mu N`` it sticks (``x'' = s''``, the model's, so ``x' = s'`` stays exact), beyond
it slips with ``F = mu N`` in that force's direction; a slipping robot has ``F = -mu N
sign(x' - s')``. When the relative speed reaches zero within a step, grip is restored by
the contact impulse along ``(1, -1, 0)`` that makes ``x' = s'`` (an inelastic catch: it
only takes energy; never on ice, ``mu = 0``, which has no friction to hold the tyre). The
work of the sliding friction and of the catches is :attr:`Ground.slip_work` (J, ``<= 0``).
The drive's friction and gears compose with it (:meth:`mip_sim.drive.Drive.free_step`).
The normal force is static, ``N = m_t g cos(alpha)``: near upright
the body's vertical acceleration is second order in the pitch (``L phi'^2``, ``L phi
phi''``), and an explicit ``N`` keeps the friction from depending on the accelerations
it changes (no implicit solve per stage).

Left out: per-wheel (differential) slip -- the yaw still rolls -- tyre compliance and
rolling resistance.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Mapping

import numpy as np

from mip_control.parameters.spec import ParameterError
from mip_sim.integrator import generalized_wrench, rk4_step_components
from mip_sim.rk4_floats import pushed, pushed_qx, rates_floats, stage

__all__ = ['ground_masses', 'stall_torque', 'standing_lean', 'check_ground', 'Ground',
           'attach_ground']


def ground_masses(model) -> tuple[Any, Any]:
    """``(m_t, m g L)`` of a model: the mass the weight and the ground act on (body and
    both wheels, kg) and the body's pendulum coefficient (N m); floats, or arrays of a
    stacked batch model."""
    p = model.params
    if model.name == 'mip':                       # document 000, Table 4.1
        return (2 * p['pendulum.M_W'] + p['pendulum.M_P'],
                p['pendulum.M_P'] * p['pendulum.g'] * p['pendulum.L'])
    if model.name == 'twsbt':                     # document 003, eqs. (9), (14)
        return (p['rider.m_P'] + 2 * p['wheel.m_w'],
                p['rider.m_P'] * p['g'] * p['rider.height'] / 2)
    raise ValueError(f"model {model.name!r}: the ground (ground.slope, ground.grip) needs "
                     'its translating mass; only mip and twsbt have one')


def stall_torque(model) -> float:
    """Largest wheel torque sum of both motors at rest (N m): ``2 limit dC/du``, from the
    model's input map (``G[0, 0] r``: ``K_t`` per volt for document 000, ``1 / rho`` for
    003)."""
    G = model.mechanical_linearization(0.0)[3]
    return 2 * model.input_limit * float(G[0, 0]) * model.wheel_radius


def standing_lean(model, slope: float) -> tuple[float, float]:
    """``(lean, C)`` that hold the robot still on ``slope``: the wheel torque sum ``C = m_t g
    r sin(alpha)`` against the weight along the slope, and the pitch where the body's
    weight balances its reaction, ``m g L sin(phi) = C`` (``sin(phi) = m_t r sin(alpha) /
    (m L)``; NaN where no pitch does)."""
    m_t, mgl = ground_masses(model)
    C = m_t * model.gravity * model.wheel_radius * math.sin(slope)
    ratio = C / mgl
    return (math.asin(ratio) if abs(ratio) <= 1 else math.nan), C


def check_ground(params: Mapping[str, Any], model, source: str = 'plant_sim') -> None:
    """Refuse a ground the robot cannot stand on, in one line (:class:`ParameterError`).

    The criteria, for ``alpha = ground.slope``: ``tan|alpha| <= ground.grip`` (else the
    robot slides down whatever the wheels do); the wheel torque that holds it, ``m_t g r
    sin|alpha|``, within the stall torque of both motors (:func:`stall_torque`); and a lean
    that balances that torque (:func:`standing_lean`) short of ``ground_pitch_limit``.
    """
    slope, grip = float(params.get('ground.slope', 0.0)), float(params.get('ground.grip',
                                                                           math.inf))
    if grip < 0:
        raise ParameterError(f"{source}: parameter 'ground.grip' must be >= 0, got {grip:g}")
    if slope == 0.0:
        return
    need = math.tan(abs(slope))
    if need > grip:
        raise ParameterError(f"{source}: ground.slope = {slope:g} rad needs ground.grip >= "
                             f'tan(slope) = {need:.3g}, got {grip:g}: the robot would slide '
                             'down')
    lean, C = standing_lean(model, slope)
    stall = stall_torque(model)
    if abs(C) > stall:
        raise ParameterError(f'{source}: ground.slope = {slope:g} rad needs a wheel torque of '
                             f'{abs(C):.3g} N m to hold the robot, more than the stall '
                             f'torque of both motors ({stall:.3g} N m)')
    limit = float(params.get('ground_pitch_limit', math.pi))
    if not abs(lean) < min(limit, math.pi / 2):
        raise ParameterError(f'{source}: ground.slope = {slope:g} rad: no upright lean '
                             'balances the wheel torque that holds the robot there')


class Ground:
    """The slope and traction of one robot or ``N`` (module docstring).

    Parameters
    ----------
    model : PlantModel
        The plant's model (a stacked one for ``N`` robots).
    mass : MassMatrix
        Its mass matrix (:class:`~mip_sim.integrator.MassMatrix`).
    slope, grip : float or (N,) array
        ``ground.slope`` (rad) and ``ground.grip`` (``inf``: no slip).
    robots : int or None
    """

    def __init__(self, model, mass, slope, grip, robots: int | None = None):
        one = robots is None

        def each(v):
            v = np.broadcast_to(np.asarray(v, float), (1 if one else robots,))
            return float(v[0]) if one else np.array(v)
        self.slope, self.grip = each(slope), each(grip)
        self.sloped = bool(np.any(self.slope != 0))
        self.traction = bool(np.any(np.isfinite(self.grip)))
        m_t, mgl = ground_masses(model)
        self.m_t, self.mgl = each(m_t), each(mgl)
        g = each(model.gravity)
        self.gx = -self.m_t * g * np.sin(self.slope)          # Q_x of the slope
        if one:
            self.gx = float(self.gx)
        if one:                     # Python floats on the one-robot path (numpy's scalars
            mass = copy.copy(mass)  # are slower, the same doubles)
            for name in ('m11', 'm22', 'a', 'b', 'j0', 'jh'):
                setattr(mass, name, float(getattr(mass, name)))
        self.mass = mass
        self.j_s = mass.m11 - self.m_t                        # wheels and rotors turning
        self.friction = self.grip * self.m_t * g * np.cos(self.slope)   # mu N
        # the friction a slipping wheel feels (a robot without a limit never slips)
        self.sliding = np.where(np.isfinite(self.friction), self.friction, 0.0)
        if one:
            self.j_s, self.friction = float(self.j_s), float(self.friction)
            self.sliding = float(self.sliding)
        shape = () if one else (robots,)
        self.slipping = False if one else np.zeros(shape, bool)
        self.direction = 0.0 if one else np.zeros(shape)     # sign of F while slipping
        self.wheel = None                                    # [s, s'] under traction
        self.need = 0.0
        self.want_need = False                               # rates computes need (settle)
        self._first = None                                   # settle's evaluation, reused
        self._staged = None                                  # the drive's, in settle
        self.slip_work = 0.0 if one else np.zeros(shape)     # J, <= 0: sliding and catches

    # -- the rates ---------------------------------------------------------------------
    @property
    def grips_flat(self) -> bool:
        """One robot on flat ground whose tyre grips (traction on), its rates the model's
        at the wheel's speed (:func:`mip_sim.rk4_floats.rk4_floats` steps it)."""
        return (not self.sloped and self.traction and not self.slipping
                and not self.want_need)

    def first_rates(self, z, u_l, u_r):
        """:meth:`settle`'s evaluation when it was at ``z`` with these inputs (else
        ``None``), used once, as :meth:`rates` uses it."""
        first, self._first = self._first, None
        if first is not None and first[0] is z and first[1] is u_l and first[2] is u_r:
            return first[3]
        return None

    def external(self, xp, phi, psi, wrench, L):
        """Generalised forces beyond the model's, ``(Q_x, Q_phi, Q_delta)`` or ``None``: a
        wrench (its body frame pitched by ``psi`` to the slope) and the slope's gravity."""
        q = None
        if wrench is not None:
            q = generalized_wrench(psi, wrench, L, xp)
        if self.sloped:
            gp = self.mgl * (xp.sin(phi) - xp.sin(psi))
            q = (self.gx, gp, 0.0) if q is None else (q[0] + self.gx, q[1] + gp, q[2])
        return q

    def rates(self, xp, model, z, u_l, u_r, wrench, mass, L, limit, accel=False):
        """Derivative of ``z`` (8 components, 10 with traction: the wheel's ``s, s'``);
        ``accel``: only the accelerations ``[s'', phi'', delta'', x'']`` of a gripping
        robot (traction, none slipping: the drive's response, :mod:`mip_sim.drive`), the
        same numbers as those components of the derivative."""
        first, self._first = self._first, None
        if first is not None and first[0] is z and first[1] is u_l and first[2] is u_r:
            return first[3]                 # the same evaluation as settle's (the same z)
        acc = None if wrench is None else pushed(xp, model.accelerations, self.mass, L, wrench)
        if not xp.batch and (wrench is None or acc) and self.grips_flat:
            if not accel:       # one robot gripping on flat ground: the lines below, written
                return rates_floats(model, self.mass, z, u_l, u_r, limit, None, acc)   # out
            staged = stage(acc or model.accelerations, self.mass, limit, z[9], z[2], z[3],
                           z[5], u_l, u_r)
            if self._staged is None or self._staged[0] is not z:   # the first at this z
                self._staged = (z, u_l, u_r, staged)
            x_dd, _, phi_dd, delta_dd = staged
            return [x_dd, phi_dd, delta_dd, x_dd]
        mass, sloped = self.mass, self.sloped
        x_dot, phi, phi_dot, delta, delta_dot = z[1], z[2], z[3], z[4], z[5]
        psi = phi + self.slope if sloped else phi
        v_w = z[9] if self.traction else x_dot
        x_dd0, phi_dd0, delta_dd = model.accelerations(xp, v_w, psi, phi_dot, delta_dot,
                                                       u_l, u_r)
        x_dd, phi_dd = x_dd0, phi_dd0
        m12 = None                                  # M_12(psi), where it is needed
        if wrench is not None or sloped:
            qx, qp, qd = self.external(xp, phi, psi, wrench, L)
            m12 = mass.m12(psi, xp)
            det = mass.m11 * mass.m22 - m12 * m12
            x_dd = x_dd + (mass.m22 * qx - m12 * qp) / det
            phi_dd = phi_dd + (mass.m11 * qp - m12 * qx) / det
            delta_dd = delta_dd + qd / mass.yaw(psi, xp)
        else:
            qx, qp = 0.0, 0.0
        phi_rate = phi_dot
        contact = False
        # (one robot: the comparison itself, without the namespace's calls)
        if limit is not None and (xp.any(xp.abs(phi) >= limit) if xp.batch
                                  else abs(phi) >= limit):
            sg = xp.sign(phi)
            contact = ((xp.abs(phi) >= limit) & (sg * phi_dd >= 0) & (sg * phi_dot >= 0))
            if xp.any(contact):
                m12 = mass.m12(psi, xp) if m12 is None else m12
                x_dd = xp.where(contact, x_dd + m12 / mass.m11 * phi_dd, x_dd)
                phi_rate = xp.where(contact, 0.0 * phi_dot, phi_dot)
                phi_dd = xp.where(contact, 0.0 * phi_dd, phi_dd)
        slipping = self.traction and (xp.any(self.slipping) if xp.batch else self.slipping)
        if accel and not (slipping or self.want_need):
            return [x_dd, phi_dd, delta_dd, x_dd]
        X_dot, Y_dot = x_dot * xp.cos(delta), x_dot * xp.sin(delta)
        if not self.traction:
            return (x_dot, x_dd, phi_rate, phi_dd, delta_dot, delta_dd, X_dot, Y_dot)
        if not (slipping or self.want_need):        # gripping: the wheel rolls with x
            return (x_dot, x_dd, phi_rate, phi_dd, delta_dot, delta_dd, X_dot, Y_dot, v_w,
                    x_dd)
        s_dd = x_dd
        out = [x_dot, x_dd, phi_rate, phi_dd, delta_dot, delta_dd, X_dot, Y_dot]
        c_psi, s_psi = mass.a * xp.cos(psi), mass.a * xp.sin(psi) * (phi_dot * phi_dot)
        # the contact force the no-slip accelerations take (for begin_step)
        self.need = self.m_t * x_dd + c_psi * phi_dd - s_psi - qx
        if slipping:
            m12 = mass.m12(psi, xp) if m12 is None else m12
            f1 = mass.m11 * x_dd0 + m12 * phi_dd0          # the model's forces, no wrench
            f2 = m12 * x_dd0 + mass.m22 * phi_dd0
            F = self.direction * self.sliding
            fx = s_psi + qx + F
            fw = f1 - s_psi - F                            # C / r - F
            fp = f2 + qp
            red = mass.m22 - c_psi * c_psi / self.m_t - mass.b * mass.b / self.j_s
            p_dd = (fp - c_psi * fx / self.m_t - mass.b * fw / self.j_s) / red
            p_dd = xp.where(contact, 0.0 * p_dd, p_dd)
            sx_dd = (fx - c_psi * p_dd) / self.m_t
            sw_dd = (fw - mass.b * p_dd) / self.j_s
            out[1] = xp.where(self.slipping, sx_dd, x_dd)
            out[3] = xp.where(self.slipping, p_dd, phi_dd)
            s_dd = xp.where(self.slipping, sw_dd, x_dd)
        if accel:
            return [s_dd, out[3], delta_dd, out[1]]
        out += [v_w, s_dd]
        return tuple(out)

    # -- stick and slip, once per step ---------------------------------------------------
    def components(self, xp, state) -> list:
        """The plant state as components, with the wheel's ``s, s'`` under traction."""
        z = xp.unstack(state)
        if self.traction:
            if self.wheel is None:
                self.wheel = [z[0], z[1]]
            z += self.wheel
        return z

    def reset(self, xp, plant, rates):
        """Wheel back on the travel, gripping; the accelerations at rest input."""
        self.wheel = None
        self.slipping = xp.where(self.slipping, False, self.slipping)
        self.direction = 0.0 * self.direction
        self.slip_work = 0.0 * self.slip_work
        z = self.components(xp, plant.state)
        return xp.stack(rates(xp, plant.model, z, 0.0, 0.0, None, plant.mass, plant.L,
                              plant.ground_pitch_limit, self)[:6])

    def step(self, xp, model, z, u_l, u_r, dt, wrench, mass, L, limit) -> list:
        """One RK4 step of the plant (:func:`~mip_sim.integrator.rk4_step_components`)
        with the contact chosen at its start (the no-slip contact force ``need`` of the
        derivative there), then the catch of a slip that ended."""
        if not self.traction:
            return rk4_step_components(xp, model, z, u_l, u_r, dt, wrench, mass, L, limit,
                                       self)
        self.slip_direction(xp, z)
        self.settle(xp, model, z, u_l, u_r, wrench, mass, L, limit)
        new = rk4_step_components(xp, model, z, u_l, u_r, dt, wrench, mass, L, limit, self)
        new, _ = self.catch(xp, z, new, dt)
        self.wheel = new[8:]
        return new

    def settle(self, xp, model, z, u_l, u_r, wrench, mass, L, limit) -> bool:
        """Grip or slip for the step from ``z`` with inputs ``u_l, u_r`` (:meth:`begin_step`
        on the no-slip contact force there); True when some robot broke away."""
        if not xp.batch:                # one robot: the lines below on its bools
            if self.slipping:
                return False
            acc = None if wrench is None else pushed(xp, model.accelerations, self.mass, L,
                                                     wrench)
            if (wrench is None or acc) and not self.sloped:     # rates' lines, written out
                # (the drive's accelerations at these inputs, when it evaluated them: a
                # zero input may be a signed zero, so not then)
                at, self._staged = self._staged, None
                staged = (at[3] if at is not None and at[0] is z and u_l == at[1] != 0.0
                          and u_r == at[2] != 0.0 else None)
                first = rates_floats(model, self.mass, z, u_l, u_r, limit, staged, acc)
                m = self.mass
                self.need = (self.m_t * first[1] + m.a * math.cos(z[2]) * first[3]
                             - m.a * math.sin(z[2]) * (z[3] * z[3])
                             - pushed_qx(acc, z[2]))
            else:
                self.want_need = True
                first = self.rates(xp, model, z, u_l, u_r, wrench, mass, L, limit)
                self.want_need = False
            if abs(self.need) > self.friction:
                self.slipping, self.direction = True, xp.sign(self.need)
                return True
            self._first = (z, u_l, u_r, first)
            return False
        stuck = xp.not_(self.slipping)
        if not xp.any(stuck):
            return False
        self.want_need = True
        first = self.rates(xp, model, z, u_l, u_r, wrench, mass, L, limit)
        self.want_need = False
        before = self.slipping
        self.begin_step(xp, stuck, self.need)
        broke = bool(xp.any(xp.not_(before) & self.slipping))
        # no robot changed its contact: the step's first RK4 stage is this evaluation
        self._first = None if broke else (z, u_l, u_r, first)
        return broke

    def catch(self, xp, z, new, dt):
        """After the step from ``z`` to ``new``: the work of the sliding friction
        (:attr:`slip_work`, trapezoid of ``F (x' - s')``), then :meth:`end_step`;
        ``(new, changed)``, ``changed`` True when some robot gripped again."""
        slipping = self.slipping
        if not xp.any(slipping):
            return new, False
        F = self.direction * self.sliding
        work = 0.5 * dt * F * ((z[1] - z[9]) + (new[1] - new[9]))
        self.slip_work = self.slip_work + xp.where(slipping, work, 0.0)
        new = self.end_step(xp, new)
        return new, bool(xp.any(slipping & xp.not_(self.slipping)))

    def begin_step(self, xp, stuck, need) -> None:
        """A sticking robot slips where the no-slip contact force ``need`` (``m_t x'' + a
        cos(psi) phi'' - a sin(psi) phi'^2 - Q_x``) exceeds ``mu N``."""
        breaks = stuck & (xp.abs(need) > self.friction)
        if xp.any(breaks):
            self.slipping = xp.where(breaks, True, self.slipping)
            self.direction = xp.where(breaks, xp.sign(need), self.direction)

    def slip_direction(self, xp, z) -> None:
        """A slipping robot's friction opposes its contact speed ``x' - s'``."""
        if xp.any(self.slipping):
            rel = z[1] - z[9]
            self.direction = xp.where(self.slipping & (rel != 0), -xp.sign(rel),
                                      self.direction)

    def end_step(self, xp, z) -> list:
        """After a step: a slipping robot whose contact speed reached zero (or turned)
        grips again, through the inelastic impulse that makes ``x' = s'``."""
        if not xp.any(self.slipping):
            return z
        rel = z[1] - z[9]
        # (ice, mu = 0, never grips: it has no friction to hold the tyre)
        catch = self.slipping & (self.direction * rel >= 0) & (self.friction > 0)
        if not xp.any(catch):
            return z
        psi = z[2] + self.slope if self.sloped else z[2]
        ac, b = self.mass.a * xp.cos(psi), self.mass.b
        m_t, j_s = self.m_t, self.j_s
        # M_u y = (1, -1, 0): the velocity change per unit impulse
        y3 = (b / j_s - ac / m_t) / (self.mass.m22 - ac * ac / m_t - b * b / j_s)
        y1, y2 = (1.0 - ac * y3) / m_t, (-1.0 - b * y3) / j_s
        J = -rel / (y1 - y2)
        self.slip_work = self.slip_work + xp.where(catch, 0.5 * J * rel, 0.0)
        z = list(z)
        new_x = z[1] + J * y1
        z[1] = xp.where(catch, new_x, z[1])
        z[9] = xp.where(catch, new_x, z[9])
        z[3] = xp.where(catch, z[3] + J * y3, z[3])
        self.slipping = xp.where(catch, False, self.slipping)
        self.direction = xp.where(catch, 0.0, self.direction)
        return z

    # -- what a test or a report wants -------------------------------------------------
    def momentum(self, xp, z):
        """Horizontal (along-slope) momentum of the whole robot's centre of mass,
        ``m_t x' + a cos(psi) phi'`` (kg m/s)."""
        psi = z[2] + self.slope if self.sloped else z[2]
        return self.m_t * z[1] + self.mass.a * xp.cos(psi) * z[3]

    def energy(self, model, z):
        """Mechanical energy (J) of the unconstrained robot: the model's with the wheel
        turning apart (``J_s``, ``b``) and the slope's potential ``m_t g sin(alpha) x``."""
        z = [np.asarray(c, float) for c in z]
        psi = z[2] + self.slope
        wheel = np.zeros(np.broadcast(*z).shape + (6,))
        wheel[..., 2], wheel[..., 5] = psi, z[5]
        rest = model.energy(wheel) - self.mgl * np.cos(psi)     # yaw only
        v_w = z[9] if len(z) > 9 else z[1]
        ac = self.mass.a * np.cos(psi)
        T = (0.5 * self.m_t * z[1] ** 2 + 0.5 * self.j_s * v_w ** 2 + ac * z[1] * z[3]
             + self.mass.b * v_w * z[3] + 0.5 * self.mass.m22 * z[3] ** 2)
        return T + rest + self.mgl * np.cos(z[2]) - self.gx * z[0]


def attach_ground(plant, slope=0.0, grip=math.inf):
    """Give ``plant`` (:class:`~mip_sim.integrator.Plant`) the slope and grip (floats, or
    ``(N,)`` arrays), and reset it to its state; without either (slope 0, grip ``inf``)
    or for a held body it keeps the documents' ground. Returns ``plant``."""
    if plant.held or not (np.any(np.asarray(slope) != 0) or np.any(np.isfinite(grip))):
        return plant
    plant.ground = Ground(plant.model, plant.mass, slope, grip, plant.robots)
    plant.reset(plant.state)
    return plant
