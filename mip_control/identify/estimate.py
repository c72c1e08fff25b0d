"""An identified value with its standard error and 95 % interval, and their propagation.

No rclpy. Intervals of a fitted parameter come from the fit (Student's ``t`` on the
residual variance, see :mod:`mip_control.identify.fit`); a value computed from several
independent estimates carries the first-order (delta-method) standard error
``se^2 = sum_i (df/dx_i se_i)^2`` and the normal 95 % interval ``value +- 1.96 se``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ['Estimate', 'estimate', 'exact', 'propagate', 'Z95']

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """``value`` with standard error ``se`` and 95 % interval ``ci`` (``unit`` for reports)."""

    value: float
    se: float
    ci: tuple[float, float]
    unit: str = ''

    def covers(self, truth: float) -> bool:
        """True when ``truth`` lies in the 95 % interval."""
        return self.ci[0] <= truth <= self.ci[1]

    @property
    def relative_halfwidth(self) -> float:
        """Half the interval over ``|value|``."""
        return 0.5 * (self.ci[1] - self.ci[0]) / abs(self.value) if self.value else math.inf

    def jsonable(self) -> dict:
        """``{'value', 'se', 'ci95', 'unit'}``."""
        return {'value': self.value, 'se': self.se, 'ci95': list(self.ci), 'unit': self.unit}

    def comment(self) -> str:
        """The interval as a params-file comment."""
        return (f'identified, 95 % interval [{self.ci[0]:.6g}, {self.ci[1]:.6g}]'
                + (f' {self.unit}' if self.unit else ''))


def estimate(value: float, se: float, q: float = Z95, unit: str = '') -> Estimate:
    """An :class:`Estimate` with the interval ``value +- q se``."""
    value, se = float(value), float(se)
    return Estimate(value, se, (value - q * se, value + q * se), unit)


def exact(value: float, unit: str = '') -> Estimate:
    """A known value (zero error): a given parameter, e.g. from a scale or a data sheet."""
    return estimate(value, 0.0, unit=unit)


def propagate(f, *args: Estimate, unit: str = '') -> Estimate:
    """``f(*values)`` with the first-order standard error of independent ``args``."""
    x = [a.value for a in args]
    v = float(f(*x))
    var = 0.0
    for i, a in enumerate(args):
        if a.se == 0.0:
            continue
        h = 1e-6 * max(abs(x[i]), 1e-12)
        xp, xm = list(x), list(x)
        xp[i] += h
        xm[i] -= h
        var += ((f(*xp) - f(*xm)) / (2 * h) * a.se) ** 2
    return estimate(v, math.sqrt(var), unit=unit)

