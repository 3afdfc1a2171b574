"""Rollout loop, safety layer, KPIs, compare(), Results and the command line."""
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
import pytest

import plants
import toolkit
from toolkit import metrics
from plants.actions import SafetyLayer

DC = plants.plant_class("datacenter").plant_spec
DAY = toolkit.Scenario(city="SF", days=1)


# ------------------------------------------------------------------------------ safety layer
def test_safety_layer_applies_rate_limit_then_bounds_and_counts():
    layer = SafetyLayer(DC)
    prev = np.array([20.0, 20.0, 5.0, 5.0])
    res = layer.apply([25.0, 19.5, 5.0, 20.0], prev)
    np.testing.assert_allclose(res.action, [21.0, 19.5, 5.0, 6.0])
    assert res.intervened and list(res.rate_limited) == [True, False, False, True]
    res = layer.apply([23.6, 13.0, 2.0, 10.0], np.array([23.5, 13.5, 2.5, 9.5]))
    np.testing.assert_allclose(res.action, [23.5, 13.5, 2.5, 10.0])
    assert list(res.bounded) == [True, True, True, False]
    res = layer.apply([20.0, 20.0, 5.0, 5.0], prev)
    assert not res.intervened
    assert layer.interventions == 2


def test_safety_layer_holds_non_finite_entries_and_rejects_wrong_shapes():
    layer = SafetyLayer(DC)
    prev = np.array([20.0, 20.0, 5.0, 5.0])
    res = layer.apply([np.nan, 20.5, np.inf, 5.0], prev)
    np.testing.assert_allclose(res.action, [20.0, 20.5, 5.0, 5.0])
    assert res.intervened and list(res.non_finite) == [True, False, True, False]
    with pytest.raises(ValueError, match="shape"):
        layer.apply([1.0, 2.0], prev)


# ---------------------------------------------------------------------------- rollout
class Eager:
    """Asks for the extremes every step: the safety layer must hold it."""
    name = "eager"

    def reset(self, spec, model, seed):
        self.spec, self.k = spec, 0

    def act(self, obs, info):
        self.k += 1
        return self.spec.low if self.k % 2 else self.spec.high

    def observe(self, transition):
        pass


def test_rollout_takes_a_controller_name():
    res = toolkit.rollout("datacenter", "pid", DAY)
    assert res.controller == "pid" and len(res.trajectory) == 96


def test_rollout_never_lets_an_action_past_the_limits():
    res = toolkit.rollout("datacenter", Eager(), DAY)
    traj = res.trajectory
    acts = traj[list(DC.action_names)].to_numpy()
    assert np.all(acts >= DC.low) and np.all(acts <= DC.high)
    steps = np.diff(np.vstack([DC.nominal_action, acts]), axis=0)
    assert np.all(np.abs(steps) <= DC.max_change + 1e-12)
    assert traj["intervened"].sum() == len(traj) == 96
    assert metrics.clipped_steps(traj) == 96


class Broken:
    name = "broken"

    def reset(self, spec, model, seed):
        self.k = 0

    def act(self, obs, info):
        self.k += 1
        if self.k == 7:
            raise ZeroDivisionError("oops")
        return np.array([18.0, 18.0, 7.0, 7.0])

    def observe(self, transition):
        pass


class CountsFallbacks:
    """Holds the nominal action and counts every third step as a fallback of kind "hold"."""
    name = "counts"

    def __init__(self, bad=None):
        self.bad = bad

    def reset(self, spec, model, seed):
        self.fallback_counts = {"hold": 0, "never": 0}
        self.k, self.nominal = 0, spec.nominal_action

    def act(self, obs, info):
        if self.k % 3 == 0:
            self.fallback_counts["hold"] += 1
        if self.k == 5 and self.bad is not None:
            self.fallback_counts["odd"] = self.bad
        self.k += 1
        return self.nominal

    def observe(self, transition):
        pass


def test_a_rollout_reports_the_fallbacks_a_controller_counts_in_the_scored_steps():
    scenario = toolkit.Scenario(city="SF", days=0.25, train_days=0.25)   # 24 + 24 steps
    result = toolkit.rollout("datacenter", CountsFallbacks(), scenario)
    assert result.fallback_counts == {"hold": 8, "never": 0}     # steps 24, 27, ..., 45
    assert toolkit.rollout("datacenter", "pid", scenario).fallback_counts is None
    for bad in (-1, 2.5, "many"):
        with pytest.raises(toolkit.RolloutError, match="fallback_counts must map fallback "
                                                       "kinds .* to counts of steps"):
            toolkit.rollout("datacenter", CountsFallbacks(bad), scenario)


