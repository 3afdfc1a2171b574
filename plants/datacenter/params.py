"""Parameters of the two-zone data center: the figures of the EnergyPlus example and the
nominal engineering choices, with the calibrated defaults (:meth:`DataCenterParams.calibrated`).

Parameters marked "nominal" are engineering choices (documented with their reasoning); the
others come from the EnergyPlus example (FACTS.md §2). The fitted values and their provenance
are in ``plants/data/datacenter_calibration.json`` (``benchmarks/calibrate.py --write``).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["ZoneParams", "DataCenterParams", "CALIBRATION_FILE"]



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
CALIBRATION_FILE = str(Path(__file__).parent.parent / "data" / "datacenter_calibration.json")


@lru_cache(maxsize=1)
def _load_calibration() -> DataCenterParams:
    path = Path(CALIBRATION_FILE)
    if not path.exists():
        return DataCenterParams()
    payload = json.loads(path.read_text())["params"]
    zones = {k: ZoneParams(**payload.pop(k)) for k in ("west", "east")}
    payload = {k: tuple(v) if isinstance(v, list) else v for k, v in payload.items()}
    return DataCenterParams(**payload, **zones)
