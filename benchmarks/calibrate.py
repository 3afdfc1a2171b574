"""Calibrate the embedded data-center model against the official EnergyPlus building and report
the replay acceptance per city.

Reruns the whole procedure of :mod:`toolkit.calibration`:

1. reference data: every action sequence of :data:`toolkit.calibration.SEQUENCES` (the
   building's own control, ``pid``, constants at 16 °C / 7 kg/s and 13.6 °C / 4 kg/s, a
   bounded random walk in 13.5–16 °C and 4–7 kg/s) on ``datacenter-eplus`` (the official
   example ``2ZoneDataCenterHVAC_wEconomizer``), ``--days`` days from each ``--starts`` day
   in each of the paper's four cities;
2. least-squares fit of the uncertain physical parameters on the ``--fit-cities`` runs (the
   building's own control replayed as it applied), then of the building-control law's
   parameters on those cities' own-control runs;
3. replay of every run on the embedded plant (same actions, same disturbances): per city a
   table of total and HVAC power error (%), zone RMSE (°C) and the gap between the two
   plants' savings against the building's own control (points), against the targets of
   2 %, 10 %, 0.5 °C and 2 points;
4. with ``--write``, the fitted parameters become the embedded plant's defaults
   (``plants/data/datacenter_calibration.json``, with this provenance).

Usage::

    python benchmarks/calibrate.py                       # fit + replay tables
    python benchmarks/calibrate.py --write               # ... and store the new defaults
    python benchmarks/calibrate.py --starts 0 180 --cache /tmp/dc_cal   # winter and summer
"""
from __future__ import annotations

import argparse
import datetime
import pickle
import time
from pathlib import Path

import pandas as pd
from tqdm import tqdm

import toolkit
from plants.datacenter import CALIBRATION_FILE
from plants.datacenter.eplus import engine_version
from toolkit import calibration as cal

CITIES = ("SF", "Golden", "Chicago", "Sterling")
REFERENCE = ("datacenter-eplus: the official EnergyPlus example "
             "2ZoneDataCenterHVAC_wEconomizer (plants/datacenter/building.py)")


def reference_runs(cities, starts, days: int, seed: int, cache: Path | None):
    """Every sequence on EnergyPlus for each city and start day (cached when asked)."""
    out = []
    jobs = [(c, s, q) for s in starts for c in cities for q in cal.SEQUENCES]
    for city, start, sequence in tqdm(jobs, desc="EnergyPlus runs", leave=False):
        path = cache and cache / f"{city}_{start}_{sequence}_{days}d_s{seed}.pkl"
        if path and path.exists():
            out.append(pickle.loads(path.read_bytes()))
            continue
        scenario = toolkit.Scenario(city=city, start_day=start, days=days, seed=seed)
        data = cal.collect("datacenter-eplus", scenario, sequence=sequence)
        if path:
            path.write_bytes(pickle.dumps(data))
        out.append(data)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=7, help="days per run (default 7)")
    parser.add_argument("--starts", type=int, nargs="+", default=[0],
                        help="start days of the runs (default 0; e.g. 0 180)")
    parser.add_argument("--fit-cities", nargs="+", default=["SF", "Chicago"], choices=CITIES,
                        help="cities whose runs the fit uses (default SF Chicago)")
    parser.add_argument("--seed", type=int, default=1, help="seed of loading and walk")
    parser.add_argument("--max-nfev", type=int, default=40, help="least-squares evaluations")
    parser.add_argument("--cache", type=Path, help="folder to keep the EnergyPlus runs in")
    parser.add_argument("--write", action="store_true",
                        help=f"store the fit as the embedded plant's defaults ({CALIBRATION_FILE})")
    args = parser.parse_args(argv)
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)
    if args.cache:
        args.cache.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    runs = reference_runs(CITIES, args.starts, args.days, args.seed, args.cache)
    t_data = time.perf_counter() - t0
    fit_runs = [d for d in runs if d.scenario.city in args.fit_cities]

    t0 = time.perf_counter()
    physics, physics_m, physics_bound = cal.fit(fit_runs, max_nfev=args.max_nfev)
    fitted, control_m, control_bound = cal.fit(
        [d for d in fit_runs if d.building_control], base=physics,
        parameters=cal.CONTROL_FIT_PARAMETERS, max_nfev=args.max_nfev, control_law=True,
        derivative_free=True)
    t_fit = time.perf_counter() - t0
    multipliers = {**physics_m, **control_m}
    on_bound = physics_bound + control_bound

    print(f"EnergyPlus data: {t_data:.0f} s; fit: {t_fit:.0f} s\n")
    print("fitted multipliers of the nominal parameters:")
    for key, value in multipliers.items():
        flag = "   <- on a bound of the fit" if key in on_bound else ""
        print(f"  {key:<32} x {value:.3f}{flag}")
    table = cal.replay_table(fitted, runs)
    targets = ", ".join(f"{k} {v:g}" for k, v in cal.REPLAY_TARGETS.items())
    for city in CITIES:
        role = "fit" if city in args.fit_cities else "validation"
        print(f"\n{city} ({role}); targets: |{targets}|")
        print(table[table["city"] == city].drop(columns="city").round(2).to_string(index=False))
    print(f"\nrows meeting every target: {int(table['meets'].sum())} of {len(table)}")
    if args.write:
        provenance = {
            "date": datetime.date.today().isoformat(),
            "command": "python benchmarks/calibrate.py --write "
                       f"--days {args.days} --starts {' '.join(map(str, args.starts))}",
            "reference": REFERENCE,
            "engine": engine_version(),
            "fit_data": f"sequences {', '.join(cal.SEQUENCES)}; {args.days} days from days "
                        f"{', '.join(map(str, args.starts))}; seed {args.seed}; cities "
                        f"{', '.join(args.fit_cities)}",
            "validation_cities": list(CITIES),
            "multipliers_of_nominal": multipliers,
            "on_bound": on_bound,
            "replay": table.round(4).to_dict(orient="records"),
        }
        path = cal.save_calibration(fitted, Path(CALIBRATION_FILE), provenance)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
