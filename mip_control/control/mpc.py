"""Constrained linear MPC of the balance subsystem, solved with OSQP (no rclpy).

The model is the LQR's: the ZOH model ``e+ = A_d e + B_d du`` of the error ``e = [p, x_dot
- x_dot_r, phi - phi_r, phi_dot - phi_dot_r]`` from the shaped reference (``du = u_theta -
u_ff``), the LQR's weights ``Q, R`` and, as terminal cost, the Riccati solution ``P`` of
the infinite horizon. Each period the MPC minimises over the horizon of ``N`` periods

    sum_k (e_k' Q e_k + R du_k^2) + e_N' P e_N + soft-constraint cost

subject to the hard input limit ``|u_ff + du_k| <= u_max`` (``u_max = 2 actuator.limit``,
the whole common mode) and the soft lean bound ``|phi_r + e_k,phi| <= lean_limit +
eps_k`` (``eps_k >= 0``), holding the reference's ``u_ff`` and ``phi_r`` over the horizon.

The input is written as the LQR's plus a correction, ``du_k = -K e_k + c_k`` (the closed-
loop paradigm of Rossiter, *Model-Based Predictive Control: A Practical Approach*): with the
terminal cost ``P`` the cost is then ``e_0' P e_0 + sum_k (R + B_d' P B_d) c_k^2`` exactly
(completing the square with the Riccati equation), so the unconstrained optimum is ``c =
0``: where no constraint binds the MPC *is* the LQR, and the QP has a diagonal Hessian.
The correction is held over blocks (``moves`` of them, the first one period long, their
ends at ``ceil(N (b / moves)^2)``); the constraints are imposed at the block boundaries
(the input at each block's start, the pitch at its end, each pitch with its own slack
priced per period by ``lean_weight`` times the cost of the whole input range for one
period, linear plus quadratic: an exact penalty for moderate violations).

Each period the prediction of ``c = 0`` is checked first: if it meets every constraint it
is the QP's optimum and the LQR command is the answer with no solver call. Otherwise OSQP
(version 1; warm-started from the robot's previous solution, ``rho`` from the same start
each time, polished) solves the QP; a status other than solved (iteration or time limit,
an error) gives the LQR command for that period and is counted (``fallbacks``). A solve
depends only on its data and the robot's own previous iterates (kept in arrays, so the
law pickles), so robot ``k`` of a batch computes what one robot does; a batch solves only
the robots whose constraints bind, one at a time on one solver.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from mip_control.control.design import BalanceDesign, DesignError
from mip_control.control.laws import BalanceLaw

__all__ = ['MpcDesign', 'design_mpc', 'block_ends', 'MpcLaw', 'SOLVER_SETTINGS']

#: OSQP settings (``max_iter`` and ``time_limit`` come from the parameters). ``rho`` adapts
#: within a solve (every 25 iterations: a count, not a time, so a run repeats exactly) and
#: starts from :data:`RHO` at every solve, so a solve depends only on its data and warm start.
SOLVER_SETTINGS = dict(verbose=False, eps_abs=2e-3, eps_rel=2e-3, polishing=True,
                       warm_starting=True, adaptive_rho=True, adaptive_rho_interval=25,
                       check_termination=5)
RHO = 0.2


def block_ends(periods: int, moves: int) -> tuple[int, ...]:
    """Ends of the ``moves`` blocks over ``periods``: ``ceil(N (b / M)^2)``, each block at
    least one period long."""
    out, prev = [], 0
    for b in range(1, moves + 1):
        k = max(prev + 1, math.ceil(periods * (b / moves) ** 2 - 1e-9))
        out.append(min(k, periods))
        prev = out[-1]
    return tuple(out)


@dataclass(frozen=True)
class MpcDesign:
    """The MPC's prediction at the block boundaries and its costs (module docstring).

    Attributes
    ----------
    K : (4,) array
        The LQR gain (the prestabilisation and the fallback).
    periods, moves : int
        ``N`` and the number of blocks.
    ends : tuple of int
        Block ends (periods from now).
    input_limit, lean_limit : float
        ``u_max`` (model units) and the soft lean bound (rad).
    Ue, Uc : arrays (moves, 4), (moves, moves)
        Input at each block's start: ``du = Ue e_0 + Uc c``.
    Pe, Pc : arrays (moves, 4), (moves, moves)
        Pitch error at each block's end: ``Pe e_0 + Pc c``.
    move_cost, slack_cost : (moves,) arrays
        ``(R + B' P B) L_b`` per unit ``c_b^2``, and the soft bound's price per rad of
        excess (per rad squared alike) at each block end.
    P : (4, 4) array
        Terminal cost.
    max_iter : int
    time_limit : float
        s; 0: none.
    """

    K: np.ndarray
    periods: int
    moves: int
    ends: tuple
    input_limit: float
    lean_limit: float
    Ue: np.ndarray
    Uc: np.ndarray
    Pe: np.ndarray
    Pc: np.ndarray
    move_cost: np.ndarray
    slack_cost: np.ndarray
    P: np.ndarray
    max_iter: int
    time_limit: float
    dt: float

    @property
    def horizon(self) -> float:
        """``N dt`` (s)."""
        return self.periods * self.dt


def design_mpc(design: BalanceDesign, input_limit: float, lean_limit: float,
               horizon: float, moves: int, lean_weight: float, max_iter: int,
               time_limit: float) -> MpcDesign:
    """The MPC of the module docstring on an LQR ``design`` (its ``Q``, ``R`` and ``K``).

    Raises
    ------
    DesignError
        Manual gains (no weights), a horizon below one period, more moves than periods.
    """
    if design.Q is None or design.R is None:
        raise DesignError("balance.law 'mpc' needs the LQR's weights: balance.gain_mode "
                          "'bryson' or 'lqr', not 'manual'")
    dt = design.dt
    if not horizon >= dt * (1 - 1e-9):
        raise DesignError(f'balance.mpc.horizon = {horizon:g} s is below one control '
                          f'period ({dt:g} s)')
    N = int(round(horizon / dt))
    if moves > N:
        raise DesignError(f'balance.mpc.moves = {moves} exceeds the {N} periods of '
                          f'balance.mpc.horizon')
    A, B = np.asarray(design.Ad, float), np.asarray(design.Bd, float)
    Q, R = np.diag(np.asarray(design.Q, float)), float(design.R)
    P = scipy.linalg.solve_discrete_are(A, B, Q, np.array([[R]]))
    K = np.asarray(design.K, float)
    Acl = A - B @ K[None, :]
    ends = block_ends(N, moves)
    starts = (0,) + ends[:-1]
    block = np.repeat(np.arange(moves), np.diff((0,) + ends))
    Ue, Uc = np.zeros((moves, 4)), np.zeros((moves, moves))
    Pe, Pc = np.zeros((moves, 4)), np.zeros((moves, moves))
    Phi, G = np.eye(4), np.zeros((4, moves))     # e_k = Phi e_0 + G c
    for k in range(N + 1):
        for b in np.flatnonzero(np.asarray(starts) == k):
            Ue[b], Uc[b] = -K @ Phi, -K @ G
            Uc[b, b] += 1.0
        for b in np.flatnonzero(np.asarray(ends) == k):
            Pe[b], Pc[b] = Phi[2], G[2]
        if k < N:
            G = Acl @ G
            G[:, block[k]] += B[:, 0]
            Phi = Acl @ Phi
    lengths = np.diff((0,) + ends).astype(float)
    w = R + float(B[:, 0] @ P @ B[:, 0])
    unit = R * input_limit ** 2                  # the whole input range for one period
    return MpcDesign(K, N, moves, ends, float(input_limit), float(lean_limit), Ue, Uc, Pe,
                     Pc, w * lengths, lean_weight * unit * lengths / lean_limit, P,
                     int(max_iter), float(time_limit), dt)


class _Problem:
    """The OSQP problem of an :class:`MpcDesign` in scaled variables: ``c / u_max`` and
    ``eps / lean_limit``; rows: inputs / ``u_max``, pitches / ``lean_limit``."""

    def __init__(self, d: MpcDesign):
        import osqp  # only a node that runs the MPC loads it
        import scipy.sparse as sp

        self.osqp = osqp
        M, um, lm = d.moves, d.input_limit, d.lean_limit
        self.d = d
        Pc = d.Pc * um / lm
        I, Z = np.eye(M), np.zeros((M, M))
        A = np.block([[d.Uc, Z], [Pc, -I], [Pc, I], [Z, I]])
        # cost: w L c^2 + slack_cost (eps + eps^2 / lean_limit), in the scaled variables
        P = np.r_[2 * d.move_cost * um ** 2, 2 * d.slack_cost * lm]
        self.q = np.r_[np.zeros(M), d.slack_cost * lm]
        self.solver = osqp.OSQP()
        settings = dict(SOLVER_SETTINGS, rho=RHO, max_iter=d.max_iter)
        if d.time_limit > 0:
            settings['time_limit'] = d.time_limit
        inf = np.full(M, osqp.constant('OSQP_INFTY'))        # OSQP's "no bound"
        self.lower = np.r_[-inf, -inf, -inf, np.zeros(M)]      # filled in per solve
        self.upper = np.r_[inf, inf, inf, inf]
        self.solver.setup(sp.diags(P, format='csc'), self.q, sp.csc_matrix(A),
                          self.lower.copy(), self.upper.copy(), **settings)
        # the solver object of OSQP's extension: its wrapper's update(), update_settings()
        # and solve() cost 120 us a period more here (checks, copies, a results namespace)
        self.raw = self.solver._solver
        self.solved = osqp.SolverStatus.OSQP_SOLVED

    def solve(self, e, u_ff: float, phi_ref: float, x, y):
        """``(c_0 in model units or None, status, x, y)`` for the error ``e`` (4,)."""
        d, M = self.d, self.d.moves
        cu = (d.Ue @ e + u_ff) / d.input_limit
        cp = (d.Pe @ e + phi_ref) / d.lean_limit
        lo, up = self.lower, self.upper
        lo[:M] = -1.0 - cu
        up[:M] = 1.0 - cu
        up[M:2 * M] = 1.0 - cp
        lo[2 * M:3 * M] = -1.0 - cp
        raw = self.raw
        raw.update_data_vec(q=None, l=lo, u=up)
        raw.update_rho(RHO)
        raw.warm_start(x, y)
        raw.solve()
        info = raw.info
        if info.status_val != self.solved:
            return None, _status(info), None, None
        sol = raw.solution
        x, y = np.array(sol.x), np.array(sol.y)
        return float(x[0]) * d.input_limit, 'solved', x, y


def _status(info) -> str:
    return str(getattr(info, 'status', info.status_val))


class MpcLaw(BalanceLaw):
    """The MPC of :class:`MpcDesign` behind :class:`BalanceLaw`'s interface.

    ``position_error`` as the LQR's. Counters (ints, ``(N,)`` arrays for a batch):
    ``solves`` (periods the QP was solved), ``fallbacks`` (periods that took the LQR
    command: the solver failed or ran out of iterations or time). ``timing``: a list to
    append each solve's wall time (ns) to (``None``: not kept; the bench sets it).
    """

    name = 'mpc'

    def __init__(self, design: BalanceDesign, mpc: MpcDesign,
                 max_position_error: float = 0.1, robots: int | None = None):
        super().__init__(design, max_position_error, robots)
        self.mpc = mpc
        n = 1 if robots is None else robots
        self.solves = 0 if robots is None else np.zeros(robots, int)
        self.fallbacks = 0 if robots is None else np.zeros(robots, int)
        self.status = 'none'
        self.timing: list | None = None
        self._x = np.zeros((n, 2 * mpc.moves))
        self._y = np.zeros((n, 4 * mpc.moves))
        self._problem = _Problem(mpc) if robots is None else None

    def configure(self, config) -> None:
        super().configure(config)
        if config.mpc is not self.mpc:
            n = self._x.shape[0]
            self.mpc, self._problem = config.mpc, None
            self._x = np.zeros((n, 2 * self.mpc.moves))
            self._y = np.zeros((n, 4 * self.mpc.moves))

    def reset(self, mask=None):
        """Forget the position error and the solver's iterates (where ``mask``)."""
        super().reset(mask)
        if self.robots is None:
            rows = slice(None) if mask is None or mask else slice(0)
        else:
            rows = slice(None) if mask is None else np.asarray(mask, bool)
        self._x[rows] = 0.0
        self._y[rows] = 0.0

    def __getstate__(self):
        state = dict(self.__dict__)
        state['_problem'] = None           # OSQP's solver does not pickle; rebuilt on use
        return state

    def _binds(self, e, u_ff, phi_ref):
        """Where the prediction of ``c = 0`` breaks a constraint (elementwise sums, so a
        batch computes each robot's numbers exactly as one robot does)."""
        d = self.mpc
        Ue, Pe = d.Ue, d.Pe
        if self.xp.batch:
            Ue, Pe = Ue[:, :, None], Pe[:, :, None]
        u = Ue[:, 0] * e[0] + Ue[:, 1] * e[1] + Ue[:, 2] * e[2] + Ue[:, 3] * e[3] + u_ff
        phi = Pe[:, 0] * e[0] + Pe[:, 1] * e[1] + Pe[:, 2] * e[2] + Pe[:, 3] * e[3] + phi_ref
        within = (np.abs(u) <= d.input_limit).all(0) & (np.abs(phi) <= d.lean_limit).all(0)
        finite = np.isfinite(u).all(0) & np.isfinite(phi).all(0)
        out = ~within & finite
        return bool(out) if not self.xp.batch else out

    def _solve(self, k: int, e, u_ff: float, phi_ref: float, u_lqr: float) -> float:
        if self._problem is None:
            self._problem = _Problem(self.mpc)
        start = time.perf_counter_ns()
        try:
            c0, status, x, y = self._problem.solve(np.array(e, float), u_ff, phi_ref,
                                                   self._x[k], self._y[k])
        except (ValueError, self._problem.osqp.OSQPException) as exc:
            c0, status, x, y = None, f'error: {exc}', None, None
        if self.timing is not None:
            self.timing.append(time.perf_counter_ns() - start)
        self.status = status
        if c0 is None:
            self._x[k] = 0.0
            self._y[k] = 0.0
            return u_lqr, 1
        self._x[k], self._y[k] = x, y
        limit = self.mpc.input_limit
        return max(-limit, min(limit, u_lqr + c0)), 0

    def command(self, v, phi, phi_dot, ref, dt: float):
        """Common-mode command ``u_theta`` for one period."""
        u = super().command(v, phi, phi_dot, ref, dt)
        e = (self.position_error, v - ref.x_dot, phi - ref.phi, phi_dot - ref.phi_dot)
        binds = self._binds(e, ref.u_ff, ref.phi)
        if not self.xp.batch:
            if binds:
                u, failed = self._solve(0, e, ref.u_ff, ref.phi, u)
                self.solves += 1
                self.fallbacks += failed
            return u
        if not binds.any():
            return u
        u = np.array(u, float) if np.ndim(u) else np.full(self.robots, float(u))
        uff, pr = (np.broadcast_to(a, (self.robots,)) for a in (ref.u_ff, ref.phi))
        cols = [np.broadcast_to(a, (self.robots,)) for a in e]
        for k in np.flatnonzero(binds):
            u[k], failed = self._solve(k, [c[k] for c in cols], float(uff[k]),
                                       float(pr[k]), float(u[k]))
            self.solves[k] += 1
            self.fallbacks[k] += failed
        return u

    def diagnostics(self) -> dict:
        return {**super().diagnostics(), 'mpc_solves': self.solves,
                'mpc_fallbacks': self.fallbacks, 'mpc_status': self.status}
