"""The non-ideal drive: stick-slip friction per wheel, a battery and a PWM driver (no rclpy).

Everything here is off by default (:func:`drive_config` returns ``None`` and
:class:`~mip_sim.integrator.Plant` runs the ideal equations untouched). It acts on the
model's own equations only through its input: a torque ``T`` between wheel and body
(referred to the wheel) is the input offset ``T / k`` with ``k`` the wheel torque per unit
of input (``eta_g eta_m K_m K_g / R_a`` of document 000 eq. (4.12) for the voltage-driven
model, ``1 / rho`` of document 003 eq. (16) for the torque-driven one), so the reaction
on the body and the coupling to pitch and yaw are the model's. One text serves one robot
(Python floats, ``xp = FLOAT``) and ``N`` robots (``(N,)`` arrays, ``xp = ARRAY``), the
same operations in the same order (robot ``k`` of ``N`` is its one-robot run).

Friction (per wheel, relative wheel-body speed ``w = theta' - phi'``, ``theta'`` the
wheel's own speed ``(x' -+ D delta' / 2) / r``): Coulomb ``T_c`` while slipping, a
break-away torque ``T_s >= T_c`` while stuck, a switching (stick-slip) model for the
fixed-step RK4 of the plant, evaluated once per physics step:

* a stuck wheel gets the constraint torque that keeps ``w'`` at zero, solved from the
  affine response of the relative accelerations to the two wheel torques,
  ``w'' = a_0 + W T`` (``W`` the 2x2 inverse effective inertia, from the model's own
  accelerations at the step's start); while ``|T| <= T_s`` it stays stuck and ``w`` is set
  back to ``0.0`` after the step by an impulse pair between wheel and body
  (``P = -W^-1 w``, exact zero when both wheels stick); beyond, it breaks away with
  ``T_c`` opposing the coming motion;
* a slipping wheel gets ``-T_c sign(w)``, held over the step; when ``w`` reaches zero or
  changes sign within the step it is stopped by the same impulse (an inelastic stop in
  the mass metric: the kinetic energy changes by ``-w^T W^-1 w / 2 <= 0``) and sticks.

Friction therefore never adds energy: its work (:attr:`Drive.friction_work`, J, ``<= 0``)
is accumulated as the held torque times the mean relative speed of the step plus each
impulse times half the speed it removes.

Battery, driver and deadzone: :mod:`mip_sim.drive_battery`.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from mip_sim.backlash import Backlash
from mip_sim.drive_battery import BatteryDriver, _rel
from mip_sim.drive_config import DRIVE_KEYS, DriveConfig, drive_config
from mip_sim.drive_floats import coulomb_step
from mip_sim.gears_floats import gear_step
from mip_sim.rk4_floats import held_rk4_floats, pushed, stage_accel

__all__ = ['DRIVE_KEYS', 'DriveConfig', 'drive_config', 'wheel_torque_per_input', 'Drive']


def wheel_torque_per_input(model) -> Any:
    """Torque at the wheel (N m) per unit of the model's input: ``torque_per_volt`` of
    eq. (4.12) (document 000) or ``1 / rho`` (document 003, eq. 16)."""
    if model.input_unit == 'V':
        return model.motor.torque_per_volt
    return 1.0 / model.params['drive.rho']


class Drive(BatteryDriver):
    """State and step of the non-ideal drive of a :class:`~mip_sim.integrator.Plant`.

    Parameters
    ----------
    config : DriveConfig
    model : PlantModel
        The plant's (stacked) model.
    xp : namespace
        :data:`~mip_control.control.ops.FLOAT` or ``ARRAY``.
    robots : int or None
    integrator : tuple
        The plant's ``(rk4_step_components, rates, rk4_step)`` of
        :mod:`mip_sim.integrator` (passed in: that module builds the drive).
    """

    def __init__(self, config: DriveConfig, model, xp, robots, integrator):
        self.config, self.model, self.xp, self.robots = config, model, xp, robots
        self._rk4_components, self._rates, self._rk4_step = integrator
        c = config
        self.k = wheel_torque_per_input(model)
        self.r, self.h = model.wheel_radius, 0.5 * model.track
        self.limit = model.input_limit
        self.friction = c.friction
        self.mechanical = c.friction or c.gear          # the step's own logic runs
        self.bk = Backlash(c.backlash, model, xp, robots, self.k) if c.gear else None
        self.battery = c.battery
        self.pwm = c.pwm
        self.vel = (1, 3, 5)        # the velocity components: wheel, pitch, yaw (, travel)
        self.ground_slipping = False
        self.dead = c.dead
        self.deadzone = c.deadzone
        self.on = (c.breakaway > 0) if robots is None else np.asarray(c.breakaway) > 0
        #: one robot's common steps written out (:mod:`mip_sim.drive_floats`,
        #: :mod:`mip_sim.gears_floats`); False: :meth:`step` itself (the tests' oracle,
        #: and a batch's)
        self.written_out = robots is None
        self.gear_stepper = None        # the written-out gears' step (gears_floats)
        if self.battery or self.pwm:
            p = model.params
            self.R_a = p['motor.R_a']
            self.emf = p['motor.K_e'] * p['gear.K_g']           # V per rad/s at the wheel
            # back-emf on the speed relative to the body ('physical') or on x'/r (printed)
            physical = p.get('reaction_torque', 'physical') == 'physical'
            self.emf_pitch = 1.0 if physical else 0.0
            bits = np.asarray(c.pwm_bits, float)
            self.levels = np.where(bits > 0, 2.0 ** bits - 1.0, 0.0)
            if robots is None:
                self.levels = float(self.levels)
            self.charge_full = np.asarray(c.capacity, float) * 3600.0      # A s
            if robots is None:
                self.charge_full = float(self.charge_full)
        self.reset(None)

    def reset(self, z) -> None:
        """Wheels stuck where they are at rest relative to the body; the battery as
        configured (initial charge), the friction work zero."""
        zero = 0.0 if self.robots is None else np.zeros(self.robots)
        self.friction_work = zero
        self.charge_drawn = zero                # A s
        self.current = zero                     # A, battery
        self.voltage = self._open_circuit() if self.battery else zero
        self.stuck = (False, False) if self.robots is None else (
            np.zeros(self.robots, bool), np.zeros(self.robots, bool))
        wl = wr = zero
        if z is not None:
            wl, wr = self.rel_speeds(z)
        if z is not None and self.friction:
            self.stuck = (self.on & (wl == 0.0), self.on & (wr == 0.0))
        if self.bk is not None:
            self.bk.reset(wl, wr)
        self.applied = (zero, zero)

    # -- helpers ------------------------------------------------------------------------
    def rel_speeds(self, z):
        """Relative wheel-body speeds ``(w_L, w_R)`` (rad/s) of the state components."""
        wheel = z[9] if len(z) > 9 else z[1]    # under traction the wheel's own speed
        return _rel(self.xp, (wheel, z[3], z[5]), self.r, self.h)

    # -- one physics step ---------------------------------------------------------------
    def _response(self, z, ul, ur, accel, a0=None):
        """``(a_L, a_R, W, gL, gR)``: relative accelerations at ``ul, ur``, the 2x2 ``W``
        and the accelerations of the velocity components :attr:`vel` per N m of wheel
        torque (left, right); ``a0``: ``accel(z, ul, ur)`` when it is known."""
        r, h, k = self.r, self.h, self.k
        if a0 is None:
            a0 = accel(z, ul, ur)
        al = accel(z, ul + 1.0 / k, ur)
        gl = [b - a for a, b in zip(a0, al)]
        # a symmetric robot (document 003, eq. 24): the yaw turns, the rest is common
        gr = [gl[0], gl[1], -gl[2]] + gl[3:]
        a_l, a_r = _rel(self.xp, a0, r, h)
        self.pitch_acc = a0[1]
        w11, w21 = _rel(self.xp, gl, r, h)
        w12, w22 = _rel(self.xp, gr, r, h)
        return a_l, a_r, (w11, w12, w21, w22), gl, gr

    def step(self, z, u_l, u_r, dt: float, advance, accel, contact=None):
        """One physics step with the friction: ``advance(z, u_l, u_r)`` (the plant's RK4
        step with those inputs held; ``u_l, u_r`` the volts :meth:`deliver` gave);
        ``accel(z, u_l, u_r)`` gives the accelerations of the velocity components
        :attr:`vel` at ``z`` (the wheel's, pitch, yaw, and under traction the travel's).

        ``contact``: the ground's traction (:meth:`free_step`), a pair of callables:
        ``settle(u_l, u_r)`` chooses grip or slip at the step's start with the drive's
        inputs (True when some robot broke away: the drive decides again in the new
        contact), ``catch(new)`` restores grip after the step (``(new, changed)``).
        """
        if not self.mechanical:
            self.applied = (u_l, u_r)
            return advance(z, u_l, u_r)
        bk = self.bk
        start = None if bk is None else bk.free     # the gears as the step found them
        d = self._decide(z, u_l, u_r, accel)
        if contact is not None and contact[0](*d['u']):
            # again from the step's start: the gears' separation of the decision in the
            # old contact is not this one's (and a robot whose contact did not change
            # decides what it decided, as its one-robot run does once)
            if bk is not None:
                bk.free = start
            d = self._decide(z, u_l, u_r, accel)
        new = advance(z, *d['u'])
        return self._finish(d, z, new, dt, accel, None if contact is None else contact[1])

    def _decide(self, z, ul, ur, accel) -> dict:
        """Stick or slip of each wheel at the step's start: the inputs of the step."""
        xp = self.xp
        c, k, r, h = self.config, self.k, self.r, self.h
        tc, ts = c.coulomb, c.breakaway
        sl, sr = self.stuck
        x1, p1, d1 = z[self.vel[0]], z[3], z[5]
        wl, wr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
        bk = self.bk
        if bk is None and not xp.batch and not (sl or sr):
            # one robot, both wheels slipping, no gears: Coulomb alone (the lines below)
            dirl, dirr = xp.sign(wl), xp.sign(wr)
            fl, fr = -tc * dirl, -tc * dirr
            ul, ur = ul + fl / k, ur + fr / k
            self.applied = (ul, ur)
            return {'u': (ul, ur), 'f': (fl, fr), 'dir': (dirl, dirr), 'w': (wl, wr),
                    'u0': (ul, ur), 'resp': None}
        if bk is not None:
            ul, ur = bk.wheel_inputs(ul, ur, wl, wr, p1)
        # slipping: Coulomb against the relative motion (a robot without: 0 N m, u kept)
        dirl, dirr = xp.sign(wl), xp.sign(wr)
        fl = xp.where(sl, 0.0, -tc * dirl)
        fr = xp.where(sr, 0.0, -tc * dirr)
        u0l, u0r = ul + fl / k, ur + fr / k
        resp = None
        lazy = []                       # the response, computed where the gears need it
        if bk is not None and not xp.batch and not (sl or sr):
            # one robot, both wheels slipping: the gears' separation needs only the
            # accelerations; the response's second evaluation waits until W is needed
            a0 = accel(z, u0l, u0r)
            a_l, a_r = _rel(xp, a0, r, h)
            self.pitch_acc = a0[1]

            def W():
                lazy.append(self._response(z, u0l, u0r, accel, a0))
                return lazy[0][2]
            dl, dr, a_l, a_r = bk.before(a_l, a_r, W, (sl, sr), self.pitch_acc)
            ul, ur = ul + dl, ur + dr
            resp = lazy[0] if lazy else None
        elif bk is not None or xp.any(sl | sr):
            resp = self._response(z, u0l, u0r, accel)
            a_l, a_r, (w11, w12, w21, w22), _, _ = resp
            if bk is not None:
                dl, dr, a_l, a_r = bk.before(a_l, a_r, resp[2], (sl, sr), self.pitch_acc)
                ul, ur = ul + dl, ur + dr
        if xp.any(sl | sr):
            det = w11 * w22 - w12 * w21
            both = sl & sr
            # the constraint torques: both stuck (2x2), or one (the other's torque in a_0)
            tl = xp.where(both, (w12 * a_r - w22 * a_l) / det, -a_l / w11)
            tr = xp.where(both, (w21 * a_l - w11 * a_r) / det, -a_r / w22)
            bl, br = sl & (xp.abs(tl) > ts), sr & (xp.abs(tr) > ts)
            kl, kr = tc * xp.sign(tl), tc * xp.sign(tr)
            # one of a stuck pair breaks away: the other holds against its kinetic torque
            only_l, only_r = both & bl & xp.not_(br), both & br & xp.not_(bl)
            if xp.any(only_l | only_r):
                tr = xp.where(only_l, -(a_r + w21 * kl) / w22, tr)
                tl = xp.where(only_r, -(a_l + w12 * kr) / w11, tl)
                br = br | (only_l & (xp.abs(tr) > ts))
                bl = bl | (only_r & (xp.abs(tl) > ts))
                kl, kr = tc * xp.sign(tl), tc * xp.sign(tr)
            fl = xp.where(sl, xp.where(bl, kl, tl), fl)
            fr = xp.where(sr, xp.where(br, kr, tr), fr)
            dirl = xp.where(sl, xp.where(bl, -xp.sign(tl), 0.0), dirl)
            dirr = xp.where(sr, xp.where(br, -xp.sign(tr), 0.0), dirr)
        ul, ur = ul + fl / k, ur + fr / k
        self.applied = (ul, ur)
        return {'u': (ul, ur), 'f': (fl, fr), 'dir': (dirl, dirr), 'w': (wl, wr),
                'u0': (u0l, u0r), 'resp': resp}

    def _finish(self, d, z, new, dt: float, accel, catch) -> list:
        """After the step: the friction work, the gears' impacts, the ground's catch
        (``catch``, under traction), the stops of the wheels that stick."""
        xp, on, r, h, vel = self.xp, self.on, self.r, self.h, self.vel
        (fl, fr), (dirl, dirr), (wl, wr) = d['f'], d['dir'], d['w']
        resp, bk = d['resp'], self.bk
        x1, p1, d1 = new[vel[0]], new[3], new[5]
        nl, nr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
        self.friction_work = self.friction_work + 0.5 * dt * (fl * (wl + nl) + fr * (wr + nr))
        if bk is not None:
            if resp is None and xp.any(bk.free[0] | bk.free[1]):   # (a lazy response)
                resp = self._response(z, *d['u0'], accel)
            new, nl, nr = bk.after(new, nl, nr, dt, resp, r, h, vel)
        if catch is not None:
            new, changed = catch(new)
            if changed:         # grip back: the stops' response is the gripping robot's
                resp = None
        # stop: held stuck, or reached zero / reversed within the step
        stop_l = on & (dirl * nl <= 0.0)
        stop_r = on & (dirr * nr <= 0.0)
        self.stuck = (stop_l, stop_r)
        if not (xp.any(stop_l | stop_r) if xp.batch else stop_l or stop_r):
            if bk is not None:
                bk.sync(new, r, h, vel)
            return new
        slipping = self.ground_slipping if catch is not None else False
        return self._stop(d, z, new, (nl, nr), resp, accel, slipping, (stop_l, stop_r))

    def _stop(self, d, z, new, speeds, resp, accel, slipping, stops) -> list:
        """The stops of :meth:`_finish`: the impulses that stop the wheels ``stops``
        (left, right) after the step from ``z`` to ``new`` (``speeds``: their relative
        speeds then; ``slipping``: the tyres')."""
        xp, r, h, vel, bk = self.xp, self.r, self.h, self.vel, self.bk
        (nl, nr), (stop_l, stop_r) = speeds, stops
        if resp is None:
            resp = self._response(z, *d['u0'], accel)
        if xp.any(slipping):
            # a slipping tyre: the travel turns apart, and the response of the step's start
            # (its mass matrix at the start's pitch) would not be the stop's inelastic one
            resp = xp.tree_where(slipping, self._response(new, *d['u0'], accel), resp)
        _, _, (w11, w12, w21, w22), gl, gr = resp
        both = stop_l & stop_r
        det = w11 * w22 - w12 * w21
        pl = xp.where(both, (w12 * nr - w22 * nl) / det, xp.where(stop_l, -nl / w11, 0.0))
        pr = xp.where(both, (w21 * nl - w11 * nr) / det, xp.where(stop_r, -nr / w22, 0.0))
        self.friction_work = self.friction_work + 0.5 * (pl * nl + pr * nr)
        out = list(new)
        for j, i in enumerate(vel):
            out[i] = new[i] + gl[j] * pl + gr[j] * pr
        # both wheels stuck: the relative speeds exactly zero (wheel' = r phi', delta' = 0)
        v = vel[0]
        out[v] = xp.where(both, r * out[3], out[v])
        out[5] = xp.where(both, 0.0 * out[5], out[5])
        if len(vel) > 3:        # a gripping tyre rolls with the travel (x' = s')
            out[1] = xp.where(both & xp.not_(self.ground_slipping), out[v], out[1])
        if bk is not None:
            bk.sync(out, r, h, vel)
        return out

    def free_step(self, z, u_l, u_r, dt: float, wrench, args):
        """:meth:`step` of the free robot: the plant's RK4 step and rates
        (:func:`~mip_sim.integrator.rk4_step_components`, ``args = (mass, L, limit,
        ground)``).

        Under traction (:class:`mip_sim.ground.Ground`, a finite ``ground.grip``) the
        wheel has its own speed ``s'`` (component 9): the friction and the gears act on
        ``s' / r - phi'``, the wheel relative to the body, while the tyre may slip on the
        ground. Per step: the ground's slip direction, the drive's stick or slip with the
        contact as it is, the contact's grip or slip with the drive's torques (the drive
        decides again if the tyre broke away), the RK4 step, the gears' impacts, the
        contact's catch (an inelastic impulse, :meth:`Ground.end_step`), then the wheels'
        stops in the contact as it is then. Each impulse only takes energy.

        One robot's common cases are written out (:attr:`written_out`, pushed or not:
        :func:`~mip_sim.rk4_floats.pushed` gives the wrench's accelerations).
        """
        g, c = args[-1], self.gear_stepper     # (gear_step's, for these args)
        acc = None
        if wrench is not None and self.written_out:
            acc = pushed(self.xp, self.model.accelerations, args[0], args[1], wrench)
        written = self.written_out and (wrench is None or acc is not None)
        if c is not None and written and c[0] is g and c[1] is args[0] and c[2] == args[2]:
            new = c[3](z, u_l, u_r, dt, acc)    # (None: not gripping, or the tyre broke away)
            if new is not None:
                return new
        elif written and (g is None or g.grips_flat):
            if self.bk is not None:         # (None: the tyre broke away, the steps below)
                new = gear_step(self, z, u_l, u_r, dt, args, acc)
                if new is not None:
                    return new
            elif self.friction:
                return coulomb_step(self, z, u_l, u_r, dt, args, wrench, acc)
        xp, model = self.xp, self.model
        rk4_step_components, rates = self._rk4_components, self._rates

        def advance(s, a, b):
            return rk4_step_components(xp, model, s, a, b, dt, wrench, *args)
        if g is None or not g.traction:
            self.vel = (1, 3, 5)
            if g is None and wrench is None and not xp.batch:   # rates' lines, on floats
                return self.step(z, u_l, u_r, dt, advance, stage_accel(model, *args[:3]))
            return self.step(z, u_l, u_r, dt, advance,
                             lambda s, a, b: rates(xp, model, s, a, b, wrench, *args)[1:6:2])
        if not self.mechanical:         # a battery or PWM only: the ground's own step
            self.applied = (u_l, u_r)
            return g.step(xp, model, z, u_l, u_r, dt, wrench, *args[:-1])
        self.vel = (9, 3, 5, 1)

        mass, L, limit = args[:-1]

        def accel(s, a, b):         # [d[9], d[3], d[5], d[1]] of the rates
            return g.rates(xp, model, s, a, b, wrench, mass, L, limit, accel=True)

        def settle(a, b):
            return g.settle(xp, model, z, a, b, wrench, *args[:-1])

        def catch(new):
            new, changed = g.catch(xp, z, new, dt)
            self.ground_slipping = g.slipping
            return new, changed
        g.slip_direction(xp, z)
        self.ground_slipping = g.slipping
        new = self.step(z, u_l, u_r, dt, advance, accel, (settle, catch))
        g.wheel = new[8:]
        return new

    def held_step(self, plant, u_l, u_r):
        """:meth:`step` of the held body (:meth:`PlantModel.held_derivative`): the new
        8-wide state of ``plant``."""
        xp, model, dt, rk4_step = self.xp, self.model, plant.dt, self._rk4_step
        self.vel = (1, 3, 5)
        if not xp.batch:            # one robot: the same lines on floats
            dyn = model.held_wheel_dynamics()

            def advance_floats(s, a, b):
                return held_rk4_floats(model, dyn, s, a, b, dt)

            def accel_floats(s, a, b):
                x_dd, delta_dd = model.held_accelerations(s[1], s[5], a, b, dyn)
                return [x_dd, 0.0, delta_dd]
            return xp.stack(self.step(xp.unstack(plant.state), u_l, u_r, dt, advance_floats,
                                      accel_floats))

        def inputs(a, b):
            return np.stack(np.broadcast_arrays(a, b), axis=-1)

        def advance(s, a, b):
            return xp.unstack(rk4_step(model, xp.stack(s), inputs(a, b), dt, held=True))

        def accel(s, a, b):
            d = model.held_derivative(xp.stack(s)[..., :6], inputs(a, b))
            return [d[..., 1], d[..., 3], d[..., 5]]
        return xp.stack(self.step(xp.unstack(plant.state), u_l, u_r, dt, advance, accel))
