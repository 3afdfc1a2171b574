"""What dask's ``MALLOC_TRIM_THRESHOLD_=65536`` costs a learner, and what ``memory_kept`` gives back.

dask's nanny starts its workers with that variable (:mod:`toolkit.allocator`). This script
times the two things ``mbrl`` spends its time on, at the paper's sizes and on one thread,
in fresh processes started three ways, in turns round after round so that a change in the
machine's load hits all three alike:

- ``no variable``: as a plain Python process starts;
- ``dask's variable``: ``MALLOC_TRIM_THRESHOLD_=65536``, the allocator left as it is;
- ``dask's variable, memory_kept``: the same, the work inside
  :func:`toolkit.allocator.memory_kept` (what :func:`toolkit.rollout` does);
- ``no variable, memory_kept's thresholds``: a plain process with the thresholds that
  ``memory_kept`` sets (the control: what the fixed thresholds cost by themselves).

Each process times ``--decisions`` planning decisions (K = 8192, H = 5, W = 20, hidden 32,
a random model: the cost does not depend on the weights) and one training epoch on a full
120-day FIFO (9 240 training windows, batch 128), and reports wall, user and system time and
minor page faults from ``getrusage``. Printed: the medians over the rounds, and each
configuration's ratio to ``no variable`` (medians of the same run).

Usage::

    python benchmarks/worker_allocator.py
    python benchmarks/worker_allocator.py --rounds 5 --results   # and results/worker_allocator.json
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import write_results  # noqa: E402

DASK_TRIM = "65536"
CONFIGS = {"no variable": (None, False),
           "dask's variable": (DASK_TRIM, False),
           "dask's variable, memory_kept": (DASK_TRIM, True),
           "no variable, memory_kept's thresholds": (None, True)}

_CHILD = r'''
import json, resource, sys, time
sys.path.insert(0, {bench!r})
import numpy as np, torch
from argparse import Namespace
from shooting_speed import _problem
from controllers.neural import ShootingMPC
from controllers.neural.dynamics import DynamicsModel, WindowDataset, train
from toolkit.allocator import memory_kept

torch.set_num_threads(1)
spec, model, (hs, ha, s, p) = _problem(Namespace(candidates=8192, horizon=5, window=20,
                                                 hidden=32))
mpc = ShootingMPC(model, spec, horizon=5, candidates=8192, threads=None, seed=0)
rng = np.random.default_rng(0)
data = WindowDataset([(rng.normal(size=(97, 9)), rng.normal(size=(96, 4)))
                      for _ in range(120)], window=20, segment_steps=96)
torch.manual_seed(0)
net = DynamicsModel(9, 4, hidden=32, device="cpu")


def usage(fn):
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    fn()
    r1, t1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    return dict(wall=t1 - t0, user=r1.ru_utime - r0.ru_utime, sys=r1.ru_stime - r0.ru_stime,
                faults=r1.ru_minflt - r0.ru_minflt)


def work():
    for _ in range(3):
        mpc.plan(hs, ha, s, p)                    # warm: numba's cache, torch's pools
    train(net, data, epochs=1)
    n = {decisions}
    plan = usage(lambda: [mpc.plan(hs, ha, s, p) for _ in range(n)])
    epoch = usage(lambda: train(net, data, epochs=1))
    return dict(plan={{k: v / n for k, v in plan.items()}}, epoch=epoch)


if {kept}:
    with memory_kept({{"MALLOC_TRIM_THRESHOLD_": {trim!r}}}) as changed:
        assert changed, "memory_kept changed nothing"
        out = work()
else:
    out = work()
print(json.dumps(out))
'''


def run_once(trim: str | None, kept: bool, decisions: int) -> dict:
    """One fresh process of one configuration; its figures."""
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    if trim is not None:
        env["MALLOC_TRIM_THRESHOLD_"] = trim
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    code = _CHILD.format(bench=str(Path(__file__).resolve().parent), decisions=decisions,
                         kept=kept, trim=DASK_TRIM)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the measuring process failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--decisions", type=int, default=20)
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/worker_allocator.json")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()[0]
    print(f"{args.rounds} rounds of {len(CONFIGS)} processes, {args.decisions} decisions and "
          f"one epoch each; load average {load0:.2f}", flush=True)
    runs = {name: [] for name in CONFIGS}
    for r in range(args.rounds):
        for name, (trim, kept) in CONFIGS.items():
            runs[name].append(run_once(trim, kept, args.decisions))
        print(f"round {r + 1} done", flush=True)
    med = {name: {part: {k: float(np.median([run[part][k] for run in v]))
                         for k in ("wall", "user", "sys", "faults")}
                  for part in ("plan", "epoch")}
           for name, v in runs.items()}
    base = med["no variable"]
    rows = []
    for name, m in med.items():
        rows.append([name,
                     f"{1e3 * m['plan']['wall']:.1f} ({m['plan']['wall'] / base['plan']['wall']:.2f}×)",
                     f"{1e3 * m['plan']['sys']:.1f}", f"{m['plan']['faults']:.0f}",
                     f"{m['epoch']['wall']:.2f} ({m['epoch']['wall'] / base['epoch']['wall']:.2f}×)",
                     f"{m['epoch']['sys']:.2f}", f"{m['epoch']['faults']:.0f}"])
    columns = ["process", "decision, ms (ratio)", "its system time, ms", "its page faults",
               "training epoch, s (ratio)", "its system time, s", "its page faults"]
    width = max(len(r[0]) for r in rows)
    print("  ".join([columns[0].ljust(width)] + columns[1:]))
    for row in rows:
        print("  ".join([row[0].ljust(width)] + row[1:]))
    load1 = os.getloadavg()[0]
    print(f"load average at the end {load1:.2f}")
    if args.results:
        write_results(
            "worker_allocator", order=74, section="Speed",
            title="A learner on a dask worker: the allocator",
            command=f"python benchmarks/worker_allocator.py --rounds {args.rounds} --results",
            columns=columns, rows=rows,
            description=(f"`mbrl`'s two costs at the paper's sizes on one thread (a planning "
                         f"decision, K = 8192; a training epoch on a full 120-day FIFO), in "
                         f"fresh processes started as dask starts its workers or not; medians "
                         f"of {args.rounds} rounds, ratios to the plain process of the same run."),
            notes=("dask's nanny sets `MALLOC_TRIM_THRESHOLD_=65536` in every worker; "
                   "`toolkit.rollout` runs inside `toolkit.allocator.memory_kept`, which "
                   "raises glibc's trim and mmap thresholds for the rollout and restores the "
                   f"environment's after it. Load average {load0:.2f} at the start, "
                   f"{load1:.2f} at the end."))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
