"""The single-zone VAV air handler of the literature (Zhang et al., BuildSys '19, eq. 1).

A variable-air-volume fan moves air through a chilled-water coil into one thermal zone; 25 % of
the coil's inlet air is outdoor air, 75 % is return air from the zone. The controls are the air
flow ``f`` (cfm) and the chilled-water flow ``gpm``; the states are the supply-air temperature
``T2``, the zone temperature ``T3`` and the zone humidity ratio ``W3``. The model keeps the
literature's US customary units and writes time in *hours* inside the ODE, so flows given per
minute carry a factor 60. Three corrections to the printed equation (the paper's eq. 1,
§3.1), found by unit analysis, are applied: the zone load term is ``(Qo - hfg Mo)/(rho Cp
Vs)``, the flow terms carry the factor 60, and ``hw`` is the enthalpy of *liquid* water.

Equations (time in hours, ``a`` = outdoor-air fraction 0.25)::

    dT3/dt = 60 f/Vs (T2 - T3) - 60 hfg f/(Cp Vs) (Ws - W3) + (Qo - hfg Mo)/(rho Cp Vs)
    dW3/dt = 60 f/Vs (Ws - W3) + Mo/(rho Vs)
    dT2/dt = 60 f/Vhe ((a To + (1 - a) T3) - T2)
             - 60 f hw/(Cp Vhe) ((a Wo + (1 - a) W3) - Ws) - q_gpm gpm/(rho Cp Vhe)

The coil time constant ``Vhe/(60 f)`` is milliseconds while the zone's is minutes, so the ODE is
stiff; it is integrated with CVODES (BDF, Newton, dense direct solver) built once per plant.

Nominal parameters (``NOMINAL_PARAMS``; "literature" values are nominal values of the
literature the paper's eq. 1 comes from, taken from secondary sources and not checked
against the original)::

    name             value        unit              source / reasoning
    rho              0.074        lb/ft^3           air density; literature
    cp               0.24         Btu/(lb degF)     specific heat of air; literature
    hfg              1060         Btu/lb            latent heat of water vapour; literature
    Vs               58464        ft^3              zone volume; literature
    Vhe              2.0          ft^3              coil air volume; chosen: Vhe/(60 f*) = 7 ms
    Ws               0.007        lb/lb             supply-air humidity ratio; literature
    hw               20           Btu/lb            enthalpy of liquid condensate (~52 degF,
                                                    h = T - 32 Btu/lb); literature corrected
    oa_fraction      0.25         -                 outdoor-air share of the coil inlet; paper
    q_gpm            6000         Btu/(h gpm)       coil duty per gpm: 500 Btu/(h gpm degF)
                                                    (8.33 lb/gal x 60 min/h) x 12 degF rise
    fan_design_flow  17000        cfm               fan design flow = nominal flow f*
    fan_design_dp    2.0          in. w.g.          fan total pressure at design; chosen
    fan_efficiency   0.6          -                 fan x motor x drive; chosen
    P_fan_design     6648         W                 derived: cfm in.wg/(6356 eta) hp x 745.7
    cop              4.5          W/W               chiller plant COP (0.78 kW/ton); chosen
    pump_design_flow 150          gpm               pump sized for the coil's full flow
    pump_design_head 60           ft                pump head at design; chosen
    pump_efficiency  0.65         -                 pump x motor; chosen
    P_pump_design    2607         W                 derived: gpm ft/(3960 eta) hp x 745.7

Nominal disturbances (literature): sensible load Qo = 289 897.52 Btu/h, moisture load Mo =
166.06 lb/h, outdoor air To = 85 degF and Wo = 0.018 lb/lb. The operating point is f* = 17 000 cfm
and T3* = 71 degF, which the closed-form equilibrium turns into T2* = 55.0 degF, W3* = 0.0092 lb/lb
and gpm* = 57.8 gpm (about 29 tons of cooling at 2 gpm/ton, consistent with the coil sizing).

>>> import plants
>>> env = plants.make("single-zone", days=1, load_profile=0.0, load_noise=0.0)
>>> obs, info = env.reset(seed=0)
>>> [round(float(v), 2) for v in obs[:2]]
[55.0, 71.0]
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .base import StatePlant
from .reward import RewardTerms
from .spec import PIDGains, PlantModel, PlantSpec

__all__ = ["SingleZonePlant", "NOMINAL_PARAMS", "UNCERTAIN_PARAMS", "NOMINAL_DISTURBANCE", "equilibrium"]

_W_PER_BTUH = 0.29307107       # 1 Btu/h in W
_W_PER_HP = 745.69987          # 1 mechanical horsepower in W
_FAN_HP_CONST = 6356.0         # cfm x in. w.g. per air horsepower
_PUMP_HP_CONST = 3960.0        # gpm x ft (of water) per water horsepower


def _fan_design_power(flow_cfm, dp_inwg, efficiency):
    """Electric fan power at its design point, W.

    Parameters
    ----------
    flow_cfm : float
        Design air flow, ft³/min.
    dp_inwg : float
        Fan total pressure at the design flow, inches of water gauge.
    efficiency : float
        Combined fan, motor and drive efficiency, dimensionless (0, 1].
    """
    return flow_cfm * dp_inwg / (_FAN_HP_CONST * efficiency) * _W_PER_HP


def _pump_design_power(flow_gpm, head_ft, efficiency):
    """Electric pump power at its design point, W.

    Parameters
    ----------
    flow_gpm : float
        Design water flow, gal/min.
    head_ft : float
        Pump head at the design flow, ft of water.
    efficiency : float
        Combined pump and motor efficiency, dimensionless (0, 1].
    """
    return flow_gpm * head_ft / (_PUMP_HP_CONST * efficiency) * _W_PER_HP


#: Nominal plant parameters (see the module docstring for units and sources).
NOMINAL_PARAMS: dict[str, float] = {
    "rho": 0.074, "cp": 0.24, "hfg": 1060.0, "Vs": 58464.0, "Vhe": 2.0, "Ws": 0.007,
    "hw": 20.0, "oa_fraction": 0.25, "q_gpm": 6000.0,
    "fan_design_flow": 17000.0, "fan_design_dp": 2.0, "fan_efficiency": 0.6,
    "P_fan_design": _fan_design_power(17000.0, 2.0, 0.6),
    "cop": 4.5,
    "pump_design_flow": 150.0, "pump_design_head": 60.0, "pump_efficiency": 0.65,
    "P_pump_design": _pump_design_power(150.0, 60.0, 0.65),
}

#: Parameters a model with ``mismatch > 0`` perturbs, in the order the random draws are made.
#: Air properties and the outdoor-air fraction are left exact: they are known to about 1 %.
UNCERTAIN_PARAMS: tuple[str, ...] = ("Vs", "Vhe", "hfg", "hw", "Ws", "q_gpm",
                                     "P_fan_design", "cop", "P_pump_design")

_STATE_NAMES = ("T2", "T3", "W3")
_STATE_UNITS = ("degF", "degF", "lb/lb")
_DIST_NAMES = ("Qo", "Mo", "To", "Wo")
_DIST_UNITS = ("Btu/h", "lb/h", "degF", "lb/lb")
_HEAT_FLOW_NAMES = ("supply_air", "latent", "load")

#: Nominal disturbances [Qo Btu/h, Mo lb/h, To degF, Wo lb/lb] (literature lineage, unverified).
NOMINAL_DISTURBANCE = np.array([289897.52, 166.06, 85.0, 0.018])
NOMINAL_FLOW = 17000.0         # f*, cfm (literature)
NOMINAL_ZONE_TEMP = 71.0       # T3*, degF: the comfort target

_LOAD_PEAK_HOUR = 15.0         # daily load profile peaks at 15:00 (mid-afternoon)


# --------------------------------------------------------------------------- the physics

def _zone_heat_flows(x, u, d, p):
    """Rates of energy into the zone air in its ``T3`` balance, Btu/h.

    Parameters
    ----------
    x : indexable of length 3
        State ``[T2 degF, T3 degF, W3 lb/lb]`` (numbers or casadi symbols).
    u : indexable of length 2
        Action ``[f cfm, gpm gal/min]``.
    d : indexable of length 4
        Disturbance ``[Qo Btu/h, Mo lb/h, To degF, Wo lb/lb]``.
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.

    Returns
    -------
    tuple
        ``(supply_air, latent, load)``: sensible heat carried by the supply air, the latent
        term of the literature model (``60 rho hfg f (W3 - Ws)``), and the net load
        ``Qo - hfg Mo``; their sum divided by ``rho Cp Vs`` is ``dT3/dt`` in degF/h.
    """
    T2, T3, W3 = x[0], x[1], x[2]
    f = u[0]
    Qo, Mo = d[0], d[1]
    mass_flow = 60.0 * p["rho"] * f             # lb/h; f is per minute, time is in hours
    supply_air = mass_flow * p["cp"] * (T2 - T3)
    latent = -mass_flow * p["hfg"] * (p["Ws"] - W3)
    load = Qo - p["hfg"] * Mo
    return supply_air, latent, load


def _rhs(x, u, d, p):
    """Time derivative of the state, per hour (the single place the ODE is written).

    Parameters
    ----------
    x, u, d : indexable
        State [degF, degF, lb/lb], action [cfm, gpm] and disturbance [Btu/h, lb/h, degF,
        lb/lb], numbers or casadi symbols (see :func:`_zone_heat_flows`).
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.

    Returns
    -------
    casadi.SX or casadi.DM
        ``[dT2/dt degF/h, dT3/dt degF/h, dW3/dt 1/h]`` as a column.
    """
    T2, T3, W3 = x[0], x[1], x[2]
    f, gpm = u[0], u[1]
    Mo, To, Wo = d[1], d[2], d[3]
    a = p["oa_fraction"]
    air_changes_zone = 60.0 * f / p["Vs"]       # 1/h
    air_changes_coil = 60.0 * f / p["Vhe"]      # 1/h; ~5e5 at f*, the stiff mode
    dT3 = sum(_zone_heat_flows(x, u, d, p)) / (p["rho"] * p["cp"] * p["Vs"])
    dW3 = air_changes_zone * (p["Ws"] - W3) + Mo / (p["rho"] * p["Vs"])
    # The coil sees mixed air; moisture condensed to Ws leaves as liquid with enthalpy hw,
    # and the chilled water removes q_gpm Btu/h per gpm (fixed water-side temperature rise).
    T_mix = a * To + (1.0 - a) * T3
    W_mix = a * Wo + (1.0 - a) * W3
    dT2 = (air_changes_coil * (T_mix - T2)
           - air_changes_coil * p["hw"] / p["cp"] * (W_mix - p["Ws"])
           - p["q_gpm"] * gpm / (p["rho"] * p["cp"] * p["Vhe"]))
    return ca.vertcat(dT2, dT3, dW3)


def _powers(u, p):
    """Electric powers of the fan and of the chilled-water side, W.

    Parameters
    ----------
    u : indexable of length 2
        Action ``[f cfm, gpm gal/min]``.
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.

    Returns
    -------
    tuple
        ``(P_fan, P_chw)``. The fan follows the cubic fan law through its design point; the
        chilled-water power is the chiller's (coil duty / COP) plus a pump on the cubic law.
    """
    f, gpm = u[0], u[1]
    P_fan = p["P_fan_design"] * (f / p["fan_design_flow"]) ** 3
    P_chiller = p["q_gpm"] * gpm * _W_PER_BTUH / p["cop"]
    P_pump = p["P_pump_design"] * (gpm / p["pump_design_flow"]) ** 3
    return P_fan, P_chiller + P_pump


def _outputs(x, u, d, p):
    """Instantaneous observations ``[T2, T3, W3, P_fan, P_chw]`` (degF, degF, lb/lb, W, W).

    Parameters
    ----------
    x, u, d : indexable
        State, action and disturbance as in :func:`_rhs`.
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.
    """
    P_fan, P_chw = _powers(u, p)
    return ca.vertcat(x[0], x[1], x[2], P_fan, P_chw)


def equilibrium(params=None, flow=NOMINAL_FLOW, zone_temp=NOMINAL_ZONE_TEMP,
                disturbance=NOMINAL_DISTURBANCE):
    """Steady state at a given air flow and zone temperature, in closed form.

    ``dW3/dt = 0`` gives ``W3``, ``dT3/dt = 0`` gives ``T2`` (the latent terms cancel there),
    and ``dT2/dt = 0`` then gives the chilled-water flow.

    Parameters
    ----------
    params : Mapping[str, float], optional
        Parameters (default :data:`NOMINAL_PARAMS`).
    flow : float
        Air flow ``f``, cfm.
    zone_temp : float
        Zone temperature ``T3`` to hold, degF.
    disturbance : array_like of length 4
        ``[Qo Btu/h, Mo lb/h, To degF, Wo lb/lb]``.

    Returns
    -------
    x0 : numpy.ndarray
        ``[T2 degF, T3 degF, W3 lb/lb]``.
    u0 : numpy.ndarray
        ``[f cfm, gpm gal/min]``.
    """
    p = NOMINAL_PARAMS if params is None else params
    Qo, Mo, To, Wo = (float(v) for v in disturbance)
    a = p["oa_fraction"]
    mass_flow = 60.0 * p["rho"] * flow                       # lb/h
    W3 = p["Ws"] + Mo / mass_flow
    T2 = zone_temp - Qo / (mass_flow * p["cp"])
    coil_duty = mass_flow * (p["cp"] * (a * To + (1.0 - a) * zone_temp - T2)
                             - p["hw"] * (a * Wo + (1.0 - a) * W3 - p["Ws"]))   # Btu/h
    return np.array([T2, zone_temp, W3]), np.array([flow, coil_duty / p["q_gpm"]])


_X0, _U0 = equilibrium()


# --------------------------------------------------------------------------- casadi objects

def _model_functions(p):
    """casadi ``f(x, u, d)`` (per hour) and ``h(x, u, d)`` for parameters ``p``.

    Parameters
    ----------
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.
    """
    x, u, d = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("d", 4)
    f = ca.Function("single_zone_f", [x, u, d], [_rhs(x, u, d, p)],
                    ["x", "u", "d"], ["dxdt"])
    h = ca.Function("single_zone_h", [x, u, d], [_outputs(x, u, d, p)],
                    ["x", "u", "d"], ["y"])
    return f, h


def _step_integrator(p, duration_h):
    """CVODES integrator over one control interval, with powers and heat flows as quadratures.

    The integrator's parameter vector is ``[u; d]`` (held constant over the interval); its
    quadratures are ``[P_fan W, P_chw W, supply_air, latent, load Btu/h]`` integrated over time
    in hours, so dividing by ``duration_h`` gives exact interval averages.

    Parameters
    ----------
    p : Mapping[str, float]
        Parameters, see :data:`NOMINAL_PARAMS`.
    duration_h : float
        Length of the interval, h.
    """
    x, u, d = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("d", 4)
    quad = ca.vertcat(*_powers(u, p), *_zone_heat_flows(x, u, d, p))
    dae = {"x": x, "p": ca.vertcat(u, d), "ode": _rhs(x, u, d, p), "quad": quad}
    opts = {
        # Stiff: a millisecond coil against a minutes-long zone calls for BDF with Newton
        # iterations on a dense direct linear solve (the Jacobian is only 3 x 3).
        "linear_multistep_method": "bdf",
        "nonlinear_solver_iteration": "newton",
        "newton_scheme": "direct",
        # reltol bounds temperature error to ~1e-6 degF; abstol is far below W3 ~ 1e-2.
        "reltol": 1e-8,
        "abstol": 1e-10,
        "max_num_steps": 20000,
        "disable_internal_warnings": True,
    }
    return ca.integrator("single_zone_step", "cvodes", dae, 0.0, duration_h, opts)


# --------------------------------------------------------------------------- the plant

class SingleZonePlant(StatePlant):
    """Single-zone VAV air handler with a chilled-water coil, as a gymnasium environment.

    One step is 60 s. Observations are ``[T2 degF, T3 degF, W3 lb/lb, P_fan W, P_chw W]``: the
    temperatures and humidity at the end of the step, the powers averaged over it. Actions are
    absolute ``[f cfm, gpm gal/min]``. Disturbances are ``[Qo Btu/h, Mo lb/h, To degF, Wo
    lb/lb]``, one row per step, drawn at ``reset`` from the env's seeded generator.

    Parameters
    ----------
    days : float
        Episode length, days (default 1).
    start_day : int
        Day of the year the episode starts at midnight, 0 = 1 January (default 0); only used
        with weather.
    city : str, optional
        Bundled weather of a city (see :mod:`plants.weather`) for To and Wo.
    weather : str or os.PathLike, optional
        Path of an EPW file for To and Wo. With neither ``city`` nor ``weather`` the outdoor
        air stays at its nominal 85 degF and 0.018 lb/lb.
    load_profile : float
        Relative amplitude, dimensionless in [0, 1), of a daily cosine on Qo and Mo peaking at
        15:00 (default 0.1).
    load_noise : float
        Relative standard deviation, dimensionless >= 0, of independent white noise on Qo and
        Mo, drawn per step (default 0.02).
    load_step : tuple of (float, float), optional
        ``(time_h, fraction)``: from ``time_h`` hours after the start of the episode on, Qo is
        multiplied by ``1 + fraction`` (fraction > -1). Default ``None``, no step.

    Raises
    ------
    TypeError
        If an unknown option is given.
    ValueError
        If an option is out of range.

    Notes
    -----
    Seeding is gymnasium's: ``reset(seed=...)``; the load noise comes from ``env.np_random``.
    The plant always uses :data:`NOMINAL_PARAMS`; :meth:`model` may hand out perturbed ones.
    Reward per step (degF, W): ``exp(-0.5 (T3 - 71)^2) - 0.1 dist(T3, [69, 73]) - 1e-5 (P_fan +
    P_chw)``, the paper's code with this plant's comfort band.
    """

    plant_spec = PlantSpec(
        name="single-zone",
        control_interval=60.0,
        observation_names=("T2", "T3", "W3", "P_fan", "P_chw"),
        observation_units=("degF", "degF", "lb/lb", "W", "W"),
        action_names=("f", "gpm"),
        action_units=("cfm", "gpm"),
        # f: 4 000 cfm keeps 1 000 cfm of outdoor air (0.25 share) as a ventilation floor and
        # ~4 air changes/h; 30 000 cfm (31 ACH, 1.8 f*) covers peak load with a warm supply.
        # gpm: 150 gpm = 75 tons, 2.6 x gpm*, covers the load step, the daily peak, hot
        # weather and the largest air flow (about 100 gpm) with margin.
        action_low=(4000.0, 0.0),
        action_high=(30000.0, 150.0),
        # Per 60 s: 1 000 cfm (6 % of f*) avoids duct-pressure swings of a VAV system and
        # still crosses the range in under half an hour; 10 gpm is a valve stroke of 0-150 in
        # 15 min, quick against the 14 min time constant of the zone.
        action_max_change=(1000.0, 10.0),
        comfort_band={"T3": (69.0, 73.0)},
        comfort_target={"T3": 71.0},
        # nominal: the A1 envelope of the data center (15-32 degC) in degF, so exploration
        # defaults read the same on both families; an office would choose a tighter one
        allowable_band={"T3": (59.0, 89.6)},
        nominal_action=tuple(float(v) for v in _U0),
        kpi_columns=("daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh",
                     "comfort_violation_kh", "clipped_steps", "decision_ms_mean",
                     "decision_ms_p95", "tdis_tot", "time_rat", "train_env_steps"),
        power_observations=("P_fan", "P_chw"),
        reference_power=None,
        control_loops=(("T3", "gpm", -1),),
        description="Single-zone VAV air handler with chilled-water coil (literature ODE, "
                    "degF / Btu/h / cfm / gpm)",
        observation_timing="end",       # instantaneous sensors
        # The zone gain is ~-1.3 degF/gpm with a 14-min time constant and 1-min steps, so
        # Kp 1.5 gpm/degF and Ki 0.05 gpm/(degF·step) (integral time 30 min).
        pid_gains=PIDGains(kp=1.5, ki=0.05, kd=0.0),
        # The zone's sensible and moisture loads: no sensor reads them (To, Wo are weather).
        unmeasured_disturbances=("Qo", "Mo"),
        disturbance_names=_DIST_NAMES,
        planning_horizon_steps=30,      # 30 min of 1-min steps: twice the zone time constant
    )

    disturbance_names = _DIST_NAMES
    disturbance_units = _DIST_UNITS
    state_names = _STATE_NAMES
    #: The paper code's reward in degF and W: ``exp(-0.5 (T3 - 71)²) - 0.1 dist(T3,
    #: [69, 73]) - 1e-5 P`` (see :mod:`plants.reward`).
    _reward = RewardTerms.from_spec(plant_spec)

    def __init__(self, *, days: float = 1.0, start_day: int = 0, city: str | None = None,
                 weather=None, load_profile: float = 0.1, load_noise: float = 0.02,
                 load_step=None):
        self.load_profile = _check_fraction("load_profile", load_profile, upper=1.0)
        self.load_noise = _check_fraction("load_noise", load_noise, upper=np.inf)
        self.load_step = _check_load_step(load_step)
        # One hour of look-ahead so an MPC near the end of the episode still sees a horizon.
        super().__init__(days=days, start_day=start_day,
                         lookahead_steps=int(round(3600.0 / self.plant_spec.control_interval)))
        self._params = dict(NOMINAL_PARAMS)
        self._dt_h = self.plant_spec.control_interval / 3600.0
        self._integrator = _step_integrator(self._params, self._dt_h)   # built once, reused
        self._h = _model_functions(self._params)[1]
        self._outdoor = self._load_outdoor(city, weather)
        self._x = _X0.copy()

    def _load_outdoor(self, city, weather):
        """Outdoor ``(To degF, Wo lb/lb)`` per step, or ``None`` for the constant nominal air."""
        if city is None and weather is None:
            return None
        from . import weather as weather_module      # only needed with weather
        w = weather_module.load(city=city, weather=weather)
        args = (self.start_day, self.n_steps, self.plant_spec.control_interval,
                self.lookahead_steps)
        To = np.asarray(w.sample("dry_bulb", *args), dtype=float) * 1.8 + 32.0   # degC->degF
        Wo = np.asarray(w.sample("humidity_ratio", *args), dtype=float)   # kg/kg == lb/lb
        return To, Wo

    # ------------------------------------------------------------------ PlantEnv hooks
    def _draw_disturbances(self, rng):
        """Disturbance table ``(n_steps + lookahead_steps, 4)`` in [Btu/h, lb/h, degF, lb/lb].

        Parameters
        ----------
        rng : numpy.random.Generator
            The env's seeded generator; the load noise is drawn from it.
        """
        n = self.n_steps + self.lookahead_steps
        k = np.arange(n)
        interval_h = self.plant_spec.control_interval / 3600.0
        # The profile is taken at mid-interval, like the weather samples.
        hour_of_day = ((k + 0.5) * interval_h) % 24.0
        profile = 1.0 + self.load_profile * np.cos(2 * np.pi * (hour_of_day - _LOAD_PEAK_HOUR)
                                                   / 24.0)
        noise = 1.0 + self.load_noise * rng.standard_normal((n, 2))   # always drawn: same stream
        Qo = NOMINAL_DISTURBANCE[0] * np.maximum(profile * noise[:, 0], 0.0)
        Mo = NOMINAL_DISTURBANCE[1] * np.maximum(profile * noise[:, 1], 0.0)
        if self.load_step is not None:
            time_h, fraction = self.load_step
            Qo = np.where(k * interval_h >= time_h - 1e-9, Qo * (1.0 + fraction), Qo)
        if self._outdoor is None:
            To = np.full(n, NOMINAL_DISTURBANCE[2])
            Wo = np.full(n, NOMINAL_DISTURBANCE[3])
        else:
            To, Wo = self._outdoor
        return np.column_stack([Qo, Mo, To, Wo])

    def _initial_state(self, rng):
        """The nominal equilibrium ``[T2, T3, W3]`` (degF, degF, lb/lb); ``rng`` is unused."""
        return _X0.copy()

    def _observe_initial(self):
        """Instantaneous observation at reset, with the nominal action and the first disturbance."""
        return np.asarray(self._h(self._x, self._last_action, self._d[0]), dtype=float).ravel()

    def _advance(self, action, d):
        """Integrate one 60 s interval from ``self._x``.

        Parameters
        ----------
        action : numpy.ndarray
            ``[f cfm, gpm gal/min]``, already within bounds.
        d : numpy.ndarray
            ``[Qo Btu/h, Mo lb/h, To degF, Wo lb/lb]`` for this interval.

        Returns
        -------
        tuple
            ``(obs, reward, extra)``; ``extra["heat_flows"]`` maps ``supply_air``, ``latent``
            and ``load`` to their interval-average rate into the zone, Btu/h.
        """
        try:
            res = self._integrator(x0=self._x, p=np.concatenate([action, d]))
        except RuntimeError as err:
            raise RuntimeError(f"single-zone: CVODES failed in step {self._k} from state "
                               f"T2, T3, W3 = {self._x.tolist()} with action {action.tolist()} "
                               f"and disturbance {d.tolist()}: {err}") from err
        x_end = np.asarray(res["xf"], dtype=float).ravel()
        if not np.all(np.isfinite(x_end)):
            raise RuntimeError(f"single-zone: CVODES returned a non-finite state {x_end.tolist()}"
                               f" in step {self._k} from state {self._x.tolist()}")
        average = np.asarray(res["qf"], dtype=float).ravel() / self._dt_h
        self._x = x_end
        P_fan, P_chw = average[0], average[1]
        obs = np.array([x_end[0], x_end[1], x_end[2], P_fan, P_chw])
        extra = {"heat_flows": dict(zip(_HEAT_FLOW_NAMES, (float(v) for v in average[2:])))}
        return obs, self._reward.value((x_end[1],), P_fan + P_chw), extra

    # ------------------------------------------------------------------ public helpers
    def stored_energy(self) -> float:
        """Sensible energy of the zone air, ``rho Cp Vs T3``, Btu (relative to 0 degF).

        Its change over an episode equals the time integral of ``info["heat_flows"]``.
        """
        p = self._params
        return float(p["rho"] * p["cp"] * p["Vs"] * self._x[1])

    def model(self, mismatch: float = 0.0, seed: int | None = None) -> PlantModel:
        """The plant's physics as casadi functions, optionally with wrong parameters.

        Parameters
        ----------
        mismatch : float
            Relative parameter error, dimensionless in [0, 1): each of
            :data:`UNCERTAIN_PARAMS` is scaled by ``1 + mismatch * U(-1, 1)``. 0 (default)
            gives the plant's own parameters. The plant itself is never changed.
        seed : int, optional
            Seed of ``numpy.random.default_rng`` for the perturbation.

        Returns
        -------
        PlantModel
            ``f`` gives ``dx/dt`` per hour (``time_unit`` = 3600 s); ``h`` gives the
            instantaneous observations; ``x0, u0, d0`` is the model's own equilibrium at
            f* = 17 000 cfm, T3* = 71 degF and the nominal disturbance.
        """
        mismatch = _check_fraction("mismatch", mismatch, upper=1.0)
        params = dict(NOMINAL_PARAMS)
        if mismatch > 0.0:
            draws = np.random.default_rng(seed).uniform(-1.0, 1.0, len(UNCERTAIN_PARAMS))
            for name, z in zip(UNCERTAIN_PARAMS, draws):
                params[name] *= 1.0 + mismatch * z
        f, h = _model_functions(params)
        x0, u0 = equilibrium(params)
        return PlantModel(
            f=f, h=h,
            state_names=_STATE_NAMES, input_names=self.plant_spec.action_names,
            disturbance_names=_DIST_NAMES, output_names=self.plant_spec.observation_names,
            state_units=_STATE_UNITS, disturbance_units=_DIST_UNITS,
            x0=x0, u0=u0, d0=NOMINAL_DISTURBANCE.copy(),
            time_unit=3600.0, params=params, measured_states=(0, 1, 2),
        )


# --------------------------------------------------------------------------- option checks

def _check_fraction(name, value, upper):
    """``value`` as a float in ``[0, upper)``, else ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (0.0 <= v < upper):
        raise ValueError(f"{name} must be in [0, {upper:g}), got {value!r}")
    return v


def _check_load_step(load_step):
    """``None`` or ``(time_h >= 0, fraction > -1)`` as floats, else ``ValueError``."""
    if load_step is None:
        return None
    try:
        time_h, fraction = (float(v) for v in load_step)
    except (TypeError, ValueError):
        raise ValueError(f"load_step must be None or (time_h, fraction), got {load_step!r}"
                         ) from None
    if not (np.isfinite(time_h) and time_h >= 0.0 and np.isfinite(fraction) and fraction > -1.0):
        raise ValueError(f"load_step needs time_h >= 0 and fraction > -1, got {load_step!r}")
    return time_h, fraction
