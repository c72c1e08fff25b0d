"""Gear backlash of the non-ideal drive (:mod:`mip_sim.drive`): free play between motor and
wheel (no rclpy).

Per wheel, referred to the wheel: the motor side has the reflected rotor inertia
``J = eta_g K_g^2 J_m`` (document 000 eq. 4.13) or ``J_m / rho^2`` (document 003 eq. 12) and
its own speed ``w_m`` relative to the body; ``g`` is the motor angle less the wheel's,
within ``[-b/2, b/2]`` (``b`` = ``drive.backlash``). The model's equations lump the motor
inertia into the wheel, which is exact while the gear is in contact (``w_m = w``):

* **in contact** at the wall ``s = sign(g)`` while the motor pushes the wheel that way:
  the transmitted torque ``F = tau_m - J a_rotor`` (``tau_m = k u - c_m w_m`` the motor's
  torque, ``c_m`` its back-emf or viscous coefficient, ``a_rotor`` the rotor's acceleration
  as the model lumps it: ``w'`` for document 003, ``x''/r`` for document 000) has the sign
  of ``s``; when it changes sign the gear separates;
* **in the gap** the wheel gets no motor torque (the model's motor term is cancelled
  through its inputs, in the common mode and in the yaw equation) and not the motor's
  inertia (a torque ``J w'`` on the lumped wheel, solved with the wheel's own response:
  ``T = J a / (1 - J W_ii)``, held over the physics step); the rotor spins on its own in space,
  ``J (w_m + phi')' = k u - c_m w_m``, integrated exactly over the step with the step's mean
  pitch rate, ``g`` with the trapezoid of ``w_m - w``;
* **contact restored** when ``|g|`` reaches ``b/2``: an inelastic, momentum-conserving
  impact, an impulse pair ``P = (w_m - w) / (W'_ii + 1/J)`` between motor and wheel
  (``W'_ii = W_ii / (1 - J W_ii)`` the wheel's inverse effective inertia without the
  motor), after which both turn at one speed; it removes
  ``(w_m - w)^2 / (2 (W'_ii + 1/J))`` of kinetic energy and adds none. The other wheel's
  freedom is not taken into the impact's effective inertia (its response is the model's).

With document 000's yaw equation as printed (4.40: the body's ``J_Pdelta`` alone) the
impacts' momentum goes into a yaw without the wheels' or rotors' inertia;
``yaw_equation: physical`` (:mod:`mip_control.models.mip`) has both and the back-emf, and
the gap's inputs cancel that back-emf too.

Document 000 lumps the rotor inertia on the wheel's absolute angle (``J_eq`` of eq. 4.13
in ``beta`` of 4.44, and in ``J_y`` of the physical yaw), not on its motion relative to
the body, so for ``mip`` the wheel keeps the lumped inertia in the gap (``W'_ii = W_ii``)
and the motor side's own inertia only times the motor's free motion and the impact.

The wheels start in the middle of the gap with the motor at the wheel's speed. One text
for one robot (floats) and ``N`` (arrays).
"""
from __future__ import annotations

import numpy as np

__all__ = ['Backlash', 'motor_side']


def motor_side(model):
    """``(J, c_m)``: reflected motor inertia (kg m^2) and the motor's speed coefficient
    (N m s/rad) at the wheel: back-emf ``kt K_g K_e`` for document 000 (eq. 4.12), the
    motor's viscous friction ``psi / rho^2`` for document 003 (eq. 6)."""
    p = model.params
    if model.input_unit == 'V':
        return p['gear.eta_g'] * p['gear.K_g'] ** 2 * p['motor.J_m'], model.motor.damping
    rho = p['drive.rho']
    return p['drive.J_m'] / rho ** 2, p['drive.psi'] / rho ** 2


