"""Exploration on the embedded data center: ``random`` against ``safe-exploration``.

For each city and start day, 65 days (``mbrl``'s initial phase) of each exploration
controller alone: the share of steps with every zone within the envelope (15–32 °C, ASHRAE A1
allowable), the share with a zone above 35 °C, the peak zone temperature, and the excitation
of each input — the 5–95 % range of the action as a share of its bound range (``cover``) and
the standard deviation of its per-step moves (``sd``, action units). Median wall time of
``repeats`` rollouts.

    python benchmarks/exploration.py [--days 65] [--repeats 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

import controllers
import toolkit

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
    args = parser.parse_args(argv)
    rows = [measure(c, city, start, args.days, args.repeats)
            for city, start in CASES for c in CONTROLLERS]
    table = pd.DataFrame(rows).set_index(["city", "start_day", "controller"])
    with pd.option_context("display.width", 250, "display.max_columns", 40,
                           "display.float_format", "{:.3f}".format):
        print(table)
    return table


if __name__ == "__main__":
    main()
