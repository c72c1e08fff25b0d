"""Measurement (not a test): the smallest gyro low-pass corner the demo still balances with.

For each config, the ROS-free closed loop (:class:`mip_sim.closed_loop.ClosedLoop`, the
config's sensors, ``--seed``) runs the demo scenario (``DEFAULT_SCENARIO``, 9 s) with
``sensors.gyro_lowpass_hz`` = ``f_c``; a run balances when the robot armed, never fell or
disarmed, and stands quietly at the end (the pitch's peak-to-peak over the last 0.5 s of
standstill below ``--max-p2p`` rad: below some corner the robot survives in a saturated
limit cycle, which is not balancing). The corners are tried as one batch of robots per
round (robot k of the batch is the one-robot loop with its corner, bit for bit), and each
round narrows the bracket around the smallest corner above which every corner tried
balanced (a bisection, ``--rounds`` rounds of ``--robots`` log-spaced corners).

Beside it, the predictions of the balance loop's margins (:mod:`mip_control.analysis.
margins`, what ``mip model`` prints): the corner whose continuous first-order lag at the
gain crossover ``w_c`` equals the phase margin, ``f_c = w_c / (2 pi tan PM)``; the corner
whose group delay ``1 / (2 pi f_c)`` equals the delay margin; and the corner at which the
linear design loop goes unstable with the discrete filter on its pitch and pitch-rate
feedback, the estimator otherwise transparent, without and with the encoders' share: the
encoders read the wheel against the chassis, ``x / r - phi``, and the estimator adds its
(filtered) pitch back, so its position and speed carry ``r (phi_f - phi)`` and ``r
(phi_f' - phi')``::

    .venv/bin/python test/bench_imu_lowpass.py [--config mip.yaml twsbt.yaml]
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from mip_control.analysis.margins import loop_margins, loop_transfer
from mip_control.config import load_config
from mip_control.control.balance import balance_config
from mip_control.scenario import DEFAULT_SCENARIO, Scenario
from mip_sim.closed_loop import ClosedLoop
from mip_sim.sensors import lowpass_gain


def balances(config, corners, max_p2p: float, seed: int = 0) -> np.ndarray:
    """Whether the demo balances with each gyro corner (one batch of robots)."""
    loop = ClosedLoop.from_config(config, plant=[{'sensors.gyro_lowpass_hz': float(f)}
                                                 for f in corners],
                                  seed=[seed] * len(corners), record=False, metrics=True)
    scenario = Scenario(DEFAULT_SCENARIO)
    loop.run(scenario.duration, scenario)
    r = loop.metrics.results()
    return r['armed'] & ~r['lost'] & (r['tail_pitch_p2p'] < max_p2p)


def smallest_corner(config, lo: float, hi: float, robots: int, rounds: int,
                    max_p2p: float, seed: int = 0):
    """``(failed, balanced)``: the bracket (Hz) of the smallest corner above which every
    corner tried balances (``failed`` ``None`` when ``lo`` balances)."""
    for _ in range(rounds):
        corners = np.geomspace(lo, hi, robots)
        ok = balances(config, corners, max_p2p, seed)
        if not ok[-1]:
            raise RuntimeError(f'the demo does not balance at {hi:g} Hz')
        if ok.all():
            return None, float(corners[0])
        first = len(ok) - int(np.argmin(ok[::-1]))      # after the last failure
        lo, hi = float(corners[first - 1]), float(corners[first])
    return lo, hi


def filtered_pitch_loop(design, a: float, radius: float = 0.0):
    """The design loop broken at the plant input with the filter ``a`` on the pitch and
    pitch-rate feedback: state ``(x_k, f_{k-1})``, ``f_k = (1 - a) f_{k-1} + a C x_k``,
    ``u_k = -(K_o x_k + K_p f_k)``; ``radius`` ``r`` > 0: the position and speed fed back
    carry ``r (f - C x)`` (the encoders' share, module docstring)."""
    A, B, K = np.asarray(design.Ad), np.asarray(design.Bd), np.atleast_2d(design.K)
    n = A.shape[0]
    C = np.zeros((2, n))
    C[0, 2] = C[1, 3] = 1.0
    Ko, Kp = K.copy(), K[:, 2:4] + radius * K[:, 0:2]
    Ko[:, 2:4] = -radius * K[:, 0:2]
    Aa = np.block([[A, np.zeros((n, 2))], [a * C, (1 - a) * np.eye(2)]])
    Ba = np.vstack([B, np.zeros((2, B.shape[1]))])
    Ca = np.hstack([Ko + a * Kp @ C, (1 - a) * Kp])
    return Aa, Ba, Ca


def linear_critical_corner(design, nyquist: float, radius: float = 0.0) -> float:
    """The corner (Hz) below which the filtered-pitch design loop is unstable."""
    def stable(fc):
        Aa, Ba, Ca = filtered_pitch_loop(design, lowpass_gain(fc, design.dt), radius)
        return np.max(np.abs(np.linalg.eigvals(Aa - Ba @ Ca))) < 1.0
    lo, hi = 1e-3, nyquist
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if stable(mid) else (mid, hi)
    return hi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--config', nargs='+', default=['mip.yaml', 'twsbt.yaml'])
    ap.add_argument('--robots', type=int, default=12)
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--max-p2p', type=float, default=0.01)
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args()
    for name in args.config:
        config = load_config(name)
        loop = ClosedLoop.from_config(config, record=False)
        design = balance_config(loop.design_model, loop.params['balance_controller']).design
        m = loop_margins(loop_transfer(design.Ad, design.Bd, design.K, design.dt))
        pm, wc, dm = m['phase_margin_deg'], m['crossover_rad_s'], m['delay_margin_ms']
        nyquist = 0.5 / design.dt
        by_phase = wc / (2 * math.pi * math.tan(math.radians(pm)))
        by_delay = 1e3 / (2 * math.pi * dm)
        linear = linear_critical_corner(design, nyquist)
        mixed = linear_critical_corner(design, nyquist, loop.design_model.wheel_radius)
        failed, ok = smallest_corner(config, 0.5, nyquist, args.robots, args.rounds,
                                     args.max_p2p, args.seed)
        print(f'{name}: phase margin {pm:.2f} deg at {wc:.2f} rad/s, delay margin '
              f'{dm:.2f} ms')
        print(f'  predicted: lag at crossover = PM at f_c = {by_phase:.3f} Hz; group delay '
              f'= delay margin at {by_delay:.3f} Hz')
        print(f'  linear loop with the filtered pitch feedback unstable below {linear:.3f} Hz, '
              f'with the encoders\' share below {mixed:.3f} Hz')
        print(f'  measured (demo, ClosedLoop): balances from f_c = {ok:.3f} Hz'
              + ('' if failed is None else f', not at {failed:.3f} Hz'))


if __name__ == '__main__':
    main()
