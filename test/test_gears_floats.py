"""One robot's drive step with gear backlash written out on floats
(:mod:`mip_sim.gears_floats`) is :meth:`mip_sim.drive.Drive.step`'s bit for bit (ROS-free).

Oracle: the same closed loop with :attr:`Drive.written_out` off (the drive's generic step,
``_decide`` / ``Backlash.before`` / ``Ground.settle`` / ``_finish`` / ``Backlash.after``), from
the same seed: every trace array, the final state, the gears' state (gaps, rotor speeds and
angles, which are apart), the wheels' stick, the friction's and the tyre's work and the
battery equal. The runs cover the packaged real profiles (friction, battery, PWM, a gripping
tyre), the documents' ground (infinite grip), gears without friction, and a tyre that
breaks away (the written-out step hands the step back to the generic one), each with the
gears apart, stuck wheels and impacts many times over.
"""
from __future__ import annotations

import numpy as np
import pytest

from mip_control.config import load_config
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim import gears_floats
from mip_sim.closed_loop import ClosedLoop

SECONDS = 3.0
CASES = [
    ('mip_real.yaml', {}),
    ('twsbt_real.yaml', {}),
    ('mip_real.yaml', {'ground.grip': float('inf')}),          # the documents' ground
    ('twsbt_real.yaml', {'drive.coulomb_torque': 0.0, 'drive.breakaway_torque': 0.0}),
    ('twsbt_real.yaml', {'ground.grip': 0.4}),                 # the tyre breaks away
]


def _run(name, plant, written_out, monkeypatch=None, counts=None):
    loop = ClosedLoop.from_config(load_config(name), seed=2, overrides={'plant_sim': plant})
    drive = loop.plant.drive
    drive.written_out = written_out
    if counts is not None:
        stepper = gears_floats._stepper

        def counting(*args):
            step = stepper(*args)

            def counted(*args):
                out = step(*args)
                counts['written'] += out is not None
                counts['handed back'] += out is None
                counts['apart'] += bool(drive.bk.free[0] or drive.bk.free[1])
                counts['stuck'] += bool(drive.stuck[0] or drive.stuck[1])
                return out
            return counted
        monkeypatch.setattr(gears_floats, '_stepper', counting)
    trace = loop.run(SECONDS, Scenario(DEFAULT_SCENARIO))
    bk, g = drive.bk, loop.plant.ground
    ends = [loop.plant.state, bk.gap, bk.motor_speed, bk.motor_angle, bk.free, drive.stuck,
            drive.friction_work, drive.charge_drawn, drive.voltage, drive.applied,
            loop.plant.accel]
    if g is not None:
        ends += [g.slip_work, g.slipping, g.wheel]
    return trace.arrays(), [np.asarray(e, float) for e in ends]


@pytest.mark.parametrize('name, plant', CASES)
def test_the_written_out_gear_step_is_the_drives_own_bit_for_bit(name, plant, monkeypatch):
    counts = {'written': 0, 'handed back': 0, 'apart': 0, 'stuck': 0}
    fast, fast_end = _run(name, plant, True, monkeypatch, counts)
    ref, ref_end = _run(name, plant, False)
    for a, b in zip(fast, ref):
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    for a, b in zip(fast_end, ref_end):
        assert np.array_equal(a, b, equal_nan=True)
    steps = round(SECONDS * 1000)
    assert counts['written'] >= 0.5 * steps
    assert counts['apart'] >= 100 and counts['stuck'] >= (0 if 'drive.breakaway_torque' in plant
                                                          else 50)
    if plant.get('ground.grip') == 0.4:
        assert counts['handed back'] >= 1
