"""Exploration on the embedded data center: ``random`` against ``safe-exploration``.

For each city and start day, 65 days (``mbrl``'s initial phase) of each exploration
controller alone: the share of steps with every zone within the envelope (15–32 °C, ASHRAE A1
allowable), the share with a zone above 35 °C, the peak zone temperature, and the excitation
of each input — the 5–95 % range of the action as a share of its bound range (``cover``) and
the standard deviation of its per-step moves (``sd``, action units). Median wall time of
``repeats`` rollouts.

    python benchmarks/exploration.py [--days 65] [--repeats 3] [--results [PATH]]

``--results`` also writes ``benchmarks/results/exploration.json`` for
``benchmarks/render_readme.py``.
"""
from __future__ import annotations

import argparse
import datetime as dt
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

import controllers
import toolkit

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import RESULTS_DIR, write_results  # noqa: E402

CASES = (("SF", 0), ("Sterling", 0), ("Sterling", 180))
CONTROLLERS = ("random", "safe-exploration")
ENVELOPE = (15.0, 32.0)


def measure(controller: str, city: str, start_day: int, days: float, repeats: int) -> dict:
    """One row of the table: envelope shares, peak, excitation per input, median wall s."""
    walls = []
    for _ in range(repeats):
        ctrl = controllers.make(controller)
        t0 = time.perf_counter()
        result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(
            city=city, days=days, start_day=start_day))
        walls.append(time.perf_counter() - t0)
    spec, traj = result.spec, result.trajectory
    temps = traj[list(spec.comfort_band)].to_numpy()
    acts = traj[list(spec.action_names)].to_numpy()
    cover = (np.percentile(acts, 95, axis=0) - np.percentile(acts, 5, axis=0)) \
        / (spec.high - spec.low)
    moves = np.diff(acts, axis=0).std(axis=0)
    row = {"controller": controller, "city": city, "start_day": start_day,
           "in_envelope": ((temps >= ENVELOPE[0]) & (temps <= ENVELOPE[1])).all(axis=1).mean(),
           "above_35": (temps > 35.0).any(axis=1).mean(), "peak_c": temps.max()}
    row.update({f"cover_{a}": c for a, c in zip(spec.action_names, cover)})
    row.update({f"sd_{a}": m for a, m in zip(spec.action_names, moves)})
    row.update(guard_steps=getattr(ctrl, "guard_steps", np.nan),
               fallback_steps=getattr(ctrl, "fallback_steps", np.nan),
               wall_s_median=float(np.median(walls)))
    return row


def main(argv=None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=float, default=65.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--results", nargs="?", const=str(RESULTS_DIR / "exploration.json"),
                        default=None, metavar="PATH",
                        help="write the results file (default path: "
                             "benchmarks/results/exploration.json)")
    args = parser.parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc)
    rows = [measure(c, city, start, args.days, args.repeats)
            for city, start in CASES for c in CONTROLLERS]
    table = pd.DataFrame(rows).set_index(["city", "start_day", "controller"])
    with pd.option_context("display.width", 250, "display.max_columns", 40,
                           "display.float_format", "{:.3f}".format):
        print(table)
    if args.results:
        command = "python benchmarks/exploration.py" + "".join(
            f" --{k} {v:g}" for k, v in (("days", args.days), ("repeats", args.repeats)))
        write_results("exploration", order=40,
                      section="The paper's method on the embedded data center",
                      title="Exploration an operator would allow", command=command,
                      columns=RESULT_COLUMNS, rows=[result_row(r) for r in rows],
                      formats={"peak °C": ".1f", "wall s": ".1f"},
                      description=f"{args.days:g} exploration days on the embedded plant, from "
                      "1 January, and from 30 June in Sterling:", notes=NOTES,
                      path=args.results, started=started)
    return table


RESULT_COLUMNS = ("city, start", "exploration", "steps with both zones in 15–32 °C",
                  "steps above 35 °C", "peak °C",
                  "range covered TS_w / TS_e / F_w / F_e", "move sd / rate limit",
                  "guard / fallback steps", "wall s")
NOTES = """\
"Range covered" is the 5–95 % range of each action as a share of its bounds; "move sd" the
standard deviation of each action's per-step moves as a share of its rate limit (range over the
four actions). Guard steps are those where `safe-exploration` pulled back its excitation,
fallback steps those where it played plain PID. PID's integral takes back part of the
excitation of the supply set points, so they cover less of their range than the flows."""


def result_row(row: dict) -> list:
    """One row of the results file from a row of :func:`measure`."""
    import plants
    spec = plants.plant_class("datacenter").plant_spec
    month = {0: "Jan", 180: "Jul"}.get(row["start_day"], f"day {row['start_day']}")
    cover = " / ".join(f"{row[f'cover_{a}']:.2f}" for a in spec.action_names)
    sd = [row[f"sd_{a}"] / m for a, m in zip(spec.action_names, spec.max_change)]
    guard = ("–" if np.isnan(row["guard_steps"]) else
             f"{row['guard_steps']:.0f} / {row['fallback_steps']:.0f}")
    return [f"{row['city']}, {month}", f"`{row['controller']}`",
            f"{100 * row['in_envelope']:.1f} %", f"{100 * row['above_35']:.1f} %",
            row["peak_c"], cover, f"{min(sd):.2f}–{max(sd):.2f}", guard, row["wall_s_median"]]


if __name__ == "__main__":
    main()
