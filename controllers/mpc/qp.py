"""The linear MPC's quadratic program: built once in cvxpy, solved by OSQP with warm start.

:func:`build_mpc_problem` writes the horizon's QP (the cost and constraints of
:mod:`controllers.mpc.linear`) in scaled deviation variables, with everything that changes from
step to step as a ``cvxpy.Parameter``: the problem is DPP, so each solve only maps new
parameter values into OSQP's data. Comfort limits are soft (non-negative slacks priced in L1
and L2), input bounds and rate limits hard, and an optional soft flow-demand floor
(``demand``) keeps the QP a QP through ``min(a, b) >= g`` written as two inequalities.
:func:`solve` runs OSQP on it with :data:`DEFAULT_SOLVER_OPTIONS` and returns cvxpy's status.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from cvxpy import settings as cvxpy_settings

__all__ = ["MPCProblem", "QPSolution", "build_mpc_problem", "solve", "SOLVED",
           "DEFAULT_SOLVER_OPTIONS"]

#: cvxpy statuses whose solution is used.
SOLVED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)

#: OSQP settings unless ``solver_options`` overrides them: tolerances well below the 0.01 K
#: and 0.01 kg/s that matter (in scaled units), enough iterations for a cold solve, and no
#: polishing (an extra factorisation per solve that these tolerances do not need).
DEFAULT_SOLVER_OPTIONS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 20000,
                          "polishing": False}


@dataclass(frozen=True)
class QPSolution:
    """What the last :func:`solve` of an :class:`MPCProblem` gave.

    Attributes
    ----------
    status : str
        cvxpy's status name (``"optimal"``, ``"user_limit"``, ...) or ``"solver_error: ..."``.
    cost : float
        The optimal cost, OSQP's objective plus cvxpy's constant (NaN without a solution).
    solve_s : float
        OSQP's own solve time, s (NaN when it did not run).
    iterations : int or None
        OSQP's iterations.
    """

    status: str
    cost: float = float("nan")
    solve_s: float = float("nan")
    iterations: int | None = None


@dataclass
class MPCProblem:
    """The parametrised QP of one controller (built once by :func:`build_mpc_problem`).

    Attributes
    ----------
    problem : cvxpy.Problem
        DPP-compliant: ``problem.is_dpp()`` is True, so each solve only maps new parameter
        values into OSQP's data.
    params : dict of str to cvxpy.Parameter
        ``x_init`` (nx), ``W`` (nx, N) state forcing, ``V`` (ny, N) output offsets and
        ``u_prev`` (nu); when the model varies also ``A``, ``B``, ``C``, ``D``. States and
        inputs in scaled deviation units (:mod:`controllers.mpc.linear`), outputs in their own
        units.
    X, U, S : cvxpy.Variable
        States (nx, N+1), inputs (nu, N), comfort slacks (nc, N) (None without a band).
    Y : cvxpy.Expression
        The modelled outputs in use (ny, N), in their own units.
    """

    problem: cp.Problem
    params: dict
    X: cp.Variable
    U: cp.Variable
    S: cp.Variable | None
    Y: cp.Expression
    #: The last :func:`solve`'s outcome.
    solution: QPSolution | None = None
    #: This problem's OSQP solver and the data it holds, as cvxpy's OSQP interface keeps them.
    solver_cache: dict = field(default_factory=dict)
    #: ``problem.variables()``, listed once.
    variables: list = field(default_factory=list)


def build_mpc_problem(nx, nu, ny, horizon, *, end_of_step, matrices=None, u_bounds=None,
                      u_ref=None, comfort_rows=(), band=None, comfort_scale=None,
                      target_rows=(), target=None, target_scale=None, power_rows=(),
                      track_rows=(), track_target=None, objective="economic",
                      energy_weight=0.0, comfort_weight=0.0, slack_weight=0.0,
                      slack_weight_sq=0.0, move_weight=0.0, input_weight=0.0, Q=None, R=None,
                      max_move=None, demand=None) -> MPCProblem:
    """The MPC QP over ``horizon`` steps in scaled deviation variables.

    Parameters
    ----------
    nx, nu, ny : int
        Sizes of the (scaled) state, input and modelled outputs.
    horizon : int
        Steps ``N``.
    end_of_step : bool
        Outputs read the state at the end of each step (``x_{k+1}``) instead of its start.
    matrices : tuple of numpy.ndarray, optional
        Fixed scaled ``(A, B, C, D)``; None makes them parameters (relinearised every step).
    u_bounds : (numpy.ndarray, numpy.ndarray)
        The scaled input bounds (nu each).
    u_ref : numpy.ndarray
        The scaled reference input of ``input_weight`` and ``R``.
    comfort_rows : sequence of int
        Outputs with a soft band.
    band : (numpy.ndarray, numpy.ndarray), optional
        Lower and upper soft limits of those outputs (margin applied), output units.
    comfort_scale : numpy.ndarray, optional
        Typical deviation of each comfort output, its unit: slacks are in these units.
    target_rows, target, target_scale : sequence of int, numpy.ndarray, numpy.ndarray
        Economic objective: outputs tracked with ``comfort_weight``, their targets (output
        units) and typical deviations (the error is weighed in these units).
    power_rows : sequence of int
        Outputs that are electric powers in W; their sum is priced.
    track_rows, track_target : sequence of int, numpy.ndarray
        Tracked outputs and targets (tracking objective).
    objective : {"economic", "tracking"}
        The cost (:mod:`controllers.mpc.linear`).
    energy_weight : float
        Per kW of total power per step.
    comfort_weight : float
        Per squared comfort tracking error (in typical deviations) per step.
    slack_weight, slack_weight_sq : float
        Per typical deviation and per squared typical deviation of comfort slack per step.
    move_weight : float
        Per squared move relative to ``max_move``.
    input_weight : float
        Per squared scaled input deviation from ``u_ref``.
    Q, R : numpy.ndarray, optional
        Tracking weights (symmetric, positive semi-definite) on the tracked outputs
        (1/output unit²) and on the scaled inputs.
    max_move : numpy.ndarray
        Scaled rate limit per input (``inf`` for none).
    demand : dict, optional
        Keep each flow at or above its demand (a :class:`~plants.spec.FlowDemand`) with a
        soft shortfall: ``model`` the FlowDemand, ``flow_inputs`` and ``setpoint_inputs`` the
        inputs of its pairs, ``temperature_rows`` their outputs, ``u0`` and ``scale`` the
        inputs' offsets and scales (scaled input ``(u - u0)/scale``), ``weight`` the price per
        flow unit of shortfall per step. Adds the parameter ``load`` (pairs, N).

    Returns
    -------
    MPCProblem
    """
    N = int(horizon)
    X = cp.Variable((nx, N + 1), name="x")
    U = cp.Variable((nu, N), name="u")
    # Few, vectorised parameters and atoms: cvxpy's per-solve cost grows with both.
    p = {"x_init": cp.Parameter(nx, name="x_init"),
         "W": cp.Parameter((nx, N), name="w"),
         "V": cp.Parameter((ny, N), name="v"),
         "u_prev": cp.Parameter(nu, name="u_prev")}
    if matrices is None:
        p.update(A=cp.Parameter((nx, nx), name="A"), B=cp.Parameter((nx, nu), name="B"),
                 C=cp.Parameter((ny, nx), name="C"), D=cp.Parameter((ny, nu), name="D"))
        A, B, C, D = p["A"], p["B"], p["C"], p["D"]
    else:
        A, B, C, D = matrices
    U_lo, U_hi, U_ref = (np.tile(np.asarray(v, float)[:, None], (1, N))
                         for v in (*u_bounds, u_ref))
    Xy = X[:, 1:] if end_of_step else X[:, :-1]
    Y = C @ Xy + D @ U + p["V"]
    cons = [X[:, 0] == p["x_init"], X[:, 1:] == A @ X[:, :-1] + B @ U + p["W"],
            U >= U_lo, U <= U_hi]
    max_move = np.full(nu, np.inf) if max_move is None else np.asarray(max_move, float)
    limited = np.flatnonzero(np.isfinite(max_move))
    move_scale = np.where(np.isfinite(max_move), max_move, 1.0)
    dU0 = U[:, 0] - p["u_prev"]
    dU = U[:, 1:] - U[:, :-1]
    if limited.size:
        # Two linear inequalities each: cp.abs would add an epigraph variable per entry.
        lim = max_move[limited]
        cons += [dU0[limited] <= lim, dU0[limited] >= -lim]
        if N > 1:
            lim_k = np.tile(lim[:, None], (1, N - 1))
            cons += [dU[limited, :] <= lim_k, dU[limited, :] >= -lim_k]
    cost = 0
    if move_weight:
        cost += move_weight * cp.sum_squares(cp.multiply(1.0 / move_scale, dU0))
        if N > 1:
            cost += move_weight * cp.sum_squares(
                cp.multiply(np.tile(1.0 / move_scale[:, None], (1, N - 1)), dU))
    U_dev = U - U_ref
    if input_weight:
        cost += input_weight * cp.sum_squares(U_dev)
    S = None
    if len(comfort_rows):
        rows = list(comfort_rows)
        nc = len(rows)
        S = cp.Variable((nc, N), nonneg=True, name="slack")
        lo, hi = (np.tile(np.asarray(b, float)[:, None], (1, N)) for b in band)
        sc = np.ones(nc) if comfort_scale is None else np.asarray(comfort_scale, float)
        S_out = np.diag(sc) @ S
        cons += [Y[rows, :] >= lo - S_out, Y[rows, :] <= hi + S_out]
        cost += slack_weight * cp.sum(S) + slack_weight_sq * cp.sum_squares(S)
    if objective == "economic":
        if len(power_rows) and energy_weight:
            cost += energy_weight / 1000.0 * cp.sum(Y[list(power_rows), :])
        if len(target_rows) and comfort_weight:
            nt = len(target_rows)
            ref = np.tile(np.asarray(target, float)[:, None], (1, N))
            ts = np.ones(nt) if target_scale is None else np.asarray(target_scale, float)
            cost += comfort_weight * cp.sum_squares(
                np.diag(1.0 / ts) @ (Y[list(target_rows), :] - ref))
    elif objective == "tracking":
        ref = np.tile(np.asarray(track_target, float)[:, None], (1, N))
        cost += cp.sum_squares(_root(Q) @ (Y[list(track_rows), :] - ref))
        cost += cp.sum_squares(_root(R) @ U_dev)
    else:
        raise ValueError(f"objective must be 'economic' or 'tracking', got {objective!r}")
    if demand is not None:
        cost += _demand_constraints(demand, U, Y, p, N, cons)
    problem = cp.Problem(cp.Minimize(cost), cons)
    return MPCProblem(problem=problem, params=p, X=X, U=U, S=S, Y=Y)


def _demand_constraints(demand, U, Y, p, N, cons):
    """Append ``min(flow, max_flow) ≥ demand piece - shortfall`` for every pair, piece and
    step to ``cons``; return the shortfall's cost.

    ``min(a, b) ≥ g`` is ``a ≥ g`` and ``b ≥ g``: linear, so the QP stays a QP.
    """
    model = demand["model"]
    n = len(model.flows)
    u0, su = (np.asarray(demand[k], float) for k in ("u0", "scale"))
    p["load"] = cp.Parameter((n, N), name="load")
    shortfall = cp.Variable((n, N), nonneg=True, name="flow_shortfall")
    for i in range(n):
        f, t = demand["flow_inputs"][i], demand["setpoint_inputs"][i]
        flow = u0[f] + su[f] * U[f, :]
        setpoint = u0[t] + su[t] * U[t, :]
        temperature = Y[demand["temperature_rows"][i], :]
        for c0, c_load, c_set, c_temp in model.pieces[i]:
            need = c0 + c_load * p["load"][i, :] + c_set * setpoint + c_temp * temperature
            cons += [flow >= need - shortfall[i, :],
                     model.max_flow[i] >= need - shortfall[i, :]]
    return demand["weight"] * cp.sum(shortfall)


def _root(M):
    """``L`` with ``Lᵀ L = M`` for a symmetric positive semi-definite ``M``."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    if w.min() < -1e-12 * max(abs(w).max(), 1.0):
        raise ValueError(f"weight matrix is not positive semi-definite (eigenvalues {w})")
    return np.sqrt(np.clip(w, 0.0, None))[:, None] * V.T


