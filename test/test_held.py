"""Held-body mode of the plant (motor identification, document 000 section 4.2)."""
import math

import numpy as np
import pytest

from mip_control.models.motor import motor_constants, motor_state_space
from mip_control.models.registry import make_model
from mip_control.parameters.files import read_params_file
from mip_sim.integrator import Plant


@pytest.fixture(params=['mip.yaml', 'twsbt.yaml'])
def model(request, repo_root):
    return make_model(read_params_file(repo_root / 'config' / request.param))


def test_mip_held_wheel_is_motor_model_4_14(repo_root):
    m = make_model(read_params_file(repo_root / 'config' / 'mip.yaml'))
    A, B = motor_state_space(motor_constants(m.params))
    assert m.held_wheel_dynamics() == pytest.approx((A[1, 1], B[1, 0]), rel=1e-12)
    assert m.held_wheel_dynamics() == pytest.approx((-2.299, 3.002), abs=1e-3)


def test_held_wheels_follow_first_order_step_response(model):
    a, b = model.held_wheel_dynamics()
    u = np.array([0.3, 0.7]) * model.input_limit
    plant = Plant(model, 1000.0, 200.0, command_timeout=0.0, held=True)
    T = 2.0
    plant.set_command(u)
    for _ in range(int(round(T * 200))):
        plant.step_control_period()
    r, D = model.wheel_radius, model.track
    x, x_dot, phi, phi_dot, delta, delta_dot, X, Y = plant.state
    w_l = (x_dot - D / 2 * delta_dot) / r
    w_r = (x_dot + D / 2 * delta_dot) / r
    expected = -b * u / a * (1 - math.exp(a * T))          # omega(t) of w' = a w + b u
    np.testing.assert_allclose([w_l, w_r], expected, rtol=1e-9)
    angle = -b * u / a * (T - (math.exp(a * T) - 1) / a)  # its integral
    np.testing.assert_allclose([(x - D / 2 * delta) / r, (x + D / 2 * delta) / r], angle,
                               rtol=1e-9)
    assert phi == 0.0 and phi_dot == 0.0 and X == 0.0 and Y == 0.0
    assert np.all(plant.accel == 0.0)
