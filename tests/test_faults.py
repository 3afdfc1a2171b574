"""Faults in a sweep: a controller that raises, a worker process that dies, a plant that
returns NaN. Each fails its own rollout with a clear message; the others finish and are stored,
and a re-run of the sweep retries only what is missing."""
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import plants
import toolkit
from controllers.base import BaseController
from toolkit.metrics import TIMING_COLUMNS
from toolkit.store import ResultStore

DAY = {"city": "SF", "days": 1}


class RaisesAt(BaseController):
    """Holds the nominal action, and raises inside act() at one step."""

    name = "raiser"
    at: int = 6

    def act(self, obs, info):
        if info["step"] == self.at:
            raise ZeroDivisionError("division by zero in the controller")
        return np.array(self.spec.nominal_action)


class DiesOnce(BaseController):
    """Kills its worker process (``os._exit``) the first time it runs; later runs are fine."""

    name = "dies-once"
    marker: str = ""

    def act(self, obs, info):
        marker = Path(self.marker)
        if info["step"] == 3 and not marker.exists():
            marker.write_text("died here once")
            os._exit(3)
        return np.array(self.spec.nominal_action)


def assert_same_results(a, b):
    pd.testing.assert_frame_equal(a.table.drop(columns=list(TIMING_COLUMNS), errors="ignore"),
                                  b.table.drop(columns=list(TIMING_COLUMNS), errors="ignore"), check_exact=True)
    pd.testing.assert_frame_equal(a.trajectories.drop(columns="decision_ms"),
                                  b.trajectories.drop(columns="decision_ms"), check_exact=True)


# ----------------------------------------------------------------------- a controller raises
@pytest.mark.parametrize("jobs", [0, 2])
def test_a_controller_that_raises_fails_only_its_own_rollouts(tmp_path, jobs):
    grid = {"controllers": ["rule-based", "pid", RaisesAt()], "scenarios": [DAY],
            "seeds": [0, 1]}
    executor = ProcessPoolExecutor(jobs) if jobs else None
    try:
        with pytest.raises(toolkit.CompareError) as info:
            toolkit.sweep(grid, tmp_path, executor=executor, progress=False)
    finally:
        if executor is not None:
            executor.shutdown()
    message = str(info.value)
    assert "2 of 6 rollouts failed" in message and "a re-run of the sweep runs only" in message
    partial = info.value.results
    assert sorted(partial.errors) == [("datacenter", f"SF d0+1 s{s}", "raiser") for s in (0, 1)]
    for error in partial.errors.values():
        assert "controller 'raiser'" in error and "act() raised at step 6" in error
        assert "ZeroDivisionError: division by zero in the controller" in error
    assert list(partial.table["controller"]) == ["rule-based", "pid"] * 2
    assert len(ResultStore(tmp_path)) == 4                 # the others are stored

    plan = toolkit.Sweep(grid, tmp_path)                    # a re-run tries only the failed
    assert len(plan.pending()) == 2
    again = plan.run(progress=False, raise_on_error=False)
    assert plan.ran == [] and len(plan.reused) == 4 and len(again.errors) == 2


# ------------------------------------------------------------------------- a worker dies
def test_a_worker_that_dies_once_breaks_the_pool_and_every_rollout_still_finishes(tmp_path):
    # The pool breaks and fails every rollout in flight; those run again, each in its own
    # process, where the crash (which happens once) does not repeat.
    dies = DiesOnce(marker=str(tmp_path / "died"))
    grid = {"controllers": ["rule-based", "pid", dies], "scenarios": [DAY], "seeds": [0, 1]}
    with ProcessPoolExecutor(2) as pool:
        first = toolkit.sweep(grid, tmp_path / "store", executor=pool, progress=False)
    assert (tmp_path / "died").exists()                     # the worker did die
    assert first.errors == {} and len(first.table) == 6
    assert len(ResultStore(tmp_path / "store")) == 6
    reference = toolkit.sweep(grid, tmp_path / "reference", progress=False)
    assert_same_results(first, reference)


# -------------------------------------------------------------------------- a plant gives NaN
DataCenter = plants.plant_class("datacenter")


class NaNPhysics(DataCenter):
    """Its physics diverge at step 5: the plant base class refuses the observation."""

    def _advance(self, action, d):
        obs, reward, extra = super()._advance(action, d)
        if self._k >= 5:
            obs = np.full_like(obs, np.nan)
        return obs, reward, extra


class NaNObservation(DataCenter):
    """Returns a NaN zone temperature from step 5, past the base class's own check."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if self._k > 5:
            obs = obs.copy()
            obs[self.plant_spec.obs_index("T_west")] = np.nan
        return obs, reward, terminated, truncated, info


class NaNReward(DataCenter):
    """Returns a NaN reward from step 5."""

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, (np.nan if self._k > 5 else reward), terminated, truncated, info


def nan_physics(**options):
    return NaNPhysics(**options)


def nan_observation(**options):
    return NaNObservation(**options)


def nan_reward(**options):
    return NaNReward(**options)


EXPECTED_NAN_ERRORS = {
    "nan_physics": "plant 'datacenter' failed at step 5: FloatingPointError: datacenter: "
                   "non-finite observation",
    "nan_observation": "plant 'datacenter' returned a non-finite observation of ['T_west'] at "
                       "step 5; the rollout stops so that no KPI is computed from it",
    "nan_reward": "plant 'datacenter' returned a non-finite reward (nan) at step 5",
}


def check_nan_plants_failed(results, clean):
    assert sorted(p for p, _, _ in results.errors) == sorted(EXPECTED_NAN_ERRORS)
    for (plant, _, controller), message in results.errors.items():
        assert EXPECTED_NAN_ERRORS[plant] in message and f"controller {controller!r}" in message
    # only the healthy plant is scored, and exactly as without the broken ones
    assert_same_results(results, clean)
    kpis = list(plants.plant_class("datacenter").plant_spec.kpi_columns)
    assert np.isfinite(results.table[kpis].to_numpy(dtype=float)).all()


def test_a_plant_returning_nan_stops_its_rollout_in_compare():
    kwargs = dict(controllers=["pid"], scenarios=toolkit.Scenario(**DAY), progress=False,
                  raise_on_error=False)
    clean = toolkit.compare("datacenter", **kwargs)
    results = toolkit.compare(["datacenter", nan_physics, nan_observation, nan_reward], **kwargs)
    check_nan_plants_failed(results, clean)


def test_a_plant_returning_nan_stops_its_rollout_in_a_sweep_on_workers(tmp_path):
    grid = {"controllers": ["pid"], "scenarios": [DAY]}
    clean = toolkit.sweep({**grid, "plant": "datacenter"}, tmp_path / "clean", progress=False)
    with ProcessPoolExecutor(2) as pool:
        results = toolkit.sweep({**grid, "plant": ["datacenter", nan_physics, nan_observation,
                                                  nan_reward]},
                                tmp_path / "store", executor=pool, progress=False,
                                raise_on_error=False)
    check_nan_plants_failed(results, clean)
    assert len(ResultStore(tmp_path / "store")) == 1        # nothing of the broken ones stored
