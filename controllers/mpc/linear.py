"""The linear MPC controller: soft comfort band, economic objective, disturbance forecasts.

Every step, with the prediction model ``x⁺ = A x + B u + w_k`` and outputs
``y_k = C x_{k+s} + D u_k + v_k`` (``s = 0`` for sensors that report interval averages and for
ARX models, ``s = 1`` for instantaneous sensors read at the end of the step), the controller
solves over the horizon ``k = 0..N-1`` (``N = horizon``, default 24 steps) ::

    min   Σ_k  energy_weight · P_k / (1 kW)                          economic objective
             + comfort_weight · Σ_c ((y_c,k - target_c) / σ_c)²      comfort tracking
             + slack_weight · Σ_c s_c,k + slack_weight_sq · Σ_c s_c,k²
             + move_weight · Σ_j (Δu_j,k / Δmax_j)²
             + input_weight · Σ_j ((u_j,k - u_ref,j) / range_j)²
    s.t.  low ≤ u_k ≤ high,   |u_k - u_{k-1}| ≤ Δmax   (u_{-1} = info["previous_action"])
          lo_c + m σ_c - σ_c s_c,k ≤ y_c,k ≤ hi_c - m σ_c + σ_c s_c,k,   s ≥ 0

``P_k`` is the sum of the plant's power observations (``P_ite + P_hvac`` on the data center,
``P_fan + P_chw`` on the single zone) through the same linear model: the energy of a
linearised power model. ``σ_c`` is the typical deviation of comfort output ``c`` (1 K, 1 °F,
0.001 lb/lb: :data:`~controllers.estimators.UNIT_SCALE`), so a humidity limit can sit next to a
temperature band; ``m`` is ``comfort_margin``. Comfort outputs with a set point are tracked,
band-only ones are not. ``objective="tracking"`` replaces the first two lines by
``(y_t - r)ᵀ Q (y_t - r) + (u - u_ref)ᵀ R (u - u_ref)`` on the outputs ``track`` (the quadratic
regulator whose unconstrained long-horizon solution is the discrete LQR). The QP is built
once, at reset, by :func:`~controllers.mpc.qp.build_mpc_problem` (cvxpy, DPP: each step only
sets its parameters) and solved by OSQP with warm start.

Defaults and why:

- ``energy_weight`` 0.01 per kW per step and ``comfort_weight`` 0.5 per K² (°F² on the single
  zone) per step: the paper's reward ``exp(-½ (T - T*)²) - 1e-5 P`` expanded near the target.
  On the data center most of the saving costs no comfort: IT power falls with the inlet
  temperature, so the MPC trades a colder supply for less flow at an unchanged zone
  temperature.
- comfort: the spec's band tightened by ``comfort_margin`` = 0.5 typical deviations (0.5 K) on
  each side, soft, with an L1 (10 per K per step) and a quadratic (10 per K² per step) slack
  price: 1 K outside costs as much as 2 MW for a step (the whole data center draws 0.1 MW),
  so the band holds whenever it can, and the QP stays feasible whenever the inputs are.
  Larger prices buy nothing and cost OSQP convergence: at 100 and 1000 a plan with several
  kelvin of slack (the state far outside the band) took over 20 000 iterations.
- ``move_weight`` 0.1 per (Δu/Δmax)²: a small price on moves that makes the economic optimum
  unique (the energy term is linear), the plan smooth and the loop more tolerant of model
  error (on EnergyPlus with an ARX model it narrows the ±1 K cycling seen at 0.01).
- the decision variables are deviations from the operating point scaled by the typical state
  deviation (data standard deviations for ARX) and by each input's range, so OSQP sees a
  well-conditioned problem; OSQP tolerances 1e-4 in those units, no polishing.

Model sources (``model_source``, :mod:`controllers.mpc.models`): an object with the options of
one kind of prediction model, :class:`~controllers.mpc.models.LinearizationSource` (the plant's
model linearised, relinearised every step at the estimate by default, state and loads from an
estimator) or :class:`~controllers.mpc.models.ARXSource` (an ARX model of the observations,
fitted on data or identified online over a warm-up, :mod:`controllers.mpc.identification`;
``needs_model`` is False, so it runs on EnergyPlus, which has no equations), or the name
``"linearization"`` or ``"arx"`` for one with its default options. The default ``"auto"``
linearises the plant's model where the plant has one and identifies an ARX model online where
it has none. With online identification the QP is built, once, at the end of the warm-up. ::

    LinearMPCController(model_source=LinearizationSource(estimator="kalman"))
    LinearMPCController(model_source=ARXSource(data=trajectory))

Both sources add a bias, the one-step prediction error low-passed with ``bias_gain`` and held
over the horizon (offset-free for what the model gets wrong; 0 disables it): an output
disturbance for the linearisation (whose state comes from the estimator), an equation error
for the ARX model (it also enters the predicted output history, as a measured output would).

Bad input. The QP is always feasible (soft comfort, and the previous action satisfies the
input constraints), so an unreachable comfort band gives the *slack solution*: the plan that
leaves the band least. A step whose plan predicts leaving the true band by more than
``slack_tolerance`` typical deviations counts as a fallback of kind ``"slack"`` (logged once
per episode, at INFO level: an expected condition, not a fault). When OSQP returns no
solution (status other than optimal / optimal_inaccurate, or a solver error) the controller
plays the last solved plan shifted by the steps since it was solved (``"plan"``), or holds the
previous action when it has none (``"hold"``), and warns naming the solver status. The counts
are in :attr:`LinearMPCController.fallbacks` and ``fallback_counts`` (in the table of
:func:`toolkit.compare` as ``fallback_slack_steps``, ``fallback_plan_steps`` and
``fallback_hold_steps``), the last status in ``last_status``, and every step's status,
fallback, predicted excursion and solve time in ``log``. An uncontrollable linearisation is an
error at ``reset`` (naming the modes), as an unobservable one is (raised by the estimator).
"""
from __future__ import annotations

