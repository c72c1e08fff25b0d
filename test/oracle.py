"""Integrators for the tests, independent of the plant's (mip_sim.integrator)."""
import numpy as np
from scipy.integrate import solve_ivp


def rk4(f, x, dt, steps, u):
    """Classic fixed-step RK4 of ``x' = f(x, u)``; returns the trajectory (steps + 1, n)."""
    out = np.empty((steps + 1, x.size))
    out[0] = x
    for k in range(steps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * dt * k1, u)
        k3 = f(x + 0.5 * dt * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


def reference(f, x, t_end, u, samples=2001):
    """``x' = f(x, u)`` by scipy's DOP853 at rtol 1e-11 (an adaptive 8th-order method, not the
    plant's RK4); the trajectory at ``samples`` equally spaced times, shape (samples, n)."""
    t = np.linspace(0.0, t_end, samples)
    sol = solve_ivp(lambda _, z: f(z, u), (0.0, t_end), x, method='DOP853', rtol=1e-11,
                    atol=1e-12, t_eval=t)
    assert sol.success, sol.message
    return sol.y.T


def energy_rates(model, scale, seed, count=20, h=1e-6):
    """``(x, dE/dt)`` at ``count`` random states ``x ~ N(0, diag(scale)^2)`` at zero input:
    the energy's rate along the flow by a central difference of ``model.energy`` over
    ``x +- h x'`` (independent of any power formula the model may have)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        x = rng.normal(size=len(scale)) * np.asarray(scale, float)
        f = model.derivative(x, np.zeros(2))
        out.append((x, (model.energy(x + h * f) - model.energy(x - h * f)) / (2 * h)))
    return out
