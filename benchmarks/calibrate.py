"""Calibrate the embedded data-center model against EnergyPlus and report the fit.

Reruns the whole procedure of :mod:`toolkit.calibration`:

1. fit data: random safe actions (the paper's exploration) on ``datacenter-eplus`` for
   ``--fit-days`` days in winter (1 January) and summer (day 180) in each of the paper's
   four cities;
2. least-squares fit of the uncertain parameters of the embedded ``datacenter`` plant;
3. validation on a year of new random safe actions per city (other seed): daily-average-power
   error and zone-temperature RMSE, against the targets of 5 % and 1 °C;
4. with ``--write``, the fitted parameters become the embedded plant's defaults
   (``plants/data/datacenter_calibration.json``, with this provenance).

Usage::

    python benchmarks/calibrate.py                       # fit + year-long validation, report
    python benchmarks/calibrate.py --write               # ... and store the new defaults
    python benchmarks/calibrate.py --fit-days 7 --validate-days 30     # a quicker look
"""
from __future__ import annotations

import argparse
import datetime
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

import plants
import toolkit
from plants.datacenter import CALIBRATION_FILE, DataCenterParams
from toolkit import calibration as cal

CITIES = ("SF", "Golden", "Chicago", "Sterling")


def datasets(days: int, starts, seed: int, what: str):
    spec = plants.plant_class("datacenter").plant_spec
    out = []
    jobs = [(c, s) for c in CITIES for s in starts]
    for city, start in tqdm(jobs, desc=f"EnergyPlus {what}", leave=False):
        scenario = toolkit.Scenario(city=city, start_day=start, days=days, seed=seed)
        actions = cal.random_safe_actions(spec, days * 96, np.random.default_rng(seed))
        out.append(cal.collect("datacenter-eplus", scenario, actions))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fit-days", type=int, default=14, help="days per fit window")
    parser.add_argument("--validate-days", type=int, default=365,
                        help="days of validation per city (default: a year)")
    parser.add_argument("--max-nfev", type=int, default=60, help="least-squares evaluations")
    parser.add_argument("--write", action="store_true",
                        help=f"store the fit as the embedded plant's defaults ({CALIBRATION_FILE})")
    args = parser.parse_args(argv)
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)

    t0 = time.perf_counter()
    fit_data = datasets(args.fit_days, (0, 180), seed=1, what="fit data")
    validation = datasets(args.validate_days, (0,), seed=2, what="validation")
    t_data = time.perf_counter() - t0

    nominal = DataCenterParams()
    t0 = time.perf_counter()
    fitted, multipliers = cal.fit(fit_data, base=nominal, max_nfev=args.max_nfev)
    t_fit = time.perf_counter() - t0

    print(f"EnergyPlus data: {t_data:.0f} s; fit: {t_fit:.0f} s\n")
    print("fitted multipliers of the nominal parameters:")
    for key, value in multipliers.items():
        print(f"  {key:<32} x {value:.3f}")
    for label, params in (("nominal parameters", nominal), ("fitted parameters", fitted)):
        print(f"\nvalidation ({args.validate_days} days of new random safe actions), {label}:")
        report = cal.fit_report(params, validation)
        print(report.round(3).to_string(index=False))
    ok = bool(report["meets_target"].all())
    print(f"\ntarget (|power error| <= 5 %, zone RMSE <= 1 °C in every city): "
          f"{'PASS' if ok else 'FAIL'}")
    if args.write:
        provenance = {
            "date": datetime.date.today().isoformat(),
            "command": "python benchmarks/calibrate.py --write",
            "reference": "datacenter-eplus (EnergyPlus 25.2, plants/datacenter/simplified_building.py)",
            "fit_data": f"random safe actions, {args.fit_days} days from days 0 and 180, "
                        f"seed 1, cities {', '.join(CITIES)}",
            "multipliers_of_nominal": multipliers,
            "validation": report.round(4).to_dict(orient="records"),
        }
        path = cal.save_calibration(fitted, Path(CALIBRATION_FILE), provenance)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
