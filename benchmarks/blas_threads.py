"""Small linear algebra on one BLAS thread against BLAS's default, on a quiet and a busy machine.

The toolkit's numpy and scipy work is small (4×4 to a few hundred rows): LQR designs,
``expm``, Kalman updates, ARX fits, the linear MPC's data. OpenBLAS starts one thread per
core for it; on a machine whose cores are busy every such call then waits for a core.
:func:`toolkit.rollout` holds BLAS at one thread (:data:`toolkit.threads.ROLLOUT_BLAS_THREADS`).

For each condition, quiet and with ``--load`` busy-loop processes beside it, in the same
run, this script times:

- ``expm``: ``scipy.linalg.expm`` of a 4×4 matrix (what the LQR's exact discretisation and the
  observers call), median ms over ``--calls`` calls, BLAS's default threads against one;
- ``lqr`` and ``lqr+kalman``: the median ``decision_ms`` of a one-day rollout on the embedded
  data center, with the rollout's limit lifted (BLAS's default) against the limit (one
  thread);
- a control: a pure-Python loop (no BLAS), which shows how much the load slows the process
  itself.

Ratios are default / one thread in the same condition. Target (issue 15): LQR-family
decisions ≤ 2 ms median under load.

Usage::

    python benchmarks/blas_threads.py                 # load 2 (one busy loop per core)
    python benchmarks/blas_threads.py --load 3 --results
"""
from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import toolkit                      # noqa: E402
from toolkit.threads import blas_threads  # noqa: E402

TARGET_MS = 2.0
CONTROLLERS = ("lqr", "lqr+kalman")


def _busy(stop) -> None:
    while not stop.is_set():
        pass


def _expm_ms(calls: int) -> float:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 4)) * 0.1
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        scipy.linalg.expm(a)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _python_ms(calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        total = 0
        for i in range(20_000):
            total += i
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _decision_ms(controller: str, days: float, limit) -> float:
    # the module, not the function ``toolkit.rollout`` that its name is bound to
    rollout_module = importlib.import_module("toolkit.rollout")
    saved = rollout_module.ROLLOUT_BLAS_THREADS
    rollout_module.ROLLOUT_BLAS_THREADS = limit
    try:
        result = toolkit.rollout("datacenter", controller, toolkit.Scenario(city="SF", days=days))
    finally:
        rollout_module.ROLLOUT_BLAS_THREADS = saved
    return float(np.median(result.trajectory["decision_ms"]))


def measure(days: float, calls: int) -> dict:
    """One condition's figures: ``{what: (default BLAS ms, one thread ms)}``."""
    out = {"expm 4×4": (_expm_ms(calls), None), "python loop (control)": (_python_ms(calls), None)}
    with blas_threads(1):
        out["expm 4×4"] = (out["expm 4×4"][0], _expm_ms(calls))
    for name in CONTROLLERS:
        out[f"{name} decision"] = (_decision_ms(name, days, None), _decision_ms(name, days, 1))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--load", type=int, default=os.cpu_count() or 2,
                        help="busy-loop processes in the loaded condition (default: one per core)")
    parser.add_argument("--days", type=float, default=1.0, help="rollout length, days (1)")
    parser.add_argument("--calls", type=int, default=300, help="expm calls per median (300)")
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/blas_threads.json")
    args = parser.parse_args(argv)
    print(f"BLAS threads by default: {_default_threads()}; load average before: "
          f"{os.getloadavg()[0]:.2f}")
    conditions = {}
    t_start = time.perf_counter()
    conditions["quiet"] = measure(args.days, args.calls)
    stop = mp.Event()
    busy = [mp.Process(target=_busy, args=(stop,), daemon=True) for _ in range(args.load)]
    for p in busy:
        p.start()
    try:
        time.sleep(1.0)
        conditions[f"{args.load} busy loops"] = measure(args.days, args.calls)
        load = os.getloadavg()[0]
    finally:
        stop.set()
        for p in busy:
            p.join(5)
    rows = []
    print(f"\n{'condition':<16} {'what':<24} {'default ms':>11} {'1 thread ms':>12} {'ratio':>7}")
    for condition, figures in conditions.items():
        for what, (default, one) in figures.items():
            ratio = default / one if one else float("nan")
            one_text = f"{one:12.3f}" if one is not None else f"{'':>12}"
            print(f"{condition:<16} {what:<24} {default:11.3f} {one_text} {ratio:7.2f}")
            rows.append([condition, what, default, one if one is not None else "",
                         ratio if one else ""])
    loaded = conditions[f"{args.load} busy loops"]
    worst = max(loaded[f"{name} decision"][1] for name in CONTROLLERS)
    print(f"\nload average under load: {load:.2f}; slowest LQR-family median on one thread "
          f"under load: {worst:.2f} ms (target ≤ {TARGET_MS} ms): "
          f"{'met' if worst <= TARGET_MS else 'NOT met'}; {time.perf_counter() - t_start:.0f} s")
    if args.results:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from render_readme import write_results
        command = "python benchmarks/blas_threads.py --results" + (
            f" --load {args.load}" if args.load != (os.cpu_count() or 2) else "")
        path = write_results(
            "blas_threads", order=76, section="Speed", title="One BLAS thread for small "
            "linear algebra.", command=command,
            columns=["condition", "what", "default BLAS, ms", "one thread, ms", "ratio"],
            rows=rows, formats={"default BLAS, ms": ".3f", "one thread, ms": ".3f",
                                "ratio": ".2f"},
            description=("Median times with BLAS's default threads (one per core) against "
                         "one thread, quiet and beside busy-loop processes, in one run. "
                         "`toolkit.rollout` holds BLAS at one thread "
                         "(`toolkit.threads.ROLLOUT_BLAS_THREADS`). Decisions are the median "
                         "`decision_ms` of a one-day rollout on the embedded data center."),
            notes=(f"Busy loops: {args.load} (the 1-minute load average, which lags, read "
                   f"{load:.2f}). The pure-Python loop is the "
                   "control: it uses no BLAS, so its slowdown is the load's effect on the "
                   f"process itself. Target: LQR-family decisions ≤ {TARGET_MS} ms under load."))
        print(f"wrote {path}")
    return 0


def _default_threads() -> int:
    from threadpoolctl import threadpool_info
    counts = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    return max(counts) if counts else 1


if __name__ == "__main__":
    raise SystemExit(main())
