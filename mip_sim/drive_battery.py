"""The non-ideal drive's battery and driver (:class:`mip_sim.drive.Drive`; no rclpy).

Battery and driver (voltage-driven model only): open-circuit voltage linear in the state
of charge, ``V_oc = V_empty + (V_full - V_empty) s``, ``s = s_0 - q / (3600 C)`` with
``q`` the charge drawn (A s); duty ``d = u / u_max`` clipped to ``[-1, 1]`` (the driver
maps the request onto its nominal supply ``actuator.limit``, so a sagging battery
delivers less than asked), quantised to ``pwm_bits`` (``round(d n) / n``,
``n = 2^bits - 1``); each motor gets ``d V_t`` with the terminal voltage ``V_t`` solved
with the armature currents ``I_k = (d_k V_t - K_e K_g w_k) / R_a``:
``V_t = V_oc - R_i I``, ``I = sum d_k I_k`` the battery current (the averaged H-bridge:
``V_t I = sum d_k V_t I_k``; at full duty the sum of the motor currents), hence
``V_t = (V_oc + R_i sum d_k e_k / R_a) / (1 + R_i sum d_k^2 / R_a)``; ``q' = I``
(a regenerating drive charges it back). Evaluated at the start of each control period
and held over it, as the driver holds its duty.

Deadzone (``driver.deadzone``, voltage-driven model only): a request ``|u| < u_dz``
delivers 0 V, one at or above it is delivered as asked, not shifted by ``u_dz``. This is
what an H-bridge does: below its minimum on-time (gate drive, dead time) the bridge puts
out no pulse, above it the duty it is given; the *shifted* deadzone ``u - u_dz sign(u)``
is what the motor's own static friction looks like from its terminals, which is the
drive's friction above (``drive.breakaway_torque``), not the driver. Applied to the
request before the duty, PWM and battery.
"""
from __future__ import annotations

import math

__all__ = ['BatteryDriver']


def _rel(xp, a, r, h):
    """Relative wheel-body ``(left, right)`` of generalised ``(x, phi, delta)`` rates."""
    ax, ap, ad = a[0], a[1], a[2]
    return (ax - h * ad) / r - ap, (ax + h * ad) / r - ap


class BatteryDriver:
    """The driver's and the battery's part of :class:`~mip_sim.drive.Drive` (its state:
    ``charge_drawn``, ``voltage``, ``current``; its configuration: the drive's)."""

    def state_of_charge(self):
        """Fraction of the capacity left (clipped to ``[0, 1]``)."""
        xp, c = self.xp, self.config
        s = c.initial_charge - self.charge_drawn / xp.maximum(self.charge_full, 1e-300)
        return xp.minimum(xp.maximum(s, 0.0), 1.0)

    def _open_circuit(self):
        c = self.config
        return c.empty_voltage + (c.full_voltage - c.empty_voltage) * self.state_of_charge()

    # -- driver -------------------------------------------------------------------------
    def deliver(self, z, u_l, u_r, dt: float):
        """The volts the driver puts on each motor for requests ``u_l, u_r`` (and, with a
        battery, the charge drawn over ``dt``)."""
        xp = self.xp
        if self.dead:                   # below the deadzone: 0 V; at or above: as asked
            u_l = xp.where(xp.abs(u_l) < self.deadzone, 0.0 * u_l, u_l)
            u_r = xp.where(xp.abs(u_r) < self.deadzone, 0.0 * u_r, u_r)
        if not (self.battery or self.pwm):
            return u_l, u_r
        if not xp.batch and self.battery:
            return self._deliver_float(z, u_l, u_r, dt)
        dl, dr = (xp.minimum(xp.maximum(u / self.limit, -1.0), 1.0) for u in (u_l, u_r))
        if self.pwm:
            n = self.levels
            q = xp.maximum(n, 1.0)
            dl = xp.where(n > 0, xp.floor(dl * q + 0.5) / q, dl)
            dr = xp.where(n > 0, xp.floor(dr * q + 0.5) / q, dr)
        if not self.battery:
            return (xp.where(self.levels > 0, dl * self.limit, u_l),
                    xp.where(self.levels > 0, dr * self.limit, u_r))
        wheel = z[9] if len(z) > 9 else z[1]    # under traction the wheel's own speed
        tl, tr = _rel(xp, (wheel, self.emf_pitch * z[3], z[5]), self.r, self.h)
        if self.bk is not None:                 # the back-emf of the motors' own speeds
            tl, tr = self.bk.motor_speed
        c = self.config
        vt, current = self._terminal(dl, dr, self.emf * tl, self.emf * tr)
        on = c.capacity > 0
        self.voltage = xp.where(on, vt, 0.0)
        self.current = xp.where(on, current, 0.0)
        self.charge_drawn = self.charge_drawn + self.current * dt
        pwm = self.levels > 0
        vl = xp.where(on, dl * vt, xp.where(pwm, dl * self.limit, u_l))
        vr = xp.where(on, dr * vt, xp.where(pwm, dr * self.limit, u_r))
        return vl, vr

    def _terminal(self, dl, dr, el, er):
        """The battery's terminal voltage and current at duties ``dl, dr`` against the
        motors' back-emfs ``el, er`` (module docstring; floats or arrays)."""
        Ri, Ra = self.config.internal_resistance, self.R_a
        voc = self._open_circuit()
        vt = (voc + Ri * (dl * el + dr * er) / Ra) / (1.0 + Ri * (dl * dl + dr * dr) / Ra)
        return vt, (dl * (dl * vt - el) + dr * (dr * vt - er)) / Ra

    def _deliver_float(self, z, u_l, u_r, dt: float):
        """:meth:`deliver` with a battery for one robot: its lines on Python floats and
        bools (the same operations in the same order)."""
        xp, limit = self.xp, self.limit
        dl = min(max(u_l / limit, -1.0), 1.0)
        dr = min(max(u_r / limit, -1.0), 1.0)
        n = self.levels
        pwm = n > 0
        if self.pwm and pwm:
            q = max(n, 1.0)
            dl, dr = math.floor(dl * q + 0.5) / q, math.floor(dr * q + 0.5) / q
        if self.bk is not None:                 # the back-emf of the motors' own speeds
            tl, tr = self.bk.motor_speed
        else:                                   # (under traction the wheel's own speed)
            wheel = z[9] if len(z) > 9 else z[1]
            tl, tr = _rel(xp, (wheel, self.emf_pitch * z[3], z[5]), self.r, self.h)
        c = self.config
        # _terminal's lines (state_of_charge, _open_circuit) on floats
        el, er, Ri, Ra = self.emf * tl, self.emf * tr, c.internal_resistance, self.R_a
        soc = c.initial_charge - self.charge_drawn / max(self.charge_full, 1e-300)
        voc = c.empty_voltage + (c.full_voltage - c.empty_voltage) * min(max(soc, 0.0), 1.0)
        vt = (voc + Ri * (dl * el + dr * er) / Ra) / (1.0 + Ri * (dl * dl + dr * dr) / Ra)
        current = (dl * (dl * vt - el) + dr * (dr * vt - er)) / Ra
        if c.capacity > 0:
            self.voltage, self.current = vt, current
        else:
            self.voltage = self.current = 0.0
        self.charge_drawn = self.charge_drawn + self.current * dt
        if c.capacity > 0:
            return dl * vt, dr * vt
        return (dl * limit, dr * limit) if pwm else (u_l, u_r)
