"""Cross-validation of conclusions between simulators of one building.

A saving measured on one simulator is worth what it is on the building. :func:`crossvalidate`
runs every controller in closed loop on each plant (the embedded model and EnergyPlus, by
default), replays each closed loop's actions on every *other* plant (same scenario, same
disturbances), and scores everything against the baseline's closed loop on the plant where
it ran. The table says, per controller: the saving on each plant, the saving its plan would
have on the other plant, the gap between the two in points, and the comfort (TVR) of each.
"""
from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Iterable

import numpy as np
import pandas as pd

from .calibration import ReplayController
from .compare import _controller_entries, _plant_name, compare
from .results import Results
from .scenario import Scenario

__all__ = ["crossvalidate", "CrossValidation"]

_KPIS = ("daily_avg_power_kw", "hvac_energy_kwh", "tvr", "clipped_steps")


@dataclass
class CrossValidation:
    """What :func:`crossvalidate` measured.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per controller × scenario × (planned on, run on): ``mode`` is
        ``"closed-loop"`` (planned and run on the same plant) or ``"replay"``; KPIs of the
        scored period, and ``saving_pct`` against the baseline's closed loop on ``run_on``.
    summary : pandas.DataFrame
        One row per controller × scenario: the closed-loop saving and TVR on each plant, the
        gap between them (``gap_pts``: first plant minus second), and each replay's saving
        and its gap to the closed loop it was planned in (``replay_gap_pts``).
    closed_loop, replays : Results
        The underlying comparisons (trajectories included).
    baseline : str
        The controller label savings are measured against.
    """

    table: pd.DataFrame
    summary: pd.DataFrame
    closed_loop: Results
    replays: Results
    baseline: str

    def plot(self, scenario: str | None = None):
        """Bar chart of every saving (closed loops and replays) per controller."""
        import matplotlib.pyplot as plt
        table = self.table
        scenario = scenario or table["scenario"].iloc[0]
        table = table[(table["scenario"] == scenario) & (table["controller"] != self.baseline)]
        kinds = list(dict.fromkeys(zip(table["planned_on"], table["run_on"])))
        names = list(dict.fromkeys(table["controller"]))
        fig, ax = plt.subplots(figsize=(2.0 + 1.6 * len(names), 4.2))
        width = 0.8 / max(len(kinds), 1)
        rows = table.set_index(["controller", "planned_on", "run_on"])
        for j, (planned, run) in enumerate(kinds):
            values = [rows["saving_pct"].get((n, planned, run), np.nan) for n in names]
            tvr = [rows["tvr"].get((n, planned, run), np.nan) for n in names]
            label = f"on {run}" if planned == run else f"planned on {planned}, run on {run}"
            bars = ax.bar(np.arange(len(names)) + (j - (len(kinds) - 1) / 2) * width, values,
                          width, label=label, hatch=None if planned == run else "//")
            # Comfort next to energy: a saving bought with violations shows at a glance.
            ax.bar_label(bars, [f"TVR\n{t:.2f}" for t in tvr], fontsize=6, padding=1)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_ylabel(f"saving vs {self.baseline} (%)")
        ax.set_title(f"cross-validation, {scenario}")
        ax.margins(y=0.2)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
        fig.tight_layout()
        return fig


