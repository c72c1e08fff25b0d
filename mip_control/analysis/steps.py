"""Step responses of the designed loops: on the linear model and on the nonlinear loop (no rclpy).

The speed step (``cmd_vel.linear.x`` 0 -> 0.5 m/s from rest) and the yaw-rate step (0 ->
1 rad/s), measured three ways with the same :func:`step_metrics`:

- on the linear closed loop (:func:`linear_speed_step`, :func:`linear_yaw_step`): the
  discrete ZOH model of the design, the control law as the blocks implement it and the
  reference the blocks generate (:class:`~mip_control.control.reference.ShapedReference`,
  the yaw-rate ramp), simulated with ``control.forced_response``; the position-error
  clamp is left out (it is not linear);
- on the nonlinear loop (:func:`closed_loop_steps`): :class:`mip_sim.closed_loop.ClosedLoop`,
  the four nodes' blocks with the plant's sensors and noise;
- the bound no reference can beat (:func:`least_peak_lean`): the smallest peak lean with
  which the linear model can settle the speed step in a given time, whatever the
  controller (a linear program over the motion of the flat output).
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
import scipy.optimize
import scipy.sparse as sp

from mip_control.control.balance import balance_config
from mip_control.control.laws import CommandFilter
from mip_control.control.reference import ShapedReference
from mip_control.control.steering import steering_config
from mip_control.scenario import Scenario

__all__ = ['SPEED_STEP', 'YAW_STEP', 'BAND', 'STEP_START', 'TARGET_SETTLE', 'step_metrics',
           'linear_speed_step', 'linear_yaw_step', 'closed_loop_steps', 'least_peak_lean',
           'step_report']

SPEED_STEP = 0.5           # m/s
YAW_STEP = 1.0             # rad/s
BAND = 0.05                # settled: within 5 % of the step
STEP_START = 2.0           # s of hold (armed at once) before a step on the nonlinear loop
TARGET_SETTLE = 1.5        # s: the settling time asked of the speed step
SPEED_WINDOW = 4.0         # s after the step that the metrics look at
YAW_WINDOW = 2.0


def step_metrics(t, y, target: float, t0: float = 0.0, band: float = BAND,
                 pitch=None) -> dict:
    """Metrics of the response ``y(t)`` to a step to ``target`` at ``t0``.

    Returns ``settle_s`` (time from ``t0`` after which ``y`` stays within ``band |target|``
    of ``target`` to the end; ``nan`` if it is outside at the end), ``overshoot`` (fraction
    of the step), ``backward`` (furthest ``y`` goes against the step, in its units) and,
    with ``pitch``, ``peak_pitch_rad`` (largest ``|pitch|`` after ``t0``).
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    after = t >= t0
    ta, ya = t[after], y[after]
    sign = math.copysign(1.0, target)
    outside = np.nonzero(np.abs(ya - target) > band * abs(target))[0]
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == ya.size - 1:
        settle = math.nan
    else:
        settle = float(ta[outside[-1] + 1] - t0)
    out = {'settle_s': settle,
           'overshoot': max(0.0, float(np.max(sign * (ya - target))) / abs(target)),
           'backward': max(0.0, float(np.max(-sign * ya)))}
    if pitch is not None:
        out['peak_pitch_rad'] = float(np.max(np.abs(np.asarray(pitch, float)[after])))
    return out


def _balance_closed_loop(design) -> ct.StateSpace:
    """The balance law of :class:`~mip_control.control.laws.BalanceLaw` on the ZOH model.

    State ``[x, x_dot, phi, phi_dot, p]`` (``p``: the law's position error before this
    sample), input the reference ``[x_dot, phi, phi_dot, u_ff]``, output ``[x_dot, phi,
    u_theta]``. Per sample: ``p_k = p + (x_dot - x_dot_ref) dt``, ``u = -K [p_k, x_dot -
    x_dot_ref, phi - phi_ref, phi_dot - phi_dot_ref] + u_ff``.
    """
    K, dt = np.asarray(design.K, float), design.dt
    Ad, Bd = np.asarray(design.Ad), np.asarray(design.Bd)[:, 0]
    # u = F z + G r with z = [x, v, phi, w, p], r = [v_ref, phi_ref, w_ref, u_ff]
    F = -np.array([0.0, K[0] * dt + K[1], K[2], K[3], K[0]])
    G = np.array([K[0] * dt + K[1], K[2], K[3], 1.0])
    A = np.zeros((5, 5))
    B = np.zeros((5, 4))
    A[:4, :4] = Ad
    A[:4] += np.outer(Bd, F)
    B[:4] = np.outer(Bd, G)
    A[4] = [0.0, dt, 0.0, 0.0, 1.0]                    # p+ = p + (v - v_ref) dt
    B[4] = [-dt, 0.0, 0.0, 0.0]
    C = np.vstack([np.eye(5)[1], np.eye(5)[2], F])
    D = np.vstack([np.zeros(4), np.zeros(4), G])
    return ct.ss(A, B, C, D, dt)


