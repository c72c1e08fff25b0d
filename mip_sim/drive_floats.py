"""The drive's physics step in its common case for one robot, written out (no rclpy).

:meth:`mip_sim.drive.Drive.free_step` for one robot on floats whose drive has friction
and no gears, with neither wheel stuck at the step's start, no wrench, on the documents'
ground or a flat one whose tyre grips: both wheels slip against the body, so each gets
the Coulomb torque against its relative motion (no response of the model is needed to
decide), the ground decides grip or slip with those torques, the plant takes its RK4
step, then the friction's work, the ground's catch and the wheels' stops. The same
operations in the same order as :meth:`Drive.step`'s (``_decide``, ``_finish``), so the
same numbers; what it saves is their generality's overhead (the callables of the step,
the decision's dictionary), and the stops, when a wheel stops, are
:meth:`Drive._stop` itself.
"""
from __future__ import annotations

from mip_control.control.ops import FLOAT

__all__ = ['coulomb_step']


def _sign(x):
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else x    # FLOAT.sign


def coulomb_step(drive, z, u_l: float, u_r: float, dt: float, args) -> list:
    """One physics step of ``drive`` (:class:`~mip_sim.drive.Drive`) in the case of the
    module docstring: the new components (``args = (mass, L, limit, ground)``, those of
    :meth:`Drive.free_step`)."""
    mass, L, limit, g = args
    model, k, r, h = drive.model, drive.k, drive.r, drive.h
    tc = drive.config.coulomb
    traction = g is not None
    v = 9 if traction else 1
    drive.vel = (9, 3, 5, 1) if traction else (1, 3, 5)
    if traction:            # (its slip direction: nothing to do while it grips)
        drive.ground_slipping = g.slipping
    x1, p1, d1 = z[v], z[3], z[5]
    wl, wr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
    dirl, dirr = _sign(wl), _sign(wr)
    fl, fr = -tc * dirl, -tc * dirr
    ul, ur = u_l + fl / k, u_r + fr / k
    drive.applied = (ul, ur)
    if traction:
        # grip or slip with the drive's torques; a tyre that broke away would have the
        # drive decide again: without gears or a stuck wheel, these same inputs
        g.settle(FLOAT, model, z, ul, ur, None, mass, L, limit)
    new = drive._rk4_components(FLOAT, model, z, ul, ur, dt, None, mass, L, limit, g)
    x1, p1, d1 = new[v], new[3], new[5]
    nl, nr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
    drive.friction_work = drive.friction_work + 0.5 * dt * (fl * (wl + nl) + fr * (wr + nr))
    if traction:
        new, changed = g.catch(FLOAT, z, new, dt)
        drive.ground_slipping = g.slipping
    on = drive.on
    stop_l = on & (dirl * nl <= 0.0)
    stop_r = on & (dirr * nr <= 0.0)
    drive.stuck = (stop_l, stop_r)
    if not (stop_l or stop_r):
        if traction:
            g.wheel = new[8:]
        return new
    rates = drive._rates
    if traction:
        def accel(s, a, b):
            return g.rates(FLOAT, model, s, a, b, None, mass, L, limit, accel=True)
    else:
        def accel(s, a, b):
            return rates(FLOAT, model, s, a, b, None, mass, L, limit, g)[1:6:2]
    d = {'u0': (ul, ur)}
    new = drive._stop(d, z, new, (nl, nr), None, accel,
                      drive.ground_slipping if traction else False, (stop_l, stop_r))
    if traction:
        g.wheel = new[8:]
    return new
