"""The drive's physics step with gear backlash for one robot, written out (no rclpy).

:meth:`mip_sim.drive.Drive.free_step` for one robot on floats whose drive has gears
(:mod:`mip_sim.backlash`; friction or not), pushed or not, on the documents' ground or
a flat one whose tyre grips at the step's start (:class:`mip_sim.ground.Ground`): the
gears' inputs (:meth:`Backlash.wheel_inputs`), each wheel's stick or slip and the gears'
separation (:meth:`Drive._decide`, :meth:`Backlash.before`), the ground's contact
decision (:meth:`Ground.settle`), the plant's RK4 step (:func:`mip_sim.rk4_floats.rk4_floats`
with the decision's first stage), the friction's work, the rotors over the step and the
gears' impacts (:meth:`Backlash.after`), then the wheels' stops (:meth:`Drive._stop`)
and the motors' sync (:meth:`Backlash.sync`). The same operations in the same order as
those methods' on Python's floats, bools and conditionals instead of ``xp.where``, so the
same numbers; what it saves is their generality's overhead, the per-stage lists and
dictionaries, and evaluations of the model whose inputs are those of one already made
(the same numbers again: the model's accelerations are a function of their arguments).
The tests' oracle is the generic step itself (:attr:`Drive.written_out` off,
``test/test_gears_floats.py``). Nothing of the drive, the gears or the
ground changes until the step is known to be this case's: a tyre that breaks away at the
step's start returns ``None`` and the caller takes the generic step from the same state.
"""
from __future__ import annotations

import math

from mip_control.control.ops import FLOAT
from mip_sim.drive_floats import stuck_torques
from mip_sim.rk4_floats import pushed_qx, rk4_floats, stage

__all__ = ['gear_step']


def _sign(x):
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else x    # FLOAT.sign


def _inputs(ul, ur, wl, wr, fl, fr, k, c, cy):
    """:meth:`Backlash._inputs` on floats (``fl, fr``: the gears apart)."""
    if not (fl or fr):
        return ul, ur
    cl = 0.0 if fl else k * ul - c * wl
    cr = 0.0 if fr else k * ur - c * wr
    yl = 0.0 if fl else k * ul - cy * wl
    yr = 0.0 if fr else k * ur - cy * wr
    total = (cl + cr + c * (wl + wr)) / k
    diff = (yr - yl + cy * (wr - wl)) / k
    return 0.5 * (total - diff), 0.5 * (total + diff)


def _response(acc, mass, limit, z, v, u0l, u0r, st, k, r, h):
    """:meth:`Drive._response` at ``(u0l, u0r)`` from its first evaluation ``st``
    (:func:`stage` there): ``(a_L, a_R, W, gL, gR)``, the accelerations of the velocity
    components (a gripping tyre's four, else three) per N m of each wheel's torque."""
    if limit is not None and abs(z[2]) >= limit:    # stage(), the contact's branch
        at = stage(acc, mass, limit, z[v], z[2], z[3], z[5], u0l + 1.0 / k, u0r)
        a, b, e = at[0], at[2], at[3]
    else:
        a, b, e = acc(FLOAT, z[v], z[2], z[3], z[5], u0l + 1.0 / k, u0r)
    x, p, d = st[0], st[2], st[3]
    g0, g1, g2 = a - x, b - p, e - d
    n2 = -g2
    if v == 9:              # (the travel's x'' is the wheel's s'' while it grips)
        gl, gr = (g0, g1, g2, a - x), (g0, g1, n2, a - x)
    else:
        gl, gr = (g0, g1, g2), (g0, g1, n2)
    return ((x - h * d) / r - p, (x + h * d) / r - p,
            ((g0 - h * g2) / r - g1, (g0 - h * n2) / r - g1,
             (g0 + h * g2) / r - g1, (g0 + h * n2) / r - g1), gl, gr)