def linear_speed_step(config, speed: float = SPEED_STEP, duration: float = SPEED_WINDOW):
    """The speed step on the linear closed loop, from rest.

    ``config``: a :class:`~mip_control.control.balance.BalanceConfig`. Returns ``(t,
    x_dot, phi, u_theta)`` arrays.
    """
    d, dt = config.design, config.dt
    ref = ShapedReference(config.limits)
    n = int(round(duration / dt)) + 1
    r = [ref.step(speed, dt) for _ in range(n)]
    U = np.array([[s.x_dot, s.phi, s.phi_dot, s.u_ff] for s in r]).T
    t = np.arange(n) * dt
    res = ct.forced_response(_balance_closed_loop(d), T=t, U=U, X0=np.zeros(5))
    y = np.asarray(res.outputs)
    return t, y[0], y[1], y[2]


def linear_yaw_step(config, rate: float = YAW_STEP, duration: float = YAW_WINDOW):
    """The yaw-rate step on the linear closed loop (the steering law and its ramp).

    ``config``: a :class:`~mip_control.control.steering.SteeringConfig`. Returns ``(t,
    yaw_rate, u_delta)``.
    """
    d, dt, p = config.design, config.dt, config.params
    ramp = CommandFilter(p['max_yaw_rate'], p['max_yaw_accel'], 0.0)
    ramp.set_target(rate, 0.0)
    n = int(round(duration / dt)) + 1
    refs, accels = [], []
    for _ in range(n):
        before = ramp.value
        refs.append(ramp.step(0.0, dt))
        accels.append((refs[-1] - before) / dt)
    a, b = float(d.Ad[0, 0]), float(d.Bd[0, 0])
    k0, k1 = (float(k) for k in d.K)
    # state [w, z], input [r, r'], u = -k0 (w - r) - k1 z + ff r + ff_a r'
    F = np.array([-k0, -k1])
    G = np.array([k0 + d.feedforward, d.accel_feedforward])
    A = np.array([[a, 0.0], [dt, 1.0]]) + np.outer([b, 0.0], F)
    B = np.outer([b, 0.0], G) + np.array([[0.0, 0.0], [-dt, 0.0]])
    sys = ct.ss(A, B, np.vstack([[1.0, 0.0], F]), np.vstack([[0.0, 0.0], G]), dt)
    t = np.arange(n) * dt
    res = ct.forced_response(sys, T=t, U=np.array([refs, accels]), X0=np.zeros(2))
    y = np.asarray(res.outputs)
    return t, y[0], y[1]


def closed_loop_steps(cfg, overrides=None) -> dict:
    """Both steps on the nonlinear loop (:class:`~mip_sim.closed_loop.ClosedLoop`, seed 0).

    Armed at once, held ``STEP_START`` s, then the step. ``cfg``: a
    :class:`~mip_control.config.Config`. Returns ``{'speed': metrics, 'yaw':
    metrics}`` and the traces (``'speed_trace'``, ``'yaw_trace'``: truth dicts).
    """
    from mip_sim.closed_loop import ClosedLoop
    out = {}
    for name, key, cmd, window in (('speed', 'v', {'linear': SPEED_STEP}, SPEED_WINDOW),
                                   ('yaw', 'yaw_rate', {'angular': YAW_STEP}, YAW_WINDOW)):
        loop = ClosedLoop.from_config(cfg, overrides=overrides or {})
        steps = [{'arm': True}, {'duration': STEP_START}, {'duration': window, **cmd}]
        truth, _, command, _ = loop.run(STEP_START + window, Scenario(steps)).arrays()
        target = next(iter(cmd.values()))
        t0 = float(command['t'][np.argmax(np.abs(command['v'] + command['w']) > 0)])
        out[name] = step_metrics(truth['t'], truth[key], target, t0,
                                 pitch=truth['phi'] if name == 'speed' else None)
        out[f'{name}_trace'] = {k: truth[k] - (t0 if k == 't' else 0.0) for k in
                                ('t', key, 'phi')}
    return out


