"""The drive's physics step in its common case for one robot, written out (no rclpy).

:meth:`mip_sim.drive.Drive.free_step` for one robot on floats whose drive has friction
and no gears, pushed or not, on the documents' ground or a flat one whose tyre grips at
the step's start: each wheel's stick or slip (a slipping wheel gets the Coulomb torque
against its relative motion, a stuck one the torque that holds it, from the model's
response, :meth:`Drive._response`), the ground's grip or slip with those torques (the
drive decides again when the tyre breaks away), the plant's RK4 step, then the friction's
work, the ground's catch and the wheels' stops (:meth:`Drive._stop` itself). The same
operations in the same order as :meth:`Drive.step`'s (``_decide``, ``_finish``) on
Python's bools and conditionals instead of ``xp.where``, so the same numbers; what it
saves is their generality's overhead.
"""
from __future__ import annotations

from mip_control.control.ops import FLOAT
from mip_sim.rk4_floats import stage_accel

__all__ = ['coulomb_step', 'stuck_torques']


def _sign(x):
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else x    # FLOAT.sign


def stuck_torques(sl, sr, a_l, a_r, w, tc, ts, fl, fr, dirl, dirr):
    """:meth:`Drive._decide`'s torques of the stuck wheels (``sl``, ``sr``) on floats:
    ``(fl, fr, dirl, dirr)``, the slipping wheels' ``fl``/``dirl`` passed through.

    The constraint torques that hold them (both: the 2x2 system of the response ``w`` to
    the accelerations ``a``; one: the other's torque already in ``a``); a wheel breaks
    away above the static torque ``ts`` and then gets the Coulomb torque ``tc``; when one
    of a stuck pair breaks away the other holds against that kinetic torque."""
    w11, w12, w21, w22 = w
    both = sl and sr
    if both:
        det = w11 * w22 - w12 * w21
        tl, tr = (w12 * a_r - w22 * a_l) / det, (w21 * a_l - w11 * a_r) / det
    else:
        tl, tr = -a_l / w11, -a_r / w22
    bl, br = sl and abs(tl) > ts, sr and abs(tr) > ts
    kl, kr = tc * _sign(tl), tc * _sign(tr)
    only_l, only_r = both and bl and not br, both and br and not bl
    if only_l or only_r:
        if only_l:
            tr = -(a_r + w21 * kl) / w22
            br = abs(tr) > ts
        else:
            tl = -(a_l + w12 * kr) / w11
            bl = abs(tl) > ts
        kl, kr = tc * _sign(tl), tc * _sign(tr)
    if sl:
        fl, dirl = (kl, -_sign(tl)) if bl else (tl, 0.0)
    if sr:
        fr, dirr = (kr, -_sign(tr)) if br else (tr, 0.0)
    return fl, fr, dirl, dirr


def _decide(drive, z, u_l, u_r, accel, v):
    """:meth:`Drive._decide` of one robot without gears on floats: ``(u, f, dir, w, u0,
    resp)`` (``v``: the wheel's velocity component)."""
    k, r, h = drive.k, drive.r, drive.h
    c = drive.config
    tc, ts = c.coulomb, c.breakaway
    sl, sr = drive.stuck
    x1, p1, d1 = z[v], z[3], z[5]
    wl, wr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
    dirl, dirr = _sign(wl), _sign(wr)
    if not (sl or sr):              # both slipping: Coulomb against the relative motion
        fl, fr = -tc * dirl, -tc * dirr
        ul, ur = u_l + fl / k, u_r + fr / k
        drive.applied = (ul, ur)
        return (ul, ur), (fl, fr), (dirl, dirr), (wl, wr), (ul, ur), None
    fl = 0.0 if sl else -tc * dirl
    fr = 0.0 if sr else -tc * dirr
    u0l, u0r = u_l + fl / k, u_r + fr / k
    resp = drive._response(z, u0l, u0r, accel)
    a_l, a_r, w, _, _ = resp
    fl, fr, dirl, dirr = stuck_torques(sl, sr, a_l, a_r, w, tc, ts, fl, fr, dirl, dirr)
    ul, ur = u_l + fl / k, u_r + fr / k
    drive.applied = (ul, ur)
    return (ul, ur), (fl, fr), (dirl, dirr), (wl, wr), (u0l, u0r), resp


def coulomb_step(drive, z, u_l: float, u_r: float, dt: float, args, wrench=None,
                 acc=None) -> list:
    """One physics step of ``drive`` (:class:`~mip_sim.drive.Drive`) in the case of the
    module docstring: the new components (``args = (mass, L, limit, ground)``, those of
    :meth:`Drive.free_step`); ``wrench``: an external one held over the step, ``acc`` its
    accelerations (:func:`mip_sim.rk4_floats.pushed`)."""
    mass, L, limit, g = args
    model, r, h = drive.model, drive.r, drive.h
    traction = g is not None
    v = 9 if traction else 1
    drive.vel = (9, 3, 5, 1) if traction else (1, 3, 5)
    if traction:            # (its slip direction: nothing to do while it grips)
        drive.ground_slipping = g.slipping

        def accel(s, a, b):
            return g.rates(FLOAT, model, s, a, b, wrench, mass, L, limit, accel=True)
    else:
        accel = stage_accel(model, mass, L, limit, acc)
    (ul, ur), (fl, fr), (dirl, dirr), (wl, wr), u0, resp = _decide(drive, z, u_l, u_r,
                                                                   accel, v)
    if traction and g.settle(FLOAT, model, z, ul, ur, wrench, mass, L, limit):
        # the tyre broke away: the drive decides again in the slipping contact
        (ul, ur), (fl, fr), (dirl, dirr), (wl, wr), u0, resp = _decide(drive, z, u_l, u_r,
                                                                       accel, v)
    new = drive._rk4_components(FLOAT, model, z, ul, ur, dt, wrench, mass, L, limit, g)
    x1, p1, d1 = new[v], new[3], new[5]
    nl, nr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
    drive.friction_work = drive.friction_work + 0.5 * dt * (fl * (wl + nl) + fr * (wr + nr))
    if traction:
        new, changed = g.catch(FLOAT, z, new, dt)
        drive.ground_slipping = g.slipping
        if changed:         # grip back: the stops' response is the gripping robot's
            resp = None
    on = drive.on
    stop_l = on & (dirl * nl <= 0.0)
    stop_r = on & (dirr * nr <= 0.0)
    drive.stuck = (stop_l, stop_r)
    if stop_l or stop_r:
        new = drive._stop({'u0': u0}, z, new, (nl, nr), resp, accel,
                          drive.ground_slipping if traction else False, (stop_l, stop_r))
    if traction:
        g.wheel = new[8:]
    return new
