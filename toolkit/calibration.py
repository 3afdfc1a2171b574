"""Calibrate the embedded data-center model against EnergyPlus, and report the fit.

The procedure (``benchmarks/calibrate.py`` runs it end to end):

1. :func:`random_safe_actions` draws the paper's exploration: every step each action moves by
   ``Δ·z``, ``z ~ U(-1, 1)``, inside the bounds.
2. :func:`collect` plays those actions on ``datacenter-eplus`` (and on any other plant) through
   :func:`toolkit.rollout`, so the trajectories carry the same disturbances as the scenario.
3. :func:`fit` adjusts the uncertain parameters of :class:`plants.datacenter.DataCenterParams`
   by least squares (``scipy.optimize.least_squares``, on log-multipliers so every parameter
   stays positive) so that the embedded plant, fed the *same* actions and disturbances from the
   same initial condition, reproduces EnergyPlus's zone temperatures and powers.
4. :func:`fit_report` scores a parameter set per data set: daily-average-power error (%) and
   zone-temperature RMSE (°C), against the targets of 5 % and 1 °C.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from plants.datacenter import DataCenterParams, DataCenterPlant

from .rollout import rollout
from .scenario import Scenario

__all__ = ["random_safe_actions", "ReplayController", "collect", "simulate", "fit",
           "fit_report", "CalibrationData", "FIT_PARAMETERS", "save_calibration"]

#: Parameters the fit adjusts: (attribute path, lower and upper multiplier of the default).
FIT_PARAMETERS = {
    "west.envelope_ua": (0.2, 5.0), "east.envelope_ua": (0.2, 5.0),
    "west.mass_capacity": (0.1, 10.0), "east.mass_capacity": (0.1, 10.0),
    "west.mass_conductance": (0.1, 30.0), "east.mass_conductance": (0.1, 30.0),
    "west.air_capacity_multiplier": (0.5, 10.0), "east.air_capacity_multiplier": (0.5, 10.0),
    "west.cooling_cop": (0.3, 3.0), "east.cooling_cop": (0.3, 3.0),
    "fan_design_flow": (0.5, 2.0),
    "evaporative_power_ratio": (0.1, 10.0),
}


def random_safe_actions(spec, n_steps: int, rng: np.random.Generator, hold: int = 1
                        ) -> np.ndarray:
    """Random walk of absolute actions within bounds and rate limits, shape (n_steps, n_act).

    Parameters
    ----------
    spec : PlantSpec
        Gives bounds, rate limits and the starting (nominal) action.
    n_steps : int
        Number of steps.
    rng : numpy.random.Generator
        Source of the draws.
    hold : int
        Steps each drawn move is held before the next draw (1: a new move every step).
    """
    a = np.array(spec.nominal_action, dtype=float)
    out = np.empty((n_steps, spec.n_act))
    z = np.zeros(spec.n_act)
    for k in range(n_steps):
        if k % hold == 0:
            z = rng.uniform(-1.0, 1.0, spec.n_act)
        a = np.clip(a + z * spec.max_change, spec.low, spec.high)
        out[k] = a
    return out


class ReplayController:
    """Plays a fixed sequence of absolute actions (open-loop experiments, identification).

    Parameters
    ----------
    actions : array_like, shape (n_steps, n_act)
        One action per step; the last one repeats if the episode is longer.
    """

    name = "replay"
    needs_model = False
    train_env_steps = 0

    def __init__(self, actions):
        self.actions = np.asarray(actions, dtype=float)
        if self.actions.ndim != 2 or not np.all(np.isfinite(self.actions)):
            raise ValueError("actions must be a finite (n_steps, n_act) array")

    def reset(self, spec, model=None, seed=None):
        if self.actions.shape[1] != spec.n_act:
            raise ValueError(f"actions have {self.actions.shape[1]} columns; plant "
                             f"{spec.name!r} has {spec.n_act} actions")
        self._k = 0

    def act(self, obs, info):
        a = self.actions[min(self._k, len(self.actions) - 1)]
        self._k += 1
        return a.copy()

    def observe(self, transition):
        return None


@dataclass
class CalibrationData:
    """One reference trajectory: the scenario, the actions and what the reference plant did."""

    scenario: Scenario
    actions: np.ndarray
    trajectory: pd.DataFrame


def collect(plant, scenario: Scenario, actions: np.ndarray) -> CalibrationData:
    """Play ``actions`` on ``plant`` (a name or factory) for ``scenario``; keep the trajectory."""
    result = rollout(plant, ReplayController(actions), scenario)
    if result.trajectory["intervened"].any():
        raise ValueError("the action sequence is not safe: the safety layer intervened")
    return CalibrationData(scenario, np.asarray(actions, dtype=float), result.trajectory)


def with_multipliers(base: DataCenterParams, multipliers: dict) -> DataCenterParams:
    """Copy of ``base`` with each ``FIT_PARAMETERS`` entry scaled by its multiplier."""
    shared, zones = {}, {"west": {}, "east": {}}
    for key, m in multipliers.items():
        if "." in key:
            zone, attr = key.split(".")
            zones[zone][attr] = getattr(getattr(base, zone), attr) * m
        else:
            shared[key] = getattr(base, key) * m
    return replace(base, **shared, west=replace(base.west, **zones["west"]),
                   east=replace(base.east, **zones["east"]))


def simulate(params: DataCenterParams, data: CalibrationData) -> np.ndarray:
    """The embedded plant's observations for the recorded actions and disturbances."""
    scenario = data.scenario
    env = DataCenterPlant(params=params, **scenario.plant_kwargs())
    traj = data.trajectory
    d_cols = [f"d_{n}" for n in env.disturbance_names]
    disturbance = np.vstack([traj[d_cols].to_numpy(),
                             np.repeat(traj[d_cols].to_numpy()[-1:], env.lookahead_steps, 0)])
    # Start from the reference's first zone temperatures, air and mass alike.
    t0 = traj[["T_west", "T_east"]].to_numpy()[0]
    env.reset(seed=scenario.seed, options={
        "disturbance": disturbance, "state": [t0[0], t0[0], t0[1], t0[1]]})
    out = np.empty((len(traj), env.plant_spec.n_obs))
    for k, a in enumerate(data.actions[:len(traj)]):
        out[k] = env.step(a)[0]
    return out