def least_peak_lean(design, settle: float, speed: float = SPEED_STEP, band: float = BAND,
                    overshoot: float = BAND, backward: float = 0.05, horizon: float = 5.0,
                    dt: float = 0.02) -> float:
    """Smallest peak ``|phi|`` with which the linear model settles the speed step in ``settle``.

    Over every motion ``y`` of the flat output (``x_dot = M_1 Y``, ``phi = M_2 Y``, ``Y =
    [y, y', y'', y''']``; ``y''`` piecewise linear on a grid of ``dt``, at rest at both ends
    of ``horizon``): the wheel speed within ``band`` of ``speed`` from ``settle`` on, never
    above ``(1 + overshoot) speed`` nor below ``-backward``. Any controller and reference
    produce such a motion, so no design does better (``nan``: infeasible at any lean).
    """
    M = design.flat.M
    n = int(round(horizon / dt)) + 1
    # the variables [a, v, peak]: a = y'' at the nodes, v = y' (the trapezoid rule, as
    # equality rows), y''' = J a by backward differences; every row sparse (v written in
    # terms of a alone makes every row dense, and the solve six times slower)
    eye, low = sp.identity(n, format='csr'), sp.eye(n, k=-1, format='csr')
    first = sp.csr_matrix(([1.0], ([0], [0])), shape=(n, n))
    J = (eye - low - first) / dt                                # J[0] = 0
    none = sp.csr_matrix((n, 1))
    X = sp.hstack([M[1, 2] * eye + M[1, 3] * J, M[1, 1] * eye, none], format='csr')
    P = sp.hstack([M[2, 2] * eye + M[2, 3] * J, M[2, 1] * eye], format='csr')
    late = np.flatnonzero(np.arange(n) * dt >= settle)
    peak = sp.csr_matrix(np.ones((n, 1)))
    A_ub = sp.vstack([-X, X, -X[late], X[late],                # the wheel speed's band
                      sp.hstack([P, -peak]), sp.hstack([-P, -peak])], format='csr')
    b_ub = np.concatenate([np.full(n, backward), np.full(n, (1 + overshoot) * speed),
                           np.full(late.size, -(1 - band) * speed),
                           np.full(late.size, (1 + band) * speed), np.zeros(2 * n)])
    # v_0 = 0, v_k - v_{k-1} - dt/2 (a_{k-1} + a_k) = 0; at rest at both ends, v = speed
    trapezoid = sp.hstack([-(dt / 2) * (eye + low - first), eye - low, none])
    ends = sp.csr_matrix(([1.0, 1.0, 1.0], ([0, 1, 2], [0, n - 1, 2 * n - 1])),
                         shape=(3, 2 * n + 1))
    cost = np.zeros(2 * n + 1)
    cost[-1] = 1.0
    res = scipy.optimize.linprog(cost, A_ub=A_ub, b_ub=b_ub,
                                 A_eq=sp.vstack([trapezoid, ends], format='csr'),
                                 b_eq=np.concatenate([np.zeros(n), [0.0, 0.0, speed]]),
                                 bounds=[(None, None)] * (2 * n + 1), method='highs')
    return float(res.x[-1]) if res.status == 0 else math.nan


def step_report(cfg, model, *, nonlinear: bool = True) -> dict:
    """The ``steps`` part of ``mip model``: linear and (optionally) nonlinear metrics.

    ``cfg``: a :class:`~mip_control.config.Config`; ``model``: its design model.
    """
    bal = balance_config(model, cfg.node_params('balance_controller'))
    st = steering_config(model, cfg.node_params('steering_controller'))
    t, v, phi, u = linear_speed_step(bal)
    ty, w, _ = linear_yaw_step(st)
    out = {'speed_step': SPEED_STEP, 'yaw_step': YAW_STEP, 'band': BAND,
           'linear': {'speed': {**step_metrics(t, v, SPEED_STEP, pitch=phi),
                                'peak_input': float(np.max(np.abs(u)))},
                      'yaw': step_metrics(ty, w, YAW_STEP)},
           'nonlinear': None,
           'reference': {'accel_limit': bal.limits.accel, 'jerk_limit': bal.limits.jerk,
                         'rollback': bal.limits.rollback, 'c': bal.limits.c,
                         'approach_time': bal.limits.approach_time,
                         'smoothing': bal.limits.smoothing,
                         'lean_per_accel': bal.design.lean_per_accel}}
    lean = bal.params['max_lean']
    settle = out['linear']['speed']['settle_s']
    out['bound'] = {'settle_s': TARGET_SETTLE,
                    'least_peak_lean_rad': least_peak_lean(bal.design, TARGET_SETTLE),
                    'max_lean': lean, 'settle_at_max_lean_s': settle}
    if nonlinear:
        nl = closed_loop_steps(cfg)
        out['nonlinear'] = {'speed': nl['speed'], 'yaw': nl['yaw']}
    return out
