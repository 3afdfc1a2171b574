"""The official EnergyPlus example ``2ZoneDataCenterHVAC_wEconomizer``, generated object for object.

:func:`build_official_epjson` returns the example as an epJSON dictionary (the JSON form of an
EnergyPlus input file: ``{object type: {object name: {field: value}}}``, field names the
lower_snake_case of the IDD's) with the official object and node names and every figure of the
file Sinergym 3.6.0 ships (``sinergym/data/buildings/2ZoneDataCenterHVAC_wEconomizer.epJSON``,
tagged 24.1; :mod:`.reference` fetches it and the tests compare the two object for object).
Objects the IDF leaves unnamed carry the names EnergyPlus's IDF-to-epJSON converter gives
them (``"Timestep 1"``, ``"Sizing:Zone 2"``). Nothing here needs EnergyPlus: the module uses
only the standard library, and running the model is the caller's job.

Site and simulation
    Chicago (``CHICAGO_IL_USA TMY2-94846``: 41.78° N, 87.75° W, UTC−6, 190 m) with its 1 %
    cooling design day (31.5 °C dry bulb, 10.7 K daily range, 23.0 °C wet bulb, 3 July) and
    99 % heating design day (−17.3 °C, 8 January). Zone and system sizing on, plant sizing
    off, sizing periods not simulated; one run period, 1 January – 31 December 1991 starting on
    a Tuesday; 4 timesteps an hour; conduction transfer functions; TARP inside and DOE-2
    outside convection; sizing factor 1.3 for heating and cooling.
Zones and envelope
    Two rooms side by side, each standing on its own 0.5 m supply plenum (a raised floor):
    ``West Zone`` (x 0–15.24 m) over ``West Plenum`` and ``East Zone`` (x 15.24–32.24 m) over
    ``East Plenum``, both 15.24 m deep (y), the room floor at z = 0.5 m and the roof at
    4.572 m (floor areas 232.26 and 259.08 m², 491.34 m² in all). Exterior walls ``ext-walls``
    (stucco 25.3 mm, heavy concrete 203.3 mm, insulation 45.3 mm, gypsum 12.7 mm), roof
    ``ROOF19`` (one no-mass layer, R = 3.344 m²·K/W), the plenums' slab ``FLOOR`` (4 in heavy
    concrete) on the ground, the room floors ``PLENUM FLOOR`` (2 in lightweight concrete)
    between each plenum and its room, and ``PARTITION`` (plaster, 8 in clay tile, plaster)
    between West and East, rooms and plenums alike. No windows, no internal mass.
Internal gains
    IT equipment ``WestDataCenter_Equip`` and ``EastDataCenter_Equip``
    (``ElectricEquipment:ITE:AirCooled``): 200 W/m², environmental class A3, design entering
    air 15 °C, fans 40 % of the design power and 0.0001 m³/s per W, UPS efficiency 0.9 with
    all its losses to the zone, design recirculation fraction 0.1, inlet connection
    ``AdjustedSupply`` on the zone's inlet node, CPU loading ``Data Center CPU Loading
    Schedule`` (1.0 on the summer design day; otherwise 0.5 to 06:00, 0.75 to 08:00, 1.0 to
    18:00, 0.8 to 24:00). The West ITE takes its air flow from the system (``FlowFromSystem``);
    the East ITE sets it from the supply and return approach temperatures, 2 K and 0 K
    (``FlowControlWithApproachTemperatures``: the zone then runs above its thermostat by
    design, as the EnergyPlus example's notes explain). Lights 284 W in each room
    (``LIGHTS-1``); people and plug loads are declared with zero level.
Zone control
    Dual-set-point thermostats on ``Temperature Setpoints``: cooling 23 °C, heating 20 °C all
    year. Nothing heats.
Air loops (one per room; ``<P>`` = West or East)
    ``<P> Zone Air System`` runs, on ``<P> Zone Air Loop Main Branch``, from
    ``<P> Zone Return Air Node`` through the outdoor-air system ``<P> Zone OA System`` (mixer
    ``<P> Data Center OAM Box``, outdoor air at ``<P> Outside Air Inlet Node``, relief at
    ``<P> Relief Air Outlet Node``) to ``<P> Zone Mixed Air Node``; the supply fan
    ``<P> Zone Supply Fan`` (``Fan:VariableVolume``, 300 Pa, total efficiency 0.7, motor 0.9,
    minimum flow fraction 0.25) to ``<P> Zone Supply Fan Outlet Node``; the direct evaporative
    cooler ``<P> Data Center DEC`` (effectiveness 0.7) to ``<P> Zone DEC Outlet Node``; the
    indirect evaporative cooler ``<P> Data Center IEC`` (wet-bulb effectiveness 0.7, dry-bulb
    0.72, secondary air from ``<P> IEC Secondary Air Inlet Node``) to
    ``<P> Zone IEC Outlet Node``; the DX coil ``<P> DX Cooling Coil`` (COP 3.0, in the
    ``CoilSystem:Cooling:DX`` ``<P> Zone DX Cooling Coil``) to
    ``<P> Zone CCoil Air Outlet Node``; and the chilled-water coil ``<P> Zone CW Cooling Coil``
    to ``<P> Air Loop Outlet Node``. The West loop cools with its DX coil (its chilled-water
    coil is scheduled off), the East loop with its chilled-water coil (its DX coil off).
    Supply side of the room: ``<P> Zone Equipment Inlet Node`` → the supply plenum
    ``<P> Supply Plenum`` (``AirLoopHVAC:SupplyPlenum`` on zone ``<P> Plenum``) →
    ``<P> Plenum Outlet Node`` → ``<P> Supply Air Splitter`` → ``<P> Zone ATU Inlet Node`` →
    the VAV terminal without reheat ``<P> Zone VAV System`` (constant minimum air-flow fraction
    0.4, in ``<P> Zone ATU``) → ``<P> Zone Inlet Node``. Return: ``<P> Zone Return Node`` →
    the zone mixer → ``<P> Return Air Mixer Outlet``.
Set points and the building's own control
    ``SetpointManager:SingleZone:Cooling`` sets the four component outlets of each loop (node
    list ``<P> Sys Setpoint nodes``: DEC, IEC, DX coil and loop outlet) to the supply
    temperature, between 12 and 18 °C, that meets the room's cooling load;
    ``SetpointManager:MixedAir`` sets the mixed-air node from the loop outlet's set point less
    the fan's heat. The VAV terminals then modulate the air flow between 40 % and 100 % of
    their autosized maximum to hold the thermostat. The economizers (``Controller:OutdoorAir``,
    ``FixedDryBulb``) open to outdoor air below 23 °C outdoors (West) or 16 °C (East), down to
    −20 °C, with no lockout; their minimum outdoor-air fraction is ``OAFractionSched`` (0.05
    to 07:00, 1.0 to 18:00, 0.05 to 24:00) of the autosized minimum. The evaporative coolers
    run within dry- and wet-bulb limits that differ between West and East (see
    :data:`_WEST_EAST`). Fans and terminals are always available
    (``AvailabilityManager:Scheduled`` on ``FanAndCoilAvailSched``).
Chilled-water plant
    ``Chilled Water Loop``: ``CW Supply Inlet Node`` → ``CW Circ Pump`` (variable speed,
    160 kPa, motor efficiency 0.87) → the electric chiller ``Chiller`` (``Chiller:Electric``,
    COP 5.0, water cooled, autosized) in parallel with a bypass → ``CW Supply Outlet Node``,
    held at 7 °C (``Chilled Water Loop Setpoint Manager``); the demand side serves the two
    chilled-water coils in parallel with a bypass. Sized for 7 °C leaving water and a 4 K
    difference.
Condenser plant
    ``Condenser Loop``: ``Cond Circ Pump`` (variable speed, 140 kPa, motor efficiency 0.9) →
    ``Cooling Tower`` (``CoolingTower:VariableSpeed``, YorkCalc model with user coefficients
    ``YorkCalc Default Tower Model``) in parallel with a bypass → ``Condenser Supply Outlet
    Node``, set to the outdoor wet bulb (10–80 °C); the demand side is the chiller's condenser
    in parallel with a bypass. Sized for 20 °C leaving water and a 5 K difference.
EMS
    ``CalculatePUE`` reports ``Power Utilization Effectiveness``: facility electricity demand
    over the building's (lights and IT) electricity demand, every zone timestep. This program
    is in the EnergyPlus example itself, not a Sinergym addition.
Outputs
    HTML summary tables (``AllSummary``), a DXF drawing of the surfaces, the constructions
    report, the variable dictionary and verbose EMS dictionaries; no output variables.

Names that look like slips are the official ones and are kept: West's single-zone set-point
manager is ``System Setpoint manager`` (East's is ``East System Setpoint manager``), West's
zone mixer is ``Zone Return Air Mixer``, West's outdoor-air node lists are
``OutsideAirInletNodes`` and ``IECOutsideAirInletNodes``, the partitions are ``Partiton``, and
the building is ``Simple One Zone (Wireframe DXF)``. The West plenum's partition
``PZn001:Partiton001`` names itself as its other side (East's names it), as in the example.

Against the EnergyPlus repository's copy of the example, Sinergym's file has one full-year run
period instead of four seasonal ones, no ``Output:Variable`` objects (the example has about
ninety), a "regular" instead of an "IDF" variable dictionary, and plant sizing off; this module
follows Sinergym's file, the one the tests can fetch.
"""
import json
import pathlib
from dataclasses import dataclass
from typing import NamedTuple, Optional

__all__ = ["build_official_epjson", "write_epjson", "OFFICIAL_NAME", "ZONES", "SUPPLY_FANS",
           "SETPOINT_NODES", "MIXED_AIR_NODES", "ITE_OBJECTS", "CPU_SCHEDULE", "SUPPLY_PLENUMS"]

#: The EnergyPlus example this module generates.
OFFICIAL_NAME = "2ZoneDataCenterHVAC_wEconomizer"

Model = dict  # {object type: {object name: {field: value}}}


# --------------------------------------------------------------------------- West and East

class _Named:
    """A name built from a :class:`_ZoneSystem`'s prefix, e.g. ``_Named("{} Zone")``."""

    def __init__(self, pattern: str):
        self.pattern = pattern

    def __get__(self, system, owner=None):
        return self if system is None else self.pattern.format(system.prefix)


