"""What the gymnasium API costs on top of EnergyPlus: the same year, plain and stepped.

Measured in ``--repeats`` rounds, each round one run of each kind in turn (so that the
machine's drifts fall on all alike), timed with ``time.perf_counter``; the ratio is the
median of the rounds' own ratios:

- *plain*: EnergyPlus alone on the default building (the official example,
  :mod:`plants.datacenter.building`), prepared as the
  plant prepares it (:func:`plants.datacenter.eplus.prepare_model`: run period, no sizing
  periods, no output files), San Francisco weather, no callbacks and no requested variables.
  Timed: writing the model and the decompressed weather to a temporary folder, a new
  EnergyPlus state, ``run_energyplus``, deleting the state and the folder.
- *API*: ``plants.make("datacenter-eplus", city="SF", days=...)``, ``reset`` and ``step`` with
  the rule-based action (16, 16, 7, 7) until truncated. Timed: all of it (``make`` builds the
  model, ``reset`` writes it and the weather and starts EnergyPlus in its child process, every
  ``step`` is a round trip over the pipe to the callbacks, the last step ends the process and
  deletes the folder).
- *isolation*, what running EnergyPlus in a child process costs (the plant has one code path,
  so these are micro-measures of its own pieces, :mod:`plants.child_process`): the start of a
  child until its first answer, forked (the plant's start method on Linux) and spawned, median
  of ``--starts``; and the pipe's round trip, an action out and an observation of 15 float64
  back to a child that only answers, median of 5 batches of ``--round-trips``, with its share
  of the plain run over the same number of steps.

Without the callbacks the plain run's HVAC follows the model's own controls (the 16 °C
set-point manager and the VAV boxes on the thermostat), so it simulates the same building and
weather but not exactly the same operation; EnergyPlus's own cost per timestep is nearly the
same either way. The ratio API / plain is what the Python side adds.

Target: API / plain ≤ 1.5 in wall time (the script prints PASS or FAIL). CPU time is printed
too (this process's and its ended children's, i.e. EnergyPlus's process): other processes on
the machine stretch wall times, and the API's hand-offs between the two processes most, while
CPU time barely moves. Memory: this process's peak resident set (``getrusage`` maxrss) after
the runs, and its current resident set after each repeat.

When the target fails (or with ``--profile``) a diagnosis follows: the plain run's system
timesteps per zone timestep (one counting callback); the plant's own callbacks run in this
process without the pipe (private names of :mod:`plants.datacenter.eplus`), which splits the
API's time into EnergyPlus's extra work under the plant's actuation, the callbacks' Python, and
the rest (``env.step``, the pipe, waiting for the other process); and cProfile of one API run
in both processes.

Usage::

    python benchmarks/eplus_speed.py                 # a year, 3 repeats (several minutes)
    python benchmarks/eplus_speed.py --days 30 --repeats 3
    python benchmarks/eplus_speed.py --profile       # ... and the diagnosis even on PASS
    python benchmarks/eplus_speed.py --days 1 --repeats 1   # quick: mostly the isolation costs
"""
from __future__ import annotations

import argparse
import gc
import gzip
import json
import multiprocessing
import os
import resource
import shutil
import signal
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import plants
from plants import child_process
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


def cpu_time() -> float:
    """CPU time of this process and of its children that have ended (EnergyPlus's), s."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def timed_rounds(runs: dict, repeats: int) -> dict:
    """Wall times (perf_counter) and CPU times (:func:`cpu_time`) of each of ``runs``, s.

    The runs take turns, round after round, so that a slow phase of the machine (its speed
    drifts by tens of percent within minutes here) falls on all of them alike and the ratios
    of one round's runs hold. Returns ``{label: (walls, cpus)}``.
    """
    times = {label: ([], []) for label in runs}
    for i in range(repeats):
        for label, run in runs.items():
            gc.collect()
            c0, t0 = cpu_time(), time.perf_counter()
            run()
            walls, cpus = times[label]
            walls.append(time.perf_counter() - t0)
            cpus.append(cpu_time() - c0)
            print(f"  round {i + 1}/{repeats}, {label:<20}: {walls[-1]:7.2f} s wall, "
                  f"{cpus[-1]:7.2f} s CPU   (RSS now {rss_mib():6.1f} MiB)", flush=True)
    return times


def run_api_blocking(days: int) -> int:
    """:func:`run_api` with the pipe's waits blocking at once (no polling first)."""
    spin, child_process.SPIN_S = child_process.SPIN_S, 0.0
    try:
        return run_api(days)
    finally:
        child_process.SPIN_S = spin


def load_line() -> str:
    """The machine's load: other processes stretch the wall times, and the API's hand-offs
    between two processes most (each waits for the other to be scheduled)."""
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


