"""Every controller on the same scenarios: the toolkit's main experiment.

:func:`compare` turns (plant, controllers, scenarios) into small picklable
:class:`RolloutTask` objects, runs them in this process or on any
:class:`concurrent.futures.Executor`, computes the KPIs of every trajectory with
:mod:`toolkit.metrics` and gathers them in :class:`~toolkit.results.Results`.
"""
from __future__ import annotations

import copy
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import pandas as pd
from tqdm import tqdm   # the text bar: works in terminals and notebooks, no widgets

import controllers as controller_registry
import plants

from . import metrics
from .results import ID_COLUMNS, Results
from .rollout import RolloutError, build_plant, rollout
from .scenario import Scenario

__all__ = ["compare", "RolloutTask", "run_task", "CompareError", "add_regret"]


class CompareError(RuntimeError):
    """Some rollouts of a comparison failed; ``results`` holds the ones that finished."""

    def __init__(self, message: str, results: Results):
        super().__init__(message)
        self.results = results


@dataclass(frozen=True)
class RolloutTask:
    """Everything one rollout needs, small enough to ship to a worker process.

    Attributes
    ----------
    plant : str or callable
        Plant name or picklable factory.
    controller : str or Controller
        Registry name (built inside the worker) or a controller object (copied).
    controller_options : Mapping[str, Any]
        Options for a controller given by name.
    label : str
        Controller label in the results.
    scenario : Scenario
        The scenario.
    """

    plant: Any
    controller: Any
    controller_options: Mapping[str, Any]
    label: str
    scenario: Scenario

    def build_controller(self):
        if isinstance(self.controller, str):
            return controller_registry.make(self.controller, **dict(self.controller_options))
        return copy.deepcopy(self.controller)   # each rollout starts from the same state


def run_task(task: RolloutTask, progress=None) -> tuple[dict, pd.DataFrame]:
    """Run one task; return its KPI row and its trajectory (with identifying columns)."""
    controller = task.build_controller()
    result = rollout(task.plant, controller, task.scenario, progress=progress, label=task.label)
    row = {"plant": result.spec.name, "scenario": result.scenario, "controller": task.label,
           "is_oracle": bool(getattr(controller, "is_oracle", False))}
    scored = result.trajectory[result.trajectory["phase"] == "score"]
    if scored.empty:
        raise RolloutError(f"controller {task.label!r} on scenario {result.scenario!r}: the "
                           "episode ended before the scored period began")
    row.update(metrics.kpis(scored, result.spec, result.train_env_steps))
    row.update(steps=len(result.trajectory), wall_s=result.wall_s)
    traj = result.trajectory
    traj.insert(0, "controller", task.label)
    traj.insert(0, "scenario", result.scenario)
    traj.insert(0, "plant", result.spec.name)
    return row, traj


def _controller_entries(ctrls) -> list[tuple[str, Any, dict]]:
    """Normalise the ``controllers`` argument to ``[(label, name-or-object, options)]``."""
    if isinstance(ctrls, str):
        ctrls = [c.strip() for c in ctrls.split(",") if c.strip()]
    items = ctrls.items() if isinstance(ctrls, Mapping) else [(None, c) for c in ctrls]
    entries = []
    for label, c in items:
        options = {}
        if isinstance(c, tuple) and len(c) == 2 and isinstance(c[0], str):
            c, options = c[0], dict(c[1])          # ("pid", {"kp": 0.5})
        if isinstance(c, str):
            controller_registry.controller_class(c)    # unknown names fail before any work
            controller_registry.make(c, **options)     # and so do unknown options
            entries.append((label or c, c, options))
        elif all(hasattr(c, m) for m in ("reset", "act")):
            entries.append((label or getattr(c, "name", type(c).__name__), c, {}))
        else:
            raise TypeError(f"controllers must be names, Controller objects or a mapping "
                            f"label -> controller; got {c!r}")
    labels = [e[0] for e in entries]
    duplicates = sorted({lab for lab in labels if labels.count(lab) > 1})
    if duplicates:
        raise ValueError(f"controller labels must be unique; repeated: {duplicates} "
                         "(pass a dict {label: controller} to name them)")
    if not entries:
        raise ValueError("compare() needs at least one controller")
    return entries


def add_regret(table: pd.DataFrame) -> pd.DataFrame:
    """Add regret columns wherever an oracle controller ran on the same plant and scenario.

    ``regret_vs_oracle``: extra energy over the oracle's, % of the oracle's energy;
    ``comfort_regret_kh``: extra comfort violation over the oracle's, K·h. Rows without an
    oracle in their (plant, scenario) get NaN; the oracle itself gets 0.
    """
    table = table.copy()
    table["regret_vs_oracle"] = float("nan")
    table["comfort_regret_kh"] = float("nan")
    if "is_oracle" not in table or not table["is_oracle"].any():
        return table
    for (plant, scenario), group in table.groupby(["plant", "scenario"]):
        oracle = group[group["is_oracle"]]
        if oracle.empty:
            continue
        energy = float(oracle["energy_kwh"].iloc[0])
        comfort = float(oracle["comfort_violation_kh"].iloc[0])
        idx = group.index
        table.loc[idx, "regret_vs_oracle"] = 100.0 * (group["energy_kwh"] - energy) / energy
        table.loc[idx, "comfort_regret_kh"] = group["comfort_violation_kh"] - comfort
    return table