@dataclass(frozen=True)
class _ZoneSystem:
    """Everything in which the West and East rooms and their air loops differ.

    Parameters
    ----------
    prefix : str
        ``"West"`` or ``"East"``: the first word of the room's object and node names.
    dx_coil_on, chilled_water_coil_on : bool
        Whether the loop's DX coil and chilled-water coil are scheduled available.
    economizer_max_dry_bulb : float
        °C, outdoor dry bulb above which the economizer closes to its minimum.
    dec_max_dry_bulb, dec_max_wet_bulb : float
        °C, the direct evaporative cooler's upper operating limits (its inlet air).
    iec_dry_max_outdoor_dry_bulb : float
        °C, the indirect cooler's upper limit for dry operation (outdoor dry bulb).
    iec_wet_min_secondary_dry_bulb : float
        °C, the indirect cooler's lower limit for evaporative operation (secondary air).
    sizing_humidity_ratio : float
        kg/kg, every design humidity ratio of the loop's ``Sizing:System``.
    sizing_heating_supply : float
        °C, central heating design supply temperature of ``Sizing:System``.
    sizing_precool : float
        °C, precool design temperature of ``Sizing:System``.
    ite_air_flow_method : str
        The ITE's air-flow calculation method.
    ite_approach : tuple of float, optional
        K, (supply, return) approach temperature differences of the ITE, where its method
        uses them.
    plug_fraction_radiant : float
        Radiant fraction of the (zero) plug load.
    zone_mixer, setpoint_manager, outdoor_node_lists : str
        Official names that do not follow the room's prefix pattern.
    """

    prefix: str
    dx_coil_on: bool
    chilled_water_coil_on: bool
    economizer_max_dry_bulb: float
    dec_max_dry_bulb: float
    dec_max_wet_bulb: float
    iec_dry_max_outdoor_dry_bulb: float
    iec_wet_min_secondary_dry_bulb: float
    sizing_humidity_ratio: float
    sizing_heating_supply: float
    sizing_precool: float
    ite_air_flow_method: str
    ite_approach: Optional[tuple]
    plug_fraction_radiant: float
    zone_mixer: str
    setpoint_manager: str
    outdoor_node_lists: str

    # Names that follow the room's prefix ("{}" is "West" or "East").
    zone = _Named("{} Zone")
    plenum = _Named("{} Plenum")
    supply_fan = _Named("{} Zone Supply Fan")
    mixed_air_node = _Named("{} Zone Mixed Air Node")
    ite = _Named("{}DataCenter_Equip")

    @property
    def setpoint_nodes(self) -> tuple:
        """The component outlets the single-zone set-point manager sets, upstream first."""
        p = self.prefix
        return (f"{p} Zone DEC Outlet Node", f"{p} Zone IEC Outlet Node",
                f"{p} Zone CCoil Air Outlet Node", f"{p} Air Loop Outlet Node")


# What differs between the rooms, side by side: field -> (West, East).
_WEST_EAST = {
    "prefix": ("West", "East"),
    "dx_coil_on": (True, False),
    "chilled_water_coil_on": (False, True),
    "economizer_max_dry_bulb": (23.0, 16.0),                        # °C
    "dec_max_dry_bulb": (20.0, 22.0),                               # °C
    "dec_max_wet_bulb": (18.0, 20.0),                               # °C
    "iec_dry_max_outdoor_dry_bulb": (50.0, 35.0),                   # °C
    "iec_wet_min_secondary_dry_bulb": (20.0, 22.0),                 # °C
    "sizing_humidity_ratio": (0.0085, 0.009),                       # kg/kg
    "sizing_heating_supply": (16.7, 30.0),                          # °C
    "sizing_precool": (11.0, 12.8),                                 # °C
    "ite_air_flow_method": ("FlowFromSystem", "FlowControlWithApproachTemperatures"),
    "ite_approach": (None, (2, 0)),                                 # K
    "plug_fraction_radiant": (0.25, 0.5),
    # Official names; West's lack the "West" of the pattern.
    "zone_mixer": ("Zone Return Air Mixer", "East Return Air Mixer"),
    "setpoint_manager": ("System Setpoint manager", "East System Setpoint manager"),
    "outdoor_node_lists": ("", "East"),    # "OutsideAirInletNodes", "EastOutsideAirInletNodes"
}
_WEST, _EAST = (_ZoneSystem(**{field: values[i] for field, values in _WEST_EAST.items()})
                for i in (0, 1))
_SYSTEMS = (_WEST, _EAST)

#: The two conditioned rooms (data halls).
ZONES = tuple(s.zone for s in _SYSTEMS)
#: The supply fans (``Fan:VariableVolume``), ordered as :data:`ZONES`.
SUPPLY_FANS = tuple(s.supply_fan for s in _SYSTEMS)
#: Room -> the four component outlet nodes of ``<P> Sys Setpoint nodes`` (DEC, IEC, DX coil,
#: loop outlet), set by the room's ``SetpointManager:SingleZone:Cooling``.
SETPOINT_NODES = {s.zone: s.setpoint_nodes for s in _SYSTEMS}
#: Room -> its air loop's mixed-air node (set by ``SetpointManager:MixedAir``).
MIXED_AIR_NODES = {s.zone: s.mixed_air_node for s in _SYSTEMS}
#: The IT equipment (``ElectricEquipment:ITE:AirCooled``), ordered as :data:`ZONES`.
ITE_OBJECTS = tuple(s.ite for s in _SYSTEMS)
#: The schedule of the IT equipment's CPU loading.
CPU_SCHEDULE = "Data Center CPU Loading Schedule"
#: The supply-plenum zones under the rooms, ordered as :data:`ZONES` (each is the zone of the
#: ``AirLoopHVAC:SupplyPlenum`` ``<P> Supply Plenum``).
SUPPLY_PLENUMS = tuple(s.plenum for s in _SYSTEMS)

_MONTHS = ("january", "february", "march", "april", "may", "june", "july", "august",
           "september", "october", "november", "december")


# --------------------------------------------------------------------------------- helpers

def _add(model: Model, object_type: str, name: Optional[str], fields: dict) -> str:
    """Add one object to ``model`` and return its name.

    Parameters
    ----------
    model : dict
        The epJSON dictionary being built.
    object_type : str
        EnergyPlus object type, e.g. ``"Fan:VariableVolume"``.
    name : str or None
        Object name; ``None`` for an object the IDF leaves unnamed, which gets the
        converter's name ``"<type> <n>"`` (n counting from 1 in order of addition).
    fields : dict
        The object's fields.
    """
    objects = model.setdefault(object_type, {})
    if name is None:
        name = f"{object_type} {len(objects) + 1}"
    if name in objects:
        raise ValueError(f"duplicate {object_type} {name!r}")
    objects[name] = fields
    return name


def _items(key: str, values) -> list:
    """An epJSON extensible list: ``[{key: v} for v in values]``."""
    return [{key: v} for v in values]


def _monthly(suffix: str, values) -> dict:
    """Twelve monthly fields ``"<month>_<suffix>"``, January first."""
    return {f"{month}_{suffix}": v for month, v in zip(_MONTHS, values, strict=True)}


def _compact(model: Model, name: str, limits: str, fields) -> None:
    """A ``Schedule:Compact`` from its fields, written as in the IDF (``"Until: 6:00", 0.5``)."""
    _add(model, "Schedule:Compact", name,
         {"schedule_type_limits_name": limits, "data": _items("field", fields)})


def _all_year(model: Model, name: str, limits: str, value, upper_case: bool = False) -> None:
    """A compact schedule at one value all year; the plant's are spelled in capitals."""
    words = ("THROUGH", "FOR", "UNTIL") if upper_case else ("Through", "For", "Until")
    _compact(model, name, limits, [f"{words[0]}: 12/31", f"{words[1]}: AllDays",
                                   f"{words[2]}: 24:00", value])


def _three_periods(model: Model, name: str, limits: str, value) -> None:
    """A compact schedule in the official three-period form (to 7:00, 17:00, 24:00) at one
    value, left split so that night and day can be given different values."""
    _compact(model, name, limits, ["Through: 12/31", "For: AllDays",
                                   "Until:  7:00", value, "Until: 17:00", value,
                                   "Until: 24:00", value])


class _Footprint(NamedTuple):
    """Plan corners (x, y) of one room, in m, named by compass point (y points north)."""

    sw: tuple
    se: tuple
    ne: tuple
    nw: tuple


def _footprint(x_west: float, x_east: float, depth: float = 15.24) -> _Footprint:
    return _Footprint((x_west, 0.0), (x_east, 0.0), (x_east, depth), (x_west, depth))


def _wall(a: tuple, b: tuple, z_low: float, z_high: float) -> list:
    """Vertices of a vertical wall on plan edge a → b, seen from outside: upper-left corner
    first, counterclockwise (``GlobalGeometryRules``)."""
    return [(*a, z_high), (*a, z_low), (*b, z_low), (*b, z_high)]


def _level(corners, z: float) -> list:
    """Vertices of a horizontal surface at height ``z`` through the given plan corners."""
    return [(*c, z) for c in corners]


def _other_side(vertices: list) -> list:
    """The same polygon seen from its other side: first vertex kept, order reversed."""
    return [vertices[0], *reversed(vertices[1:])]


def _surface(model: Model, name: str, surface_type: str, construction: str, zone: str,
             vertices: list, boundary: str, view_factor: float) -> None:
    """A ``BuildingSurface:Detailed``.

    Parameters
    ----------
    boundary : str
        ``"Outdoors"`` (sun and wind exposed), ``"Ground"``, or the name of the surface on the
        other side (both unexposed).
    view_factor : float
        View factor to ground.
    vertices : list of (x, y, z)
        m, in the order EnergyPlus reads them.
    """
    fields = {"surface_type": surface_type, "construction_name": construction,
              "zone_name": zone, "outside_boundary_condition": boundary}
    if boundary not in ("Outdoors", "Ground"):
        fields.update(outside_boundary_condition="Surface",
                      outside_boundary_condition_object=boundary)
    exposed = boundary == "Outdoors"
    fields.update(
        sun_exposure="SunExposed" if exposed else "NoSun",
        wind_exposure="WindExposed" if exposed else "NoWind",
        view_factor_to_ground=view_factor,
        number_of_vertices=len(vertices),
        vertices=[{"vertex_x_coordinate": x, "vertex_y_coordinate": y,
                   "vertex_z_coordinate": z} for x, y, z in vertices])
    _add(model, "BuildingSurface:Detailed", name, fields)


def _branch(model: Model, name: str, components) -> None:
    """A ``Branch`` from (object type, name, inlet node, outlet node) tuples, in flow order."""
    _add(model, "Branch", name, {"components": [
        {"component_object_type": kind, "component_name": component,
         "component_inlet_node_name": inlet, "component_outlet_node_name": outlet}
        for kind, component, inlet, outlet in components]})


def _chain(inlet: str, steps) -> list:
    """Branch components in series: each (type, name, outlet) takes the previous outlet."""
    components = []
    for kind, name, outlet in steps:
        components.append((kind, name, inlet, outlet))
        inlet = outlet
    return components


_PIPE = "Pipe:Adiabatic"