def _answer_once(link) -> None:
    """Child: answer at once, then wait to be stopped (start-up cost)."""
    link.send(b"ready")
    link.receive()


def _echo(link, size: int) -> None:
    """Child: answer every message with an observation of ``size`` float64 (the plant's frame)."""
    from plants.datacenter import eplus as dce
    frame = dce._OBS + np.zeros(size).tobytes()
    while link.receive() is not None:
        link.send(frame)


def child_start_ms(method: str, starts: int) -> float:
    """Median wall time from starting a child with ``method`` to its first answer, ms."""
    saved = child_process.START_METHOD
    child_process.START_METHOD = method
    times = []
    try:
        for _ in range(starts):
            t0 = time.perf_counter()
            link = child_process.ParentLink(_answer_once, (), "benchmark")
            link.start()
            link.receive(60)
            times.append(1e3 * (time.perf_counter() - t0))
            link.close(grace=5)
    finally:
        child_process.START_METHOD = saved
    return statistics.median(times)


def pipe_round_trip_us(round_trips: int, batches: int = 5) -> float:
    """Median over ``batches`` of the mean round trip through the plant's pipe, µs.

    As :class:`plants.datacenter.eplus._Simulation` steps: an action of 4 float64 out, an
    observation of 15 float64 back and decoded; the child only answers.
    """
    from plants.datacenter import eplus as dce
    link = child_process.ParentLink(_echo, (len(dce._VARIABLES) + len(dce._SIGNAL_VARIABLES),),
                                    "benchmark")
    link.start()
    action = dce._ACT + RULE_BASED.tobytes()
    means = []
    try:
        for _ in range(batches):
            t0 = time.perf_counter()
            for _ in range(round_trips):
                link.send(action)
                np.frombuffer(link.receive(60)[1:]).copy()
            means.append(1e6 * (time.perf_counter() - t0) / round_trips)
    finally:
        link.close(grace=5)
    return statistics.median(means)


def run_callbacks_inline(days: int) -> dict:
    """Diagnostic: the plant's own EnergyPlus callbacks, but in this process without the pipe.

    Runs the child's side of an episode (``_EnergyPlusRun``, on the job ``reset`` writes: same
    model, weather, seeded CPU loading) here, its link replaced by one that always gives the
    rule-based action and counts the observations. What remains is EnergyPlus under the
    plant's actuation plus the callbacks' Python; the API run adds the pipe, the other
    process and ``env.step``. Uses private names of plants.datacenter.eplus.
    """
    from plants.datacenter import eplus as dce

    class ConstantLink:
        observations = 0

        def receive(self):
            return dce._ACT + RULE_BASED.tobytes()

        def send(self, message):
            self.observations += 1

    # The plant's callbacks, in the order of _EnergyPlusRun.callbacks().
    spent = {"first step": 0.0, "predictor (the action)": 0.0, "zone end (observe)": 0.0}
    calls = dict.fromkeys(spent, 0)

    def timed_callback(key, method):
        def callback(state):
            t0 = time.thread_time()         # CPU time: insensitive to other processes
            method(state)
            spent[key] += time.thread_time() - t0
            calls[key] += 1
        return callback

    class TimedRun(dce._EnergyPlusRun):
        def callbacks(self):
            return {name: timed_callback(key, method) for key, (name, method) in
                    zip(spent, super().callbacks().items())}

    env = plants.make("datacenter-eplus", city="SF", days=days)
    # The disturbances reset(seed=0) draws (column 2: the CPU loading), without starting
    # EnergyPlus.
    loading = env._draw_disturbances(np.random.default_rng(0))[:, 2].copy()
    env.close()
    link = ConstantLink()
    work = Path(tempfile.mkdtemp(prefix="eplus-speed-"))
    try:
        job = dce._write_job(work, env._epjson, env.weather.path, loading, env.n_steps, False)
        run = TimedRun(job, link)
        c0, t0 = time.process_time(), time.perf_counter()
        run.run()
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"elapsed": elapsed, "cpu": cpu, "callbacks": sum(spent.values()), "spent": spent,
            "calls": calls, "observations": link.observations}


