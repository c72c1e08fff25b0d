"""The documents' analysis figures for ``mip model --plot DIR`` (python-control, scipy; no rclpy).

Every figure is titled with the equation or figure it reproduces, and drawn by
python-control's own plots (``pole_zero_plot``, ``root_locus_plot``, ``bode_plot`` with
``display_margins``) from the systems whose numbers ``mip model`` prints:
:func:`figure_numbers` computes those numbers without drawing (the text report lists
them, one line per figure) and :func:`draw_figures` draws the same systems.

- document 003: Fig. 3 (poles and zeros of the balance subsystem, open loop, eq. 27),
  Fig. 4 (free evolution from theta_p(0) = 5 deg with tau = 0, the nonlinear model by
  ``scipy.integrate.solve_ivp`` and the linear one by ``control.initial_response``),
  Fig. 5 (root locus and Bode plot with margins of delta/tau_delta, eq. 28);
- document 000: poles and zeros at the upright and hanging points ((4.46), (4.52));
- both: the Bode plot of each designed loop with its margins, the closed-loop poles of
  the design, and the step responses of ``mip model`` (linear and nonlinear).
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any, Mapping

import control as ct
import numpy as np
import scipy.integrate

from mip_control.analysis.margins import frequency_grid, loop_transfer
from mip_control.control.balance import balance_config
from mip_control.control.steering import steering_config
from mip_control.models.reporting import eig_list

__all__ = ['figure_numbers', 'draw_figures', 'write_figures', 'figure_lines',
           'FREE_EVOLUTION_PITCH']

FREE_EVOLUTION_PITCH = math.radians(5.0)    # document 003, Fig. 4: theta_p(0) = 5 deg
_FREE_EVOLUTION_TIME = 2.0                  # s
_DPI = 100


def _siso(A, B, row: int) -> ct.StateSpace:
    C = np.zeros((1, np.asarray(A).shape[0]))
    C[0, row] = 1.0
    return ct.ss(A, B, C, 0.0)


def _balance_systems(model, point: str) -> dict[str, ct.StateSpace]:
    bal, _, _ = model.subsystems(point)
    return {'x / u_theta': _siso(bal.A, bal.B, 0), 'phi / u_theta': _siso(bal.A, bal.B, 2)}


def _steering_tf(model) -> ct.TransferFunction:
    """delta / u_delta = b / (s (s - a)) of the steering subsystem: eq. (28) for document 003
    (``delta = -delta_doc`` and ``u_delta = -tau_delta``: the same function)."""
    _, st, _ = model.subsystems('upright')
    return ct.tf([float(st.B[1, 0])], [1.0, -float(st.A[1, 1]), 0.0], name='delta/tau_delta')


def _clean(values) -> list[list[float]]:
    """``eig_list`` with round-off (below 1e-9 of the magnitude) set to zero."""
    out = []
    for re_, im in eig_list(values):
        tol = 1e-9 * max(1.0, math.hypot(re_, im))
        out.append([0.0 if abs(re_) < tol else re_, 0.0 if abs(im) < tol else im])
    return out


def _pz_numbers(systems: Mapping[str, ct.StateSpace]) -> dict:
    return {name: {'poles': _clean(s.poles()), 'zeros': _clean(s.zeros())}
            for name, s in systems.items()}


def _margins_numbers(sys) -> dict:
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(ct.frequency_response(sys,
                                                                          frequency_grid(sys)))
    return {'gain_margin': float(gm), 'phase_margin_deg': float(pm),
            'phase_crossover_rad_s': float(wpc), 'gain_crossover_rad_s': float(wgc)}


def _loops(cfg, model):
    bal = balance_config(model, cfg.node_params('balance_controller')).design
    st = steering_config(model, cfg.node_params('steering_controller')).design
    return {'balance': (bal, loop_transfer(bal.Ad, bal.Bd, bal.K, bal.dt)),
            'steering': (st, loop_transfer(st.Ad, st.Bd, st.K, st.dt))}


def _free_evolution(model) -> dict:
    """Fig. 4: nonlinear (scipy) and linear (python-control) from theta_p(0) = 5 deg."""
    x0 = np.zeros(6)
    x0[2] = FREE_EVOLUTION_PITCH
    fall = math.pi / 2

    def ground(_, x):
        return abs(x[2]) - fall
    ground.terminal = True
    t = np.linspace(0.0, _FREE_EVOLUTION_TIME, 401)
    nl = scipy.integrate.solve_ivp(lambda _, x: model.derivative(x, np.zeros(2)),
                                   (0.0, _FREE_EVOLUTION_TIME), x0, t_eval=t, events=ground,
                                   rtol=1e-9, atol=1e-12)
    bal, _, _ = model.subsystems('upright')
    lin = ct.initial_response(_siso(bal.A, bal.B, 2), t, x0[:4])

    def reach(tt, phi, level):
        k = np.nonzero(np.abs(phi) >= level)[0]
        return float(tt[k[0]]) if k.size else math.nan
    level = math.radians(45.0)
    return {'t_nonlinear': nl.t, 'phi_nonlinear': nl.y[2], 't_linear': lin.time,
            'phi_linear': lin.outputs, 'level_deg': 45.0,
            'time_to_level_nonlinear_s': reach(nl.t, nl.y[2], level),
            'time_to_level_linear_s': reach(lin.time, lin.outputs, level),
            'unstable_pole': float(max(np.linalg.eigvals(bal.A).real))}


def figure_numbers(model, report: Mapping[str, Any]) -> list[dict]:
    """The figures of this model with the numbers each shows (JSON-ready, no drawing).

    ``report``: the ``mip model`` report (its ``margins`` and ``steps``). Each entry:
    ``{'file', 'title', 'numbers'}``.
    """
    out = []
    if model.name == 'twsbt':
        out.append({'file': 'fig3_balance_poles_zeros.png',
                    'title': 'document 003, Fig. 3 / eq. (27): poles and zeros of the balance '
                             'subsystem (open loop, unstable)',
                    'numbers': _pz_numbers(_balance_systems(model, 'upright'))})
        fe = _free_evolution(model)
        out.append({'file': 'fig4_free_evolution.png',
                    'title': 'document 003, Fig. 4: free evolution from theta_p(0) = 5 deg, '
                             'tau_theta = 0, nonlinear (13)-(16) and linear (26)',
                    'numbers': {k: fe[k] for k in ('level_deg', 'time_to_level_nonlinear_s',
                                                   'time_to_level_linear_s',
                                                   'unstable_pole')}})
        W = _steering_tf(model)
        out.append({'file': 'fig5_steering_root_locus_bode.png',
                    'title': 'document 003, Fig. 5 / eq. (28): root locus and Bode plot with '
                             'margins of delta / tau_delta',
                    'numbers': {'poles': _clean(W.poles()),
                                'gain': float(W.num[0][0][-1]),
                                **_margins_numbers(W)}})
    if model.name == 'mip':
        out.append({'file': 'balance_poles_zeros_upright_hanging.png',
                    'title': 'document 000, (4.46) and (4.52): poles and zeros of the balance '
                             'subsystem at the upright and the hanging points',
                    'numbers': {point: _pz_numbers(_balance_systems(model, point))
                                for point in ('upright', 'hanging')}})
    for name in ('balance', 'steering'):
        m = report['margins'][name]
        out.append({'file': f'{name}_loop_bode.png',
                    'title': f'{model.document}: Bode plot of the {name} loop L(z) = K (zI - '
                             'A_d)^-1 B_d, broken at the plant input, with its margins',
                    'numbers': {k: m[k] for k in ('phase_margin_deg', 'crossover_rad_s',
                                                  'delay_margin_ms', 'gain_margin_lower',
                                                  'gain_margin_upper')}})
    out.append({'file': 'closed_loop_poles.png',
                'title': f'{model.document}: closed-loop poles of the design (z-plane), '
                         'A_d - B_d K of the balance and the steering loop',
                'numbers': {name: report['margins'][name]['closed_loop_poles']
                            for name in ('balance', 'steering')}})
    steps = report['steps']
    out.append({'file': 'step_responses.png',
                'title': f"{model.document}: step responses from rest, {steps['speed_step']:g} "
                         f"m/s and {steps['yaw_step']:g} rad/s, linear and nonlinear",
                'numbers': {'linear': steps['linear'], 'nonlinear': steps['nonlinear']}})
    return out


def figure_lines(figures: list[dict]) -> list[str]:
    """One line per figure for the text report."""
    out = ['Figures (mip model --plot DIR):']
    for f in figures:
        out.append(f"  {f['file']}: {f['title']}{_summary(f['numbers'])}")
    return out


def _summary(n: Mapping) -> str:
    def fmtc(pairs):
        return ', '.join(f'{re:.4g}' if abs(im) < 1e-12 else f'{re:.4g}{im:+.4g}j'
                         for re, im in pairs)
    if 'x / u_theta' in n:
        return (f"; poles {fmtc(n['x / u_theta']['poles'])}; zeros of x: "
                f"{fmtc(n['x / u_theta']['zeros'])}, of phi: {fmtc(n['phi / u_theta']['zeros'])}")
    if 'upright' in n and 'x / u_theta' in n['upright']:
        return ''.join(f"; {p}: poles {fmtc(n[p]['x / u_theta']['poles'])}, zeros of x "
                       f"{fmtc(n[p]['x / u_theta']['zeros'])}" for p in ('upright', 'hanging'))
    if 'time_to_level_linear_s' in n:
        return (f"; |theta_p| reaches {n['level_deg']:g} deg after "
                f"{n['time_to_level_nonlinear_s']:.3f} s (nonlinear), "
                f"{n['time_to_level_linear_s']:.3f} s (linear, pole {n['unstable_pole']:.4g})")
    if 'gain_crossover_rad_s' in n:
        return (f"; poles {fmtc(n['poles'])}, gain {n['gain']:.4g}; Gm = {n['gain_margin']:.3g}, "
                f"Pm = {n['phase_margin_deg']:.3g} deg at {n['gain_crossover_rad_s']:.3g} rad/s")
    if 'delay_margin_ms' in n:
        return (f"; Pm = {n['phase_margin_deg']:.3g} deg at {n['crossover_rad_s']:.3g} rad/s, "
                f"delay margin {n['delay_margin_ms']:.3g} ms")
    if 'balance' in n:
        return ''
    lin, nl = n['linear'], n['nonlinear']
    return (f"; speed settled after {lin['speed']['settle_s']:.3g} s (linear)" +
            ('' if nl is None else f", {nl['speed']['settle_s']:.3g} s (nonlinear)"))


# --------------------------------------------------------------------------- drawing

def _suptitle(fig, title: str) -> None:
    fig.suptitle('\n'.join(textwrap.wrap(title, 95)), fontsize=10)


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _draw_pz(plt, title, groups: Mapping[str, Mapping[str, ct.StateSpace]]):
    fig, axes = plt.subplots(1, len(groups), figsize=(6.5 * len(groups), 5.2), squeeze=False)
    for ax, (label, systems) in zip(axes[0], groups.items()):
        named = [ct.ss(s.A, s.B, s.C, s.D, name=f'{label}{name}') for name, s in systems.items()]
        ct.pole_zero_plot(named, ax=ax)
        ax.set_title(f'{label}poles (x) and zeros (o)' if label else 'poles (x) and zeros (o)',
                     fontsize=9)
    _suptitle(fig, title)
    return fig


def _draw_free(plt, title, fe):
    fig, ax = plt.subplots(figsize=(8, 4.8))
    ax.plot(fe['t_nonlinear'], np.degrees(fe['phi_nonlinear']),
            label=f"nonlinear: 45 deg after {fe['time_to_level_nonlinear_s']:.3f} s")
    ax.plot(fe['t_linear'], np.degrees(fe['phi_linear']), '--',
            label=f"linear: 45 deg after {fe['time_to_level_linear_s']:.3f} s")
    ax.set_ylim(-5, 95)
    ax.set_xlabel('time (s)')
    ax.set_ylabel('theta_p (deg)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title('\n'.join(textwrap.wrap(title, 80)), fontsize=10)
    return fig


def _draw_fig5(plt, title, W):
    fig = plt.figure(figsize=(13, 5.2))
    gs = fig.add_gridspec(2, 2)
    ax_rl = fig.add_subplot(gs[:, 0])
    # the locus near the poles: they meet at -a/2 and leave along the vertical
    half = abs(float(W.poles().real.min())) or 1.0
    wc = _margins_numbers(W)['gain_crossover_rad_s']
    ct.root_locus_plot(W, ax=ax_rl, title='root locus of delta / tau_delta',
                       xlim=(-4 * half, 2 * half), ylim=(-1.5 * wc, 1.5 * wc))
    ax_rl.plot(*np.array([[p.real, p.imag] for p in ct.feedback(W, 1).poles()]).T, 'k+',
               ms=10, label='closed loop, gain 1')
    ax_rl.legend(fontsize=8)
    axes = np.array([[fig.add_subplot(gs[0, 1])], [fig.add_subplot(gs[1, 1])]])
    ct.bode_plot(W, frequency_grid(W), ax=axes, display_margins=True, title='')
    _suptitle(fig, title)
    return fig


def _draw_bode(plt, title, L, margins: Mapping[str, Any]):
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), squeeze=False)
    omega = frequency_grid(L)
    ct.bode_plot(L, omega[:-1], ax=axes, display_margins=True, title='')
    # what python-control's title leaves out: the crossover at the Nyquist frequency,
    # where L(-1) < 0 is real, and the delay margin (mip_control.analysis.margins)
    notes = [f"delay margin {margins['delay_margin_ms']:.3g} ms"]
    if margins['gain_margin_upper'] is not None:
        notes.insert(0, f"upper gain margin x{margins['gain_margin_upper']:.4g} at pi/dt = "
                        f'{omega[-1]:.4g} rad/s')
    axes[1, 0].text(0.02, 0.04, '\n'.join(notes), transform=axes[1, 0].transAxes, fontsize=8,
                    va='bottom')
    _suptitle(fig, title)
    return fig


def _draw_closed_loop(plt, title, loops):
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
    for ax, (name, (d, _)) in zip(axes, loops.items()):
        poles = np.linalg.eigvals(d.Ad - d.Bd @ np.atleast_2d(d.K))
        ct.pole_zero_plot(ct.PoleZeroData(poles, np.array([]), dt=d.dt,
                                          sysname=f'{name}: A_d - B_d K'), ax=ax)
        circle = np.exp(1j * np.linspace(0.0, 2 * math.pi, 361))
        ax.plot(circle.real, circle.imag, 'k:', lw=0.8)
        ax.set_aspect('equal')
        ax.set_title(f'{name} loop: closed-loop poles and the unit circle', fontsize=9)
    _suptitle(fig, title)
    return fig


def _draw_steps(plt, title, cfg, model, steps):
    from mip_control.analysis.steps import closed_loop_steps, linear_speed_step, linear_yaw_step
    bal = balance_config(model, cfg.node_params('balance_controller'))
    st = steering_config(model, cfg.node_params('steering_controller'))
    t, v, phi, _ = linear_speed_step(bal)
    ty, w, _ = linear_yaw_step(st)
    nl = closed_loop_steps(cfg) if steps['nonlinear'] is not None else None
    fig, axes = plt.subplots(3, 1, figsize=(9, 9))
    lin, non = steps['linear'], steps['nonlinear']
    axes[0].plot(t, v, label=f"linear (settled after {lin['speed']['settle_s']:.3g} s)")
    axes[1].plot(t, phi, label=f"linear (peak {lin['speed']['peak_pitch_rad']:.3g} rad)")
    axes[2].plot(ty, w, label=f"linear (settled after {lin['yaw']['settle_s']:.3g} s)")
    if nl is not None:
        s, y = nl['speed_trace'], nl['yaw_trace']
        axes[0].plot(s['t'], s['v'], label=f"nonlinear (settled after "
                                           f"{non['speed']['settle_s']:.3g} s)")
        axes[1].plot(s['t'], s['phi'], label=f"nonlinear (peak "
                                             f"{non['speed']['peak_pitch_rad']:.3g} rad)")
        axes[2].plot(y['t'], y['yaw_rate'], label=f"nonlinear (settled after "
                                                  f"{non['yaw']['settle_s']:.3g} s)")
    for ax, target, label in ((axes[0], steps['speed_step'], 'speed x_dot (m/s)'),
                              (axes[1], None, 'pitch (rad, REP-103)'),
                              (axes[2], steps['yaw_step'], 'yaw rate (rad/s)')):
        if target is not None:
            for f in (1 - steps['band'], 1 + steps['band']):
                ax.axhline(f * target, color='k', lw=0.6, ls=':')
        ax.set_xlim(-0.5, None)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel('time after the step (s)')
    _suptitle(fig, title)
    return fig


def draw_figures(cfg, model, report: Mapping[str, Any], figures: list[dict] | None = None):
    """``[(file name, matplotlib Figure)]`` of :func:`figure_numbers` (the caller closes them)."""
    plt = _pyplot()
    figures = figures if figures is not None else report['figures']
    loops = _loops(cfg, model)
    out = []
    for f in figures:
        name, title = f['file'], f['title']
        if name.startswith('fig3'):
            fig = _draw_pz(plt, title, {'': _balance_systems(model, 'upright')})
        elif name.startswith('fig4'):
            fig = _draw_free(plt, title, _free_evolution(model))
        elif name.startswith('fig5'):
            fig = _draw_fig5(plt, title, _steering_tf(model))
        elif name.startswith('balance_poles_zeros'):
            fig = _draw_pz(plt, title, {f'{p}: ': _balance_systems(model, p)
                                        for p in ('upright', 'hanging')})
        elif name.endswith('_loop_bode.png'):
            loop = name.split('_')[0]
            fig = _draw_bode(plt, title, loops[loop][1], report['margins'][loop])
        elif name == 'closed_loop_poles.png':
            fig = _draw_closed_loop(plt, title, loops)
        else:
            fig = _draw_steps(plt, title, cfg, model, report['steps'])
        out.append((name, fig))
    return out


def write_figures(cfg, model, report: Mapping[str, Any], out_dir) -> list[Path]:
    """Draw every figure of ``report['figures']`` into ``out_dir`` (created); the paths."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in draw_figures(cfg, model, report):
        path = out_dir / name
        fig.savefig(path, dpi=_DPI)
        plt.close(fig)
        paths.append(path)
    return paths
