"""Safe exploration, learning time and learning-period KPIs (issue 11, items 1, 4 and 5)."""
import dataclasses
import importlib
import logging
import re
import time

import numpy as np
import pandas as pd
import pytest

import controllers
import plants
import toolkit
from controllers.base import BaseController
from toolkit import metrics
from toolkit.compare import RolloutTask, run_task
from toolkit.rollout import TimeLeft

SPEC = plants.plant_class("datacenter").plant_spec
ZONES = ["T_west", "T_east"]
ACTIONS = list(SPEC.action_names)


def _in_envelope(traj, low=15.0, high=32.0):
    temps = traj[ZONES].to_numpy()
    return ((temps >= low) & (temps <= high)).all(axis=1)


def _assert_excites(traj):
    acts = traj[ACTIONS].to_numpy()
    cover = (np.percentile(acts, 95, axis=0) - np.percentile(acts, 5, axis=0)) / (SPEC.high
                                                                               - SPEC.low)
    moves = np.diff(acts, axis=0).std(axis=0)
    assert np.all(cover > 0.25), cover          # every input covers a real share of its range
    assert np.all(moves > 0.2), moves           # and moves step to step


@pytest.mark.parametrize("scenario", [toolkit.Scenario(city="SF", days=10),
                                      toolkit.Scenario(city="Sterling", days=7, start_day=180)],
                         ids=["SF-10d", "Sterling-summer"])
def test_keeps_both_zones_in_the_envelope_and_excites_every_input(scenario):
    ctrl = controllers.make("safe-exploration")
    traj = toolkit.rollout("datacenter", ctrl, scenario).trajectory
    assert _in_envelope(traj).all()
    assert traj[ZONES].to_numpy().max() < 32.0
    assert not traj["intervened"].any()          # bounds and rate limits hold by construction
    _assert_excites(traj)
    assert ctrl.fallback_steps == 0


def test_random_walk_leaves_the_envelope_where_safe_exploration_does_not():
    traj = toolkit.rollout("datacenter", "random", toolkit.Scenario(city="SF", days=3)).trajectory
    assert _in_envelope(traj).mean() < 0.9 and traj[ZONES].to_numpy().max() > 35.0


def test_falls_back_and_counts_when_the_envelope_cannot_be_held():
    # three times the IT load on a 40 degC day: even PID at full cooling cannot hold 32 degC
    env = plants.make("datacenter", days=1)
    obs, info = env.reset(seed=0, options={"disturbance": np.array([40.0, 20.0, 3.0, 3.0])})
    ctrl = controllers.make("safe-exploration")
    ctrl.reset(env.plant_spec, None, 0)
    pid = controllers.make("pid")
    pid.reset(env.plant_spec, None, 0)
    for step in toolkit.steps(env, ctrl, obs, info, 96):
        action = step.requested
        assert np.all(np.isfinite(action))
        assert np.all((action >= SPEC.low) & (action <= SPEC.high))
        expected = pid.act(step.obs, step.info)
    assert ctrl.fallback_steps == 96
    assert ctrl.fallback_counts == {"pid": 96, "hold": 0}
    np.testing.assert_allclose(action, expected)    # PID alone, no excitation


def test_guard_pulls_back_near_the_edge_and_resumes():
    # a zone just below the edge: excitation is pulled back (guard_steps) but nothing stops
    ctrl = controllers.make("safe-exploration", envelope=(15.0, 27.0), margin=1.0)
    traj = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3)).trajectory
    assert ctrl.guard_steps > 0
    # a 3.5 K headroom is tight for ±5 K of excitation: rare half-degree overshoots only
    assert _in_envelope(traj, 15.0, 27.0).mean() >= 0.99
    assert traj[ZONES].to_numpy().max() < 28.0


def test_non_finite_observation_holds_the_previous_action():
    ctrl = controllers.make("safe-exploration")
    ctrl.reset(SPEC, None, 0)
    prev = np.array(SPEC.nominal_action)
    obs = np.array([20.0, np.nan, 23.0, 9e4, 2e4])
    np.testing.assert_array_equal(ctrl.act(obs, {"previous_action": prev}), prev)
    assert ctrl.fallback_steps == 1 and ctrl.fallback_counts == {"pid": 0, "hold": 1}
    assert np.all(np.isfinite(ctrl.act(np.full(3, 1.0), {})))     # wrong shape: held too
    assert ctrl.fallback_counts == {"pid": 0, "hold": 2}