class Backlash:
    """The backlash state of a :class:`~mip_sim.drive.Drive` (one robot or ``N``)."""

    def __init__(self, width, model, xp, robots, k):
        self.xp, self.robots, self.k = xp, robots, k
        self.half = 0.5 * (width if robots is None else np.asarray(width, float))
        self.on = self.half > 0
        self.J, self.c = motor_side(model)
        # the yaw equation's speed term: document 000's (4.40) has none, its
        # ``yaw_equation: physical`` (and document 003) the back-emf on w_R - w_L
        printed = model.input_unit == 'V' and getattr(model, 'yaw_equation',
                                                      'document') != 'physical'
        self.c_yaw = 0.0 if printed else self.c
        # document 003 lumps the rotor on the wheel's motion relative to the body (eq. 13),
        # which the gap can take off again; document 000 lumps it on the wheel's absolute
        # angle (J_eq of eq. 4.13 in beta of 4.44): there the wheel keeps it in the gap
        self.relative = model.input_unit != 'V'

    def reset(self, wl, wr) -> None:
        """Both gears in the middle of their gap, the motors at the wheels' speeds."""
        xp = self.xp
        zero = 0.0 * wl
        self.gap = [zero, zero]
        self.free = [xp.where(self.on, True, False) for _ in range(2)]
        self.motor_speed = [wl, wr]
        self.motor_angle = [zero, zero]
        self.u = (zero, zero)

    def _inputs(self, fl, fr):
        """The inputs that give the wheels in contact their motor's torque and the free
        ones none, in the model's common mode (with the motor's speed term) and in its
        yaw equation (document 000's (4.40) has no back-emf: ``c_yaw = 0``; with
        ``yaw_equation: physical`` it has, ``c_yaw = c_m``)."""
        xp, k, c, cy = self.xp, self.k, self.c, self.c_yaw
        (ul, ur), (wl, wr) = self.u, self.w
        if not xp.any(fl | fr):
            return ul, ur
        cl = xp.where(fl, 0.0, k * ul - c * wl)
        cr = xp.where(fr, 0.0, k * ur - c * wr)
        yl = xp.where(fl, 0.0, k * ul - cy * wl)
        yr = xp.where(fr, 0.0, k * ur - cy * wr)
        total = (cl + cr + c * (wl + wr)) / k
        diff = (yr - yl + cy * (wr - wl)) / k
        both = xp.not_(fl) & xp.not_(fr)         # in contact: the motors' own inputs
        return xp.where(both, ul, 0.5 * (total - diff)), xp.where(both, ur, 0.5 * (total + diff))

    def wheel_inputs(self, u_l, u_r, wl, wr, pitch_rate):
        """The input the wheels' equations see (:meth:`_inputs`)."""
        self.u, self.w, self.pitch_rate = (u_l, u_r), (wl, wr), pitch_rate
        self.wheel_u = self._inputs(*self.free)
        return self.wheel_u

    def before(self, a_l, a_r, W, stuck, pitch_acc):
        """Separation and the gap's inertia: ``(du_l, du_r, a_l, a_r)``, the input changes
        of the wheels (model units) and their relative accelerations with them.

        ``W``: the drive's 2x2 response, or a callable that gives it (one robot, no wheel
        stuck: the accelerations returned are then not used where nothing separated and
        no wheel is in the gap, and ``W`` is not asked for)."""
        xp, k, J, c = self.xp, self.k, self.J, self.c
        (ul, ur), (ml, mr) = self.u, self.motor_speed
        # the rotor's acceleration in the model's lumping: relative to the body (document
        # 003), or the wheel's absolute one (document 000: x''/r = w'' + phi'')
        body = 0.0 if self.relative else pitch_acc
        apart = []
        for i, (u, m, a) in enumerate(((ul, ml, a_l), (ur, mr, a_r))):
            if not (xp.batch or self.on and not self.free[i]):
                apart.append(False)             # one robot: a gear already apart (or none)
                continue
            s = xp.sign(self.gap[i])
            force = k * u - c * m - J * (xp.where(stuck[i], 0.0, a) + body)
            apart.append(self.on & xp.not_(self.free[i]) & (s * force < 0.0))
        dl = dr = 0.0
        moved = xp.any(apart[0] | apart[1])
        if moved:                                   # teeth just apart: the inputs change
            self.free = [self.free[0] | apart[0], self.free[1] | apart[1]]
            nl, nr = self._inputs(*self.free)
            dl, dr = nl - self.wheel_u[0], nr - self.wheel_u[1]
        # in the gap (and slipping): the lumped wheel less the motor's inertia
        fl = self.free[0] & xp.not_(stuck[0])
        fr = self.free[1] & xp.not_(stuck[1])
        gap = self.relative and xp.any(fl | fr)
        if callable(W):
            if not (moved or gap):
                return dl, dr, a_l, a_r
            W = W()
        w11, w12, w21, w22 = W
        a_l, a_r = a_l + k * (w11 * dl + w12 * dr), a_r + k * (w21 * dl + w22 * dr)
        if not gap:
            return dl, dr, a_l, a_r
        til = xp.where(fl, J * a_l / (1.0 - J * w11), 0.0)
        tir = xp.where(fr, J * a_r / (1.0 - J * w22), 0.0)
        return (dl + til / k, dr + tir / k, a_l + w11 * til + w12 * tir,
                a_r + w21 * til + w22 * tir)

    def after(self, new, nl, nr, dt: float, resp, r: float, h: float, vel=(1, 3, 5)):
        """The motors over the step, the gap, and the impacts: the new state components
        and relative speeds (``vel``: the velocity components of the response, the
        wheel's first, :attr:`Drive.vel`)."""
        xp, k, J, c = self.xp, self.k, self.J, self.c
        if not xp.any(self.free[0] | self.free[1]):          # all in contact
            ml, mr = self.motor_speed
            self.motor_angle = [self.motor_angle[0] + 0.5 * dt * (ml + nl),
                                self.motor_angle[1] + 0.5 * dt * (mr + nr)]
            self.motor_speed = [nl, nr]
            return new, nl, nr
        _, _, (w11, _, _, w22), gl, gr = resp
        if getattr(self, '_dt', None) != dt:
            self._dt = dt
            self._decay = xp.exp(-c * dt / J)
            self._gain = xp.where(c > 0, (1.0 - self._decay) / xp.maximum(c, 1e-300), dt / J)
        decay, gain = self._decay, self._gain        # of the rotor's speed and of k u
        out = list(new)
        pulses = []
        q0, q1 = self.pitch_rate, new[3]
        for i, (u, w0, n, wii) in enumerate(((self.u[0], self.w[0], nl, w11),
                                              (self.u[1], self.w[1], nr, w22))):
            m0 = self.motor_speed[i]
            # the rotor turns in space: J (w_m + phi')' = k u - c w_m, phi' over the step
            # taken as its mean
            q = 0.5 * (q0 + q1)
            free = (m0 + q0) * decay + (k * u + c * q) * gain - q1
            m1 = xp.where(self.free[i], free, n)
            gap = self.gap[i] + xp.where(self.free[i], 0.5 * dt * (m0 + m1 - w0 - n), 0.0)
            hit = self.free[i] & (xp.abs(gap) >= self.half)
            wall = xp.where(hit, xp.sign(gap) * self.half, gap)
            # the motor stops at the wall within the step (no penetration)
            self.motor_angle[i] = self.motor_angle[i] + 0.5 * dt * (m0 + m1) + (wall - gap)
            self.gap[i] = wall
            lumped = 1.0 - J * wii if self.relative else 1.0
            wreal = wii / lumped
            p = xp.where(hit, (m1 - n) / (wreal + 1.0 / J), 0.0)
            self.motor_speed[i] = xp.where(hit, m1 - p / J, m1)
            self.free[i] = self.free[i] & xp.not_(hit)
            pulses.append(p / lumped)
        pl, pr = pulses
        if xp.any((pl != 0.0) | (pr != 0.0)):
            for j, i in enumerate(vel):
                out[i] = new[i] + gl[j] * pl + gr[j] * pr
        x1, p1, d1 = out[vel[0]], out[3], out[5]
        return out, (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1

    def sync(self, new, r: float, h: float, vel=(1, 3, 5)) -> None:
        """Motors in contact turn with their wheels (after friction's stops)."""
        xp = self.xp
        x1, p1, d1 = new[vel[0]], new[3], new[5]
        wl, wr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
        self.motor_speed = [xp.where(self.free[0], self.motor_speed[0], wl),
                            xp.where(self.free[1], self.motor_speed[1], wr)]
