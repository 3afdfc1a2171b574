"""Types that describe a plant to the outside world.

A controller never sees a plant object; it sees a :class:`PlantSpec` (what can be measured and
actuated, in which units, within which limits) and, for model-based control, a :class:`PlantModel`
(the controller's *belief* about the physics as casadi functions). Both are plain data, so they
pickle and can be shipped to worker processes. :class:`Transition` is what a learning controller
receives after each step.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from . import checks

__all__ = ["PlantSpec", "PlantModel", "Transition", "FlowDemand", "PIDGains", "AdditiveLoad",
           "OBSERVATION_TIMINGS"]

#: ``PlantSpec.observation_timing``: sensors that report the value at the end of the step, or
#: the average over the step.
OBSERVATION_TIMINGS = ("end", "average")


def _as_tuple(values, name: str, length: int | None = None) -> tuple:
    values = tuple(values)
    if length is not None and len(values) != length:
        raise ValueError(f"{name} has {len(values)} entries, expected {length}")
    return values


@dataclass(frozen=True)
class FlowDemand:
    """A demand that a supply flow must cover, as a controller can constrain it.

    For pair ``i`` (a flow action and its demand): the demand is the largest of affine pieces
    ``c0 + c_load·d[load_index] + c_setpoint·u[setpoint] + c_temp·y[temperature]`` in the
    flow's unit, and the flow delivered is ``min(u[flow], max_flow)``. Keeping
    ``min(u_flow, max_flow) ≥ every piece`` is linear (two inequalities per piece), so a QP
    can hold it exactly; a planner evaluates :meth:`shortfall` on its candidates. On the
    data center it is the servers' air (:func:`plants.datacenter.physics.air_demand_model`),
    an affine approximation of the plant's own demand (the plant reports the true one).

    Parameters
    ----------
    flows, setpoints, temperatures : tuple of str
        Per pair: the flow action, the supply-temperature action and the zone temperature
        observation the demand depends on.
    load_index : tuple of int
        Per pair: the entry of ``info["disturbance"]`` that scales the demand (CPU loading).
    pieces : tuple of tuple of (float, float, float, float)
        Per pair: its affine pieces ``(c0, c_load, c_setpoint, c_temp)``.
    max_flow : tuple of float
        Per pair: the most the flow's fan delivers (a larger request is capped).
    """

    flows: tuple
    setpoints: tuple
    temperatures: tuple
    load_index: tuple
    pieces: tuple
    max_flow: tuple

    def __post_init__(self):
        n = len(self.flows)
        for attr in ("setpoints", "temperatures", "load_index", "pieces", "max_flow"):
            if len(getattr(self, attr)) != n:
                raise ValueError(f"FlowDemand.{attr} needs one entry per flow ({n})")
        object.__setattr__(self, "pieces", tuple(
            tuple(tuple(float(c) for c in piece) for piece in pair) for pair in self.pieces))

    def demand(self, setpoint, temperature, load, pair: int):
        """The demand of ``pair`` (flow unit) for arrays of set point, temperature, load."""
        out = None
        for c0, cl, cs, ct in self.pieces[pair]:
            value = c0 + cl * np.asarray(load) + cs * np.asarray(setpoint) \
                + ct * np.asarray(temperature)
            out = value if out is None else np.maximum(out, value)
        return out

    def shortfall(self, flow, setpoint, temperature, load):
        """Demand minus delivered flow, clipped at 0: arrays of shape ``(..., pairs)``.

        Each argument is ``(..., pairs)``: the pairs' requested flows, supply set points,
        zone temperatures and loads.
        """
        flow, setpoint = np.asarray(flow, float), np.asarray(setpoint, float)
        temperature, load = np.asarray(temperature, float), np.asarray(load, float)
        gaps = []
        for i in range(len(self.flows)):
            delivered = np.minimum(flow[..., i], self.max_flow[i])
            need = self.demand(setpoint[..., i], temperature[..., i], load[..., i], i)
            gaps.append(np.maximum(need - delivered, 0.0))
        return np.stack(gaps, axis=-1)


@dataclass(frozen=True)
class PIDGains:
    """The PID tuning a plant recommends for its :attr:`PlantSpec.control_loops`.

    The law is :class:`controllers.pid.PIDController`'s; a controller option given by the
    user replaces the plant's value. The defaults are a generic moderate PI for a plant that
    declares nothing.

    Parameters
    ----------
    kp : float or tuple of float
        Proportional gain, action unit per observation unit: one for every loop or one per
        loop (1.0).
    ki : float or tuple of float
        Integral gain, action unit per (observation unit · step) (0.1).
    kd : float or tuple of float
        Derivative gain, action unit per (observation unit change per step) (0.0).
    fixed : tuple of (float or None)
        One entry per action: the value (action unit) an action in no loop is held at, or
        ``None`` for the plant's nominal action; entries of loop actions are not used.
        Empty (default): every action's nominal value.
    """

    kp: Any = 1.0
    ki: Any = 0.1
    kd: Any = 0.0
    fixed: tuple = ()


@dataclass(frozen=True)
class AdditiveLoad:
    """An unmeasured load that acts on the plant as a measured disturbance's effect does.

    State estimators add it as a constant (random-walk) state. One unit of the load moves
    the state as one unit more of ``output`` caused by ``disturbance`` would: its column of
    the dynamics' Jacobian is ``(∂f/∂d) / (∂y/∂d)`` for that disturbance and output, at the
    model's nominal point. On the data center: each zone's unknown extra heat gain (W)
    enters the zone air as 1 W more of IT power (``P_ite``) from that zone's CPU loading
    does, since all IT power heats the air.

    Parameters
    ----------
    name : str
        Name of the load state, e.g. ``"Q_west"``.
    unit : str
        Unit of the load, the unit of ``output``, e.g. ``"W"``.
    disturbance : str
        The disturbance (a ``PlantModel.disturbance_names`` entry) whose effect it copies.
    output : str
        The model output that converts the disturbance to the load's unit.
    scale : float
        Typical magnitude of a change of the load, in ``unit`` (the estimators' noise and
        scaling).
    """

    name: str
    unit: str
    disturbance: str
    output: str
    scale: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"additive load {self.name!r}: scale must be positive, "
                             f"got {self.scale!r}")
        object.__setattr__(self, "scale", float(self.scale))


@dataclass(frozen=True)
class PlantSpec:
    """Static description of a plant's interface.

    Parameters
    ----------
    name : str
        Registry name of the plant, e.g. ``"datacenter"``.
    control_interval : float
        Length of one ``env.step`` in seconds.
    observation_names, observation_units : tuple of str
        What the sensors report, in order, and their units.
    action_names, action_units : tuple of str
        The actuator commands, in order, and their units.
    action_low, action_high : tuple of float
        Absolute actuator bounds, in action units.
    action_max_change : tuple of float
        Largest allowed change of each action between two consecutive steps, in action units.
        ``inf`` means no rate limit.
    comfort_band : Mapping[str, tuple[float, float]]
        For each controlled temperature (an observation name), the ``(low, high)`` band in its
        observation unit.
    comfort_target : Mapping[str, float]
        The set point inside each comfort band that tracking controllers aim for.
    nominal_action : tuple of float
        The action a plant starts from (the previous action at ``t = 0``).
    kpi_columns : tuple of str
        Names of the KPI columns that make sense for this plant (see :mod:`toolkit.metrics`).
    floor_area_m2 : float or None
        Conditioned floor area, m², for KPIs per area (BOPTEST's ``ener_tot`` and
        ``pele_tot``); None where the plant has no floor (the single zone's ODE).
    power_observations : tuple of str
        Observation names that are electric powers in W; their sum is the plant's total power.
    reference_power : str or None
        Observation whose energy is the "useful" load for a PUE-like ratio (``"P_ite"`` for the
        data center), or ``None`` when no such ratio exists. Every other power observation is
        HVAC power.
    control_loops : tuple of (str, str, int)
        The natural single-loop pairings ``(controlled observation, action, sign)`` used by
        PID-type controllers; ``sign`` is +1 when raising the action raises the observation at
        steady state, -1 when it lowers it.
    description : str
        One line for tables and plots.
    family : str
        Plants of one family are the same building on different simulators (they share one
        spec but its name); default: the name. Controllers do not branch on it: what they
        need to know of a plant is in the fields below.
    allowable_band : Mapping[str, tuple[float, float]]
        For each comfort temperature, the wider ``(low, high)`` envelope the equipment or the
        occupants tolerate (observation unit), e.g. ASHRAE class A1's 15–32 °C allowable inlet
        range for the data center. Exploration keeps inside it and the learning-period KPIs
        count steps outside it. Empty: the plant declares none. Each entry must contain its
        comfort band.
    signal_names, signal_units : tuple of str
        Further values the plant reports in ``info`` (not observations), and their units.
    flow_demand : tuple of (str, str)
        Pairs ``(signal, action)``: a signal that is the demand the supply flow ``action``
        must cover.
    flow_demand_model : FlowDemand or None
        That demand as a controller can constrain it (see :class:`FlowDemand`).
    observation_timing : {"end", "average"}
        What the sensors report: the value at the end of the step (``"end"``, default) or
        the average over the step (``"average"``: the data center's observations are
        interval averages). Observers, LQR and MPC place their correction accordingly.
    baseline_action : tuple of float
        The action, in action units, a rule-based controller holds on a plant without a
        built-in control; default the nominal action.
    pid_gains : PIDGains
        The PID tuning the plant recommends for its control loops; default
        :class:`PIDGains` ``()`` (a generic moderate PI, other actions nominal).
    unmeasured_disturbances : tuple of str
        Disturbances (``PlantModel.disturbance_names`` entries) that a real building does
        not measure: estimators and identification treat them as unknown loads, not as
        inputs read from ``info["disturbance"]``. Default: none (every disturbance is
        measured or forecast).
    disturbance_names : tuple of str
        The entries of ``info["disturbance"]``, in order, so that a controller without the
        plant's model can tell the measured ones from ``unmeasured_disturbances``. Default:
        not declared (empty).
    additive_loads : tuple of AdditiveLoad
        Further unmeasured loads that estimators add as states (see
        :class:`AdditiveLoad`). Default: none. A plant that declares neither these nor
        ``unmeasured_disturbances`` gets an additive rate on each measured state.
    planning_horizon_steps : int
        Steps a model predictive controller looks ahead by default (24).
    observation_offset, observation_scale : tuple of float
        The normalisation a learning controller applies to the observations,
        ``(obs - offset) / scale``, in observation units (scales positive); both empty
        (default): the plant declares none and the controller estimates one.
    input_effects : Mapping[str, Mapping[str, int]]
        For each controlled temperature (an observation name), the actions that act on it
        and the sign of their steady-state effect (+1: raising the action raises the
        observation, -1: lowers it); actions not listed do not act on it. Empty (default):
        unknown, except for the control loops' own pairings.
    """

    name: str
    control_interval: float
    observation_names: tuple
    observation_units: tuple
    action_names: tuple
    action_units: tuple
    action_low: tuple
    action_high: tuple
    action_max_change: tuple
    comfort_band: Mapping[str, tuple] = field(default_factory=dict)
    comfort_target: Mapping[str, float] = field(default_factory=dict)
    nominal_action: tuple = ()
    kpi_columns: tuple = ()
    floor_area_m2: float | None = None
    power_observations: tuple = ()
    reference_power: str | None = None
    control_loops: tuple = ()
    description: str = ""
    family: str = ""
    allowable_band: Mapping[str, tuple] = field(default_factory=dict)
    signal_names: tuple = ()
    signal_units: tuple = ()
    flow_demand: tuple = ()
    flow_demand_model: FlowDemand | None = None
    observation_timing: str = "end"
    baseline_action: tuple = ()
    pid_gains: PIDGains = PIDGains()
    unmeasured_disturbances: tuple = ()
    disturbance_names: tuple = ()
    additive_loads: tuple = ()
    planning_horizon_steps: int = 24
    observation_offset: tuple = ()
    observation_scale: tuple = ()
    input_effects: Mapping[str, Mapping[str, int]] = field(default_factory=dict)

    def __post_init__(self):
        n_obs, n_act = len(self.observation_names), len(self.action_names)
        for attr, n in (("observation_units", n_obs), ("action_units", n_act),
                        ("action_low", n_act), ("action_high", n_act),
                        ("action_max_change", n_act)):
            object.__setattr__(self, attr, _as_tuple(getattr(self, attr), attr, n))
        object.__setattr__(self, "observation_names", tuple(self.observation_names))
        object.__setattr__(self, "family", self.family or self.name)
        object.__setattr__(self, "action_names", tuple(self.action_names))
        if not self.nominal_action:
            mid = tuple((lo + hi) / 2 for lo, hi in zip(self.action_low, self.action_high))
            object.__setattr__(self, "nominal_action", mid)
        object.__setattr__(self, "nominal_action",
                           _as_tuple(self.nominal_action, "nominal_action", n_act))
        if self.control_interval <= 0:
            raise ValueError(f"control_interval must be positive, got {self.control_interval}")
        if any(lo >= hi for lo, hi in zip(self.action_low, self.action_high)):
            raise ValueError("every action_low must be below its action_high")
        if any(c <= 0 for c in self.action_max_change):
            raise ValueError("action_max_change must be positive (inf for no limit)")
        for obs in list(self.comfort_band) + list(self.comfort_target):
            if obs not in self.observation_names:
                raise ValueError(f"comfort entry {obs!r} is not an observation name")
        # Freeze the mappings so the spec is hashable in spirit and safe to share.
        object.__setattr__(self, "comfort_band",
                           {k: (float(lo), float(hi)) for k, (lo, hi) in self.comfort_band.items()})
        object.__setattr__(self, "comfort_target",
                           {k: float(v) for k, v in self.comfort_target.items()})
        allowable = {k: (float(lo), float(hi)) for k, (lo, hi) in self.allowable_band.items()}
        for obs, (lo, hi) in allowable.items():
            band = self.comfort_band.get(obs)
            if band is None or not lo <= band[0] < band[1] <= hi:
                raise ValueError(f"allowable band {obs!r} {(lo, hi)} must contain the comfort "
                                 f"band {band}")
        object.__setattr__(self, "allowable_band", allowable)
        for loop in self.control_loops:
            obs, act, sign = loop
            self.obs_index(obs), self.action_index(act)
            if sign not in (-1, 1):
                raise ValueError(f"control loop {loop}: sign must be +1 or -1")
        object.__setattr__(self, "control_loops", tuple(tuple(l) for l in self.control_loops))
        object.__setattr__(self, "signal_names", tuple(self.signal_names))
        object.__setattr__(self, "signal_units", _as_tuple(self.signal_units, "signal_units",
                                                           len(self.signal_names)))
        pairs = tuple(tuple(pair) for pair in self.flow_demand)
        for signal, action in pairs:
            if signal not in self.signal_names:
                raise ValueError(f"flow_demand {(signal, action)}: {signal!r} is not a signal")
            self.action_index(action)
        object.__setattr__(self, "flow_demand", pairs)
        model = self.flow_demand_model
        if model is not None:
            for name in model.temperatures:
                self.obs_index(name)
            for name in model.flows + model.setpoints:
                self.action_index(name)
        object.__setattr__(self, "kpi_columns", tuple(self.kpi_columns))
        if self.floor_area_m2 is not None:
            object.__setattr__(self, "floor_area_m2",
                               checks.number(self.floor_area_m2, "floor_area_m2", strict=True))
        object.__setattr__(self, "power_observations", tuple(self.power_observations))
        self._check_controller_facts()

    def _check_controller_facts(self):
        """Check and freeze the fields that tell controllers what the plant is like."""
        if self.observation_timing not in OBSERVATION_TIMINGS:
            raise ValueError(f"observation_timing must be one of {OBSERVATION_TIMINGS}, "
                             f"got {self.observation_timing!r}")
        n_act = len(self.action_names)
        baseline = _as_tuple(self.baseline_action or self.nominal_action, "baseline_action",
                             n_act)
        if any(not lo <= float(v) <= hi
               for v, lo, hi in zip(baseline, self.action_low, self.action_high)):
            raise ValueError(f"baseline_action {baseline} must lie within the action bounds")
        object.__setattr__(self, "baseline_action", tuple(float(v) for v in baseline))
        gains = self.pid_gains
        if not isinstance(gains, PIDGains):
            raise TypeError(f"pid_gains must be a PIDGains, got {type(gains).__name__}")
        fixed = _as_tuple(gains.fixed or (None,) * n_act, "pid_gains.fixed", n_act)
        object.__setattr__(self, "pid_gains", replace(gains, fixed=fixed))
        object.__setattr__(self, "unmeasured_disturbances",
                           tuple(str(n) for n in self.unmeasured_disturbances))
        names = tuple(str(n) for n in self.disturbance_names)
        object.__setattr__(self, "disturbance_names", names)
        strangers = [n for n in self.unmeasured_disturbances if names and n not in names]
        if strangers:
            raise ValueError(f"unmeasured_disturbances {strangers} are not among the "
                             f"disturbance_names {list(names)}")
        loads = tuple(self.additive_loads)
        for load in loads:
            if not isinstance(load, AdditiveLoad):
                raise TypeError(f"additive_loads must hold AdditiveLoad entries, got {load!r}")
        object.__setattr__(self, "additive_loads", loads)
        horizon = self.planning_horizon_steps
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise ValueError(f"planning_horizon_steps must be an integer >= 1, got {horizon!r}")
        object.__setattr__(self, "planning_horizon_steps", int(horizon))
        if bool(self.observation_offset) != bool(self.observation_scale):
            raise ValueError("observation_offset and observation_scale go together: give "
                             "both or neither")
        n_obs = len(self.observation_names)
        if self.observation_offset:
            offset = tuple(float(v) for v in _as_tuple(self.observation_offset,
                                                       "observation_offset", n_obs))
            scale = tuple(float(v) for v in _as_tuple(self.observation_scale,
                                                      "observation_scale", n_obs))
            if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(scale))
                    and min(scale) > 0):
                raise ValueError("observation_offset must be finite and observation_scale "
                                 "finite and positive")
            object.__setattr__(self, "observation_offset", offset)
            object.__setattr__(self, "observation_scale", scale)
        effects = {}
        for obs, acts in self.input_effects.items():
            self.obs_index(obs)
            for act, sign in acts.items():
                self.action_index(act)
                if sign not in (-1, 1):
                    raise ValueError(f"input_effects[{obs!r}][{act!r}] must be +1 or -1, "
                                     f"got {sign!r}")
            effects[obs] = {act: int(sign) for act, sign in acts.items()}
        object.__setattr__(self, "input_effects", effects)

    # Convenience views as arrays (new arrays every call, so callers cannot mutate the spec).
    @property
    def n_obs(self) -> int:
        return len(self.observation_names)

    @property
    def n_act(self) -> int:
        return len(self.action_names)

    @property
    def low(self) -> np.ndarray:
        """Absolute action lower bounds as an array (action units)."""
        return np.asarray(self.action_low, dtype=float)

    @property
    def high(self) -> np.ndarray:
        """Absolute action upper bounds as an array (action units)."""
        return np.asarray(self.action_high, dtype=float)

    @property
    def steps_per_day(self) -> float:
        """Control steps in a day, ``86400 / control_interval`` (may be fractional)."""
        return 86400.0 / float(self.control_interval)

    @property
    def max_change(self) -> np.ndarray:
        """Per-step rate limits as an array (action units per step)."""
        return np.asarray(self.action_max_change, dtype=float)

    @property
    def hvac_power_observations(self) -> tuple:
        """Power observations that are HVAC (all but ``reference_power``)."""
        return tuple(n for n in self.power_observations if n != self.reference_power)

    def describe(self) -> str:
        """A readable multi-line summary: sensors, actuators with limits, comfort band."""
        lines = [f"{self.name}: {self.description}",
                 f"control interval {self.control_interval:g} s", "observations:"]
        lines += [f"  {n:<10} [{u}]" for n, u in zip(self.observation_names,
                                                     self.observation_units)]
        lines.append("actions:    low .. high, max change per step, nominal")
        for i, n in enumerate(self.action_names):
            lines.append(f"  {n:<10} {self.action_low[i]:g} .. {self.action_high[i]:g} "
                         f"[{self.action_units[i]}], ±{self.action_max_change[i]:g}, "
                         f"{self.nominal_action[i]:g}")
        for n, (lo, hi) in self.comfort_band.items():
            target = self.comfort_target.get(n)
            lines.append(f"comfort {n}: {lo:g} .. {hi:g}"
                         + (f", target {target:g}" if target is not None else ""))
        return "\n".join(lines)

    def as_action(self, value) -> np.ndarray:
        """``value`` as a float action array; ``TypeError``/``ValueError`` naming the problem.

        Checks type and shape only: whether NaN is an error (the plant) or something to hold
        (the safety layer) is the caller's decision.
        """
        try:
            raw = np.asarray(value)
            if raw.dtype.kind not in "iuf":     # no strings, booleans or objects
                raise TypeError
            a = raw.astype(float)
        except (TypeError, ValueError):
            raise TypeError(f"{self.name}: action must be real numeric values, got {value!r}") from None
        if a.shape != (self.n_act,):
            raise ValueError(f"{self.name}: action must have shape ({self.n_act},) for "
                             f"{list(self.action_names)}, got shape {a.shape}")
        return a

    def obs_index(self, name: str) -> int:
        """Position of observation ``name``; a clear error if the plant has no such sensor."""
        try:
            return self.observation_names.index(name)
        except ValueError:
            raise KeyError(f"plant {self.name!r} has no observation {name!r}; "
                           f"it has {list(self.observation_names)}") from None

    def action_index(self, name: str) -> int:
        """Position of action ``name``; a clear error if the plant has no such actuator."""
        try:
            return self.action_names.index(name)
        except ValueError:
            raise KeyError(f"plant {self.name!r} has no action {name!r}; "
                           f"it has {list(self.action_names)}") from None


@dataclass(frozen=True)
class PlantModel:
    """A plant's physics as seen by a model-based controller.

    Parameters
    ----------
    f : casadi.Function
        Continuous-time dynamics ``dx/dt = f(x, u, d)``; time unit given by ``time_unit``.
    h : casadi.Function
        Output map ``y = h(x, u, d)``: the instantaneous values of the observations.
    state_names, input_names, disturbance_names, output_names : tuple of str
        Names of the entries of ``x``, ``u``, ``d`` and ``y``.
    state_units, disturbance_units : tuple of str
        Units of ``x`` and ``d`` (``u`` and ``y`` carry the spec's action and observation units).
    x0, u0, d0 : numpy.ndarray
        The nominal operating point: an equilibrium ``f(x0, u0, d0) = 0``.
    time_unit : float
        Seconds per time unit of ``f`` (1 for the data center, 3600 for the single zone whose
        literature model is written per hour).
    params : Mapping[str, float]
        The parameter values this model was built with (after any mismatch was applied).
    measured_states : tuple of int
        Indices of states that a sensor measures directly (for observers).
    """

    f: Any
    h: Any
    state_names: tuple
    input_names: tuple
    disturbance_names: tuple
    output_names: tuple
    state_units: tuple
    disturbance_units: tuple
    x0: np.ndarray
    u0: np.ndarray
    d0: np.ndarray
    time_unit: float = 1.0
    params: Mapping[str, float] = field(default_factory=dict)
    measured_states: tuple = ()

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def nd(self) -> int:
        return len(self.disturbance_names)

    def dynamics(self, x, u, d) -> np.ndarray:
        """Evaluate ``f`` numerically; returns ``dx/dt`` as a flat array (state units per time unit)."""
        return np.asarray(self.f(x, u, d), dtype=float).ravel()

    def output(self, x, u, d) -> np.ndarray:
        """Evaluate ``h`` numerically; returns the observations as a flat array."""
        return np.asarray(self.h(x, u, d), dtype=float).ravel()


@dataclass(frozen=True)
class Transition:
    """One step of experience, handed to :meth:`Controller.observe`.

    Attributes
    ----------
    obs : numpy.ndarray
        Observation the action was chosen from.
    action : numpy.ndarray
        Action actually applied to the plant (after the safety layer).
    reward : float
        The plant's reward for this step.
    next_obs : numpy.ndarray
        Observation after the step.
    terminated, truncated : bool
        gymnasium's episode flags.
    info : Mapping[str, Any]
        The plant's step info (time, disturbances, ...).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    info: Mapping[str, Any]
