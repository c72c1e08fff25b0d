"""Stand modes of the plant: some generalised coordinates held by a rig (no rclpy).

An identification rig holds some of ``q = [x, phi, delta]`` fixed and lets the others
move. With the model's own equations ``M(phi) q'' = f(q, q', u)`` (the free accelerations
``a = M^-1 f`` of :meth:`~mip_control.models.base.PlantModel.accelerations`, hence
``f = M a``), a constraint force acting on the held coordinates ``H`` only keeps
``q_H'' = 0`` and leaves the free ones ``F`` to

    M_FF q_F'' = f_F = (M a)_F

(the reduced dynamics: rows and columns of ``M`` of the free coordinates). ``M`` is the
:class:`~mip_sim.integrator.MassMatrix` (``M_12 = a cos phi + b``, ``M_33 = J(phi)``,
yaw decoupled), so:

``axle``
    The axle fixed to the stand and the wheels locked to it (they cannot turn in the
    world): ``x`` and ``delta`` held, the body swings about the axle,
    ``phi'' = a_phi + M_12 / M_22 a_x`` with ``x' = delta' = 0``. The motor stator turns
    with the body, its rotor with the locked wheel: the encoders read ``-phi`` (wheel
    angle relative to the chassis) and the motor torque acts on the body (its reaction),
    the back-emf on the relative speed. The swing and hold experiments of ``mip
    identify``.
``upright``
    The body held upright by hand, the wheels on the ground: ``phi`` held (``phi = phi' =
    0`` kept), ``x'' = a_x + M_12 / M_11 a_phi`` (as the ground contact of
    :mod:`mip_sim.integrator`) and ``delta'' = a_delta``. The spin experiment.
"""
from __future__ import annotations

from mip_sim.integrator import Plant, _rk4

__all__ = ['STAND_MODES', 'stand_rates', 'step_stand', 'StandPlant']

#: Values of the plant_sim parameter ``stand`` ('' = off: the free robot).
STAND_MODES = ('', 'axle', 'upright')


def stand_rates(xp, model, mass, z, u_l, u_r, mode: str):
    """Derivative of the 8-wide state under the stand ``mode`` (module docstring), as 8
    components (floats, or arrays of a batch)."""
    x_dot, phi, phi_dot, delta_dot = z[1], z[2], z[3], z[5]
    zero = 0.0 * phi
    if mode == 'axle':
        a_x, a_phi, _ = model.accelerations(xp, zero, phi, phi_dot, zero, u_l, u_r)
        phi_dd = a_phi + mass.m12(phi, xp) / mass.m22 * a_x
        return zero, zero, phi_dot, phi_dd, zero, zero, zero, zero
    if mode == 'upright':
        a_x, a_phi, a_d = model.accelerations(xp, x_dot, zero, zero, delta_dot, u_l, u_r)
        x_dd = a_x + mass.m12(zero, xp) / mass.m11 * a_phi
        return (x_dot, x_dd, zero, zero, delta_dot, a_d, x_dot * xp.cos(z[4]),
                x_dot * xp.sin(z[4]))
    raise ValueError(f"stand must be one of {STAND_MODES[1:]}, got {mode!r}")


def step_stand(plant, rk4) -> None:
    """One sensor period of a :class:`~mip_sim.integrator.Plant` on its stand: ``rk4``
    substeps (the integrator's RK4 on a list of components) of :func:`stand_rates` with
    the held input, then the accelerations at the new sample (for the accelerometer).
    Wrenches and the ground do not apply (the rig)."""
    xp, model, mass, mode = plant.xp, plant.model, plant.mass, plant.stand
    u_l, u_r = plant._u = plant.current_input()
    z = xp.unstack(plant.state)
    for _ in range(plant.substeps):
        z = rk4(lambda s: list(stand_rates(xp, model, mass, s, u_l, u_r, mode)), z,
                 plant.dt)
    plant.t_ns += plant.period_ns
    now = stand_rates(xp, model, mass, z, u_l, u_r, mode)[:6]
    plant.state, plant.accel = xp.stack(z), xp.stack(now)


class StandPlant(Plant):
    """A :class:`~mip_sim.integrator.Plant` on the rig ``stand`` (:data:`STAND_MODES`):
    the same robot, stepped by :func:`step_stand` (keyword ``stand``; the rest as
    :class:`~mip_sim.integrator.Plant`, without ``held`` or a drive)."""

    def __init__(self, *args, stand: str, **kwargs):
        if stand not in STAND_MODES[1:]:
            raise ValueError(f"stand must be one of {STAND_MODES[1:]}, got {stand!r}")
        super().__init__(*args, **kwargs)
        self.stand = stand

    def step_control_period(self) -> None:
        """One sensor period on the rig (:func:`step_stand`)."""
        step_stand(self, _rk4)
