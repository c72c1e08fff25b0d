"""``mip identify`` for the whole robot: experiments on the simulator and bags of each kind,
the identified parameters and ``--write`` (rclpy only with ``--experiment``)."""
from __future__ import annotations

import json
import sys

__all__ = ['robot_main']


def _error(text: str) -> int:
    print(f'mip identify: error: {text}', file=sys.stderr)
    return 2


def _motor_estimates(fit) -> dict:
    """The motor's ``a``, ``b`` with the intervals widened for correlated residuals, as the
    pure path has them (:func:`~mip_control.identify.experiments.long_run_factor`)."""
    from mip_control.identify.experiments import _inflated, long_run_factor
    f = long_run_factor(fit.theta - fit.theta_hat)
    return {'fit': fit, 'a': _inflated(fit.a, fit.se_a, fit.ci_a, f, '1/s'),
            'b': _inflated(fit.b, fit.se_b, fit.ci_b, f, 'rad/s^2/V')}


def _record(args, config, name: str, log, duration):
    """Run experiment ``name`` on plant_sim (ROS, lockstep); the bag path."""
    from mip_control.ros.graph import ros_environment, ros_overrides
    from mip_control.ros.rig_experiment import run_rig_experiment
    from mip_control.ros.run_lock import claim_run
    lock = claim_run(pick_domain=ros_environment())
    try:
        return run_rig_experiment(config.path, name, config.node_params('plant_sim'),
                                  duration=duration, out=args.out, seed=args.seed,
                                  overrides=ros_overrides(config.node_overrides('plant_sim')),
                                  progress=log)
    finally:
        lock.release()


def _fit(name: str, bag, args, params, given) -> dict:
    """Fit one bag of kind ``name``."""
    from mip_control.identify.data import load_rig_record
    from mip_control.identify.experiments import fit_record
    if name == 'motor':
        from mip_control.identify.report import identify_bag
        result = identify_bag(bag, params, method=args.method, input=args.input or 'command',
                              namespace=args.namespace)
        return _motor_estimates(result['fits']['both'])
    ticks = params.get('sensors.encoder_ticks_per_rev', 0.0)
    step = 2 * 3.141592653589793 / ticks if ticks > 0 else 0.0
    rec = load_rig_record(bag, name, namespace=args.namespace, encoder_step=step)
    return fit_record(name, rec, given)


def robot_main(args, config, experiments, bags) -> int:
    """The experiments (``--experiment``, on the simulator) and the ``(bag, kind)`` pairs,
    fitted, combined (:func:`~mip_control.identify.robot.identified_parameters`), printed
    and with ``--write`` written as a params file."""
    from mip_control.identify.experiments import EXPERIMENTS
    from mip_control.identify.robot import (
        format_params_file,
        format_robot,
        identified_parameters,
        torque_per_volt,
        write_params_file,
    )
    from mip_control.models.registry import make_model
    params = config.node_params('plant_sim')
    if params.get('model') not in ('mip', 'twsbt'):
        return _error(f"the whole-robot experiments know the models 'mip' and 'twsbt' "
                      f"(config {config.path} has model {params.get('model')!r})")
    design = config.node_params('balance_controller')
    given = dict(make_model(design, config.source).params)
    given['model'] = design['model']
    given['torque_per_volt'] = (torque_per_volt(given) if given['model'] == 'mip'
                                else 1.0 / given['drive.rho'])
    log = None if args.json else print
    jobs = list(bags)
    results, sources = {}, {}
    try:
        for name in experiments:
            if log:
                log(f'mip identify: experiment {name} on plant_sim ({EXPERIMENTS[name].rig} '
                    f'rig): {EXPERIMENTS[name].identifies}', flush=True)
            # --duration is one experiment's; several keep each their own
            duration = args.duration if len(experiments) == 1 else None
            jobs.append((_record(args, config, name, log, duration), name))
        for bag, name in jobs:
            results[name] = _fit(name, bag, args, params, given)
            sources[name] = str(bag)
    except (ValueError, RuntimeError) as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        print('mip identify: interrupted', file=sys.stderr)
        return 130
    estimates = identified_parameters(results, given)
    written = None
    if args.write:
        physical = {k: design[k] for k in make_model(design).params if k in design}
        text = format_params_file(config.sections, physical, estimates, config.source)
        written = str(write_params_file(args.write, text))
    if args.json:
        doc = {'experiments': {n: {k: v.jsonable() for k, v in r.items() if k != 'fit'}
                               for n, r in results.items()},
               'bags': sources,
               'identified': {k: e.jsonable() for k, e in estimates.items()},
               'written': written}
        print(json.dumps(doc, indent=2))
    else:
        sys.stdout.write(format_robot(results, estimates))
        for name, bag in sources.items():
            print(f'  {name}: {bag}')
        if written:
            print(f'params file of the identified robot: {written} (mip model --config '
                  f'{written})')
    return 0
