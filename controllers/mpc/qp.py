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
           "DEFAULT_SOLVER_OPTIONS", "DirectOSQP"]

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
    #: The direct OSQP path (:class:`DirectOSQP`) once built; False where it cannot be.
    direct: object = None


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

    The first solve, and every cold one, takes cvxpy's path. The steps of
    ``problem.solve(solver=cp.OSQP)`` that a controller needs, and only those:
    cvxpy maps the parameters into OSQP's data (``get_problem_data``: the DPP map, built once),
    its OSQP interface updates and warm-starts this problem's solver (``solve_via_data``) and
    the solving chain maps OSQP's solution back to the variables. What ``problem.solve`` adds
    besides (dual values saved on every constraint, the objective evaluated again, solver
    statistics, a warning for an inaccurate solution) took a third of each warm solve and is
    skipped; the numbers are the same as ``problem.solve``'s (tested). Warm solves after the
    first go through :class:`DirectOSQP`, which maps the parameters straight into OSQP's
    vectors with cvxpy's own DPP tensors (cvxpy's path where it cannot be built).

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
    if warm_start and mpc.solution is not None and mpc.solver_cache:
        if mpc.direct is None:          # after the first solve: OSQP is set up and warm
            mpc.direct = DirectOSQP.build(mpc) or False
        if mpc.direct:
            mpc.solution = mpc.direct.solve(mpc, options)
            return mpc.solution.status
    problem = mpc.problem
    if mpc.direct:                    # cvxpy's path may set up a new solver: build again after
        mpc.direct = None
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


