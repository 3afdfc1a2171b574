"""Key performance indicators: pure functions of a rollout's trajectory.

A trajectory is the DataFrame :func:`toolkit.rollout` returns: one row per control step, with
the observation columns holding the interval averages *over* that step (the result of the
row's action). Every function takes the trajectory and the plant's
:class:`~plants.spec.PlantSpec` and returns one number.

Definitions (daily average power and TVR as in Zhang et al., BuildSys '19, §5.3.2; PUE as
in the authors' code, github.com/vermouth1992/mbrl-hvac; comfort in K·h and energy in kWh
as BOPTEST's KPIs):

- ``daily_avg_power_kw``: mean over days of the day's mean total power (all power
  observations), kW.
- ``tvr``: daily temperature violation rate, the share of a day's steps in which any comfort
  temperature is outside its band, averaged over days.
- ``energy_kwh``, ``hvac_energy_kwh``: total and HVAC-only electric energy, kWh.
- ``comfort_violation_kh``: distance outside the comfort band integrated over time and summed
  over zones, in (temperature unit)·h — K·h on the data center, °F·h on the single zone.
- ``pue``: Σ total power / Σ reference power (IT power for the data center).
- ``ite_air_deficit``: share of steps in which a supply flow falls short of the demand it
  should cover (the plant's ``flow_demand`` pairs: on the data center, a zone's supply fan
  and its servers' air demand), any pair; ``<signal>_deficit`` (``ITE_air_west_deficit``):
  the same for one pair; ``ite_air_deficit_kgs``: the mean shortfall over steps, summed over
  pairs (kg/s on the data center).
- ``clipped_steps``: steps where the safety layer changed the requested action.
- ``fallback_<kind>_steps`` (``fallback_slack_steps``): scored steps in which the controller
  fell back, by kind, as it counted them (its ``fallback_counts``; the linear and nonlinear
  MPCs' kinds are ``slack``, ``plan`` and ``hold``, ``safe-exploration``'s ``pid`` and
  ``hold``), put in the table by :func:`toolkit.compare.run_task` as integers (pandas
  ``Int64``); missing (``<NA>``) for controllers that keep no such counts.
- ``decision_ms_mean``, ``decision_ms_p95``: controller ``act`` time, milliseconds.
- (``learn_s``, the controller's ``observe`` time over the learning and scored periods, is
  timed by :func:`toolkit.rollout` and put in the table by :func:`toolkit.compare.run_task`.)
- ``learn_envelope_violation``, ``learn_peak_temp`` (:func:`learning_kpis`): what the
  learning period cost — share of its steps with any comfort temperature outside the plant's
  ``allowable_band`` (15–32 °C on the data center), and its highest comfort temperature.
- ``regret_vs_oracle``, ``comfort_regret_kh`` (:func:`add_regret`): a row's extra energy
  (%) and comfort violation over an oracle's on the same plant and scenario; a function of
  a results table, not of one trajectory.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from plants.spec import PlantSpec

__all__ = ["total_power_w", "daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh",
           "comfort_violation_kh", "pue", "ite_air_deficit", "ite_air_deficit_kgs",
           "flow_deficit_share", "clipped_steps", "decision_ms_mean",
           "decision_ms_p95", "envelope_violation", "peak_temp", "learning_kpis",
           "mean_reward", "kpis", "kpi_units", "is_fallback_column", "add_regret",
           "KPI_FUNCTIONS"]


def _day_index(traj: pd.DataFrame, spec: PlantSpec) -> np.ndarray:
    steps_per_day = int(round(86400.0 / spec.control_interval))
    return traj["step"].to_numpy() // steps_per_day


def _hours_per_step(spec: PlantSpec) -> float:
    return spec.control_interval / 3600.0


def total_power_w(traj: pd.DataFrame, spec: PlantSpec) -> np.ndarray:
    """Total electric power of each step (sum of the spec's power observations), W."""
    if not spec.power_observations:
        raise ValueError(f"plant {spec.name!r} has no power observations")
    return traj[list(spec.power_observations)].to_numpy(dtype=float).sum(axis=1)


def daily_avg_power_kw(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Mean over days of each day's mean total power, kW."""
    power = pd.Series(total_power_w(traj, spec))
    return float(power.groupby(_day_index(traj, spec)).mean().mean() / 1000.0)


def _outside(traj: pd.DataFrame, spec: PlantSpec) -> np.ndarray:
    """Distance outside the comfort band per step and zone, shape (steps, zones)."""
    if not spec.comfort_band:
        raise ValueError(f"plant {spec.name!r} has no comfort band")
    cols = []
    for name, (lo, hi) in spec.comfort_band.items():
        t = traj[name].to_numpy(dtype=float)
        cols.append(np.maximum(lo - t, 0.0) + np.maximum(t - hi, 0.0))
    return np.column_stack(cols)


def tvr(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Daily temperature violation rate: share of steps with any zone outside, mean over days."""
    violated = pd.Series((_outside(traj, spec) > 0).any(axis=1).astype(float))
    return float(violated.groupby(_day_index(traj, spec)).mean().mean())


def energy_kwh(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Total electric energy, kWh."""
    return float(total_power_w(traj, spec).sum() * _hours_per_step(spec) / 1000.0)


def hvac_energy_kwh(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """HVAC electric energy (power observations other than the reference power), kWh."""
    cols = list(spec.hvac_power_observations)
    return float(traj[cols].to_numpy(dtype=float).sum() * _hours_per_step(spec) / 1000.0)


def comfort_violation_kh(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Degree-hours outside the comfort band, summed over zones, (temperature unit)·h."""
    return float(_outside(traj, spec).sum() * _hours_per_step(spec))


def pue(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Power usage effectiveness: total energy over reference (IT) energy, -.

    The data center's reference is ``P_ite``, EnergyPlus's whole-building demand less HVAC:
    the servers with their UPS losses *and the lights*, which a strict PUE would count as
    facility power.
    """
    if spec.reference_power is None:
        return float("nan")
    return float(total_power_w(traj, spec).sum() / traj[spec.reference_power].sum())


def _shortfall(traj: pd.DataFrame, spec: PlantSpec) -> np.ndarray:
    """Demand minus applied supply per step and ``flow_demand`` pair, clipped at 0; shape
    (steps, pairs)."""
    if not spec.flow_demand:
        raise ValueError(f"plant {spec.name!r} declares no flow_demand pairs")
    cols = []
    for signal, action in spec.flow_demand:
        supply = traj[f"{action}_applied" if f"{action}_applied" in traj else action]
        # NaN stays NaN (a plant that did not report the demand): no silent zero.
        gap = traj[signal].to_numpy(float) - supply.to_numpy(float)
        cols.append(np.where(gap > 0, gap, np.where(np.isnan(gap), np.nan, 0.0)))
    return np.column_stack(cols)


def ite_air_deficit(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Share of steps in which any supply flow is below its demand (``flow_demand``), -."""
    gap = _shortfall(traj, spec)
    return float("nan") if np.isnan(gap).any() else float((gap > 0).any(axis=1).mean())


def ite_air_deficit_kgs(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Mean shortfall of the supply flows below their demand, summed over pairs (flow unit)."""
    return float(_shortfall(traj, spec).sum(axis=1).mean())


def flow_deficit_share(traj: pd.DataFrame, spec: PlantSpec, signal: str) -> float:
    """Share of steps in which the supply paired with ``signal`` is below it, -."""
    names = [pair[0] for pair in spec.flow_demand]
    gap = _shortfall(traj, spec)[:, names.index(signal)]
    return float("nan") if np.isnan(gap).any() else float((gap > 0).mean())


def clipped_steps(traj: pd.DataFrame, spec: PlantSpec | None = None) -> int:
    """Number of steps in which the safety layer changed the requested action."""
    return int(traj["intervened"].sum())


def decision_ms_mean(traj: pd.DataFrame, spec: PlantSpec | None = None) -> float:
    """Mean wall time of the controller's ``act`` call, ms."""
    return float(traj["decision_ms"].mean())


def decision_ms_p95(traj: pd.DataFrame, spec: PlantSpec | None = None) -> float:
    """95th percentile of the controller's ``act`` wall time, ms."""
    return float(np.percentile(traj["decision_ms"].to_numpy(), 95))


def envelope_violation(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Share of steps with any comfort temperature outside the plant's ``allowable_band``, -.

    NaN when the trajectory is empty or the plant declares no allowable band.
    """
    if traj.empty or not spec.allowable_band:
        return float("nan")
    names = list(spec.allowable_band)
    temps = traj[names].to_numpy(dtype=float)
    low = np.array([spec.allowable_band[n][0] for n in names])
    high = np.array([spec.allowable_band[n][1] for n in names])
    return float(((temps < low) | (temps > high)).any(axis=1).mean())


def peak_temp(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """Highest comfort temperature of the trajectory (observation unit); NaN when empty or
    when the plant has no comfort band."""
    if traj.empty or not spec.comfort_band:
        return float("nan")
    return float(traj[list(spec.comfort_band)].to_numpy(dtype=float).max())


def learning_kpis(traj: pd.DataFrame, spec: PlantSpec) -> dict:
    """What the learning period cost: its envelope violation share and peak temperature.

    Parameters
    ----------
    traj : pandas.DataFrame
        A whole rollout trajectory; its ``phase == "train"`` rows are the learning period.

    Returns
    -------
    dict
        ``learn_envelope_violation`` (-) and ``learn_peak_temp`` (temperature unit), both NaN
        when the scenario has no learning days.
    """
    train = traj[traj["phase"] == "train"] if "phase" in traj else traj.iloc[:0]
    return {"learn_envelope_violation": envelope_violation(train, spec),
            "learn_peak_temp": peak_temp(train, spec)}


def mean_reward(traj: pd.DataFrame, spec: PlantSpec | None = None) -> float:
    """Mean per-step reward of the plant."""
    return float(traj["reward"].mean())


# ------------------------------------------------------------------- BOPTEST's names
# Blum et al., "Building optimization testing framework (BOPTEST) for simulation-based
# benchmarking of control strategies in buildings", J. Building Performance Simulation 14(5),
# 2021, §3.3: thermal discomfort per zone, HVAC energy and peak HVAC demand per floor area,
# and the controller's computation time over the control step.
def tdis_tot(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """BOPTEST's thermal discomfort: degree-hours outside the band, *averaged* over zones
    ((temperature unit)·h per zone; :func:`comfort_violation_kh` sums them)."""
    return comfort_violation_kh(traj, spec) / max(len(spec.comfort_band), 1)


def _per_floor_area(spec: PlantSpec, what: str) -> float:
    if spec.floor_area_m2 is None:
        raise ValueError(f"{what} needs the plant's floor area; plant {spec.name!r} declares "
                         "none (PlantSpec.floor_area_m2)")
    return spec.floor_area_m2


def ener_tot(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """BOPTEST's energy use: HVAC electric energy per floor area, kWh/m² (IT power is the
    data center's load, not its HVAC, and is left out as BOPTEST leaves out plug loads)."""
    return hvac_energy_kwh(traj, spec) / _per_floor_area(spec, "ener_tot")


def pele_tot(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """BOPTEST's peak electrical demand: the largest control-step average of HVAC power per
    floor area, kW/m²."""
    cols = list(spec.hvac_power_observations)
    peak_w = float(traj[cols].to_numpy(dtype=float).sum(axis=1).max())
    return peak_w / 1000.0 / _per_floor_area(spec, "pele_tot")


def time_rat(traj: pd.DataFrame, spec: PlantSpec) -> float:
    """BOPTEST's computational time ratio: the controller's mean decision time over the
    control interval, -."""
    return float(traj["decision_ms"].mean()) / 1000.0 / spec.control_interval


#: KPI columns that measure the machine's time, not the control: they differ between two runs
#: of the same rollout.
TIMING_COLUMNS = ("wall_s", "learn_s", "decision_ms_mean", "decision_ms_p95", "time_rat")

KPI_FUNCTIONS = {
    "daily_avg_power_kw": daily_avg_power_kw,
    "tvr": tvr,
    "energy_kwh": energy_kwh,
    "hvac_energy_kwh": hvac_energy_kwh,
    "comfort_violation_kh": comfort_violation_kh,
    "pue": pue,
    "ite_air_deficit": ite_air_deficit,
    "ite_air_deficit_kgs": ite_air_deficit_kgs,
    "clipped_steps": clipped_steps,
    "decision_ms_mean": decision_ms_mean,
    "decision_ms_p95": decision_ms_p95,
    "tdis_tot": tdis_tot,
    "ener_tot": ener_tot,
    "pele_tot": pele_tot,
    "time_rat": time_rat,
}


def kpis(traj: pd.DataFrame, spec: PlantSpec, train_env_steps: int = 0) -> dict:
    """All KPIs the plant supports, in ``spec.kpi_columns`` order, plus ``mean_reward``.

    Parameters
    ----------
    traj : pandas.DataFrame
        A rollout trajectory.
    spec : PlantSpec
        The plant it came from.
    train_env_steps : int
        Environment steps the controller learned from (reported as ``train_env_steps``).
    """
    if len(traj) == 0:
        raise ValueError("cannot compute KPIs of an empty trajectory")
    out = {}
    for column in spec.kpi_columns:
        if column == "train_env_steps":
            out[column] = int(train_env_steps)
        elif column in KPI_FUNCTIONS:
            out[column] = KPI_FUNCTIONS[column](traj, spec)
        elif column.endswith("_deficit") and column[:-len("_deficit")] in spec.signal_names:
            out[column] = flow_deficit_share(traj, spec, column[:-len("_deficit")])
        else:
            raise ValueError(f"plant {spec.name!r} asks for unknown KPI column {column!r}")
    out["mean_reward"] = mean_reward(traj, spec)
    return out


def kpi_units(spec: PlantSpec, columns) -> dict:
    """The unit of each KPI column in ``columns`` for ``spec``'s plant (``"-"`` for a share
    or a ratio, ``""`` where a column is no KPI of this module).

    Temperature-based KPIs take the unit of the plant's comfort observations (K·h on the data
    center, °F·h on the single zone); flow-based ones that of its supply flows.
    """
    obs_unit = dict(zip(spec.observation_names, spec.observation_units))
    zone_units = {obs_unit[z] for z in spec.comfort_band}
    temperature = zone_units.pop() if len(zone_units) == 1 else "temperature unit"
    degree = "K" if temperature in ("°C", "degC") else temperature
    action_unit = dict(zip(spec.action_names, spec.action_units))
    flow = {action_unit.get(supply, "") for _, supply in spec.flow_demand} or {""}
    fixed = {"daily_avg_power_kw": "kW", "tvr": "-", "energy_kwh": "kWh",
             "hvac_energy_kwh": "kWh", "comfort_violation_kh": f"{degree}·h", "pue": "-",
             "ite_air_deficit": "-", "ite_air_deficit_kgs": flow.pop() if len(flow) == 1
             else "flow unit", "clipped_steps": "steps", "decision_ms_mean": "ms",
             "decision_ms_p95": "ms", "learn_s": "s", "wall_s": "s", "steps": "steps",
             "train_env_steps": "steps", "mean_reward": "-",
             "learn_envelope_violation": "-", "learn_peak_temp": temperature,
             "regret_vs_oracle": "%", "comfort_regret_kh": f"{degree}·h",
             "tdis_tot": f"{degree}·h/zone", "ener_tot": "kWh/m²", "pele_tot": "kW/m²",
             "time_rat": "-"}
    return {c: fixed.get(c, "-" if c.endswith("_deficit") else
                     "steps" if is_fallback_column(c) else "") for c in columns}


def is_fallback_column(column: str) -> bool:
    """Whether ``column`` is a ``fallback_<kind>_steps`` count of the KPI table."""
    return (column.startswith("fallback_") and column.endswith("_steps")
            and len(column) > len("fallback__steps"))


def add_regret(table: pd.DataFrame) -> pd.DataFrame:
    """Add regret columns wherever an oracle controller ran on the same plant and scenario.

    ``regret_vs_oracle``: extra energy over the oracle's, % of the oracle's energy;
    ``comfort_regret_kh``: extra comfort violation over the oracle's, K·h. Rows without an
    oracle in their (plant, scenario) get NaN; the oracle itself gets 0. With a
    ``code_version`` column (results read from a store), an oracle counts only for rows of
    its own code version.
    """
    table = table.copy()
    table["regret_vs_oracle"] = float("nan")
    table["comfort_regret_kh"] = float("nan")
    if "is_oracle" not in table or not table["is_oracle"].any():
        return table
    by = ["plant", "scenario"] + (["code_version"] if "code_version" in table else [])
    for _, group in table.groupby(by):
        oracle = group[group["is_oracle"]]
        if oracle.empty:
            continue
        energy = float(oracle["energy_kwh"].iloc[0])
        comfort = float(oracle["comfort_violation_kh"].iloc[0])
        idx = group.index
        table.loc[idx, "regret_vs_oracle"] = 100.0 * (group["energy_kwh"] - energy) / energy
        table.loc[idx, "comfort_regret_kh"] = group["comfort_violation_kh"] - comfort
    return table
