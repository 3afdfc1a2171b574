"""What the gymnasium API costs on top of EnergyPlus: the same year, plain and stepped.

Measured, each as the median of ``--repeats`` runs timed with ``time.perf_counter``:

- *plain*: EnergyPlus alone on the default building (the official example,
  :mod:`plants.datacenter.building`), prepared as the
  plant prepares it (:func:`plants.datacenter.eplus.prepare_model`: run period, no sizing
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

Target: API / plain ≤ 1.5 in wall time (the script prints PASS or FAIL). Process CPU time
(both threads) is printed too: other processes on the machine stretch wall times, and the API's
two-thread hand-offs most, while CPU time barely moves. Memory: the process's peak resident set
(``getrusage`` maxrss) after the runs, and its current resident set after each repeat (a rise
from repeat to repeat would be a leak of EnergyPlus states).

When the target fails (or with ``--profile``) a diagnosis follows: the plain run's system
timesteps per zone timestep (one counting callback); the plant's own callbacks run on one thread
without the queues (private names of :mod:`plants.datacenter.eplus`), which splits the API's time
into EnergyPlus's extra work under the plant's actuation, the callbacks' Python, and the rest
(``env.step``, the queues, waiting for the other thread); and cProfile of one API run on both
threads.

Usage::

    python benchmarks/eplus_speed.py                 # a year, 3 repeats (several minutes)
    python benchmarks/eplus_speed.py --days 30 --repeats 3
    python benchmarks/eplus_speed.py --profile       # ... and the diagnosis even on PASS
"""
from __future__ import annotations

import argparse
import gc
import gzip
import json
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import plants
from plants.datacenter.eplus import prepare_model
from plants.datacenter.building import build_official_epjson
from plants.datacenter.eplus import engine_version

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
        model.write_text(json.dumps(prepare_model(build_official_epjson(engine_version()), 0, days)))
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


def timed(label: str, run, repeats: int) -> tuple[list[float], list[float]]:
    """Wall times (perf_counter) and process CPU times (all threads) of ``repeats`` runs, s."""
    walls, cpus = [], []
    for i in range(repeats):
        gc.collect()
        c0, t0 = time.process_time(), time.perf_counter()
        run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        print(f"  {label} run {i + 1}/{repeats}: {walls[-1]:7.2f} s wall, {cpus[-1]:7.2f} s CPU"
              f"   (RSS now {rss_mib():6.1f} MiB)", flush=True)
    return walls, cpus


def load_line() -> str:
    """The machine's load: other processes stretch the wall times, and the API's hand-offs
    between two threads most (each waits for the other to be scheduled)."""
    try:
        one, five, _ = os.getloadavg()
        return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"
    except OSError:
        return f"{os.cpu_count()} CPUs"


def count_plain_system_timesteps(days: int, epw_gz: str) -> tuple[int, float]:
    """Diagnostic: the plain run again with one counting callback; (system timesteps, s)."""
    from pyenergyplus.api import EnergyPlusAPI

    api = EnergyPlusAPI()
    ex = api.exchange
    work = Path(tempfile.mkdtemp(prefix="eplus-speed-"))
    count = [0]

    def on_system_timestep(state):
        if (ex.api_data_fully_ready(state) and not ex.warmup_flag(state)
                and ex.kind_of_sim(state) == 3):
            count[0] += 1
    try:
        model = work / "model.epJSON"
        model.write_text(json.dumps(prepare_model(build_official_epjson(engine_version()), 0, days)))
        epw = work / "weather.epw"
        epw.write_bytes(gzip.decompress(Path(epw_gz).read_bytes()))
        state = api.state_manager.new_state()
        api.runtime.set_console_output_status(state, False)
        api.runtime.callback_end_system_timestep_after_hvac_reporting(state, on_system_timestep)
        t0 = time.perf_counter()
        api.runtime.run_energyplus(state, ["-d", str(work), "-w", str(epw), str(model)])
        elapsed = time.perf_counter() - t0
        api.state_manager.delete_state(state)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return count[0], elapsed