class DirectOSQP:
    """Warm solves of one :class:`MPCProblem` with cvxpy's parameter map but not its chain.

    cvxpy compiles a DPP problem once into tensors that give the solver's data as a linear
    function of the parameter vector ``θ`` (with a trailing 1): ``[A | b] = T_A θ`` in cone
    form and ``[q; d] = T_q θ``. Each of its solves then builds sparse matrices, splits them
    into OSQP's equality and inequality rows, checks what changed and maps the solution back
    through every reduction: 2–4 ms beside OSQP's own 1–3. This class keeps the tensors and
    the index bookkeeping from the first solve and does per solve only ``T θ``, a
    gather with the rows' signs, OSQP's ``update`` and ``solve``, and slices of OSQP's ``x``
    into the variables.

    :meth:`build` checks that the map reproduces cvxpy's data for the current parameters
    exactly and returns None where the problem has anything it does not handle (a parameter
    in the quadratic cost, a variable cvxpy transformed, ...), so :func:`solve` keeps cvxpy's
    path there. It relies on cvxpy's internal problem data (``param_prob``), which the check
    covers.
    """

    def __init__(self, solver, status_map, theta_slots, T_A, order, sign, shape, n_eq,
                 offset_rows, offset_index, T_q, columns):
        self.solver, self.status_map = solver, status_map
        self.theta_slots, self.T_A, self.order, self.sign = theta_slots, T_A, order, sign
        self.m, self.n = shape
        self.n_eq, self.offset_rows, self.offset_index = n_eq, offset_rows, offset_index
        self.T_q, self.columns = T_q, columns
        self.q = self.l = self.u = self.a_values = self.last = None

    # ------------------------------------------------------------------ building
    @classmethod
    def build(cls, mpc: MPCProblem) -> "DirectOSQP | None":
        """The direct path of ``mpc`` after its first solve, or None where it cannot be."""
        import scipy.sparse as sp

        try:
            data, chain, inverse_data = mpc.problem.get_problem_data(cp.OSQP)
            prog = data["param_prob"]
            prog.reduced_A.cache()
            T_A, index = prog.reduced_A.reduced_mat, prog.reduced_A.problem_data_index
            P_tensor = sp.csc_array(prog.reduced_P.matrix_data)
            constant_col = prog.total_param_size
            if index is None or np.any(P_tensor.nonzero()[1] != constant_col):
                return None                       # the quadratic cost depends on parameters
            cached = mpc.solver_cache.get(chain.solver.name())
            if cached is None:
                return None
            solver, held, results = cached          # held: the data OSQP has now
            theta_slots = []
            for pid, col in prog.param_id_to_col.items():
                if pid in prog.id_to_param:
                    theta_slots.append((prog.id_to_param[pid], col, prog.param_id_to_size[pid]))
            columns = cls._variable_columns(mpc, prog, inverse_data)
            if columns is None:
                return None
            indices, indptr, shape = index
            m, n = shape[0], shape[1] - 1
            n_eq = int(data["dims"].zero)
            # entries of the cone matrix by column (CSC): matrix entries, then the offset b
            col_of = np.repeat(np.arange(shape[1]), np.diff(indptr))
            in_matrix = col_of < n
            order = np.flatnonzero(in_matrix)[np.lexsort((indices[in_matrix],
                                                          col_of[in_matrix]))]  # CSC order
            sorted_rows = indices[order]
            sign = np.where(sorted_rows < n_eq, 1.0, -1.0)
            offset_index = np.flatnonzero(~in_matrix)
            direct = cls(solver, chain.solver.STATUS_MAP, theta_slots, sp.csr_array(T_A),
                         order, sign, (m, n), n_eq, indices[offset_index], offset_index,
                         sp.csr_array(prog.q), columns)
            # OSQP was set up with cvxpy's matrix: the map must give its pattern and, for the
            # current parameters, exactly cvxpy's values and vectors
            q, _, a_values, l, u = direct._data(mpc)
            cvx_A = sp.csc_matrix(sp.vstack([data["A"], data["F"]]))
            indptr_mine = np.concatenate([[0], np.cumsum(np.bincount(col_of[order],
                                                                     minlength=n))])
            cvx_l = np.concatenate([data["b"], np.full(len(data["G"]), -np.inf)])
            cvx_u = np.concatenate([data["b"], data["G"]])
            if not (np.array_equal(indptr_mine, cvx_A.indptr)
                    and np.array_equal(sorted_rows, cvx_A.indices)
                    and np.array_equal(a_values, cvx_A.data) and np.array_equal(q, data["q"])
                    and np.array_equal(l, cvx_l) and np.array_equal(u, cvx_u)):
                return None
            direct.q, direct.l, direct.u = (np.asarray(held[k], float) for k in ("q", "l", "u"))
            direct.a_values = np.asarray(held["Ax"].data, float)
            direct.last = results
            return direct
        except (AttributeError, KeyError, TypeError, ValueError, IndexError):
            return None       # a cvxpy whose internals differ: its own path is still right

    @staticmethod
    def _variable_columns(mpc, prog, inverse_data):
        """``[(variable, first column, size, moved)]`` of OSQP's ``x``; None if one was
        transformed beyond a renaming (cvxpy's nonneg attribute moves a variable to a new one,
        whose value cvxpy then projects onto the attribute's set: ``moved``)."""
        renamed = {}
        for item in inverse_data:
            if isinstance(item, tuple) and len(item) == 3 and isinstance(item[0], dict):
                renamed.update({vid: var.id for vid, var in item[0].items()})
        columns = []
        for variable in mpc.variables or mpc.problem.variables():
            vid, moved = variable.id, False
            if vid not in prog.var_id_to_col:
                attributes = {k for k, v in variable.attributes.items() if v}
                if vid not in renamed or attributes - {"nonneg", "nonpos"}:
                    return None
                vid, moved = renamed[vid], True
                if vid not in prog.var_id_to_col:
                    return None
            columns.append((variable, prog.var_id_to_col[vid], variable.size, moved))
        return columns

    # ------------------------------------------------------------------ solving
    def _data(self, mpc):
        """OSQP's ``q``, cvxpy's objective offset ``d``, the matrix values and ``l``, ``u``
        for the parameters' current values."""
        theta = np.zeros(self.T_A.shape[1])
        theta[-1] = 1.0                               # cvxpy's constant column
        for param, col, size in self.theta_slots:
            theta[col:col + size] = np.asarray(param.value, float).flatten(order="F")
        flat = self.T_A @ theta
        a_values = self.sign * flat[self.order]
        qd = self.T_q @ theta
        q, d = qd[:self.n], float(qd[self.n])
        # cone form A x + b ∈ {0}ⁿᵉ × ℝ₊ᵐ⁻ⁿᵉ: equalities A x = -b, inequalities -A x ≤ b
        bg = np.zeros(self.m)
        bg[self.offset_rows] = flat[self.offset_index]
        l = np.concatenate([-bg[:self.n_eq], np.full(self.m - self.n_eq, -np.inf)])
        u = np.concatenate([-bg[:self.n_eq], bg[self.n_eq:]])
        return q, d, a_values, l, u

    def solve(self, mpc: MPCProblem, options: dict) -> QPSolution:
        """One warm solve: new data into OSQP, solve, the variables' values set."""
        q, d, a_values, l, u = self._data(mpc)
        changes = {}
        if not np.array_equal(q, self.q):
            changes["q"] = q
        if not np.array_equal(l, self.l):
            changes["l"] = l
        if not np.array_equal(u, self.u):
            changes["u"] = u
        refactor = not np.array_equal(a_values, self.a_values)
        if refactor:
            changes["Ax"] = a_values
        try:
            if changes:
                self.solver.update(**changes)
            if self.status_map.get(self.last.info.status_val) == cp.OPTIMAL:
                self.solver.warm_start(self.last.x, self.last.y)
            settings = dict(options)
            settings.setdefault("polishing", refactor)
            self.solver.update_settings(verbose=False, **settings)
            results = self.solver.solve(raise_error=False)
        except Exception as exc:          # OSQP's own errors, as cvxpy reports them
            return QPSolution(f"solver_error: {exc}")
        self.q, self.l, self.u, self.a_values, self.last = q, l, u, a_values, results
        status = self.status_map.get(results.info.status_val, cp.SOLVER_ERROR)
        if status in cvxpy_settings.ERROR:
            return QPSolution(f"solver_error: Solver 'OSQP' failed (status {status!r})")
        present = status in cvxpy_settings.SOLUTION_PRESENT
        for variable, col, size, moved in self.columns:
            value = results.x[col:col + size].reshape(variable.shape, order="F")
            variable.save_value((variable.project(value) if moved else value)
                                if present else None)
        cost = float(results.info.obj_val) + d if present else float("nan")
        return QPSolution(str(status), cost, float(results.info.run_time),
                          int(results.info.iter))