def test_seeded_from_reset():
    def actions(seed):
        scenario = toolkit.Scenario(city="SF", days=1, seed=seed)
        return toolkit.rollout("datacenter", "safe-exploration",
                               scenario).trajectory[ACTIONS].to_numpy()
    np.testing.assert_array_equal(actions(3), actions(3))
    assert not np.allclose(actions(3), actions(4))


def test_prbs_signal_and_per_input_amplitude():
    ctrl = controllers.make("safe-exploration", signal="prbs", hold=4,
                            amplitude=(0.2, 0.2, 0.0, 0.0))
    traj = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=2)).trajectory
    assert np.allclose(traj[["F_west", "F_east"]].to_numpy()[1:], 7.0)   # flows not excited
    assert traj["TS_west"].diff().abs().max() > 0.5
    assert _in_envelope(traj).all()


@pytest.mark.parametrize("options, message", [
    (dict(envelope=(23.0, 30.0)), r"\(23\.0, 30\.0\).*narrower than the comfort band "
                                  r"\(22\.0, 25\.0\)"),
    (dict(envelope=(0.0, 50.0)), r"\(0\.0, 50\.0\).*outside the physical range \(5\.0, 45\.0\)"),
    (dict(envelope={"T_west": (15.0, 32.0)}), "no entry for 'T_east'"),
    (dict(envelope="hot"), "envelope must be"),
])
def test_envelope_errors_name_the_problem(options, message):
    ctrl = controllers.make("safe-exploration", **options)
    with pytest.raises(ValueError, match=message):
        ctrl.reset(SPEC, None, 0)


@pytest.mark.parametrize("options, word", [
    (dict(amplitude=1.5), "amplitude"), (dict(amplitude="big"), "amplitude"),
    (dict(hold=0), "hold"), (dict(hold=1.5), "hold"), (dict(step=0.0), "step"),
    (dict(signal="sine"), "signal"), (dict(margin=-1.0), "margin"),
    (dict(pid="fast"), "pid"),
])
def test_bad_options_are_rejected_by_name(options, word):
    with pytest.raises(ValueError, match=word):
        controllers.make("safe-exploration", **options)
    with pytest.raises(TypeError, match="unknown option"):
        controllers.make("safe-exploration", amplitudes=0.1)


def test_amplitude_of_the_wrong_length_fails_at_reset():
    with pytest.raises(ValueError, match="amplitude must have 4 entries"):
        controllers.make("safe-exploration", amplitude=(0.1, 0.2)).reset(SPEC, None, 0)


def test_single_zone_envelope_follows_the_plant_units():
    spec = plants.plant_class("single-zone").plant_spec
    ctrl = controllers.make("safe-exploration")
    ctrl.reset(spec, None, 0)
    assert (ctrl._env_low[0], ctrl._env_high[0], ctrl._margin[0]) == (59.0, 89.6, 3.6)
    # without an allowable band the A1 range is converted to the comfort unit
    bare = dataclasses.replace(spec, allowable_band={})
    ctrl.reset(bare, None, 0)
    assert ctrl._env_low[0] == pytest.approx(59.0) and ctrl._env_high[0] == pytest.approx(89.6)
    traj = toolkit.rollout("single-zone", "safe-exploration",
                           toolkit.Scenario(days=0.5)).trajectory
    assert traj["T3"].between(59.0, 89.6).all()
    assert traj["gpm"].std() > 1.0 and traj["f"].std() > 100.0


def test_spec_allowable_band_must_contain_the_comfort_band():
    with pytest.raises(ValueError, match="must contain the comfort band"):
        dataclasses.replace(SPEC, allowable_band={"T_west": (23.0, 32.0)})
    assert SPEC.allowable_band == {"T_west": (15.0, 32.0), "T_east": (15.0, 32.0)}


def test_mbrl_and_dagger_explore_safely_by_default():
    from controllers.neural.dagger import DAggerController
    from controllers.neural.mbrl import MBRLController
    assert MBRLController().default == DAggerController().default == "safe-exploration"
    assert MBRLController(default="random").default == "random"