def crossvalidate(controllers, scenarios: Iterable[Scenario] | Scenario | None = None,
                  plants=("datacenter", "datacenter-eplus"), *, baseline: str = "rule-based",
                  executor: Executor | None = None, progress: bool = True) -> CrossValidation:
    """Every controller in closed loop on each plant, and its actions replayed on the others.

    Parameters
    ----------
    controllers : sequence, mapping or str
        As for :func:`toolkit.compare`. The baseline is added when it is missing.
    scenarios : Scenario or iterable of Scenario, optional
        Default: one week in San Francisco, seed 0.
    plants : sequence of str or callable
        At least two plants of one building (default the embedded data center and EnergyPlus).
    baseline : str
        Label of the controller savings are measured against (default ``"rule-based"``: the
        building's own control on each plant).
    executor : concurrent.futures.Executor, optional
        Where rollouts run (see :func:`toolkit.compare`).
    progress : bool
        Show progress bars.

    Returns
    -------
    CrossValidation

    Raises
    ------
    ValueError
        If fewer than two plants are given.
    """
    plants = list(plants)
    if len(plants) < 2:
        raise ValueError(f"crossvalidate needs at least two plants, got {plants}")
    entries = _controller_entries(controllers)
    labelled = {label: (ctrl if not options else (ctrl, options))
                for label, ctrl, options in entries}
    if baseline not in labelled:
        labelled = {baseline: baseline, **labelled}
    if isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    scenarios = list(scenarios or [Scenario()])
    closed = compare(plants, labelled, scenarios, executor=executor, progress=progress)
    names = {_plant_name(p): p for p in plants}
    replays = _replay(closed, names, scenarios, executor, progress)
    table = _table(closed, replays, baseline)
    return CrossValidation(table, _summary(table, list(names)), closed, replays, baseline)


def _replay(closed: Results, plants: dict, scenarios, executor, progress) -> Results:
    """Each closed loop's actions replayed on every other plant, one comparison per target."""
    traj = closed.trajectories
    # The rollout writes each action next to its request (``<name>_req``), in spec order.
    spec_actions = [c[:-len("_req")] for c in traj.columns if c.endswith("_req")]
    parts = []
    for target_name, target in plants.items():
        for scenario in scenarios:
            replays = {}
            for (source, label), run in traj[traj["scenario"] == scenario.name].groupby(
                    ["plant", "controller"], sort=False):
                if source != target_name:
                    replays[f"{label} <- {source}"] = ReplayController(
                        run.sort_values("step")[spec_actions].to_numpy())
            if replays:
                parts.append(compare(target, replays, [scenario], executor=executor,
                                     progress=progress))
    table = pd.concat([p.table for p in parts], ignore_index=True)
    trajectories = pd.concat([p.trajectories for p in parts], ignore_index=True)
    return Results(table, trajectories, {})


def _table(closed: Results, replays: Results, baseline: str) -> pd.DataFrame:
    rows = closed.table.assign(planned_on=closed.table["plant"], mode="closed-loop")
    rep = replays.table.copy()
    split = rep["controller"].str.rsplit(" <- ", n=1, expand=True)
    rep = rep.assign(controller=split[0], planned_on=split[1], mode="replay")
    table = pd.concat([rows, rep], ignore_index=True).rename(columns={"plant": "run_on"})
    base = (closed.table[closed.table["controller"] == baseline]
            .set_index(["plant", "scenario"])["daily_avg_power_kw"])
    reference = [base.get((r, s), np.nan) for r, s in zip(table["run_on"], table["scenario"])]
    table["saving_pct"] = 100.0 * (1.0 - table["daily_avg_power_kw"] / np.array(reference))
    columns = ["controller", "scenario", "planned_on", "run_on", "mode", *_KPIS, "saving_pct"]
    return table[[c for c in columns if c in table]].reset_index(drop=True)


def _summary(table: pd.DataFrame, plants: list) -> pd.DataFrame:
    out = []
    for (controller, scenario), rows in table.groupby(["controller", "scenario"], sort=False):
        row = {"controller": controller, "scenario": scenario}
        by = rows.set_index(["planned_on", "run_on"])
        for p in plants:
            row[f"saving_pct[{p}]"] = by["saving_pct"].get((p, p), np.nan)
            row[f"tvr[{p}]"] = by["tvr"].get((p, p), np.nan)
        row["gap_pts"] = row[f"saving_pct[{plants[0]}]"] - row[f"saving_pct[{plants[1]}]"]
        for a in plants:
            for b in plants:
                if a != b and (a, b) in by.index:
                    row[f"saving_pct[{a}->{b}]"] = by["saving_pct"][(a, b)]
                    row[f"tvr[{a}->{b}]"] = by["tvr"][(a, b)]
                    row[f"replay_gap_pts[{a}->{b}]"] = (row[f"saving_pct[{a}]"]
                                                       - by["saving_pct"][(a, b)])
        out.append(row)
    return pd.DataFrame(out)
