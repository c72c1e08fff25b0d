"""The few array operations the blocks use, for one robot (floats) or a batch (arrays).

Every block of :mod:`mip_control.control` writes its equations and its logic once, on an
``xp`` namespace: :data:`FLOAT` for one robot on Python floats (what the nodes run:
numpy's call overhead on a 4x4 filter costs more than the arithmetic) and :data:`ARRAY`
for ``N`` robots, every quantity an ``(N,)`` numpy array (the closed loop of ``N`` robots,
:mod:`mip_sim.closed_loop`); the simulator's plant and sensors use them too. The names
are numpy's (``maximum``, ``where``, ``sign``: ``-1.0, 0.0, 1.0`` or NaN, as numpy's, on
floats); a decision is a mask, which for one robot is a bool:

- ``xp.where(mask, a, b)``: ``a`` where ``mask``, else ``b`` (both already computed);
  ``xp.tree_where`` the same on nested lists and tuples of them (a filter's state);
- ``xp.any(mask)``: "some robot" (the bool itself for one robot), the guard that keeps
  the one-robot path from computing what no robot needs;
- ``xp.assign(obj, mask, name=value, ...)``: set attributes where ``mask`` (all of them
  for ``mask=None``);
- ``xp.unstack(a)``: the last axis of ``a`` as a list of components (floats, or contiguous
  ``(N,)`` arrays), ``xp.stack(components)`` back.

"No value yet" is NaN in both forms (a comparison with it is False), so the same
expressions hold for a robot that has no arming time or no upright-since time.
No rclpy.
"""
from __future__ import annotations

import math
import operator
from types import SimpleNamespace

import numpy as np

__all__ = ['FLOAT', 'ARRAY', 'namespace', 'full']


def _where(mask, a, b):
    return a if mask else b


def _sign(x):
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else x    # NaN stays NaN


_atan2, _asin = np.frompyfunc(math.atan2, 2, 1), np.frompyfunc(math.asin, 1, 1)


# libm's atan2 and asin per element: numpy's may differ from math's in the last bit, and
# a batch must give each robot the numbers of its one-robot run
def _atan2_exact(y, x):
    return np.asarray(_atan2(y, x), float)


def _asin_exact(x):
    return np.asarray(_asin(x), float)


def _unstack_float(a):
    return a.tolist() if isinstance(a, np.ndarray) else list(a)


def _unstack_array(a):
    a = np.asarray(a, float)
    return list((a.T if a.ndim == 2 else np.moveaxis(a, -1, 0)).copy())   # (C order: rows)


def _stack_array(components):
    try:                    # equal shapes, one or two axes: one call, then C order
        out = np.array(components)
        if out.ndim <= 2 and out.dtype != object:
            return out.T.copy()
    except ValueError:      # (floats among arrays: numpy refuses the ragged list)
        pass
    return np.stack(np.broadcast_arrays(*components), axis=-1)


def _any_array(mask):
    # a guard of every step: count_nonzero is a quarter of the cost of ndarray.any (whose
    # reduction's set-up is most of it on a small array); True as any() is (NaN counts)
    return np.count_nonzero(mask) > 0


def _all_array(mask):
    return np.count_nonzero(mask) == np.size(mask)


def _tree_where(mask, a, b):
    if isinstance(a, (list, tuple)):        # (a list comprehension: no generator per node)
        return type(a)([_tree_where(mask, u, v) for u, v in zip(a, b)])
    return np.where(mask, a, b)


def _assign_float(obj, mask, **values):
    if mask is None or mask:
        for name, value in values.items():
            setattr(obj, name, value)


def _assign_array(obj, mask, **values):
    where = True if mask is None else mask
    for name, value in values.items():
        setattr(obj, name, np.where(where, value, getattr(obj, name)))


#: One robot on Python floats and bools.
FLOAT = SimpleNamespace(
    batch=False, sin=math.sin, cos=math.cos, sqrt=math.sqrt, exp=math.exp, atan2=math.atan2,
    asin=math.asin, floor=math.floor, copysign=math.copysign, abs=abs, maximum=max,
    minimum=min, where=_where, sign=_sign, any=bool, all=bool, not_=operator.not_,
    isfinite=math.isfinite, isnan=math.isnan, assign=_assign_float, tree_where=_where,
    unstack=_unstack_float, stack=np.array)

#: ``N`` robots, each quantity an ``(N,)`` array.
ARRAY = SimpleNamespace(
    batch=True, sin=np.sin, cos=np.cos, sqrt=np.sqrt, exp=np.exp, atan2=_atan2_exact,
    asin=_asin_exact, floor=np.floor, copysign=np.copysign, abs=np.abs, maximum=np.maximum,
    minimum=np.minimum, where=np.where, sign=np.sign, any=_any_array, all=_all_array,
    not_=np.logical_not, isfinite=np.isfinite, isnan=np.isnan, assign=_assign_array,
    tree_where=_tree_where, unstack=_unstack_array, stack=_stack_array)


def namespace(robots: int | None):
    """:data:`FLOAT` for one robot (``None``), :data:`ARRAY` for a batch."""
    return FLOAT if robots is None else ARRAY


def full(robots: int | None, value: float):
    """``value`` for one robot, an ``(robots,)`` array of it for a batch."""
    return value if robots is None else np.full(robots, value, float)