def run_callbacks_inline(days: int) -> dict:
    """Diagnostic: the plant's own EnergyPlus callbacks, but on this thread and without queues.

    Builds the plant's ``_Simulation`` exactly as ``reset`` does (same model, weather, seeded
    CPU loading) and runs EnergyPlus on the calling thread with the action queue replaced by
    the constant rule-based action and the observation queue by a counter. What remains is
    EnergyPlus under the plant's actuation plus the callbacks' Python; the API run adds the
    thread hand-offs and ``env.step``. Uses private names of plants.datacenter.eplus.
    """
    from plants.datacenter import eplus as dce

    class ConstantAction:
        def get(self, timeout=None):
            return RULE_BASED

        def put(self, *args, **kwargs):
            pass

        def put_nowait(self, *args):
            pass

    class Counter:
        n = 0

        def put(self, item):
            Counter.n += 1

    spent = {"begin": 0.0, "predictor": 0.0, "system": 0.0, "zone": 0.0}
    calls = {"begin": 0, "predictor": 0, "system": 0, "zone": 0}

    env = plants.make("datacenter-eplus", city="SF", days=days)
    # The disturbances reset(seed=0) draws (column 2: the CPU loading), without starting
    # EnergyPlus.
    loading = env._draw_disturbances(np.random.default_rng(0))[:, 2].copy()
    env.close()
    sim = dce._Simulation(env._epjson, env.weather.path, loading, env.n_steps,
                          env.step_timeout, False)
    sim.actions, sim.events = ConstantAction(), Counter()

    def timed_callback(key, method):
        def callback(state):
            t0 = time.thread_time()         # CPU time: insensitive to other processes
            method(state)
            spent[key] += time.thread_time() - t0
            calls[key] += 1
        return callback

    # The callbacks were registered in __init__ as bound methods; register timed wrappers
    # in a fresh state instead.
    sim.api.state_manager.delete_state(sim.state)
    sim.state = sim.api.state_manager.new_state()
    sim.api.runtime.set_console_output_status(sim.state, False)
    for name, key in dce._VARIABLES:
        sim.api.exchange.request_variable(sim.state, name, key)
    rt = sim.api.runtime
    rt.callback_begin_zone_timestep_before_init_heat_balance(     # takes and writes the action
        sim.state, timed_callback("begin", sim._on_zone_timestep_begin))
    rt.callback_after_predictor_after_hvac_managers(
        sim.state, timed_callback("predictor", sim._on_predictor))
    rt.callback_end_system_timestep_after_hvac_reporting(
        sim.state, timed_callback("system", sim._on_system_timestep))
    rt.callback_end_zone_timestep_after_zone_reporting(
        sim.state, timed_callback("zone", sim._on_zone_timestep))
    c0, t0 = time.process_time(), time.perf_counter()
    sim._run()
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim.close()
    return {"elapsed": elapsed, "cpu": cpu, "callbacks": sum(spent.values()), "spent": spent,
            "calls": calls, "observations": Counter.n}


def profile_api(days: int, top: int = 20) -> None:
    """cProfile one API run, on the caller's thread and on EnergyPlus's worker thread."""
    import cProfile
    import io
    import pstats

    from plants.datacenter import eplus as dce

    worker = cProfile.Profile()
    original_run = dce._Simulation._run

    def profiled_run(self):          # cProfile profiles only the thread that enables it
        worker.enable()
        try:
            original_run(self)
        finally:
            worker.disable()

    caller = cProfile.Profile()
    dce._Simulation._run = profiled_run
    try:
        caller.enable()
        t0 = time.perf_counter()
        run_api(days)
        elapsed = time.perf_counter() - t0
        caller.disable()
    finally:
        dce._Simulation._run = original_run
    print(f"\ncProfile of one API run ({elapsed:.2f} s under the profiler)")
    for label, profile, sort in (("caller's thread (env.step)", caller, "tottime"),
                                 ("EnergyPlus worker thread (callbacks)", worker, "tottime"),
                                 ("EnergyPlus worker thread (callbacks)", worker, "cumulative")):
        text = io.StringIO()
        stats = pstats.Stats(profile, stream=text)
        stats.strip_dirs().sort_stats(sort).print_stats(top)
        body = text.getvalue()
        body = body[body.index("   ncalls"):] if "   ncalls" in body else body
        print(f"\n--- {label}, top {top} by {sort} ---\n{body.rstrip()}")