def test_controller_failure_names_controller_and_step():
    with pytest.raises(toolkit.RolloutError, match=r"'broken'.*step 6.*ZeroDivisionError"):
        toolkit.rollout("datacenter", Broken(), DAY)


def test_compare_finishes_other_rollouts_when_one_fails():
    with pytest.raises(toolkit.CompareError) as info:
        toolkit.compare("datacenter", {"ok": "pid", "bad": Broken()}, DAY, progress=False)
    partial = info.value.results
    assert list(partial.table["controller"]) == ["ok"]
    assert any("bad" in key for key in partial.errors)
    res = toolkit.compare("datacenter", {"ok": "pid", "bad": Broken()}, DAY, progress=False,
                          raise_on_error=False)
    assert len(res.errors) == 1 and len(res.table) == 1


def test_rollout_passes_forecasts_to_controllers_that_ask():
    seen = []

    class Forecaster(Eager):
        forecast_steps = 8

        def act(self, obs, info):
            seen.append(info["forecast"].copy())
            return np.array(self.spec.nominal_action)

    res = toolkit.rollout("datacenter", Forecaster(), DAY)
    assert seen[0].shape == (8, 4)
    d_cols = [c for c in res.trajectory.columns if c.startswith("d_")]
    np.testing.assert_array_equal(seen[0][1], res.trajectory[d_cols].to_numpy()[1])


# ------------------------------------------------------------------------------- KPIs
def _synthetic(n_days=2):
    steps = np.arange(96 * n_days)
    t_west = np.full(steps.size, 23.0)
    t_west[:10] = 26.0          # day 0: 10 steps 1 K too warm
    t_east = np.full(steps.size, 23.0)
    t_east[96:96 + 48] = 20.0    # day 1: 48 steps 2 K too cold
    return pd.DataFrame({
        "step": steps, "T_west": t_west, "T_east": t_east,
        "P_ite": np.full(steps.size, 100e3), "P_hvac": np.where(steps < 96, 10e3, 30e3),
        "intervened": steps % 10 == 0, "decision_ms": np.linspace(0, 1, steps.size),
        "reward": np.ones(steps.size),
        # West: servers demand 5 kg/s, the fan gives 4 on day 0 and 6 on day 1; East: even.
        "ITE_air_west": np.full(steps.size, 5.0),
        "F_west_applied": np.where(steps < 96, 4.0, 6.0),
        "ITE_air_east": np.full(steps.size, 5.0), "F_east_applied": np.full(steps.size, 5.0)})


def test_kpis_match_hand_computed_values():
    traj = _synthetic()
    assert metrics.daily_avg_power_kw(traj, DC) == pytest.approx((110 + 130) / 2)
    assert metrics.tvr(traj, DC) == pytest.approx((10 / 96 + 48 / 96) / 2)
    assert metrics.energy_kwh(traj, DC) == pytest.approx((110 + 130) * 24)
    assert metrics.hvac_energy_kwh(traj, DC) == pytest.approx((10 + 30) * 24)
    assert metrics.comfort_violation_kh(traj, DC) == pytest.approx(10 * 1 * 0.25 + 48 * 2 * 0.25)
    assert metrics.pue(traj, DC) == pytest.approx(1.2)
    assert metrics.clipped_steps(traj) == 20
    assert metrics.decision_ms_p95(traj) == pytest.approx(0.95)
    assert metrics.ite_air_deficit(traj, DC) == pytest.approx(0.5)
    assert metrics.ite_air_deficit_kgs(traj, DC) == pytest.approx(0.5 * 1.0)
    row = metrics.kpis(traj, DC, train_env_steps=5)
    assert (row["ITE_air_west_deficit"], row["ITE_air_east_deficit"]) == (0.5, 0.0)
    assert list(row)[:len(DC.kpi_columns)] == list(DC.kpi_columns)
    assert row["train_env_steps"] == 5


# ---------------------------------------------------------------------------- compare
def test_air_deficit_kpis_are_nan_not_zero_without_the_demand_signal():
    traj = _synthetic()
    traj["ITE_air_east"] = np.nan          # e.g. a user's EnergyPlus model without it
    row = metrics.kpis(traj, DC)
    assert np.isnan(row["ite_air_deficit"]) and np.isnan(row["ITE_air_east_deficit"])
    assert row["ITE_air_west_deficit"] == 0.5


