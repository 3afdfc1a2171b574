"""The two-zone data center of the paper as a fast physics model (the toolkit's default plant).

It follows the EnergyPlus example ``2ZoneDataCenterHVAC_wEconomizer`` the paper used: two
zones (West 232 m², East 259 m², 4.07 m high) full of air-cooled IT equipment whose CPU and
fan power rise with the inlet air temperature; each zone has its own air loop (outdoor-air
economizer, direct and indirect evaporative coolers, a DX coil in the West and a chilled-water
coil on a chiller in the East, a variable-volume supply fan). The controller sets each loop's
supply-air temperature set point and supply-fan mass flow every 15 minutes.

Each zone is two thermal capacities (zone air and internal mass) coupled to the supply air, the
IT heat, the envelope and each other. Where the controllers operate it has the official
building's structure: the fans' part-load curve with their autosized maxima (a larger request
is capped, and ``info["applied_action"]`` reports the capped action), the supply plenum that
warms the supply with heat from the zone, the East IT equipment's approach temperature and the
West's recirculation, UPS losses added to the IT power, the chilled-water plant's pumps and
tower and the tower's basin heater. ``step_building_control()`` runs the building's own
control law (set-point manager and VAV boxes, :func:`.physics.building_control`). For a given action and disturbance the zone equations are
affine in the state, so one control step is integrated *exactly* (matrix exponential of the 2×2
system in closed form, with exact interval averages); the only nonlinearity, the supply air
falling below its set point when even minimum-outdoor-air mixing is too cold, switches to
one-minute sub-steps when it changes within a step. The equations live in :mod:`.physics`,
evaluated on floats here and on casadi symbols by :meth:`DataCenterPlant.model`; the
parameters in :mod:`.params`; what the EnergyPlus simulator shares with this one (spec,
weather, loading, calendar, reward) in :mod:`.scenario`.
"""
from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from .. import checks
from ..base import StatePlant
from ..spec import PlantModel
from .ite import ite_curve as _ite_curve
from .params import AIR_STARVATION, AIR_STARVATION_TEXT, DataCenterParams
from .physics import (HEAT_FLOW_NAMES, _affine_zone, _apply_step, _equilibrium,
                      _server_regime, _step_operator, _supply_reaches_setpoint, _SymbolicOps,
                      _zone_rhs, air_demand_model, applied_flow, building_control,
                      hvac_power, ite_air_demand, ite_inlet_temperature,
                      minimum_outdoor_air_supply, plant_power, plenum_outlet_temperature,
                      supply_air_temperature, zone_derivatives, zone_heat_rates)
from .scenario import DATACENTER_SPEC, ZONE_NAMES, DataCenterScenario

__all__ = ["DataCenterPlant"]

#: The servers' regime (starved share, curve branch) of an affine curve without starvation.
_FIXED_REGIME = (0.0, None)

