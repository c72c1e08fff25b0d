"""Plant and block benchmarks without ROS: ours against the obvious alternatives.

Every figure is measured here, side by side in one run, on the same states and inputs:
states and held inputs are taken from a ROS-free closed-loop run of the config's demo
scenario (:class:`mip_sim.closed_loop.ClosedLoop`), so each integrator integrates the
same control periods.

- our plant, one robot: one control period (``physics_rate / sensor_rate`` RK4 steps on
  Python floats, :meth:`mip_sim.integrator.Plant.step_control_period`);
- ``scipy.integrate.solve_ivp`` (RK45, its default tolerances) over each period;
- python-control's ``input_output_response`` over the whole run (zero-order-hold input);
- the accuracy of our period against ``solve_ivp`` (DOP853, rtol = atol = 1e-12);
- the batch path as a sweep runs it: the plant of ``N`` robots built as a sweep builds
  them (:class:`mip_sim.simulator.Simulator` of ``N`` plant_sim snapshots; the config's
  parameters, as a region-of-attraction or push sweep has them), numpy columns,
  robot-steps per second;
- the per-period cost of the estimator and the two controllers in the ROS-free loop;
- the non-ideal plant (the ``*_real.yaml`` profile's friction, battery, PWM:
  :mod:`mip_sim.drive`) against the ideal one, one period each from the same states and
  inputs of the real profile's demo run.
"""
from __future__ import annotations

import time
import timeit

import numpy as np

__all__ = ['plant_figures', 'block_figures', 'closed_loop_samples', 'drive_figures',
           'drive_replay']


def closed_loop_samples(config, seconds: float = 2.0):
    """``(loop, states (K, 8), inputs (K, 2))``: the plant's state and held input at the
    start of each control period of a closed-loop run of the demo scenario."""
    from mip_control.scenario import DEFAULT_SCENARIO, Scenario
    from mip_sim.closed_loop import ClosedLoop

    loop = ClosedLoop.from_config(config, record=False)
    plant = loop.plant
    states, inputs = [], []
    step = plant.step_control_period

    def recording():
        states.append(plant.state.copy())
        step()
        inputs.append(np.array(plant.u_applied))

    plant.step_control_period = recording
    try:
        loop.run(seconds, Scenario(DEFAULT_SCENARIO))
    finally:
        plant.step_control_period = step
    return loop, np.array(states), np.array(inputs)


def _best(fn, number: int, repeat: int = 5) -> float:
    """Best of ``repeat`` mean seconds per call (timeit's advice: the minimum)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def plant_figures(config, quick: bool = False) -> dict:
    """The plant's figures for one config (keys documented in :mod:`mip_control.bench`)."""
    import control as ct
    from scipy.integrate import solve_ivp

    from mip_sim.integrator import Plant, derivative8, rk4_step_floats
    from mip_sim.simulator import Simulator

    loop, states, inputs = closed_loop_samples(config, 1.0 if quick else 2.0)
    inputs_f = inputs.tolist()
    plant = loop.plant
    model, period, dt = plant.model, plant.period_ns * 1e-9, plant.dt
    mass, L, gpl = plant.mass, plant.L, plant.ground_pitch_limit
    k = len(states)

    # ours: one robot, one period from each recorded state (floats inside)
    probe = Plant(model, 1.0 / dt, 1.0 / period, 0.0, gpl, 0.1, states[0])
    cursor = iter(range(10**9))

    def ours():
        i = next(cursor) % k
        probe.state = states[i]
        probe.set_command(inputs[i])
        probe.step_control_period()

    ours_period = _best(ours, number=k, repeat=3 if quick else 5)
    z, cursor_rk4 = [s.tolist() for s in states], iter(range(10**9))

    def rk4():
        i = next(cursor_rk4) % k
        rk4_step_floats(model, z[i], *inputs_f[i], dt, None, mass, L, gpl)

    rk4_step = _best(rk4, number=k, repeat=3 if quick else 5)

    def f(t, y, u):
        return derivative8(model, y, u, mass=mass, L=L, ground_pitch_limit=gpl)

    def per_period_solve_ivp(n):
        start = time.perf_counter()
        for i in range(n):
            solve_ivp(f, (0.0, period), states[i], args=(inputs[i],))
        return (time.perf_counter() - start) / n

    n_ivp = min(k, 40 if quick else 100)
    ivp_period = min(per_period_solve_ivp(n_ivp) for _ in range(2 if quick else 3))

    # python-control: the same run as one simulation with a zero-order-hold input
    sys = ct.nlsys(lambda t, x, u, params: derivative8(model, x, u, mass=mass, L=L,
                                                       ground_pitch_limit=gpl),
                   None, inputs=2, states=8, outputs=8, name='plant')
    n_ct = min(k, 40 if quick else 100)
    T = np.arange(n_ct + 1) * period
    U = np.vstack([inputs[:n_ct], inputs[n_ct - 1:n_ct]]).T
    start = time.perf_counter()
    ct.input_output_response(sys, T, U, states[0], solve_ivp_method='RK45')
    ct_period = (time.perf_counter() - start) / n_ct

    # accuracy: our period against a tight reference from the same state and input
    errors = []
    for i in range(0, k, 2 if quick else 1):
        probe.state = states[i]
        probe.set_command(inputs[i])
        probe.step_control_period()
        ref = solve_ivp(f, (0.0, period), states[i], args=(inputs[i],), method='DOP853',
                        rtol=1e-12, atol=1e-12).y[:, -1]
        errors.append(np.abs(probe.state - ref).max())

    # the batch path: N robots of a sweep near the recorded states
    n = 1024
    rng = np.random.default_rng(0)
    batch = Simulator([{**config.node_params('plant_sim'), 'command_timeout': 0.0}] * n).plant
    batch.reset(states[rng.integers(0, k, n)])
    batch.set_command(inputs[rng.integers(0, k, n)].T)
    batch.step_control_period()                              # warm
    periods = 5 if quick else 20
    batch_period = _best(batch.step_control_period, number=periods,
                         repeat=3 if quick else 5)
    steps = plant.substeps
    return {
        'substeps': steps,
        'rk4_step_us': rk4_step * 1e6,
        'period_us': ours_period * 1e6,
        'solve_ivp_period_us': ivp_period * 1e6,
        'control_period_us': ct_period * 1e6,
        'vs_solve_ivp': ivp_period / ours_period,
        'vs_control': ct_period / ours_period,
        'max_error': float(max(errors)),
        'batch_n': n,
        'batch_msteps': n * steps / batch_period / 1e6,
    }