def _loop_side(model: Model, branch_list: str, connector_list: str, splitter: str,
               mixer: str, branches, listed=None) -> tuple:
    """One side of a plant loop, each of its branches holding one component.

    Parameters
    ----------
    branch_list, connector_list, splitter, mixer : str
        Names of the side's ``BranchList``, ``ConnectorList``, ``Connector:Splitter`` and
        ``Connector:Mixer``.
    branches : list of (branch, component type, component, inlet node, outlet node)
        The side's inlet branch, the parallel branches between the splitter and the mixer,
        and the outlet branch, in that order. The ``Pipe:Adiabatic`` components are made
        here; the other components are made by the caller.
    listed : list of str, optional
        The branch names in the order of the ``BranchList``, if not that of ``branches``.

    Returns
    -------
    tuple
        (branch list, connector list, inlet node, outlet node), for :func:`_plant_loop`.
    """
    for branch, kind, component, inlet, outlet in branches:
        _branch(model, branch, [(kind, component, inlet, outlet)])
        if kind == _PIPE:
            _add(model, _PIPE, component, {"inlet_node_name": inlet, "outlet_node_name": outlet})
    names = [branch[0] for branch in branches]
    inlet_branch, *parallel, outlet_branch = names
    _add(model, "BranchList", branch_list,
         {"branches": _items("branch_name", names if listed is None else listed)})
    _add(model, "Connector:Splitter", splitter, {
        "inlet_branch_name": inlet_branch, "branches": _items("outlet_branch_name", parallel)})
    _add(model, "Connector:Mixer", mixer, {
        "outlet_branch_name": outlet_branch, "branches": _items("inlet_branch_name", parallel)})
    _add(model, "ConnectorList", connector_list, {
        "connector_1_object_type": "Connector:Splitter", "connector_1_name": splitter,
        "connector_2_object_type": "Connector:Mixer", "connector_2_name": mixer})
    return branch_list, connector_list, branches[0][3], branches[-1][4]


def _plant_loop(model: Model, name: str, sizing: tuple, operation: tuple, equipment: tuple,
                supply: tuple, demand: tuple) -> None:
    """A water ``PlantLoop`` held at its supply outlet's set point, with its ``Sizing:Plant``
    and its operation: one machine on any cooling load (0 to 10⁹ W), all year.

    Parameters
    ----------
    sizing : tuple
        (loop type, design exit temperature °C, design temperature difference K).
    operation : tuple
        Names of (the operation schemes, the cooling-load scheme, the equipment list, the
        scheme's schedule).
    equipment : tuple
        (object type, name) of the machine.
    supply, demand : tuple
        What :func:`_loop_side` returns for each side.
    """
    schemes, load, equipment_list, schedule = operation
    fields = {"fluid_type": "Water", "plant_equipment_operation_scheme_name": schemes,
              "loop_temperature_setpoint_node_name": supply[3],
              "maximum_loop_temperature": 100, "minimum_loop_temperature": 3,  # °C
              "maximum_loop_flow_rate": "Autosize", "minimum_loop_flow_rate": 0,
              "plant_loop_volume": "Autocalculate", "load_distribution_scheme": "Optimal"}
    for side, (branches, connectors, inlet, outlet) in (("plant_side", supply),
                                                         ("demand_side", demand)):
        fields.update({f"{side}_inlet_node_name": inlet, f"{side}_outlet_node_name": outlet,
                       f"{side}_branch_list_name": branches,
                       f"{side}_connector_list_name": connectors})
    _add(model, "PlantLoop", name, fields)
    _add(model, "Sizing:Plant", None, {
        "plant_or_condenser_loop_name": name, "loop_type": sizing[0],
        "design_loop_exit_temperature": sizing[1],
        "loop_design_temperature_difference": sizing[2]})
    _add(model, "PlantEquipmentOperationSchemes", schemes, {
        "control_scheme_1_object_type": "PlantEquipmentOperation:CoolingLoad",
        "control_scheme_1_name": load, "control_scheme_1_schedule_name": schedule})
    _add(model, "PlantEquipmentOperation:CoolingLoad", load, {
        "load_range_1_lower_limit": 0, "load_range_1_upper_limit": 1000000000,
        "range_1_equipment_list_name": equipment_list})
    _add(model, "PlantEquipmentList", equipment_list, {"equipment": [
        {"equipment_object_type": equipment[0], "equipment_name": equipment[1]}]})


def _pump(model: Model, name: str, inlet: str, outlet: str, head: int,
          motor_efficiency: float) -> None:
    """An autosized ``Pump:VariableSpeed`` with power linear in flow; ``head`` in Pa."""
    _add(model, "Pump:VariableSpeed", name, {
        "inlet_node_name": inlet, "outlet_node_name": outlet,
        "design_maximum_flow_rate": "Autosize", "design_pump_head": head,
        "design_power_consumption": "Autosize", "motor_efficiency": motor_efficiency,
        "fraction_of_motor_inefficiencies_to_fluid_stream": 0.0,
        "coefficient_1_of_the_part_load_performance_curve": 0,
        "coefficient_2_of_the_part_load_performance_curve": 1,
        "coefficient_3_of_the_part_load_performance_curve": 0,
        "coefficient_4_of_the_part_load_performance_curve": 0,
        "design_minimum_flow_rate": 0, "pump_control_type": "Intermittent"})


def _quadratic(model: Model, name: str, c: tuple, x_range: tuple) -> None:
    """``Curve:Quadratic`` c0 + c1·x + c2·x² on x in ``x_range`` (min, max)."""
    _add(model, "Curve:Quadratic", name, {
        "coefficient1_constant": c[0], "coefficient2_x": c[1], "coefficient3_x_2": c[2],
        "minimum_value_of_x": x_range[0], "maximum_value_of_x": x_range[1]})


def _biquadratic(model: Model, name: str, c: tuple, x_range: tuple, y_range: tuple,
                 x_unit: str, output_range: Optional[tuple] = None) -> None:
    """``Curve:Biquadratic`` c0 + c1·x + c2·x² + c3·y + c4·y² + c5·x·y (y a temperature)."""
    fields = {"coefficient1_constant": c[0], "coefficient2_x": c[1], "coefficient3_x_2": c[2],
              "coefficient4_y": c[3], "coefficient5_y_2": c[4], "coefficient6_x_y": c[5],
              "minimum_value_of_x": x_range[0], "maximum_value_of_x": x_range[1],
              "minimum_value_of_y": y_range[0], "maximum_value_of_y": y_range[1],
              "input_unit_type_for_x": x_unit, "input_unit_type_for_y": "Temperature",
              "output_unit_type": "Dimensionless"}
    if output_range is not None:
        fields.update(minimum_curve_output=output_range[0], maximum_curve_output=output_range[1])
    _add(model, "Curve:Biquadratic", name, fields)


def _lookup_table(model: Model, name: str, x_range: tuple, x, y, output_max: float) -> None:
    """A one-variable ``Table:Lookup`` (cubic interpolation, linear extrapolation, output
    from 0 to ``output_max``) with its ``Table:IndependentVariable`` and list."""
    variable = f"{name}_IndependentVariable1"
    variables = f"{name}_IndependentVariableList"
    _add(model, "Table:IndependentVariable", variable, {
        "interpolation_method": "Cubic", "extrapolation_method": "Linear",
        "minimum_value": x_range[0], "maximum_value": x_range[1],
        "unit_type": "Dimensionless", "values": _items("value", x)})
    _add(model, "Table:IndependentVariableList", variables,
         {"independent_variables": _items("independent_variable_name", [variable])})
    _add(model, "Table:Lookup", name, {
        "independent_variable_list_name": variables, "minimum_output": 0.0,
        "maximum_output": output_max, "output_unit_type": "Dimensionless",
        "values": _items("output_value", y)})


# ----------------------------------------------------------------------- the building

def _simulation_and_site(model: Model, version: str) -> None:
    """Version, run control, location, design days, ground temperatures, sizing factors."""
    _add(model, "Version", None, {"version_identifier": version})
    _add(model, "Timestep", None, {"number_of_timesteps_per_hour": 4})
    _add(model, "Building", "Simple One Zone (Wireframe DXF)", {   # official name
        "north_axis": 0.0, "terrain": "Suburbs",
        "loads_convergence_tolerance_value": 0.04,           # W
        "temperature_convergence_tolerance_value": 0.004,    # K
        "solar_distribution": "MinimalShadowing",
        "maximum_number_of_warmup_days": 30, "minimum_number_of_warmup_days": 6})
    _add(model, "HeatBalanceAlgorithm", None, {"algorithm": "ConductionTransferFunction"})
    _add(model, "SurfaceConvectionAlgorithm:Inside", None, {"algorithm": "TARP"})
    _add(model, "SurfaceConvectionAlgorithm:Outside", None, {"algorithm": "DOE-2"})
    _add(model, "SimulationControl", None, {
        "do_zone_sizing_calculation": "Yes", "do_system_sizing_calculation": "Yes",
        "do_plant_sizing_calculation": "No",
        "run_simulation_for_sizing_periods": "No",
        "run_simulation_for_weather_file_run_periods": "Yes",
        "do_hvac_sizing_simulation_for_sizing_periods": "No",
        "maximum_number_of_hvac_sizing_simulation_passes": 1})
    _add(model, "RunPeriod", "RUNPERIOD 1", {
        "begin_month": 1, "begin_day_of_month": 1, "begin_year": 1991,
        "end_month": 12, "end_day_of_month": 31, "end_year": 1991,
        "day_of_week_for_start_day": "Tuesday",
        "use_weather_file_holidays_and_special_days": "Yes",
        "use_weather_file_daylight_saving_period": "Yes",
        "apply_weekend_holiday_rule": "No",
        "use_weather_file_rain_indicators": "Yes", "use_weather_file_snow_indicators": "Yes"})
    _add(model, "Site:Location", "CHICAGO_IL_USA TMY2-94846", {
        "latitude": 41.78, "longitude": -87.75, "time_zone": -6.0, "elevation": 190.0})
    _design_day(model, "CHICAGO_IL_USA Annual Heating 99% Design Conditions DB",
                month=1, day=8, day_type="WinterDesignDay", dry_bulb=-17.3, daily_range=0.0,
                wet_bulb=-17.3, wind=(4.9, 270), sky_clearness=0.0)
    _design_day(model, "CHICAGO_IL_USA Annual Cooling 1% Design Conditions DB/MCWB",
                month=7, day=3, day_type="SummerDesignDay", dry_bulb=31.5, daily_range=10.7,
                wet_bulb=23.0, wind=(5.3, 230), sky_clearness=1.0)
    surface_ground = (20.03, 20.03, 20.13, 20.3, 20.43, 20.52,          # °C, monthly
                      20.62, 20.77, 20.78, 20.55, 20.44, 20.2)
    _add(model, "Site:GroundTemperature:Shallow", None,
         _monthly("surface_ground_temperature", surface_ground))
    _add(model, "Site:GroundTemperature:BuildingSurface", None,
         _monthly("ground_temperature", surface_ground))
    _add(model, "Site:GroundTemperature:Deep", None,
         _monthly("deep_ground_temperature", [16.1] * 12))
    _add(model, "Sizing:Parameters", None,
         {"heating_sizing_factor": 1.3, "cooling_sizing_factor": 1.3})


def _design_day(model: Model, name: str, month: int, day: int, day_type: str,
                dry_bulb: float, daily_range: float, wet_bulb: float, wind: tuple,
                sky_clearness: float) -> None:
    """A ``SizingPeriod:DesignDay`` under an ASHRAE clear sky at 99 063 Pa.

    Temperatures in °C, ``daily_range`` in K, ``wind`` as (speed m/s, direction °).
    """
    _add(model, "SizingPeriod:DesignDay", name, {
        "month": month, "day_of_month": day, "day_type": day_type,
        "maximum_dry_bulb_temperature": dry_bulb, "daily_dry_bulb_temperature_range": daily_range,
        "humidity_condition_type": "WetBulb", "wetbulb_or_dewpoint_at_maximum_dry_bulb": wet_bulb,
        "barometric_pressure": 99063.0, "wind_speed": wind[0], "wind_direction": wind[1],
        "rain_indicator": "No", "snow_indicator": "No", "daylight_saving_time_indicator": "No",
        "solar_model_indicator": "ASHRAEClearSky", "sky_clearness": sky_clearness})


