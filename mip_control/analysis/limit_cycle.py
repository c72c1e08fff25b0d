"""Limit cycles from backlash: measured from a signal, predicted by describing functions
(python-control; no rclpy).

- :func:`oscillation`: amplitude and frequency of the steady oscillation of a sampled
  signal after its transients: the frequency of the largest peak of its spectrum (Hann
  window, the peak refined by a parabola through the log-magnitudes of its three bins),
  the amplitude ``sqrt(2)`` times its RMS about the mean (the amplitude of a sinusoid of
  that power, what a describing function predicts), beside the half peak-to-peak and
  the zero-crossing frequency (which a single-tone cycle shares).
- :func:`predict`: the describing-function intersections of a linear part ``H`` with a
  friction-dominated backlash of total play ``b``
  (``control.friction_backlash_nonlinearity``; ``control.describing_function_response``):
  the loop ``x = -H y``, ``y = backlash(x)``; each intersection ``H(jw) N(A) = -1`` is a
  candidate limit cycle of the backlash's *input* with amplitude ``A`` and frequency
  ``w``. The friction-backlash model holds the output still while the input crosses the
  play: it describes a gear whose driven side stays where it is while the driving side
  turns through the gap.
- :func:`encoder_backlash_loop`: the balance loop of the controllers as built (the
  discrete LQR of :func:`~mip_control.control.design.design_balance` with the law's
  position integrator, the ZOH plant linearisation at the upright point) seen from a
  backlash between the lumped wheel's relative angle ``theta = x / r - phi`` and the
  angle the encoders read: the estimator ignored (the controller sees the true pitch and
  pitch rate, the speed from the encoder angle's backward difference plus the pitch rate,
  ``v = r (dtheta_m / dt + phi')``), no delay beyond the control period's hold.
- :func:`encoder_loop_response`: the same linear part measured on the loop itself (the
  ROS-free :class:`~mip_sim.closed_loop.ClosedLoop`, estimator and all, no backlash): a
  small sinusoid ``d`` added to both encoders' angles, one robot of a batch per
  frequency, and ``G = Theta / Y`` (:func:`fourier_ratio`) of the lumped wheel's relative
  angle ``theta`` against what the encoders read, ``y = theta + d`` (the loop stays closed,
  so the robot stays balanced); ``H = -G`` as an interpolating ``control.frd``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['Oscillation', 'oscillation', 'predict', 'encoder_backlash_loop', 'fourier_ratio',
           'encoder_loop_response']


@dataclass(frozen=True)
class Oscillation:
    """A measured oscillation: ``amplitude`` (``sqrt(2)`` RMS about the mean),
    ``frequency`` (Hz, the spectral peak), ``half_p2p``, ``crossing_frequency`` (Hz,
    upward mean crossings) and ``tone`` (the amplitude of the spectral peak alone: the
    Hann-windowed bins within one bin of it, summed in power)."""

    amplitude: float
    frequency: float
    half_p2p: float
    crossing_frequency: float
    tone: float


def oscillation(t, x, after: float = 0.0) -> Oscillation:
    """The oscillation of ``x`` sampled at the uniform times ``t``, from ``after`` on."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    keep = t >= after
    t, x = t[keep], x[keep]
    if x.size < 8:
        raise ValueError('an oscillation needs at least 8 samples after the transients')
    dt = float(np.median(np.diff(t)))
    y = x - x.mean()
    spectrum = np.abs(np.fft.rfft(y * np.hanning(y.size)))
    k = int(np.argmax(spectrum[1:])) + 1
    shift = 0.0
    if 1 <= k < spectrum.size - 1 and np.all(spectrum[k - 1:k + 2] > 0):
        a, b, c = np.log(spectrum[k - 1:k + 2])
        shift = 0.5 * (a - c) / (a - 2.0 * b + c) if a - 2.0 * b + c != 0 else 0.0
    frequency = (k + shift) / (y.size * dt)
    w = np.hanning(y.size)
    near = spectrum[max(1, k - 1):k + 2]
    # the power of a tone spread over the Hann window's main lobe: sum |X|^2 = A^2 N sum(w^2)/4
    tone = math.sqrt(4.0 * float(np.sum(near ** 2)) / (y.size * float(np.sum(w ** 2))))
    up = np.flatnonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))
    crossing = ((up.size - 1) / (t[up[-1]] - t[up[0]]) if up.size > 2 else math.nan)
    return Oscillation(float(math.sqrt(2.0) * y.std()), float(frequency),
                       float(0.5 * np.ptp(y)), float(crossing), tone)


