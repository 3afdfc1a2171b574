"""Sweeps: grids, the result store, resuming after SIGKILL, dask, progress and the CLI."""
import json
import logging
import os
import signal
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
import pytest

import toolkit
from toolkit import store as store_module
from toolkit.metrics import TIMING_COLUMNS
from toolkit.store import ResultStore, source_hash, task_key
from toolkit.sweep import expand_grid, load_grid

DAY = {"city": "SF", "days": 1}
GRID = {"controllers": ["rule-based", {"name": "pid", "grid": {"kp": [0.3, 0.6]}}],
        "scenarios": [DAY], "seeds": [0, 1]}


def assert_same_results(a, b):
    """Equal KPIs and trajectories, bit for bit, apart from wall-clock timings."""
    pd.testing.assert_frame_equal(a.table.drop(columns=list(TIMING_COLUMNS), errors="ignore"),
                                  b.table.drop(columns=list(TIMING_COLUMNS), errors="ignore"), check_exact=True)
    pd.testing.assert_frame_equal(a.trajectories.drop(columns="decision_ms"),
                                  b.trajectories.drop(columns="decision_ms"), check_exact=True)


# ------------------------------------------------------------------------------------ grids
def test_grid_expands_plants_controllers_options_scenarios_and_seeds():
    grid = {"plant": "datacenter",
            "controllers": ["rule-based",
                            {"name": "constant", "label": "fixed",
                             "options": {"action": [18, 18, 7, 7]}},
                            {"name": "pid", "options": {"ki": 0.3},
                             "grid": {"kp": [0.3, 0.6], "kd": [0.0, 0.1]}}],
            "scenarios": [DAY, {"days": 1, "grid": {"city": ["Chicago", "Golden"]}}],
            "seeds": [0, 5]}
    tasks = expand_grid(grid)
    assert len(tasks) == 3 * 2 * 6            # scenarios × seeds × controllers
    labels = list(dict.fromkeys(t.label for t in tasks))
    assert labels == ["rule-based", "fixed", "pid kp=0.3 kd=0.0", "pid kp=0.3 kd=0.1",
                      "pid kp=0.6 kd=0.0", "pid kp=0.6 kd=0.1"]
    scenarios = list(dict.fromkeys(t.scenario.name for t in tasks))
    assert scenarios == ["SF d0+1 s0", "SF d0+1 s5", "Chicago d0+1 s0", "Chicago d0+1 s5",
                         "Golden d0+1 s0", "Golden d0+1 s5"]
    pid = next(t for t in tasks if t.label == "pid kp=0.6 kd=0.1")
    assert pid.controller == "pid" and pid.controller_options == {"ki": 0.3, "kp": 0.6,
                                                                   "kd": 0.1}
    assert {t.scenario.seed for t in tasks} == {0, 5}


def test_grid_over_unnamed_scenario_fields_gets_distinct_labels():
    grid = {"controllers": ["pid"],
            "scenarios": [{"days": 1, "city": "SF",
                           "grid": {"plant_options": [{"load_noise": 0.0},
                                                      {"load_noise": 0.05}]}},
                          {"days": 1, "label": "hot", "grid": {"city": ["Golden"]}}],
            "seeds": [0, 1]}
    names = [t.scenario.name for t in expand_grid(grid)]
    assert names == ['SF d0+1 s0 plant_options={"load_noise":0.0}',
                     'SF d0+1 s1 plant_options={"load_noise":0.0}',
                     'SF d0+1 s0 plant_options={"load_noise":0.05}',
                     'SF d0+1 s1 plant_options={"load_noise":0.05}',
                     "hot s0 city=Golden", "hot s1 city=Golden"]
    assert [t.scenario.seed for t in expand_grid(grid)] == [0, 1] * 3