def _schedules(model: Model) -> None:
    """Schedule type limits and the schedules shared by both rooms."""
    _add(model, "ScheduleTypeLimits", "Any Number", {})
    _add(model, "ScheduleTypeLimits", "CW Loop Any Number", {})
    _add(model, "ScheduleTypeLimits", "Fraction",
         {"lower_limit_value": 0.0, "upper_limit_value": 1.0, "numeric_type": "Continuous"})
    _add(model, "ScheduleTypeLimits", "Temperature",
         {"lower_limit_value": -60, "upper_limit_value": 200, "numeric_type": "Continuous",
          "unit_type": "Temperature"})
    for name, upper in (("Control Type", 4), ("CW Loop On/Off", 1), ("Tower On/Off", 1)):
        _add(model, "ScheduleTypeLimits", name,
             {"lower_limit_value": 0, "upper_limit_value": upper, "numeric_type": "Discrete"})

    _all_year(model, "ALWAYS_ON", "Fraction", 1.0)
    _all_year(model, "FanAndCoilAvailSched", "Fraction", 1.0)
    _all_year(model, "Zone Control Type Sched", "Control Type", 4.0)   # 4: dual set point
    _three_periods(model, "Heating Setpoints", "Temperature", 20.0)    # °C
    _three_periods(model, "Cooling Setpoints", "Temperature", 23.0)    # °C
    # Outdoor-air fraction: the economizer's minimum, all outdoor air in the day.
    _compact(model, "OAFractionSched", "Fraction", [
        "Through: 12/31", "For: AllDays",
        "Until: 7:00", 0.05, "Until: 18:00", 1.0, "Until: 24:00", 0.05])
    # Thermal-comfort inputs of the (empty) People objects.
    _all_year(model, "Activity Sch", "Any Number", 131.8)     # W/person
    _all_year(model, "Air Velo Sch", "Any Number", 0.137)     # m/s
    _all_year(model, "Clothing Sch", "Any Number", 1.0)       # clo
    _all_year(model, "Work Eff Sch", "Any Number", 0.0)
    _compact(model, "OFFICE OCCUPANCY", "Fraction", [
        "Through: 12/31",
        "For: WeekDays SummerDesignDay", "Until: 6:00", 0.0, "Until: 7:00", 0.1,
        "Until: 8:00", 0.5, "Until: 12:00", 1.0, "Until: 13:00", 0.5, "Until: 16:00", 1.0,
        "Until: 17:00", 0.5, "Until: 18:00", 0.1, "Until: 24:00", 0.0,
        "For: AllOtherDays", "Until: 24:00", 0.0])
    _compact(model, "LIGHTS-1", "Fraction", [
        "Through: 12/31",
        "For: Weekdays SummerDesignDay WinterDesignDay", "Until: 9:00", 0.05,
        "Until: 10:00", 0.9, "Until: 11:00", 0.95, "Until: 12:00", 1.0, "Until: 13:00", 0.95,
        "Until: 14:00", 0.8, "Until: 15:00", 0.9, "Until: 17:00", 1.0, "Until: 24:00", 0.05,
        "For: AllOtherDays", "Until: 24:00", 0.05])
    _compact(model, "BLDG_EQUIP_SCH", "Fraction", [
        "Through: 12/31",
        "For: Weekdays", "Until: 08:00", 0.4, "Until: 12:00", 0.9, "Until: 13:00", 0.8,
        "Until: 17:00", 0.9, "Until: 18:00", 0.5, "Until: 24:00", 0.4,
        "For: SummerDesignDay", "Until: 24:00", 1.0,
        "For: Saturday", "Until: 06:00", 0.3, "Until: 08:00", 0.4, "Until: 12:00", 0.5,
        "Until: 17:00", 0.35, "Until: 24:00", 0.3,
        "For: WinterDesignDay", "Until: 24:00", 0.0,
        "For: Sunday Holidays AllOtherDays", "Until: 24:00", 0.3])
    # IT equipment: design power all the time, CPU loading by time of day.
    _add(model, "Schedule:Constant", "Data Center Operation Schedule",
         {"schedule_type_limits_name": "Any Number", "hourly_value": 1.0})
    _compact(model, CPU_SCHEDULE, "Any Number", [
        "Through: 12/31",
        "For: SummerDesignDay", "Until: 24:00", 1.0,
        "For: AllOtherDays", "Until: 6:00", 0.5, "Until: 8:00", 0.75, "Until: 18:00", 1.0,
        "Until: 24:00", 0.8])
    # Plant: chilled-water set point (°C), operation and a (unused) load-profile fraction.
    _all_year(model, "CW Loop Temp Schedule", "CW Loop Any Number", 7.0, upper_case=True)
    _all_year(model, "Chiller AlwaysOnSchedule", "CW Loop On/Off", 1.0, upper_case=True)
    _all_year(model, "Tower AlwaysOnSchedule", "Tower On/Off", 1.0, upper_case=True)
    _all_year(model, "Load Profile Flow Frac Schedule", "CW Loop Any Number", 1.0,
              upper_case=True)


def _materials_and_constructions(model: Model) -> None:
    """Materials (m, W/(m·K), kg/m³, J/(kg·K)) and the five constructions."""
    # name: roughness, thickness, conductivity, density, specific heat,
    #       absorptance thermal, solar, visible
    materials = {
        "1IN Stucco": ("Smooth", 0.0253, 0.6918, 1858.0, 837.0, 0.9, 0.92, 0.92),
        "8IN Concrete HW": ("MediumRough", 0.2033, 1.7296, 2243.0, 837.0, 0.9, 0.65, 0.65),
        "Wall Insulation [5]": ("MediumRough", 0.0453, 0.0432, 91.0, 837.0, 0.9, 0.5, 0.5),
        "1/2IN Gypsum": ("Smooth", 0.0127, 0.16, 784.9, 830.0, 0.9, 0.92, 0.92),
        "C5 - 4 IN HW CONCRETE":
            ("MediumRough", 0.1014984, 1.729577, 2242.585, 836.8, 0.9, 0.65, 0.65),
        "C19 - 2 IN LIGHT WEIGHT CONCRETE":
            ("MediumRough", 0.050810162, 0.1298912, 480.5539, 836.8, 0.9, 0.2, 0.2),
        "E1 - 3 / 4 IN PLASTER OR GYP BOARD":
            ("Smooth", 0.01905, 0.7264224, 1601.846, 836.8, 0.9, 0.92, 0.92),
        "C6 - 8 IN CLAY TILE":
            ("Smooth", 0.2033016, 0.5707605, 1121.292, 836.8, 0.9, 0.82, 0.82),
    }
    keys = ("roughness", "thickness", "conductivity", "density", "specific_heat",
            "thermal_absorptance", "solar_absorptance", "visible_absorptance")
    for name, values in materials.items():
        _add(model, "Material", name, dict(zip(keys, values, strict=True)))
    _add(model, "Material:NoMass", "R19LAYER", {
        "roughness": "Rough", "thermal_resistance": 3.344,   # m²·K/W
        "thermal_absorptance": 0.9, "solar_absorptance": 0.75, "visible_absorptance": 0.75})

    constructions = {   # outside layer first
        "ext-walls": ("1IN Stucco", "8IN Concrete HW", "Wall Insulation [5]", "1/2IN Gypsum"),
        "FLOOR": ("C5 - 4 IN HW CONCRETE",),
        "ROOF19": ("R19LAYER",),
        "PARTITION": ("E1 - 3 / 4 IN PLASTER OR GYP BOARD", "C6 - 8 IN CLAY TILE",
                      "E1 - 3 / 4 IN PLASTER OR GYP BOARD"),
        "PLENUM FLOOR": ("C19 - 2 IN LIGHT WEIGHT CONCRETE",),
    }
    for name, layers in constructions.items():
        fields = {"outside_layer": layers[0]}
        fields.update({f"layer_{i}": layer for i, layer in enumerate(layers[1:], start=2)})
        _add(model, "Construction", name, fields)


def _geometry(model: Model) -> None:
    """The four zones and their 24 surfaces (world coordinates, m)."""
    _add(model, "GlobalGeometryRules", None, {
        "starting_vertex_position": "UpperLeftCorner",
        "vertex_entry_direction": "Counterclockwise", "coordinate_system": "World"})
    for system in _SYSTEMS:
        for zone in (system.zone, system.plenum):
            _add(model, "Zone", zone, {
                "direction_of_relative_north": 0.0, "x_origin": 0.0, "y_origin": 0.0,
                "z_origin": 0.0, "type": 1, "multiplier": 1,
                "ceiling_height": "Autocalculate", "volume": "Autocalculate"})

    west, east = _footprint(0.0, 15.24), _footprint(15.24, 32.24)
    ground, raised_floor, roof = 0.0, 0.5, 4.572    # heights, m
    # Walls: the rooms (Zn...) stand on the plenums (PZn...) on the same plan.
    for p, (west_zone, east_zone), (low, high), west_partition_other_side in (
            ("Zn", ZONES, (raised_floor, roof), "Zn002:Partiton001"),
            # The official West plenum partition names itself as its other side.
            ("PZn", SUPPLY_PLENUMS, (ground, raised_floor), "PZn001:Partiton001")):
        for side, zone, room, end_wall, end_edge in (
                ("W", west_zone, west, "Wall004", (west.nw, west.sw)),
                ("E", east_zone, east, "Wall002", (east.se, east.ne))):
            for wall, edge in ((f"Wall001{side}", (room.sw, room.se)),   # south
                               (f"Wall003{side}", (room.ne, room.nw)),   # north
                               (end_wall, end_edge)):                    # west or east end
                _surface(model, f"{p}001:{wall}", "Wall", "ext-walls", zone,
                         _wall(*edge, low, high), "Outdoors", 0.5)
        partition = _wall(west.se, west.ne, low, high)
        _surface(model, f"{p}001:Partiton001", "Wall", "PARTITION", west_zone, partition,
                 west_partition_other_side, 0.5)
        _surface(model, f"{p}002:Partiton001", "Wall", "PARTITION", east_zone,
                 _other_side(partition), f"{p}001:Partiton001", 0.5)
    # Floors, plenum ceilings and roofs. The rooms' floors name their construction
    # "Plenum Floor" (official; EnergyPlus names are case-insensitive).
    for side, system, room in (("W", _WEST, west), ("E", _EAST, east)):
        # floors seen from below (their outside), starting at the south-east corner
        floor = _level((room.se, room.sw, room.nw, room.ne), raised_floor)
        _surface(model, f"Zn001:Flr001{side}", "Floor", "Plenum Floor", system.zone, floor,
                 f"PZn001:Ceiling{side}", 1.0)
        _surface(model, f"PZn001:Ceiling{side}", "Roof", "Plenum Floor", system.plenum,
                 _other_side(floor), f"Zn001:Flr001{side}", 1.0)
        _surface(model, f"PZn001:Flr001{side}", "Floor", "FLOOR", system.plenum,
                 _level((room.se, room.sw, room.nw, room.ne), ground), "Ground", 1.0)
        _surface(model, f"Zn001:Roof001{side}", "Roof", "ROOF19", system.zone,
                 _level((room.nw, room.sw, room.se, room.ne), roof), "Outdoors", 0.0)


