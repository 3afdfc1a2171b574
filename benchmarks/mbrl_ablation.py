"""What makes ``mbrl`` work: readout, initial data, sampler, ensemble and objective (issue 5).

Every variant is ``mbrl`` at the paper's size (K = 8192, H = 5, W = 20, hidden 32, M = 30,
T = 7) with one or two options changed, on the same scenario: 65 learning days, then
``--days`` scored days (San Francisco by default), beside ``rule-based`` and ``pid``:

- ``mbrl``: the toolkit's defaults (readout ``attention+last``, 65 days of
  ``safe-exploration``, uniform shooting, the paper's reward);
- ``paper readout``: the paper's attention-only readout;
- ``pid data``: initial data from PID, as the paper's text describes;
- ``random data``: the paper's random walk in the action space (the default before
  ``safe-exploration``; it leaves the allowable envelope in most steps);
- ``paper (pid data + paper readout)``: both;
- ``cem``: the cross-entropy method instead of uniform shooting (3 rounds, same K);
- ``ensemble``: three models, the worst member's return and violation;
- ``economic``: no comfort bonus (energy against the band, like the linear MPC and the
  oracle), 0.5 K band margin.

Usage::

    python benchmarks/mbrl_ablation.py                       # 14 scored days, SF
    python benchmarks/mbrl_ablation.py --days 28 --city Chicago --jobs 2
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse                                       # noqa: E402
import time                                           # noqa: E402
from concurrent.futures import ProcessPoolExecutor    # noqa: E402

import toolkit                                        # noqa: E402
from toolkit.reproduction import add_saving           # noqa: E402

VARIANTS = {
    "mbrl": {},
    "paper readout": {"readout": "attention"},
    "pid data": {"default": "pid"},
    "random data": {"default": "random"},
    "paper (pid data + paper readout)": {"default": "pid", "readout": "attention"},
    "cem": {"sampler": "cem"},
    "ensemble": {"ensemble": 3, "pessimism": "worst"},
    "economic": {"comfort_bonus": 0.0, "band_margin": 0.5},
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--city", default="SF")
    parser.add_argument("--days", type=int, default=14, help="scored days")
    parser.add_argument("--init-days", type=int, default=65)
    parser.add_argument("--candidates", type=int, default=8192)
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help="comma-separated subset of the variants")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default=None, help="folder for the Results (optional)")
    args = parser.parse_args(argv)
    chosen = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(chosen) - set(VARIANTS))
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    base = dict(init_steps=args.init_days * 96, candidates=args.candidates, threads=1)
    ctrls = {"rule-based": "rule-based", "pid": "pid"}
    ctrls.update({name: ("mbrl", dict(base, **VARIANTS[name])) for name in chosen})
    scenario = toolkit.Scenario(city=args.city, days=args.days, train_days=args.init_days)
    print(f"mbrl ablation: {scenario.name}, K={args.candidates}, load average "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    t0 = time.perf_counter()
    executor = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    try:
        results = toolkit.compare("datacenter", ctrls, scenario, executor=executor)
    finally:
        if executor is not None:
            executor.shutdown()
    table = add_saving(results.table)
    cols = ["controller", "daily_avg_power_kw", "saving_vs_rule_based_pct", "tvr",
            "comfort_violation_kh", "mean_reward", "decision_ms_mean", "wall_s"]
    print(table[cols].round(3).to_string(index=False))
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    if args.out:
        results.save(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