@pytest.mark.parametrize("grid, error, match", [
    ({"controllers": ["pid"], "scenario": [DAY]}, ValueError, r"unknown key\(s\) \['scenario'\]"),
    ({"scenarios": [DAY]}, ValueError, "'controllers' is required"),
    ({"controllers": []}, ValueError, "non-empty list"),
    ({"controllers": [{"name": "pid", "grid": {"kp": 0.3}}]}, ValueError,
     "grid values are non-empty lists"),
    ({"controllers": [{"name": "pid", "option": {"kp": 0.3}}]}, ValueError,
     r"controllers\[0\]: unknown key\(s\) \['option'\]"),
    ({"controllers": [{"name": "pid", "options": {"kp": 1}, "grid": {"kp": [1, 2]}}]},
     ValueError, "both in 'options' and in 'grid'"),
    ({"controllers": [{"name": "pid", "grid": {"kq": [1]}}]}, TypeError, "unknown option"),
    ({"controllers": ["magic"]}, ValueError, "unknown controller 'magic'"),
    ({"controllers": ["pid", "pid"]}, ValueError, "appears twice"),
    ({"controllers": ["pid"], "scenarios": [{"town": "SF"}]}, ValueError,
     r"scenarios\[0\]: unknown key\(s\) \['town'\]"),
    ({"controllers": ["pid"], "scenarios": [{"city": "Mars", "days": 1}]}, ValueError,
     "unknown city"),
    ({"controllers": ["pid"], "scenarios": [{"seed": 3, "days": 1}], "seeds": [0, 1]},
     ValueError, "seeds in one place"),
    ({"controllers": ["pid"], "seeds": [0.5]}, ValueError, "list of non-negative integers"),
    ({"controllers": ["pid"], "seeds": [-1]}, ValueError, "list of non-negative integers"),
    ({"controllers": ["pid"], "scenarios": [{"days": 0}]}, ValueError,
     r"scenarios\[0\]: Scenario.days must be positive"),
    ({"plant": "greenhouse", "controllers": ["pid"]}, ValueError, "unknown plant"),
    ({"plant": ["datacenter", "datacenter"], "controllers": ["pid"]}, ValueError,
     "plants must be distinct"),
])
def test_grid_errors_name_the_problem(grid, error, match):
    with pytest.raises(error, match=match):
        expand_grid(grid)


