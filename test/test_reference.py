"""The shaped speed reference: its limits, and what the linear model does with it (no ROS)."""
import math

import numpy as np
import pytest

from mip_control.analysis.steps import linear_speed_step, step_metrics
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.control.reference import ShapedReference

CONFIGS = ['mip.yaml', 'twsbt.yaml']


def config(name, *sets):
    cfg = load_config(name, list(sets))
    return balance_config(cfg.model('balance_controller'), cfg.node_params('balance_controller'))


def motion(bal, target=0.5, duration=4.0):
    ref = ShapedReference(bal.limits)
    return [ref.step(target, bal.dt) for _ in range(int(duration / bal.dt))]


@pytest.mark.parametrize('name', CONFIGS)
def test_limits_hold_along_the_motion(name):
    bal = config(name, 'reference_smoothing=0')      # the unfiltered motion
    lim = bal.limits
    r = motion(bal)
    v = np.array([s.speed for s in r])
    a = np.array([s.accel for s in r])
    j = np.array([s.jerk for s in r])
    assert a.max() <= lim.accel * (1 + 1e-9) and a.max() > 0.99 * lim.accel
    assert np.abs(j).max() <= lim.jerk
    # rising jerk: the wheels run back at most max_rollback (plus what the motion gained)
    assert np.all(lim.c * j <= lim.rollback + np.maximum(v, 0.0) + 1e-12)
    # the reference state is the flat output's: phi = kappa a, phi_dot = kappa j,
    # x_dot = v - c j
    kappa = bal.design.lean_per_accel
    np.testing.assert_allclose([s.phi for s in r], kappa * a, atol=1e-12)
    np.testing.assert_allclose([s.phi_dot for s in r], kappa * j, atol=1e-12)
    x_dot = np.array([s.x_dot for s in r])
    np.testing.assert_allclose(x_dot, v - lim.c * j, atol=1e-12)
    # ... which never runs back further than the bound and arrives without overshoot
    assert x_dot.min() >= -lim.rollback - 1e-12
    assert x_dot.max() <= 0.5 * (1 + 0.02)
    assert v[-1] == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize('name', CONFIGS)
def test_lean_bound_sets_the_acceleration(name):
    bal = config(name)
    lean = bal.params['max_lean']
    assert bal.limits.accel == pytest.approx(lean / bal.design.lean_per_accel, rel=0.01)
    faster = config(name, f'max_lean={2 * lean}')
    assert faster.limits.accel == pytest.approx(2 * bal.limits.accel, rel=0.02)
    capped = config(name, 'max_accel=0.1')
    assert capped.limits.accel == 0.1


@pytest.mark.parametrize('name', CONFIGS)
def test_linear_loop_follows_the_reference(name):
    """On the linear model the feed-forward does the tracking: the wheel speed stays
    within 1 % of the step of the shaped reference, so the step metrics are the
    reference's own (the lean at most max_lean, the roll-back at most max_rollback)."""
    bal = config(name)
    t, v, phi, u = linear_speed_step(bal)
    ref = np.array([s.x_dot for s in motion(bal, duration=t[-1] + bal.dt)])[:len(t)]
    assert np.abs(v - ref).max() < 0.01 * 0.5
    m = step_metrics(t, v, 0.5, pitch=phi)
    assert m['peak_pitch_rad'] <= bal.params['max_lean'] * 1.01
    assert m['backward'] <= bal.params['max_rollback'] * 1.01
    assert m['overshoot'] < 0.01
    # the smoothed motion's snap is finite: the input stays within the common-mode range
    limit = load_config(name).model('balance_controller').input_limit
    assert np.abs(u).max() < 2 * limit
    # unsmoothed, x_dot_ref = v - c j jumps where the jerk does (the wheels cannot)
    rough = config(name, 'reference_smoothing=0')
    jumps = [np.abs(np.diff([s.x_dot for s in motion(b)])).max() for b in (rough, bal)]
    assert jumps[0] > 5 * jumps[1]


def test_step_metrics_on_a_known_response():
    t = np.linspace(0, 5, 501)
    y = 1 - np.exp(-t) * np.cos(3 * t)
    m = step_metrics(t, y, 1.0)
    tp = (math.pi - math.atan(1 / 3)) / 3                # y' = 0: tan(3 t) = -1/3
    assert m['overshoot'] == pytest.approx(-math.exp(-tp) * math.cos(3 * tp), rel=1e-3)
    assert m['backward'] == 0.0
    inside = np.abs(y - 1) <= 0.05
    last_out = t[~inside][-1]
    assert last_out < m['settle_s'] <= last_out + 0.011
    assert math.isnan(step_metrics(t, -y, 1.0)['settle_s'])