def _plant_name(plant) -> str:
    return plant if isinstance(plant, str) else getattr(plant, "__name__", "plant")


def _steps_of(plant, scenario: Scenario) -> int | None:
    if isinstance(plant, str):
        interval = plants.plant_class(plant).plant_spec.control_interval
        return int(round(scenario.days * 86400.0 / interval))
    return None


def compare(plant="datacenter", controllers=("rule-based", "pid"),
            scenarios: Iterable[Scenario] | Scenario | None = None,
            executor: Executor | None = None, progress: bool = True,
            raise_on_error: bool = True) -> Results:
    """Run every controller on every scenario of one or more plants and score them alike.

    Parameters
    ----------
    plant : str, callable or list of them
        Plant name (:func:`plants.names`) or a picklable factory (see
        :func:`toolkit.rollout.build_plant`); a list runs everything on each plant, so one
        table shows how far conclusions carry, e.g. ``["datacenter", "datacenter-eplus"]``.
        Every rollout gets a fresh plant.
    controllers : sequence, mapping or str
        Registry names, ``(name, options)`` pairs, Controller objects, or a mapping
        ``{label: controller}``; a comma-separated string of names also works. A controller
        *object* is copied for every rollout (so each scenario starts from the same state and
        rollouts can run in other processes): the object you pass is never changed.
    scenarios : Scenario or iterable of Scenario, optional
        Default: one week in San Francisco, seed 0.
    executor : concurrent.futures.Executor, optional
        Where rollouts run (``ProcessPoolExecutor``, dask's ``client.get_executor()``...);
        default: sequentially in this process. Tasks and results are picklable.
    progress : bool
        Show a tqdm progress bar (in simulated steps when they are known).
    raise_on_error : bool
        When a rollout fails, finish the others and then raise :class:`CompareError`
        (carrying the partial results); with False, record it in ``Results.errors``.

    Returns
    -------
    Results
    """
    plant_list = list(plant) if isinstance(plant, (list, tuple)) else [plant]
    if not plant_list:
        raise ValueError("compare() needs at least one plant")
    for p in plant_list:
        if isinstance(p, str):
            plants.plant_class(p)                      # unknown plant names fail early
    if scenarios is None:
        scenarios = [Scenario(city="SF")]
    elif isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
        raise TypeError("scenarios must be a Scenario or a non-empty list of Scenario")
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ValueError(f"scenario labels must be unique, got {names}")
    for p in plant_list:     # a bad city, weather file or period fails here, before any work
        for s in scenarios:
            build_plant(p, s).close()
    tasks = [RolloutTask(p, c, options, label, s) for p in plant_list for s in scenarios
             for label, c, options in _controller_entries(controllers)]

    steps = [_steps_of(t.plant, t.scenario) for t in tasks]
    in_steps = all(n is not None for n in steps)
    bar = tqdm(total=sum(steps) if in_steps else len(tasks), disable=not progress,
               unit=" steps" if in_steps else " rollouts", desc="compare", leave=False)
    rows, trajs, errors = [], [], {}

    def record(task, outcome=None, error=None):
        if error is None:
            rows.append(outcome[0])
            trajs.append(outcome[1])
        else:
            key = (_plant_name(task.plant), task.scenario.name, task.label)
            errors[key] = f"{type(error).__name__}: {error}"

    try:
        if executor is None:
            for task in tasks:
                update = bar.update if in_steps else None
                try:
                    record(task, run_task(task, progress=update))
                except RolloutError as exc:
                    record(task, error=exc)
                if not in_steps:
                    bar.update(1)
        else:
            futures = {executor.submit(run_task, task): (task, n) for task, n in zip(tasks, steps)}
            for future in as_completed(futures):
                task, n = futures[future]
                try:
                    record(task, future.result())
                except Exception as exc:       # a worker that died, or a failed rollout
                    record(task, error=exc)
                bar.update(n if in_steps else 1)
    finally:
        bar.close()

    order = {(_plant_name(t.plant), t.scenario.name, t.label): i for i, t in enumerate(tasks)}
    table = pd.DataFrame(rows, columns=None if rows else ID_COLUMNS)
    if rows:
        table["_order"] = [order.get((r["plant"], r["scenario"], r["controller"]), 0)
                           for r in rows]
        table = table.sort_values("_order").drop(columns="_order").reset_index(drop=True)
    if rows:
        table = add_regret(table)
    trajectories = pd.concat(trajs, ignore_index=True) if trajs else pd.DataFrame()
    results = Results(table, trajectories, errors)
    if errors and raise_on_error:
        listing = "\n".join(f"  {k}: {v}" for k, v in errors.items())
        raise CompareError(f"{len(errors)} of {len(tasks)} rollouts failed:\n{listing}", results)
    return results
