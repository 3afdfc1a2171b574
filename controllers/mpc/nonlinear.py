"""Nonlinear economic MPC on the plant's exact model with perfect forecasts: the oracle.

:class:`NonlinearMPCController` (registry name ``"nonlinear-mpc"``) is the upper bound of a
comparison: it optimises the plant's own casadi model (``env.model()``, no mismatch), sees the
disturbances of the whole horizon exactly (``info["forecast"]``, the plant's table) and keeps a
copy of the plant's state that the plant's exact model propagates. Nothing a real controller
could do better on the plant's physics, except a longer horizon. It sets ``is_oracle = True``,
so :func:`toolkit.compare` adds regret columns relative to it.

Problem solved at every step (casadi ``nlpsol`` with ipopt, built once at ``reset``)::

    min   Σ_k  P̄_k / P_ref                                    energy (every power output)
        + w_c Σ_k Σ_z (s_kz + w_q s_kz²)                       comfort slack, per unit of band
        + w_m Σ_k Σ_j ((u_kj - u_k-1,j) / Δ_j)²                input moves
        [+ w_d Σ_k Σ_i e_ki]                                   flow-demand shortfall
    s.t.  x_0 = x̂,  x_k+1 = Φ(x_k, u_k, d_k)                   exact model, discretised
          lo + m - s_kz <= ȳ_kz <= hi - m + s_kz,  s_kz >= 0   soft comfort band
          u_low <= u_k <= u_high,  |u_k - u_k-1| <= Δ           hard bounds and rate limits
          (u_-1 = info["previous_action"])
          [min(u_k,flow_i, F_max,i) >= g_ip(d_k, u_k, ȳ_k) - e_ki,  e_ki >= 0]

over ``k = 0 .. N-1`` with ``N = horizon``. ``P̄_k`` is the average over step ``k`` of the
sum of the plant's power observations (``spec.power_observations``; on the data center IT plus
HVAC power, because IT power depends on the inlet temperature); ``ȳ_kz`` is each comfort
temperature as its sensor reports it: the interval average on the data center, the value at
the end of the step on the single zone (``spec.observation_timing``).
``P_ref`` is the total power at the model's nominal point, so the energy term is about 1 per
step; ``w_c`` = 100 (an exact L1 penalty: a violation of 1 K costs 100 × the whole plant's
power for one step, far more than any saving) with a small quadratic part ``w_q`` = 1, and
``w_m`` = 1e-3 per (move / rate limit)². ``m`` (``comfort_margin``, 0.05 of the temperature
unit) keeps the optimum, which lies *on* the band edge, from grazing it by round-off.
The bracketed terms are there only with ``cover_flow_demand=True``: for every pair ``i`` of
the plant's :class:`~plants.spec.FlowDemand` (``spec.flow_demand_model``; on the data center
each zone's supply air and its servers' air demand) and every affine piece ``p`` of its
demand ``g_ip = c0 + c_load·d[load] + c_setpoint·u[setpoint] + c_temp·ȳ[temperature]``, the
flow delivered (the request capped at the fan's maximum ``F_max,i``) covers it up to a
shortfall ``e_ki`` (kg/s, one per pair and step, priced ``w_d`` = ``demand_slack_weight``,
default 100 per kg/s per step in units of ``P_ref``); ``min(a, b) >= g`` is the two
inequalities ``a >= g`` and ``b >= g``. The zone temperature ``ȳ`` has the comfort band's
timing. Without it (the default) the plan may starve the servers of air: their fans' demand
is no part of the model's physics. With it, flow requests are also kept at most 5 % above
each fan's maximum (``F_max,i``): more delivers nothing on the plant, and on the data center
the near-flat model beyond the cap, where a demand above ``F_max,i`` pushes the requests,
stalls ipopt (its HVAC power switches the chilled-water plant on and off by round-off where
the economizer meets the set point): 17 of 96 steps fell back on a day in SF without the cap,
none with it.
``output_limits`` adds soft limits on other outputs the same way (the plants have no
physical limit on, e.g., the single zone's supply air, which the unconstrained oracle drives
below freezing to save fan power: ``{"T2": (45.0, None)}`` keeps it where a chilled-water
coil can take it). No
terminal cost: on the data center the cheapest operation (coldest inlet air the band allows)
is the same at every step, so the end of the horizon hardly matters: two days in SF cost
4091.26, 4091.24, 4091.20 and 4091.18 kWh with horizons of 8, 12, 24 and 48 steps.

Discretisation of ``dx/dt = f(x, u, d)`` (``u`` and ``d`` held over each step, as the plants
do), chosen by ``scheme``:

- ``"rk4"``: multiple shooting, the state at every step a decision variable, ``substeps``
  classical Runge-Kutta steps inside each step. Interval averages of outputs that read a
  state directly (the zone temperatures) are the RK4 quadrature of the state (fourth order,
  the stages of the augmented system ``ż = x``); the other outputs (powers) are averaged with
  the trapezoid rule on the sub-step grid, so ``h`` is evaluated once per sub-step rather than
  four times. Used for the data center: with the calibrated zone air capacity (×9) the
  fastest mode is about 16 min, ``ρT`` ≈ 1 and 2 sub-steps of 7.5 min predict one step of the
  exact plant to 2e-4 K (the nominal air capacity would give ``ρT`` ≈ 9 and 18 sub-steps).
- ``"collocation"``: direct collocation with Radau IIA polynomials of ``degree`` 3 on
  ``substeps`` intervals per step (L-stable, order 5), averages by the Radau quadrature. Used
  for the single zone, whose coil state ``T2`` has a millisecond time constant inside one-minute
  steps: the implicit scheme resolves it as the quasi-static state it physically is, with no
  model change.
- ``"auto"`` (default): the spectral radius ``ρ`` of ``∂f/∂x`` at the nominal state and
  disturbance, over the corners of the input box, gives ``ρT`` per step; RK4 with
  ``ceil(ρT/0.5)`` sub-steps when that is at most 40, else collocation.

State (``state_source``): the oracle may use perfect information, but the protocol hands a
controller observations only, so

- ``"model"`` (default): the controller keeps its own copy of the plant's state, propagated
  every step by the exact model (casadi CVODES on ``f``, tolerances 1e-10) from the action
  actually applied (``info["previous_action"]``) and the disturbance of that step; then the
  measured states are corrected by the sensors: set to them for end-of-step sensors (single
  zone: every state is measured, so the state is exact), shifted by the measured minus the
  predicted interval average for averaging sensors (data center: the unmeasured
  internal-mass temperatures come from the model alone). The first decision starts from the
  first observation, the unmeasured states at rest for the nominal action (exact: the data
  center starts at that equilibrium). ``log["prediction_error"]`` records the largest
  |measured − predicted| of every step: about 1e-7 K with the exact model, i.e. the state is
  the true one.
- ``"observer"`` or ``"kalman"``: the estimators of :mod:`controllers.estimators` (for a model
  with mismatch); their load estimates are ignored, the forecast carries the disturbances.

Warm start: ipopt starts from the last accepted solution shifted by the steps since it was
computed (its last step repeated), primal and dual (``warm_start_init_point``, ``mu_init``
1e-4): about 9 iterations instead of 17 cold. The first solve starts from the model
simulated with the previous action held.

Bad input: when ipopt does not return ``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``
(maximum iterations, restoration failure, infeasibility, a non-finite evaluation) or raises,
or the forecast or state is not finite, the controller applies the previous accepted plan
shifted by the number of steps since it was computed (the previous action once the plan is
used up), limited to the bounds and rate limits; it counts ``fallbacks``, keeps ipopt's
``return_status`` in ``last_status`` (and every step's in ``log["status"]``) and never raises
from ``act``. A comfort band the actuators cannot reach is not a failure: the slack absorbs
it, the step is counted in ``slack_steps`` (first-step slack above 1e-3).

Decision time (``log["solve_ms"]``, and the rollout's ``decision_ms``), 2-core machine, data
center, horizon 24: median 25-35 ms, p95 35-65 ms (about 9 ipopt iterations), the first cold
solve 100-200 ms; the NLP is built in about 1 s at ``reset``. Single zone, horizon 30: median
about 25-40 ms.
"""
from __future__ import annotations

