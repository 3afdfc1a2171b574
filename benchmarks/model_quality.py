"""The paper's H-step deviation table of the LSTM-attention dynamics model, at full size.

Per city: ``--train-days`` days of random safe actions from ``--train-start`` (paper: 65
days), a held-out test run of ``--test-days`` days right after it (or from ``--test-start``),
one model per window length trained for ``--epochs`` epochs, scored by the mean open-loop
``--horizon``-step deviation (%) from every ``--stride``-th start of the test run
(:func:`toolkit.model_quality.deviation_table`). Prints the table, a per-component
breakdown with ``--details``, the wall time, and PASS/FAIL against the target: mean
deviation below 20 % at W = 20 in every city (issue 5; the paper reports below 20 %).

Examples
--------
python benchmarks/model_quality.py                       # full: 4 cities x W 5/10/15/20
python benchmarks/model_quality.py --cities SF Chicago --epochs 10
python benchmarks/model_quality.py --cities SF --windows 20 --details
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

TARGET_PCT = 20.0
TARGET_WINDOW = 20


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", default="datacenter")
    parser.add_argument("--cities", nargs="+", default=["SF", "Golden", "Chicago", "Sterling"])
    parser.add_argument("--windows", nargs="+", type=int, default=[5, 10, 15, 20])
    parser.add_argument("--horizon", type=int, default=96, help="steps (96 = one day)")
    parser.add_argument("--train-days", type=int, default=65)
    parser.add_argument("--test-days", type=int, default=7)
    parser.add_argument("--train-start", type=int, default=0, help="day of the year")
    parser.add_argument("--test-start", type=int, default=None,
                        help="day of the year (default: right after the training days)")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--hidden", type=int, default=32)
    parser.add_argument("--batch", type=int, default=128, help="training mini-batch")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stride", type=int, default=1, help="steps between scored starts")
    parser.add_argument("--data", default="random",
                        help="'random' (safe random actions) or a controller name")
    parser.add_argument("--norm", default="mean", choices=["mean", "l2", "max"])
    parser.add_argument("--rel-floor", type=float, default=0.1)
    parser.add_argument("--floor", type=float, nargs="+", default=None,
                        help="absolute floor of each observation's denominator (plant units)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--details", action="store_true", help="per-component breakdown")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--readout", default="attention+last",
                        choices=["attention+last", "attention"],
                        help="the model's readout (attention: the paper's)")
    args = parser.parse_args(argv)

    import pandas as pd

    from toolkit.model_quality import deviation_table
    from toolkit.threads import torch_threads

    t0 = time.perf_counter()
    with torch_threads(args.threads):
        table, details = deviation_table(
            args.plant, windows=tuple(args.windows), cities=tuple(args.cities),
            horizon=args.horizon, train_days=args.train_days, test_days=args.test_days,
            epochs=args.epochs, hidden=args.hidden, seed=args.seed, data=args.data,
            batch=args.batch, lr=args.lr,
            train_start=args.train_start, test_start=args.test_start, stride=args.stride,
            rel_floor=args.rel_floor, floor=args.floor, norm=args.norm, device=args.device,
            progress=not args.no_progress, details=True, readout=args.readout)
    wall = time.perf_counter() - t0

    print(f"\nmean {args.horizon}-step deviation d_H (%), plant {args.plant}, "
          f"{args.train_days} training days, {args.test_days} test days, {args.epochs} epochs, "
          f"hidden {args.hidden}, batch {args.batch}, lr {args.lr:g}, norm {args.norm}, "
          f"rel_floor {args.rel_floor}, floor {args.floor}, readout {args.readout}")
    with pd.option_context("display.float_format", "{:.2f}".format, "display.width", 160):
        print(table.to_string())
        if args.details:
            cols = ["window", "city", "d_H_mean", "d_H_median", "d_H_std", "starts",
                    "train_windows", "val_loss", "train_s"]
            cols += [c for c in details.columns if c.startswith("err_")]
            print("\nper (window, city); err_*: mean relative error of each observation (%)")
            print(details[cols].to_string(index=False))
    print(f"\nwall time {wall:.1f} s ({len(details)} models, "
          f"{details['train_s'].sum():.1f} s training)")
    if TARGET_WINDOW in table.index:
        worst = float(table.loc[TARGET_WINDOW].max())
        verdict = "PASS" if worst < TARGET_PCT else "FAIL"
        print(f"{verdict}: worst city at W = {TARGET_WINDOW}: {worst:.2f} % "
              f"(target < {TARGET_PCT:g} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
