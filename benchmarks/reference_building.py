"""The comparison on the official EnergyPlus example building, beside the embedded plant.

Parts (each writes CSV files to ``--out`` and prints its table; a part whose CSV exists is
skipped, so a stopped run resumes):

- ``replay``: the default ``datacenter-eplus`` building against the official file
  ``2ZoneDataCenterHVAC_wEconomizer`` (fetched by :mod:`plants.datacenter.reference`) under
  three action sequences (16 °C / 7 kg/s, 13.6 °C / 4 kg/s, a bounded random walk), 7 days
  from 1 January in every city: zone RMSE, total and HVAC power differences.
- ``crossvalidate``: :func:`toolkit.crossvalidate` of the classical controllers, 7 days
  from 1 January in every city.
- ``main``: ``rule-based`` (the building's own control), ``pid``, ``linear-mpc`` (the
  linearisation on the embedded plant, ARX identified online on EnergyPlus), ``linear-mpc``
  with an ARX model identified offline on a week of ``safe-exploration`` of the same plant,
  and ``mbrl`` after 65 learning days, scored on the next 28 days, on both plants, in SF and
  Chicago.

Usage::

    python benchmarks/reference_building.py --parts replay,crossvalidate
    python benchmarks/reference_building.py --parts main --jobs 2 --out results/reference
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse                                    # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path                           # noqa: E402

import numpy as np                                 # noqa: E402
import pandas as pd                                # noqa: E402

import plants                                      # noqa: E402
import toolkit                                     # noqa: E402
from controllers.mpc.models import ARXSource       # noqa: E402
from plants.datacenter.eplus import engine_version  # noqa: E402
from plants.datacenter.reference import check_sequences, load_official_example  # noqa: E402
from toolkit.reproduction import add_saving        # noqa: E402

CITIES = ("SF", "Golden", "Chicago", "Sterling")
PLANTS = ["datacenter", "datacenter-eplus"]
MAIN_CONTROLLERS = ("rule-based", "pid", "linear-mpc", "linear-mpc ARX-offline", "mbrl")
CLASSICAL = {"rule-based": "rule-based", "pid": "pid", "linear-mpc": "linear-mpc",
             "constant 16C/7kgs": ("constant", {"action": (16.0, 16.0, 7.0, 7.0)})}


def _play(env, actions) -> np.ndarray:
    env.reset(seed=0)
    out = np.array([env.step(a)[0] for a in actions])
    env.close()
    return out


def run_replay(out: Path, days: int = 7) -> pd.DataFrame:
    official = load_official_example(engine_version())
    rows = []
    for city in CITIES:
        for name, actions in check_sequences(days * 96).items():
            ours = _play(plants.make("datacenter-eplus", city=city, days=days), actions)
            ref = _play(plants.make("datacenter-eplus", city=city, days=days, model=official),
                        actions)
            rmse = np.sqrt(((ours[:, 1:3] - ref[:, 1:3]) ** 2).mean(axis=0))
            rows.append({"city": city, "sequence": name,
                         "rmse_T_west": rmse[0], "rmse_T_east": rmse[1],
                         "total_pct": 100 * ((ours[:, 3] + ours[:, 4]).mean()
                                             / (ref[:, 3] + ref[:, 4]).mean() - 1),
                         "hvac_pct": 100 * (ours[:, 4].mean() / ref[:, 4].mean() - 1),
                         "official_total_kw": (ref[:, 3] + ref[:, 4]).mean() / 1e3})
    return pd.DataFrame(rows)


def run_crossvalidate(out: Path, executor, days: int = 7) -> pd.DataFrame:
    cv = toolkit.crossvalidate(CLASSICAL, [toolkit.Scenario(city=c, days=days) for c in CITIES],
                               PLANTS, executor=executor)
    cv.table.to_csv(out / "crossvalidate_long.csv", index=False)
    for scenario in cv.table["scenario"].unique():
        cv.plot(scenario).savefig(out / f"crossvalidate_{scenario.split()[0]}.png", dpi=110)
    return cv.summary


def identification_week(plant, city: str) -> pd.DataFrame:
    """A week of ``safe-exploration`` on ``plant`` (days 30–36, inside the learning period,
    seed 1): the identification data of the offline ARX linear MPC."""
    scenario = toolkit.Scenario(city=city, start_day=30, days=7, seed=1)
    return toolkit.rollout(plant, "safe-exploration", scenario).trajectory


def run_main(out: Path, executor, plants_=PLANTS, names=MAIN_CONTROLLERS,
             cities=("SF", "Chicago"), train_days: int = 65, days: int = 28,
             mbrl_options=None) -> pd.DataFrame:
    from toolkit.reproduction import get_size
    mbrl = dict(get_size("medium").mbrl, init_steps=train_days * 96, **(mbrl_options or {}))
    tables = []
    for plant in plants_:
        for city in cities:
            ctrls = {"rule-based": "rule-based", "pid": "pid", "linear-mpc": "linear-mpc",
                     "mbrl": ("mbrl", mbrl), "mbrl-dagger": ("mbrl-dagger", mbrl)}
            if "linear-mpc ARX-offline" in names:
                ctrls["linear-mpc ARX-offline"] = ("linear-mpc", {"model_source": ARXSource(
                    data=identification_week(plant, city))})
            ctrls = {name: ctrls[name] for name in names}
            scenario = toolkit.Scenario(city=city, days=days, train_days=train_days)
            results = toolkit.compare(plant, ctrls, [scenario], executor=executor)
            results.save(out / f"main-{plant}-{city}")
            tables.append(add_saving(results.table))
    table = pd.concat(tables, ignore_index=True)
    cols = ["plant", "scenario", "controller", "daily_avg_power_kw", "hvac_energy_kwh", "tvr",
            "saving_vs_rule_based_pct", "decision_ms_mean", "learn_s",
            "learn_envelope_violation", "learn_peak_temp"]
    return table[[c for c in cols if c in table]]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", default="replay,crossvalidate,main")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default="results/reference-building")
    parser.add_argument("--plants", default=",".join(PLANTS),
                        help="plants of the main comparison (comma-separated)")
    parser.add_argument("--controllers", default=",".join(MAIN_CONTROLLERS),
                        help="controllers of the main comparison (comma-separated; also "
                             "mbrl-dagger)")
    parser.add_argument("--cities", default="SF,Chicago",
                        help="cities of the main comparison (comma-separated)")
    parser.add_argument("--band-margin", type=float, default=None,
                        help="mbrl's band_margin, °C (default: the controller's)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    unknown = sorted(set(parts) - {"replay", "crossvalidate", "main"})
    if unknown:
        parser.error(f"unknown part(s) {unknown}; choose from replay, crossvalidate, main")
    executor = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    print(f"EnergyPlus {engine_version()}", flush=True)
    for part in parts:
        path = out / f"{part}.csv"
        if path.exists():
            print(f"{part}: {path} exists, skipped (delete it to recompute)")
            continue
        table = (run_replay(out) if part == "replay" else
                 run_crossvalidate(out, executor) if part == "crossvalidate" else
                 run_main(out, executor, args.plants.split(","),
                          args.controllers.split(","), args.cities.split(","),
                          mbrl_options=None if args.band_margin is None
                          else {"band_margin": args.band_margin}))
        table.to_csv(path, index=False)
        with pd.option_context("display.width", 200, "display.max_columns", 40):
            print(f"\n{part}:\n{table.round(3).to_string(index=False)}", flush=True)
    if executor is not None:
        executor.shutdown()


if __name__ == "__main__":
    main()
