"""Reproduce the paper's experiments on the embedded data center (issue 5, item 8).

For every city: 65 days of the default controller, then ``mbrl`` (and ``mbrl-dagger``,
``ppo`` and the classical controllers on the same days); daily average power and TVR on the
scored days; the H-step deviation table; the study of M, H and T; reward against
environment steps for ``mbrl`` and ``ppo``. Everything is written to ``--out`` (CSV tables,
PNG figures, ``summary.txt``) as soon as it is computed, so a stopped run keeps what it
finished; each part is skipped when its CSV is already there (delete it to recompute).

Sizes (see :mod:`toolkit.reproduction`): ``--size quick`` (a minute), ``medium`` (four scored
weeks, PPO 15 iterations: hours), ``full`` (the paper's: a scored year, PPO 100 iterations).

Usage::

    python benchmarks/reproduce_paper.py --size medium --parts main,deviation
    python benchmarks/reproduce_paper.py --size full --jobs 2 --out results/paper-full
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse                                   # noqa: E402
import time                                       # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path                          # noqa: E402

import pandas as pd                               # noqa: E402

from toolkit import reproduction                  # noqa: E402

PARTS = ("main", "deviation", "study", "curves")
TARGETS = ("targets (issue 5): H-step deviation < 20 % at W = 20; mbrl daily average power "
           ">= 10 % below rule-based with TVR <= 0.15; mbrl reaching PPO's final reward with "
           ">= 10x fewer environment steps")


def _log(out: Path, text: str) -> None:
    print(text, flush=True)
    with open(out / "summary.txt", "a") as fh:
        fh.write(text + "\n")


def run_main(size, out: Path, executor, cities) -> None:
    results = reproduction.main_comparison(size, cities=cities, executor=executor)
    results.save(out / "main")
    cols = ["scenario", "controller", "daily_avg_power_kw", "tvr", "pue",
            "saving_vs_rule_based_pct", "decision_ms_mean", "train_env_steps"]
    table = results.table[[c for c in cols if c in results.table]]
    table.to_csv(out / "main.csv", index=False)
    _log(out, "main comparison (scored days only):\n" + table.round(4).to_string(index=False))
    for scenario in results.table["scenario"].unique():
        fig = results.plot(scenario=scenario)
        fig.savefig(out / f"main_{scenario.split()[0]}.png", dpi=110)


def run_deviation(size, out: Path) -> None:
    table = reproduction.deviation_table(size)
    table.to_csv(out / "deviation.csv")
    _log(out, "H-step deviation (%), rows: window W, columns: city:\n"
         + table.round(2).to_string())


def run_study(size, out: Path, executor, city: str) -> None:
    table = reproduction.hyperparameter_study(size, city=city, executor=executor)
    table.to_csv(out / "study.csv", index=False)
    _log(out, f"study of M (epochs), H (horizon), T (retrain_every_days) in {city}:\n"
         + table.round(4).to_string(index=False))
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(table["parameter"].unique()), figsize=(12, 3.2))
    for ax, (param, rows) in zip(pd.Series(axes).tolist(), table.groupby("parameter")):
        ax.plot(rows["value"], rows["daily_avg_power_kw"], "o-")
        ax.set_xlabel(param)
        ax.set_ylabel("daily average power, kW")
        twin = ax.twinx()
        twin.plot(rows["value"], rows["tvr"], "s--", color="tab:red")
        twin.set_ylabel("TVR", color="tab:red")
    fig.tight_layout()
    fig.savefig(out / "study.png", dpi=110)


def run_curves(size, out: Path, city: str) -> None:
    curves = reproduction.learning_curves(size, city=city)
    curves.to_csv(out / "curves.csv", index=False)
    eff = reproduction.sample_efficiency(curves)
    _log(out, f"reward vs environment steps in {city}: {eff}")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, rows in curves.groupby("controller"):
        ax.plot(rows["env_steps"], rows["reward"], label=name)
    ax.axhline(eff["target"], color="grey", ls=":", label="PPO final")
    ax.set_xscale("log")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean reward per step")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", default="medium", choices=list(reproduction.SIZES))
    parser.add_argument("--parts", default=",".join(PARTS),
                        help=f"comma-separated subset of {PARTS}")
    parser.add_argument("--cities", default=None, help="comma-separated; default the size's")
    parser.add_argument("--study-city", default="SF")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes for rollouts")
    parser.add_argument("--out", default=None, help="default results/paper-<size>")
    args = parser.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        parser.error(f"unknown part(s) {unknown}; choose from {PARTS}")
    size = reproduction.get_size(args.size)
    cities = None if args.cities is None else [c for c in args.cities.split(",") if c]
    out = Path(args.out or f"results/paper-{size.name}")
    out.mkdir(parents=True, exist_ok=True)
    _log(out, f"=== reproduce_paper --size {size.name} --parts {','.join(parts)} "
              f"({time.strftime('%Y-%m-%d %H:%M')}, load average {os.getloadavg()[0]:.1f})")
    _log(out, TARGETS)
    executor = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    try:
        for part in parts:
            if (out / f"{part}.csv").exists():
                _log(out, f"{part}: already in {out / (part + '.csv')}, skipped")
                continue
            t0 = time.perf_counter()
            if part == "main":
                run_main(size, out, executor, cities)
            elif part == "deviation":
                run_deviation(size, out)
            elif part == "study":
                run_study(size, out, executor, args.study_city)
            else:
                run_curves(size, out, args.study_city)
            _log(out, f"{part}: {time.perf_counter() - t0:.0f} s")
    finally:
        if executor is not None:
            executor.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
