"""The plant's RK4 step for one robot on Python floats, written out (no rclpy).

:func:`mip_sim.integrator.rk4_step_components` on the components of one robot, on the
documents' flat ground or a flat one whose tyre grips (:class:`mip_sim.ground.Ground`,
traction on, not slipping), pushed or not: the same derivative
(:func:`mip_sim.integrator.rates`, the model's own accelerations, an external wrench's
through ``M(phi)^-1 Q`` (:func:`pushed`), and the ground contact) and the same sums in
the same order as the classical step of
:func:`mip_sim.integrator._rk4`, so the result is that step's bit for bit. What it saves
is Python's overhead: the stages are locals, not lists built per stage, and a stage
value that no derivative reads (the travel ``x`` and the world position ``X, Y``, the
wheel's distance ``s``) is not formed; only the step's final sums use their rates.
Beside it, on the same lines: the derivative alone (:func:`rates_floats`, the ground's
contact decision), the accelerations the drive's decisions read (:func:`stage`,
:func:`stage_accel`), and the held body's step (:func:`held_rk4_floats`, the wheels
spinning free, :meth:`PlantModel.held_derivative`).
"""
from __future__ import annotations

import math

from mip_control.control.ops import FLOAT

__all__ = ['rk4_floats', 'rates_floats', 'stage', 'stage_accel', 'pushed', 'pushed_qx',
           'held_rk4_floats']


def pushed(xp, accelerations, mass, L, wrench):
    """``accelerations`` (the model's, ``(xp, x', phi, phi', delta', u_l, u_r)``) with an
    external wrench's through ``M(phi)^-1 Q`` for one robot on floats: the lines of
    :func:`mip_sim.integrator.rates` (:func:`~mip_sim.integrator.generalized_wrench`,
    :meth:`MassMatrix.m12`, :meth:`MassMatrix.yaw`), the wrench's six numbers read once
    (Python floats: numpy's scalars give the same doubles, slower) and the products that
    do not depend on the state formed once (the same doubles); ``None`` for no wrench, a
    batch (``xp.batch``) or a wrench that is not one robot's (a force and a torque of 3
    each). The ground contact is the caller's, after (:func:`stage`). The function's
    ``force`` is ``(F_x, F_z)`` (:func:`pushed_qx`)."""
    if wrench is None or xp.batch:
        return None
    force, torque = wrench.force, wrench.torque
    if getattr(force, 'shape', None) != (3,) or getattr(torque, 'shape', None) != (3,):
        return None
    fx, _, fz = force.tolist()
    tx, ty, tz = torque.tolist()
    m11, m22, a, b, j0, jh = mass.m11, mass.m22, mass.a, mass.b, mass.j0, mass.jh
    qp, m1122 = L * fx + ty, m11 * m22          # Q_phi, the determinant's constant product
    cos, sin = math.cos, math.sin

    def push(xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r):
        x_dd, phi_dd, delta_dd = accelerations(xp, x_dot, phi, phi_dot, delta_dot, u_l, u_r)
        s, c = sin(phi), cos(phi)
        qx = fx * c + fz * s
        m12 = a * c + b
        det = m1122 - m12 * m12
        return (x_dd + (m22 * qx - m12 * qp) / det, phi_dd + (m11 * qp - m12 * qx) / det,
                delta_dd + (tz * c - tx * s) / (j0 * c * c + jh * (1.0 - c * c)))
    push.force = (fx, fz)
    return push


def pushed_qx(push, phi) -> float:
    """``Q_x`` of the wrench of :func:`pushed`'s ``push`` at the pitch ``phi`` (what the
    ground's contact force leaves out, :meth:`mip_sim.ground.Ground.settle`); ``0.0``
    without one (``push`` ``None``)."""
    if push is None:
        return 0.0
    fx, fz = push.force
    return fx * math.cos(phi) + fz * math.sin(phi)


