"""``balance.law``: which balance law the controller runs, and building it (no rclpy).

Three laws behind one interface (:class:`~mip_control.control.laws.BalanceLaw`'s:
``command(v, phi, phi_dot, ref, dt)``, ``reset(mask)``, ``configure(config)``,
``diagnostics()``), each for one robot on floats or a batch on ``(N,)`` arrays:

- ``lqr``: :class:`~mip_control.control.laws.BalanceLaw`, the discrete LQR;
- ``pid``: :class:`~mip_control.control.pid.PidLaw`, a pitch PD loop inside a speed PI loop;
- ``mpc``: :class:`~mip_control.control.mpc.MpcLaw`, constrained MPC with the LQR as its
  unconstrained solution and its fallback.

:func:`law_designs` designs the chosen one from a parameter snapshot (so
:func:`~mip_control.control.balance.balance_config` refuses a bad one before anything
runs), :func:`make_law` builds the block.
"""
from __future__ import annotations

import difflib
from typing import Any, Mapping

from mip_control.control.design import BalanceDesign
from mip_control.control.laws import BalanceLaw
from mip_control.control.mpc import MpcDesign, MpcLaw, design_mpc
from mip_control.control.pid import PidDesign, PidLaw, design_pid, manual_pid
from mip_control.models.base import PlantModel
from mip_control.parameters.spec import ParameterError
from mip_control.parameters.tables import BALANCE_LAWS

__all__ = ['BALANCE_LAWS', 'check_law', 'law_designs', 'make_law']


def check_law(name: Any) -> str:
    """``name`` if it is one of :data:`BALANCE_LAWS`.

    Raises
    ------
    ParameterError
        Another name: one line with the nearest ones.
    """
    if name in BALANCE_LAWS:
        return name
    near = difflib.get_close_matches(str(name).lower(), BALANCE_LAWS, n=2, cutoff=0.3)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ''
    raise ParameterError(f"parameter 'balance.law' = {name!r} is not a balance law (one of "
                         f"{', '.join(BALANCE_LAWS)}){hint}")


def law_designs(model: PlantModel, params: Mapping[str, Any], design: BalanceDesign
                ) -> tuple[PidDesign | None, MpcDesign | None]:
    """``(pid, mpc)``: the design of the chosen law (the other ``None``).

    Raises
    ------
    ParameterError
        An unknown law.
    DesignError
        A design that is not possible (the reason says why).
    """
    law = check_law(params['balance.law'])
    if law == 'pid':
        top = params['balance.pid.max_pitch_target']
        if params['balance.pid.gain_mode'] == 'manual':
            return manual_pid(design, params['balance.pid.gains'], top), None
        return design_pid(model, design, params['balance.pid.crossover'],
                          params['balance.pid.phase_margin'], top), None
    if law == 'mpc':
        return None, design_mpc(design, 2.0 * model.input_limit,
                                params['balance.mpc.lean_limit'], params['balance.mpc.horizon'],
                                params['balance.mpc.moves'], params['balance.mpc.lean_weight'],
                                params['balance.mpc.max_iter'], params['balance.mpc.time_limit'])
    return None, None


def make_law(config, robots: int | None = None) -> BalanceLaw:
    """The law block of a :class:`~mip_control.control.balance.BalanceConfig`."""
    if config.law == 'pid':
        return PidLaw(config.design, config.pid, config.max_position_error, robots)
    if config.law == 'mpc':
        return MpcLaw(config.design, config.mpc, config.max_position_error, robots)
    return BalanceLaw(config.design, config.max_position_error, robots)