def _internal_gains(model: Model, system: _ZoneSystem) -> None:
    """One room's IT equipment, lights, and the zero-level people and plug loads."""
    zone = system.zone
    ite = {
        "zone_or_space_name": zone, "air_flow_calculation_method": system.ite_air_flow_method,
        "design_power_input_calculation_method": "Watts/Area",
        "watts_per_floor_area": 200,                              # W/m²
        "design_power_input_schedule_name": "Data Center Operation Schedule",
        "cpu_loading_schedule_name": CPU_SCHEDULE,
        "cpu_power_input_function_of_loading_and_air_temperature_curve_name":
            "Data Center Servers Power fLoadTemp",
        "design_fan_power_input_fraction": 0.4,
        "design_fan_air_flow_rate_per_power_input": 0.0001,       # m³/s per W
        "air_flow_function_of_loading_and_air_temperature_curve_name":
            "Data Center Servers Airflow fLoadTemp",
        "fan_power_input_function_of_flow_curve_name": "ECM FanPower fFlow",
        "design_entering_air_temperature": 15,                    # °C
        "environmental_class": "A3", "air_inlet_connection_type": "AdjustedSupply",
        "supply_air_node_name": f"{system.prefix} Zone Inlet Node",
        "design_recirculation_fraction": 0.1,
        "recirculation_function_of_loading_and_supply_temperature_curve_name":
            "Data Center Recirculation fLoadTemp",
        "design_electric_power_supply_efficiency": 0.9,           # UPS
        "electric_power_supply_efficiency_function_of_part_load_ratio_curve_name":
            "UPS Efficiency fPLR",
        "fraction_of_electric_power_supply_losses_to_zone": 1,
        "cpu_end_use_subcategory": "ITE-CPU", "fan_end_use_subcategory": "ITE-Fans",
        "electric_power_supply_end_use_subcategory": "ITE-UPS"}
    if system.ite_approach is not None:
        ite.update(supply_temperature_difference=system.ite_approach[0],   # K
                   return_temperature_difference=system.ite_approach[1])
    _add(model, "ElectricEquipment:ITE:AirCooled", system.ite, ite)
    _add(model, "Lights", f"{zone} Lights", {
        "zone_or_zonelist_or_space_or_spacelist_name": zone, "schedule_name": "LIGHTS-1",
        "design_level_calculation_method": "LightingLevel", "lighting_level": 284,   # W
        "return_air_fraction": 0.0, "fraction_radiant": 0.59, "fraction_visible": 0.2,
        "fraction_replaceable": 0, "end_use_subcategory": "GeneralLights"})
    _add(model, "People", f"{zone} PEOPLE", {
        "zone_or_zonelist_or_space_or_spacelist_name": zone,
        "number_of_people_schedule_name": "OFFICE OCCUPANCY",
        "number_of_people_calculation_method": "People", "number_of_people": 0,
        "fraction_radiant": 0.3, "activity_level_schedule_name": "Activity Sch",
        "carbon_dioxide_generation_rate": 3.82e-08,               # m³/(s·W)
        "work_efficiency_schedule_name": "Work Eff Sch",
        "clothing_insulation_calculation_method": "ClothingInsulationSchedule",
        "clothing_insulation_schedule_name": "Clothing Sch",
        "air_velocity_schedule_name": "Air Velo Sch", "thermal_comfort_model_1_type": "Fanger",
        "mean_radiant_temperature_calculation_type": "EnclosureAveraged"})
    _add(model, "ElectricEquipment", f"{zone}_MiscPlug_Equip", {
        "zone_or_zonelist_or_space_or_spacelist_name": zone, "schedule_name": "BLDG_EQUIP_SCH",
        "design_level_calculation_method": "EquipmentLevel", "design_level": 0.0,
        "fraction_latent": 0.0, "fraction_radiant": system.plug_fraction_radiant,
        "fraction_lost": 0.0, "end_use_subcategory": "MiscPlug"})


def _zone_air_loop(model: Model, system: _ZoneSystem) -> None:
    """One room's air loop, from its return node through the components to its zone, with
    its controls, set-point managers, schedules, thermostat and sizing."""
    _air_loop_supply_side(model, system)
    _air_loop_controls(model, system)
    _air_loop_demand_side(model, system)
    _zone_and_system_sizing(model, system)


def _air_loop_supply_side(model: Model, system: _ZoneSystem) -> None:
    """The loop, its one branch, the outdoor-air system and the components in series."""
    p = system.prefix
    return_node, loop_outlet = f"{p} Zone Return Air Node", f"{p} Air Loop Outlet Node"
    dec_outlet, iec_outlet, dx_outlet = system.setpoint_nodes[:3]
    fan_outlet = f"{p} Zone Supply Fan Outlet Node"
    outdoor, relief = f"{p} Outside Air Inlet Node", f"{p} Relief Air Outlet Node"
    dx_schedule, cw_schedule = f"{p}DXCCoilAvailSched", f"{p}ChWaterCoilAvailSched"

    _add(model, "AirLoopHVAC", f"{p} Zone Air System", {
        "controller_list_name": f"{p} Data Center Sys Controllers",
        "availability_manager_list_name": f"{p} Data Center Avail List",
        "design_supply_air_flow_rate": "Autosize",
        "branch_list_name": f"{p} Zone Air Loop Branches",
        "supply_side_inlet_node_name": return_node,
        "demand_side_outlet_node_name": f"{p} Return Air Mixer Outlet",
        "demand_side_inlet_node_names": f"{p} Zone Equipment Inlet Node",
        "supply_side_outlet_node_names": loop_outlet})
    _add(model, "BranchList", f"{p} Zone Air Loop Branches",
         {"branches": _items("branch_name", [f"{p} Zone Air Loop Main Branch"])})
    _branch(model, f"{p} Zone Air Loop Main Branch", _chain(return_node, [
        ("AirLoopHVAC:OutdoorAirSystem", f"{p} Zone OA System", system.mixed_air_node),
        ("Fan:VariableVolume", system.supply_fan, fan_outlet),
        ("EvaporativeCooler:Direct:ResearchSpecial", f"{p} Data Center DEC", dec_outlet),
        ("EvaporativeCooler:Indirect:ResearchSpecial", f"{p} Data Center IEC", iec_outlet),
        ("CoilSystem:Cooling:DX", f"{p} Zone DX Cooling Coil", dx_outlet),
        ("Coil:Cooling:Water", f"{p} Zone CW Cooling Coil", loop_outlet)]))

    # Outdoor-air system: the mixer, and the outdoor-air inlets (the economizer's and the
    # indirect cooler's secondary air).
    _add(model, "AirLoopHVAC:OutdoorAirSystem", f"{p} Zone OA System", {
        "controller_list_name": f"{p} Data Center OA Controllers",
        "outdoor_air_equipment_list_name": f"{p} Data Center OA Equipment"})
    _add(model, "AirLoopHVAC:OutdoorAirSystem:EquipmentList", f"{p} Data Center OA Equipment",
         {"component_1_object_type": "OutdoorAir:Mixer",
          "component_1_name": f"{p} Data Center OAM Box"})
    _add(model, "OutdoorAir:Mixer", f"{p} Data Center OAM Box", {
        "mixed_air_node_name": system.mixed_air_node, "outdoor_air_stream_node_name": outdoor,
        "relief_air_stream_node_name": relief, "return_air_stream_node_name": return_node})
    lists = system.outdoor_node_lists
    for node_list, node in ((f"{lists}OutsideAirInletNodes", outdoor),
                            (f"{lists}IECOutsideAirInletNodes",
                             f"{p} IEC Secondary Air Inlet Node")):
        _add(model, "NodeList", node_list, {"nodes": _items("node_name", [node])})
        _add(model, "OutdoorAir:NodeList", None,
             {"nodes": _items("node_or_nodelist_name", [node_list])})

    _add(model, "Fan:VariableVolume", system.supply_fan, {
        "availability_schedule_name": "FanAndCoilAvailSched",
        "fan_total_efficiency": 0.7, "pressure_rise": 300.0,        # Pa
        "maximum_flow_rate": "Autosize",
        "fan_power_minimum_flow_rate_input_method": "Fraction",
        "fan_power_minimum_flow_fraction": 0.25,
        "motor_efficiency": 0.9, "motor_in_airstream_fraction": 0.0,
        # part-load power: c1 + c2·f + c3·f² + c4·f³ + c5·f⁴ of the flow fraction f
        "fan_power_coefficient_1": 0.35071223, "fan_power_coefficient_2": 0.30850535,
        "fan_power_coefficient_3": -0.54137364, "fan_power_coefficient_4": 0.87198823,
        "fan_power_coefficient_5": 0.0,
        "air_inlet_node_name": system.mixed_air_node, "air_outlet_node_name": fan_outlet})
    _add(model, "EvaporativeCooler:Direct:ResearchSpecial", f"{p} Data Center DEC", {
        "availability_schedule_name": "ALWAYS_ON", "cooler_design_effectiveness": 0.7,
        "primary_air_design_flow_rate": "Autosize",
        "recirculating_water_pump_design_power": 30.0,            # W
        "air_inlet_node_name": fan_outlet, "air_outlet_node_name": dec_outlet,
        "sensor_node_name": dec_outlet,
        "drift_loss_fraction": 0.0, "blowdown_concentration_ratio": 3.0,
        # °C, limits on the cooler's inlet air
        "evaporative_operation_minimum_drybulb_temperature": 16.0,
        "evaporative_operation_maximum_limit_wetbulb_temperature": system.dec_max_wet_bulb,
        "evaporative_operation_maximum_limit_drybulb_temperature": system.dec_max_dry_bulb})
    _add(model, "EvaporativeCooler:Indirect:ResearchSpecial", f"{p} Data Center IEC", {
        "availability_schedule_name": "ALWAYS_ON",
        "cooler_wetbulb_design_effectiveness": 0.7,
        "wetbulb_effectiveness_flow_ratio_modifier_curve_name": "IECEffWBFlowMod",
        "cooler_drybulb_design_effectiveness": 0.72,
        "drybulb_effectiveness_flow_ratio_modifier_curve_name": "IECEffDBFlowMod",
        "recirculating_water_pump_design_power": "Autosize",
        "water_pump_power_sizing_factor": 150.0,                  # W per m³/s
        "water_pump_power_modifier_curve_name": "IECPumpPowerMod",
        "secondary_air_design_flow_rate": "Autosize",
        "secondary_air_flow_scaling_factor": 1.4,
        "secondary_air_fan_design_power": "Autosize",
        "secondary_air_fan_sizing_specific_power": 200.0,         # W per m³/s
        "secondary_air_fan_power_modifier_curve_name": "IECFanPowerMod",
        "primary_air_inlet_node_name": dec_outlet, "primary_air_outlet_node_name": iec_outlet,
        "primary_air_design_flow_rate": "Autosize",
        "dewpoint_effectiveness_factor": 0.9,
        "secondary_air_inlet_node_name": f"{p} IEC Secondary Air Inlet Node",
        "secondary_air_outlet_node_name": f"{p} IEC Secondary Air Outlet Node",
        "sensor_node_name": iec_outlet,
        "drift_loss_fraction": 0.0,
        # °C: dry operation up to this outdoor dry bulb, evaporative operation up to 24 °C
        # outdoor wet bulb and down to this secondary-air dry bulb
        "dry_operation_maximum_limit_outdoor_drybulb_temperature":
            system.iec_dry_max_outdoor_dry_bulb,
        "evaporative_operation_maximum_limit_outdoor_wetbulb_temperature": 24.0,
        "evaporative_operation_minimum_limit_secondary_air_drybulb_temperature":
            system.iec_wet_min_secondary_dry_bulb})
    _add(model, "CoilSystem:Cooling:DX", f"{p} Zone DX Cooling Coil", {
        "availability_schedule_name": dx_schedule,
        "dx_cooling_coil_system_inlet_node_name": iec_outlet,
        "dx_cooling_coil_system_outlet_node_name": dx_outlet,
        "dx_cooling_coil_system_sensor_node_name": dx_outlet,
        "cooling_coil_object_type": "Coil:Cooling:DX:SingleSpeed",
        "cooling_coil_name": f"{p} DX Cooling Coil",
        "dehumidification_control_type": "None",
        "run_on_sensible_load": "Yes", "run_on_latent_load": "No"})
    _add(model, "Coil:Cooling:DX:SingleSpeed", f"{p} DX Cooling Coil", {
        "availability_schedule_name": dx_schedule,
        "gross_rated_total_cooling_capacity": "Autosize",
        "gross_rated_sensible_heat_ratio": "Autosize", "gross_rated_cooling_cop": 3.0,
        "rated_air_flow_rate": "Autosize",
        "2023_rated_evaporator_fan_power_per_volume_flow_rate": 934.4,   # W per m³/s
        "air_inlet_node_name": iec_outlet, "air_outlet_node_name": dx_outlet,
        "total_cooling_capacity_function_of_temperature_curve_name": "DXSysACCoolCapFT",
        "total_cooling_capacity_function_of_flow_fraction_curve_name": "DXSysACCoolCapFFF",
        "energy_input_ratio_function_of_temperature_curve_name": "DXSysACCoolEIRFT",
        "energy_input_ratio_function_of_flow_fraction_curve_name": "DXSysACCoolEIRFFF",
        "part_load_fraction_correlation_curve_name": "DXSysACCoolPLFFPLR",
        "report_ashrae_standard_127_performance_ratings": "Yes"})
    autosized = ("design_water_flow_rate", "design_air_flow_rate",
                 "design_inlet_water_temperature", "design_inlet_air_temperature",
                 "design_outlet_air_temperature", "design_inlet_air_humidity_ratio",
                 "design_outlet_air_humidity_ratio")
    _add(model, "Coil:Cooling:Water", f"{p} Zone CW Cooling Coil", {
        "availability_schedule_name": cw_schedule, **dict.fromkeys(autosized, "Autosize"),
        "water_inlet_node_name": f"{p} CWCoil Water Inlet Node",
        "water_outlet_node_name": f"{p} CWCoil Water Outlet Node",
        "air_inlet_node_name": dx_outlet, "air_outlet_node_name": loop_outlet,
        "type_of_analysis": "SimpleAnalysis", "heat_exchanger_configuration": "CrossFlow"})
    # Which coil cools: on in the official three-period form, off all year.
    for schedule, on in ((dx_schedule, system.dx_coil_on),
                         (cw_schedule, system.chilled_water_coil_on)):
        if on:
            _three_periods(model, schedule, "Fraction", 1.0)
        else:
            _all_year(model, schedule, "Fraction", 0.0)