def _after(bk, new, nl, nr, dt, resp, r, h, vel, u_l, u_r, wl, wr, p0, free):
    """:meth:`Backlash.after` on floats, a gear apart (``free``): the rotors over the step,
    the gaps, the impacts; ``(new, nl, nr)`` (its loop over the two wheels unrolled)."""
    k, J, c = bk.k, bk.J, bk.c
    _, _, (w11, _, _, w22), gl, gr = resp
    if getattr(bk, '_dt', None) != dt:
        xp = bk.xp
        bk._dt = dt
        bk._decay = xp.exp(-c * dt / J)
        bk._gain = xp.where(c > 0, (1.0 - bk._decay) / xp.maximum(c, 1e-300), dt / J)
    decay, gain = bk._decay, bk._gain
    q1 = new[3]
    q = 0.5 * (p0 + q1)
    half, relative = bk.half, bk.relative
    speed, angle, gaps = bk.motor_speed, bk.motor_angle, bk.gap
    free_l, free_r = free
    # the left wheel
    m0 = speed[0]
    if free_l:
        m1 = (m0 + p0) * decay + (k * u_l + c * q) * gain - q1
        gap = gaps[0] + 0.5 * dt * (m0 + m1 - wl - nl)
        hit = abs(gap) >= half
    else:
        m1, gap, hit = nl, gaps[0] + 0.0, False
    wall = _sign(gap) * half if hit else gap
    angle[0] = angle[0] + 0.5 * dt * (m0 + m1) + (wall - gap)
    gaps[0] = wall
    lumped = 1.0 - J * w11 if relative else 1.0
    if hit:
        p = (m1 - nl) / (w11 / lumped + 1.0 / J)
        speed[0] = m1 - p / J
        free_l = False
        pl = p / lumped
    else:
        speed[0] = m1
        pl = 0.0 / lumped
    # the right wheel
    m0 = speed[1]
    if free_r:
        m1 = (m0 + p0) * decay + (k * u_r + c * q) * gain - q1
        gap = gaps[1] + 0.5 * dt * (m0 + m1 - wr - nr)
        hit = abs(gap) >= half
    else:
        m1, gap, hit = nr, gaps[1] + 0.0, False
    wall = _sign(gap) * half if hit else gap
    angle[1] = angle[1] + 0.5 * dt * (m0 + m1) + (wall - gap)
    gaps[1] = wall
    lumped = 1.0 - J * w22 if relative else 1.0
    if hit:
        p = (m1 - nr) / (w22 / lumped + 1.0 / J)
        speed[1] = m1 - p / J
        free_r = False
        pr = p / lumped
    else:
        speed[1] = m1
        pr = 0.0 / lumped
    bk.free = [free_l, free_r]
    if pl != 0.0 or pr != 0.0:
        new = list(new)
        for j, i in enumerate(vel):
            new[i] = new[i] + gl[j] * pl + gr[j] * pr
    x1, p1, d1 = new[vel[0]], new[3], new[5]
    return new, (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1


def _stop(drive, new, nl, nr, resp, stop_l, stop_r, r, vel):
    """:meth:`Drive._stop` on floats with the tyre gripping: the impulses that stop the
    wheels ``stop_l, stop_r``, then :meth:`Backlash.sync`."""
    _, _, (w11, w12, w21, w22), gl, gr = resp
    both = stop_l & stop_r
    det = w11 * w22 - w12 * w21
    if both:
        pl, pr = (w12 * nr - w22 * nl) / det, (w21 * nl - w11 * nr) / det
    else:
        pl = -nl / w11 if stop_l else 0.0
        pr = -nr / w22 if stop_r else 0.0
    drive.friction_work = drive.friction_work + 0.5 * (pl * nl + pr * nr)
    out = list(new)
    for j, i in enumerate(vel):
        out[i] = new[i] + gl[j] * pl + gr[j] * pr
    v = vel[0]
    if both:                # the relative speeds exactly zero (wheel' = r phi', delta' = 0)
        out[v] = r * out[3]
        out[5] = 0.0 * out[5]
        if v == 9:          # a gripping tyre rolls with the travel (x' = s')
            out[1] = out[v]
    return out


def gear_step(drive, z, u_l: float, u_r: float, dt: float, args, push=None):
    """One physics step of ``drive`` (:class:`~mip_sim.drive.Drive`) in the case of the
    module docstring: the new components (``args = (mass, L, limit, ground)``, those of
    :meth:`Drive.free_step`), or ``None`` when the tyre breaks away at the step's start
    (nothing changed: the caller's generic step decides in the slipping contact);
    ``push``: the accelerations with an external wrench held over the step
    (:func:`mip_sim.rk4_floats.pushed`; ``None``: the model's own)."""
    mass, _, limit, g = args
    cached = drive.gear_stepper
    if cached is None or cached[0] is not g or cached[1] is not mass or cached[2] != limit:
        step = _stepper(drive, g, mass if g is None else g.mass, limit)
        cached = drive.gear_stepper = (g, mass, limit, step)
    return cached[3](z, u_l, u_r, dt, push)


def _stepper(drive, g, mass, limit):
    """:func:`gear_step` for this drive, ground, mass matrix and ground contact: what it
    reads of them read once (the same values), the step a closure over them. The
    generic step's scratch (``Backlash.u``, ``w``, ``pitch_rate``, ``wheel_u``,
    ``Drive.pitch_acc``: set at each of its own steps' start) is left to it."""
    bk, c, model = drive.bk, drive.config, drive.model
    traction = g is not None
    v = 9 if traction else 1
    vel = (9, 3, 5, 1) if traction else (1, 3, 5)
    own, k, r, h = model.accelerations, drive.k, drive.r, drive.h
    tc, ts = c.coulomb, c.breakaway
    J, cm, cy, bk_on, relative, on = bk.J, bk.c, bk.c_yaw, bk.on, bk.relative, drive.on
    m_t, friction = (g.m_t, g.friction) if traction else (0.0, 0.0)
    ma = mass.a
    near = math.inf if limit is None else limit     # |phi| from which stage() has contact
    cos, sin = math.cos, math.sin

    def step(z, u_l, u_r, dt, push=None):
        if traction and (g.slipping or g.want_need):    # (not Ground.grips_flat now)
            return None
        acc = own if push is None else push         # (a wrench's: rk4_floats.pushed)
        sl, sr = drive.stuck
        x1, p1, d1 = z[v], z[3], z[5]
        wl, wr = (x1 - h * d1) / r - p1, (x1 + h * d1) / r - p1
        # Backlash.wheel_inputs: the inputs the wheels' equations see
        free_l, free_r = bk.free
        if free_l or free_r:
            wul, wur = _inputs(u_l, u_r, wl, wr, free_l, free_r, k, cm, cy)
        else:
            wul, wur = u_l, u_r
        # Drive._decide: slipping, Coulomb against the relative motion
        dirl = 1.0 if wl > 0 else -1.0 if wl < 0 else 0.0 if wl == 0 else wl
        dirr = 1.0 if wr > 0 else -1.0 if wr < 0 else 0.0 if wr == 0 else wr
        fl = 0.0 if sl else -tc * dirl
        fr = 0.0 if sr else -tc * dirr
        u0l, u0r = wul + fl / k, wur + fr / k
        phi, w, y = z[2], z[3], z[5]
        if abs(phi) >= near:        # a_0 of the response: stage(), the contact's branch
            st = stage(acc, mass, limit, x1, phi, w, y, u0l, u0r)
        else:
            a, b, e = acc(FLOAT, x1, phi, w, y, u0l, u0r)
            st = (a, w, b, e)
        s0 = st                 # the response's first evaluation
        pitch_acc = st[2]
        a_l = (st[0] - h * st[3]) / r - pitch_acc
        a_r = (st[0] + h * st[3]) / r - pitch_acc
        resp = None
        stuck = sl or sr
        if stuck:
            resp = _response(acc, mass, limit, z, v, u0l, u0r, s0, k, r, h)
        # Backlash.before: the gears' separation and the gap's inertia
        dl = dr = 0.0
        apart_l = apart_r = False
        if bk_on and not (free_l and free_r):
            ml, mr = bk.motor_speed
            body = 0.0 if relative else pitch_acc
            if not free_l:
                force = k * u_l - cm * ml - J * ((0.0 if sl else a_l) + body)
                s = bk.gap[0]
                apart_l = (1.0 if s > 0 else -1.0 if s < 0 else 0.0 if s == 0 else s
                           ) * force < 0.0
            if not free_r:
                force = k * u_r - cm * mr - J * ((0.0 if sr else a_r) + body)
                s = bk.gap[1]
                apart_r = (1.0 if s > 0 else -1.0 if s < 0 else 0.0 if s == 0 else s
                           ) * force < 0.0
        moved = apart_l or apart_r
        nfl, nfr = free_l, free_r
        if moved:
            nfl, nfr = free_l | apart_l, free_r | apart_r
            nl, nr = _inputs(u_l, u_r, wl, wr, nfl, nfr, k, cm, cy)
            dl, dr = nl - wul, nr - wur
        gfl, gfr = nfl and not sl, nfr and not sr
        gap = relative and (gfl or gfr)
        if resp is None and (moved or gap):
            resp = _response(acc, mass, limit, z, v, u0l, u0r, s0, k, r, h)
        if resp is not None:
            w11, w12, w21, w22 = resp[2]
            a_l, a_r = a_l + k * (w11 * dl + w12 * dr), a_r + k * (w21 * dl + w22 * dr)
            if gap:
                til = J * a_l / (1.0 - J * w11) if gfl else 0.0
                tir = J * a_r / (1.0 - J * w22) if gfr else 0.0
                dl, dr = dl + til / k, dr + tir / k
                a_l, a_r = a_l + w11 * til + w12 * tir, a_r + w21 * til + w22 * tir
            ul, ur = wul + dl, wur + dr
        else:
            ul, ur = wul + 0.0, wur + 0.0
        # Drive._decide: the stuck wheels' constraint torques
        if stuck:
            fl, fr, dirl, dirr = stuck_torques(sl, sr, a_l, a_r, (w11, w12, w21, w22), tc, ts,
                                               fl, fr, dirl, dirr)
        ul, ur = ul + fl / k, ur + fr / k
        # the first stage at the step's inputs: the one at (u0l, u0r) when they are those
        if not (ul == u0l != 0.0 and ur == u0r != 0.0):
            if abs(phi) >= near:
                st = stage(acc, mass, limit, x1, phi, w, y, ul, ur)
            else:
                a, b, e = acc(FLOAT, x1, phi, w, y, ul, ur)
                st = (a, w, b, e)
        if traction:                # Ground.settle: grip or slip with these inputs
            need = (m_t * st[0] + ma * cos(phi) * st[2] - ma * sin(phi) * (w * w)
                    - pushed_qx(push, phi))
            if abs(need) > friction:
                return None         # the tyre breaks away: the generic step, from z
            g.need = need
        # nothing changes before here: the step is this case's
        if moved:
            bk.free = [nfl, nfr]
        drive.applied = (ul, ur)
        zv, zd = z[1], z[4]
        new = rk4_floats(model, mass, z, ul, ur, dt, limit,
                         (None, st[0], st[1], st[2], None, st[3], zv * cos(zd), zv * sin(zd)),
                         push)
        if limit is not None and abs(new[2]) >= limit:      # integrator._clamp
            sg = _sign(new[2])
            new[2], new[3] = sg * limit, (0.0 if sg * new[3] > 0 else new[3])
        # Drive._finish: the friction's work, the gears, the stops
        x1, p1n, d1 = new[v], new[3], new[5]
        nl, nr = (x1 - h * d1) / r - p1n, (x1 + h * d1) / r - p1n
        drive.friction_work = drive.friction_work + 0.5 * dt * (fl * (wl + nl)
                                                                + fr * (wr + nr))
        contact = not (nfl or nfr)
        if contact:                 # all in contact
            ml, mr = bk.motor_speed
            angle = bk.motor_angle
            angle[0], angle[1] = angle[0] + 0.5 * dt * (ml + nl), angle[1] + 0.5 * dt * (mr + nr)
            bk.motor_speed = [nl, nr]
        else:
            if resp is None:
                resp = _response(acc, mass, limit, z, v, u0l, u0r, s0, k, r, h)
            new, nl, nr = _after(bk, new, nl, nr, dt, resp, r, h, vel, u_l, u_r, wl, wr,
                                 p1, (nfl, nfr))
        stop_l = on & (dirl * nl <= 0.0)
        stop_r = on & (dirr * nr <= 0.0)
        drive.stuck = (stop_l, stop_r)
        if stop_l or stop_r:
            if resp is None:
                resp = _response(acc, mass, limit, z, v, u0l, u0r, s0, k, r, h)
            new = _stop(drive, new, nl, nr, resp, stop_l, stop_r, r, vel)
        elif contact:               # Backlash.sync: the motors turn with the wheels (as set)
            if traction:
                g.wheel = new[8:]
            return new
        # Backlash.sync: the motors in contact turn with their wheels
        fl_, fr_ = bk.free
        if not (fl_ and fr_):
            x1, p1n, d1 = new[v], new[3], new[5]
            speed = bk.motor_speed
            bk.motor_speed = [speed[0] if fl_ else (x1 - h * d1) / r - p1n,
                              speed[1] if fr_ else (x1 + h * d1) / r - p1n]
        if traction:
            g.wheel = new[8:]
        return new
    return step