def profile_api(days: int, top: int = 20) -> None:
    """cProfile one API run, in this process and in EnergyPlus's (forked) child process."""
    import cProfile
    import io
    import pstats

    from plants.datacenter import eplus as dce

    if child_process.START_METHOD != "fork":
        print("\n(cProfile of the child process needs the fork start method; skipped)")
        return
    work = Path(tempfile.mkdtemp(prefix="eplus-speed-"))
    child_stats = work / "child.pstats"
    original_run = dce._EnergyPlusRun.run

    def profiled_run(self):          # runs in the forked child
        profile = cProfile.Profile()

        def dump_and_exit(signum, frame):   # the plant terminates the child at the end
            profile.disable()
            profile.dump_stats(child_stats)
            os._exit(0)

        signal.signal(signal.SIGTERM, dump_and_exit)
        profile.enable()
        original_run(self)

    caller = cProfile.Profile()
    dce._EnergyPlusRun.run = profiled_run
    try:
        caller.enable()
        t0 = time.perf_counter()
        run_api(days)
        elapsed = time.perf_counter() - t0
        caller.disable()
        print(f"\ncProfile of one API run ({elapsed:.2f} s under the profiler)")
        for label, profile, sort in (("this process (env.step)", caller, "tottime"),
                                     ("EnergyPlus's process (callbacks)", child_stats, "tottime"),
                                     ("EnergyPlus's process (callbacks)", child_stats,
                                      "cumulative")):
            text = io.StringIO()
            stats = pstats.Stats(str(profile) if profile is child_stats else profile,
                                 stream=text)
            stats.strip_dirs().sort_stats(sort).print_stats(top)
            body = text.getvalue()
            body = body[body.index("   ncalls"):] if "   ncalls" in body else body
            print(f"\n--- {label}, top {top} by {sort} ---\n{body.rstrip()}")
    finally:
        dce._EnergyPlusRun.run = original_run
        shutil.rmtree(work, ignore_errors=True)


