"""An integrator for the tests, independent of the plant's (mip_sim.integrator)."""
import numpy as np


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