def _air_loop_controls(model: Model, system: _ZoneSystem) -> None:
    """Economizer, chilled-water valve, set-point managers and availability of one loop."""
    p = system.prefix
    _add(model, "AirLoopHVAC:ControllerList", f"{p} Data Center OA Controllers", {
        "controller_1_object_type": "Controller:OutdoorAir",
        "controller_1_name": f"{p} Data Center OA Controller"})
    _add(model, "Controller:OutdoorAir", f"{p} Data Center OA Controller", {
        "relief_air_outlet_node_name": f"{p} Relief Air Outlet Node",
        "return_air_node_name": f"{p} Zone Return Air Node",
        "mixed_air_node_name": system.mixed_air_node,
        "actuator_node_name": f"{p} Outside Air Inlet Node",
        "minimum_outdoor_air_flow_rate": "Autosize", "maximum_outdoor_air_flow_rate": "Autosize",
        "economizer_control_type": "FixedDryBulb",
        # °C: outdoor air used between these dry bulbs (the dew-point limit applies only to
        # the dew-point economizer types)
        "economizer_maximum_limit_dry_bulb_temperature": system.economizer_max_dry_bulb,
        "economizer_maximum_limit_dewpoint_temperature": 13.5,
        "economizer_minimum_limit_dry_bulb_temperature": -20.0,
        "lockout_type": "NoLockout", "minimum_limit_type": "FixedMinimum",
        "minimum_outdoor_air_schedule_name": "OAFractionSched"})
    _add(model, "AirLoopHVAC:ControllerList", f"{p} Data Center Sys Controllers", {
        "controller_1_object_type": "Controller:WaterCoil",
        "controller_1_name": f"{p} CW Coil Controller"})
    _add(model, "Controller:WaterCoil", f"{p} CW Coil Controller", {
        "control_variable": "Temperature", "action": "Reverse", "actuator_variable": "Flow",
        "sensor_node_name": f"{p} Air Loop Outlet Node",
        "actuator_node_name": f"{p} CWCoil Water Inlet Node",
        "controller_convergence_tolerance": "Autosize",
        "maximum_actuated_flow": "Autosize", "minimum_actuated_flow": 0.0})

    _add(model, "NodeList", f"{p} Sys Setpoint nodes",
         {"nodes": _items("node_name", system.setpoint_nodes)})
    _add(model, "SetpointManager:SingleZone:Cooling", system.setpoint_manager, {
        "control_variable": "Temperature",
        "minimum_supply_air_temperature": 12, "maximum_supply_air_temperature": 18,   # °C
        "control_zone_name": system.zone, "zone_node_name": f"{p} Zone Air Node",
        "zone_inlet_node_name": f"{p} Zone Inlets",
        "setpoint_node_or_nodelist_name": f"{p} Sys Setpoint nodes"})
    _add(model, "SetpointManager:MixedAir", f"{p} Zone Mixed Air Temp Manager", {
        "control_variable": "Temperature",
        "reference_setpoint_node_name": f"{p} Air Loop Outlet Node",
        "fan_inlet_node_name": system.mixed_air_node,
        "fan_outlet_node_name": f"{p} Zone Supply Fan Outlet Node",
        "setpoint_node_or_nodelist_name": system.mixed_air_node})

    _add(model, "AvailabilityManagerAssignmentList", f"{p} Data Center Avail List", {
        "managers": [{"availability_manager_object_type": "AvailabilityManager:Scheduled",
                      "availability_manager_name": f"{p} Data Center Avail"}]})
    _add(model, "AvailabilityManager:Scheduled", f"{p} Data Center Avail",
         {"schedule_name": "FanAndCoilAvailSched"})


def _air_loop_demand_side(model: Model, system: _ZoneSystem) -> None:
    """Supply plenum, splitter, VAV terminal, zone equipment, thermostat and return path."""
    p, zone = system.prefix, system.zone
    equipment_inlet, plenum_outlet = f"{p} Zone Equipment Inlet Node", f"{p} Plenum Outlet Node"
    terminal_inlet, zone_inlet = f"{p} Zone ATU Inlet Node", f"{p} Zone Inlet Node"
    mixer_outlet = f"{p} Return Air Mixer Outlet"

    _add(model, "AirLoopHVAC:SupplyPath", f"{p}SysSupplyPath", {
        "supply_air_path_inlet_node_name": equipment_inlet,
        "components": [
            {"component_object_type": "AirLoopHVAC:SupplyPlenum",
             "component_name": f"{p} Supply Plenum"},
            {"component_object_type": "AirLoopHVAC:ZoneSplitter",
             "component_name": f"{p} Supply Air Splitter"}]})
    _add(model, "AirLoopHVAC:SupplyPlenum", f"{p} Supply Plenum", {
        "zone_name": system.plenum, "zone_node_name": f"{p} Plenum Zone Node",
        "inlet_node_name": equipment_inlet,
        "nodes": _items("outlet_node_name", [plenum_outlet])})
    _add(model, "AirLoopHVAC:ZoneSplitter", f"{p} Supply Air Splitter", {
        "inlet_node_name": plenum_outlet, "nodes": _items("outlet_node_name", [terminal_inlet])})
    _add(model, "AirTerminal:SingleDuct:VAV:NoReheat", f"{p} Zone VAV System", {
        "availability_schedule_name": "FanAndCoilAvailSched",
        "air_outlet_node_name": zone_inlet, "air_inlet_node_name": terminal_inlet,
        "maximum_air_flow_rate": "Autosize",
        "zone_minimum_air_flow_input_method": "Constant",
        "constant_minimum_air_flow_fraction": 0.4})
    _add(model, "ZoneHVAC:AirDistributionUnit", f"{p} Zone ATU", {
        "air_distribution_unit_outlet_node_name": zone_inlet,
        "air_terminal_object_type": "AirTerminal:SingleDuct:VAV:NoReheat",
        "air_terminal_name": f"{p} Zone VAV System"})
    _add(model, "ZoneHVAC:EquipmentList", f"{p} Zone Equipment", {
        "load_distribution_scheme": "SequentialLoad",
        "equipment": [{"zone_equipment_object_type": "ZoneHVAC:AirDistributionUnit",
                       "zone_equipment_name": f"{p} Zone ATU",
                       "zone_equipment_cooling_sequence": 1,
                       "zone_equipment_heating_or_no_load_sequence": 1}]})
    _add(model, "NodeList", f"{p} Zone Inlets", {"nodes": _items("node_name", [zone_inlet])})
    _add(model, "ZoneHVAC:EquipmentConnections", None, {
        "zone_name": zone, "zone_conditioning_equipment_list_name": f"{p} Zone Equipment",
        "zone_air_inlet_node_or_nodelist_name": f"{p} Zone Inlets",
        "zone_air_node_name": f"{p} Zone Air Node",
        "zone_return_air_node_or_nodelist_name": f"{p} Zone Return Node"})
    _add(model, "ZoneControl:Thermostat", f"{zone} Thermostat", {
        "zone_or_zonelist_name": zone, "control_type_schedule_name": "Zone Control Type Sched",
        "control_1_object_type": "ThermostatSetpoint:DualSetpoint",
        "control_1_name": "Temperature Setpoints"})

    _add(model, "AirLoopHVAC:ReturnPath", f"{p}SysReturnPath", {
        "return_air_path_outlet_node_name": mixer_outlet,
        "components": [{"component_object_type": "AirLoopHVAC:ZoneMixer",
                        "component_name": system.zone_mixer}]})
    _add(model, "AirLoopHVAC:ZoneMixer", system.zone_mixer, {
        "outlet_node_name": mixer_outlet,
        "nodes": _items("inlet_node_name", [f"{p} Zone Return Node"])})


