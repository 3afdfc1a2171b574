"""How a sweep scales with local worker processes: rollouts per minute and memory per worker.

Runs the same grid (``rule-based`` and ``pid`` on the data center, San Francisco, one rollout
per seed) with :func:`toolkit.sweep` into a fresh store each time, in this process and on
``ProcessPoolExecutor``s of each worker count, the configurations interleaved in every repeat
so that a change in the machine's load hits them alike. Timed end to end: checking the grid,
running every rollout, writing each to the store and reading the results back. The pool is
started and warmed before the clock starts.

Reports, per configuration: the median wall time, rollouts per minute, the speed-up over one
worker (medians of the same run), and the peak resident memory (``ru_maxrss``) of every
worker process and of this process. As a control it also times a pure-Python busy loop on the
largest pool, once alone and once per worker at the same time: the ratio is the parallelism the
machine actually gave this run (on a machine shared with other jobs it can be far below the
number of cores), the ceiling for the sweep's speed-up.

    python benchmarks/sweep_scale.py                       # 12 rollouts of 30 days, 3 repeats
    python benchmarks/sweep_scale.py --rollouts 8 --days 1 --repeats 2     # a quick look
    python benchmarks/sweep_scale.py --repeats 3 --results   # and benchmarks/results/sweep_scale.json
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import resource
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import toolkit  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import RESULTS_DIR, write_results  # noqa: E402


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports ru_maxrss in KiB)."""
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / 2**20


def _probe(hold_s: float) -> tuple[int, float]:
    time.sleep(hold_s)          # long enough that every worker takes one of the probes
    return os.getpid(), peak_rss_mb()


def worker_peaks(pool: ProcessPoolExecutor, workers: int) -> dict[int, float]:
    """``{pid: peak RSS in MB}`` of the pool's worker processes."""
    peaks: dict[int, float] = {}
    for pid, rss in pool.map(_probe, [0.3] * (3 * workers)):
        peaks[pid] = max(rss, peaks.get(pid, 0.0))
    return peaks


def _burn(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def available_parallelism(pool: ProcessPoolExecutor, workers: int,
                          n: int = 5_000_000) -> float:
    """Throughput of ``workers`` busy loops at once over that of one loop alone."""
    start = time.perf_counter()
    list(pool.map(_burn, [n]))
    alone = time.perf_counter() - start
    start = time.perf_counter()
    list(pool.map(_burn, [n] * workers))
    return workers * alone / (time.perf_counter() - start)


def grid(rollouts: int, days: float) -> dict:
    if rollouts < 2 or rollouts % 2:
        raise SystemExit("--rollouts must be an even number >= 2 (two controllers per seed)")
    return {"controllers": ["rule-based", "pid"],
            "scenarios": [{"city": "SF", "days": days}],
            "seeds": list(range(rollouts // 2))}


def timed_sweep(the_grid: dict, executor) -> float:
    with tempfile.TemporaryDirectory() as store:
        start = time.perf_counter()
        results = toolkit.sweep(the_grid, store, executor=executor, progress=False)
        elapsed = time.perf_counter() - start
    if results.errors or len(results.table) != len(the_grid["seeds"]) * 2:
        raise RuntimeError(f"the sweep did not finish every rollout: {results.errors}")
    return elapsed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rollouts", type=int, default=12, help="rollouts per sweep (even)")
    parser.add_argument("--days", type=float, default=30.0, help="days per rollout")
    parser.add_argument("--repeats", type=int, default=3, help="timed sweeps per configuration")
    parser.add_argument("--workers", default="1,2",
                        help="comma-separated worker counts (default 1,2)")
    parser.add_argument("--results", nargs="?", const=str(RESULTS_DIR / "sweep_scale.json"),
                        default=None, metavar="PATH",
                        help="write the results file (default path: "
                             "benchmarks/results/sweep_scale.json)")
    args = parser.parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc)
    counts = [int(w) for w in args.workers.split(",") if w.strip()]
    if not counts or min(counts) < 1:
        raise SystemExit("--workers must list positive worker counts")
    the_grid = grid(args.rollouts, args.days)
    timed_sweep(the_grid, None)                 # warm caches: imports, weather, code version

    pools = {n: ProcessPoolExecutor(n) for n in counts}
    for n, pool in pools.items():
        worker_peaks(pool, n)                   # start every worker before timing
    times: dict[str, list[float]] = {"in-process": [], **{f"{n} worker(s)": [] for n in counts}}
    widest, ceilings = max(counts), []
    try:
        for _ in range(args.repeats):
            times["in-process"].append(timed_sweep(the_grid, None))
            for n, pool in pools.items():
                times[f"{n} worker(s)"].append(timed_sweep(the_grid, pool))
            ceilings.append(available_parallelism(pools[widest], widest))
        peaks = {n: worker_peaks(pool, n) for n, pool in pools.items()}
    finally:
        for pool in pools.values():
            pool.shutdown()

    print(f"sweep of {args.rollouts} rollouts (rule-based and pid, data center, SF, "
          f"{args.days:g} days each), {args.repeats} repeats, {os.cpu_count()} CPUs")
    base = statistics.median(times[f"{counts[0]} worker(s)"])
    print(f"{'configuration':<14} {'median s':>9} {'rollouts/min':>13} "
          f"{'speed-up vs ' + str(counts[0]):>15}  peak RSS per worker, MB")
    table = []
    for name, values in times.items():
        median = statistics.median(values)
        n = None if name == "in-process" else int(name.split()[0])
        memory = (f"{peak_rss_mb():.0f} (this process)" if n is None else
                  ", ".join(f"{rss:.0f}" for rss in sorted(peaks[n].values())))
        print(f"{name:<14} {median:9.2f} {args.rollouts / median * 60:13.0f} "
              f"{base / median:15.2f}  {memory}")
        table.append([name, median, args.rollouts / median * 60, base / median, memory])
    control = statistics.median(ceilings)
    print(f"control: {widest} CPU-bound busy loops at once ran "
          f"{control:.2f}x as fast as one alone (median; the parallelism "
          "this machine gave the run)")
    if args.results:
        command = (f"python benchmarks/sweep_scale.py --rollouts {args.rollouts} "
                   f"--days {args.days:g} --repeats {args.repeats} --workers {args.workers}")
        write_results(
            "sweep_scale", order=61, section="Sweeps and faults", title="Sweep scale",
            command=command,
            columns=("configuration", "median s", "rollouts/min",
                     f"speed-up vs {counts[0]} worker(s)", "peak RSS per worker, MB"),
            rows=table, formats={"median s": ".2f", "rollouts/min": ".0f",
                                 f"speed-up vs {counts[0]} worker(s)": ".2f"},
            description=f"{args.rollouts} rollouts of {args.days:g} days, `rule-based` and "
            "`pid`, end to end with the store (grid checks, rollouts, store writes, reading "
            f"the results back); medians of {args.repeats} repeats:",
            notes=f"The script's control, {widest} CPU-bound busy loops at once against one, "
            f"ran {control:.2f}× as fast: the parallelism the machine gave the run, the "
            "ceiling for the sweep's speed-up. Forked workers share the parent's pages, "
            "which `ru_maxrss` counts in full.", path=args.results, started=started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