def diagnose(days: int, epw_gz: str, plain: tuple, api: tuple) -> None:
    """Where the API's extra time goes: EnergyPlus's own extra work, callbacks, hand-offs.

    The split uses CPU time (:func:`cpu_time`, ``thread_time``), which other processes on the
    machine barely disturb; the API's wall time beyond its CPU time is waiting: the two
    processes handing each step to each other, or a core taken by another process.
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
    print(f"the plant's callbacks in this process, no pipe: {inline['elapsed']:.2f} s wall, "
          f"{c_inline:.2f} s CPU = EnergyPlus {c_inline - c_cb:.2f} + callbacks {c_cb:.2f}; "
          "all calls, sizing and warm-up included: "
          + ", ".join(f"{k} {calls[k]} ({spent[k]:.2f} s CPU)" for k in spent))
    c_plain, c_api = statistics.median(plain[1]), statistics.median(api[1])
    w_api = statistics.median(api[0])
    print("split of the API run (medians), s:")
    parts = (("plain EnergyPlus (CPU)", c_plain),
             ("EnergyPlus's extra work under the plant's actuation (CPU)",
              (c_inline - c_cb) - c_plain),
             ("the callbacks' Python and ctypes calls (CPU)", c_cb),
             ("env.step, the pipe, start-up (CPU; the rest of the API's)", c_api - c_inline),
             ("waiting: hand-offs between processes, others (wall - CPU)", w_api - c_api))
    for label, value in parts:
        print(f"  {label:<62}{value:>8.2f}  ({100 * value / w_api:5.1f} % of "
              f"{w_api:.2f} s wall)")
    profile_api(days)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=365, help="simulated days (default 365)")
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/eplus_speed.json")
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds, one run of each kind per round (default 3)")
    parser.add_argument("--profile", action="store_true",
                        help="also diagnose and cProfile (always done when the target fails)")
    parser.add_argument("--starts", type=int, default=10,
                        help="child starts timed per start method (default 10)")
    parser.add_argument("--round-trips", type=int, default=20000,
                        help="pipe round trips per batch, 5 batches (default 20000)")
    args = parser.parse_args(argv)
    if min(args.days, args.repeats, args.starts, args.round_trips) < 1:
        parser.error("--days, --repeats, --starts and --round-trips must be positive")

    epw_gz = plants.weather.load(city="SF").path
    steps = args.days * 96
    print(f"EnergyPlus speed: {args.days} days in San Francisco ({steps} zone timesteps of "
          f"15 min), {args.repeats} repeats; RSS at start {rss_mib():.1f} MiB")

    print(load_line())
    times = timed_rounds({"plain": lambda: run_plain(args.days, epw_gz),
                          "API": lambda: run_api(args.days),
                          "API, blocking waits": lambda: run_api_blocking(args.days)},
                         args.repeats)
    plain, api, blocking = times.values()
    spin = child_process.SPIN_S
    print(load_line())

    t_plain, t_api = statistics.median(plain[0]), statistics.median(api[0])
    c_plain, c_api = statistics.median(plain[1]), statistics.median(api[1])
    # The median of the rounds' own ratios: each round's runs met the same machine.
    rounds = [a / p for a, p in zip(api[0], plain[0])]
    ratio = statistics.median(rounds)
    print()
    print(f"{'':<28}{'median s':>10}{'min s':>9}{'max s':>9}{'steps/s':>10}{'CPU s':>9}")
    for label, (walls, cpus) in (("plain EnergyPlus", plain),
                                 ("gymnasium API (step loop)", api),
                                 ("API, waits blocking at once", blocking)):
        med = statistics.median(walls)
        print(f"{label:<28}{med:>10.2f}{min(walls):>9.2f}{max(walls):>9.2f}"
              f"{steps / med:>10.0f}{statistics.median(cpus):>9.2f}")
    print(f"\nratio API / plain, median of the rounds': {ratio:.2f} wall (of the medians: "
          f"{t_api / t_plain:.2f}; overhead {t_api - t_plain:+.2f} s, "
          f"{1e6 * (t_api - t_plain) / steps:+.0f} µs per step); {c_api / c_plain:.2f} on "
          "CPU time")
    print(f"memory: peak RSS {peak_rss_mib():.1f} MiB after the runs (getrusage maxrss); "
          f"RSS now {rss_mib():.1f} MiB")
    t_block, c_block = statistics.median(blocking[0]), statistics.median(blocking[1])
    print(f"with the waits blocking at once (SPIN_S = 0): {t_block / t_plain:.2f} wall, "
          f"{c_block / c_plain:.2f} on CPU time; polling for {1e3 * spin:g} ms first is "
          f"{t_block / t_api:.2f}x faster in wall time")
    fork, spawn_ms, trip = isolation(args, t_plain)
    ok = ratio <= TARGET_RATIO
    print(f"target (API / plain <= {TARGET_RATIO}, wall): {'PASS' if ok else 'FAIL'}")
    if args.results:
        from render_readme import write_results
        rows = [[f"plain EnergyPlus, {args.days} days, median", f"{t_plain:.2f} s"],
                ["the same days through the gymnasium API", f"{t_api:.2f} s"],
                [f"ratio, median of the rounds' (target ≤ {TARGET_RATIO}×: "
                 f"{'met' if ok else 'not met'})", f"**{ratio:.2f}×**"],
                ["the rounds' ratios; the ratio of the two medians",
                 f"{min(rounds):.2f}–{max(rounds):.2f}×; {t_api / t_plain:.2f}×"],
                ["CPU time, plain / API (both processes)", f"{c_plain:.1f} s / {c_api:.1f} s"],
                ["the API with the pipe's waits blocking at once (`SPIN_S = 0`), same run",
                 f"{t_block:.2f} s, {t_block / t_plain:.2f}×; CPU {c_block:.1f} s"],
                ["starting the child process", f"{fork:.1f} ms by fork, {spawn_ms:.0f} ms by "
                                               "spawn"],
                ["the pipe's round trip, a step", f"{trip:.1f} µs"]]
        command = "python benchmarks/eplus_speed.py --results" + (
            f" --days {args.days}" if args.days != 365 else "") + (
            f" --repeats {args.repeats}" if args.repeats != 3 else "")
        path = write_results(
            "eplus_speed", order=71, section="Speed",
            title="EnergyPlus through the gymnasium API", command=command,
            columns=["figure", "value"], rows=rows,
            description="The official building, EnergyPlus in its child process:",
            notes=(f"Each side polls the pipe for up to {1e3 * spin:g} ms before blocking "
                   "(`plants.child_process.SPIN_S`): waking a blocked process costs about as "
                   "much as EnergyPlus's step here. The polling costs CPU time, not wall "
                   "time, while a core is free for each process; `toolkit` turns it off in "
                   "rollouts' processes once they outnumber half the cores."))
        print(f"wrote {path}")
    if args.profile or not ok:
        diagnose(args.days, epw_gz, plain, api)


def isolation(args, t_plain: float) -> None:
    """Print what EnergyPlus's child process costs, against the plain run ``t_plain`` s."""
    steps = args.days * 96
    fork = child_start_ms("fork", args.starts) if "fork" in multiprocessing.get_all_start_methods() \
        else float("nan")
    spawn = child_start_ms("spawn", args.starts)
    trip = pipe_round_trip_us(args.round_trips)
    print(f"\nisolation (EnergyPlus in a child process, start method "
          f"{child_process.START_METHOD!r}):")
    print(f"  child start to first answer, median of {args.starts}: fork {fork:.1f} ms, "
          f"spawn {spawn:.1f} ms; one start is {100 * 1e-3 * fork / t_plain:.2f} % (fork), "
          f"{100 * 1e-3 * spawn / t_plain:.2f} % (spawn) of the plain run")
    print(f"  pipe round trip (action out, observation back), median of 5 x "
          f"{args.round_trips}: {trip:.1f} µs; x {steps} steps = {1e-6 * trip * steps:.2f} s, "
          f"{100 * 1e-6 * trip * steps / t_plain:.1f} % of the plain run "
          f"({1e6 * t_plain / steps:.0f} µs per step)")
    print(load_line())
    return fork, spawn, trip


if __name__ == "__main__":
    main()
