"""The two-zone data center of the paper as a fast physics model (the toolkit's default plant).

It follows the EnergyPlus example ``2ZoneDataCenterHVAC_wEconomizer`` the paper used: two
zones (West 232 m², East 259 m², 4.07 m high) full of air-cooled IT equipment whose CPU and
fan power rise with the inlet air temperature; each zone has its own air loop (outdoor-air
economizer, direct and indirect evaporative coolers, a DX coil in the West and a chilled-water
coil on a chiller in the East, a variable-volume supply fan). The controller sets each loop's
supply-air temperature set point and supply-fan mass flow every 15 minutes.

Each zone is two thermal capacities (zone air and internal mass) coupled to the supply air, the
IT heat, the envelope and each other. For a given action and disturbance the zone equations are
affine in the state, so one control step is integrated *exactly* (matrix exponential of the 2×2
system in closed form, with exact interval averages); the only nonlinearity, the supply air
falling below its set point when even minimum-outdoor-air mixing is too cold, switches to
one-minute sub-steps when it changes within a step. The same equations, written once in
:func:`zone_derivatives`, :func:`supply_air_temperature` and :func:`hvac_power`, are evaluated on
floats by the simulator and on casadi symbols by :meth:`DataCenterPlant.model`.

Parameters marked "nominal" are engineering choices (documented with their reasoning); the
others come from the EnergyPlus example (FACTS.md §2). The plant's defaults are the nominal
values with the uncertain ones fitted to EnergyPlus (``benchmarks/calibrate.py``; values and
provenance in ``plants/data/datacenter_calibration.json``).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from . import weather as weather_data
from .base import PlantEnv, reject_unknown_options
from .spec import PlantModel, PlantSpec

__all__ = ["DataCenterPlant", "DataCenterParams", "ZoneParams", "cpu_loading_schedule",
           "zone_heat_rates", "zone_derivatives", "supply_air_temperature", "hvac_power",
           "ite_power", "CALIBRATION_FILE"]

# ---------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class ZoneParams:
    """Physical parameters of one data-center zone and its air loop.

    Attributes
    ----------
    floor_area : float
        Floor area, m² (EnergyPlus example: West 15.24 × 15.24 m, East 17.0 × 15.24 m).
    height : float
        Ceiling height, m (example: 4.07 m).
    envelope_ua : float
        Conductance of exterior walls and roof to outdoor air, W/K. Nominal: three exterior
        walls at U = 0.5 W/(m²·K) plus the roof at U = 0.3 W/(m²·K).
    mass_capacity : float
        Heat capacity of the internal mass (racks, raised floor, slab surface layer), J/K.
        Nominal: 40 kJ/(m²·K) of floor area.
    mass_conductance : float
        Convective conductance between zone air and internal mass, W/K. Nominal: 3 W/(m²·K)
        over a surface of twice the floor area.
    ite_power_density : float
        Design IT electric power per floor area, W/m² (example: 200 W/m²).
    cooling_cop : float
        Rated COP of the cooling coil: the West DX coil's gross rated COP 3.0; the East
        chilled-water coil's chiller nominal COP 5.0 (example values).
    cooling_aux_fraction : float
        Pumps and cooling-tower fans as a fraction of compressor power (nominal: 0 for the DX
        coil, 0.3 for the chilled-water plant).
    lights_power : float
        Lighting power, W (the example's ~284 W split by floor area), heat to the zone.
    air_capacity_multiplier : float
        Effective heat capacity of the zone air relative to the air alone (1 = the air; above
        1 lumps in the return plenum and furnishings, as EnergyPlus's zone capacitance
        multiplier does).
    """

    floor_area: float
    height: float
    envelope_ua: float
    mass_capacity: float
    mass_conductance: float
    ite_power_density: float
    cooling_cop: float
    cooling_aux_fraction: float
    lights_power: float
    air_capacity_multiplier: float = 1.0

    @property
    def volume(self) -> float:
        """Zone air volume, m³."""
        return self.floor_area * self.height

    @property
    def ite_design_power(self) -> float:
        """Design IT electric power input (CPU + ITE fans, before the UPS), W."""
        return self.ite_power_density * self.floor_area


def _zone(width: float, depth: float, cop: float, aux: float, lights: float) -> ZoneParams:
    height = 4.07
    area = width * depth
    walls = (2 * width + depth) * height        # three exterior walls; the fourth is shared
    return ZoneParams(floor_area=area, height=height, envelope_ua=0.5 * walls + 0.3 * area,
                      mass_capacity=40e3 * area, mass_conductance=3.0 * 2 * area,
                      ite_power_density=200.0, cooling_cop=cop, cooling_aux_fraction=aux,
                      lights_power=lights)


@dataclass(frozen=True)
class DataCenterParams:
    """Parameters shared by both zones, and the two zones.

    Attributes
    ----------
    air_density : float
        Moist air density, kg/m³ (1.2, near sea level at 20 °C).
    air_cp : float
        Specific heat of moist air, J/(kg·K) (1006).
    cpu_fraction : float
        Share of ITE design power drawn by CPUs; the rest (0.4, the example's design fan power
        input fraction) by ITE fans.
    cpu_curve : tuple of float
        CPU power factor ``c0 + c1·L + c2·T_in`` (L CPU loading, T_in inlet °C); the example's
        biquadratic "Data Center Servers Power fLoadTemp": (-1.0, 1.0, 0.06667).
    ite_fan_curve : tuple of float
        ITE air-flow factor ``c0 + c1·L + c2·T_in``, "Data Center Servers Airflow fLoadTemp":
        (-1.4, 0.9, 0.1); ITE fan power is linear in it ("ECM FanPower fFlow").
    ups_efficiency : float
        Electric power supply efficiency (0.9, constant curve); losses go to the zone.
    recirculation_fraction : float
        Share of hot zone air recirculated to the IT inlet (0.1):
        ``T_in = (1 - r)·T_supply + r·T_zone`` (the example's AdjustedSupply connection).
    fan_pressure_rise : float
        Supply-fan total pressure rise, Pa (300).
    fan_efficiency : float
        Supply-fan total efficiency (0.7); the motor is in the air stream, so all fan power
        heats the supply air.
    fan_design_flow : float
        Supply-fan design mass flow, kg/s (nominal: 10, the action's upper bound).
    min_outdoor_air_fraction : float
        Economizer minimum outdoor-air fraction of the supply flow (nominal 0: a data center
        has no occupants to ventilate, so the damper closes fully when outdoor air is not
        wanted). Keep it small: with cold outdoor air, a large minimum makes the supply colder
        than its set point, and because IT power falls with inlet temperature (8 % of design
        per K) that regime is thermally unstable in this model, as in EnergyPlus.
    dec_effectiveness, iec_effectiveness : float
        Direct (0.7) and indirect (0.72 dry-bulb) evaporative cooler effectiveness.
    evaporative_power_ratio : float
        Pump and secondary-fan electric power per W of evaporative cooling (nominal 0.02).
    cop_temperature_slope : float
        Relative COP gain per K of outdoor air below the rating point (nominal 0.02 /K).
    cop_rating_temperature : float
        Outdoor dry bulb at which the rated COP applies, °C (35, AHRI rating point).
    wet_bulb_depression_ratio : float
        Wet-bulb depression as a share of the dew-point depression (nominal 1/3, the
        "one-third rule"; error ≲ 1 K for 10–35 °C air).
    west, east : ZoneParams
        The two zones.
    """

    air_density: float = 1.2
    air_cp: float = 1006.0
    cpu_fraction: float = 0.6
    cpu_curve: tuple = (-1.0, 1.0, 0.06667)
    ite_fan_curve: tuple = (-1.4, 0.9, 0.1)
    ups_efficiency: float = 0.9
    recirculation_fraction: float = 0.1
    fan_pressure_rise: float = 300.0
    fan_efficiency: float = 0.7
    fan_design_flow: float = 10.0
    min_outdoor_air_fraction: float = 0.0
    dec_effectiveness: float = 0.7
    iec_effectiveness: float = 0.72
    evaporative_power_ratio: float = 0.02
    cop_temperature_slope: float = 0.02
    cop_rating_temperature: float = 35.0
    wet_bulb_depression_ratio: float = 1.0 / 3.0
    west: ZoneParams = field(default_factory=lambda: _zone(15.24, 15.24, 3.0, 0.0, 134.0))
    east: ZoneParams = field(default_factory=lambda: _zone(17.0, 15.24, 5.0, 0.3, 150.0))

    @property
    def zones(self) -> tuple:
        return (self.west, self.east)

    def air_capacity(self, zone: ZoneParams) -> float:
        """Effective heat capacity of a zone's air, J/K."""
        return self.air_density * self.air_cp * zone.volume * zone.air_capacity_multiplier

    # Parameters perturbed by ``model(mismatch=...)``: the uncertain, calibrated ones.
    UNCERTAIN_SHARED = ("recirculation_fraction", "fan_efficiency", "evaporative_power_ratio",
                        "cop_temperature_slope")
    UNCERTAIN_ZONE = ("envelope_ua", "mass_capacity", "mass_conductance", "cooling_cop",
                      "cooling_aux_fraction")

    def perturbed(self, mismatch: float, rng: np.random.Generator) -> "DataCenterParams":
        """Copy with each uncertain parameter scaled by ``1 + mismatch·U(-1, 1)``."""
        def scale(value):
            return value * (1.0 + mismatch * rng.uniform(-1.0, 1.0))
        shared = {k: scale(getattr(self, k)) for k in self.UNCERTAIN_SHARED}
        zones = {name: replace(z, **{k: scale(getattr(z, k)) for k in self.UNCERTAIN_ZONE})
                 for name, z in (("west", self.west), ("east", self.east))}
        return replace(self, **shared, **zones)

    @classmethod
    def calibrated(cls) -> "DataCenterParams":
        """The parameters fitted to EnergyPlus (``benchmarks/calibrate.py``), or the nominal
        ones when no calibration file ships; provenance in :data:`CALIBRATION_FILE`."""
        return _load_calibration()

    def flat(self) -> dict:
        """All parameters as a flat ``{name: value}`` dict (zone entries prefixed)."""
        out = {}
        for key, value in asdict(self).items():
            if isinstance(value, dict):
                out.update({f"{key}.{k}": v for k, v in value.items()})
            elif isinstance(value, tuple):
                out.update({f"{key}[{i}]": v for i, v in enumerate(value)})
            else:
                out[key] = value
        return out


#: Fitted defaults of the embedded plant and their provenance (written by
#: ``benchmarks/calibrate.py --write``).
CALIBRATION_FILE = str(Path(__file__).with_name("data") / "datacenter_calibration.json")


@lru_cache(maxsize=1)
def _load_calibration() -> DataCenterParams:
    path = Path(CALIBRATION_FILE)
    if not path.exists():
        return DataCenterParams()
    payload = json.loads(path.read_text())["params"]
    zones = {k: ZoneParams(**payload.pop(k)) for k in ("west", "east")}
    payload = {k: tuple(v) if isinstance(v, list) else v for k, v in payload.items()}
    return DataCenterParams(**payload, **zones)


# ---------------------------------------------------------------- physics (written once)
#
# The functions below take plain floats or casadi symbols. ``ops`` supplies min, max and
# if-then-else for the type at hand, so the simulator and the symbolic model cannot drift apart.

class _FloatOps:
    # Conditional expressions: three times faster than the min/max builtins on two floats.
    fmin = staticmethod(lambda a, b: a if a < b else b)
    fmax = staticmethod(lambda a, b: a if a > b else b)

    @staticmethod
    def if_else(cond, a, b):
        return a if cond else b


class _SymbolicOps:
    fmin = staticmethod(ca.fmin)
    fmax = staticmethod(ca.fmax)
    if_else = staticmethod(ca.if_else)


def cpu_loading_schedule(hour_of_day):
    """The example's "Data Center CPU Loading Schedule": 0.5, 0.75, 1.0, 0.8 by time of day.

    Parameters
    ----------
    hour_of_day : array_like
        Hours since midnight, in [0, 24).

    Returns
    -------
    numpy.ndarray
        CPU loading fraction (-).
    """
    h = np.asarray(hour_of_day, dtype=float) % 24.0
    return np.select([h < 6.0, h < 8.0, h < 18.0], [0.5, 0.75, 1.0], 0.8)


def supply_fan_power(p: DataCenterParams, flow):
    """Supply-fan electric power with the cubic fan law, W, for mass flow ``flow`` (kg/s)."""
    design = p.fan_pressure_rise * p.fan_design_flow / (p.air_density * p.fan_efficiency)
    return design * (flow / p.fan_design_flow) ** 3


def minimum_outdoor_air_supply(p: DataCenterParams, flow, t_zone, t_out):
    """Supply temperature with the economizer at minimum outdoor air and no cooling, °C.

    It is the warmest supply the loop can deliver: return air (at zone temperature) mixed with
    the minimum outdoor air, plus the supply fan's heat.
    """
    x = p.min_outdoor_air_fraction
    return x * t_out + (1.0 - x) * t_zone + supply_fan_power(p, flow) / (flow * p.air_cp)


def supply_air_temperature(p: DataCenterParams, setpoint, flow, t_zone, t_out, ops=_FloatOps):
    """Temperature of the air delivered to a zone, °C.

    Every component follows the common set point, so the supply reaches it unless even
    minimum-outdoor-air mixing is colder (there is no heating coil): then it is that mix.
    """
    return ops.fmin(setpoint, minimum_outdoor_air_supply(p, flow, t_zone, t_out))


def ite_power(p: DataCenterParams, zone: ZoneParams, loading, t_inlet):
    """Electric power of one zone's IT equipment including UPS losses, W.

    Parameters
    ----------
    loading : float
        CPU loading fraction (-).
    t_inlet : float
        IT inlet air temperature, °C.
    """
    c = p.cpu_curve
    f = p.ite_fan_curve
    design = zone.ite_design_power
    cpu = p.cpu_fraction * design * (c[0] + c[1] * loading + c[2] * t_inlet)
    fans = (1.0 - p.cpu_fraction) * design * (f[0] + f[1] * loading + f[2] * t_inlet)
    return (cpu + fans) / p.ups_efficiency


def zone_heat_rates(p: DataCenterParams, zone: ZoneParams, t_air, t_mass, t_supply, flow,
                    t_out, loading):
    """Heat rates into a zone's air, W: ``(supply_air, ite, lights, envelope, to_mass)``.

    ``to_mass`` flows from the air into the internal mass. All are affine in the temperatures.
    """
    r = p.recirculation_fraction
    t_inlet = (1.0 - r) * t_supply + r * t_air
    return (flow * p.air_cp * (t_supply - t_air),
            ite_power(p, zone, loading, t_inlet),
            zone.lights_power,
            zone.envelope_ua * (t_out - t_air),
            zone.mass_conductance * (t_air - t_mass))


def zone_derivatives(p: DataCenterParams, zone: ZoneParams, t_air, t_mass, t_supply, flow,
                     t_out, loading):
    """Time derivatives of a zone's air and internal-mass temperatures, K/s.

    Parameters
    ----------
    t_air, t_mass : float
        Zone air and internal-mass temperatures, °C.
    t_supply : float
        Supply-air temperature (see :func:`supply_air_temperature`), °C.
    flow : float
        Supply-air mass flow, kg/s.
    t_out : float
        Outdoor dry bulb, °C.
    loading : float
        CPU loading fraction (-).

    Returns
    -------
    tuple
        ``(dT_air/dt, dT_mass/dt, heat_flows)`` with ``heat_flows`` mapping each heat source
        into the zone (supply air, IT equipment, lights, envelope) to its rate in W.
    """
    supply, ite, lights, envelope, to_mass = zone_heat_rates(p, zone, t_air, t_mass, t_supply,
                                                             flow, t_out, loading)
    d_air = (supply + ite + lights + envelope - to_mass) / p.air_capacity(zone)
    d_mass = to_mass / zone.mass_capacity
    flows = {"supply_air": supply, "ite": ite, "lights": lights, "envelope": envelope}
    return d_air, d_mass, flows


def _cop(p: DataCenterParams, zone: ZoneParams, t_out, ops):
    factor = 1.0 + p.cop_temperature_slope * (p.cop_rating_temperature - t_out)
    return zone.cooling_cop * ops.fmin(1.6, ops.fmax(0.5, factor))


def hvac_power(p: DataCenterParams, zone: ZoneParams, setpoint, flow, t_zone, t_out, t_dew,
               ops=_FloatOps):
    """Electric power of one zone's air loop, W: supply fan, evaporative coolers and coil.

    The economizer mixes outdoor and return air towards the set point less the fan heat; the
    direct and then the indirect evaporative cooler (secondary air: outdoor) take the air
    towards the wet bulb; the coil removes what is left above the set point.
    """
    fan = supply_fan_power(p, flow)
    fan_heat = fan / (flow * p.air_cp)
    x = p.min_outdoor_air_fraction
    mix_min = x * t_out + (1.0 - x) * t_zone
    target = setpoint - fan_heat
    t_mix = ops.if_else(t_out < t_zone, ops.fmin(mix_min, ops.fmax(target, t_out)), mix_min)
    t_fan = t_mix + fan_heat
    k = p.wet_bulb_depression_ratio
    wet_bulb_mixed = t_fan - k * ops.fmax(0.0, t_fan - t_dew)       # same moisture as outdoors
    wet_bulb_out = t_out - k * ops.fmax(0.0, t_out - t_dew)
    t_dec = ops.fmin(t_fan, ops.fmax(setpoint, t_fan - p.dec_effectiveness
                                     * (t_fan - wet_bulb_mixed)))
    t_iec = ops.fmin(t_dec, ops.fmax(setpoint, t_dec - p.iec_effectiveness
                                     * ops.fmax(0.0, t_dec - wet_bulb_out)))
    evaporative = p.evaporative_power_ratio * flow * p.air_cp * (t_fan - t_iec)
    coil_load = flow * p.air_cp * ops.fmax(0.0, t_iec - setpoint)
    coil = coil_load / _cop(p, zone, t_out, ops) * (1.0 + zone.cooling_aux_fraction)
    return fan + evaporative + coil


# -------------------------------------------------------------- exact step of one zone


def _supply_reaches_setpoint(p, setpoint, flow, t_air, t_out) -> bool:
    """True when the loop can deliver its set point (the usual branch of the supply model)."""
    return setpoint <= minimum_outdoor_air_supply(p, flow, t_air, t_out)


def _zone_rhs(p, zone, t_air, t_mass, setpoint, flow, t_out, loading, reached):
    """``(dT_air/dt, dT_mass/dt)`` in K/s with the supply branch fixed to ``reached``."""
    t_supply = setpoint if reached else minimum_outdoor_air_supply(p, flow, t_air, t_out)
    s, i, l, e, m = zone_heat_rates(p, zone, t_air, t_mass, t_supply, flow, t_out, loading)
    return (s + i + l + e - m) / p.air_capacity(zone), m / zone.mass_capacity


def _affine_zone(p, zone, setpoint, flow, t_out, loading, reached):
    """Matrix ``A`` (1/s) and vector ``b`` (K/s) of the zone ODE ``dx/dt = A x + b``.

    Within a supply branch the supply temperature is affine in the zone temperature, so the
    derivatives are affine in ``(T_air, T_mass)`` and three evaluations give ``A`` and ``b``.
    ``A`` depends on the flow and the branch only (set point, outdoor temperature and loading
    enter additively: the ITE curves have no loading × temperature term).
    Returns ``((a00, a01, a10, a11), (b0, b1))``.
    """
    b0, b1 = _zone_rhs(p, zone, 0.0, 0.0, setpoint, flow, t_out, loading, reached)
    r0, r1 = _zone_rhs(p, zone, 1.0, 0.0, setpoint, flow, t_out, loading, reached)
    m0, m1 = _zone_rhs(p, zone, 0.0, 1.0, setpoint, flow, t_out, loading, reached)
    return (r0 - b0, m0 - b0, r1 - b1, m1 - b1), (b0, b1)


def _step_operator(A, dt):
    """Coefficients that advance ``dx/dt = A x + b`` by ``dt`` seconds exactly (2×2).

    Returns ``(Ainv, E, M)``, each a 4-tuple of a 2×2 matrix: ``Ainv = A⁻¹``, ``E = exp(A dt)``
    for the end state and ``M = (exp(A dt) - I)(A dt)⁻¹`` for the interval average. Both use
    Sylvester's formula ``g(A) = (g(l1)(A - l2 I) - g(l2)(A - l1 I)) / (l1 - l2)``; the
    eigenvalues are real and distinct because the zone is an RC network (``a01·a10 > 0``).
    """
    a, b, c, d = A
    half_tr = 0.5 * (a + d)
    root = math.sqrt(0.25 * (a - d) ** 2 + b * c)
    l1, l2 = half_tr + root, half_tr - root
    det = a * d - b * c
    g1, g2 = math.exp(l1 * dt), math.exp(l2 * dt)
    h1 = (g1 - 1.0) / (l1 * dt) if l1 != 0.0 else 1.0
    h2 = (g2 - 1.0) / (l2 * dt) if l2 != 0.0 else 1.0
    inv = 1.0 / (l1 - l2)

    def sylvester(k1, k2):
        return ((k1 * (a - l2) - k2 * (a - l1)) * inv, (k1 - k2) * b * inv,
                (k1 - k2) * c * inv, (k1 * (d - l2) - k2 * (d - l1)) * inv)

    return (d / det, -b / det, -c / det, a / det), sylvester(g1, g2), sylvester(h1, h2)


def _apply_step(operator, b, x0):
    """End state and interval-average state from :func:`_step_operator` output."""
    (i00, i01, i10, i11), (e00, e01, e10, e11), (m00, m01, m10, m11) = operator
    xs0 = -(i00 * b[0] + i01 * b[1])          # steady state x_ss = -A⁻¹ b
    xs1 = -(i10 * b[0] + i11 * b[1])
    d0, d1 = x0[0] - xs0, x0[1] - xs1
    return ((xs0 + e00 * d0 + e01 * d1, xs1 + e10 * d0 + e11 * d1),
            (xs0 + m00 * d0 + m01 * d1, xs1 + m10 * d0 + m11 * d1))


def _equilibrium(p, zone, setpoint, flow, t_out, loading, reached=True):
    """Steady ``(T_air, T_mass)`` of a zone for constant inputs, °C."""
    A, b = _affine_zone(p, zone, setpoint, flow, t_out, loading, reached)
    a, bb, c, d = A
    det = a * d - bb * c
    return -(d * b[0] - bb * b[1]) / det, -(-c * b[0] + a * b[1]) / det


# ------------------------------------------------------------------------------- plant

_CITY_DOC = ", ".join(sorted(weather_data.CITIES))


class DataCenterPlant(PlantEnv):
    """Two-zone data center of the paper, fast physics model (gymnasium ``Env``).

    Observation (interval averages over each 15-minute step):
    ``[T_out (°C), T_west (°C), T_east (°C), P_ite (W), P_hvac (W)]``.
    Action (absolute): ``[TS_west (°C), TS_east (°C), F_west (kg/s), F_east (kg/s)]`` with the
    paper's bounds 13.5–23.5 °C and 2.5–10 kg/s.
    Reward (the paper's, FACTS.md §1): ``Σ_z exp(-0.5 (T_z - 23.5)²) - 0.1 Σ_z dist(T_z,
    [22, 25]) - 1e-5 · (P_ite + P_hvac)``.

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
        documented on :class:`DataCenterParams`, fitted to EnergyPlus where uncertain).
    repeat_weather : bool
        Let an episode run past the end of the weather file by repeating it from 1 January
        (multi-year studies on typical-year data, e.g. 65 learning days plus a scored year).
        Default False: a too-long episode raises.
    """

    plant_spec = PlantSpec(
        name="datacenter",
        control_interval=900.0,
        observation_names=("T_out", "T_west", "T_east", "P_ite", "P_hvac"),
        observation_units=("degC", "degC", "degC", "W", "W"),
        action_names=("TS_west", "TS_east", "F_west", "F_east"),
        action_units=("degC", "degC", "kg/s", "kg/s"),
        action_low=(13.5, 13.5, 2.5, 2.5),
        action_high=(23.5, 23.5, 10.0, 10.0),
        action_max_change=(1.0, 1.0, 1.0, 1.0),
        comfort_band={"T_west": (22.0, 25.0), "T_east": (22.0, 25.0)},
        comfort_target={"T_west": 23.5, "T_east": 23.5},
        kpi_columns=("daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh",
                     "comfort_violation_kh", "pue", "clipped_steps", "decision_ms_mean",
                     "decision_ms_p95", "train_env_steps"),
        power_observations=("P_ite", "P_hvac"),
        reference_power="P_ite",
        control_loops=(("T_west", "TS_west", 1), ("T_east", "TS_east", 1)),
        description="two-zone data center (fast physics model of the EnergyPlus example)",
    )
    disturbance_names = ("T_out", "T_dew", "L_west", "L_east")
    disturbance_units = ("degC", "degC", "-", "-")
    state_names = ("T_air_west", "T_mass_west", "T_air_east", "T_mass_east")

    _OPTIONS = ("city", "weather", "days", "start_day", "load_noise", "params",
                "repeat_weather")

    def __init__(self, **options):
        reject_unknown_options("datacenter", options, self._OPTIONS)
        city = options.get("city")
        path = options.get("weather")
        if city is None and path is None:
            city = "SF"
        self.weather = weather_data.load(city=city, weather=path)
        self.load_noise = float(options.get("load_noise", 0.1))
        if not np.isfinite(self.load_noise) or self.load_noise < 0:
            raise ValueError(f"load_noise must be a non-negative number, got {self.load_noise}")
        self.params = options.get("params") or DataCenterParams.calibrated()
        if not isinstance(self.params, DataCenterParams):
            raise TypeError("params must be a DataCenterParams")
        super().__init__(days=options.get("days", 7.0), start_day=options.get("start_day", 0),
                         lookahead_steps=96)
        dt = self.plant_spec.control_interval
        n = self.n_steps + self.lookahead_steps
        # Weather does not depend on the seed: sample it once (raises if the scenario is
        # longer than the weather file).
        repeat = options.get("repeat_weather", False)
        if not isinstance(repeat, (bool, np.bool_)):
            raise ValueError(f"repeat_weather must be True or False, got {repeat!r}")
        self._t_out = self.weather.sample("dry_bulb", self.start_day, self.n_steps, dt,
                                          self.lookahead_steps, repeat=bool(repeat))
        self._t_dew = self.weather.sample("dew_point", self.start_day, self.n_steps, dt,
                                          self.lookahead_steps, repeat=bool(repeat))
        hours = ((np.arange(n) + 0.5) * dt / 3600.0) % 24.0
        self._schedule = cpu_loading_schedule(hours)
        self._operators = {}    # cached exact-step operators, keyed by (zone, flow, branch, dt)

    # ------------------------------------------------------------------ disturbances
    def _draw_disturbances(self, rng):
        # One noisy CPU loading for both zones: the EnergyPlus example drives both ITE objects
        # from one schedule, so the EnergyPlus plant can face exactly the same disturbance.
        n = len(self._schedule)
        noise = rng.standard_normal(n) * self.load_noise
        loading = np.clip(self._schedule * (1.0 + noise), 0.0, 1.5)
        return np.column_stack([self._t_out, self._t_dew, loading, loading])

    def _initial_state(self, rng):
        # The equilibrium of the nominal action under the first step's disturbances.
        d = self._d[0]
        u = self.plant_spec.nominal_action
        x = []
        for i, zone in enumerate(self.params.zones):
            x += _equilibrium(self.params, zone, u[i], u[2 + i], d[0], d[2 + i])
        return np.array(x)

    def _observe_initial(self):
        d = self._d[0]
        u = self.plant_spec.nominal_action
        return self._outputs(self._x, u, d)

    def _outputs(self, x, u, d):
        p = self.params
        p_ite = p_hvac = 0.0
        for i, zone in enumerate(p.zones):
            t_air = x[2 * i]
            ts = supply_air_temperature(p, u[i], u[2 + i], t_air, d[0])
            t_in = (1 - p.recirculation_fraction) * ts + p.recirculation_fraction * t_air
            p_ite += ite_power(p, zone, d[2 + i], t_in) + zone.lights_power
            p_hvac += hvac_power(p, zone, u[i], u[2 + i], t_air, d[0], d[1])
        return np.array([d[0], x[0], x[2], p_ite, p_hvac])

    # ---------------------------------------------------------------------- physics
    def _advance(self, action, d):
        p = self.params
        dt = self.plant_spec.control_interval
        # Plain floats: scalar numpy indexing would dominate the step time.
        t_out, t_dew, load_west, load_east = d.tolist()
        loads = (load_west, load_east)
        x = self._x.tolist()
        action = action.tolist()
        new_x = [0.0] * 4
        avg_air = [0.0, 0.0]
        p_ite = p_hvac = 0.0
        totals = [0.0, 0.0, 0.0, 0.0]
        for i, zone in enumerate(p.zones):
            setpoint, flow, loading = action[i], action[2 + i], loads[i]
            state = (x[2 * i], x[2 * i + 1])
            end, avg, rates = self._zone_step(i, setpoint, flow, t_out, loading, state, dt)
            new_x[2 * i], new_x[2 * i + 1] = end
            avg_air[i] = avg[0]
            totals = [t + r for t, r in zip(totals, rates)]
            p_ite += rates[1] + rates[2]
            p_hvac += hvac_power(p, zone, setpoint, flow, avg[0], t_out, t_dew)
        flows_total = dict(zip(("supply_air", "ite", "lights", "envelope"), totals))
        if not all(-60.0 < t < 120.0 for t in new_x):
            raise FloatingPointError(
                f"datacenter: zone temperatures {new_x} (°C) left the physical range at step "
                f"{self._k} with action {action} and disturbance {d.tolist()}")
        self._x = np.array(new_x)
        obs = np.array([t_out, avg_air[0], avg_air[1], p_ite, p_hvac])
        reward = self._reward(avg_air, p_ite + p_hvac)
        return obs, reward, {"heat_flows": flows_total}

    def _zone_step(self, i, setpoint, flow, t_out, loading, state, dt):
        """Integrate zone ``i`` over ``dt`` s.

        Returns the end state, the interval-average state and the interval-average heat rates
        of :func:`zone_heat_rates`.
        """
        p = self.params
        zone = p.zones[i]
        reached = _supply_reaches_setpoint(p, setpoint, flow, state[0], t_out)
        end, avg = self._exact(i, setpoint, flow, t_out, loading, reached, state, dt)
        if _supply_reaches_setpoint(p, setpoint, flow, end[0], t_out) == reached:
            return end, avg, self._average_rates(zone, setpoint, flow, t_out, loading, reached,
                                                 avg)
        # The supply branch switches within the step: resolve it with one-minute sub-steps.
        n_sub = int(round(dt / 60.0))
        sums = [0.0] * 7
        for _ in range(n_sub):
            sub_reached = _supply_reaches_setpoint(p, setpoint, flow, state[0], t_out)
            state, sub_avg = self._exact(i, setpoint, flow, t_out, loading, sub_reached, state,
                                         dt / n_sub)
            rates = self._average_rates(zone, setpoint, flow, t_out, loading, sub_reached,
                                        sub_avg)
            sums = [s + v for s, v in zip(sums, (*sub_avg, *rates))]
        means = [s / n_sub for s in sums]
        return state, tuple(means[:2]), tuple(means[2:])

    def _average_rates(self, zone, setpoint, flow, t_out, loading, reached, avg):
        """Interval-average heat rates: affine in the state within a branch, so exact."""
        p = self.params
        t_supply = setpoint if reached else minimum_outdoor_air_supply(p, flow, avg[0], t_out)
        return zone_heat_rates(p, zone, avg[0], avg[1], t_supply, flow, t_out, loading)

    def _exact(self, i, setpoint, flow, t_out, loading, reached, state, dt):
        """One exact step of zone ``i`` in a fixed supply branch; caches the step operator."""
        p = self.params
        zone = p.zones[i]
        key = (i, flow, reached, dt)        # A depends on these only (see _affine_zone)
        operator = self._operators.get(key)
        if operator is None:
            A, b = _affine_zone(p, zone, setpoint, flow, t_out, loading, reached)
            if len(self._operators) > 4096:
                self._operators.clear()
            operator = self._operators[key] = _step_operator(A, dt)
        else:
            b = _zone_rhs(p, zone, 0.0, 0.0, setpoint, flow, t_out, loading, reached)
        return _apply_step(operator, b, state)

    def _reward(self, temps, total_power):
        """The paper's reward (FACTS.md §1) for the zone temperatures and total power in W."""
        lo, hi = self.plant_spec.comfort_band["T_west"]
        target = self.plant_spec.comfort_target["T_west"]
        r = 0.0
        for t in temps:
            outside = lo - t if t < lo else (t - hi if t > hi else 0.0)
            r += math.exp(-0.5 * (t - target) ** 2) - 0.1 * outside
        return r - 1e-5 * total_power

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
            zone and the supply set point that holds 23.5 °C.
        """
        if not np.isfinite(mismatch) or mismatch < 0:
            raise ValueError(f"mismatch must be a non-negative number, got {mismatch}")
        p = self.params
        if mismatch > 0:
            p = p.perturbed(mismatch, np.random.default_rng(seed))
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 4)
        d = ca.SX.sym("d", 4)
        ops = _SymbolicOps
        dx, y_ite, y_hvac = [], 0, 0
        for i, zone in enumerate(p.zones):
            ts = supply_air_temperature(p, u[i], u[2 + i], x[2 * i], d[0], ops)
            d_air, d_mass, flows = zone_derivatives(p, zone, x[2 * i], x[2 * i + 1], ts,
                                                    u[2 + i], d[0], d[2 + i])
            dx += [d_air, d_mass]
            y_ite += flows["ite"] + zone.lights_power
            y_hvac += hvac_power(p, zone, u[i], u[2 + i], x[2 * i], d[0], d[1], ops)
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
        """Equilibrium at 15 °C outdoors, loading 0.8 and 7 kg/s, holding 23.5 °C.

        The set point is found by bisection: the equilibrium zone temperature rises
        monotonically with it.
        """
        d0 = np.array([15.0, 8.0, 0.8, 0.8])
        flow, target = 7.0, 23.5
        u0, x0 = np.zeros(4), np.zeros(4)
        for i, zone in enumerate(p.zones):
            lo, hi = 0.0, target
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                t_air, _ = _equilibrium(p, zone, mid, flow, d0[0], d0[2 + i])
                lo, hi = (mid, hi) if t_air < target else (lo, mid)
            u0[i], u0[2 + i] = 0.5 * (lo + hi), flow
            x0[2 * i], x0[2 * i + 1] = _equilibrium(p, zone, u0[i], flow, d0[0], d0[2 + i])
        return x0, u0, d0