def stage(accelerations, mass, limit, v_w, phi, phi_dot, delta_dot, u_l, u_r):
    """``(x'', phi', phi'', delta'')`` of one stage: the model's accelerations at the
    wheel speed ``v_w``, and the ground contact of :func:`mip_sim.integrator.rates`."""
    x_dd, phi_dd, delta_dd = accelerations(FLOAT, v_w, phi, phi_dot, delta_dot, u_l, u_r)
    if limit is not None and abs(phi) >= limit:
        sg = 1.0 if phi > 0 else -1.0 if phi < 0 else 0.0 if phi == 0 else phi
        if sg * phi_dd >= 0 and sg * phi_dot >= 0:      # resting on the ground
            return (x_dd + mass.m12(phi, FLOAT) / mass.m11 * phi_dd, 0.0 * phi_dot,
                    0.0 * phi_dd, delta_dd)
    return x_dd, phi_dot, phi_dd, delta_dd


def stage_accel(model, mass, L, limit, acc=None):
    """The drive's ``accel(z, u_l, u_r)`` of one robot on the documents' ground:
    ``[x'', phi'', delta'']``, components 1, 3, 5 of :func:`mip_sim.integrator.rates`;
    ``acc``: the accelerations with a wrench (:func:`pushed`; ``None``: none, ``L``
    unused)."""
    acc = model.accelerations if acc is None else acc

    def accel(z, u_l, u_r):
        x_dd, _, phi_dd, delta_dd = stage(acc, mass, limit, z[1], z[2], z[3], z[5], u_l, u_r)
        return [x_dd, phi_dd, delta_dd]
    return accel


def rates_floats(model, mass, z, u_l: float, u_r: float, limit, staged=None,
                 acc=None) -> list:
    """The derivative of :func:`rk4_floats`'s step at ``z`` (8 or 10 components), that of
    :func:`mip_sim.integrator.rates` and :meth:`mip_sim.ground.Ground.rates` there;
    ``staged``: :func:`stage` at ``z`` with these inputs when it is known; ``acc``: the
    accelerations with a wrench (:func:`pushed`; ``None``: the model's)."""
    v, d = z[1], z[4]
    sv = z[9] if len(z) > 8 else v
    a, q, b, c = staged or stage(model.accelerations if acc is None else acc, mass, limit,
                                 sv, z[2], z[3], z[5], u_l, u_r)
    out = [v, a, q, b, z[5], c, v * math.cos(d), v * math.sin(d)]
    if len(z) > 8:
        out += [sv, a]
    return out