# ------------------------------------------------------------------ learning time
class SleepyLearner(BaseController):
    """Instant decisions, ``sleep_s`` in every observe() from step ``slow_from`` on."""

    name = "sleepy"
    sleep_s: float = 0.002
    slow_from: int = 0
    in_act: bool = False

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        self._k = 0

    def act(self, obs, info):
        if self.in_act and self._k >= self.slow_from:
            time.sleep(self.sleep_s)
        return np.array(self.spec.nominal_action)

    def observe(self, transition):
        if not self.in_act and self._k >= self.slow_from:
            time.sleep(self.sleep_s)
        self._k += 1


def test_learn_s_times_observe_and_decision_ms_does_not():
    task = RolloutTask("datacenter", SleepyLearner(sleep_s=0.002), {}, "sleepy",
                       toolkit.Scenario(city="SF", days=0.5, train_days=0.5))
    row, traj, _ = run_task(task)
    assert row["learn_s"] >= 96 * 0.002        # both phases count
    assert "learn_ms" not in traj          # a total: trajectories stay reproducible
    assert row["decision_ms_mean"] < 1.0 and row["decision_ms_p95"] < 1.0
    keys = list(row)
    assert keys.index("learn_s") == keys.index("decision_ms_p95") + 1


def test_learning_kpis_on_a_hand_made_trajectory():
    traj = pd.DataFrame({"step": range(6),
                         "T_west": [20.0, 33.0, 24.0, 14.0, 40.0, 24.0],
                         "T_east": [20.0, 20.0, 31.9, 20.0, 20.0, 24.0],
                         "phase": ["train"] * 4 + ["score"] * 2})
    out = metrics.learning_kpis(traj, SPEC)
    assert out == {"learn_envelope_violation": 0.5, "learn_peak_temp": 33.0}
    no_learning = metrics.learning_kpis(traj.assign(phase="score"), SPEC)
    assert all(np.isnan(v) for v in no_learning.values())
    assert np.isnan(metrics.envelope_violation(traj, dataclasses.replace(SPEC,
                                                                         allowable_band={})))


def test_run_task_reports_the_learning_period():
    base = toolkit.Scenario(city="SF", days=1)
    row = run_task(RolloutTask("datacenter", "random", {}, "random", base)).row
    assert np.isnan(row["learn_envelope_violation"]) and np.isnan(row["learn_peak_temp"])
    learning = dataclasses.replace(base, train_days=2)
    row, traj, _ = run_task(RolloutTask("datacenter", "random", {}, "random", learning))
    train = traj[traj["phase"] == "train"]
    assert row["learn_peak_temp"] == pytest.approx(train[ZONES].to_numpy().max())
    assert row["learn_peak_temp"] > 35.0
    assert 0.2 < row["learn_envelope_violation"] < 1.0


# ------------------------------------------------------------------ time left
def test_time_left_uses_the_recent_pace_of_the_phase():
    est = TimeLeft(n_steps=400, train_steps=300, window=100)
    for k, t in [(0, 0.0), (100, 1.0), (200, 2.0), (300, 12.0)]:   # fast, then slow
        est.mark(k, t)
    # last day at 0.1 s/step; the 100 scored steps are expected at that pace, not the average
    assert est.seconds_left() == pytest.approx(10.0)
    est.mark(350, 12.5)              # the scored phase is fast again: its own pace
    assert est.seconds_left() == pytest.approx(0.5)
    assert np.isnan(TimeLeft(10, 0, 5).seconds_left())


def test_progress_log_accounts_for_a_slow_phase(monkeypatch, caplog):
    # (toolkit.rollout is the function; the module is in sys.modules)
    monkeypatch.setattr(importlib.import_module("toolkit.rollout"), "PROGRESS_LOG_S", 0.0)
    sleep_s = 0.003
    ctrl = SleepyLearner(sleep_s=sleep_s, slow_from=2 * 96, in_act=True)
    with caplog.at_level(logging.INFO, logger="toolkit.rollout"):
        toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=1, train_days=3))
    lefts = {int(m.group(1)): float(m.group(2)) for m in
             (re.search(r"step (\d+)/384 .* about (\S+) s left", r.getMessage())
              for r in caplog.records) if m}
    # after a slow day, the last 96 steps are expected to be as slow (the average pace since
    # the start would say a third of that)
    assert lefts[288] >= 0.8 * 96 * sleep_s
