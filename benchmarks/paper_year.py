"""The paper's year for one city: ``mbrl`` at the paper's sizes, 65 learning days and a scored
year, with where the time goes (issue 15, item 5).

One in-process :func:`toolkit.rollout` of ``mbrl`` (K = 8192, H = 5, W = 20, hidden 32, M = 30
epochs, retraining every T = 7 days on a FIFO of the last 120 days) on the embedded data
center, then ``rule-based`` on the same scenario for the saving. Reported: the wall time and
its parts: planning (the sum of the scored decisions' ``decision_ms``), training (every
training's wall time, from the controller's ``reports``, against the dataset's size), the rest
(plant, safety layer, exploration, recording). Retraining cost is bounded by the FIFO: once it
holds 120 days, each retraining sees the same number of windows.

With ``--cities`` the paper's four cities (or any list) run instead through
:func:`toolkit.sweep` on a dask ``LocalCluster`` of ``--workers`` single-threaded worker
processes (``mbrl`` with one torch thread each, ``rule-based`` beside it for the saving), into
a result store (``--store``) that a stopped run resumes from; reported: the sweep's wall time
and each city's KPIs, decision time and learning time.

Usage::

    python benchmarks/paper_year.py                       # SF, 65 + 365 days, 2 threads
    python benchmarks/paper_year.py --days 14 --city Chicago
    python benchmarks/paper_year.py --results             # also write results/paper_year.json
    python benchmarks/paper_year.py --cities SF,Golden,Chicago,Sterling --workers 2 --results
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import controllers
import toolkit
from toolkit import metrics, reproduction

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import cpu_ticks, steal_share, write_results  # noqa: E402

TARGET_MIN = 30.0        # issue 15: one city's 65 + 365 days in half an hour


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--city", default="SF")
    parser.add_argument("--days", type=float, default=365.0, help="scored days (paper: 365)")
    parser.add_argument("--init-days", type=int, default=65)
    parser.add_argument("--threads", type=int, default=2, help="torch threads of mbrl")
    parser.add_argument("--cities", default=None,
                        help="comma-separated: run these cities on a dask LocalCluster instead")
    parser.add_argument("--workers", type=int, default=2, help="dask worker processes")
    parser.add_argument("--store", default=None,
                        help="result store of the --cities sweep (default: a fresh temporary "
                             "directory)")
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/paper_year.json (with --cities: "
                             "paper_year_cities.json)")
    args = parser.parse_args(argv)
    if args.cities:
        return four_cities(args)
    options, plant_options = paper_setup(args, threads=args.threads)
    scenario = toolkit.Scenario(city=args.city, days=args.days, train_days=args.init_days,
                                plant_options=plant_options)
    load0 = os.getloadavg()
    print(f"mbrl, paper's sizes {options}, {args.city}, {args.init_days} + {args.days:g} days; "
          f"load average {load0[0]:.2f}", flush=True)
    ctrl = controllers.make("mbrl", **options)
    ticks = cpu_ticks()
    started = time.perf_counter()
    result = toolkit.rollout("datacenter", ctrl, scenario)
    wall = time.perf_counter() - started
    stolen = steal_share(ticks, cpu_ticks())
    traj = result.trajectory
    scored = traj[traj["phase"] == "score"]
    planning = float(scored["decision_ms"].sum()) / 1e3
    decisions = float(scored["decision_ms"].median())
    trainings = [(r.n_train + r.n_val, r.seconds, r.epochs) for r in ctrl.reports]
    training = sum(t for _, t, _ in trainings)
    rest = wall - planning - training
    baseline = toolkit.rollout("datacenter", controllers.make("rule-based"), scenario)
    kpis = metrics.kpis(scored, result.spec)
    base = baseline.trajectory
    base_kpis = metrics.kpis(base[base["phase"] == "score"], baseline.spec)
    load1 = os.getloadavg()
    print(f"CPU time stolen by the hypervisor during the mbrl run: {100 * stolen:.1f} %")
    print(f"wall {wall / 60:.1f} min: planning {planning / 60:.1f} min ({len(scored)} scored "
          f"decisions, median {decisions:.1f} ms), training {training / 60:.1f} min "
          f"({len(trainings)} trainings), rest {rest / 60:.1f} min; load average at the end "
          f"{load1[0]:.2f}")
    for windows, seconds, epochs in trainings[:3] + trainings[-2:]:
        print(f"  training on {windows} windows, {epochs} epochs: {seconds:.1f} s")
    saving = 100 * (1 - kpis["daily_avg_power_kw"] / base_kpis["daily_avg_power_kw"])
    if kpis:
        print(f"daily average power {kpis['daily_avg_power_kw']:.2f} kW (rule-based "
              f"{base_kpis['daily_avg_power_kw']:.2f}: {saving:.1f} % saving), TVR "
              f"{kpis['tvr']:.4f}")
    paper = args.init_days == 65 and args.days == 365
    ok = wall / 60 <= TARGET_MIN
    print(f"{'PASS' if ok else 'FAIL'}: {wall / 60:.1f} min (target ≤ {TARGET_MIN:.0f} min "
          f"for 65 + 365 days)" if paper else "not the paper's length: no target")
    if args.results:
        sizes = np.array([w for w, _, _ in trainings])
        secs = np.array([t for _, t, _ in trainings])
        full = secs[sizes == sizes.max()] if len(sizes) else secs
        rows = [["wall time", f"{wall / 60:.1f} min"],
                ["planning", f"{planning / 60:.1f} min ({len(scored)} decisions, median "
                             f"{decisions:.1f} ms)"],
                ["training", f"{training / 60:.1f} min ({len(trainings)} trainings; "
                             f"{np.median(full):.0f} s each once the FIFO is full, "
                             f"{int(sizes.max()) if len(sizes) else 0} windows)"],
                ["plant, exploration, recording", f"{rest / 60:.1f} min"]]
        if kpis:
            rows.append(["daily average power, TVR",
                         f"{kpis['daily_avg_power_kw']:.2f} kW ({saving:.1f} % below "
                         f"rule-based), TVR {kpis['tvr']:.4f}"])
        command = ("python benchmarks/paper_year.py --results"
                   + (f" --city {args.city}" if args.city != "SF" else "")
                   + (f" --days {args.days:g}" if args.days != 365 else "")
                   + (f" --threads {args.threads}" if args.threads != 2 else ""))
        write_results("paper_year", order=73, section="Speed",
                      title="The paper's year for one city", command=command,
                      columns=["what", "figure"], rows=rows,
                      description=(f"`mbrl` at the paper's sizes ({args.threads} torch "
                                   f"threads), {args.city}, {args.init_days} learning days "
                                   f"then {args.days:g} scored days, in one process."),
                      notes=((f"Target ≤ {TARGET_MIN:.0f} min: {'met' if ok else 'not met'}. "
                              if paper else "Not the paper's length: no target. ")
                             + f"Load average {load0[0]:.2f} at the start, {load1[0]:.2f} at "
                             f"the end; {100 * stolen:.1f} % of the CPU time was stolen by "
                             "the hypervisor."))
    return 0 if ok or not paper else 1


def paper_setup(args, threads: int) -> tuple[dict, dict]:
    """``mbrl``'s options at the paper's sizes and the plant's options for ``args``' days (the
    weather repeats when learning and scoring pass the year's end)."""
    options = dict(reproduction.get_size("full").mbrl, init_steps=args.init_days * 96,
                   threads=threads)
    repeat = args.init_days + args.days > 365
    return options, ({"repeat_weather": True} if repeat else {})


def four_cities(args) -> int:
    """``--cities``: every city's 65 + 365 days through :func:`toolkit.sweep` on dask."""
    import logging
    import tempfile

    from dask.distributed import Client, LocalCluster

    cities = [c.strip() for c in args.cities.split(",") if c.strip()]
    options, plant_options = paper_setup(args, threads=1)
    grid = {"plant": "datacenter",
            "controllers": [{"name": "mbrl", "options": options}, "rule-based"],
            "scenarios": [{"city": c, "days": args.days, "train_days": args.init_days,
                           **({"plant_options": plant_options} if plant_options else {})}
                          for c in cities]}
    store = args.store or tempfile.mkdtemp(prefix="paper-year-cities-")
    load0 = os.getloadavg()
    print(f"mbrl, paper's sizes {options}, {cities}, {args.init_days} + {args.days:g} days, "
          f"{args.workers} dask workers of 1 thread; store {store}; load average "
          f"{load0[0]:.2f}", flush=True)
    ticks = cpu_ticks()
    started = time.perf_counter()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        results = toolkit.sweep(grid, store, executor=client.get_executor())
    wall = time.perf_counter() - started
    stolen = steal_share(ticks, cpu_ticks())
    load1 = os.getloadavg()
    table = results.table
    rows = []
    for city in cities:
        here = table[table["scenario"].str.startswith(city)]
        mbrl = here[here["controller"] == "mbrl"].iloc[0]
        base = here[here["controller"] == "rule-based"].iloc[0]
        saving = 100 * (1 - mbrl["daily_avg_power_kw"] / base["daily_avg_power_kw"])
        rows.append([city, f"{mbrl['daily_avg_power_kw']:.2f}",
                     f"{base['daily_avg_power_kw']:.2f}", f"{saving:.1f} %",
                     f"{mbrl['tvr']:.4f}", f"{mbrl['decision_ms_mean']:.1f}",
                     f"{mbrl['learn_s'] / 60:.1f}", f"{mbrl['wall_s'] / 60:.1f}"])
        print(f"{city}: mbrl {rows[-1][1]} kW, rule-based {rows[-1][2]} kW ({rows[-1][3]} "
              f"saving), TVR {rows[-1][4]}; decisions {rows[-1][5]} ms on average, learning "
              f"{rows[-1][6]} min, rollout {rows[-1][7]} min", flush=True)
    print(f"sweep wall time {wall / 60:.1f} min on {args.workers} workers; "
          f"{100 * stolen:.1f} % of the CPU time stolen; load average at the end "
          f"{load1[0]:.2f}")
    if args.results:
        command = (f"python benchmarks/paper_year.py --cities {','.join(cities)} --workers "
                   f"{args.workers} --results")
        write_results(
            "paper_year_cities", order=73.5, section="Speed",
            title="The paper's year in four cities, on a dask LocalCluster", command=command,
            columns=["city", "mbrl, kW", "rule-based, kW", "saving", "TVR",
                     "decision, mean ms", "learning, min", "rollout, min"], rows=rows,
            description=(f"`mbrl` at the paper's sizes (1 torch thread per worker), "
                         f"{args.init_days} learning days then {args.days:g} scored days per "
                         f"city, and `rule-based` on the same days, through `toolkit.sweep` "
                         f"on a dask `LocalCluster` of {args.workers} single-threaded "
                         f"worker processes."),
            notes=(f"Wall time of the whole sweep: {wall / 60:.1f} min. Load average "
                   f"{load0[0]:.2f} at the start, {load1[0]:.2f} at the end; "
                   f"{100 * stolen:.1f} % of the CPU time was stolen by the hypervisor."))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
