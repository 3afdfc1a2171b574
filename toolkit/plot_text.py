"""Words for plots: scenario labels as places and dates, KPI columns as names with units.

:meth:`toolkit.Results.plot` titles a figure "San Francisco, 1–7 January, seed 0" rather than
with the label ``SF d0+7 s0``, and labels KPI bars "daily average power [kW]" rather than
``daily_avg_power_kw``.
"""
from __future__ import annotations

import re

from plants.datacenter.scenario import Calendar

from .metrics import is_fallback_column

__all__ = ["CITY_NAMES", "KPI_NAMES", "scenario_in_words", "kpi_in_words"]

#: The bundled cities as a reader names them.
CITY_NAMES = {"SF": "San Francisco", "Golden": "Golden, Colorado", "Chicago": "Chicago",
              "Sterling": "Sterling, Virginia"}

#: KPI columns in words (:mod:`toolkit.metrics`); the unit comes from ``kpi_units``. A
#: controller's ``fallback_<kind>_steps`` read "steps on the '<kind>' fallback".
KPI_NAMES = {
    "daily_avg_power_kw": "daily average power", "tvr": "temperature violation rate",
    "energy_kwh": "energy", "hvac_energy_kwh": "HVAC energy",
    "comfort_violation_kh": "comfort violation", "pue": "PUE",
    "ite_air_deficit": "steps short of server air", "ite_air_deficit_kgs": "server air short",
    "clipped_steps": "steps the safety layer changed", "decision_ms_mean": "decision time",
    "decision_ms_p95": "decision time, 95th percentile", "learn_s": "learning time",
    "mean_reward": "mean reward", "regret_vs_oracle": "energy above the oracle",
    "comfort_regret_kh": "comfort violation above the oracle",
    "tdis_tot": "thermal discomfort per zone (BOPTEST)",
    "ener_tot": "HVAC energy per area (BOPTEST)", "pele_tot": "peak HVAC power per area (BOPTEST)",
    "time_rat": "computation time ratio (BOPTEST)", "train_env_steps": "training steps",
}

_MONTHS = ("January", "February", "March", "April", "May", "June", "July", "August",
           "September", "October", "November", "December")
_LABEL = re.compile(r"^(?P<where>\S+) d(?P<start>\d+)\+(?P<length>[\d.]+)(?P<hours>h?)"
                    r"(?: train(?P<train>[\d.]+))? s(?P<seed>\d+)$")


def _date(day: int) -> tuple[int, str]:
    _, month, day_of_month = Calendar().date(day)
    return day_of_month, _MONTHS[month - 1]


def scenario_in_words(label: str) -> str:
    """``"SF d0+7 s0"`` → ``"San Francisco, 1–7 January, seed 0"``; a label of another form
    (one's own ``Scenario.label``) comes back as it is.

    Parameters
    ----------
    label : str
        A :attr:`toolkit.Scenario.name`.
    """
    match = _LABEL.match(label)
    if match is None:
        return label
    where = CITY_NAMES.get(match["where"], match["where"])
    if where == "default":
        where = "the plant's default weather"
    start, length = int(match["start"]), float(match["length"])
    days = length / 24.0 if match["hours"] else length
    train = float(match["train"] or 0.0)
    first = start + int(train)
    last = first + max(int(round(days)) - 1, 0)
    (d0, m0), (d1, m1) = _date(first), _date(last)
    if match["hours"]:
        period = f"{d0} {m0}, {length:g} hours"
    elif (d0, m0) == (d1, m1):
        period = f"{d0} {m0}"
    elif m0 == m1:
        period = f"{d0}–{d1} {m0}"
    else:
        period = f"{d0} {m0} – {d1} {m1}"
    learning = f" after {train:g} days of learning" if train else ""
    return f"{where}, {period}{learning}, seed {match['seed']}"


def kpi_in_words(column: str, unit: str = "") -> str:
    """A KPI column's name in words with its unit, e.g. ``"daily average power [kW]"``.

    Parameters
    ----------
    column : str
        The column of :attr:`toolkit.Results.table`.
    unit : str
        Its unit (:func:`toolkit.metrics.kpi_units`); ``"-"`` or empty: none shown.
    """
    name = KPI_NAMES.get(column)
    if name is None:
        name = (f"steps on the {column[len('fallback_'):-len('_steps')]!r} fallback"
                if is_fallback_column(column) else column.replace("_", " "))
    return f"{name} [{unit}]" if unit and unit != "-" else name
