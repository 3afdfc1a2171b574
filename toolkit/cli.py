"""The ``toolkit`` command: run comparisons from the shell.

Examples
--------
``toolkit compare`` runs the default comparison (the data center, a week in San Francisco);
``toolkit compare --plant single-zone --days 1 --controllers pid,constant --out out/``;
``toolkit sweep --grid grid.yaml --store results/ --jobs 2`` runs a resumable sweep (see
:mod:`toolkit.sweep` for the grid file);
``toolkit list`` shows the plants, controllers and bundled cities.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys

import pandas as pd

__all__ = ["main", "build_parser", "DEFAULT_CONTROLLERS"]

#: Controllers of the default comparison (``toolkit compare`` with no ``--controllers``).
DEFAULT_CONTROLLERS = ("rule-based", "pid", "lqr", "lqr+kalman", "linear-mpc", "nonlinear-mpc")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="toolkit", description="HVAC control research toolkit: compare learned and "
        "model-based controllers on the same plants and weather.")
    sub = parser.add_subparsers(dest="command", required=True)

    cmp_ = sub.add_parser("compare", help="run controllers on scenarios and print KPIs",
                          description="Run every controller on the same scenarios of one "
                          "plant, print the KPI table, and write kpis.csv, "
                          "trajectories.csv.gz and comparison.png to --out.")
    cmp_.add_argument("--plant", default="datacenter",
                      help="plant name (see 'toolkit list'); default: datacenter")
    where = cmp_.add_mutually_exclusive_group()
    where.add_argument("--city", default=None,
                       help="bundled weather: SF, Golden, Chicago or Sterling, comma-separated "
                       "for several (default: SF for the data center, constant outdoor "
                       "conditions for the single zone)")
    where.add_argument("--weather", default=None, help="path to any EnergyPlus .epw file")
    cmp_.add_argument("--days", type=float, default=None,
                      help="scored days (default 7 on the data center, 0.25 on the single "
                      "zone, whose one-minute steps make a day of the default controllers "
                      "take minutes)")
    cmp_.add_argument("--start-day", type=int, default=0,
                      help="day of the year to start, 0 = 1 January (default 0)")
    cmp_.add_argument("--seeds", default="0", type=_seed_list,
                      help="comma-separated scenario seeds (default 0)")
    cmp_.add_argument("--controllers", default=None,
                      help="comma-separated controller names (default: "
                      f"{','.join(DEFAULT_CONTROLLERS)}, less those that need a plant model "
                      "on a plant without one, such as datacenter-eplus)")
    cmp_.add_argument("--ite-curve", default=None,
                      help="data center: the servers' power and air curve, 'example' (the "
                      "EnergyPlus example's, the default) or 'measured' (see "
                      "plants.datacenter.ite)")
    cmp_.add_argument("--repeat-weather", action="store_true",
                      help="data center: let an episode run past the end of the weather "
                      "file by repeating its typical year (multi-year studies)")
    cmp_.add_argument("--air-starvation", default=None,
                      help="embedded data center: 'ignore' (default, as EnergyPlus) or "
                      "'recirculate' (air the servers lack is zone air)")
    cmp_.add_argument("--jobs", type=int, default=1,
                      help="rollouts run at once, each in its own process, so one that "
                      "crashes fails alone (default 1)")
    cmp_.add_argument("--out", default="results",
                      help="output directory for CSV and plots (default: results/)")
    cmp_.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    swp = sub.add_parser("sweep", help="run a grid of rollouts into a resumable result store",
                         description="Run every rollout of a grid file (plants, controllers "
                         "and their option grids, scenarios, seeds; see toolkit.sweep) that the "
                         "store does not hold yet, writing each to the store as it finishes. "
                         "Re-running the same command after a crash runs only the missing "
                         "rollouts. Prints the KPI table of the whole grid.")
    swp.add_argument("--grid", required=True, help="YAML grid file")
    swp.add_argument("--store", default="results",
                     help="result store directory (default: results/)")
    run_on = swp.add_mutually_exclusive_group()
    run_on.add_argument("--jobs", type=int, default=1,
                        help="rollouts run at once on this machine, each in its own "
                        "process (default 1)")
    run_on.add_argument("--scheduler", default=None,
                        help="address of a dask scheduler to run on, e.g. tcp://10.0.0.5:8786 "
                        "(needs the dask extra)")
    swp.add_argument("--out", default=None,
                     help="also write kpis.csv, trajectories.csv.gz and comparison.png here")
    swp.add_argument("--max-rollouts", type=int, default=None,
                     help="refuse a larger grid (default 5000; a typo in a grid can ask for "
                     "millions)")
    swp.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    sub.add_parser("list", help="list plants, controllers and bundled weather")
    return parser


def _seed_list(text: str) -> list[int]:
    """``--seeds 0,1,2`` → ``[0, 1, 2]``; argparse reports anything else as a usage error."""
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}"
                                         ) from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative integers, got {text!r}")
    return seeds


def _stop_on_sigterm(signum, frame):
    """SIGTERM (``kill``, a batch system's time limit) ends the command like Ctrl-C does:
    as an exception, so every ``finally`` runs and temporary folders are removed."""
    raise SystemExit(128 + signum)


def _scenarios(args):
    from toolkit import Scenario
    seeds = args.seeds
    cities = [None]
    if args.city:
        cities = [c.strip() for c in args.city.split(",") if c.strip()]
    elif args.weather is None and args.plant.startswith("datacenter"):
        cities = ["SF"]             # the data center's default, named in the labels
    plant_options = {key: value for key, value in (("ite_curve", args.ite_curve),
                                                   ("air_starvation", args.air_starvation))
                     if value is not None}
    if args.repeat_weather:
        plant_options["repeat_weather"] = True
    days = args.days if args.days is not None else _DEFAULT_DAYS.get(args.plant, 7.0)
    return [Scenario(city=c, weather=args.weather, days=days, start_day=args.start_day,
                     seed=s, plant_options=plant_options) for c in cities for s in seeds]


#: Scored days of ``toolkit compare`` without ``--days``, by plant.
_DEFAULT_DAYS = {"single-zone": 0.25}

#: Wall time per step of the default controllers, ms: one day of each on the embedded data
#: center and an hour on the single zone, measured on the developers' 2-core machine
#: (2026-12-21); EnergyPlus adds its own ~0.5 ms a step. Only for the projection printed
#: before a long run.
_MS_PER_STEP = {
    "datacenter": {"rule-based": 1.2, "pid": 0.3, "lqr": 1.6, "lqr+kalman": 2.2,
                   "linear-mpc": 11.0, "nonlinear-mpc": 65.0},
    "single-zone": {"rule-based": 1.0, "pid": 1.3, "lqr": 4.0, "lqr+kalman": 3.0,
                    "linear-mpc": 14.0, "nonlinear-mpc": 32.0},
}


def _projection(plant: str, names, scenarios, jobs: int) -> str | None:
    """A line announcing a run projected to take more than a minute, or None."""
    import plants
    family = "single-zone" if plant == "single-zone" else "datacenter"
    costs = _MS_PER_STEP[family]
    interval = plants.plant_class(plant).plant_spec.control_interval
    steps = sum(round((s.train_days + s.days) * 86400.0 / interval) for s in scenarios)
    extra = 0.5 if plant == "datacenter-eplus" else 0.0
    known = [n for n in names if n in costs]
    seconds = sum(steps * (costs[n] + extra) / 1000.0 for n in known) / max(jobs, 1)
    unknown = [n for n in names if n not in costs]
    if seconds <= 60.0 and not unknown:
        return None
    what = f"about {seconds / 60.0:.0f} min" if seconds > 60.0 else "under a minute"
    return (f"projected run time: {what} for {', '.join(known) or 'no known controller'} "
            f"({steps} steps each, {jobs} at a time, on a 2-core machine like the "
            "developers')" + (f"; {', '.join(unknown)}: not projected (learning "
                              "controllers train first, see benchmarks/README.md)"
                              if unknown else "") + "; --days and --controllers shorten it")


def _print_table(results) -> None:
    with pd.option_context("display.width", 160, "display.max_columns", 20,
                           "display.float_format", "{:.4g}".format):
        print(results.summary().to_string())


def _sweep(args) -> int:
    import toolkit
    from toolkit.sweep import load_grid

    if args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    from toolkit.sweep import MAX_ROLLOUTS
    if args.out:
        _check_writable(args.out)
    plan = toolkit.Sweep(load_grid(args.grid), args.store,
                         max_rollouts=args.max_rollouts or MAX_ROLLOUTS)
    # Failures as they happen, and the progress of long rollouts (also in forked workers).
    log = logging.getLogger("toolkit")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    client = executor = None
    if args.scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs dask.distributed: pip install -e "
                             "\".[dask]\"") from None
        try:
            client = Client(args.scheduler, timeout="30s")
        except OSError as exc:
            raise ValueError(f"cannot reach the dask scheduler at {args.scheduler}: "
                             f"{exc}") from None
        executor = client.get_executor()
    try:
        results = plan.run(executor, progress=not args.no_progress, raise_on_error=False,
                           jobs=None if executor is not None else args.jobs)
    finally:
        if executor is not None:
            executor.shutdown()
        if client is not None:
            client.close()
    if not results.table.empty:
        _print_table(results)
    if args.out:
        results.save(args.out)
    print(f"\n{len(plan.tasks)} rollouts: {len(plan.ran)} ran now, {len(plan.reused)} were "
          f"in the store, {len(results.errors)} failed; store {plan.store.path}")
    for key, message in results.errors.items():
        print(f"FAILED {key}: {message}", file=sys.stderr)
    return 1 if results.errors else 0


def _default_controllers(plant: str) -> list[str]:
    """:data:`DEFAULT_CONTROLLERS` that can run on ``plant`` (LQR and the oracle need the
    plant's equations; ``linear-mpc`` identifies an ARX model where there are none)."""
    import controllers
    import plants
    if plants.plant_class(plant).has_model:
        return list(DEFAULT_CONTROLLERS)
    return [c for c in DEFAULT_CONTROLLERS
            if not getattr(controllers.controller_class(c), "needs_model", False)]


def _check_writable(folder) -> None:
    """Fail now, not after the work, when results cannot be written to ``folder``."""
    import tempfile
    from pathlib import Path

    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check-"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {folder}: cannot write results there ({exc.strerror or exc})"
                         ) from None


def _compare(args) -> int:
    import toolkit

    if args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    _check_writable(args.out)
    scenarios = _scenarios(args)
    if args.controllers is None:
        names = _default_controllers(args.plant)
    else:
        names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    projection = _projection(args.plant, names, scenarios, args.jobs)
    if projection:
        print(projection, file=sys.stderr, flush=True)
    # Every rollout in its own process, also with --jobs 1: one that crashes fails alone.
    results = toolkit.compare(args.plant, names, scenarios, jobs=args.jobs,
                              progress=not args.no_progress, raise_on_error=False)
    _print_table(results)
    out = results.save(args.out)
    failed = f" ({len(results.errors)} failed rollouts)" if results.errors else " (empty)"
    print(f"\nwrote to {out}/: kpis.csv, trajectories.csv.gz, comparison.png, "
          f"errors.json{failed}, specs.json and units.json")
    for key, message in results.errors.items():
        print(f"FAILED {key}: {message}", file=sys.stderr)
    return 1 if results.errors else 0


def _list() -> int:
    import controllers
    import plants
    from plants.weather import CITIES

    print("plants:      " + ", ".join(plants.names()))
    print("controllers: " + ", ".join(controllers.names()))
    print("cities:      " + ", ".join(CITIES))
    return 0


def main(argv=None) -> int:
    """Entry point of the ``toolkit`` command; returns the exit status.

    Errors in what the user asked for exit 2 with a line starting ``toolkit: error:``;
    failed rollouts exit 1 after the results are written; SIGTERM exits 143 after cleaning
    up.
    """
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _stop_on_sigterm)
    try:
        if args.command == "compare":
            return _compare(args)
        if args.command == "sweep":
            return _sweep(args)
        return _list()
    except (ValueError, TypeError, OSError) as exc:
        print(f"toolkit: error: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