def drive_replay(real, seconds: float):
    """What :func:`drive_figures` replays: ``(ideal, nonideal, replayer, k)``, the ideal
    and the non-ideal plant of the profile ``real`` (a config with the drive's parameters),
    and ``replayer(plant)``: a function that steps ``plant`` through one control period from
    the next of the ``k`` states and held inputs of ``real``'s demo run (``seconds`` of it),
    in order and over again."""
    from mip_sim.integrator import Plant
    from mip_sim.simulator import Simulator

    loop, states, inputs = closed_loop_samples(real, seconds)
    k = len(states)
    ideal = loop.plant
    nonideal = Simulator({**real.node_params('plant_sim'), 'command_timeout': 0.0}).plant
    plain = Plant(ideal.model, 1.0 / ideal.dt, 1e9 / ideal.period_ns, 0.0,
                  ideal.ground_pitch_limit, 0.1, states[0])

    def replayer(plant):
        cursor = iter(range(10**9))
        ground = plant.ground if plant.ground is not None and plant.ground.traction else None

        def period():
            i = next(cursor) % k
            plant.state = states[i]
            if ground is not None:      # the tyre of the replayed state (the demo grips)
                ground.wheel = [float(states[i][0]), float(states[i][1])]
            plant.set_command(inputs[i])
            plant.step_control_period()
        return period
    return plain, nonideal, replayer, k


def drive_figures(real, quick: bool = False) -> dict:
    """One control period of the non-ideal plant of the profile ``real`` (a config with
    the drive's parameters) against the same robot's ideal plant, from the same states
    and held inputs of ``real``'s demo run, replayed in order (wheels that stick, stick)."""
    plain, nonideal, replayer, k = drive_replay(real, 1.0 if quick else 2.0)
    a, b = (_best(replayer(p), number=k, repeat=3 if quick else 5) for p in (plain, nonideal))
    return {'ideal_period_us': a * 1e6, 'nonideal_period_us': b * 1e6,
            'nonideal_vs_ideal': b / a}


def block_figures(config, seconds: float = 4.0, repeat: int = 3) -> dict:
    """Mean cost per control period (us) of each block in the ROS-free closed loop (the
    best of ``repeat`` runs for each figure: other work on the machine only adds)."""
    runs = [_block_run(config, seconds) for _ in range(repeat)]
    out = {k: min(r[k] for r in runs) for k in runs[0] if k != 'loop_rtf'}
    out['loop_rtf'] = max(r['loop_rtf'] for r in runs)
    return out


def _block_run(config, seconds: float) -> dict:
    from mip_control.scenario import DEFAULT_SCENARIO, Scenario
    from mip_sim.closed_loop import ClosedLoop

    loop = ClosedLoop.from_config(config, record=False)
    spent = {'estimator': 0.0, 'steering': 0.0, 'balance': 0.0, 'plant': 0.0,
             'sensors': 0.0}
    clock = time.perf_counter

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = clock()
            out = fn(*args, **kwargs)
            spent[name] += clock() - start
            return out
        return wrapper

    loop.estimator.update_at = timed('estimator', loop.estimator.update_at)
    loop.steering.step = timed('steering', loop.steering.step)
    loop.balance.step = timed('balance', loop.balance.step)
    loop.plant.step_control_period = timed('plant', loop.plant.step_control_period)
    loop.sensors.sample = timed('sensors', loop.sensors.sample)
    start = clock()
    loop.run(seconds, Scenario(DEFAULT_SCENARIO))
    wall = clock() - start
    periods = round(seconds / (loop.plant.period_ns * 1e-9))
    out = {f'{k}_us': v / periods * 1e6 for k, v in spent.items()}
    out['loop_period_us'] = wall / periods * 1e6
    out['loop_rtf'] = seconds / wall
    return out