def rk4_floats(model, mass, z, u_l: float, u_r: float, dt: float, limit, k1=None,
               acc=None) -> list:
    """One RK4 step of one robot (module docstring): 8 components, or 10 with a gripping
    tyre's ``s, s'`` (the model's accelerations at ``s'``, ``s'' = x''``).

    ``k1``: the derivative at ``z`` when it is known (the ground's contact decision
    evaluated it, :meth:`mip_sim.ground.Ground.settle`). ``acc``: the accelerations with
    an external wrench held over the step (:func:`pushed`; ``None``: the model's own). The
    ground contact's clamp after the step is the caller's.
    """
    acc = model.accelerations if acc is None else acc
    cos, sin = math.cos, math.sin
    x, v, p, w, d, r, X, Y = z[:8]
    wheel = len(z) > 8
    sv = z[9] if wheel else v
    h2, h6 = 0.5 * dt, dt / 6.0
    near = math.inf if limit is None else limit     # |phi| from which stage() has contact
    if k1 is None:
        if abs(p) < near:       # stage() off the ground contact: the model's own, pitch rate
            a1, b1, c1 = acc(FLOAT, sv, p, w, r, u_l, u_r)
            q1 = w
        else:
            a1, q1, b1, c1 = stage(acc, mass, limit, sv, p, w, r, u_l, u_r)
        xv1, yv1 = v * cos(d), v * sin(d)
    else:
        a1, q1, b1, c1, xv1, yv1 = k1[1], k1[2], k1[3], k1[5], k1[6], k1[7]
    # stage 2: z + h/2 k1 (the wheel's s'' is x'' while it grips)
    v2, p2, w2, d2, r2 = v + h2 * a1, p + h2 * q1, w + h2 * b1, d + h2 * r, r + h2 * c1
    sv2 = sv + h2 * a1 if wheel else v2
    if abs(p2) < near:
        a2, b2, c2 = acc(FLOAT, sv2, p2, w2, r2, u_l, u_r)
        q2 = w2
    else:
        a2, q2, b2, c2 = stage(acc, mass, limit, sv2, p2, w2, r2, u_l, u_r)
    # stage 3: z + h/2 k2
    v3, p3, w3, d3, r3 = v + h2 * a2, p + h2 * q2, w + h2 * b2, d + h2 * r2, r + h2 * c2
    sv3 = sv + h2 * a2 if wheel else v3
    if abs(p3) < near:
        a3, b3, c3 = acc(FLOAT, sv3, p3, w3, r3, u_l, u_r)
        q3 = w3
    else:
        a3, q3, b3, c3 = stage(acc, mass, limit, sv3, p3, w3, r3, u_l, u_r)
    # stage 4: z + h k3
    v4, p4, w4, d4, r4 = v + dt * a3, p + dt * q3, w + dt * b3, d + dt * r3, r + dt * c3
    sv4 = sv + dt * a3 if wheel else v4
    if abs(p4) < near:
        a4, b4, c4 = acc(FLOAT, sv4, p4, w4, r4, u_l, u_r)
        q4 = w4
    else:
        a4, q4, b4, c4 = stage(acc, mass, limit, sv4, p4, w4, r4, u_l, u_r)
    dv = a1 + 2.0 * (a2 + a3) + a4
    new = [x + h6 * (v + 2.0 * (v2 + v3) + v4),
           v + h6 * dv,
           p + h6 * (q1 + 2.0 * (q2 + q3) + q4),
           w + h6 * (b1 + 2.0 * (b2 + b3) + b4),
           d + h6 * (r + 2.0 * (r2 + r3) + r4),
           r + h6 * (c1 + 2.0 * (c2 + c3) + c4),
           X + h6 * (xv1 + 2.0 * (v2 * cos(d2) + v3 * cos(d3)) + v4 * cos(d4)),
           Y + h6 * (yv1 + 2.0 * (v2 * sin(d2) + v3 * sin(d3)) + v4 * sin(d4))]
    if wheel:
        new += [z[8] + h6 * (sv + 2.0 * (sv2 + sv3) + sv4), sv + h6 * dv]
    return new


def held_rk4_floats(model, dynamics, z, u_l: float, u_r: float, dt: float) -> list:
    """One RK4 step of the held body (:meth:`PlantModel.held_derivative`, the wheels
    spinning free, ``dynamics`` its :meth:`~PlantModel.held_wheel_dynamics`) on the 8
    floats ``z``: :func:`mip_sim.integrator.rk4_step` with ``held=True`` bit for bit (its
    derivative's zero components add ``0.0``)."""
    acc = model.held_accelerations
    x, v, p, w, d, r, X, Y = z
    h2, h6 = 0.5 * dt, dt / 6.0
    a1, c1 = acc(v, r, u_l, u_r, dynamics)
    v2, r2 = v + h2 * a1, r + h2 * c1
    a2, c2 = acc(v2, r2, u_l, u_r, dynamics)
    v3, r3 = v + h2 * a2, r + h2 * c2
    a3, c3 = acc(v3, r3, u_l, u_r, dynamics)
    v4, r4 = v + dt * a3, r + dt * c3
    a4, c4 = acc(v4, r4, u_l, u_r, dynamics)
    still = h6 * (0.0 + 2.0 * (0.0 + 0.0) + 0.0)
    return [x + h6 * (v + 2.0 * (v2 + v3) + v4), v + h6 * (a1 + 2.0 * (a2 + a3) + a4),
            p + still, w + still, d + h6 * (r + 2.0 * (r2 + r3) + r4),
            r + h6 * (c1 + 2.0 * (c2 + c3) + c4), X + still, Y + still]