def _zone_and_system_sizing(model: Model, system: _ZoneSystem) -> None:
    """``Sizing:Zone`` (°C, kg/kg) with its outdoor-air specification, and ``Sizing:System``."""
    zone = system.zone
    _add(model, "DesignSpecification:OutdoorAir", f"SZ DSOA {zone}", {
        "outdoor_air_method": "Flow/Person",
        "outdoor_air_flow_per_person": 0.0125,                 # m³/s (and nobody is there)
        "outdoor_air_flow_per_zone_floor_area": 0.0, "outdoor_air_flow_per_zone": 0.0})
    _add(model, "Sizing:Zone", None, {
        "zone_or_zonelist_name": zone,
        "zone_cooling_design_supply_air_temperature_input_method": "SupplyAirTemperature",
        "zone_cooling_design_supply_air_temperature": 13.0,
        "zone_heating_design_supply_air_temperature_input_method": "SupplyAirTemperature",
        "zone_heating_design_supply_air_temperature": 30.0,
        "zone_cooling_design_supply_air_humidity_ratio": 0.0075,
        "zone_heating_design_supply_air_humidity_ratio": 0.004,
        "design_specification_outdoor_air_object_name": f"SZ DSOA {zone}",
        "zone_heating_sizing_factor": 0.0, "zone_cooling_sizing_factor": 0.0,
        "cooling_design_air_flow_method": "DesignDay", "cooling_design_air_flow_rate": 0,
        "heating_design_air_flow_method": "DesignDay", "heating_design_air_flow_rate": 0,
        "account_for_dedicated_outdoor_air_system": "No",
        "dedicated_outdoor_air_system_control_strategy": "NeutralSupplyAir",
        "dedicated_outdoor_air_low_setpoint_temperature_for_design": "Autosize",
        "dedicated_outdoor_air_high_setpoint_temperature_for_design": "Autosize"})
    humidity = system.sizing_humidity_ratio
    _add(model, "Sizing:System", None, {
        "airloop_name": f"{system.prefix} Zone Air System",
        "type_of_load_to_size_on": "Sensible", "design_outdoor_air_flow_rate": "Autosize",
        "central_heating_maximum_system_air_flow_ratio": 0.4,
        "preheat_design_temperature": 7.0, "preheat_design_humidity_ratio": humidity,
        "precool_design_temperature": system.sizing_precool,
        "precool_design_humidity_ratio": humidity,
        "central_cooling_design_supply_air_temperature": 12.8,
        "central_heating_design_supply_air_temperature": system.sizing_heating_supply,
        "type_of_zone_sum_to_use": "NonCoincident",
        "100_outdoor_air_in_cooling": "Yes", "100_outdoor_air_in_heating": "No",
        "central_cooling_design_supply_air_humidity_ratio": humidity,
        "central_heating_design_supply_air_humidity_ratio": humidity,
        "cooling_supply_air_flow_rate_method": "DesignDay",
        "heating_supply_air_flow_rate_method": "DesignDay"})


def _thermostat_setpoints(model: Model) -> None:
    """The dual set point both thermostats use (schedules in :func:`_schedules`)."""
    _add(model, "ThermostatSetpoint:DualSetpoint", "Temperature Setpoints", {
        "heating_setpoint_temperature_schedule_name": "Heating Setpoints",
        "cooling_setpoint_temperature_schedule_name": "Cooling Setpoints"})


def _chilled_water_plant(model: Model) -> None:
    """Pump, then chiller or bypass, on the supply side; the coils or a bypass on demand."""
    supply = _loop_side(
        model, "Cooling Supply Side Branches", "Cooling Supply Side Connectors",
        "CW Loop Supply Splitter", "CW Loop Supply Mixer", [
            ("CW Supply Pump Branch", "Pump:VariableSpeed", "CW Circ Pump",
             "CW Supply Inlet Node", "CW Pump Outlet Node"),
            ("CW Supply Chiller Branch", "Chiller:Electric", "Chiller",
             "Chiller Inlet Node", "Chiller Outlet Node"),
            ("CW Supply Bypass Branch", _PIPE, "CW Supply Side Bypass Pipe",
             "CW Supply Bypass Inlet Node", "CW Supply Bypass Outlet Node"),
            ("CW Supply Outlet Branch", _PIPE, "CW Supply Side Outlet Pipe",
             "CW Supply Side Exit Pipe Inlet Node", "CW Supply Outlet Node")])
    coils = [(f"{s.prefix} CW Cooling Coil Branch", "Coil:Cooling:Water",
              f"{s.prefix} Zone CW Cooling Coil", f"{s.prefix} CWCoil Water Inlet Node",
              f"{s.prefix} CWCoil Water Outlet Node") for s in _SYSTEMS]
    demand = _loop_side(
        model, "Cooling Demand Side Branches", "Cooling Demand Side Connectors",
        "CW Loop Demand Splitter", "CW Loop Demand Mixer", [
            ("CW Demand Inlet Branch", _PIPE, "CW Demand Side Inlet Pipe",
             "CW Demand Inlet Node", "CW Demand Entrance Pipe Outlet Node"),
            *coils,
            ("CW Demand Bypass Branch", _PIPE, "CW Demand Side Bypass Pipe",
             "CW Demand Bypass Inlet Node", "CW Demand Bypass Outlet Node"),
            ("CW Demand Outlet Branch", _PIPE, "CW Demand Side Outlet Pipe",
             "CW Demand Exit Pipe Inlet Node", "CW Demand Outlet Node")])
    _plant_loop(model, "Chilled Water Loop", ("Cooling", 7.0, 4.0),
                ("CW Loop Operation", "CW Loop Cooling Load", "Chiller Plant",
                 "Chiller AlwaysOnSchedule"), ("Chiller:Electric", "Chiller"), supply, demand)
    _add(model, "SetpointManager:Scheduled", "Chilled Water Loop Setpoint Manager", {
        "control_variable": "Temperature", "schedule_name": "CW Loop Temp Schedule",
        "setpoint_node_or_nodelist_name": "CW Supply Outlet Node"})
    _pump(model, "CW Circ Pump", "CW Supply Inlet Node", "CW Pump Outlet Node",
          head=160000, motor_efficiency=0.87)
    _add(model, "Chiller:Electric", "Chiller", {
        "condenser_type": "WaterCooled", "nominal_capacity": "Autosize", "nominal_cop": 5.0,
        "chilled_water_inlet_node_name": "Chiller Inlet Node",
        "chilled_water_outlet_node_name": "Chiller Outlet Node",
        "condenser_inlet_node_name": "Chiller Condenser Inlet Node",
        "condenser_outlet_node_name": "Chiller Condenser Outlet Node",
        "minimum_part_load_ratio": 0.15, "maximum_part_load_ratio": 1.0,
        "optimum_part_load_ratio": 0.65,
        "design_condenser_inlet_temperature": 29.44,           # °C
        "temperature_rise_coefficient": 2.682759,
        "design_chilled_water_outlet_temperature": 6.667,      # °C
        "design_chilled_water_flow_rate": "Autosize",
        "design_condenser_fluid_flow_rate": "Autosize",
        # quadratic curves of capacity ratio, power ratio and full-load ratio
        "coefficient_1_of_capacity_ratio_curve": 0.944836,
        "coefficient_2_of_capacity_ratio_curve": -0.0570088,
        "coefficient_3_of_capacity_ratio_curve": -0.00185486,
        "coefficient_1_of_power_ratio_curve": 1.907846,
        "coefficient_2_of_power_ratio_curve": -1.204987,
        "coefficient_3_of_power_ratio_curve": 0.2634623,
        "coefficient_1_of_full_load_ratio_curve": 0.03303,
        "coefficient_2_of_full_load_ratio_curve": 0.6852,
        "coefficient_3_of_full_load_ratio_curve": 0.2818,
        "chilled_water_outlet_temperature_lower_limit": 5,      # °C
        "chiller_flow_mode": "NotModulated"})


