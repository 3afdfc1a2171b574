"""The paper's two-zone data center: one building, two simulators.

=====================  ==================================================================
module                 what it holds
=====================  ==================================================================
:mod:`.params`         the figures of the building and the calibrated defaults
:mod:`.physics`        the equations, written once for floats and casadi symbols
:mod:`.scenario`       what both simulators share: spec, calendar, weather, loading, reward
:mod:`.embedded`       ``datacenter``: the fast physics simulator and its casadi model
:mod:`.eplus`          ``datacenter-eplus``: the same interface on real EnergyPlus
:mod:`.building`       the official EnergyPlus example, generated object for object
:mod:`.simplified_building`  the toolkit's earlier simplified re-creation (``building="simplified"``)
:mod:`.reference`      fetching the official example file to check the generator against
=====================  ==================================================================

Nothing here imports EnergyPlus until a ``datacenter-eplus`` plant is built.
"""
from __future__ import annotations

from .embedded import DataCenterPlant
from .params import CALIBRATION_FILE, DataCenterParams, ZoneParams
from .physics import (cpu_loading_schedule, hvac_power, ite_power, supply_air_temperature,
                      supply_fan_power, zone_derivatives, zone_heat_rates)
from .scenario import DATACENTER_SPEC, Calendar, DataCenterScenario

__all__ = ["DataCenterPlant", "DataCenterEplusPlant", "EnergyPlusError", "DataCenterParams",
           "ZoneParams", "CALIBRATION_FILE", "DATACENTER_SPEC", "DataCenterScenario",
           "Calendar", "cpu_loading_schedule", "hvac_power", "ite_power",
           "supply_air_temperature", "supply_fan_power", "zone_derivatives", "zone_heat_rates"]


def __getattr__(name):
    # The EnergyPlus simulator loads on first use, so importing the package stays light.
    if name in ("DataCenterEplusPlant", "EnergyPlusError"):
        from . import eplus
        return getattr(eplus, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