import math
import time

from typing import Mapping

import casadi as ca
import numpy as np

from plants import checks
from plants.actions import feasible_interval

from ..base import BaseController
from ..estimators import make_estimator, typical_scale
from ..linearize import continuous_jacobians, jacobian_function, sensor_outputs
from ..options import option

__all__ = ["NonlinearMPCController", "ACCEPTED_STATUSES", "radau_coefficients"]

#: ipopt return statuses whose solution is applied; anything else triggers the fallback.
ACCEPTED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

_RK4_STEP_RATIO = 0.5       # target ρ·h of one RK4 sub-step (RK4 is stable to 2.78)
_RK4_MAX_SUBSTEPS = 40      # beyond this the model counts as stiff: collocation
_SLACK_REPORT = 1e-3        # first-step slack (typical units) counted in slack_steps
_REQUEST_HEADROOM = 0.05    # cover_flow_demand: flow requests at most this share above max


def radau_coefficients(degree: int):
    """Radau IIA collocation on ``[0, 1]``: points, derivative matrix, end and quadrature weights.

    Parameters
    ----------
    degree : int
        Number of collocation points (polynomial degree), 1 to 9.

    Returns
    -------
    tau : numpy.ndarray
        ``(degree + 1,)``: 0 followed by the Radau points (the last is 1).
    C : numpy.ndarray
        ``(degree + 1, degree)``: ``C[r, j]`` is the derivative of the Lagrange polynomial of
        point ``r`` at collocation point ``j + 1``.
    D : numpy.ndarray
        ``(degree + 1,)``: the polynomial's value at 1 (the end state) per point.
    B : numpy.ndarray
        ``(degree,)``: Radau quadrature weights of the collocation points (exact for
        polynomials of degree ``2·degree - 2``; the initial point is not used, so a fast
        transient at the start of an interval does not bias the averages).
    """
    degree = int(degree)
    if not 1 <= degree <= 9:
        raise ValueError(f"collocation degree must be 1 to 9, got {degree}")
    tau = np.array([0.0] + list(ca.collocation_points(degree, "radau")))
    C = np.zeros((degree + 1, degree))
    D = np.zeros(degree + 1)
    for r in range(degree + 1):
        poly = np.poly1d([1.0])
        for s in range(degree + 1):
            if s != r:
                poly *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
        D[r] = poly(1.0)
        der = np.polyder(poly)
        C[r] = [der(t) for t in tau[1:]]
    B = np.zeros(degree)
    for j in range(degree):
        poly = np.poly1d([1.0])
        for s in range(degree):
            if s != j:
                poly *= np.poly1d([1.0, -tau[1 + s]]) / (tau[1 + j] - tau[1 + s])
        B[j] = np.polyint(poly)(1.0)
    return tau, C, D, B


