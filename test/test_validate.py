"""Document 000 section 4.5: zero-input responses about the hanging point (no ROS graph)."""
from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from mip_control.analysis.validate import (
    FRICTION_KEYS,
    PRINTED_OVERRIDES,
    friction_release,
    oscillation,
    pendulum_period_ratio,
    validation_report,
    zero_input_response,
)
from mip_control.cli.analyze import add_analyze_arguments, analyze_main
from mip_control.config import load_config
from mip_control.models.registry import make_model
from mip_control.parameters.files import config_path, read_params_file


@pytest.fixture(scope='module')
def params():
    return read_params_file(config_path('mip.yaml'))


@pytest.fixture(scope='module')
def report(params):
    return validation_report(params)


def _curve(report, name, theta0, kind):
    return next(c for c in report['sets'][name]['curves']
                if c['theta0'] == theta0 and c['kind'] == kind)


def test_printed_parameters_give_the_printed_poles(params):
    # the document's own equations (the config's default reaction is the physical one)
    model = make_model({**params, **PRINTED_OVERRIDES, 'reaction_torque': 'document'})
    ev = np.linalg.eigvals(model.linearize('hanging')[0][:4, :4])
    pair = ev[np.argmax(ev.imag)]
    assert pair.real == pytest.approx(-0.206, abs=5e-4)
    assert pair.imag == pytest.approx(3.90, abs=5e-3)


@pytest.mark.parametrize('name', ['tables', 'printed'])
def test_linear_period_is_set_by_the_eigenvalues(report, name):
    s = report['sets'][name]
    re_, im = s['eigenvalue']
    for theta0 in (0.5, 0.95):
        c = _curve(report, name, theta0, 'linear')
        assert c['period'] == pytest.approx(2 * math.pi / im, rel=0.01)
        assert c['log_decrement'] == pytest.approx(2 * math.pi * -re_ / im, rel=0.02)
        assert c['cycles'] >= 4
    if name == 'printed':
        assert 2 * math.pi / im == pytest.approx(1.6105, abs=1e-3)


@pytest.mark.parametrize('name, tol', [('printed', 0.10), ('tables', 0.20)])
def test_large_swing_is_slower_like_a_pendulum(report, name, tol):
    """0.95 rad: longer period than the linear model, by about the pendulum formula.

    Compared on the first cycle (release to first return), whose amplitude decays from
    0.95 rad to the first peak: the formula is read at their geometric mean.
    """
    nl, lin = (_curve(report, name, 0.95, k) for k in ('nonlinear', 'linear'))
    small = _curve(report, name, 0.5, 'nonlinear')
    assert nl['period'] > lin['period'] and nl['first_period'] > lin['first_period']
    stretch = nl['first_period'] / lin['first_period'] - 1
    predicted = pendulum_period_ratio(nl['first_amplitude']) - 1
    assert stretch == pytest.approx(predicted, rel=tol)
    # amplitude dependence: 0.5 rad is stretched less than 0.95 rad
    assert small['first_period'] / lin['first_period'] - 1 < 0.4 * stretch


def test_zero_input_keeps_back_emf_braking(params):
    """0 V is not an open circuit: the back-emf drains the swing's energy."""
    from mip_control.models.mip import MipModel
    from mip_control.models.registry import validate
    model = make_model(params)
    t, theta, states = zero_input_response(model, 0.5, t_end=4.0)
    assert theta[0] == 0.5 and states[0, 2] == pytest.approx(math.pi - 0.5)
    rest = model.energy(model.operating_point('hanging'))
    e = model.energy(states) - rest
    # net decay (not monotone: document 000's back-emf uses x'/r, not the wheel speed
    # relative to the body, so over parts of a swing the 0 V motor feeds energy in)
    assert e[-1] < 0.3 * e[0]
    free = MipModel(validate(params, 'test'), back_emf=False)
    _, _, states = zero_input_response(free, 0.5, t_end=4.0)
    e_free = free.energy(states) - rest
    assert e_free[-1] == pytest.approx(e_free[0], rel=1e-6)    # without it: conserved


def test_oscillation_of_a_known_signal():
    t = np.arange(0, 20, 1e-3)
    y = np.exp(-0.1 * t) * np.cos(2 * math.pi * t / 1.7)
    period, dec, cycles = oscillation(t, y)
    assert period == pytest.approx(1.7, rel=1e-4)
    assert dec == pytest.approx(0.17, rel=1e-3)
    assert cycles >= 9


@pytest.mark.slow
def test_analyze_validate_json_and_plot(tmp_path, capsys):
    p = argparse.ArgumentParser()
    p.add_argument('--config', default=None)
    p.add_argument('--set', action='append', default=[])
    add_analyze_arguments(p)
    png = tmp_path / 'val.png'
    assert analyze_main(p.parse_args(['--validate', '--json', '--plot', str(png)])) == 0
    out = json.loads(capsys.readouterr().out)
    printed = out['validation']['sets']['printed']
    assert printed['eigenvalue'][0] == pytest.approx(-0.206, abs=5e-4)
    assert len(printed['curves']) == 4 and 't' not in printed['curves'][0]
    friction = out['validation']['friction']
    assert friction['drive']['drive.breakaway_torque'] == 0.22     # config/mip_real.yaml
    assert len(friction['curves']) == 4 and 't' not in friction['curves'][0]
    assert png.stat().st_size > 20_000


@pytest.fixture(scope='module')
def friction(params):
    real = load_config('mip_real.yaml').node_params('plant_sim')
    return friction_release(params, {k: real[k] for k in FRICTION_KEYS})


@pytest.mark.parametrize('theta0', [0.5, 0.95])
@pytest.mark.slow
def test_with_the_real_friction_the_release_decays_faster_then_the_wheels_stick(
        params, friction, theta0):
    """The releases on the plant with the real profile's Coulomb and break-away torques:
    over the first two cycles they decay faster than without (log decrement 4 % and more
    above); the wheels then stick to the body at a finite time (the ideal's never do),
    after which the robot swings as one rigid body rolling without slip, with no loss left:
    at the closed-form period of ``rolling_period`` (0.5 %) and a constant amplitude
    (1 %), while the ideal keeps decaying below it. The ideal is the plain RK4 release."""
    curves = {c['kind']: c for c in friction['curves'] if c['theta0'] == theta0}
    ideal, real = curves['ideal'], curves['friction']
    assert real['log_decrement'] > 1.04 * ideal['log_decrement']
    assert math.isnan(ideal['stuck_at']) and 2.0 < real['stuck_at'] < 10.0
    assert real['residual_period'] == pytest.approx(friction['rolling_period'], rel=0.005)
    assert real['final'] == pytest.approx(real['residual'], rel=0.01)
    assert 0.02 < real['residual'] < 0.1 * theta0 + 0.01
    assert ideal['final'] < 0.1 * real['final']
    model = make_model({**params, 'reaction_torque': 'physical'})
    t, theta, _ = zero_input_response(model, theta0, 15.0)
    np.testing.assert_allclose(ideal['theta'], theta, rtol=0, atol=1e-9)