def diagnose(days: int, epw_gz: str, plain: tuple, api: tuple) -> None:
    """Where the API's extra time goes: EnergyPlus's own extra work, callbacks, hand-offs.

    The split uses CPU time (``process_time``, ``thread_time``), which other processes on the
    machine barely disturb; the API's wall time beyond its CPU time is waiting: the two
    threads handing each step to each other, or a core taken by another process.
    """
    steps = days * 96
    print("\n=== diagnosis ===")
    print(load_line())
    n_sys_plain, t_counted = count_plain_system_timesteps(days, epw_gz)
    print(f"plain run: {n_sys_plain / steps:.2f} system timesteps per zone timestep "
          f"({t_counted:.2f} s wall with a counting callback)")
    inline = run_callbacks_inline(days)
    calls, spent = inline["calls"], inline["spent"]
    c_inline, c_cb = inline["cpu"], inline["callbacks"]
    print(f"the plant's callbacks on one thread, no queues: {inline['elapsed']:.2f} s wall, "
          f"{c_inline:.2f} s CPU = EnergyPlus {c_inline - c_cb:.2f} + callbacks {c_cb:.2f}; "
          f"{calls['begin'] / steps:.2f} zone-timestep starts (where the action is taken) per "
          "zone timestep; all calls, sizing and warm-up included: "
          + ", ".join(f"{k} {calls[k]} ({spent[k]:.2f} s CPU)" for k in spent))
    c_plain, c_api = statistics.median(plain[1]), statistics.median(api[1])
    w_api = statistics.median(api[0])
    print("split of the API run (medians), s:")
    parts = (("plain EnergyPlus (CPU)", c_plain),
             ("EnergyPlus's extra work under the plant's actuation (CPU)",
              (c_inline - c_cb) - c_plain),
             ("the callbacks' Python and ctypes calls (CPU)", c_cb),
             ("env.step and the queues (CPU; the rest of the API's CPU)", c_api - c_inline),
             ("waiting: thread hand-offs, other processes (wall - CPU)", w_api - c_api))
    for label, value in parts:
        print(f"  {label:<62}{value:>8.2f}  ({100 * value / w_api:5.1f} % of "
              f"{w_api:.2f} s wall)")
    profile_api(days)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=365, help="simulated days (default 365)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--profile", action="store_true",
                        help="also diagnose and cProfile (always done when the target fails)")
    args = parser.parse_args(argv)
    if args.days < 1 or args.repeats < 1:
        parser.error("--days and --repeats must be positive")

    epw_gz = plants.weather.load(city="SF").path
    steps = args.days * 96
    print(f"EnergyPlus speed: {args.days} days in San Francisco ({steps} zone timesteps of "
          f"15 min), {args.repeats} repeats; RSS at start {rss_mib():.1f} MiB")

    print(load_line())
    plain = timed("plain", lambda: run_plain(args.days, epw_gz), args.repeats)
    peak_after_plain = peak_rss_mib()
    api = timed("API  ", lambda: run_api(args.days), args.repeats)
    peak_after_api = peak_rss_mib()
    print(load_line())

    t_plain, t_api = statistics.median(plain[0]), statistics.median(api[0])
    c_plain, c_api = statistics.median(plain[1]), statistics.median(api[1])
    ratio = t_api / t_plain
    print()
    print(f"{'':<28}{'median s':>10}{'min s':>9}{'max s':>9}{'steps/s':>10}{'CPU s':>9}")
    for label, (walls, cpus) in (("plain EnergyPlus", plain),
                                 ("gymnasium API (step loop)", api)):
        med = statistics.median(walls)
        print(f"{label:<28}{med:>10.2f}{min(walls):>9.2f}{max(walls):>9.2f}"
              f"{steps / med:>10.0f}{statistics.median(cpus):>9.2f}")
    print(f"\nratio API / plain: {ratio:.2f} wall  (overhead {t_api - t_plain:+.2f} s, "
          f"{1e6 * (t_api - t_plain) / steps:+.0f} µs per step); {c_api / c_plain:.2f} on "
          "CPU time")
    print(f"memory: peak RSS {peak_after_plain:.1f} MiB after the plain runs, "
          f"{peak_after_api:.1f} MiB after the API runs (getrusage maxrss); "
          f"RSS now {rss_mib():.1f} MiB")
    ok = ratio <= TARGET_RATIO
    print(f"target (API / plain <= {TARGET_RATIO}, wall): {'PASS' if ok else 'FAIL'}")
    if args.profile or not ok:
        diagnose(args.days, epw_gz, plain, api)

if __name__ == "__main__":
    main()