class DataCenterPlant(StatePlant):
    """Two-zone data center of the paper, fast physics model (gymnasium ``Env``).

    Observation (interval averages over each 15-minute step):
    ``[T_out (°C), T_west (°C), T_east (°C), P_ite (W), P_hvac (W)]``.
    Action (absolute): ``[TS_west (°C), TS_east (°C), F_west (kg/s), F_east (kg/s)]`` with the
    paper's bounds 13.5–23.5 °C and 2.5–10 kg/s.
    Reward (the paper's, Zhang et al., BuildSys '19, §5.1.2):
    ``Σ_z exp(-0.5 (T_z - 23.5)²) - 0.1 Σ_z dist(T_z, [22, 25]) - 1e-5 · (P_ite + P_hvac)``.

    Parameters
    ----------
    city : str, optional
        One of the bundled weather files: ``"SF"``, ``"Golden"``, ``"Chicago"``,
        ``"Sterling"``. Default ``"SF"`` when ``weather`` is not given.
    weather : str or path, optional
        Any EnergyPlus ``.epw`` weather file, instead of ``city``.
    days : float
        Episode length in days (default 7).
    start_day : int
        Day of the year the episode starts (0 = 1 January).
    load_noise : float
        Relative standard deviation of the white noise on the CPU loading schedule (default
        0.1), drawn per step from the reset seed; both zones share the schedule, as in the
        EnergyPlus example.
    params : DataCenterParams, optional
        Physical parameters; default :meth:`DataCenterParams.calibrated` (nominal values
        documented on :class:`DataCenterParams`, fitted to EnergyPlus where uncertain). Their
        ``site_pressure`` is set to the weather file's mean station pressure (it scales the
        autosized fan maxima).
    repeat_weather : bool
        Let an episode run past the end of the weather file by repeating it from 1 January
        (multi-year studies on typical-year data, e.g. 65 learning days plus a scored year).
        Default False: a too-long episode raises.
    ite_curve : str, mapping or ITECurve, optional
        How the servers' power and air demand follow their inlet temperature
        (:mod:`plants.datacenter.ite`): ``"example"`` (the EnergyPlus example's curve, IT
        power +8 % of design per K; the default of ``params``) or ``"measured"`` (flat below
        23 °C, +0.5 %/K above, from measurements of real server rooms), or a curve of one's
        own. Every saving of IT power depends on it: see ``benchmarks/assumptions.py``.
    air_starvation : {"ignore", "recirculate"}
        When the servers demand more air than the supply delivers: ``"ignore"`` (default,
        as EnergyPlus) or ``"recirculate"`` (the deficit is zone air, warming the inlet;
        the share is evaluated at the start of each step and held for it).

    The trajectory also records ``info["signals"]``: each zone's server inlet temperature
    (``T_inlet_west``, °C) and air demand (``ITE_air_west``, kg/s), interval averages.
    """

    plant_spec = DATACENTER_SPEC
    disturbance_names = DataCenterScenario.disturbance_names
    disturbance_units = DataCenterScenario.disturbance_units
    state_names = ("T_air_west", "T_mass_west", "T_air_east", "T_mass_east")
    #: ``step_building_control()`` runs the official building's own control law
    #: (:func:`~plants.datacenter.physics.building_control`).
    has_building_control = True

    def __init__(self, *, city: str | None = None, weather=None, days: float = 7.0,
                 start_day: int = 0, load_noise: float = 0.1, repeat_weather: bool = False,
                 params: DataCenterParams | None = None, ite_curve=None,
                 air_starvation: str | None = None):
        params = params or DataCenterParams.calibrated()
        if not isinstance(params, DataCenterParams):
            raise TypeError("params must be a DataCenterParams")
        if ite_curve is not None:
            params = replace(params, ite_curve=_ite_curve(ite_curve))
        starvation = params.air_starvation if air_starvation is None else air_starvation
        if starvation not in AIR_STARVATION:
            raise ValueError(f"datacenter: unknown air_starvation {starvation!r}; choose one "
                             f"of {list(AIR_STARVATION)}")
        params = replace(params, air_starvation=starvation)
        super().__init__(days=days, start_day=start_day, lookahead_steps=96)
        self.scenario = DataCenterScenario(
            city=city, weather=weather, days=days, start_day=start_day, load_noise=load_noise,
            repeat_weather=repeat_weather, lookahead_steps=self.lookahead_steps)
        self.weather = self.scenario.weather
        self.params = replace(params, site_pressure=float(np.mean(self.weather.pressure)))
        # What a controller may constrain follows this instance's assumptions.
        self.plant_spec = replace(self.plant_spec,
                                  flow_demand_model=air_demand_model(self.params))
        self._operators = {}    # cached exact-step operators, keyed as in _exact
        # With an affine curve and no starvation the servers' regime never changes.
        self._regime_varies = (self.params.ite_curve.threshold is not None
                               or self.params.air_starvation != "ignore")

    def assumptions(self) -> dict:
        """The modelling assumptions a result rests on, as ``{name: description}``."""
        p = self.params
        return {"ite_curve": p.ite_curve.describe(),
                "air_starvation": AIR_STARVATION_TEXT[p.air_starvation]}

    def _draw_disturbances(self, rng):
        return self.scenario.draw(rng)

    def _initial_state(self, rng):
        # The equilibrium of the nominal action under the first step's disturbances.
        d = self._d[0]
        u = self.plant_spec.nominal_action
        x = []
        for i, zone in enumerate(self.params.zones):
            flow = applied_flow(self.params, zone, u[2 + i])
            x += _equilibrium(self.params, zone, u[i], flow, d[0], d[2 + i])
        return np.array(x)

    def _observe_initial(self):
        d = self._d[0]
        u = self.plant_spec.nominal_action
        return self._outputs(self._x, u, d)

    def _outputs(self, x, u, d):
        p = self.params
        p_ite = p_hvac = 0.0
        for i, zone in enumerate(p.zones):
            t_air, flow = x[2 * i], applied_flow(p, zone, u[2 + i])
            ts = supply_air_temperature(p, zone, u[i], flow, t_air, d[0])
            rates = zone_heat_rates(p, zone, t_air, x[2 * i + 1], ts, flow, d[0], d[2 + i])
            p_ite += rates[2] + rates[3]
            p_hvac += hvac_power(p, zone, u[i], flow, t_air, d[0], d[1])
        return np.array([d[0], x[0], x[2], p_ite, p_hvac + plant_power(p, d[0])])

    # ---------------------------------------------------------------------- physics
    def _advance(self, action, d):
        """One step; ``action`` None runs the building's own control (:func:`building_control`,
        plus its mean HVAC overhead :attr:`DataCenterParams.control_hvac_overhead`).

        Flows above a fan's maximum are capped; ``applied_action`` in the extra info is the
        action actually applied (set points °C, capped flows kg/s).
        """
        p = self.params
        dt = self.plant_spec.control_interval
        # Plain floats: scalar numpy indexing would dominate the step time.
        t_out, t_dew, load_west, load_east = d.tolist()
        loads = (load_west, load_east)
        x = self._x.tolist()
        if action is None:
            laws = [building_control(p, zone, x[2 * i], x[2 * i + 1], t_out, loads[i])
                    for i, zone in enumerate(p.zones)]
            action = [laws[0][0], laws[1][0], laws[0][1], laws[1][1]]
            overhead = p.control_hvac_overhead
        else:
            action = action.tolist()
            overhead = 0.0
        flows = [applied_flow(p, zone, action[2 + i]) for i, zone in enumerate(p.zones)]
        new_x = [0.0] * 4
        avg_air = [0.0, 0.0]
        p_ite, p_hvac = 0.0, plant_power(p, t_out) + overhead
        totals = [0.0] * len(HEAT_FLOW_NAMES)
        signals = {}
        for i, zone in enumerate(p.zones):
            setpoint, flow, loading = action[i], flows[i], loads[i]
            state = (x[2 * i], x[2 * i + 1])
            end, avg, rates, held = self._zone_step(i, setpoint, flow, t_out, loading, state,
                                                    dt)
            new_x[2 * i], new_x[2 * i + 1] = end
            t_supply = supply_air_temperature(p, zone, setpoint, flow, avg[0], t_out)
            t_in = ite_inlet_temperature(
                zone, plenum_outlet_temperature(p, zone, t_supply, flow, avg[0]), avg[0],
                held[0])
            signals[f"T_inlet_{ZONE_NAMES[i]}"] = t_in
            signals[f"ITE_air_{ZONE_NAMES[i]}"] = ite_air_demand(p, zone, loading, t_in)
            avg_air[i] = avg[0]
            totals = [t + r for t, r in zip(totals, rates)]
            p_ite += rates[2] + rates[3]
            p_hvac += hvac_power(p, zone, setpoint, flow, avg[0], t_out, t_dew)
        if not all(-60.0 < t < 120.0 for t in new_x):
            raise FloatingPointError(
                f"datacenter: zone temperatures {new_x} (°C) left the physical range at step "
                f"{self._k} with action {action} and disturbance {d.tolist()}")
        self._x = np.array(new_x)
        obs = np.array([t_out, avg_air[0], avg_air[1], p_ite, p_hvac])
        reward = self.scenario.reward(avg_air, p_ite + p_hvac)
        return obs, reward, {"heat_flows": dict(zip(HEAT_FLOW_NAMES, totals)),
                             "applied_action": np.array([action[0], action[1], *flows]),
                             "signals": signals}

    def _zone_step(self, i, setpoint, flow, t_out, loading, state, dt):
        """Integrate zone ``i`` over ``dt`` s.

        The supply branch and the servers' regime (starved share, curve branch) are those of
        the start of the step; a supply or curve branch that differs at the end is resolved
        with one-minute sub-steps, each with the regime of its own start.
        Returns the end state, the interval-average state, the interval-average heat rates of
        :func:`zone_heat_rates` and the regime held.
        """
        p = self.params
        zone = p.zones[i]
        reached = _supply_reaches_setpoint(p, zone, setpoint, flow, state[0], t_out)
        varies = self._regime_varies
        held = (_server_regime(p, zone, setpoint, flow, state[0], t_out, loading, reached)
                if varies else _FIXED_REGIME)
        end, avg = self._exact(i, setpoint, flow, t_out, loading, reached, held, state, dt)
        if (_supply_reaches_setpoint(p, zone, setpoint, flow, end[0], t_out) == reached
                and (not varies or _server_regime(p, zone, setpoint, flow, end[0], t_out,
                                                  loading, reached)[1] == held[1])):
            return end, avg, self._average_rates(zone, setpoint, flow, t_out, loading, reached,
                                                 held, avg), held
        n_sub = int(round(dt / 60.0))
        sums = [0.0] * (2 + len(HEAT_FLOW_NAMES) + 1)
        for _ in range(n_sub):
            sub_reached = _supply_reaches_setpoint(p, zone, setpoint, flow, state[0], t_out)
            sub_held = (_server_regime(p, zone, setpoint, flow, state[0], t_out, loading,
                                       sub_reached) if varies else _FIXED_REGIME)
            state, sub_avg = self._exact(i, setpoint, flow, t_out, loading, sub_reached,
                                         sub_held, state, dt / n_sub)
            rates = self._average_rates(zone, setpoint, flow, t_out, loading, sub_reached,
                                        sub_held, sub_avg)
            sums = [s + v for s, v in zip(sums, (*sub_avg, *rates))]
        means = [s / n_sub for s in sums]
        return state, tuple(means[:2]), tuple(means[2:]), held

    def _average_rates(self, zone, setpoint, flow, t_out, loading, reached, held, avg):
        """Interval-average heat rates: affine in the state within a branch, so exact."""
        p = self.params
        t_supply = (setpoint if reached
                    else minimum_outdoor_air_supply(p, zone, flow, avg[0], t_out))
        return zone_heat_rates(p, zone, avg[0], avg[1], t_supply, flow, t_out, loading,
                               held=held)

    def _exact(self, i, setpoint, flow, t_out, loading, reached, held, state, dt):
        """One exact step of zone ``i`` in a fixed supply branch and server regime; caches
        the step operator."""
        p = self.params
        zone = p.zones[i]
        key = (i, flow, reached, held, dt)  # A depends on these only (see _affine_zone)
        operator = self._operators.get(key)
        if operator is None:
            A, b = _affine_zone(p, zone, setpoint, flow, t_out, loading, reached, held)
            if len(self._operators) > 4096:
                self._operators.clear()
            operator = self._operators[key] = _step_operator(A, dt)
        else:
            b = _zone_rhs(p, zone, 0.0, 0.0, setpoint, flow, t_out, loading, reached, held)
        return _apply_step(operator, b, state)

    def stored_energy(self) -> float:
        """Heat stored in both zones' air and internal mass relative to 0 °C, J."""
        p = self.params
        e = 0.0
        for i, zone in enumerate(p.zones):
            e += p.air_capacity(zone) * self._x[2 * i] + zone.mass_capacity * self._x[2 * i + 1]
        return float(e)

    # --------------------------------------------------------------------------- model
    def model(self, mismatch: float = 0.0, seed: int | None = None) -> PlantModel:
        """Casadi model of this plant: ``dx/dt = f(x, u, d)`` in K/s, ``y = h(x, u, d)``.

        Parameters
        ----------
        mismatch : float
            Relative half-width of a uniform perturbation of each uncertain parameter
            (:attr:`DataCenterParams.UNCERTAIN_SHARED`, :attr:`DataCenterParams.UNCERTAIN_ZONE`);
            0 gives the plant's own parameters.
        seed : int, optional
            Seed of the perturbation.

        Returns
        -------
        PlantModel
            States ``[T_air_west, T_mass_west, T_air_east, T_mass_east]`` (°C), inputs as the
            action, disturbances ``[T_out (°C), T_dew (°C), L_west (-), L_east (-)]``, outputs
            as the observation; nominal point: 15 °C outdoors, CPU loading 0.8, 7 kg/s per
            zone (at most 0.9 of a fan's maximum, so that the flow stays an input) and the
            supply set point that holds 23.5 °C. A flow above a fan's maximum is capped.
        """
        checks.number(mismatch, "mismatch")
        p = self.params
        if mismatch > 0:
            p = p.perturbed(mismatch, np.random.default_rng(seed))
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 4)
        d = ca.SX.sym("d", 4)
        ops = _SymbolicOps
        dx, y_ite, y_hvac = [], 0, 0
        y_hvac = plant_power(p, d[0], ops)
        for i, zone in enumerate(p.zones):
            flow = applied_flow(p, zone, u[2 + i], ops)
            ts = supply_air_temperature(p, zone, u[i], flow, x[2 * i], d[0], ops)
            d_air, d_mass, flows = zone_derivatives(p, zone, x[2 * i], x[2 * i + 1], ts,
                                                    flow, d[0], d[2 + i], ops)
            dx += [d_air, d_mass]
            y_ite += flows["ite"] + zone.lights_power
            y_hvac += hvac_power(p, zone, u[i], flow, x[2 * i], d[0], d[1], ops)
        f = ca.Function("f", [x, u, d], [ca.vertcat(*dx)], ["x", "u", "d"], ["dx"])
        h = ca.Function("h", [x, u, d], [ca.vertcat(d[0], x[0], x[2], y_ite, y_hvac)],
                        ["x", "u", "d"], ["y"])
        x0, u0, d0 = self._nominal_point(p)
        return PlantModel(f=f, h=h, state_names=self.state_names,
                          input_names=self.plant_spec.action_names,
                          disturbance_names=self.disturbance_names,
                          output_names=self.plant_spec.observation_names,
                          state_units=("degC",) * 4, disturbance_units=self.disturbance_units,
                          x0=x0, u0=u0, d0=d0, time_unit=1.0, params=p.flat(),
                          measured_states=(0, 2))

    def _nominal_point(self, p: DataCenterParams):
        """Equilibrium at 15 °C outdoors, loading 0.8 and 7 kg/s (≤ 0.9 ṁ_max), holding 23.5 °C.

        The set point is found by bisection: the equilibrium zone temperature rises
        monotonically with it.
        """
        d0 = np.array([15.0, 8.0, 0.8, 0.8])
        target = 23.5
        u0, x0 = np.zeros(4), np.zeros(4)
        for i, zone in enumerate(p.zones):
            request = min(7.0, 0.9 * p.max_flow(zone))
            flow = applied_flow(p, zone, request)
            lo, hi = 0.0, target
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                t_air, _ = _equilibrium(p, zone, mid, flow, d0[0], d0[2 + i])
                lo, hi = (mid, hi) if t_air < target else (lo, mid)
            u0[i], u0[2 + i] = 0.5 * (lo + hi), request
            x0[2 * i], x0[2 * i + 1] = _equilibrium(p, zone, u0[i], flow, d0[0], d0[2 + i])
        return x0, u0, d0