import logging
import time
import warnings

from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plants import checks
from plants.actions import feasible_interval

from ..base import BaseController, weight_matrix
from ..estimators import typical_scale
from ..options import option
from .identification import OnlineIdentification
from .models import check_source, resolve_source
from .qp import SOLVED, build_mpc_problem, solve

__all__ = ["LinearMPCController"]

logger = logging.getLogger(__name__)


class LinearMPCController(BaseController):
    """Linear MPC with a soft comfort band, an economic objective and disturbance forecasts.

    Parameters
    ----------
    horizon : int, optional
        Prediction and control horizon, steps (default 24: 6 h on the data center, 24 min on
        the single zone).
    model_source : ModelSource, mapping or {"auto", "linearization", "arx"}, optional
        Where the prediction model comes from, with that source's options
        (:class:`~controllers.mpc.models.LinearizationSource`,
        :class:`~controllers.mpc.models.ARXSource`; a name gives the source with its default
        options, a mapping ``{"kind": "arx", "orders": [2, 3, 2], ...}`` the source with those:
        the form a sweep's grid file and its store keys can hold). ``"auto"`` (default): the linearisation when the plant gives a model, else
        ARX identified online.
    bias_gain : float, optional
        Gain of the low-pass filter that turns the one-step prediction error into the output
        bias held over the horizon, per step in [0, 1] (default 0.3; 0: no bias).
    objective : {"economic", "tracking"}, optional
        Cost (module docstring); default ``"economic"``.
    energy_weight : float, optional
        Per kW of total power per step (default 0.01).
    comfort_weight : float, optional
        Per squared comfort-target deviation per step, 1/(temperature unit)² (default 0.5).
    slack_weight, slack_weight_sq : float, optional
        Comfort slack prices per typical deviation and per squared typical deviation per step
        (defaults 10 and 10).
    move_weight : float, optional
        Per squared move relative to the rate limit (default 0.1).
    input_weight : float, optional
        Per squared input deviation from the operating point relative to its range
        (default 0).
    comfort_band : mapping, optional
        ``{observation: (low, high)}`` replacing the spec's band (output units); may add
        band-only outputs, e.g. ``{"T3": (69, 73), "W3": (0, 0.0115)}`` on the single zone.
    comfort_margin : float, optional
        Tightening of the soft band on each side, in typical deviations (1 K, 1 °F,
        0.001 lb/lb; default 0.5), at most half the band.
    slack_tolerance : float, optional
        Predicted excursion beyond the true band above which a step counts as a slack
        fallback, in typical deviations (default 0.01).
    target : mapping or sequence, optional
        Comfort (or tracked) targets; default the spec's comfort target.
    track : sequence of str, optional
        Tracked outputs (with ``comfort_weight``, or ``Q`` for ``objective="tracking"``);
        default the comfort outputs that have a target.
    Q, R : array_like, optional
        Tracking weights (weights or positive semi-definite matrices): on the tracked outputs
        (1/unit²) and on the inputs' deviation from the model's nominal input
        (1/input unit²); defaults ``comfort_weight`` and Bryson's rule with a quarter of each
        input's range.
    cover_flow_demand : bool, optional
        Keep each supply flow at or above the demand the plant declares
        (``spec.flow_demand_model``; the data center's server air) as a soft constraint
        (default False, as the paper). The flow delivered counts, not the flow asked for:
        a fan's maximum bounds it.
    demand_slack_weight : float, optional
        Price of a shortfall below that demand, per flow unit (kg/s) per step (default 100:
        above any saving a kg/s of air buys).
    solver_options : dict, optional
        OSQP settings passed to ``problem.solve`` (default
        :data:`~controllers.mpc.qp.DEFAULT_SOLVER_OPTIONS`).
    warm_start : bool, optional
        Warm-start OSQP from the previous solution (default True).

    Attributes
    ----------
    mpc : MPCProblem
        The QP (:mod:`controllers.mpc.qp`), after ``reset`` (None during an online
        identification's warm-up); ``mpc.problem.is_dpp()`` is True.
    source_options : ModelSource
        The source in use (``"auto"`` and names resolved), after ``reset``.
    source_kind : str
        Its kind: ``"linearization"`` or ``"arx"``.
    source : PredictionModel
        The prediction model it built (:mod:`controllers.mpc.models`).
    fallbacks : int
        Steps that did not play a comfort-feasible solved plan (see the module docstring).
    fallback_counts : dict
        The same by kind: ``"slack"``, ``"plan"``, ``"hold"``.
    last_status : str
        Solver status of the last step (``"warmup"`` while identifying online).
    log : list of dict
        Per step: ``step``, ``status``, ``fallback`` (None or the kind), ``slack`` (largest
        predicted excursion beyond the true band, typical deviations), ``solve_ms`` (wall time
        of ``problem.solve``), ``osqp_ms`` and ``iterations`` (OSQP's own), ``cost``,
        ``bias`` (output bias of the modelled outputs in use) and, for the linearisation,
        the estimates ``x_hat`` (state units) and ``load_hat`` (load units).
    plan : numpy.ndarray
        The last solved input plan (N, nu), action units.
    controllability : RankReport or None
        Linearisation source: the rank test run at reset (None for ARX).
    arx : ARXModel or None
        ARX source: the model in use (None until identified, and for the linearisation).
    """

    name = "linear-mpc"
    # The default source ("auto") uses the plant's model where there is one and identifies an
    # ARX model elsewhere, so it needs none; a source that needs one sets True in __init__.
    needs_model = False
    uses_model = True
    horizon: int = option(24, checks.count)
    model_source: Any = "auto"
    bias_gain: float = option(0.3, checks.number)
    objective: str = option("economic", checks.one_of("economic", "tracking"))
    energy_weight: float = option(0.01, checks.number)
    comfort_weight: float = option(0.5, checks.number)
    slack_weight: float = option(10.0, checks.number)
    slack_weight_sq: float = option(10.0, checks.number)
    move_weight: float = option(0.1, checks.number)
    input_weight: float = option(0.0, checks.number)
    comfort_band: Mapping[str, tuple] | None = None
    comfort_margin: float = option(0.5, checks.number)
    slack_tolerance: float = option(0.01, checks.number)
    target: Mapping[str, float] | Sequence[float] | None = None
    track: Sequence[str] | None = None
    Q: ArrayLike | None = None
    R: ArrayLike | None = None
    cover_flow_demand: bool = False
    demand_slack_weight: float = option(100.0, checks.number)
    solver_options: dict | None = None
    warm_start: bool = True

    def __post_init__(self):
        super().__post_init__()
        # a mapping (from a grid file) becomes its source object here
        source = self.model_source = check_source(self.model_source, self.name)
        if self.bias_gain > 1:
            raise ValueError(f"controller {self.name!r}: bias_gain must be in [0, 1], got "
                             f"{self.bias_gain!r}")
        self.forecast_steps = self.horizon
        # Only the linearisation needs the plant's equations (EnergyPlus has none); "auto"
        # takes them where the plant has them (uses_model) and identifies ARX elsewhere.
        if not (isinstance(source, str) and source == "auto"):
            self.needs_model = self.uses_model = bool(resolve_source(source, None).needs_model)
        self.fallbacks = 0
        self.last_status = None
        self.log = []

    # ------------------------------------------------------------------- set-up
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        if self.cover_flow_demand and spec.flow_demand_model is None:
            raise ValueError(f"controller {self.name!r}: cover_flow_demand=True, but plant "
                             f"{spec.name!r} declares no flow demand (spec.flow_demand_model)")
        self._input_scale = spec.high - spec.low
        self.source_options = resolve_source(self.model_source, model)
        self.source_kind = self.source_options.kind
        self.source = self.source_options.build(spec, model, owner=self.name,
                                                outputs=self._used_outputs(spec))
        self.controllability = getattr(self.source, "controllability", None)
        self._setup_outputs(spec)
        self.fallbacks = 0
        self.fallback_counts = {"slack": 0, "plan": 0, "hold": 0}
        self.last_status = None
        self.log = []
        self.plan = None
        self._plan_age = 0
        self._k = 0
        self._warned_slack = False
        self._d_prev = None
        self._prediction = None
        # Online identification builds the QP once, when the warm-up ends.
        self.mpc = None
        self._identification = None
        if self.source.ready:
            self._start()
        else:
            self._identification = OnlineIdentification(self.source_options,
                                                        self.source.outputs, spec, self.rng,
                                                        seed)
        self.arx = getattr(self.source, "arx", None)

    def _used_outputs(self, spec):
        """The observations the controller uses: the comfort outputs (of ``comfort_band``
        when given), the tracked ones and the power observations (what an ARX source models
        unless told otherwise)."""
        names = list(spec.comfort_band if self.comfort_band is None else self.comfort_band)
        names += [n for n in (self.track or ()) if n not in names]
        return tuple(names) + tuple(p for p in spec.power_observations if p not in names)

    def _setup_outputs(self, spec):
        """Comfort, power and tracked rows of the modelled outputs, targets and band."""
        outputs = self.source.outputs
        band = dict(spec.comfort_band) if self.comfort_band is None else dict(self.comfort_band)
        unknown = [n for n in band if n not in outputs]
        if unknown:
            raise ValueError(f"controller {self.name!r}: comfort outputs {unknown} are not "
                             f"modelled; the model has {list(outputs)}")
        self._comfort = list(band)
        self._comfort_rows = [outputs.index(n) for n in band]
        true_lo = np.array([band[n][0] for n in band], float)
        true_hi = np.array([band[n][1] for n in band], float)
        if np.any(true_lo > true_hi):
            raise ValueError(f"controller {self.name!r}: comfort band {band} has low > high")
        units = [spec.observation_units[spec.obs_index(n)] for n in band]
        self._comfort_scale = typical_scale(units)
        # A margin wider than half the band shrinks it to its middle.
        half = 0.5 * (true_hi - true_lo)
        margin = np.minimum(self.comfort_margin * self._comfort_scale, half)
        self._band = (true_lo + margin, true_hi - margin)
        self._true_band = (true_lo, true_hi)
        self._power_rows = [outputs.index(n) for n in spec.power_observations if n in outputs]
        if (self.objective == "economic" and self.energy_weight
                and len(self._power_rows) != len(spec.power_observations)):
            missing = [n for n in spec.power_observations if n not in outputs]
            raise ValueError(f"controller {self.name!r}: the energy objective needs the power "
                             f"observations {missing}, which the model lacks")
        if self.track is not None:
            names = tuple(self.track)
        elif self.objective == "tracking" or (self.target is not None
                                              and not isinstance(self.target, dict)):
            names = tuple(self._comfort)
        else:
            # Comfort outputs with a set point are tracked; band-only ones (a humidity
            # limit, say) are not.
            given = self.target or {}
            names = tuple(n for n in self._comfort if n in given or n in spec.comfort_target)
        unknown = [n for n in names if n not in outputs]
        if unknown:
            raise ValueError(f"controller {self.name!r}: tracked outputs {unknown} are not "
                             f"modelled; the model has {list(outputs)}")
        self._track_rows = [outputs.index(n) for n in names]
        self._targets = self._target_values(spec, names)
        self._target_scale = typical_scale(
            [spec.observation_units[spec.obs_index(n)] for n in names])
        # The QP carries only the outputs it uses.
        used = self._comfort_rows + self._power_rows + self._track_rows
        self._rows = sorted(set(used))
        local = {r: i for i, r in enumerate(self._rows)}
        self._local = {key: [local[r] for r in rows] for key, rows in
                       (("comfort", self._comfort_rows), ("power", self._power_rows),
                        ("track", self._track_rows))}

    def _target_values(self, spec, names):
        target = self.target
        if target is None or isinstance(target, dict):
            target = dict(target or {})
            unknown = sorted(set(target) - set(names))
            if unknown:
                raise ValueError(f"controller {self.name!r}: targets {unknown} are neither "
                                 f"comfort nor tracked outputs {list(names)}")
            missing = [n for n in names if n not in target and n not in spec.comfort_target]
            if missing:
                raise ValueError(f"controller {self.name!r}: no target for {missing}; pass "
                                 "target=")
            values = [target.get(n, spec.comfort_target.get(n)) for n in names]
        else:
            values = target
        return self._vector_option(values, len(names), "target")

    def _scaled_matrices(self):
        """``(A, B, C, D)`` of the source in the scaled deviation variables."""
        A, B, C, D = self.source.matrices()
        sx, su = np.asarray(self.source.state_scale, float), self._input_scale
        C, D = C[self._rows], D[self._rows]
        return (A * sx[None, :] / sx[:, None], B * su[None, :] / sx[:, None],
                C * sx[None, :], D * su[None, :])

    def _scaled_inputs(self):
        """Scaled input bounds and reference (constants of the QP)."""
        u0, su = self.source.u0, self._input_scale
        return ((self.spec.low - u0) / su, (self.spec.high - u0) / su,
                (np.asarray(self.source.u_ref, float) - u0) / su)

    def _build(self):
        spec, src = self.spec, self.source
        nu, su = spec.n_act, self._input_scale
        Q = R = None
        if self.objective == "tracking":
            nt = len(self._track_rows)
            Q = (np.diag(np.full(nt, max(self.comfort_weight, 1e-12))) if self.Q is None
                 else weight_matrix(self.Q, nt, "Q", self.name))
            R_phys = (np.diag(1.0 / (0.25 * su) ** 2) if self.R is None
                      else weight_matrix(self.R, nu, "R", self.name))
            R = su[:, None] * R_phys * su[None, :]          # on the scaled inputs
        lo, hi, ref = self._scaled_inputs()
        mpc = build_mpc_problem(
            src.nx, nu, len(self._rows), self.horizon, end_of_step=src.end_of_step,
            matrices=None if src.varying else self._scaled_matrices(),
            u_bounds=(lo, hi), u_ref=ref,
            comfort_rows=self._local["comfort"], band=self._band,
            comfort_scale=self._comfort_scale,
            target_rows=self._local["track"] if self.objective == "economic" else (),
            target=self._targets, target_scale=self._target_scale,
            power_rows=self._local["power"],
            track_rows=self._local["track"] if self.objective == "tracking" else (),
            track_target=self._targets if self.objective == "tracking" else None,
            objective=self.objective, energy_weight=self.energy_weight,
            comfort_weight=self.comfort_weight, slack_weight=self.slack_weight,
            slack_weight_sq=self.slack_weight_sq, move_weight=self.move_weight,
            input_weight=self.input_weight, Q=Q, R=R, max_move=spec.max_change / su,
            demand=self._demand_setup())
        if not mpc.problem.is_dpp():
            raise RuntimeError(f"controller {self.name!r}: the MPC problem is not DPP")
        return mpc

    def _demand_setup(self):
        """The ``demand`` argument of :func:`build_mpc_problem`, or None."""
        if not self.cover_flow_demand:
            return None
        spec, model = self.spec, self.spec.flow_demand_model
        outputs = self.source.outputs
        missing = [n for n in model.temperatures if n not in outputs
                   or outputs.index(n) not in self._rows]
        if missing:
            raise ValueError(f"controller {self.name!r}: cover_flow_demand needs the "
                             f"temperatures {missing} among the modelled outputs in use")
        local = {r: i for i, r in enumerate(self._rows)}
        return {"model": model,
                "flow_inputs": [spec.action_index(n) for n in model.flows],
                "setpoint_inputs": [spec.action_index(n) for n in model.setpoints],
                "temperature_rows": [local[outputs.index(n)] for n in model.temperatures],
                "u0": self.source.u0, "scale": self._input_scale,
                "weight": float(self.demand_slack_weight)}

    def _start(self):
        """Build the QP and zero the output bias: at reset, or when online
        identification ends."""
        src = self.source
        self.mpc = self._build()
        if not src.varying:
            self._current_matrices = self._scaled_matrices()
        self.bias = np.zeros(len(self._rows))
        self._obs_rows = [self.spec.obs_index(src.outputs[r]) for r in self._rows]

    # ---------------------------------------------------------------- each step
    def act(self, obs, info):
        spec = self.spec
        obs = np.asarray(obs, dtype=float)
        prev = np.asarray(info.get("previous_action", spec.nominal_action), float)
        d = np.asarray(info["disturbance"], float)
        step, d_prev = self._k, self._d_prev
        self._k += 1
        self._d_prev = d
        if not self.source.ready and not self._identified(obs, prev, d_prev, len(d)):
            return self._warmup_move(obs, info, prev, step)
        self.source.update(obs, prev, d_prev, d)
        if self._prediction is not None:
            # Offset-free correction: what the model got wrong last step, low-passed.
            error = obs[self._obs_rows] - self._prediction
            self.bias += self.bias_gain * error
        self._set_parameters(prev, self._forecast(info, d))
        t0 = time.perf_counter()
        status = self._solve()
        solve_ms = (time.perf_counter() - t0) * 1e3
        action, fallback, slack = self._decide(status, prev, step)
        self._prediction = self._first_output(action)
        self.last_status = status
        solved = self.mpc.solution if status in SOLVED else None
        entry = {"step": step, "status": status, "fallback": fallback, "slack": slack,
                 "solve_ms": solve_ms,
                 "osqp_ms": 1e3 * solved.solve_s if solved else float("nan"),
                 "iterations": solved.iterations if solved else None,
                 "cost": solved.cost if solved else float("nan")}
        entry.update(self.source.estimates())
        entry["bias"] = self.bias.copy()
        self.log.append(entry)
        return action

    def _first_output(self, action):
        """The model's prediction (bias included) of the observation this action produces."""
        p, src = self.mpc.params, self.source
        A, B, C, D = self._current_matrices
        u = (action - src.u0) / self._input_scale
        x = p["x_init"].value
        if src.end_of_step:
            x = A @ x + B @ u + p["W"].value[:, 0]
        return C @ x + D @ u + p["V"].value[:, 0]

    def _forecast(self, info, d):
        """Disturbances over the horizon, (N, nd): ``info["forecast"]`` padded with its last
        row, or the current disturbance held when there is no forecast."""
        N = self.horizon
        fc = info.get("forecast")
        fc = d[None, :] if fc is None or len(fc) == 0 else np.asarray(fc, float)
        if len(fc) < N:
            fc = np.vstack([fc, np.repeat(fc[-1:], N - len(fc), axis=0)])
        return fc[:N]

    def _set_parameters(self, prev, d_forecast):
        p, src = self.mpc.params, self.source
        sx, su = np.asarray(src.state_scale, float), self._input_scale
        if src.varying:
            A, B, C, D = self._scaled_matrices()
            p["A"].value, p["B"].value, p["C"].value, p["D"].value = A, B, C, D
            self._current_matrices = (A, B, C, D)
        W, V = src.forcing(d_forecast)
        W = W + src.bias_forcing(self.bias, self._rows)
        p["x_init"].value = src.state() / sx
        p["W"].value = (W / sx).T
        p["V"].value = (V[:, self._rows] + self.bias).T
        p["u_prev"].value = (prev - src.u0) / su
        if "load" in p:
            p["load"].value = d_forecast[:, list(self.spec.flow_demand_model.load_index)].T

    def _solve(self) -> str:
        return solve(self.mpc, warm_start=self.warm_start, solver_options=self.solver_options)

    def _decide(self, status, prev, step):
        """The action to play, the fallback kind (or None) and the predicted excursion."""
        spec = self.spec
        lo, hi = feasible_interval(spec, prev)
        U = self.mpc.U.value
        if status in SOLVED and U is not None and np.all(np.isfinite(U)):
            self.plan = self.source.u0 + self._input_scale * U.T
            self._plan_age = 0
            slack = self._excursion()
            fallback = "slack" if slack > self.slack_tolerance else None
            if fallback and not self._warned_slack:
                # An expected condition (a band the actuators cannot reach from here), not a
                # fault: said once per episode, and counted in fallback_counts["slack"].
                self._warned_slack = True
                logger.info("controller %r: from step %d the comfort band cannot always be "
                            "held (predicted excursion %.3g); playing the slack solution, "
                            "counted in fallback_counts['slack']", self.name, step, slack)
            action = self.plan[0]
        else:
            slack = float("nan")
            if self.plan is not None and self._plan_age + 1 < len(self.plan):
                self._plan_age += 1
                action, fallback = self.plan[self._plan_age], "plan"
            else:
                action, fallback = prev, "hold"
            what = "the shifted plan" if fallback == "plan" else "the previous action"
            warnings.warn(f"controller {self.name!r}: OSQP returned status {status!r} at step "
                          f"{step}; falling back to {what}", RuntimeWarning, stacklevel=3)
        if fallback:
            self.fallbacks += 1
            self.fallback_counts[fallback] += 1
        # Solver tolerances must not make the safety layer intervene.
        return np.clip(action, lo, hi), fallback, slack

    def _excursion(self) -> float:
        """Largest predicted distance outside the true comfort band, in typical deviations
        (1 K, 1 °F, 0.001 lb/lb)."""
        if not self._comfort_rows:
            return 0.0
        Y = self.mpc.Y.value[self._local["comfort"]]
        lo, hi = self._true_band
        out = np.maximum(lo[:, None] - Y, 0.0) + np.maximum(Y - hi[:, None], 0.0)
        return float((out / self._comfort_scale[:, None]).max())

    # ---------------------------------------------------- online identification
    def _identified(self, obs, prev, d_prev, nd) -> bool:
        """Record the step just taken; once the warm-up is over, start the ARX model and
        build the QP. True when the controller is ready for MPC."""
        ident = self._identification
        if not ident.record(obs, prev, d_prev, nd):
            return False
        self.source.set_model(ident.arx, history=ident.history)
        self.arx = ident.arx
        self._start()
        return True

    def _warmup_move(self, obs, info, prev, step):
        """The identification's move for this step, logged as a warm-up step."""
        self.last_status = "warmup"
        self.log.append({"step": step, "status": "warmup", "fallback": None, "slack": 0.0,
                         "solve_ms": 0.0, "osqp_ms": float("nan"), "iterations": None,
                         "cost": float("nan"), "bias": None})
        return self._identification.excite(obs, info, prev)