def test_compare_table_has_the_kpi_columns_and_one_row_per_pair():
    scenarios = [toolkit.Scenario(city="SF", days=1, seed=s) for s in (0, 1)]
    res = toolkit.compare("datacenter", ["rule-based", "pid"], scenarios, progress=False)
    assert len(res.table) == 4
    for col in ["controller", "scenario", *DC.kpi_columns]:
        assert col in res.table.columns
    assert len(res.trajectories) == 4 * 96
    # identical disturbances for every controller of one scenario
    d = res.trajectories.groupby(["scenario", "controller"])["d_L_west"].apply(np.asarray)
    np.testing.assert_array_equal(d[("SF d0+1 s0", "pid")], d[("SF d0+1 s0", "rule-based")])
    assert not np.array_equal(d[("SF d0+1 s0", "pid")], d[("SF d0+1 s1", "pid")])


def test_compare_on_a_process_pool_equals_the_sequential_run():
    kwargs = dict(plant="datacenter", controllers=["rule-based", "pid"],
                  scenarios=[DAY, toolkit.Scenario(city="Chicago", days=1)], progress=False)
    seq = toolkit.compare(**kwargs)
    with ProcessPoolExecutor(2) as pool:
        par = toolkit.compare(**kwargs, executor=pool)
    from toolkit.metrics import TIMING_COLUMNS
    cols = [c for c in seq.table.columns if c not in TIMING_COLUMNS]
    pd.testing.assert_frame_equal(seq.table[cols], par.table[cols])


def test_compare_rejects_bad_input_before_running():
    with pytest.raises(ValueError, match="unknown plant"):
        toolkit.compare("greenhouse", ["pid"], DAY, progress=False)
    with pytest.raises(ValueError, match="unknown controller"):
        toolkit.compare("datacenter", ["pid", "magic"], DAY, progress=False)
    with pytest.raises(TypeError, match="unknown option"):
        toolkit.compare("datacenter", [("pid", {"kq": 1})], DAY, progress=False)
    with pytest.raises(ValueError, match="unique"):
        toolkit.compare("datacenter", ["pid", "pid"], DAY, progress=False)
    with pytest.raises(ValueError, match="unknown city"):
        toolkit.compare("datacenter", ["pid"], toolkit.Scenario(city="Mars"), progress=False)
    with pytest.raises(ValueError, match="longer than the weather"):
        toolkit.compare("datacenter", ["pid"], toolkit.Scenario(start_day=364, days=3),
                        progress=False)


def test_results_plot_save_and_load_roundtrip(tmp_path):
    res = toolkit.compare("datacenter", ["rule-based", "pid"], DAY, progress=False)
    fig = res.plot()
    assert len(fig.axes) == 4          # two zones, power, KPI bars
    # words a reader takes in: the title names place and dates, the bars their KPI and unit
    assert fig._suptitle.get_text().endswith("San Francisco, 1 January, seed 0")
    legend = fig.legends[0]            # one legend for the time panels, outside them
    assert [t.get_text() for t in legend.get_texts()][:2] == ["rule-based", "pid"]
    bars = [t.get_text() for t in fig.axes[-1].get_legend().get_texts()]
    assert bars[0].startswith("daily average power [kW]")
    styles = [line.get_linestyle() for line in fig.axes[0].get_lines()]
    assert len(set(styles)) == 2        # controllers differ in line style, not colour alone
    out = res.save(tmp_path / "run")
    for name in ("kpis.csv", "trajectories.csv.gz", "comparison.png"):
        assert (out / name).stat().st_size > 0
    back = toolkit.Results.load(out)
    pd.testing.assert_frame_equal(back.table, res.table, check_dtype=False)
    assert len(back.trajectories) == len(res.trajectories)


def test_scenario_validates_its_fields():
    with pytest.raises(ValueError, match="not both"):
        toolkit.Scenario(city="SF", weather="x.epw")
    with pytest.raises(ValueError, match="days"):
        toolkit.Scenario(days=0)
    with pytest.raises(ValueError, match="on the Scenario itself"):
        toolkit.Scenario(plant_options={"days": 3})


# ------------------------------------------------------------------------ command line
def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "toolkit", *args], capture_output=True,
                          text=True, timeout=300)