def test_load_grid_reads_yaml_and_rejects_what_is_not_a_grid(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text("controllers:\n  - rule-based\n  - name: pid\n    grid: {kp: [0.3, 0.6]}\n"
                    "scenarios:\n  - {city: SF, days: 1}\nseeds: [0, 1]\n")
    assert load_grid(path) == GRID
    path.write_text("- just\n- a list\n")
    with pytest.raises(ValueError, match="is a mapping"):
        load_grid(path)
    path.write_text("controllers: [pid\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_grid(path)


# ------------------------------------------------------------------------------------ keys
def test_keys_cover_everything_that_determines_a_rollout():
    base = expand_grid({"controllers": [{"name": "pid", "options": {"kp": 0.3}}],
                        "scenarios": [DAY]})[0]
    key = task_key(base, "v1")
    assert task_key(expand_grid({"controllers": [{"name": "pid", "options": {"kp": 0.3}}],
                                 "scenarios": [DAY]})[0], "v1") == key
    variants = [
        {"controllers": [{"name": "pid", "options": {"kp": 0.4}}], "scenarios": [DAY]},
        {"controllers": [{"name": "pid", "options": {"kp": 0.3}}],
         "scenarios": [{**DAY, "seed": 1}]},
        {"controllers": [{"name": "pid", "options": {"kp": 0.3}}],
         "scenarios": [{**DAY, "start_day": 1}]},
        {"controllers": [{"name": "pid", "options": {"kp": 0.3}}],
         "scenarios": [{**DAY, "plant_options": {"load_noise": 0.0}}]},
        {"controllers": [{"name": "pid", "label": "other", "options": {"kp": 0.3}}],
         "scenarios": [DAY]},
    ]
    keys = {task_key(expand_grid(g)[0], "v1") for g in variants}
    assert len(keys) == len(variants) and key not in keys
    assert task_key(base, "v2") != key


def test_source_hash_follows_file_contents_not_caches_or_location(tmp_path):
    for where in ("a", "b"):
        pkg = tmp_path / where / "toolkit"
        (pkg / "__pycache__").mkdir(parents=True)
        (pkg / "x.py").write_text("X = 1\n")
    first = source_hash([tmp_path / "a" / "toolkit"])
    assert source_hash([tmp_path / "b" / "toolkit"]) == first
    (tmp_path / "a" / "toolkit" / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"junk")
    assert source_hash([tmp_path / "a" / "toolkit"]) == first
    (tmp_path / "a" / "toolkit" / "x.py").write_text("X = 2\n")
    assert source_hash([tmp_path / "a" / "toolkit"]) != first


def test_code_version_is_the_package_version_and_a_hash_of_the_sources():
    from importlib.metadata import version
    cv = store_module.code_version()
    assert cv.startswith(version("hvac-control-toolkit") + "+")
    assert len(cv.split("+")[1]) == 12


def test_controller_objects_are_keyed_by_their_state_and_factories_by_their_name():
    from controllers.baselines import ConstantController
    tasks = expand_grid({"controllers": [ConstantController(action=[18, 18, 7, 7])],
                         "scenarios": [DAY]})
    other = expand_grid({"controllers": [ConstantController(action=[19, 18, 7, 7])],
                         "scenarios": [DAY]})
    assert task_key(tasks[0], "v") != task_key(other[0], "v")
    named = toolkit.RolloutTask(plant_factory, "pid", {}, "pid", toolkit.Scenario(days=1))
    assert task_key(named, "v") == task_key(
        toolkit.RolloutTask(plant_factory, "pid", {}, "pid", toolkit.Scenario(days=1)), "v")
    assert store_module.describe_task(named)["plant"] == {"factory":
                                                          "test_sweep:plant_factory"}
    nameless = toolkit.RolloutTask(lambda **kw: None, "pid", {}, "pid", toolkit.Scenario(days=1))
    with pytest.raises(TypeError, match="module-level"):
        task_key(nameless, "v")


def plant_factory(**kwargs):
    import plants
    return plants.make("datacenter", **kwargs)


# ----------------------------------------------------------------------------------- store
def test_sweep_stores_every_rollout_and_a_rerun_runs_nothing(tmp_path):
    plan = toolkit.Sweep(GRID, tmp_path / "store")
    assert len(plan.tasks) == 6 and plan.pending() == plan.keys
    first = plan.run(progress=False)
    assert plan.ran and sorted(plan.ran) == sorted(plan.keys) and plan.reused == []
    assert sorted(ResultStore(tmp_path / "store").keys()) == sorted(plan.keys)
    # the same results as compare() on the same tasks
    direct = toolkit.compare("datacenter", {t.label: (t.controller, t.controller_options)
                                            for t in plan.tasks[:3]},
                             [toolkit.Scenario(city="SF", days=1, seed=s) for s in (0, 1)],
                             progress=False)
    assert_same_results(first, direct)

    again = toolkit.Sweep(GRID, tmp_path / "store")
    assert again.pending() == []
    second = again.run(progress=False)
    assert again.ran == [] and again.reused == again.keys
    assert_same_results(first, second)
    loaded = toolkit.Results.load(tmp_path / "store")          # a store, read as Results
    order = first.table.sort_values(["plant", "scenario", "controller"]).index
    assert set(loaded.table.pop("code_version")) == {plan.code_version}
    pd.testing.assert_frame_equal(loaded.table, first.table.loc[order].reset_index(drop=True))
    assert len(loaded.trajectories) == 6 * 96


def test_a_grown_grid_runs_only_the_new_rollouts(tmp_path):
    small = {"controllers": ["rule-based"], "scenarios": [DAY], "seeds": [0]}
    toolkit.sweep(small, tmp_path, progress=False)
    plan = toolkit.Sweep({**small, "seeds": [0, 1]}, tmp_path)
    plan.run(progress=False)
    assert len(plan.ran) == 1 and len(plan.reused) == 1
    assert plan.tasks[plan.keys.index(plan.ran[0])].scenario.seed == 1


def test_store_round_trips_a_trajectory_bit_for_bit(tmp_path):
    store = ResultStore(tmp_path)
    traj = pd.DataFrame({"step": np.arange(4), "x": [0.1, np.nan, np.inf, -1e-300],
                         "flag": [True, False, True, False],
                         "phase": ["train"] * 2 + ["score"] * 2})
    row = {"plant": "p", "scenario": "s", "controller": "c", "pue": float("nan"), "n": 3}
    store.put("0" * 32, {"what": "test"}, "v", row, traj)
    pd.testing.assert_frame_equal(store.trajectory("0" * 32), traj, check_exact=True)
    back = store.row("0" * 32)
    assert np.isnan(back.pop("pue")) and back == {k: v for k, v in row.items() if k != "pue"}
    with pytest.raises(TypeError, match="neither numbers nor strings"):
        store.put("1" * 32, {}, "v", row, pd.DataFrame({"obj": [object()]}))
    assert "1" * 32 not in store


def test_a_write_that_dies_leaves_no_record_and_leftovers_are_ignored(tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    traj = pd.DataFrame({"step": np.arange(3), "x": [1.0, 2.0, 3.0]})

    def dies(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", dies)
    with pytest.raises(OSError, match="disk full"):
        store.put("a" * 32, {}, "v", {"plant": "p"}, traj)
    monkeypatch.undo()
    assert list(store.rollouts.iterdir()) == []             # no record, no temporary file
    # what a kill between the two renames, or inside a write, leaves behind:
    (store.rollouts / ("b" * 32 + ".npz")).write_bytes(b"half a trajectory")
    (store.rollouts / (".%s.json.x.tmp" % ("c" * 32))).write_text("{")
    assert store.keys() == [] and "b" * 32 not in store
    store.put("b" * 32, {}, "v", {"plant": "p"}, traj)       # the orphan is overwritten
    pd.testing.assert_frame_equal(store.trajectory("b" * 32), traj)


def test_store_refuses_other_directories_and_formats(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a rollout store"):
        ResultStore(tmp_path / "nothing", create=False)
    (tmp_path / "toolkit-store.json").write_text(json.dumps({"format": "other", "version": 1}))
    with pytest.raises(ValueError, match="not a store this toolkit reads"):
        ResultStore(tmp_path)


def test_results_from_a_store_with_two_code_versions_tell_them_apart(tmp_path):
    small = {"controllers": ["rule-based"], "scenarios": [DAY]}
    toolkit.sweep(small, tmp_path, progress=False, code_version="old")
    toolkit.sweep(small, tmp_path, progress=False, code_version="new")
    assert ResultStore(tmp_path).code_versions() == {"old": 1, "new": 1}
    both = toolkit.Results.load(tmp_path)
    assert list(both.table["code_version"]) == ["new", "old"]
    assert list(both.trajectories.groupby("code_version").size()) == [96, 96]
    one = toolkit.Results.from_store(tmp_path, code_version="new", trajectories=False)
    assert list(one.table["controller"]) == ["rule-based"] and one.trajectories.empty


# ------------------------------------------------------------------------- killed and resumed
KILL_GRID = {"controllers": ["pid", "rule-based"], "scenarios": [{"city": "SF", "days": 14}],
             "seeds": [0, 1, 2, 3, 4, 5]}
SWEEP_SCRIPT = """
import json, logging, sys
import toolkit
logging.basicConfig(stream=sys.stdout, level=logging.WARNING, format="%(message)s")
logging.getLogger("toolkit.sweep").setLevel(logging.DEBUG)
toolkit.sweep(json.loads(sys.argv[1]), sys.argv[2], progress=False, code_version="kill-test")
print("finished")
"""


def test_a_sigkilled_sweep_loses_only_the_rollout_in_flight_and_resumes(tmp_path):
    store_dir = tmp_path / "store"
    proc = subprocess.Popen([sys.executable, "-u", "-c", SWEEP_SCRIPT, json.dumps(KILL_GRID),
                             str(store_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    logged = []
    try:
        for line in proc.stdout:             # "stored <key>: ..." after each rollout is stored
            if line.startswith("stored "):
                logged.append(line.split()[1].rstrip(":"))
            if len(logged) == 3:
                os.killpg(proc.pid, signal.SIGKILL)   # the sweep's whole process group
                break
    finally:
        if proc.poll() is None and len(logged) < 3:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    assert len(logged) == 3, proc.stderr.read()
    assert proc.returncode == -signal.SIGKILL

    store = ResultStore(store_dir, create=False)
    before = store.keys()
    assert set(logged) <= set(before)
    assert len(before) - len(logged) <= 1            # at most the one in flight got stored
    assert len(before) < 12                          # it was killed mid-run
    for key in before:                               # every stored rollout is whole
        assert len(store.trajectory(key)) == 14 * 96
    stamps = {k: (store.rollouts / f"{k}.json").stat().st_mtime_ns for k in before}

    plan = toolkit.Sweep(KILL_GRID, store_dir, code_version="kill-test")
    missing = plan.pending()
    assert sorted(missing) == sorted(set(plan.keys) - set(before))
    resumed = plan.run(progress=False)
    assert sorted(plan.ran) == sorted(missing) and sorted(plan.reused) == sorted(before)
    assert {k: (store.rollouts / f"{k}.json").stat().st_mtime_ns for k in before} == stamps

    uninterrupted = toolkit.sweep(KILL_GRID, tmp_path / "fresh", progress=False,
                                  code_version="kill-test")
    assert len(resumed.table) == 12
    assert_same_results(resumed, uninterrupted)


# ------------------------------------------------------------------------- executors
COMPARE = dict(plant="datacenter", controllers=["rule-based", "pid"],
               scenarios=[toolkit.Scenario(city="SF", days=1),
                          toolkit.Scenario(city="Chicago", days=1, seed=3)], progress=False)


def test_compare_and_sweep_on_dask_equal_the_sequential_run(tmp_path):
    from dask.distributed import Client, LocalCluster

    sequential = toolkit.compare(**COMPARE)
    reference = toolkit.sweep(GRID, tmp_path / "sequential", progress=False)
    grid_file = tmp_path / "grid.yaml"
    grid_file.write_text(json.dumps(GRID))            # JSON is YAML
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        executor = client.get_executor()
        on_dask = toolkit.compare(**COMPARE, executor=executor)
        plan = toolkit.Sweep(GRID, tmp_path / "dask")
        swept = plan.run(executor=executor, progress=False)
        worker_pids = set(client.run(os.getpid).values())
        # the command line, given the scheduler's address as a user would
        cli = subprocess.run([sys.executable, "-m", "toolkit", "sweep", "--grid", str(grid_file),
                              "--store", str(tmp_path / "cli"), "--no-progress",
                              "--scheduler", cluster.scheduler_address],
                             capture_output=True, text=True, timeout=300)
    assert os.getpid() not in worker_pids and len(worker_pids) == 2
    assert_same_results(sequential, on_dask)
    assert sorted(plan.ran) == sorted(plan.keys)
    assert_same_results(reference, swept)
    assert cli.returncode == 0, cli.stderr
    assert "6 rollouts: 6 ran now" in cli.stdout
    assert_same_results(reference, toolkit.Sweep(GRID, tmp_path / "cli").run(progress=False))


def test_sweep_on_a_process_pool_equals_the_sequential_run(tmp_path):
    reference = toolkit.sweep(GRID, tmp_path / "sequential", progress=False)
    with ProcessPoolExecutor(2) as pool:
        parallel = toolkit.sweep(GRID, tmp_path / "pool", executor=pool, progress=False)
    assert_same_results(reference, parallel)


# ------------------------------------------------------------------------- progress and logs
def test_one_progress_bar_counts_rollouts_including_stored_ones(tmp_path, capsys):
    toolkit.sweep(GRID, tmp_path, progress=True)
    first = capsys.readouterr().err
    assert "sweep" in first and "6/6" in first and "rollouts/s" in first
    toolkit.sweep(GRID, tmp_path, progress=True)
    second = capsys.readouterr().err
    assert "6/6" in second and "6 from the store" in second


def test_long_rollouts_log_their_progress(monkeypatch, caplog):
    monkeypatch.setattr(sys.modules["toolkit.rollout"], "PROGRESS_LOG_S", 0.0)
    with caplog.at_level(logging.INFO, logger="toolkit.rollout"):
        toolkit.rollout("datacenter", "pid", toolkit.Scenario(city="SF", days=2))
    messages = [r.getMessage() for r in caplog.records]
    assert any("step 96/192 (50 %)" in m and "s left" in m for m in messages), messages
    assert any("step 192/192 (100 %)" in m for m in messages)
    assert any("finished 192 steps" in m for m in messages)


def test_a_worker_without_logging_shows_rollout_progress_on_stderr():
    script = ("import sys, toolkit\n"
              "sys.modules['toolkit.rollout'].PROGRESS_LOG_S = 0.0\n"
              "from toolkit.compare import run_task_in_worker\n"
              "task = toolkit.RolloutTask('datacenter', 'pid', {}, 'pid',\n"
              "                           toolkit.Scenario(city='SF', days=2))\n"
              "run_task_in_worker(task)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "toolkit.rollout [pid" in proc.stderr and "step 96/192" in proc.stderr


# ------------------------------------------------------------------------------- command line
def test_cli_sweep_runs_a_grid_file_and_resumes(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("controllers:\n  - rule-based\n  - name: pid\n    grid: {kp: [0.3, 0.6]}\n"
                    "scenarios:\n  - {city: SF, days: 1}\n")
    command = [sys.executable, "-m", "toolkit", "sweep", "--grid", str(grid),
               "--store", str(tmp_path / "store"), "--no-progress"]
    first = subprocess.run(command + ["--jobs", "2", "--out", str(tmp_path / "out")],
                           capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert "pid kp=0.6" in first.stdout and "3 rollouts: 3 ran now, 0 were in the store" in \
        first.stdout
    assert list(pd.read_csv(tmp_path / "out" / "kpis.csv")["controller"]) == [
        "rule-based", "pid kp=0.3", "pid kp=0.6"]
    second = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert "3 rollouts: 0 ran now, 3 were in the store, 0 failed" in second.stdout
    help_text = subprocess.run([sys.executable, "-m", "toolkit", "sweep", "--help"],
                               capture_output=True, text=True, timeout=60).stdout
    for option in ("--grid", "--store", "--jobs", "--scheduler", "--out"):
        assert option in help_text
    bad = tmp_path / "bad.yaml"
    bad.write_text("controllers: [{name: pid, grid: {kq: [1]}}]\n")
    proc = subprocess.run(command[:5] + [str(bad), "--store", str(tmp_path / "s2")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown option(s) ['kq']" in proc.stderr
    assert "Traceback" not in proc.stderr