def predict(H, b: float, amplitudes=None, omega=None):
    """``[(A, f_Hz), ...]``: the describing-function limit cycles of ``x = -H y``,
    ``y = backlash_b(x)`` (module docstring), by amplitude ``A`` of the backlash's input,
    ascending (of two, the larger is the stable cycle: a larger amplitude moves
    ``-1/N(A)`` out of the encircled region). ``amplitudes`` default: ``b/2`` to
    ``1000 b/2`` (log-spaced); ``omega`` default: ``1e-3`` rad/s to the Nyquist frequency
    of a discrete ``H`` (or ``1e3``)."""
    import control as ct
    if not b > 0:
        raise ValueError(f'the backlash must be > 0, got {b!r}')
    F = ct.friction_backlash_nonlinearity(b)
    amps = (np.geomspace(0.5 * b * 1.0001, 500.0 * b, 600) if amplitudes is None
            else np.asarray(amplitudes, float))
    if omega is None:
        top = math.pi / H.dt * 0.999 if ct.isdtime(H, strict=True) else 1e3
        omega = np.geomspace(1e-3, top, 6000)
    resp = ct.describing_function_response(H, F, amps, omega, refine=False)
    found = resp.intersections if resp.intersections is not None else []
    # for a discrete H python-control (0.10) gives the frequency in rad per sample
    per = H.dt if ct.isdtime(H, strict=True) else 1.0
    return sorted((float(a), float(w) / per / (2.0 * math.pi)) for a, w in found
                  if a >= 0.5 * b)


def encoder_backlash_loop(design, wheel_radius: float):
    """The discrete ``H`` of :func:`predict` for a backlash between the lumped wheel's
    relative angle and the encoders (module docstring), from a
    :class:`~mip_control.control.design.BalanceDesign` (``K``, ``Ad``, ``Bd``, ``dt``
    on ``[x, x_dot, phi, phi_dot]``).

    States: the plant's four, the law's position error, the last encoder angle. Input:
    the encoders' angle ``theta_m``; output: ``theta = x / r - phi``; ``H = -G``.
    """
    import control as ct
    K, Ad, Bd, dt, r = design.K, design.Ad, design.Bd[:, 0], design.dt, wheel_radius
    n = 6
    eye = np.eye(n)
    c_v, d_v = r * eye[3] - (r / dt) * eye[5], r / dt         # v = r (dtheta_m/dt + phi')
    c_e, d_e = eye[4] + dt * c_v, dt * d_v                    # e_k = e_{k-1} + v dt
    c_u = -(K[0] * c_e + K[1] * c_v + K[2] * eye[2] + K[3] * eye[3])
    d_u = -(K[0] * d_e + K[1] * d_v)
    A, B = np.zeros((n, n)), np.zeros((n, 1))
    A[:4, :4] = Ad + np.outer(Bd, c_u[:4])
    A[:4, 4:] = np.outer(Bd, c_u[4:])
    B[:4, 0] = Bd * d_u
    A[4], B[4, 0] = c_e, d_e
    B[5, 0] = 1.0
    C = np.array([[1.0 / r, 0.0, -1.0, 0.0, 0.0, 0.0]])
    return -ct.ss(A, B, C, np.zeros((1, 1)), dt)


def fourier_ratio(t, out, inp, freq: float) -> complex:
    """``Out(f) / In(f)``: the ratio of the two signals' Fourier coefficients at ``freq``
    (Hz) over the samples given (whole periods of ``freq`` for an exact tone)."""
    e = np.exp(-2j * math.pi * freq * np.asarray(t, float))
    return complex(np.sum(np.asarray(out) * e) / np.sum(np.asarray(inp) * e))


def encoder_loop_response(config, freqs, amplitude: float = 1e-3, settle: float = 5.0,
                          cycles: int = 8):
    """``(G, H)``: the loop measured from the encoders' angle to the lumped wheel's
    relative angle (module docstring) at ``freqs`` (Hz), ``G`` complex ``(len(freqs),)``
    and ``H = control.frd(-G, 2 pi freqs, smooth=True)``. ``config``: a
    :class:`~mip_control.config.Config` (its sensors as they are: turn the noise off for a
    clean response); armed at rest, then ``settle`` s, then ``cycles`` periods of each
    frequency (at least 4 s)."""
    import dataclasses

    import control as ct

    from mip_sim.closed_loop import ClosedLoop
    freqs = np.asarray(freqs, float)
    n = len(freqs)
    loop = ClosedLoop.from_config(config, robots=n, record=False)
    loop.arm_at_rest()
    t0, r = loop.t, loop.plant_model.wheel_radius
    end = settle + np.maximum(cycles, np.ceil(4.0 * freqs)) / freqs
    theta_c, y_c = np.zeros(n, complex), np.zeros(n, complex)
    while loop.t - t0 < end.max():
        tau = loop.t - t0
        d = amplitude * np.sin(2.0 * math.pi * freqs * tau)
        m = loop.measurement
        loop.measurement = dataclasses.replace(m, wheel_pos=(m.wheel_pos[0] + d,
                                                             m.wheel_pos[1] + d))
        s = loop.plant.state
        theta = s[:, 0] / r - s[:, 2]
        e = np.exp(-2j * math.pi * freqs * tau) * ((tau >= settle) & (tau < end))
        theta_c += theta * e
        y_c += (theta + d) * e
        loop.step()
    G = theta_c / y_c
    return G, ct.frd(-G, 2.0 * math.pi * freqs, smooth=True)
