"""Parameters of the two-zone data center: the figures of the EnergyPlus example and the
nominal engineering choices, with the calibrated defaults (:meth:`DataCenterParams.calibrated`).

Parameters marked "nominal" are engineering choices (documented with their reasoning); the
others come from the EnergyPlus example file
``ExampleFiles/2ZoneDataCenterHVAC_wEconomizer.idf``. The fitted values and their provenance
are in ``plants/data/datacenter_calibration.json`` (``benchmarks/calibrate.py --write``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from .ite import ITE_CURVES, ITECurve

__all__ = ["ZoneParams", "DataCenterParams", "CALIBRATION_FILE", "SEA_LEVEL_PRESSURE",
           "PLANT_ASSUMPTIONS", "AIR_STARVATION", "AIR_STARVATION_TEXT"]

#: Parameters that are plant options (assumptions), not fitted: never in the calibration file.
PLANT_ASSUMPTIONS = ("ite_curve", "air_starvation")
#: Values of :attr:`DataCenterParams.air_starvation`, with what each means.
AIR_STARVATION_TEXT = {
    "ignore": "air starvation ignored: the server inlet stays the supply mix when the servers "
              "demand more air than the supply delivers (EnergyPlus's FlowFromSystem)",
    "recirculate": "air starvation recirculates: a supply short of the servers' demand is "
                   "made up by zone air, which warms their inlet"}
AIR_STARVATION = tuple(AIR_STARVATION_TEXT)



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
        walls at U = 0.5 W/(m²·K) plus the roof at U = 0.3 W/(m²·K); fitted.
    mass_capacity : float
        Heat capacity of the internal mass (racks, raised floor, the example's heavy
        concrete walls and roof), J/K. Nominal: 40 kJ/(m²·K) of floor area; fitted.
    mass_conductance : float
        Convective conductance between zone air and internal mass, W/K. Nominal: 3 W/(m²·K)
        over a surface of twice the floor area; fitted.
    ite_power_density : float
        Design IT electric power per floor area, W/m² (example: 200 W/m²).
    cooling_cop : float
        Rated COP of the cooling coil: the West DX coil's gross rated COP 3.0; the East
        chilled-water coil's chiller nominal COP 5.0 (example values); fitted.
    cooling_aux_fraction : float
        Pumps and cooling-tower fans as a fraction of compressor power (nominal: 0 for the DX
        coil, 0.3 for the chilled-water plant).
    lights_power : float
        Lighting power, W (the example's ~284 W split by floor area), heat to the zone.
    air_capacity_multiplier : float
        Effective heat capacity of the zone air relative to the air alone (1 = the air; above
        1 lumps in the return plenum and furnishings, as EnergyPlus's zone capacitance
        multiplier does); fitted.
    max_flow : float
        Supply-fan maximum mass flow at sea level, kg/s: the fans' ``Maximum Flow Rate`` is
        ``Autosize`` in the example; measured as the flow EnergyPlus applies to a request of
        10 kg/s: West 6.24 kg/s (6.239–6.252 in all four cities), East 9.444 kg/s in San
        Francisco (2 m). A request above it is capped, as EnergyPlus does.
    max_flow_pressure_exponent : float
        Exponent ``k`` of the site-pressure scaling ``max_flow · (p_site / 101325 Pa)^k``
        (measured: East 1, the autosized volume flow at the site's standard air density —
        9.444, 9.368, 9.255, 7.778 kg/s in SF, Sterling, Chicago, Golden, within 2 %; West 0).
    plenum_ua : float
        Conductance between the zone and the air crossing its supply plenum
        (``AirLoopHVAC:SupplyPlenum`` "West/East Supply Plenum"), W/K: the supply reaches the
        zone at ``(ṁ·cp·T_coil + UA·T_zone) / (ṁ·cp + UA)``, the heat coming from the zone.
        Nominal 330 W/K: the measured warming of 0.4 K at 7 kg/s and 1.1 K at 4 kg/s.
    plenum_zone_fraction : float
        Share of that plenum heat drawn from the zone air, within [0, 1]; the rest enters the
        plenum from outside the model's zone (the plenum's roof and its other surfaces).
        Nominal 0.5; fitted.
    recirculation_fraction : float
        Share of zone air recirculated to the IT inlet: ``T_in = (1 - r)·T_supply +
        r·T_zone + approach`` (West ``FlowFromSystem``/AdjustedSupply: 0.1; East: 0).
    supply_approach : float
        IT inlet temperature above the supply reaching the zone, K (East
        ``FlowControlWithApproachTemperatures``, "Supply Temperature Difference" 2 K; West 0).
    chilled_water_power : float
        Chilled-water and condenser pumps and tower fan while the coil's set point is below
        what the economizer delivers, W (nominal 500 W for the East chilled-water plant, as
        measured on the example; 0 for the West DX coil); fitted.
    economizer_max_dry_bulb : float
        Outdoor dry bulb above which the economizer closes to minimum outdoor air, °C
        (``Controller:OutdoorAir`` "West/East Data Center OA Controller", FixedDryBulb: West
        23, East 16).
    dec_max_dry_bulb, dec_max_wet_bulb : float
        Outdoor dry and wet bulb above which the direct evaporative cooler stops, °C
        (``EvaporativeCooler:Direct:ResearchSpecial`` "West/East Data Center DEC": West 20
        and 18, East 22 and 20).
    iec_min_secondary_dry_bulb : float
        Outdoor (secondary-air) dry bulb from which the indirect cooler runs wet, °C
        (``EvaporativeCooler:Indirect:ResearchSpecial`` "West/East Data Center IEC": West
        20, East 22); below it it runs dry, towards the outdoor dry bulb.
    iec_max_dry_operation : float
        Outdoor dry bulb above which the indirect cooler's dry operation stops, °C (same
        objects: West 50, East 35).
    control_supply_max : float
        Warmest supply of the building's own control law while the box modulates the flow, °C:
        the set-point manager's maximum 18 °C, or below it where EnergyPlus's manager and box
        settle colder (its East loop averages ~17.4 °C with the flow below its maximum);
        fitted, within 12–18 °C.
    control_setpoint : float
        Zone temperature the building's own control holds, °C (its cooling set point 23 °C,
        "Cooling Setpoints"; the East zone air that the approach-temperature ITE leaves warm
        sits above it: fitted to the building's own control on EnergyPlus).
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
    max_flow: float = 6.24
    max_flow_pressure_exponent: float = 0.0
    plenum_ua: float = 330.0
    plenum_zone_fraction: float = 0.5
    recirculation_fraction: float = 0.1
    supply_approach: float = 0.0
    chilled_water_power: float = 0.0
    economizer_max_dry_bulb: float = 23.0
    dec_max_dry_bulb: float = 20.0
    dec_max_wet_bulb: float = 18.0
    iec_min_secondary_dry_bulb: float = 20.0
    iec_max_dry_operation: float = 50.0
    control_supply_max: float = 18.0
    control_setpoint: float = 23.0

    @property
    def volume(self) -> float:
        """Zone air volume, m³."""
        return self.floor_area * self.height

    @property
    def ite_design_power(self) -> float:
        """Design IT electric power input (CPU + ITE fans, before the UPS), W."""
        return self.ite_power_density * self.floor_area


def _zone(width: float, depth: float, cop: float, aux: float, lights: float, **official
          ) -> ZoneParams:
    height = 4.07
    area = width * depth
    walls = (2 * width + depth) * height        # three exterior walls; the fourth is shared
    return ZoneParams(floor_area=area, height=height, envelope_ua=0.5 * walls + 0.3 * area,
                      mass_capacity=40e3 * area, mass_conductance=3.0 * 2 * area,
                      ite_power_density=200.0, cooling_cop=cop, cooling_aux_fraction=aux,
                      lights_power=lights, **official)


#: Reference pressure of :attr:`ZoneParams.max_flow`, Pa.
SEA_LEVEL_PRESSURE = 101325.0


@dataclass(frozen=True)
class DataCenterParams:
    """Parameters shared by both zones, and the two zones.

    Attributes
    ----------
    air_density : float
        Moist air density, kg/m³ (1.2, near sea level at 20 °C).
    air_cp : float
        Specific heat of moist air, J/(kg·K) (1006).
    ite_curve : ITECurve
        How IT power and air flow follow the CPU loading and the inlet temperature
        (:mod:`.ite`); default the EnergyPlus example's curves, ``ITE_CURVES["example"]``.
        The plants set it from their ``ite_curve`` option.
    ite_air_flow_per_power : float
        ITE design air flow per W of design power, m³/(s·W) (the example's "Design Fan Air
        Flow Rate per Power Input": 0.0001); the air demand in kg/s uses the inlet air's
        density at :attr:`site_pressure`, as EnergyPlus does.
    air_starvation : {"ignore", "recirculate"}
        What happens when the servers demand more air than the supply delivers:
        ``"ignore"`` (EnergyPlus's behaviour: the inlet stays the supply mix regardless) or
        ``"recirculate"`` (the deficit is drawn from the zone air, warming the inlet).
    ups_efficiency : float
        Electric power supply efficiency (0.9, constant curve "UPS Efficiency fPLR"). As in
        EnergyPlus the UPS losses are ``(1 - efficiency)`` times the CPU and ITE fan power,
        added to it, all to the zone.
    fan_pressure_rise : float
        Supply-fan total pressure rise, Pa (``Fan:VariableVolume`` "West/East Zone Supply
        Fan": 300).
    fan_efficiency : float
        Supply-fan total efficiency (0.7, same objects).
    fan_motor_efficiency : float
        Supply-fan motor efficiency (0.9, same objects); with the motor out of the air stream
        (fraction 0) the shaft power, ``0.9`` of the electric power, heats the supply air.
    fan_curve : tuple of float
        Fan part-load power ``c0 + c1·x + c2·x² + c3·x³`` of the design power
        ``Δp·ṁ_max/(ρ·η)`` at ``x = ṁ/ṁ_max`` (same objects: 0.35071223, 0.30850535,
        -0.54137364, 0.87198823).
    fan_min_flow_fraction : float
        Smallest ``x`` of the fan curve (same objects, "Fan Power Minimum Flow Fraction" 0.25).
    site_pressure : float
        Site atmospheric pressure, Pa (the embedded plant sets it to its weather file's mean
        station pressure); scales the autosized fan maxima, see :class:`ZoneParams`.
    min_outdoor_air_fraction : float
        Economizer minimum outdoor-air fraction of the supply flow (nominal 0: a data center
        has no occupants to ventilate, so the damper closes fully when outdoor air is not
        wanted). Keep it small: with cold outdoor air, a large minimum makes the supply colder
        than its set point, and because IT power falls with inlet temperature (8 % of design
        per K) that regime is thermally unstable in this model, as in EnergyPlus.
    economizer_max_dew_point : float
        Outdoor dew point above which the economizers close, °C (both OA controllers: 13.5).
    dec_effectiveness, iec_effectiveness : float
        Direct (0.7) and indirect (0.72 dry-bulb) evaporative cooler effectiveness.
    dec_min_dry_bulb : float
        Outdoor dry bulb below which the direct evaporative coolers stop, °C (both DEC
        objects: 16).
    iec_max_wet_bulb : float
        Outdoor wet bulb above which the indirect coolers stop running wet, °C (both IEC
        objects: 24).
    evaporative_power_ratio : float
        Pump and secondary-fan electric power per W of evaporative cooling (nominal 0.02).
    cop_temperature_slope : float
        Relative COP gain per K of outdoor air below the rating point (nominal 0.02 /K).
    cop_rating_temperature : float
        Outdoor dry bulb at which the rated COP applies, °C (35, AHRI rating point).
    wet_bulb_depression_ratio : float
        Wet-bulb depression as a share of the dew-point depression (nominal 1/3, the
        "one-third rule"; error ≲ 1 K for 10–35 °C air).
    basin_heater_capacity : float
        Cooling-tower basin heater, W/K below its set point (``CoolingTower:VariableSpeed``
        "Cooling Tower": 450 W/K).
    basin_heater_setpoint : float
        Outdoor dry bulb below which the basin heater runs, °C (same object: 4.5 °C).
    control_min_flow_fraction : float
        Smallest flow of the building's own VAV boxes as a share of the fan maximum
        (``AirTerminal:SingleDuct:VAV:NoReheat`` "West/East Zone VAV System": 0.4).
    control_supply_range : tuple of float
        Supply temperatures of the building's own set-point manager, °C
        (``SetpointManager:SingleZone:Cooling``: 12 and 18).
    control_time_constant : float
        Time in which the building's own control brings the zone back to its set point, s
        (nominal: one 15-minute step, as EnergyPlus's load to set point does per timestep).
    control_hvac_overhead : float
        Mean extra HVAC power of the building's own control over the same supply and flows
        actuated, W. On EnergyPlus a coil runs in about 4 of 10 steps of its own control
        (+6.4 kW each in San Francisco in January) though the economizer could deliver the
        set point; the mechanism is not identified, so its mean is fitted (nominal 2 kW).
    west, east : ZoneParams
        The two zones.
    """

    air_density: float = 1.2
    air_cp: float = 1006.0
    ite_curve: ITECurve = ITE_CURVES["example"]
    ite_air_flow_per_power: float = 1e-4
    air_starvation: str = "ignore"
    ups_efficiency: float = 0.9
    fan_pressure_rise: float = 300.0
    fan_efficiency: float = 0.7
    fan_motor_efficiency: float = 0.9
    fan_curve: tuple = (0.35071223, 0.30850535, -0.54137364, 0.87198823)
    fan_min_flow_fraction: float = 0.25
    site_pressure: float = SEA_LEVEL_PRESSURE
    min_outdoor_air_fraction: float = 0.0
    economizer_max_dew_point: float = 13.5
    dec_effectiveness: float = 0.7
    iec_effectiveness: float = 0.72
    dec_min_dry_bulb: float = 16.0
    iec_max_wet_bulb: float = 24.0
    evaporative_power_ratio: float = 0.02
    cop_temperature_slope: float = 0.02
    cop_rating_temperature: float = 35.0
    wet_bulb_depression_ratio: float = 1.0 / 3.0
    basin_heater_capacity: float = 450.0
    basin_heater_setpoint: float = 4.5
    control_min_flow_fraction: float = 0.4
    control_supply_range: tuple = (12.0, 18.0)
    control_time_constant: float = 900.0
    control_hvac_overhead: float = 2000.0
    west: ZoneParams = field(default_factory=lambda: _zone(15.24, 15.24, 3.0, 0.0, 134.0))
    east: ZoneParams = field(default_factory=lambda: _zone(
        17.0, 15.24, 5.0, 0.3, 150.0, max_flow=9.444, max_flow_pressure_exponent=1.0,
        recirculation_fraction=0.0, supply_approach=2.0, chilled_water_power=500.0,
        economizer_max_dry_bulb=16.0, dec_max_dry_bulb=22.0, dec_max_wet_bulb=20.0,
        iec_min_secondary_dry_bulb=22.0, iec_max_dry_operation=35.0))

    def max_flow(self, zone: ZoneParams) -> float:
        """A zone's supply-fan maximum mass flow at :attr:`site_pressure`, kg/s."""
        return zone.max_flow * (self.site_pressure / SEA_LEVEL_PRESSURE) \
            ** zone.max_flow_pressure_exponent

    @property
    def zones(self) -> tuple:
        return (self.west, self.east)

    def air_capacity(self, zone: ZoneParams) -> float:
        """Effective heat capacity of a zone's air, J/K."""
        return self.air_density * self.air_cp * zone.volume * zone.air_capacity_multiplier

    # Parameters perturbed by ``model(mismatch=...)``: the uncertain, calibrated ones.
    UNCERTAIN_SHARED = ("fan_efficiency", "evaporative_power_ratio", "cop_temperature_slope")
    UNCERTAIN_ZONE = ("envelope_ua", "mass_capacity", "mass_conductance", "cooling_cop",
                      "cooling_aux_fraction", "plenum_ua", "recirculation_fraction",
                      "plenum_zone_fraction")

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
        """All parameters as a flat ``{name: value}`` dict (zone and curve entries prefixed)."""
        out = {}

        def add(key, value):
            if isinstance(value, dict):
                for k, v in value.items():
                    add(f"{key}.{k}", v)
            elif isinstance(value, tuple):
                for i, v in enumerate(value):
                    add(f"{key}[{i}]", v)
            else:
                out[key] = value

        for key, value in asdict(self).items():
            add(key, value)
        return out


#: Fitted defaults of the embedded plant and their provenance (written by
#: ``benchmarks/calibrate.py --write``).
CALIBRATION_FILE = str(Path(__file__).parent.parent / "data" / "datacenter_calibration.json")


@lru_cache(maxsize=1)
def _load_calibration() -> DataCenterParams:
    path = Path(CALIBRATION_FILE)
    if not path.exists():
        return DataCenterParams()
    payload = json.loads(path.read_text())["params"]
    for cls, values, where in ((ZoneParams, payload.get("west", {}), "west"),
                               (ZoneParams, payload.get("east", {}), "east"),
                               (DataCenterParams, payload, "")):
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"{path}: unknown {cls.__name__} entries {sorted(unknown)}"
                             f"{' in ' + where if where else ''}; rerun "
                             "benchmarks/calibrate.py --write")
    zones = {k: ZoneParams(**payload.pop(k)) for k in ("west", "east")}
    assumptions = set(payload) & set(PLANT_ASSUMPTIONS)
    if assumptions:
        raise ValueError(f"{path}: {sorted(assumptions)} are plant options, not calibrated "
                         "parameters; rerun benchmarks/calibrate.py --write")
    payload = {k: tuple(v) if isinstance(v, list) else v for k, v in payload.items()}
    return DataCenterParams(**payload, **zones)
