"""A rollout whose process dies fails alone (issue 13, finding 1).

The faults are real: ``os._exit`` and a segfault (a read of address 0 through ctypes), in a
controller that kills its process on one chosen scenario seed only.
"""
import ctypes
import faulthandler
import os
from concurrent.futures import ProcessPoolExecutor

import pytest

import toolkit
from controllers.baselines import RuleBasedController
from plants.child_process import how_it_ended
from toolkit.isolation import RolloutProcessDied

DOOMED_SEED = 5


class KillsItsProcess(RuleBasedController):
    """The rule-based controller, except that on ``DOOMED_SEED`` its process dies at reset."""

    name = "killer"

    def __init__(self, how: str = "exit", **options):
        super().__init__(**options)
        self.how = how

    def reset(self, spec, model=None, seed=None):
        if seed == DOOMED_SEED:
            if self.how == "segfault":
                faulthandler.disable()          # pytest's traceback dump would be noise here
                ctypes.string_at(0)
            if self.how == "raise":
                raise RuntimeError("a bug in the controller")
            os._exit(3)
        super().reset(spec, model, seed)


def _grid(seeds, how="exit"):
    return {"plant": "datacenter", "controllers": [KillsItsProcess(how)],
            "scenarios": [{"city": "SF", "days": 1}], "seeds": list(seeds)}


@pytest.mark.parametrize("run_on", ["pool", "jobs"])
def test_one_dying_rollout_of_sixteen_fails_alone_and_a_rerun_makes_progress(tmp_path, run_on):
    grid = _grid(range(16))
    plan = toolkit.Sweep(grid, tmp_path / "store")

    def run():
        if run_on == "pool":
            with ProcessPoolExecutor(2) as pool:
                return plan.run(pool, progress=False, raise_on_error=False)
        return plan.run(jobs=2, progress=False, raise_on_error=False)

    results = run()
    assert len(results.table) == 15 and len(plan.ran) == 15
    assert list(results.errors) == [("datacenter", f"SF d0+1 s{DOOMED_SEED}", "killer")]
    message = next(iter(results.errors.values()))
    assert "RolloutProcessDied" in message and "exited with status 3" in message
    assert f"seed {DOOMED_SEED}" in message and "'killer'" in message
    again = run()                       # the culprit alone runs again; nothing else is lost
    assert len(plan.reused) == 15 and plan.ran == [] and len(again.table) == 15


def test_a_segfault_with_one_job_is_reported_not_fatal():
    scenarios = [toolkit.Scenario(city="SF", days=1, seed=s) for s in (DOOMED_SEED, 0)]
    results = toolkit.compare("datacenter", {"killer": KillsItsProcess("segfault")}, scenarios,
                              jobs=1, progress=False, raise_on_error=False)
    assert results.table["scenario"].tolist() == ["SF d0+1 s0"]
    message = results.errors[("datacenter", f"SF d0+1 s{DOOMED_SEED}", "killer")]
    assert "SIGSEGV" in message


def test_rollouts_in_their_own_processes_give_the_in_process_results():
    scenarios = [toolkit.Scenario(city="SF", days=1, seed=s) for s in (0, 1)]
    here = toolkit.compare("datacenter", ["rule-based", "pid"], scenarios, progress=False)
    there = toolkit.compare("datacenter", ["rule-based", "pid"], scenarios, jobs=2,
                            progress=False)
    columns = ["energy_kwh", "comfort_violation_kh"]
    assert here.table[columns].equals(there.table[columns])
    assert here.trajectories.drop(columns="decision_ms").equals(
        there.trajectories.drop(columns="decision_ms"))


def test_an_ordinary_exception_in_a_child_is_that_rollouts_error():
    scenarios = [toolkit.Scenario(city="SF", days=1, seed=s) for s in (DOOMED_SEED, 0)]
    results = toolkit.compare("datacenter", {"killer": KillsItsProcess("raise")}, scenarios,
                              jobs=1, progress=False, raise_on_error=False)
    assert len(results.table) == 1
    message = results.errors[("datacenter", f"SF d0+1 s{DOOMED_SEED}", "killer")]
    assert message.startswith("RolloutError") and "RuntimeError: a bug in the controller" in message


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True])
def test_jobs_must_be_a_positive_integer(jobs):
    with pytest.raises(ValueError, match="jobs"):
        toolkit.compare("datacenter", ["rule-based"], jobs=jobs, progress=False)


def test_exit_codes_are_put_in_words():
    assert "SIGSEGV" in how_it_ended(-11)
    assert "out-of-memory" in how_it_ended(-9)
    assert "status 3" in how_it_ended(3)
    assert issubclass(RolloutProcessDied, toolkit.RolloutError)


def test_sigterm_ends_the_command_and_removes_energyplus_folders(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([sys.executable, "-m", "toolkit", "compare", "--plant",
                             "datacenter-eplus", "--days", "60", "--controllers", "rule-based",
                             "--out", str(tmp_path / "out"), "--no-progress"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("toolkit-eplus*")):
        assert proc.poll() is None and time.monotonic() < deadline, "EnergyPlus never started"
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 143
    assert list(tmp_path.glob("toolkit-*")) == []


def _spin_setting(task):
    from plants import child_process
    return child_process.SPIN_S


@pytest.mark.parametrize("jobs, tasks", [(1, 1), (os.cpu_count() or 1, 4)])
def test_simulator_pipes_poll_only_while_cores_are_free(jobs, tasks):
    """A rollout on EnergyPlus keeps its plant and the simulator's child busy in turn; their
    brief polling of the pipe pays while a core is free for each, and is turned off in the
    rollouts' processes once they outnumber half the cores."""
    from plants import child_process
    from toolkit.isolation import run_in_processes
    seen = {}
    run_in_processes(list(range(tasks)), _spin_setting, jobs,
                     lambda i, outcome, error: seen.__setitem__(i, (outcome, error)),
                     describe=str)
    free = 2 * min(jobs, tasks) <= (os.cpu_count() or 1)
    expected = child_process.SPIN_S if free else 0.0
    assert child_process.SPIN_S > 0
    assert seen == {i: (expected, None) for i in range(tasks)}