def test_cli_help_documents_every_option():
    out = run_cli("compare", "--help").stdout
    for option in ("--plant", "--city", "--weather", "--days", "--start-day", "--seeds",
                   "--controllers", "--jobs", "--out", "--ite-curve", "--air-starvation"):
        assert option in out


def test_cli_compare_prints_table_and_writes_files(tmp_path):
    proc = run_cli("compare", "--days", "1", "--controllers", "rule-based,pid",
                   "--out", str(tmp_path), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "rule-based" in proc.stdout and "daily_avg_power_kw" in proc.stdout
    table = pd.read_csv(tmp_path / "kpis.csv")
    assert list(table["controller"]) == ["rule-based", "pid"]
    assert (tmp_path / "comparison.png").exists()


def test_cli_reports_bad_input_without_a_traceback():
    proc = run_cli("compare", "--controllers", "nope", "--days", "1")
    assert proc.returncode == 2
    assert "unknown controller 'nope'" in proc.stderr and "Traceback" not in proc.stderr


def test_regret_columns_appear_with_an_oracle():
    from toolkit.metrics import add_regret
    table = pd.DataFrame({
        "plant": ["p"] * 3 + ["p"], "scenario": ["a"] * 3 + ["b"],
        "controller": ["oracle", "x", "y", "x"], "is_oracle": [True, False, False, False],
        "energy_kwh": [100.0, 110.0, 95.0, 50.0], "comfort_violation_kh": [1.0, 3.0, 0.5, 2.0]})
    out = add_regret(table)
    np.testing.assert_allclose(out["regret_vs_oracle"][:3], [0.0, 10.0, -5.0])
    np.testing.assert_allclose(out["comfort_regret_kh"][:3], [0.0, 2.0, -0.5])
    assert np.isnan(out["regret_vs_oracle"][3])        # scenario b had no oracle
    res = toolkit.compare("datacenter", ["pid"], DAY, progress=False)
    assert res.table["regret_vs_oracle"].isna().all()
    assert "regret_vs_oracle" not in res.summary().columns


def test_learning_days_run_before_the_scored_period_and_are_not_scored():
    scenario = toolkit.Scenario(city="SF", days=1, train_days=2)
    res = toolkit.compare("datacenter", ["pid"], scenario, progress=False)
    traj = res.trajectories
    assert len(traj) == 3 * 96
    assert list(traj["phase"].value_counts().sort_index()) == [96, 192]   # score, train
    scored = traj[traj["phase"] == "score"]
    assert res.table.loc[0, "energy_kwh"] == pytest.approx(metrics.energy_kwh(scored, DC))
    whole = metrics.energy_kwh(traj, DC)
    assert whole > 2 * res.table.loc[0, "energy_kwh"]
    assert "train2" in res.table.loc[0, "scenario"]


def test_a_learner_learns_in_the_learning_days():
    from controllers.neural.mbrl import MBRLController
    small = dict(init_steps=96, epochs=1, candidates=64, window=5, horizon=2, hidden=8,
                 dataset_days=2, retrain_every_days=1, threads=1)
    res = toolkit.compare("datacenter", {"mbrl": MBRLController(**small)},
                          toolkit.Scenario(city="SF", days=1, train_days=1), progress=False)
    assert res.table.loc[0, "train_env_steps"] == 2 * 96
    assert res.table.loc[0, "steps"] == 2 * 96


def test_cli_default_controllers_leave_out_those_a_plant_cannot_run():
    from toolkit.cli import DEFAULT_CONTROLLERS, _default_controllers
    assert _default_controllers("datacenter") == list(DEFAULT_CONTROLLERS)
    eplus = _default_controllers("datacenter-eplus")
    assert "linear-mpc" in eplus and "rule-based" in eplus
    assert "lqr" not in eplus and "nonlinear-mpc" not in eplus


@pytest.mark.parametrize("label, words", [
    ("SF d0+7 s0", "San Francisco, 1–7 January, seed 0"),
    ("Chicago d58+3 s2", "Chicago, 28 February – 2 March, seed 2"),
    ("Golden d0+2 train65 s0", "Golden, Colorado, 7–8 March after 65 days of learning, seed 0"),
    ("default d0+6h s1", "the plant's default weather, 1 January, 6 hours, seed 1"),
    ("my own label", "my own label"),
])
def test_a_scenario_label_reads_as_place_and_dates(label, words):
    from toolkit.plot_text import scenario_in_words
    assert scenario_in_words(label) == words