def _condenser_plant(model: Model) -> None:
    """Pump, then tower or bypass, on the supply side; the chiller's condenser or a bypass
    on demand."""
    supply = _loop_side(
        model, "Condenser Supply Side Branches", "Condenser Supply Side Connectors",
        "Condenser Supply Splitter", "Condenser Supply Mixer", [
            ("Condenser Supply Pump Branch", "Pump:VariableSpeed", "Cond Circ Pump",
             "Condenser Supply Inlet Node", "Condenser Pump Outlet Node"),
            ("Condenser Supply Tower Branch", "CoolingTower:VariableSpeed", "Cooling Tower",
             "Condenser Tower Inlet Node", "Condenser Tower Outlet Node"),
            ("Condenser Supply Bypass Branch", _PIPE, "Condenser Supply Bypass Pipe",
             "Cond Supply Bypass Inlet Node", "Cond Supply Bypass Outlet Node"),
            ("Condenser Supply Outlet Branch", _PIPE, "Condenser Supply Outlet Pipe",
             "Condenser Supply Exit Pipe Inlet Node", "Condenser Supply Outlet Node")])
    demand = _loop_side(
        model, "Condenser Demand Side Branches", "Condenser Demand Side Connectors",
        "Condenser Demand Splitter", "Condenser Demand Mixer", [
            ("Condenser Demand Inlet Branch", _PIPE, "Condenser Demand Inlet Pipe",
             "Condenser Demand Inlet Node", "Condenser Demand Entrance Pipe Outlet Node"),
            ("Condenser Demand Chiller Branch", "Chiller:Electric", "Chiller",
             "Chiller Condenser Inlet Node", "Chiller Condenser Outlet Node"),
            ("Condenser Demand Bypass Branch", _PIPE, "Condenser Demand Bypass Pipe",
             "Cond Demand Bypass Inlet Node", "Cond Demand Bypass Outlet Node"),
            ("Condenser Demand Outlet Branch", _PIPE, "Condenser Demand Outlet Pipe",
             "Condenser Demand Exit Pipe Inlet Node", "Condenser Demand Outlet Node")],
        # the official branch list names the bypass before the chiller
        listed=["Condenser Demand Inlet Branch", "Condenser Demand Bypass Branch",
                "Condenser Demand Chiller Branch", "Condenser Demand Outlet Branch"])
    _plant_loop(model, "Condenser Loop", ("Condenser", 20.0, 5.0),
                ("Tower Loop Operation", "Tower Load", "Tower Plant", "Tower AlwaysOnSchedule"),
                ("CoolingTower:VariableSpeed", "Cooling Tower"), supply, demand)
    _add(model, "SetpointManager:FollowOutdoorAirTemperature", "CondenserControl SetpointManager",
         {"control_variable": "Temperature", "reference_temperature_type": "OutdoorAirWetBulb",
          "offset_temperature_difference": 0,                   # K
          "maximum_setpoint_temperature": 80, "minimum_setpoint_temperature": 10,   # °C
          "setpoint_node_or_nodelist_name": "Condenser Supply Outlet Node"})
    _pump(model, "Cond Circ Pump", "Condenser Supply Inlet Node", "Condenser Pump Outlet Node",
          head=140000, motor_efficiency=0.9)
    _add(model, "CoolingTower:VariableSpeed", "Cooling Tower", {
        "water_inlet_node_name": "Condenser Tower Inlet Node",
        "water_outlet_node_name": "Condenser Tower Outlet Node",
        "model_type": "YorkCalcUserDefined",
        "model_coefficient_name": "YorkCalc Default Tower Model",
        "design_water_flow_rate": "Autosize", "design_air_flow_rate": "Autosize",
        "design_fan_power": "Autosize",
        "fan_power_ratio_function_of_air_flow_rate_ratio_curve_name": "CoolingTowerFanRatioCurve",
        "minimum_air_flow_rate_ratio": 0.2,
        "fraction_of_tower_capacity_in_free_convection_regime": 0.125,
        "basin_heater_capacity": 450.0,                         # W
        "basin_heater_setpoint_temperature": 4.5,               # °C
        "evaporation_loss_mode": "SaturatedExit", "drift_loss_percent": 0.05,
        "blowdown_calculation_mode": "ConcentrationRatio", "blowdown_concentration_ratio": 4.0})
    # The YorkCalc approach-temperature polynomial's 27 coefficients and its validity limits
    # (°C for the temperatures).
    york_calc = (-0.359741205, -0.055053608, 0.0023850432, 0.173926877, -0.0248473764,
                 0.00048430224, -0.005589849456, 0.0005770079712, -1.342427256e-05,
                 2.84765801111111, -0.121765149, 0.0014599242, 1.680428651, -0.0166920786,
                 -0.0007190532, -0.025485194448, 4.87491696e-05, 2.719234152e-05,
                 -0.0653766255555556, -0.002278167, 0.0002500254, -0.0910565458,
                 0.00318176316, 3.8621772e-05, -0.0034285382352, 8.56589904e-06,
                 -1.516821552e-06)
    _add(model, "CoolingTowerPerformance:YorkCalc", "YorkCalc Default Tower Model", {
        "minimum_inlet_air_wet_bulb_temperature": -34.4,
        "maximum_inlet_air_wet_bulb_temperature": 26.6667,
        "minimum_range_temperature": 1.1111, "maximum_range_temperature": 22.2222,
        "minimum_approach_temperature": 1.1111, "maximum_approach_temperature": 40.0,
        "minimum_water_flow_rate_ratio": 0.5, "maximum_water_flow_rate_ratio": 4.0,
        "maximum_liquid_to_gas_ratio": 8.0,
        **{f"coefficient_{i}": c for i, c in enumerate(york_calc, start=1)}})


def _curves_and_tables(model: Model) -> None:
    """Performance curves of the DX coils, the ITE, the tower fan and the indirect coolers."""
    # DX coils: x the entering wet bulb, y the outdoor dry bulb (°C); flow and part-load
    # fractions.
    _biquadratic(model, "DXSysACCoolCapFT",
                 (0.766956, 0.0107756, -4.14703e-05, 0.00134961, -0.000261144, 0.000457488),
                 (12.77778, 23.88889), (18.0, 46.11111), "Temperature")
    _biquadratic(model, "DXSysACCoolEIRFT",
                 (0.297145, 0.0430933, -0.000748766, 0.00597727, 0.000482112, -0.000956448),
                 (12.77778, 23.88889), (18.0, 46.11111), "Temperature")
    _quadratic(model, "DXSysACCoolCapFFF", (0.8, 0.2, 0.0), (0.5, 1.5))
    _quadratic(model, "DXSysACCoolEIRFFF", (1.156, -0.1816, 0.0256), (0.5, 1.5))
    _quadratic(model, "DXSysACCoolPLFFPLR", (0.85, 0.15, 0.0), (0.0, 1.0))
    # ITE: x the CPU loading, y the inlet air temperature (°C).
    ite_ranges = dict(x_range=(0.0, 1.5), y_range=(-10, 99.0), x_unit="Dimensionless",
                      output_range=(0.0, 99.0))
    _biquadratic(model, "Data Center Servers Power fLoadTemp",
                 (-1.0, 1.0, 0.0, 0.06667, 0.0, 0.0), **ite_ranges)
    _biquadratic(model, "Data Center Servers Airflow fLoadTemp",
                 (-1.4, 0.9, 0.0, 0.1, 0.0, 0.0), **ite_ranges)
    _biquadratic(model, "Data Center Recirculation fLoadTemp",
                 (1.0, 0.0, 0.0, 0.0, 0.0, 0.0), **ite_ranges)
    _quadratic(model, "ECM FanPower fFlow", (0.0, 1.0, 0.0), (0.0, 99.0))
    _quadratic(model, "UPS Efficiency fPLR", (1.0, 0.0, 0.0), (0.0, 99.0))
    # Cooling tower fan power ratio over air flow ratio.
    _add(model, "Curve:Cubic", "CoolingTowerFanRatioCurve", {
        "coefficient1_constant": -0.00931516301535329, "coefficient2_x": 0.0512333965844443,
        "coefficient3_x_2": -0.0838364671381841, "coefficient4_x_3": 1.04191823356909,
        "minimum_value_of_x": 0.15, "maximum_value_of_x": 1.0})
    # Indirect evaporative coolers: modifiers of the secondary/primary air-flow ratio.
    eighths = [i / 8 for i in range(9)]   # 0, 0.125, …, 1.0
    _lookup_table(model, "IECEffWBFlowMod", (0.0, 1.875), [i / 8 for i in range(16)], [
        0.0, 0.503563817, 0.669042545, 0.765841395, 0.834521272, 0.887793524, 0.931320123,
        0.968121338, 1.0, 1.028118973, 1.053272252, 1.07602616, 1.09679885, 1.115907873,
        1.133600065, 1.150071102], output_max=1.15)
    _lookup_table(model, "IECEffDBFlowMod", (0.0, 1.1), [
        0.0, 0.156016442, 0.224969531, 0.245292433, 0.269624525, 0.299327692, 0.33698954,
        0.385709241, 0.453044107, 0.553875806, 0.732741489, 0.899289342, 1.047473735,
        1.074970273, 1.104173513], [
        0.0, 0.251901141, 0.272633745, 0.297085202, 0.32635468, 0.362021858, 0.406441718,
        0.463286713, 0.538617886, 0.643203883, 0.798192771, 0.907534247, 0.989130435,
        0.994186047, 1.0], output_max=1.0)
    _lookup_table(model, "IECFanPowerMod", (0.0, 1.0), eighths, [
        0.0, 0.004487103, 0.027204705, 0.078069482, 0.164938489, 0.294637516, 0.473324827,
        0.706676969, 1.0], output_max=1.0)
    _lookup_table(model, "IECPumpPowerMod", (0.0, 1.0), eighths,
                  [0.4] * 4 + [1.0] * 5, output_max=1.0)


def _ems_pue(model: Model) -> None:
    """The example's EMS program reporting the power usage effectiveness (PUE)."""
    sensors = {   # Erl name: facility meter (key "Whole Building")
        # "Building" electricity: lights and IT equipment (the other loads are zero).
        "IT_Equip_Power": "Facility Total Building Electricity Demand Rate",
        "Whole_Building_Power": "Facility Total Electricity Demand Rate",
        "Whole_HVAC_Power": "Facility Total HVAC Electricity Demand Rate",   # not used
    }
    for name, meter in sensors.items():
        _add(model, "EnergyManagementSystem:Sensor", name, {
            "output_variable_or_output_meter_index_key_name": "Whole Building",
            "output_variable_or_output_meter_name": meter})
    _add(model, "EnergyManagementSystem:GlobalVariable", None,
         {"variables": _items("erl_variable_name", ["PUE_Value"])})
    _add(model, "EnergyManagementSystem:Program", "CalculatePUE", {"lines": _items(
        "program_line", ["IF IT_Equip_power > 0.0",
                         "set PUE_Value = whole_building_power / IT_Equip_power",
                         "ELSE", "set PUE_Value = 0.0", "ENDIF"])})
    _add(model, "EnergyManagementSystem:ProgramCallingManager",
         "Calculate Power Utilization Effectiveness", {
             "energyplus_model_calling_point": "EndOfZoneTimestepBeforeZoneReporting",
             "programs": _items("program_name", ["CalculatePUE"])})
    _add(model, "EnergyManagementSystem:OutputVariable", "Power Utilization Effectiveness", {
        "ems_variable_name": "PUE_Value", "type_of_data_in_variable": "Averaged",
        "update_frequency": "SystemTimestep"})
    _add(model, "Output:EnergyManagementSystem", None, {
        "actuator_availability_dictionary_reporting": "Verbose",
        "internal_variable_availability_dictionary_reporting": "Verbose",
        "ems_runtime_language_debug_output_level": "Verbose"})


def _outputs(model: Model) -> None:
    """Reports: summary tables, surface drawing, constructions, variable dictionary."""
    _add(model, "OutputControl:Table:Style", None, {"column_separator": "HTML"})
    _add(model, "Output:Table:SummaryReports", None,
         {"reports": _items("report_name", ["AllSummary"])})
    _add(model, "Output:VariableDictionary", None, {"key_field": "regular"})
    _add(model, "Output:Surfaces:Drawing", None, {"report_type": "DXF"})
    _add(model, "Output:Constructions", None, {"details_type_1": "Constructions"})


# ----------------------------------------------------------------------------- public

def build_official_epjson(version: str) -> dict:
    """The official example as a new epJSON dictionary.

    Parameters
    ----------
    version : str
        EnergyPlus version for the ``Version`` object, e.g. ``"25.2"`` (the reference file
        says 24.1; its objects are unchanged up to 25.2).

    Returns
    -------
    dict
        ``{object type: {object name: {field: value}}}``, built afresh on every call (no
        object is shared with another call), object types and names in sorted order as the
        IDF-to-epJSON converter writes them.
    """
    model: Model = {}
    _simulation_and_site(model, version)
    _schedules(model)
    _materials_and_constructions(model)
    _geometry(model)
    _thermostat_setpoints(model)
    for system in _SYSTEMS:      # West first: it owns the unnamed objects numbered 1
        _internal_gains(model, system)
        _zone_air_loop(model, system)
    _chilled_water_plant(model)
    _condenser_plant(model)
    _curves_and_tables(model)
    _ems_pue(model)
    _outputs(model)
    return {kind: dict(sorted(objects.items())) for kind, objects in sorted(model.items())}


def write_epjson(path, version: str) -> pathlib.Path:
    """Write :func:`build_official_epjson` ``(version)`` to ``path`` (folders created).

    Parameters
    ----------
    path : str or os.PathLike
        Target file, conventionally ``*.epJSON``.
    version : str
        EnergyPlus version tag, e.g. ``"25.2"``.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(build_official_epjson(version), indent=4, sort_keys=True) + "\n")
    return path
