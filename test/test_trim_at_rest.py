"""The trim learnt at rest before arming (``compensation.trim_at_rest``,
:mod:`mip_control.control.compensation`), against its oracles.

- on the linear ZOH model a free robot standing still at its balance point, its estimate
  off by ``b``: the trim after ``n`` disarmed samples is ``b n / (n + k0)`` to 1e-12 (the
  observer's running mean with its prior of ``k0`` samples), the input offset stays 0;
- an arm request is refused until ``n`` reaches ``arm_hold_time / dt`` and taken at that
  sample, the trim going on as the same running mean: the arming transient is a fraction
  of the one of the trim starting at 0;
- a robot in motion is armed at once and its trim starts afresh;
- robot ``k`` of a batch (some armed, some still learning at rest, one rolling down a
  slope) is its one-robot loop bit for bit;
- the transporter's real profile meets the issue's goals in ``mip trials``: standstill
  drift <= 3 cm and the 3 deg crooked IMU's <= 5 cm (both missed without).
"""
from __future__ import annotations

import numpy as np
import pytest

from mip_control.analysis.trials import TRIALS, run_trial
from mip_control.config import load_config
from mip_control.control.balance import BalanceController, balance_config
from mip_control.control.design import DesignError
from mip_sim.closed_loop import ClosedLoop

CONFIGS = ['mip.yaml', 'twsbt.yaml']
ON = {'compensation.trim': True, 'compensation.input_offset': True,
      'compensation.trim_prior': 0.1, 'compensation.trim_at_rest': True}
BY_NAME = {t.name: t for t in TRIALS}


def controller(config, **params):
    cfg = load_config(config)
    model = cfg.model('balance_controller')
    p = {**cfg.node_params('balance_controller'), 'soft_start_time': 0.0, 'auto_arm': False,
         **params}
    return BalanceController(model, p), balance_config(model, p)


def stand(ctrl, design, b, samples, arm_from=0):
    """The linear ZOH model from rest, its estimate off by ``b``: ``samples`` periods, an
    arm request every period from ``arm_from``; the trims, the positions and the sample
    the request was taken at."""
    x, dt = np.zeros(4), design.dt
    trims, xs, armed_at = [], [], None
    for k in range(samples):
        out = ctrl.step(k * dt, dt, x[1], x[2] + b, x[3], 0.0)
        trims.append(ctrl.compensation.trim)
        if k >= arm_from and armed_at is None and ctrl.request_arm(True, k * dt)[0]:
            armed_at = k
        xs.append(x[0])
        x = design.Ad @ x + design.Bd[:, 0] * (out.left + out.right)
    return np.array(trims), np.array(xs), armed_at


@pytest.mark.parametrize('config', CONFIGS)
def test_the_trim_at_rest_is_the_running_mean_and_arming_waits_for_the_hold(config):
    """3 deg of estimate offset (beyond the armed band 0.05 rad, within the rest band):
    disarmed, the free robot stands (the ZOH model's equilibrium), and the trim after ``n``
    learning samples is ``b n / (n + k0)``; arming is refused until ``n = arm_hold_time /
    dt`` (200 samples, the prior's pull then 20 / 220 of ``b``), and armed the trim goes on
    as the same running mean (on the linear model every sample's offset is ``b``, armed or
    not) until its memory reaches ``tau_trim``, then forgets at ``dt / tau_trim``. The
    robot's largest excursion from where it armed is then under 0.4 of the one with the
    trim from 0 at arming (without the trim at rest), centimetres."""
    ctrl, bc = controller(config, **ON)
    c, b = bc.compensation, np.radians(3.0)
    n_arm = c.rest_samples
    assert n_arm == pytest.approx(bc.params['arm_hold_time'] / bc.dt) and n_arm == 200
    trims, xs, armed_at = stand(ctrl, bc.design, b, 1200)
    assert armed_at == n_arm and ctrl.safety.armed
    assert trims[armed_at] == pytest.approx(b * 200 / 220, rel=1e-12)
    theta, expected = 0.0, [0.0]            # the first sample has no prediction yet
    for n in range(1, trims.size):
        theta -= max(c.trim_gain, 1.0 / (n + c.trim_prior)) * (theta - b)
        expected.append(theta)
    assert np.abs(trims - expected).max() < 1e-12
    assert np.abs(trims[:armed_at + 1] - b * np.arange(armed_at + 1)
                  / (np.arange(armed_at + 1) + c.trim_prior)).max() < 1e-12
    plain, _ = controller(config, **{**ON, 'compensation.trim_at_rest': False})
    _, xs_plain, armed_plain = stand(plain, bc.design, b, 1200, arm_from=armed_at)
    assert armed_plain == armed_at
    still, kicked = np.abs(xs).max(), np.abs(xs_plain).max()
    assert still < 0.4 * kicked and kicked > 0.01