def solve(mpc: MPCProblem, *, warm_start: bool = True, solver_options=None) -> str:
    """Solve the QP with OSQP; cvxpy's status, or ``"solver_error: ..."`` when OSQP fails.

    The steps of ``problem.solve(solver=cp.OSQP)`` that a controller needs, and only those:
    cvxpy maps the parameters into OSQP's data (``get_problem_data``: the DPP map, built once),
    its OSQP interface updates and warm-starts this problem's solver (``solve_via_data``) and
    the solving chain maps OSQP's solution back to the variables. What ``problem.solve`` adds
    besides (dual values saved on every constraint, the objective evaluated again, solver
    statistics, a warning for an inaccurate solution) took a third of each warm solve and is
    skipped; the numbers are the same as ``problem.solve``'s (tested).

    Parameters
    ----------
    mpc : MPCProblem
        The problem, its parameters set. Its outcome is also in ``mpc.solution``.
    warm_start : bool, optional
        Start OSQP from the previous solution (default True).
    solver_options : dict, optional
        OSQP settings over :data:`DEFAULT_SOLVER_OPTIONS`.

    Returns
    -------
    str
        The solution is usable when the status is in :data:`SOLVED`; the variables' values
        are then set.
    """
    options = dict(DEFAULT_SOLVER_OPTIONS)
    options.update(solver_options or {})
    problem = mpc.problem
    try:
        data, chain, inverse_data = problem.get_problem_data(cp.OSQP)
        raw = chain.solver.solve_via_data(data, bool(warm_start), False, options,
                                          solver_cache=mpc.solver_cache)
        solution = chain.invert(raw, inverse_data)
    except cp.error.SolverError as exc:
        mpc.solution = QPSolution(f"solver_error: {exc}")
        return mpc.solution.status
    status = solution.status
    if status in cvxpy_settings.ERROR:
        mpc.solution = QPSolution(f"solver_error: Solver 'OSQP' failed (status {status!r})")
        return mpc.solution.status
    present = status in cvxpy_settings.SOLUTION_PRESENT
    if not mpc.variables:
        mpc.variables = problem.variables()
    for variable in mpc.variables:
        variable.save_value(solution.primal_vars[variable.id] if present else None)
    info = getattr(raw, "info", None)
    mpc.solution = QPSolution(
        str(status), float(solution.opt_val) if present else float("nan"),
        float(getattr(info, "run_time", float("nan"))),
        int(info.iter) if info is not None else None)
    return mpc.solution.status
