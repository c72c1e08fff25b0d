"""The one-robot RK4 written out on floats (:mod:`mip_sim.rk4_floats`) is the classical
step of :func:`mip_sim.integrator.rates` bit for bit (ROS-free).

Oracle: the generic step (:func:`mip_sim.integrator._rk4` on the components, the
derivative :func:`~mip_sim.integrator.rates`, or the ground's :meth:`Ground.rates` for a
gripping tyre), from random states including ones resting on the ground (the contact
branch) and pressing into it, for both models: every component equal.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from float_paths import LIMIT, random_states

from mip_control.config import load_config
from mip_control.control.ops import FLOAT
from mip_sim.ground import Ground
from mip_sim.integrator import MassMatrix, _clamp, _rk4, rates, rk4_step, rk4_step_components
from mip_sim.rk4_floats import held_rk4_floats, rk4_floats, stage_accel

DT = 1e-3


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_written_out_step_is_the_generic_one_bit_for_bit(name):
    """The documents' ground: 8 components, with and without the ground contact; the
    drive's accelerations (:func:`stage_accel`) those components of the derivative."""
    model = load_config(name).model('plant_sim')
    mass = MassMatrix(model)
    contact = 0
    for z, (ul, ur) in zip(*random_states(model)):
        for limit in (LIMIT, None):
            ref = _rk4(lambda s: rates(FLOAT, model, s, ul, ur, None, mass, 0.0, limit), z, DT)
            assert rk4_floats(model, mass, z, ul, ur, DT, limit) == ref
        contact += abs(z[2]) >= LIMIT
        # the integrator's own step takes the written-out one (and clamps after it)
        ref = _rk4(lambda s: rates(FLOAT, model, s, ul, ur, None, mass, 0.0, LIMIT), z, DT)
        ref[2], ref[3] = _clamp(FLOAT, ref[2], ref[3], LIMIT)
        assert rk4_step_components(FLOAT, model, z, ul, ur, DT, None, mass, 0.0, LIMIT) == ref
        # the drive's accelerations: those components of the derivative
        d = rates(FLOAT, model, z, ul, ur, None, mass, 0.0, LIMIT)
        assert stage_accel(model, mass, 0.0, LIMIT)(z, ul, ur) == [d[1], d[3], d[5]]
    assert contact >= 10


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_written_out_step_of_a_gripping_tyre_is_the_grounds_one_bit_for_bit(name):
    """A finite grip, the tyre gripping: 10 components (the wheel's ``s, s'`` apart from
    the travel, ``s'`` not equal to ``x'``), with the first stage computed or the one the
    contact decision evaluated (:meth:`Ground.settle`); and the drive's accelerations
    (``accel=True``) those components of the derivative."""
    model = load_config(name).model('plant_sim')
    mass = MassMatrix(model)
    g = Ground(model, mass, 0.0, 0.5)
    rng = np.random.default_rng(2)
    for z, (ul, ur) in zip(*random_states(model)):
        z = z + [float(rng.normal()), z[1] + float(rng.normal(0.0, 0.1))]
        assert g.grips_flat

        def f(s):       # the general lines (want_need: not the written-out gripping path)
            g.want_need = True
            out = g.rates(FLOAT, model, s, ul, ur, None, mass, 0.0, LIMIT)
            g.want_need = False
            return out
        ref = _rk4(f, z, DT)
        assert rk4_floats(model, g.mass, z, ul, ur, DT, LIMIT) == ref
        first = f(z)
        assert rk4_floats(model, g.mass, z, ul, ur, DT, LIMIT, first) == ref
        assert math.isfinite(ref[9]) and ref[9] != ref[1]
        # the derivative and the drive's accelerations of a gripping robot (written out):
        # the general lines' and those components of them
        d = f(z)
        assert list(g.rates(FLOAT, model, z, ul, ur, None, mass, 0.0, LIMIT)) == list(d)
        assert g.rates(FLOAT, model, z, ul, ur, None, mass, 0.0, LIMIT, accel=True) == [
            d[9], d[3], d[5], d[1]]


@pytest.mark.parametrize('name', ['mip.yaml', 'twsbt.yaml'])
def test_the_written_out_step_of_the_held_body_is_the_generic_one_bit_for_bit(name):
    """The body held in the air, the wheels free (:meth:`PlantModel.held_derivative`):
    :func:`held_rk4_floats` against :func:`rk4_step` with ``held=True``, every component
    equal; the drive's held accelerations those components of the held derivative."""
    model = load_config(name).model('plant_sim')
    dyn = model.held_wheel_dynamics()
    for z, (ul, ur) in zip(*random_states(model)):
        ref = rk4_step(model, np.array(z), np.array([ul, ur]), DT, held=True).tolist()
        assert held_rk4_floats(model, dyn, z, ul, ur, DT) == ref
        d = model.held_derivative(np.array(z[:6]), np.array([ul, ur]))
        assert list(model.held_accelerations(z[1], z[5], ul, ur, dyn)) == [d[1], d[5]]
