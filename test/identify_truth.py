"""Hidden-truth robots for the whole-robot identification (test/test_identify_robot.py and
the coverage script test/coverage_identify.py).

A truth robot draws every physical parameter of config/mip.yaml (or twsbt.yaml) uniformly
within +-30 % of its value from a seed (efficiencies kept below 1; gravity, the actuator
limit and the read-only ``B_eq = 0`` stay). The user knows the given ones (``GIVEN``,
``GIVEN_TWSBT``: scale, ruler, data sheet) and nothing else: the identification starts from
the file's values for the rest.
"""
from __future__ import annotations

import numpy as np

from mip_control.config import load_config
from mip_control.identify.experiments import fit_record, run_simulated
from mip_control.identify.robot import GIVEN, GIVEN_TWSBT, identified_parameters
from mip_control.models.registry import make_model

DRAWN = ('pendulum.r', 'pendulum.M_W', 'pendulum.M_P', 'pendulum.J_W', 'pendulum.J_P',
         'pendulum.J_P_delta', 'pendulum.L', 'pendulum.D', 'motor.K_m', 'motor.K_e',
         'motor.R_a', 'motor.eta_m', 'motor.J_m', 'gear.eta_g', 'gear.K_g')
DRAWN_TWSBT = ('rider.m_P', 'rider.height', 'rider.J_theta_P', 'rider.J_delta_P', 'wheel.r',
               'wheel.m_w', 'wheel.J_w', 'wheel.D', 'drive.rho', 'drive.J_m', 'drive.psi')
BODY = ('motor', 'swing', 'hold', 'spin')
#: twsbt: no hold test (its drive's friction psi damps the hanging rider over hours: the
#: levels never settle); the rider's height is given (a ruler), the swing twice as long
BODY_TWSBT = ('motor', 'swing', 'spin')


def truth_values(seed: int, spread: float = 0.3, config: str | None = None) -> dict:
    """The hidden robot: ``{parameter: value}`` of every drawn parameter."""
    nominal = load_config(config).node_params('plant_sim')
    drawn = DRAWN_TWSBT if nominal['model'] == 'twsbt' else DRAWN
    rng = np.random.default_rng(seed)
    out = {}
    for name in drawn:
        v = float(nominal[name]) * float(rng.uniform(1 - spread, 1 + spread))
        if name.startswith(('motor.eta', 'gear.eta')):
            v = min(v, 0.99)
        out[name] = v
    return out


def sets(values: dict, node: str = '') -> list[str]:
    """``--set`` items (all nodes, or one ``node``)."""
    prefix = f'{node}.' if node else ''
    return [f'{prefix}{k}={v!r}' for k, v in values.items()]


def identify_truth(seed: int, *, durations: dict | None = None, plant_extra=None,
                   noise_seed: int = 0, options: dict | None = None, config: str | None = None
                   ) -> tuple[dict, dict, dict]:
    """Run the body experiments on the truth robot ``seed``; ``(truth, estimates,
    results)`` with the user knowing only the :data:`GIVEN` values of the truth."""
    truth = truth_values(seed, config=config)
    cfg = load_config(config, sets(truth))
    plant = cfg.node_params('plant_sim')
    plant.update(plant_extra or {})
    true_model = make_model(plant)
    twsbt = plant['model'] == 'twsbt'
    user = dict(load_config(config).node_params('plant_sim'))
    user.update({k: true_model.params[k] for k in (GIVEN_TWSBT if twsbt else GIVEN)})
    user.update(plant_extra or {})                 # the user knows the sensors too
    given = {**make_model(user).params, 'model': plant['model']}
    durations = {'swing': 12.0, **(durations or {})} if twsbt else durations
    results = {}
    for name in (BODY_TWSBT if twsbt else BODY):
        rec = run_simulated(name, plant, duration=(durations or {}).get(name),
                            seed=noise_seed, sizing=user, **(options or {}).get(name, {}))
        results[name] = fit_record(name, rec, given)
    return truth, identified_parameters(results, given), results