def test_the_refusal_says_how_far_the_trim_is():
    ctrl, bc = controller('twsbt.yaml', **ON)
    stand(ctrl, bc.design, 0.02, 50, arm_from=10**9)
    ok, message = ctrl.request_arm(True, 50 * bc.dt)
    assert not ok and message == ('the trim is learning the balance point at rest (49 of 200 '
                                  'samples: arm_hold_time 1 s)')


def test_a_robot_in_motion_arms_at_once_and_its_trim_starts_afresh():
    """50 samples at rest (the trim learning), then one at 0.05 m/s (above the 0.01 m/s of
    rest): the arm request is taken at once and the trim, learnt from too little rest,
    starts again from 0 (as without the trim at rest)."""
    ctrl, bc = controller('twsbt.yaml', **ON)
    trims, _, _ = stand(ctrl, bc.design, 0.02, 50, arm_from=10**9)
    assert trims[-1] == pytest.approx(0.02 * 49 / 69, rel=1e-12)
    assert not ctrl.request_arm(True, 50 * bc.dt)[0]
    ctrl.step(50 * bc.dt, bc.dt, 0.05, 0.02, 0.0, 0.0)
    assert ctrl.request_arm(True, 50 * bc.dt)[0]
    assert ctrl.compensation.trim == 0.0 and ctrl.compensation.trim_samples == 0.0


def test_trim_at_rest_needs_the_trim():
    with pytest.raises(DesignError, match='compensation.trim_at_rest'):
        controller('twsbt.yaml', **{'compensation.trim_at_rest': True})


def test_automatic_arming_waits_for_the_trim_too():
    """auto_arm after arm_hold_time (0.5 s: 100 samples) upright: the hold is due at sample
    100, the trim's 100 samples one later (the first sample has no prediction): armed at
    101 on the trim ``b 100 / (100 + k0)``, which that armed sample, the running mean's
    101st, moves on by ``1 / (101 + k0)`` of what is left."""
    ctrl, bc = controller('twsbt.yaml', **ON, auto_arm=True, arm_hold_time=0.5)
    dt, b = bc.dt, 0.01
    for k in range(150):
        ctrl.step(k * dt, dt, 0.0, b, 0.0, 0.0)
        if ctrl.safety.armed:
            break
    left = b * 20 / 120 * (1.0 - 1.0 / 121)
    assert k == 101 and ctrl.compensation.trim == pytest.approx(b - left, rel=1e-12)


@pytest.mark.slow
def test_robot_k_of_a_batch_is_its_one_robot_loop_with_the_trim_at_rest():
    """twsbt_real (no sample drops), three robots asking to arm every 0.05 s: a straight one
    and a 3 deg crooked IMU learn at rest and arm after the hold, one on a 5 deg slope rolls
    and arms at once: each robot's truth is its one-robot run's, bit for bit."""
    cfg = load_config('twsbt_real.yaml', ['plant_sim.sensors.drop_rate=0'])   # (a batch)
    plants = [{}, {'sensors.imu_misalignment': [0.0, np.radians(3.0)]},
              {'ground.slope': np.radians(5.0)}]

    def run(loop, robots=None):
        arm_times = np.full(3 if robots else 1, np.nan)
        while loop.t < 1.5:
            loop.advance(loop.t + 0.05)
            mask = np.isnan(arm_times) if robots else None
            ok = loop.request_arm(True, mask)[0]
            arm_times = np.where(np.isnan(arm_times) & ok, loop.t, arm_times)
        return loop.trace.arrays()[0], arm_times

    batch, times = run(ClosedLoop.from_config(cfg, plant=plants, seed=[0, 0, 0]), robots=3)
    assert times[2] < 0.2 and times[0] > 1.0 and times[1] > 1.0
    for k, plant in enumerate(plants):
        one, t1 = run(ClosedLoop.from_config(cfg, overrides={'plant_sim': plant}))
        assert t1[0] == times[k]
        for key in ('v', 'phi', 'X'):
            assert np.array_equal(batch[key][:, k], one[key]), (k, key)


@pytest.mark.slow
def test_the_real_transporter_meets_the_drift_goals():
    """``mip trials --config twsbt_real.yaml``, compensation on: standstill drift <= 3 cm
    and the 3 deg crooked IMU's <= 5 cm from the arm point (the goals of the issue; with
    the trim from 0 at arming, trim_at_rest off, both are missed: docs/real_robot.md), the
    pitch's RMS <= 0.005 rad and peak-to-peak <= 0.01 rad."""
    cfg = load_config('twsbt_real.yaml')
    still = run_trial(BY_NAME['standstill'], cfg)
    crooked = run_trial(BY_NAME['crooked_imu'], cfg)
    assert still['drift_m'] <= 0.03 and still['armed_at_end']
    assert still['pitch_rms_rad'] <= 0.005 and still['pitch_p2p_rad'] <= 0.01
    assert crooked['drift_m'] <= 0.05 and crooked['armed_at_end']
