"""What the gymnasium API costs on top of EnergyPlus: the same year, plain and stepped.

Measured, each as the median of ``--repeats`` runs timed with ``time.perf_counter``:

- *plain*: EnergyPlus alone on the building of :mod:`plants.eplus_building`, prepared as the
  plant prepares it (:func:`plants.datacenter_eplus.prepare_model`: run period, no sizing
  periods, no output files), San Francisco weather, no callbacks and no requested variables.
  Timed: writing the model and the decompressed weather to a temporary folder, a new
  EnergyPlus state, ``run_energyplus``, deleting the state and the folder.
- *API*: ``plants.make("datacenter-eplus", city="SF", days=...)``, ``reset`` and ``step`` with
  the rule-based action (16, 16, 7, 7) until truncated. Timed: all of it (``make`` builds the
  model, ``reset`` writes it and the weather and starts EnergyPlus on its worker thread, every
  ``step`` is a round trip to the callbacks, the last step stops EnergyPlus and deletes its
  state and folder).

Without the callbacks the plain run's HVAC follows the model's own controls (the 16 °C
set-point manager and the VAV boxes on the thermostat), so it simulates the same building and
weather but not exactly the same operation; EnergyPlus's own cost per timestep is nearly the
same either way. The ratio API / plain is what the Python side adds.

Target: API / plain ≤ 1.5 (the script prints PASS or FAIL). Memory: the process's peak
resident set (``getrusage`` maxrss) after the runs, and its current resident set after each
repeat (a rise from repeat to repeat would be a leak of EnergyPlus states).

Usage::

    python benchmarks/eplus_speed.py                 # a year, 3 repeats (about a minute each)
    python benchmarks/eplus_speed.py --days 30 --repeats 3
    python benchmarks/eplus_speed.py --profile       # ... and cProfile one API run
"""
from __future__ import annotations

import argparse
import gc
import gzip
import json
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import plants
from plants.datacenter_eplus import prepare_model
from plants.eplus_building import build_epjson

TARGET_RATIO = 1.5
RULE_BASED = np.array([16.0, 16.0, 7.0, 7.0])


def rss_mib() -> float:
    """Current resident set size of this process, MiB (Linux /proc; NaN elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far, MiB (ru_maxrss is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_plain(days: int, epw_gz: str) -> None:
    """One EnergyPlus run of the plant's building with no callbacks, in a fresh state."""
    from pyenergyplus.api import EnergyPlusAPI

    api = EnergyPlusAPI()
    work = Path(tempfile.mkdtemp(prefix="eplus-speed-"))
    try:
        model = work / "model.epJSON"
        model.write_text(json.dumps(prepare_model(build_epjson(), 0, days)))
        epw = work / "weather.epw"
        epw.write_bytes(gzip.decompress(Path(epw_gz).read_bytes()))
        state = api.state_manager.new_state()
        api.runtime.set_console_output_status(state, False)   # as the plant does
        try:
            rc = api.runtime.run_energyplus(state, ["-d", str(work), "-w", str(epw),
                                                    str(model)])
        finally:
            api.state_manager.delete_state(state)
        if rc != 0:
            err = work / "eplusout.err"
            tail = err.read_text(errors="replace")[-2000:] if err.exists() else "(no .err)"
            raise RuntimeError(f"plain EnergyPlus run failed (exit code {rc}):\n{tail}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_api(days: int) -> int:
    """The same period through the gymnasium API with a constant action; returns the steps."""
    env = plants.make("datacenter-eplus", city="SF", days=days)
    try:
        env.reset(seed=0)
        steps, truncated = 0, False
        while not truncated:
            _, _, _, truncated, _ = env.step(RULE_BASED)
            steps += 1
    finally:
        env.close()
    if steps != days * 96:
        raise RuntimeError(f"expected {days * 96} steps, got {steps}")
    return steps


def timed(label: str, run, repeats: int) -> list[float]:
    times = []
    for i in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
        print(f"  {label} run {i + 1}/{repeats}: {times[-1]:7.2f} s   "
              f"(RSS now {rss_mib():6.1f} MiB)", flush=True)
    return times


def profile_api(days: int, top: int = 25) -> None:
    """cProfile one API run; the caller's thread only (EnergyPlus runs on its worker)."""
    import cProfile
    import pstats

    profiler = cProfile.Profile()
    profiler.enable()
    run_api(days)
    profiler.disable()
    print(f"\ncProfile of one API run (caller's thread), top {top} by cumulative time:")
    pstats.Stats(profiler).sort_stats("cumulative").print_stats(top)
    print(f"top {top} by own time:")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(top)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=365, help="simulated days (default 365)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--profile", action="store_true",
                        help="also cProfile one API run (always done when the target fails)")
    args = parser.parse_args(argv)
    if args.days < 1 or args.repeats < 1:
        parser.error("--days and --repeats must be positive")

    epw_gz = plants.weather.load(city="SF").path
    steps = args.days * 96
    print(f"EnergyPlus speed: {args.days} days in San Francisco ({steps} zone timesteps of "
          f"15 min), {args.repeats} repeats; RSS at start {rss_mib():.1f} MiB")

    plain = timed("plain", lambda: run_plain(args.days, epw_gz), args.repeats)
    peak_after_plain = peak_rss_mib()
    api = timed("API  ", lambda: run_api(args.days), args.repeats)
    peak_after_api = peak_rss_mib()

    t_plain, t_api = statistics.median(plain), statistics.median(api)
    ratio = t_api / t_plain
    print()
    print(f"{'':<28}{'median s':>10}{'min s':>9}{'max s':>9}{'steps/s':>10}")
    for label, times in (("plain EnergyPlus", plain), ("gymnasium API (step loop)", api)):
        med = statistics.median(times)
        print(f"{label:<28}{med:>10.2f}{min(times):>9.2f}{max(times):>9.2f}"
              f"{steps / med:>10.0f}")
    print(f"\nratio API / plain: {ratio:.2f}  (overhead {t_api - t_plain:+.2f} s, "
          f"{1e6 * (t_api - t_plain) / steps:+.0f} µs per step)")
    print(f"memory: peak RSS {peak_after_plain:.1f} MiB after the plain runs, "
          f"{peak_after_api:.1f} MiB after the API runs (getrusage maxrss); "
          f"RSS now {rss_mib():.1f} MiB")
    ok = ratio <= TARGET_RATIO
    print(f"target (API / plain <= {TARGET_RATIO}): {'PASS' if ok else 'FAIL'}")
    if args.profile or not ok:
        profile_api(args.days)


if __name__ == "__main__":
    main()
