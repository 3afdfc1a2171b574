"""How fast the plants step, and what a whole rollout adds, against a floor in the same process.

Measured, each as the median of ``--repeats`` runs timed with ``time.perf_counter``:

- ``env.step`` of every registered plant with its constant nominal action (reset not timed);
- ``toolkit.rollout`` of the data center with the ``constant`` controller (everything: building
  the plant and its model, the safety layer, logging, the trajectory DataFrame);
- a floor: a plain Python loop that only clips the action with ``np.clip`` and builds a
  five-entry observation array, the least any Python step loop does.

Wall times depend on the machine; the ratios to the floor much less so, which makes them the
numbers to compare across machines. Target: one data-center year (35 040 steps of 15 min)
through ``env.step`` in at most 2 s on a 2-core machine.

Usage::

    python benchmarks/plant_speed.py                  # a year of data center, 2 days of single zone
    python benchmarks/plant_speed.py --days 30 --repeats 3
    python benchmarks/plant_speed.py --repeats 3 --results   # and benchmarks/results/plant_speed.json
"""
from __future__ import annotations

import argparse
import datetime as dt
import gc
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import controllers
import plants
import toolkit

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import RESULTS_DIR, write_results  # noqa: E402

DC_YEAR_STEPS = 35_040          # 365 days x 96 steps of 15 min
TARGET_S = 2.0                  # data-center year through env.step, 2-core machine


def median_time(run, repeats: int, setup=None) -> float:
    """Median wall time of ``run()`` over ``repeats`` calls, s; ``setup(i)`` runs untimed first."""
    times = []
    for i in range(repeats):
        if setup is not None:
            setup(i)
        gc.collect()            # don't bill one repeat for the previous one's garbage
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_floor(n_steps: int, spec, repeats: int) -> float:
    """The framework floor: per step, clip an action and build an observation array."""
    action = np.array(spec.nominal_action, dtype=float)
    low, high = spec.low, spec.high
    values = [0.0] * spec.n_obs

    def run():
        for _ in range(n_steps):
            np.clip(action, low, high)
            np.array(values)
    return median_time(run, repeats)


def time_env_steps(name: str, days: float, repeats: int) -> tuple[int, float]:
    """Median time of one episode of ``env.step`` with the nominal action; (steps, s)."""
    env = plants.make(name, days=days)
    action = np.array(env.plant_spec.nominal_action, dtype=float)
    n = env.n_steps

    def run():
        for _ in range(n):
            env.step(action)
    # reset() draws the episode's disturbances: setup, not stepping.
    seconds = median_time(run, repeats, setup=lambda i: env.reset(seed=i))
    env.close()
    return n, seconds


def time_rollout(days: float, repeats: int) -> tuple[int, float]:
    """Median time of a whole data-center rollout with the ``constant`` controller."""
    scenario = toolkit.Scenario(city="SF", days=days)
    steps = []

    def run():
        result = toolkit.rollout("datacenter", controllers.make("constant"), scenario)
        steps.append(len(result.trajectory))
    seconds = median_time(run, repeats)
    return steps[-1], seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--days", type=float, default=365.0,
                        help="simulated days of the data center (default 365)")
    parser.add_argument("--single-zone-days", type=float, default=2.0,
                        help="simulated days of the single zone, whose 60 s stiff steps are "
                             "much slower (default 2)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per row (default 5)")
    parser.add_argument("--results", nargs="?", const=str(RESULTS_DIR / "plant_speed.json"),
                        default=None, metavar="PATH",
                        help="write the results file (default path: "
                             "benchmarks/results/plant_speed.json)")
    args = parser.parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc)
    if args.repeats < 1 or args.days <= 0 or args.single_zone_days <= 0:
        parser.error("--repeats, --days and --single-zone-days must be positive")

    days = {name: args.days for name in plants.names()}
    days["single-zone"] = args.single_zone_days
    dc_spec = plants.plant_class("datacenter").plant_spec

    rows = []                   # (label, steps, median s)
    n_floor = int(round(args.days * 86400.0 / dc_spec.control_interval))
    floor_s = time_floor(n_floor, dc_spec, args.repeats)
    rows.append(("floor: np.clip + obs array", n_floor, floor_s))
    step_s = {}
    for name in plants.names():
        n, s = time_env_steps(name, days[name], args.repeats)
        step_s[name] = s / n
        rows.append((f"env.step {name}", n, s))
    n, s = time_rollout(args.days, args.repeats)
    rows.append(("rollout datacenter constant", n, s))

    floor_per_step = floor_s / n_floor
    print(f"plant speed: median of {args.repeats} runs, {os.cpu_count()} CPU(s), "
          f"numpy {np.__version__}")
    header = (f"{'':30s} {'steps':>8s} {'median s':>9s} {'steps/s':>10s} "
              f"{'s/DC year':>10s} {'x floor':>8s}")
    print(header)
    print("-" * len(header))
    for label, steps, seconds in rows:
        per_step = seconds / steps
        print(f"{label:30s} {steps:8d} {seconds:9.3f} {1.0 / per_step:10.0f} "
              f"{per_step * DC_YEAR_STEPS:10.3f} {per_step / floor_per_step:8.1f}")
    print(f"('s/DC year': seconds per {DC_YEAR_STEPS} steps, one data-center year of 15-min "
          "steps; 'x floor': time per step over the floor's)")

    year_s = step_s["datacenter"] * DC_YEAR_STEPS
    verdict = "PASS" if year_s <= TARGET_S else "FAIL"
    print(f"target: a data-center year through env.step in <= {TARGET_S:g} s on a 2-core "
          f"machine: {year_s:.2f} s -> {verdict}")
    if args.results:
        command = ("python benchmarks/plant_speed.py" + f" --days {args.days:g}"
                   f" --single-zone-days {args.single_zone_days:g} --repeats {args.repeats}")
        table = [[label, steps, seconds, steps / seconds, seconds / steps * DC_YEAR_STEPS,
                  seconds / steps / floor_per_step] for label, steps, seconds in rows]
        write_results(
            "plant_speed", order=70, section="Speed", title="Plants", command=command,
            columns=("run", "steps", "median s", "steps/s", "s/DC year", "x floor"),
            rows=table, formats={"median s": ".3f", "steps/s": ".0f", "s/DC year": ".3f",
                                 "x floor": ".1f"},
            description=f"Medians of {args.repeats} runs; numpy {np.__version__}. "
            f"'s/DC year': seconds per {DC_YEAR_STEPS} steps, one data-center year of "
            "15-minute steps; 'x floor': time per step over the floor's (a plain loop of "
            "`np.clip` and an observation array):",
            notes=f"Target: a data-center year through `env.step` in at most {TARGET_S:g} s "
            f"on a 2-core machine: {year_s:.2f} s, {'met' if year_s <= TARGET_S else 'not met'}.",
            path=args.results, started=started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