def _state_read_by(model, output):
    """The state an output reads directly (its ``∂h/∂x`` row a unit vector, no ``u``, ``d``
    dependence), else None."""
    jac = continuous_jacobians(model, model.x0, model.u0, model.d0)
    row = jac.C[output]
    if np.any(jac.D[output]) or np.any(jac.F[output]):
        return None
    hits = np.flatnonzero(row)
    if len(hits) == 1 and row[hits[0]] == 1.0:
        return int(hits[0])
    return None


class NonlinearMPCController(BaseController):
    """Economic nonlinear MPC (casadi + ipopt) on the exact model with perfect forecasts.

    Parameters
    ----------
    horizon : int, optional
        Prediction horizon, steps; default the plant's ``spec.planning_horizon_steps`` (24 on
        the data center: 6 h of 15-min steps; 30 on the single zone: 30 min of one-minute
        steps, twice its zone time constant). ``forecast_steps`` equals it.
    scheme : {"auto", "rk4", "collocation"}, optional
        Discretisation of the model (module docstring); default ``"auto"``.
    substeps : int, optional
        RK4 sub-steps or collocation intervals per control step; default from the model's
        stiffness for RK4, 1 for collocation.
    degree : int, optional
        Radau collocation degree (default 3).
    comfort_weight : float, optional
        ``w_c``: weight of one unit of comfort slack (K or °F) for one step, in units of the
        plant's nominal total power for one step (default 100).
    comfort_quadratic : float, optional
        ``w_q``: quadratic slack weight relative to ``comfort_weight``, per unit² (default 1).
    move_weight : float, optional
        ``w_m``: weight of a move of one rate limit (of one input range where unlimited), same
        units (default 1e-3).
    comfort_margin : float, optional
        Back-off ``m`` from both band edges, temperature unit (default 0.05).
    output_limits : dict, optional
        Further soft limits ``{output name: (low, high)}`` (None: no bound), e.g.
        ``{"T2": (40.0, None)}`` to keep the single zone's supply air above what a
        chilled-water coil can reach; same timing, slack and weight as the comfort band, the
        slack in the output's typical unit (:data:`~controllers.estimators.UNIT_SCALE`), no
        margin.
    state_source : {"model", "observer", "kalman"}, optional
        Where the initial state of every problem comes from (module docstring).
    estimator_options : dict, optional
        Options of the estimator for ``state_source="observer"`` or ``"kalman"``.
    max_iter : int, optional
        ipopt's iteration limit (default 200).
    tol : float, optional
        ipopt's convergence tolerance (default 1e-6).
    cover_flow_demand : bool, optional
        Keep each supply flow at or above the demand the plant declares
        (``spec.flow_demand_model``; the data center's server air) as a soft constraint
        (module docstring; default False). The flow delivered counts, not the flow asked
        for: a fan's maximum bounds it; the requests stay at most 5 % above it. ``reset``
        raises ValueError on a plant without one.
    demand_slack_weight : float, optional
        ``w_d``: weight of a shortfall below that demand, per kg/s (flow unit) of shortfall
        per step, in units of the plant's nominal total power for one step (default 100:
        above any saving a kg/s of air buys).
    warm_start : bool, optional
        Start ipopt from the shifted previous solution (default True).
    ipopt_options : dict, optional
        Further ipopt options (names without the ``ipopt.`` prefix), e.g.
        ``{"linear_solver": "ma27"}``.

    Attributes
    ----------
    fallbacks : int
        Steps where the solution was not usable and the fallback plan was applied.
    slack_steps : int
        Steps whose applied plan needed comfort slack at its first step (band unreachable).
    fallback_counts : dict
        The same counts by kind, as :func:`toolkit.compare` reports them
        (``fallback_<kind>_steps``, the linear MPC's kinds): ``"slack"`` (``slack_steps``),
        ``"plan"`` (the shifted last plan played) and ``"hold"`` (no plan left: the previous
        action held); ``"plan"`` and ``"hold"`` add up to ``fallbacks``.
    last_status : str
        ipopt's ``return_status`` of the last solve (or ``"exception: ..."``, ``"bad state"``,
        ``"bad forecast"``).
    plan : numpy.ndarray
        ``(horizon, nu)``: the last accepted input plan, action units.
    predicted_states : numpy.ndarray
        ``(horizon + 1, nx)``: its predicted state trajectory, model state units.
    scheme_, substeps_, horizon_ : str, int, int
        The discretisation and horizon in use (after ``reset``).
    stiffness : float
        ``ρT``: spectral radius of ``∂f/∂x`` times the step (what ``"auto"`` decided on).
    soft_outputs : tuple of str
        Outputs under soft limits: the comfort temperatures, then ``output_limits``.
    reference_power : float
        ``P_ref``, W.
    log : dict of list
        Per ``act``: ``"status"``, ``"iterations"``, ``"solve_ms"``, ``"fallback"`` (bool),
        ``"x_hat"``, ``"slack"`` (largest first-step slack), ``"prediction_error"`` (largest
        |measured − predicted| of the measured states, NaN on the first step and for the
        estimators).
    """

    name = "nonlinear-mpc"
    needs_model = True
    is_oracle = True
    horizon: int | None = option(None, checks.count)
    scheme: str = option("auto", checks.one_of("auto", "rk4", "collocation"))
    substeps: int | None = option(None, checks.count)
    degree: int = option(3, checks.count)
    comfort_weight: float = option(100.0, checks.number)
    comfort_quadratic: float = option(1.0, checks.number)
    move_weight: float = option(1e-3, checks.number)
    comfort_margin: float = option(0.05, checks.number)
    state_source: str = option("model", checks.one_of("model", "observer", "kalman"))
    estimator_options: dict | None = None
    output_limits: Mapping[str, tuple] | None = None
    max_iter: int = option(200, checks.count, minimum=0)
    tol: float = option(1e-6, checks.number, strict=True)
    warm_start: bool = True
    ipopt_options: dict | None = None
    cover_flow_demand: bool = False
    demand_slack_weight: float = option(100.0, checks.number)

    def __post_init__(self):
        super().__post_init__()
        name = self.name
        if self.degree > 9:
            raise ValueError(f"controller {name!r}: degree must be an integer 1 to 9, "
                             f"got {self.degree!r}")
        if self.estimator_options and self.state_source == "model":
            raise ValueError(f"controller {name!r}: estimator_options need state_source "
                             "'observer' or 'kalman'")
        if self.ipopt_options is not None and not isinstance(self.ipopt_options, dict):
            raise TypeError(f"controller {name!r}: ipopt_options must be a dict")
        self.forecast_steps = int(self.horizon) if self.horizon is not None else 0
        self.fallbacks = 0
        self.slack_steps = 0
        self._held_steps = 0
        self.last_status = None

    @property
    def fallback_counts(self) -> dict:
        """``{"slack", "plan", "hold": steps}`` since :meth:`reset` (see the class's
        attributes)."""
        return {"slack": self.slack_steps, "plan": self.fallbacks - self._held_steps,
                "hold": self._held_steps}

    # ------------------------------------------------------------------------ design
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        name = self.name
        if not spec.comfort_band:
            raise ValueError(f"controller {name!r}: plant {spec.name!r} has no comfort band")
        if not spec.power_observations:
            raise ValueError(f"controller {name!r}: plant {spec.name!r} has no power "
                             "observations to minimise")
        if self.cover_flow_demand and spec.flow_demand_model is None:
            raise ValueError(f"controller {name!r}: cover_flow_demand=True, but plant "
                             f"{spec.name!r} declares no flow demand (spec.flow_demand_model)")
        outputs = list(model.output_names)
        missing = [o for o in list(spec.comfort_band) + list(spec.power_observations)
                   if o not in outputs]
        if missing:
            raise ValueError(f"controller {name!r}: the model of plant {spec.name!r} has no "
                             f"outputs {missing}")
        self.horizon_ = int(self.horizon if self.horizon is not None
                            else spec.planning_horizon_steps)
        self.forecast_steps = self.horizon_
        self.timing = spec.observation_timing
        self._power_out = [outputs.index(o) for o in spec.power_observations]
        # Soft output constraints: the comfort band (with the margin), then output_limits.
        limits = self._output_limits(spec, outputs)
        soft = [(o, lo + self.comfort_margin, hi - self.comfort_margin)
                for o, (lo, hi) in spec.comfort_band.items()] + limits
        self.soft_outputs = tuple(o for o, _, _ in soft)
        self._soft_out = [outputs.index(o) for o in self.soft_outputs]
        self._soft_state = [_state_read_by(model, o) for o in self._soft_out]
        self._soft_lo = np.array([lo for _, lo, _ in soft], float)
        self._soft_hi = np.array([hi for _, _, hi in soft], float)
        self._soft_scale = typical_scale([spec.observation_units[spec.obs_index(o)]
                                          if o in spec.observation_names else ""
                                          for o in self.soft_outputs])
        self._demand = self._demand_setup(spec, model, outputs)
        self._T = float(spec.control_interval) / float(model.time_unit)
        self._x_scale = typical_scale(model.state_units)
        width = spec.high - spec.low
        self._u_scale = np.where(np.isfinite(width), width, np.maximum(np.abs(model.u0), 1.0))
        dmax = spec.max_change
        self._limited = np.flatnonzero(np.isfinite(dmax))
        self._move_scale = np.where(np.isfinite(dmax), dmax, self._u_scale)
        y0 = model.output(model.x0, model.u0, model.d0)
        self.reference_power = float(max(abs(np.sum(y0[self._power_out])), 1.0))
        self.scheme_, self.substeps_ = self._choose_scheme(spec, model)
        self._build(spec, model)
        self._build_simulator(model)
        self._x = None
        self._d_prev = None
        self._predicted_end = None
        self._estimator = None
        if self.state_source != "model":
            self._estimator = make_estimator(self.state_source,
                                             **dict(self.estimator_options or {}))
            self._estimator.reset(spec, model, timing=self.timing)
        self._sensors = list(sensor_outputs(model))
        self._measured = list(model.measured_states)
        self.fallbacks = 0
        self.slack_steps = 0
        self._held_steps = 0
        self.last_status = None
        self.plan = None
        self.predicted_states = None
        self._plan_age = 0
        self._warm = None
        self.log = {"status": [], "iterations": [], "solve_ms": [], "fallback": [],
                    "x_hat": [], "slack": [], "prediction_error": []}

    def _demand_setup(self, spec, model, outputs):
        """The flow-demand pairs as indices (``cover_flow_demand``), or None."""
        if not self.cover_flow_demand:
            return None
        demand = spec.flow_demand_model
        missing = [t for t in demand.temperatures if t not in outputs]
        if missing:
            raise ValueError(f"controller {self.name!r}: cover_flow_demand needs the "
                             f"temperatures {missing} among the model's outputs {outputs}")
        out = [outputs.index(t) for t in demand.temperatures]
        flows = [spec.action_index(n) for n in demand.flows]
        # Requests far above a fan's maximum deliver nothing more (EnergyPlus caps them hard,
        # the embedded plant's smoothed cap within 0.01 kg/s at 5 % above), but their
        # near-flat model region stalls ipopt once the demand pushes the flows there.
        cap = np.full(spec.n_act, np.inf)
        cap[flows] = [(1.0 + _REQUEST_HEADROOM) * m for m in demand.max_flow]
        return {"model": demand, "flows": flows, "cap": cap,
                "setpoints": [spec.action_index(n) for n in demand.setpoints],
                "out": out, "state": [_state_read_by(model, o) for o in out],
                "load": [int(i) for i in demand.load_index]}

    def _output_limits(self, spec, outputs):
        """``output_limits`` as ``[(name, low, high)]`` (None → ∓inf), checked."""
        limits = self.output_limits or {}
        if not hasattr(limits, "items"):
            raise TypeError(f"controller {self.name!r}: output_limits must map output names "
                            "to (low, high)")
        out = []
        for o, bounds in limits.items():
            if o not in outputs:
                raise ValueError(f"controller {self.name!r}: output_limits names {o!r}, not an "
                                 f"output of the model; outputs are {outputs}")
            if o in spec.comfort_band:
                raise ValueError(f"controller {self.name!r}: {o!r} already has the comfort "
                                 "band; output_limits are for other outputs")
            try:
                lo, hi = (-np.inf if bounds[0] is None else float(bounds[0]),
                          np.inf if bounds[1] is None else float(bounds[1]))
            except (TypeError, ValueError, IndexError):
                raise ValueError(f"controller {self.name!r}: output_limits[{o!r}] must be "
                                 f"(low, high) with None for no bound, got {bounds!r}") from None
            if np.isnan(lo) or np.isnan(hi) or not lo < hi:
                raise ValueError(f"controller {self.name!r}: output_limits[{o!r}] needs "
                                 f"low < high, got {bounds!r}")
            out.append((o, lo, hi))
        return out

    def _choose_scheme(self, spec, model):
        """``(scheme, substeps)`` from the options and the model's stiffness."""
        jac = jacobian_function(model)
        lo, hi = spec.low, spec.high
        corners = [np.where([(c >> j) & 1 for j in range(model.nu)], hi, lo)
                   for c in range(2 ** min(model.nu, 8))]
        rho = 0.0
        for u in [np.asarray(model.u0, float)] + corners:
            A = np.asarray(jac(model.x0, u, model.d0)[1], float)
            rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(A)))))
        self.stiffness = rho * self._T          # spectral radius × step, dimensionless
        rk4_substeps = max(1, math.ceil(self.stiffness / _RK4_STEP_RATIO))
        scheme = self.scheme
        if scheme == "auto":
            scheme = "rk4" if rk4_substeps <= _RK4_MAX_SUBSTEPS else "collocation"
        if self.substeps is not None:
            return scheme, int(self.substeps)
        return scheme, (rk4_substeps if scheme == "rk4" else 1)

    def _build(self, spec, model):
        """The NLP, with decision variables blocked per step (for shifting warm starts)."""
        nx, nu, nd = model.nx, model.nu, model.nd
        nc, N, M = len(self._soft_out), self.horizon_, self.substeps_
        demand = self._demand
        ne = 0 if demand is None else len(demand["flows"])     # shortfall slacks per step
        xs, us = ca.DM(self._x_scale), ca.DM(self._u_scale)
        h = self._T / M
        f, hfun = model.f, model.h
        colloc = self.scheme_ == "collocation"
        if colloc:
            _, Cc, Dc, Bc = radau_coefficients(self.degree)
            nk = M * self.degree * nx
        else:
            nk = 0
        # Parameters: initial state (scaled), previous action (scaled), forecast.
        p_x0 = ca.SX.sym("x0", nx)
        p_u = ca.SX.sym("u_prev", nu)
        p_d = ca.SX.sym("d", nd, N)
        blocks, g_blocks = [], []
        J = 0
        sscale = ca.DM(self._soft_scale)
        x_prev, u_prev = p_x0 * xs, p_u * us
        wc, wq, wm = self.comfort_weight, self.comfort_quadratic, self.move_weight
        wd = float(self.demand_slack_weight)
        mscale = ca.DM(self._move_scale)
        for k in range(N):
            U_t = ca.SX.sym(f"U{k}", nu)
            S = ca.SX.sym(f"S{k}", nc)
            E = ca.SX.sym(f"E{k}", ne)
            K_t = ca.SX.sym(f"K{k}", nk)
            X_t = ca.SX.sym(f"X{k + 1}", nx)
            U, X = U_t * us, X_t * xs
            d = p_d[:, k]
            if colloc:
                dyn, x_end, y_avg, x_avg = self._collocation(f, hfun, x_prev, U, d, K_t, xs,
                                                             h, M, Cc, Dc, Bc)
            else:
                dyn, (x_end, y_avg, x_avg) = [], self._rk4(f, hfun, x_prev, U, d, h, M)
            dyn = ca.vertcat(*dyn, (x_end - X) / xs)
            y_end = hfun(X, U, d) if self.timing != "average" else None

            def read(outs, states):
                # The sensors' timing: interval averages or end-of-step values.
                if y_end is not None:
                    return y_end[outs]
                return ca.vertcat(*[y_avg[o] if i is None else x_avg[i]
                                    for o, i in zip(outs, states)])

            y_soft = read(self._soft_out, self._soft_state)
            power = ca.sum1(y_avg[self._power_out])
            move = (U - u_prev) / mscale
            J += power / self.reference_power
            J += wc * ca.sum1(S + wq * S ** 2) + wm * ca.sumsqr(move)
            g_k = [dyn, y_soft + sscale * S, y_soft - sscale * S,
                   move[self._limited.tolist()]]
            if ne:
                J += wd * ca.sum1(E)
                g_k.append(self._demand_rows(demand, U, d, read(demand["out"],
                                                                demand["state"]), E))
            g_blocks.append(ca.vertcat(*g_k))
            blocks.append(ca.vertcat(U_t, S, E, K_t, X_t))
            x_prev, u_prev = X, U
        w = ca.vertcat(*blocks)
        g = ca.vertcat(*g_blocks)
        p = ca.vertcat(p_x0, p_u, ca.vec(p_d))
        self._block = nu + nc + ne + nk + nx
        self._gblock = g_blocks[0].numel()
        self._offsets = {"U": 0, "S": nu, "E": nu + nc, "K": nu + nc + ne,
                         "X": nu + nc + ne + nk}
        # Bounds, per block.
        inf = np.inf
        u_high = spec.high if demand is None else np.minimum(spec.high, demand["cap"])
        lbw = np.concatenate([spec.low / self._u_scale, np.zeros(nc + ne), np.full(nk, -inf),
                              np.full(nx, -inf)])
        ubw = np.concatenate([u_high / self._u_scale, np.full(nc + ne + nk + nx, inf)])
        ndyn = nk + nx
        nl = len(self._limited)
        nr = self._gblock - (ndyn + 2 * nc + nl)     # flow-demand rows (0 without)
        lim = np.ones(nl)       # moves are scaled by the rate limits: |move| <= 1
        lbg = np.concatenate([np.zeros(ndyn), self._soft_lo, np.full(nc, -inf), -lim,
                              np.zeros(nr)])
        ubg = np.concatenate([np.zeros(ndyn), np.full(nc, inf), self._soft_hi, lim,
                              np.full(nr, inf)])
        self._lbw, self._ubw = np.tile(lbw, N), np.tile(ubw, N)
        self._lbg, self._ubg = np.tile(lbg, N), np.tile(ubg, N)
        opts = {"print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": int(self.max_iter),
                          "tol": float(self.tol), "acceptable_tol": 1e-4,
                          "acceptable_iter": 5}}
        if self.warm_start:
            opts["ipopt"].update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                                  "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-4})
        opts["ipopt"].update(dict(self.ipopt_options or {}))
        self._solver = ca.nlpsol("nonlinear_mpc", "ipopt", {"x": w, "p": p, "f": J, "g": g},
                                 opts)
        # Numeric one-step map for the initial guess: (x, u, d) -> x_end (unscaled).
        xa, ua, da = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", nd)
        if colloc:
            self._guess_step = None         # collocation guesses hold the state
        else:
            self._guess_step = ca.Function("guess", [xa, ua, da],
                                           [self._rk4(f, hfun, xa, ua, da, h, M)[0]])

    def _demand_rows(self, demand, U, d, temperature, E):
        """Constraint rows ``>= 0`` of one step: per pair and piece ``flow - need + e`` and
        ``max_flow - need + e``, divided by the flow's input scale."""
        model, rows = demand["model"], []
        for i, (f, t, l) in enumerate(zip(demand["flows"], demand["setpoints"],
                                          demand["load"])):
            scale = float(self._u_scale[f])
            for c0, c_load, c_set, c_temp in model.pieces[i]:
                need = c0 + c_load * d[l] + c_set * U[t] + c_temp * temperature[i]
                rows += [(U[f] - need + E[i]) / scale,
                         (model.max_flow[i] - need + E[i]) / scale]
        return ca.vertcat(*rows)

    @staticmethod
    def _rk4(f, hfun, x, u, d, h, M):
        """End state and interval-average outputs after ``M`` RK4 sub-steps of length ``h``."""
        # Outputs: their RK4 stage quadrature (exact for outputs linear in the state, like
        # the zone temperatures) would evaluate h four times per sub-step; instead h is
        # evaluated on the sub-step grid and averaged with the trapezoid rule, while the
        # outputs that are states get the stage quadrature of the states themselves.
        y_start = hfun(x, u, d)
        q = 0.5 * y_start
        qx = 0
        for m in range(M):
            k1 = f(x, u, d)
            x2 = x + 0.5 * h * k1
            k2 = f(x2, u, d)
            x3 = x + 0.5 * h * k2
            k3 = f(x3, u, d)
            x4 = x + h * k3
            k4 = f(x4, u, d)
            qx = qx + (x + 2 * x2 + 2 * x3 + x4) / 6.0
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = q + (0.5 if m == M - 1 else 1.0) * hfun(x, u, d)
        return x, q / M, qx / M

    def _collocation(self, f, hfun, x, u, d, K_t, xs, h, M, C, D, B):
        """Radau collocation equations (scaled), end state and interval-average outputs."""
        nx, deg = x.numel(), self.degree
        res, q, qx = [], 0, 0
        start = x
        for m in range(M):
            pts = [start] + [K_t[(m * deg + j) * nx:(m * deg + j + 1) * nx] * xs
                             for j in range(deg)]
            for j in range(deg):
                slope = sum(C[r, j] * pts[r] for r in range(deg + 1))
                res.append((h * f(pts[j + 1], u, d) - slope) / xs)
                q = q + B[j] * hfun(pts[j + 1], u, d)
                qx = qx + B[j] * pts[j + 1]
            start = sum(D[r] * pts[r] for r in range(deg + 1))
        return res, start, q / M, qx / M

    def _build_simulator(self, model):
        """CVODES on the exact model over one step, with ``h`` as quadrature (averages)."""
        x, u, d = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
        dae = {"x": x, "p": ca.vertcat(u, d), "ode": model.f(x, u, d),
               "quad": model.h(x, u, d)}
        opts = {"reltol": 1e-10, "abstol": 1e-10, "max_num_steps": 100000,
                "disable_internal_warnings": True}
        self._simulator = ca.integrator("nonlinear_mpc_sim", "cvodes", dae, 0.0, self._T, opts)

    # ------------------------------------------------------------------------- state
    def simulate_step(self, x, u, d):
        """The exact model over one step: ``(x_end, average outputs)``, model units."""
        res = self._simulator(x0=x, p=np.concatenate([u, d]))
        return (np.asarray(res["xf"], float).ravel(),
                np.asarray(res["qf"], float).ravel() / self._T)

    def _initial_state(self, obs, u, d):
        """Measured states from ``obs``; the others at rest for ``u``, ``d`` (Newton)."""
        model = self.model
        x = np.asarray(model.x0, float).copy()
        x[self._measured] = obs[self._sensors]
        free = [i for i in range(model.nx) if i not in self._measured]
        if free:
            jac = jacobian_function(model)
            for _ in range(20):
                f0, A = (np.asarray(v, float) for v in jac(x, u, d)[:2])
                f0 = f0.ravel()[free]
                if np.max(np.abs(f0)) < 1e-12:
                    break
                try:
                    x[free] -= np.linalg.solve(A[np.ix_(free, free)], f0)
                except np.linalg.LinAlgError:
                    break
        return x

    def _state(self, obs, info, u_prev):
        """Estimate of the current state and the largest prediction error (NaN if none)."""
        d_now = np.asarray(info.get("disturbance", self.model.d0), float)
        first = self._d_prev is None
        error = float("nan")
        finite_obs = bool(np.all(np.isfinite(obs)))
        if self._estimator is not None:
            if first:
                x, _ = self._estimator.initialize(obs, u_prev, d_now)
            else:
                x, _ = self._estimator.update(obs, u_prev, self._d_prev)
        elif first:
            x = self._initial_state(obs, u_prev, d_now)
        else:
            if self.timing == "end" and len(self._measured) == self.model.nx:
                x = self._x.copy()          # every state is measured: no prediction needed
                predicted = None
                if finite_obs and self._predicted_end is not None:
                    error = float(np.max(np.abs(obs[self._sensors] - self._predicted_end)))
            else:
                x, avg = self.simulate_step(self._x, u_prev, self._d_prev)
                predicted = avg if self.timing == "average" else self.model.output(
                    x, u_prev, self._d_prev)
            if finite_obs:
                if predicted is not None:
                    miss = obs[self._sensors] - predicted[self._sensors]
                    error = float(np.max(np.abs(miss)))
                    x[self._measured] += miss
                else:
                    x[self._measured] = obs[self._sensors]
        self._d_prev = d_now
        self._x = np.asarray(x, float)
        return self._x.copy(), error

    # -------------------------------------------------------------------------- law
    def _forecast(self, info):
        N, nd = self.horizon_, self.model.nd
        fc = info.get("forecast")
        if fc is None:
            d = np.asarray(info.get("disturbance", self.model.d0), float)
            return np.tile(d, (N, 1))
        fc = np.asarray(fc, float)
        if fc.ndim != 2 or fc.shape[1] != nd or len(fc) == 0:
            raise ValueError(f"forecast must have shape ({N}, {nd}), got {fc.shape}")
        if len(fc) < N:
            fc = np.vstack([fc, np.tile(fc[-1], (N - len(fc), 1))])
        return fc[:N]

    def _initial_guess(self, x0, u_prev, fc):
        """Blocks for the first solve: the previous action held, the model simulated."""
        N = self.horizon_
        o = self._offsets
        w = np.zeros((N, self._block))
        x = x0.copy()
        u = np.clip(u_prev, self.spec.low, self.spec.high)
        for k in range(N):
            if self._guess_step is not None:
                x_next = np.asarray(self._guess_step(x, u, fc[k]), float).ravel()
                if not np.all(np.isfinite(x_next)):
                    x_next = x
            else:
                x_next = x
            w[k, o["U"]:o["S"]] = u / self._u_scale
            if self._demand is not None:
                w[k, o["E"]:o["K"]] = self._shortfall(u, x, fc[k])
            nk = o["X"] - o["K"]
            if nk:
                w[k, o["K"]:o["X"]] = np.tile(x_next / self._x_scale, nk // len(x))
            w[k, o["X"]:] = x_next / self._x_scale
            x = x_next
        return w.ravel(), None, None

    def _upper(self, u_prev):
        """Upper bounds of the decision variables for this solve: with the request cap of
        ``cover_flow_demand``, a previous action above it descends at the rate limit (the
        rate limits would make the cap infeasible otherwise)."""
        demand = self._demand
        if demand is None:
            return self._ubw
        over = np.flatnonzero(u_prev > demand["cap"])
        if not len(over):
            return self._ubw
        ub = self._ubw.reshape(self.horizon_, self._block).copy()
        steps = np.arange(1, self.horizon_ + 1)[:, None]
        bound = np.minimum(self.spec.high[over], np.maximum(
            demand["cap"][over], u_prev[over] - steps * self.spec.max_change[over]))
        ub[:, over] = bound / self._u_scale[over]
        return ub.ravel()

    def _shortfall(self, u, x, d):
        """Shortfall of each flow-demand pair for action ``u`` at state ``x`` (the guess)."""
        demand = self._demand
        y = np.asarray(self.model.output(x, u, d), float).ravel()
        short = demand["model"].shortfall(u[demand["flows"]], u[demand["setpoints"]],
                                          y[demand["out"]], np.asarray(d)[demand["load"]])
        return np.where(np.isfinite(short), short, 0.0)

    def _shifted(self):
        """The last accepted solution (primal, bound and constraint multipliers) shifted by
        the steps since it was computed, its last step repeated."""
        w, lam_x, lam_g = self._warm
        n = min(self._plan_age + 1, self.horizon_ - 1)

        def shift(v, size):
            rows = v.reshape(self.horizon_, size)
            return np.vstack([rows[n:]] + [rows[-1:]] * n).ravel()

        return (shift(w, self._block), shift(lam_x, self._block),
                shift(lam_g, self._gblock))

    def act(self, obs, info):
        spec = self.spec
        obs = np.asarray(obs, dtype=float)
        u_prev = np.asarray(info.get("previous_action", spec.nominal_action), float)
        u_prev = np.where(np.isfinite(u_prev), u_prev, spec.nominal_action)
        u_prev = np.clip(u_prev, spec.low, spec.high)
        t0 = time.perf_counter()
        status, iterations, slack, solution = None, 0, float("nan"), None
        x_hat = np.full(self.model.nx, np.nan)
        error = float("nan")
        try:
            x_hat, error = self._state(obs, info, u_prev)
            if not np.all(np.isfinite(x_hat)):
                status = "bad state"
            fc = self._forecast(info)
            if status is None and not np.all(np.isfinite(fc)):
                status = "bad forecast"
            if status is None:
                solution, status, iterations = self._solve(x_hat, u_prev, fc)
        except Exception as exc:            # never crash the rollout: fall back instead
            status = f"exception: {type(exc).__name__}: {exc}"
            solution = None
        solve_ms = (time.perf_counter() - t0) * 1e3
        self.last_status = status
        if solution is not None:
            plan, states, slack = solution
            self.plan, self.predicted_states, self._plan_age = plan, states, 0
            if slack > _SLACK_REPORT:
                self.slack_steps += 1
            proposal = plan[0]
            fallback = False
        else:
            self.fallbacks += 1
            fallback = True
            self._plan_age += 1
            if self.plan is not None and self._plan_age < len(self.plan):
                proposal = self.plan[self._plan_age]
            else:
                proposal = u_prev
                self._held_steps += 1
        lo, hi = feasible_interval(spec, u_prev)
        action = np.clip(np.where(np.isfinite(proposal), proposal, u_prev), lo, hi)
        if self.timing == "end" and self._x is not None and not fallback:
            self._predicted_end = states[1][self._measured]
        elif self.timing == "end" and self._x is not None:
            # Predicted end state for the diagnostic, from the action actually chosen.
            try:
                self._predicted_end = self.simulate_step(self._x, action,
                                                         self._d_prev)[0][self._measured]
            except Exception:
                self._predicted_end = np.full(len(self._measured), np.nan)
        log = self.log
        log["status"].append(status)
        log["iterations"].append(iterations)
        log["solve_ms"].append(solve_ms)
        log["fallback"].append(fallback)
        log["x_hat"].append(x_hat)
        log["slack"].append(slack)
        log["prediction_error"].append(error)
        return action

    def _solve(self, x_hat, u_prev, fc):
        """One ipopt solve; ``(solution or None, status, iterations)``."""
        p = np.concatenate([x_hat / self._x_scale, u_prev / self._u_scale, fc.ravel()])
        if self._warm is not None and self.warm_start:
            w0, lam_x0, lam_g0 = self._shifted()
        elif self._warm is not None:
            w0, lam_x0, lam_g0 = self._shifted()[0], None, None
        else:
            w0, lam_x0, lam_g0 = self._initial_guess(x_hat, u_prev, fc)
        args = dict(x0=w0, p=p, lbx=self._lbw, ubx=self._upper(u_prev), lbg=self._lbg,
                    ubg=self._ubg)
        if lam_x0 is not None:
            args.update(lam_x0=lam_x0, lam_g0=lam_g0)
        res = self._solver(**args)
        stats = self._solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", 0))
        w = np.asarray(res["x"], float).ravel()
        if status not in ACCEPTED_STATUSES or not np.all(np.isfinite(w)):
            return None, status, iterations
        self._warm = (w, np.asarray(res["lam_x"], float).ravel(),
                      np.asarray(res["lam_g"], float).ravel())
        rows = w.reshape(self.horizon_, self._block)
        o = self._offsets
        plan = rows[:, o["U"]:o["S"]] * self._u_scale
        states = np.vstack([x_hat, rows[:, o["X"]:] * self._x_scale])
        slack = float(np.max(rows[0, o["S"]:o["E"]])) if o["E"] > o["S"] else 0.0
        return (plan, states, slack), status, iterations

    # ------------------------------------------------------------------- pickling
    def __getstate__(self):
        """Copies (``compare`` deep-copies controller objects) drop the casadi objects;
        ``reset`` rebuilds them."""
        state = dict(self.__dict__)
        for key in ("_solver", "_simulator", "_guess_step", "_estimator"):
            state.pop(key, None)
        return state
