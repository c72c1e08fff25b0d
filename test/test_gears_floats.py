"""One robot's drive step with gear backlash written out on floats
(:mod:`mip_sim.gears_floats`) is :meth:`mip_sim.drive.Drive.step`'s bit for bit (ROS-free).

Oracle: the same closed loop with :attr:`Drive.written_out` off (the drive's generic step,
``_decide`` / ``Backlash.before`` / ``Ground.settle`` / ``_finish`` / ``Backlash.after``), from
the same seed: every trace array, the final state, the gears' state (gaps, rotor speeds and
angles, which are apart), the wheels' stick, the friction's and the tyre's work and the
battery equal. The runs cover the packaged real profiles (friction, battery, PWM, a gripping
tyre), the documents' ground (infinite grip), gears without friction, a tyre that breaks
away (the written-out step hands the step back to the generic one), pushes (a wrench's
steps written out too, :func:`mip_sim.rk4_floats.pushed`) and a robot lying
on the ground (the ground contact's branch and clamp), each with the gears apart, stuck
wheels and impacts many times over.
"""
from __future__ import annotations

import numpy as np
import pytest
from float_paths import assert_same_run

from mip_control.config import load_config
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim import gears_floats
from mip_sim.closed_loop import ClosedLoop

SECONDS = 3.0
PUSHED = [{'arm': True}, {'duration': 0.5}, {'push': [40.0, 2.0, 1.0]}, {'duration': 0.6},
          {'push': [-60.0, 0.0, -2.0]}, {'duration': 0.5, 'linear': 0.4}]
FALLEN = [{'duration': 0.1}]            # not armed: it falls and lies on the ground
CASES = [
    ('mip_real.yaml', {}, DEFAULT_SCENARIO),
    ('twsbt_real.yaml', {}, DEFAULT_SCENARIO),
    ('mip_real.yaml', {'ground.grip': float('inf')}, DEFAULT_SCENARIO),   # documents' ground
    ('twsbt_real.yaml', {'drive.coulomb_torque': 0.0, 'drive.breakaway_torque': 0.0},
     DEFAULT_SCENARIO),
    # set down leaning, so armed at once (in motion: no trim at rest), its first commands
    # break the tyre away
    ('twsbt_real.yaml', {'ground.grip': 0.4, 'initial_state.phi': 0.05}, DEFAULT_SCENARIO),
    ('mip_real.yaml', {}, PUSHED),      # wrenches: the generic step, then this one again
    ('twsbt_real.yaml', {}, PUSHED),
    ('mip_real.yaml', {'initial_state.phi': 0.3}, FALLEN),        # on the ground
    ('twsbt_real.yaml', {'initial_state.phi': -0.3, 'ground.grip': float('inf')}, FALLEN),
]


def _run(name, plant, steps, written_out, monkeypatch=None, counts=None):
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
    trace = loop.run(SECONDS, Scenario(steps))
    bk, g = drive.bk, loop.plant.ground
    ends = [loop.plant.state, bk.gap, bk.motor_speed, bk.motor_angle, bk.free, drive.stuck,
            drive.friction_work, drive.charge_drawn, drive.voltage, drive.applied,
            loop.plant.accel]
    if g is not None:
        ends += [g.slip_work, g.slipping, g.wheel]
    counts = {} if counts is None else counts
    counts['ground'] = int(np.sum(loop.plant.on_ground()))
    return trace.arrays(), [np.asarray(e, float) for e in ends]


@pytest.mark.parametrize('name, plant, steps', CASES)
def test_the_written_out_gear_step_is_the_drives_own_bit_for_bit(name, plant, steps,
                                                                  monkeypatch):
    counts = {'written': 0, 'handed back': 0, 'apart': 0, 'stuck': 0}
    fast, fast_end = _run(name, plant, steps, True, monkeypatch, counts)
    ref, ref_end = _run(name, plant, steps, False)
    assert_same_run(fast, fast_end, ref, ref_end)
    n = round(SECONDS * 1000)
    assert counts['written'] >= 0.5 * n
    assert counts['apart'] >= 100 and counts['stuck'] >= (0 if 'drive.breakaway_torque' in plant
                                                          else 50)
    if plant.get('ground.grip') == 0.4:
        assert counts['handed back'] >= 1
    if steps is PUSHED:                 # the pushes' steps written out too
        assert counts['written'] == n
    if steps is FALLEN:
        assert counts['ground'] == 1
