"""The fault probe: bad input, crashes and damage, each case in its own process, classified.

Every case is a small scenario a user or a machine can cause: a rollout whose process dies,
a crafted checkpoint, a damaged store, equal numbers written two ways, a bad seed, an alias
bomb, an unwritable output folder, a string action, SIGTERM during a run... Each runs in a
fresh Python process under a time limit, and its outcome is one of:

- ``as intended``: the documented behaviour, a refusal whose message names the problem, or
  a fault that stays local (the other rollouts finish, a re-run completes, a store heals);
- ``unnamed error``: refused, but the message does not say what is wrong or where;
- ``silent wrong``: no error and a wrong result (wrong data loaded, code of a file run,
  a duplicate kept, a folder left behind);
- ``crash``: the process died (a signal, ``os._exit``) without a Python error;
- ``hang``: the time limit passed;
- ``results lost``: rollouts that had finished were neither returned nor stored.

It probes whatever ``toolkit`` the Python path gives, so the same script measures two
versions of the code: put an older checkout first on ``PYTHONPATH`` to measure it.

Usage::

    python benchmarks/fault_probe.py                     # this checkout
    git worktree add /tmp/before ff40ac2
    PYTHONPATH=/tmp/before python benchmarks/fault_probe.py --label before
    python benchmarks/fault_probe.py --cases store_      # only the cases whose name matches
    python benchmarks/fault_probe.py --label now --results   # and benchmarks/results/fault_probe.json

``--results`` writes (or updates) the column named by ``--label`` in the results file that
``benchmarks/render_readme.py`` renders, keeping the columns of other labels (an older
checkout's), so the before/after table survives a rerun of either side.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUTCOMES = ("as intended", "unnamed error", "silent wrong", "crash", "hang", "results lost")
DOOMED_SEED = 5
DAY = {"city": "SF", "days": 1}
CASES = {}


def case(limit_s: float = 120.0, names: tuple = ()):
    """Register a case; an exception it raises is ``as intended`` when it says ``names``."""
    def register(function):
        CASES[function.__name__[len("case_"):]] = (function, limit_s, names)
        return function
    return register


# ------------------------------------------------------------------------------ helpers
def _killer_class():
    from controllers.baselines import RuleBasedController

    class KillsItsProcess(RuleBasedController):
        """Rule-based, except that its process dies at reset on DOOMED_SEED."""
        name = "killer"
        how = "exit"

        def reset(self, spec, model=None, seed=None):
            if seed == DOOMED_SEED:
                if self.how == "segfault":
                    ctypes.string_at(0)
                os._exit(3)
            super().reset(spec, model, seed)

    KillsItsProcess.__module__ = "__main__"     # picklable by reference in forked workers
    KillsItsProcess.__qualname__ = "KillsItsProcess"
    globals()["KillsItsProcess"] = KillsItsProcess
    return KillsItsProcess


def _sixteen_with_a_killer(work: Path):
    from concurrent.futures import ProcessPoolExecutor

    import toolkit
    grid = {"controllers": [_killer_class()()], "scenarios": [DAY], "seeds": list(range(16))}
    with ProcessPoolExecutor(2) as pool:
        results = toolkit.sweep(grid, work / "store", executor=pool, progress=False,
                                raise_on_error=False)
    return grid, results


def _store_of_two(work: Path):
    import toolkit
    from toolkit.store import ResultStore
    grid = {"controllers": ["rule-based", "pid"], "scenarios": [DAY]}
    toolkit.sweep(grid, work / "store", progress=False)
    store = ResultStore(work / "store")
    keys = toolkit.Sweep(grid, work / "store").keys
    return grid, store, keys


def _damage_then_load(work: Path, damage) -> str:
    """Damage a store of two rollouts; ``Results.load`` must name the damaged file."""
    import toolkit
    grid, store, keys = _store_of_two(work)
    damage(store.rollouts, keys)
    try:
        loaded = toolkit.Results.load(work / "store")
    except Exception as exc:
        return "as intended" if keys[0] in str(exc) else "unnamed error"
    return "silent wrong" if len(loaded.table) else "results lost"


def _damage_then_sweep(work: Path, damage) -> str:
    """Damage a store of two rollouts; a sweep must run the damaged rollout again."""
    import toolkit
    grid, store, keys = _store_of_two(work)
    good = toolkit.Results.load(work / "store").table["energy_kwh"].tolist()
    damage(store.rollouts, keys)
    try:
        healed = toolkit.sweep(grid, work / "store", progress=False)
        again = toolkit.Results.load(work / "store").table["energy_kwh"].tolist()
    except Exception as exc:
        return "as intended" if keys[0] in str(exc) else "unnamed error"
    if sorted(healed.table["energy_kwh"]) == sorted(good) and again == good:
        return "as intended"
    return "silent wrong"


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _swap(a: Path, b: Path) -> None:
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)


def _edit_kpi(path: Path) -> None:
    record = json.loads(path.read_text())
    record["row"]["energy_kwh"] *= 0.5
    path.write_text(json.dumps(record))


CORRUPTIONS = {
    "truncated_record": lambda d, k: _truncate(d / f"{k[0]}.json"),
    "record_not_json_object": lambda d, k: (d / f"{k[0]}.json").write_text("[1]"),
    "edited_kpi": lambda d, k: _edit_kpi(d / f"{k[0]}.json"),
    "swapped_records": lambda d, k: _swap(d / f"{k[0]}.json", d / f"{k[1]}.json"),
    "truncated_trajectory": lambda d, k: _truncate(d / f"{k[0]}.npz"),
    "swapped_trajectories": lambda d, k: _swap(d / f"{k[0]}.npz", d / f"{k[1]}.npz"),
    "missing_trajectory": lambda d, k: (d / f"{k[0]}.npz").unlink(),
}

for _name, _damage in CORRUPTIONS.items():
    def _load(work, damage=_damage):
        return _damage_then_load(work, damage)

    def _heal(work, damage=_damage):
        return _damage_then_sweep(work, damage)
    CASES[f"store_{_name}_load"] = (_load, 120.0, ())
    CASES[f"store_{_name}_sweep"] = (_heal, 120.0, ())


def _official_model():
    from plants.datacenter.building import build_official_epjson
    from plants.datacenter.eplus import engine_version
    return build_official_epjson(engine_version())


def _segfaulting_model(work: Path) -> Path:
    """The official building without the ``LIGHTS-1`` schedule that its lights still name:
    plain EnergyPlus 25.2 dies of SIGSEGV on it."""
    model = _official_model()
    del model["Schedule:Compact"]["LIGHTS-1"]
    path = work / "crafted.epJSON"
    path.write_text(json.dumps(model))
    return path


def _leftover_folders(root: Path) -> list:
    return sorted(p.name for p in root.iterdir() if p.name.startswith("toolkit-"))


# ------------------------------------------------------------------------ 1. isolation
@case(limit_s=300)
def case_pool_worker_dies_in_1_of_16(work):
    grid, results = _sixteen_with_a_killer(work)
    from toolkit.store import ResultStore
    stored = len(ResultStore(work / "store").keys())
    if stored < 15:
        return "results lost"
    message = " ".join(results.errors.values())
    named = f"seed {DOOMED_SEED}" in message and "BrokenProcessPool" not in message
    return "as intended" if named else "unnamed error"


@case(limit_s=400)
def case_pool_rerun_makes_progress(work):
    from concurrent.futures import ProcessPoolExecutor

    import toolkit
    from toolkit.store import ResultStore
    grid, _ = _sixteen_with_a_killer(work)
    with ProcessPoolExecutor(2) as pool:
        toolkit.sweep(grid, work / "store", executor=pool, progress=False,
                      raise_on_error=False)
    return "as intended" if len(ResultStore(work / "store").keys()) == 15 else "results lost"


@case(limit_s=300)
def case_cli_jobs_1_segfaulting_building(work):
    model = _segfaulting_model(work)
    grid = work / "grid.yaml"
    grid.write_text(json.dumps({"plant": "datacenter-eplus", "controllers": ["rule-based"],
                                "scenarios": [{"city": "SF", "days": 1,
                                               "plant_options": {"model": str(model)}}]}))
    env = {**os.environ, "TMPDIR": str(work)}
    proc = subprocess.run([sys.executable, "-m", "toolkit", "sweep", "--grid", str(grid),
                           "--store", str(work / "store"), "--jobs", "1", "--no-progress"],
                          capture_output=True, text=True, env=env, timeout=280)
    if proc.returncode < 0 or proc.returncode > 128:
        return "crash"
    if _leftover_folders(work):
        return "silent wrong"
    named = "EnergyPlusError" in proc.stderr and "SIGSEGV" in proc.stderr
    return "as intended" if proc.returncode == 1 and named else "unnamed error"


@case(limit_s=300)
def case_api_segfaulting_building(work):
    import plants
    tempfile.tempdir = str(work)
    env = plants.make("datacenter-eplus", model=str(_segfaulting_model(work)), days=1)
    try:
        env.reset(seed=0)
        env.close()
    except Exception as exc:
        left = _leftover_folders(work)
        if left:
            return "silent wrong"
        return "as intended" if "SIGSEGV" in str(exc) else "unnamed error"
    return "silent wrong"


# ----------------------------------------------------------------------- 2. checkpoints
class _WritesMarker:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "the checkpoint ran code"))


def _load_checkpoint(work: Path, path: Path) -> str:
    from controllers.neural.mbrl import MBRLController
    marker = work / "marker"
    try:
        MBRLController.load(path)
    except Exception as exc:
        if marker.exists():
            return "silent wrong"
        return "as intended" if str(path) in str(exc) or path.name in str(exc) \
            else "unnamed error"
    return "silent wrong"


@case()
def case_checkpoint_plain_pickle_runs_code(work):
    path = work / "crafted.ckpt"
    path.write_bytes(pickle.dumps(_WritesMarker(work / "marker")))
    return _load_checkpoint(work, path)


@case()
def case_checkpoint_torch_file_runs_code(work):
    import torch
    path = work / "crafted.pt"
    torch.save({"controller": _WritesMarker(work / "marker")}, path)
    return _load_checkpoint(work, path)


@case()
def case_checkpoint_truncated(work):
    path = work / "controller.ckpt"
    _saved_checkpoint(path)
    _truncate(path)
    return _load_checkpoint(work, path)


#: A small MBRL controller (the sizes of tests/test_checkpoint.py).
SMALL_MBRL = dict(init_steps=96 * 2, epochs=2, candidates=128, window=5, horizon=3, hidden=8,
                  dataset_days=3, retrain_every_days=1, device="cpu", threads=1)


def _saved_checkpoint(path: Path) -> None:
    import toolkit
    from controllers.neural.mbrl import MBRLController
    controller = MBRLController(**SMALL_MBRL)
    toolkit.rollout("datacenter", controller, toolkit.Scenario(city="SF", days=3))
    controller.save(path)


# ---------------------------------------------------------------------------- 3. store
@case()
def case_store_records_are_strict_json(work):
    grid, store, keys = _store_of_two(work)

    def refuse(constant):
        raise ValueError(constant)
    try:
        for key in keys:
            json.loads((store.rollouts / f"{key}.json").read_text(), parse_constant=refuse)
    except ValueError:
        return "silent wrong"
    return "as intended"


@case()
def case_store_two_code_versions_load(work):
    import toolkit
    grid = {"controllers": ["rule-based"], "scenarios": [DAY]}
    toolkit.sweep(grid, work / "store", progress=False, code_version="old")
    toolkit.sweep(grid, work / "store", progress=False, code_version="new")
    try:
        table = toolkit.Results.load(work / "store").table
    except Exception:
        return "unnamed error"
    return "as intended" if sorted(table.get("code_version", [])) == ["new", "old"] \
        else "silent wrong"


@case()
def case_store_files_group_readable(work):
    grid, store, keys = _store_of_two(work)
    modes = [(store.rollouts / f"{k}.json").stat().st_mode for k in keys]
    return "as intended" if all(m & 0o040 for m in modes) else "silent wrong"


# ----------------------------------------------------------------------------- 4. keys
def _keys_of(grids) -> int:
    import toolkit
    keys = set()
    for grid in grids:
        keys.update(toolkit.Sweep(grid, tempfile.mkdtemp()).keys)
    return len(keys)


@case()
def case_key_days_1_and_1_0(work):
    grids = [{"controllers": ["pid"], "scenarios": [{"city": "SF", "days": d}]}
             for d in (1, 1.0)]
    return "as intended" if _keys_of(grids) == 1 else "silent wrong"


@case()
def case_key_scenario_object_and_yaml_number(work):
    import toolkit
    grids = [{"controllers": ["pid"], "scenarios": [toolkit.Scenario(city="SF", days=7.0)]},
             {"controllers": ["pid"], "scenarios": [{"city": "SF", "days": 7}]}]
    return "as intended" if _keys_of(grids) == 1 else "silent wrong"


@case()
def case_key_nan_option(work):
    import toolkit
    grid = {"controllers": [{"name": "pid", "options": {"kp": float("nan")}}],
            "scenarios": [DAY]}
    try:
        toolkit.Sweep(grid, work / "store")
    except Exception as exc:
        return "as intended" if "nan" in str(exc).lower() else "unnamed error"
    return "silent wrong"


# ---------------------------------------------------------------------------- 5. seeds
def _scenario_refused(**fields) -> str:
    import toolkit
    try:
        toolkit.Scenario(city="SF", days=1, **fields)
    except Exception as exc:
        return "as intended" if "seed" in str(exc) else "unnamed error"
    return "silent wrong"


@case()
def case_seed_negative(work):
    return _scenario_refused(seed=-1)


@case()
def case_seed_fractional(work):
    return _scenario_refused(seed=1.5)


@case()
def case_seed_bad_one_among_good_loses_nothing(work):
    import toolkit
    try:
        scenarios = [toolkit.Scenario(city="SF", days=1, seed=s) for s in (0, -1)]
    except Exception:
        return "as intended"                      # refused before anything ran
    try:
        results = toolkit.compare("datacenter", ["rule-based"], scenarios, progress=False,
                                  raise_on_error=False)
    except Exception:
        return "results lost"
    return "as intended" if len(results.table) == 1 else "silent wrong"


# --------------------------------------------------------------------------- 6. limits
@case(limit_s=60, names=("alias", "expand"))
def case_yaml_alias_bomb(work):
    from toolkit.sweep import load_grid
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    lines += ["controllers: [{name: pid, grid: {kp: *a8}}]", "scenarios: [{days: 1}]"]
    path = work / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    import toolkit
    toolkit.Sweep(load_grid(path), work / "store")
    return "silent wrong"


@case(limit_s=120, names=("rollouts",))
def case_grid_of_a_million(work):
    import toolkit
    grid = {"controllers": [{"name": "pid", "grid": {"kp": list(range(1000))}}],
            "scenarios": [DAY], "seeds": list(range(1000))}
    toolkit.Sweep(grid, work / "store")
    return "silent wrong"


@case(names=("duplicate",))
def case_yaml_duplicate_keys(work):
    from toolkit.sweep import load_grid
    path = work / "grid.yaml"
    path.write_text("controllers: [pid]\ncontrollers: [rule-based]\nscenarios: [{days: 1}]\n")
    load_grid(path)
    return "silent wrong"


# ---------------------------------------------------------------- 7. validation first
def _cli(work: Path, *args, timeout: float = 100) -> subprocess.CompletedProcess:
    env = {**os.environ, "TMPDIR": str(work)}
    return subprocess.run([sys.executable, "-m", "toolkit", *args], capture_output=True,
                          text=True, env=env, timeout=timeout)


def _cli_refuses(proc, words: str) -> str:
    if proc.returncode < 0:
        return "crash"
    if proc.returncode == 2 and "error:" in proc.stderr and words in proc.stderr \
            and "Traceback" not in proc.stderr:
        return "as intended"
    return "unnamed error" if proc.returncode else "silent wrong"


@case()
def case_cli_out_unwritable(work):
    start = time.perf_counter()
    proc = _cli(work, "compare", "--days", "1", "--controllers", "pid", "--out", "/dev/null/x",
                "--no-progress")
    verdict = _cli_refuses(proc, "/dev/null/x")
    if verdict != "as intended" and proc.returncode and time.perf_counter() - start > 20:
        return "results lost"                      # it failed after the work
    return verdict


@case()
def case_cli_jobs_0(work):
    return _cli_refuses(_cli(work, "compare", "--jobs", "0", "--days", "1", "--controllers",
                             "pid", "--out", str(work / "out"), "--no-progress"), "--jobs")


@case()
def case_cli_seeds_not_numbers(work):
    return _cli_refuses(_cli(work, "compare", "--seeds", "a", "--out", str(work / "out")),
                        "--seeds")


@case(names=("checkpoint",))
def case_checkpoint_option_is_a_folder(work):
    import controllers
    controllers.make("mbrl", checkpoint=str(work))
    return "silent wrong"


def _action_refused(action) -> str:
    import numpy as np

    import plants
    env = plants.make("datacenter", days=1)
    env.reset(seed=0)
    try:
        env.step(np.array(action, dtype=object) if any(isinstance(a, str) for a in action)
                 else np.array(action))
    except Exception as exc:
        return "as intended" if "action" in str(exc) else "unnamed error"
    return "silent wrong"


@case()
def case_action_strings(work):
    return _action_refused(["16", "16", "7", "7"])


@case()
def case_action_booleans(work):
    return _action_refused([True, True, True, True])


@case()
def case_action_complex(work):
    return _action_refused([16 + 1j, 16, 7, 7])


@case(names=("keep_output",))
def case_switch_option_string(work):
    import plants
    plants.make("datacenter-eplus", days=1, keep_output="no")
    return "silent wrong"


# ------------------------------------------------------------------ 8. clean-up on signals
@case(limit_s=200)
def case_sigterm_during_energyplus_leaves_no_folder(work):
    import signal
    env = {**os.environ, "TMPDIR": str(work)}
    proc = subprocess.Popen([sys.executable, "-m", "toolkit", "compare", "--plant",
                             "datacenter-eplus", "--days", "60", "--controllers", "rule-based",
                             "--out", str(work / "out"), "--no-progress"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not list(work.glob("toolkit-eplus*")):
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            raise RuntimeError("EnergyPlus's folder never appeared; the case did not run")
        time.sleep(0.05)
    time.sleep(1.0)                                # EnergyPlus is running now
    proc.send_signal(signal.SIGTERM)
    proc.wait(60)
    time.sleep(0.5)
    return "silent wrong" if list(work.glob("toolkit-*")) else "as intended"


@case(limit_s=200)
def case_ctrl_c_during_start_up_leaves_no_folder(work):
    import signal
    env = {**os.environ, "TMPDIR": str(work)}
    code = ("import plants, tempfile; env = plants.make('datacenter-eplus', days=30); "
            "print('ready', flush=True); env.reset(seed=0); env.close()")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    proc.stdout.readline()
    deadline = time.monotonic() + 60
    while not list(work.glob("toolkit-eplus*")):   # the start-up has begun
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            raise RuntimeError("EnergyPlus's folder never appeared; the case did not run")
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    proc.wait(60)
    time.sleep(0.5)
    return "silent wrong" if list(work.glob("toolkit-*")) else "as intended"


# ------------------------------------------------------------------------------ runner
def _run_case(name: str, work: Path) -> str:
    function, _, names = CASES[name]
    try:
        verdict = function(work)
    except Exception as exc:
        text = f"{type(exc).__name__}: {exc}"
        verdict = "as intended" if names and any(w in text for w in names) \
            else "unnamed error"
        print(text[:300], file=sys.stderr)
    return verdict


def _probe(name: str, limit_s: float) -> tuple[str, float]:
    with tempfile.TemporaryDirectory(prefix="probe-") as folder:
        start = time.perf_counter()
        try:
            proc = subprocess.run([sys.executable, __file__, "--one", name, "--work", folder],
                                  capture_output=True, text=True, timeout=limit_s)
        except subprocess.TimeoutExpired:
            return "hang", time.perf_counter() - start
        wall = time.perf_counter() - start
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("VERDICT ")]
        if proc.returncode != 0 or not lines:
            return "crash", wall
        return lines[-1][len("VERDICT "):], wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="", help="run only cases whose name contains this")
    parser.add_argument("--label", default="this checkout", help="name of the column")
    parser.add_argument("--json", default=None, help="also write the verdicts to this file")
    parser.add_argument("--results", nargs="?", default=None, metavar="PATH",
                        const=str(Path(__file__).resolve().parent / "results" / "fault_probe.json"),
                        help="write this label's column into the results file (default path: "
                             "benchmarks/results/fault_probe.json)")
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--work", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print("VERDICT " + _run_case(args.one, Path(args.work)), flush=True)
        return
    import toolkit
    print(f"probing toolkit from {Path(toolkit.__file__).parent.parent}")
    verdicts = {}
    for name, (_, limit_s, _) in CASES.items():
        if args.cases in name:
            verdicts[name], wall = _probe(name, limit_s)
            print(f"  {name:<52} {verdicts[name]:<14} {wall:6.1f} s", flush=True)
    counts = {o: sum(v == o for v in verdicts.values()) for o in OUTCOMES}
    print(f"\n{args.label}: {len(verdicts)} cases; " +
          ", ".join(f"{o} {n}" for o, n in counts.items()))
    if args.json:
        Path(args.json).write_text(json.dumps({"label": args.label, "verdicts": verdicts,
                                               "counts": counts}, indent=1))
    if args.results:
        _write_results(Path(args.results), args, counts)


#: The rows of the results file: each outcome with what it covers.
RESULT_ROWS = {"as intended": "as intended (named refusal, local fault, healed store)",
               "unnamed error": "unnamed error",
               "silent wrong": "silent wrong (wrong data, code run from a file, duplicate key, "
                               "folder left)",
               "crash": "crash (the process died)", "hang": "hang", "results lost": "results lost"}


def _write_results(path: Path, args, counts: dict) -> None:
    """This run's counts as the ``args.label`` column of the results file at ``path``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from render_readme import write_results
    columns, old, notes = ["outcome", args.label], {}, ""
    if path.exists():                  # keep the other labels' columns (an older checkout's)
        previous = json.loads(path.read_text(encoding="utf-8"))
        table = previous["table"]
        for j, label in enumerate(table["columns"][1:], start=1):
            if label != args.label:
                old[label] = {row[0]: row[j] for row in table["rows"]}
        columns = ["outcome", *old, args.label]
        if old:
            kept = previous.get("kept_from") or previous["provenance"]["source"]
            notes = (f"Column(s) {', '.join(old)} kept from the previous results file, whose "
                     f"source was: {kept}.")
    rows = [[text, *(old[label].get(text, "–") for label in old), counts[outcome]]
            for outcome, text in RESULT_ROWS.items()]
    command = "python benchmarks/fault_probe.py" + (f" --cases {args.cases}" if args.cases
                                                    else "")
    write_results("fault_probe", order=60, section="Sweeps and faults", title="The fault probe",
                  command=command, columns=columns, rows=rows, path=path,
                  description=f"{sum(counts.values())} cases, each in its own process under a "
                  "time limit; a column per checkout probed (`--label`; an older checkout "
                  "runs with its tree first on `PYTHONPATH`, as the script's docstring shows):",
                  notes=notes)


if __name__ == "__main__":
    main()