def _scores(obs: np.ndarray, traj: pd.DataFrame, spec) -> dict:
    names = spec.observation_names
    ref = traj[list(names)].to_numpy()
    total_ref = ref[:, names.index("P_ite")] + ref[:, names.index("P_hvac")]
    total_sim = obs[:, names.index("P_ite")] + obs[:, names.index("P_hvac")]
    return {
        "power_error_pct": 100.0 * (total_sim.mean() - total_ref.mean()) / total_ref.mean(),
        "hvac_error_pct": 100.0 * (obs[:, 4].mean() - ref[:, 4].mean()) / ref[:, 4].mean(),
        "rmse_T_west": float(np.sqrt(np.mean((obs[:, 1] - ref[:, 1]) ** 2))),
        "rmse_T_east": float(np.sqrt(np.mean((obs[:, 2] - ref[:, 2]) ** 2))),
        "ref_power_kw": total_ref.mean() / 1000.0,
        "sim_power_kw": total_sim.mean() / 1000.0,
    }


def fit_report(params: DataCenterParams, datasets: list[CalibrationData]) -> pd.DataFrame:
    """Per data set: power and HVAC-power error (%), zone-temperature RMSE (°C), pass/fail."""
    spec = DataCenterPlant.plant_spec
    rows = []
    for data in datasets:
        row = {"scenario": data.scenario.name, "days": len(data.trajectory) / 96}
        row.update(_scores(simulate(params, data), data.trajectory, spec))
        row["meets_target"] = (abs(row["power_error_pct"]) <= 5.0
                               and max(row["rmse_T_west"], row["rmse_T_east"]) <= 1.0)
        rows.append(row)
    return pd.DataFrame(rows)


def fit(datasets: list[CalibrationData], base: DataCenterParams | None = None,
        parameters: dict | None = None, max_nfev: int = 60, verbose: int = 0):
    """Least-squares fit of the embedded model to reference trajectories.

    Residuals per step: zone temperatures in K, and total and HVAC power in units of 2 kW
    (so 1 K and 2 kW of error weigh alike); each data set weighs by its length.

    Returns
    -------
    (DataCenterParams, dict)
        Fitted parameters and ``{parameter: multiplier}`` of the defaults.
    """
    from scipy.optimize import least_squares

    base = base or DataCenterParams()
    parameters = parameters or FIT_PARAMETERS
    keys = list(parameters)
    lo = np.log([parameters[k][0] for k in keys])
    hi = np.log([parameters[k][1] for k in keys])
    refs = [d.trajectory[["T_west", "T_east", "P_ite", "P_hvac"]].to_numpy() for d in datasets]

    def residuals(theta):
        params = with_multipliers(base, dict(zip(keys, np.exp(theta))))
        parts = []
        for data, ref in zip(datasets, refs):
            try:
                obs = simulate(params, data)
            except FloatingPointError:
                return np.full(sum(len(r) for r in refs) * 4, 1e3)
            total = (obs[:, 3] + obs[:, 4]) - (ref[:, 2] + ref[:, 3])
            parts += [obs[:, 1] - ref[:, 0], obs[:, 2] - ref[:, 1], total / 2000.0,
                      (obs[:, 4] - ref[:, 3]) / 2000.0]
        return np.concatenate(parts)

    result = least_squares(residuals, np.zeros(len(keys)), bounds=(lo, hi), x_scale=1.0,
                           diff_step=1e-3, max_nfev=max_nfev, verbose=verbose)
    multipliers = dict(zip(keys, np.exp(result.x).tolist()))
    return with_multipliers(base, multipliers), multipliers


def save_calibration(params: DataCenterParams, path, provenance: dict) -> Path:
    """Write fitted parameters and their provenance as JSON (the embedded plant's defaults)."""
    path = Path(path)
    payload = {"provenance": provenance, "params": asdict(params)}
    path.write_text(json.dumps(payload, indent=2, default=list) + "\n")
    return path
