"""The main job, ``toolkit compare`` with its defaults, measured into a results file.

Runs exactly what ``toolkit compare`` runs with no options (the data center, San Francisco,
1–7 January, seed 0, the default controllers, every rollout in its own process), prints the
KPI table, and with ``--results`` writes ``benchmarks/results/main_job.json`` for
``benchmarks/render_readme.py``: the KPIs of the README's table, the wall and CPU time, the
machine's load and the code's commit.

Usage::

    python benchmarks/main_job.py                # print only
    python benchmarks/main_job.py --results      # and write the results file
    python benchmarks/render_readme.py           # then render benchmarks/README.md
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from render_readme import RESULTS_DIR, write_results  # noqa: E402

import toolkit  # noqa: E402
from toolkit import cli  # noqa: E402

COLUMNS = ("controller", "daily_avg_power_kw", "saving vs rule-based", "tvr", "hvac_energy_kwh",
           "comfort_violation_kh", "pue", "ite_air_deficit", "decision_ms_mean",
           "regret_vs_oracle %")
FORMATS = {"daily_avg_power_kw": ".1f", "tvr": ".3f", "hvac_energy_kwh": ".0f",
           "comfort_violation_kh": ".2f", "pue": ".3f", "ite_air_deficit": ".2f",
           "decision_ms_mean": ".2f", "regret_vs_oracle %": ".1f"}
LABELS = {"rule-based": "rule-based (the building's own control)",
          "nonlinear-mpc": "nonlinear-mpc (oracle)"}

DESCRIPTION = ("The data center, San Francisco, 1–7 January, seed 0, every default controller, "
               "as `toolkit compare` runs it with no options:")
NOTES = """\
All under the EnergyPlus example's server curve with the servers' air shortfall ignored (the
paper's assumptions; `ite_air_deficit` is the share of steps in which a zone's servers get
less air than they demand; the building's own control starves its East servers in every
step). Under a server curve from measurements the savings vanish: see [What the comparison
rests on](#what-the-comparison-rests-on).

The violated steps of every controller but the building's own are the first ones: the plant
starts from the equilibrium of the nominal action, above the band, and no controller leaves
it faster than the rate limits allow. The building's own control holds its thermostat
(23 °C) on the room air, which in the East room is the servers' warm exhaust (approach
temperatures; see [the reference building](../docs/guide.md#the-reference-building)): it
runs that room out of the band in every step. What separates the other controllers is
energy: IT power rises with the inlet air temperature (the EnergyPlus example's curves), so
the economic MPCs run colder supply air at lower flow and save more than the tracking
controllers (PID, LQR), which hold 23.5 °C. `decision_ms_mean` depends on the machine's load
(see the provenance line)."""


def run(progress: bool = False):
    """The default comparison of the ``toolkit compare`` command; (Results, wall s, CPU s)."""
    args = cli.build_parser().parse_args(["compare"])
    scenarios = cli._scenarios(args)
    names = cli._default_controllers(args.plant)
    before, t0 = os.times(), time.perf_counter()
    results = toolkit.compare(args.plant, names, scenarios, jobs=args.jobs,
                              progress=progress, raise_on_error=True)
    wall, after = time.perf_counter() - t0, os.times()
    cpu = sum(after[i] - before[i] for i in range(4))     # this process and its children
    return results, wall, cpu


def rows_of(table) -> list[list]:
    base = float(table.loc[table["controller"] == "rule-based", "daily_avg_power_kw"].iloc[0])
    rows = []
    for _, r in table.iterrows():
        saving = 100.0 * (1.0 - r["daily_avg_power_kw"] / base)
        rows.append([LABELS.get(r["controller"], r["controller"]), r["daily_avg_power_kw"],
                     "0" if r["controller"] == "rule-based" else f"{saving:.1f} %", r["tvr"],
                     r["hvac_energy_kwh"], r["comfort_violation_kh"], r["pue"],
                     r["ite_air_deficit"], r["decision_ms_mean"], r["regret_vs_oracle"]])
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", nargs="?", const=str(RESULTS_DIR / "main_job.json"),
                        default=None, metavar="PATH",
                        help="write the results file (default path: "
                             "benchmarks/results/main_job.json)")
    args = parser.parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc)
    results, wall, cpu = run()
    table = results.table
    rows = rows_of(table)
    print(table[[c for c in table.columns if c in set(COLUMNS) | {"regret_vs_oracle"}]]
          .to_string(index=False))
    print(f"wall {wall:.1f} s, CPU {cpu:.1f} s (this process and its children)")
    if args.results:
        write_results("main_job", order=10, section="Classical control",
                      title="The main job on the embedded data center",
                      command="toolkit compare", columns=COLUMNS, rows=rows, formats=FORMATS,
                      description=DESCRIPTION + f" {wall:.0f} s wall, {cpu:.0f} s CPU.",
                      notes=NOTES, path=args.results, started=started,
                      source="written by `python benchmarks/main_job.py --results`, which runs "
                             "`toolkit compare`'s default comparison")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
