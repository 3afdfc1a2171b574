"""toolkit.reproduction: sizes, controller sets, scenarios and the sample-efficiency measure.

The experiments themselves run end to end in notebooks/03_paper_reproduction.ipynb (quick
size) under tests/test_notebooks.py.
"""
import pandas as pd
import pytest

from toolkit import reproduction


def test_sizes_and_errors():
    assert reproduction.get_size("full").days == 365
    assert reproduction.get_size("full").init_days == 65
    assert reproduction.get_size("full").mbrl["candidates"] == 8192
    assert reproduction.get_size("full").ppo_timesteps == 7008 * 100
    size = reproduction.get_size("quick")
    assert reproduction.get_size(size) is size
    with pytest.raises(ValueError, match="unknown reproduction size 'huge'"):
        reproduction.get_size("huge")
    with pytest.raises(ValueError, match="unknown learner"):
        reproduction.paper_controllers("quick", learners=("dqn",))


def test_controllers_share_the_learning_phase_and_the_full_size_repeats_the_year():
    ctrls = reproduction.paper_controllers("medium")
    assert ctrls["mbrl"][1]["init_steps"] == 65 * 96
    assert ctrls["mbrl-dagger"][1] == ctrls["mbrl"][1]
    assert ctrls["ppo"][1]["train_timesteps"] == 7008 * 15
    assert "nonlinear-mpc" not in ctrls and "nonlinear-mpc" in reproduction.paper_controllers("full")
    assert reproduction.paper_controllers("quick", sampler="cem")["mbrl"][1]["sampler"] == "cem"
    full = reproduction._scenario(reproduction.get_size("full"), "Chicago")
    assert (full.train_days, full.days) == (65, 365)
    assert full.plant_options == {"repeat_weather": True}
    assert reproduction._scenario(reproduction.get_size("medium"), "SF").plant_options == {}


def _curves(mbrl, ppo, init_points=2):
    rows = [("mbrl", 96 * (i + 1), r, "default" if i < init_points else "learner")
            for i, r in enumerate(mbrl)]
    rows += [("ppo", 1000 * (i + 1), r, "learner") for i, r in enumerate(ppo)]
    return pd.DataFrame(rows, columns=["controller", "env_steps", "reward", "phase"])


def test_sample_efficiency_by_hand():
    # PPO's final reward: mean of its last 2 points = 0.9; its smoothed curve (window 2)
    # reaches 0.9 at its 5th point (5000 steps). mbrl's default days score 1.0 but do not
    # count; its own days, smoothed, reach 0.9 at the 4th point (384 steps).
    curves = _curves(mbrl=[1.0, 1.0, 0.5, 1.3, 0.9], ppo=[0.1, 0.3, 0.6, 0.8, 1.0, 0.8])
    eff = reproduction.sample_efficiency(curves, smooth=2)
    assert eff["target"] == pytest.approx(0.9)
    assert eff["ppo_steps"] == 5000
    assert eff["mbrl_steps"] == 384
    assert eff["ratio"] == pytest.approx(5000 / 384)


def test_sample_efficiency_never_reached_and_bad_input():
    eff = reproduction.sample_efficiency(_curves(mbrl=[2.0, 2.0, 0.1, 0.2],
                                                 ppo=[0.1, 0.5, 1.0]), smooth=1)
    assert eff["mbrl_steps"] is None and eff["ratio"] is None and eff["ppo_steps"] == 3000
    with pytest.raises(ValueError, match="lack"):
        reproduction.sample_efficiency(_curves([1.0], [1.0]).query("controller == 'ppo'"))
    with pytest.raises(ValueError, match="smooth"):
        reproduction.sample_efficiency(_curves([1.0], [1.0]), smooth=0)


def test_add_saving_by_hand():
    table = pd.DataFrame({"plant": ["p"] * 4, "scenario": ["a", "a", "b", "b"],
                          "controller": ["rule-based", "mbrl"] * 2,
                          "daily_avg_power_kw": [100.0, 80.0, 50.0, 55.0]})
    out = reproduction.add_saving(table)
    assert out is table
    assert list(table["saving_vs_rule_based_pct"]) == pytest.approx([0.0, 20.0, 0.0, -10.0])
    with pytest.raises(ValueError, match="no 'pid' rows"):
        reproduction.add_saving(table, reference="pid")
