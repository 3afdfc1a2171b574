"""Cross-validation between the embedded data center and EnergyPlus."""
import numpy as np
import pytest

import controllers
import toolkit


@pytest.fixture(scope="module")
def cv():
    hold = controllers.make("constant", action=(16.0, 16.0, 7.0, 7.0))
    return toolkit.crossvalidate({"hold": hold, "pid": "pid"},
                                 toolkit.Scenario(city="SF", days=1), progress=False)


def test_every_controller_runs_closed_loop_on_each_plant_and_replayed_on_the_other(cv):
    t = cv.table
    for c in ("rule-based", "hold", "pid"):
        rows = t[t["controller"] == c]
        assert sorted(zip(rows["planned_on"], rows["run_on"])) == [
            ("datacenter", "datacenter"), ("datacenter", "datacenter-eplus"),
            ("datacenter-eplus", "datacenter"), ("datacenter-eplus", "datacenter-eplus")]
    base = t[(t["controller"] == "rule-based") & (t["mode"] == "closed-loop")]
    assert np.allclose(base["saving_pct"], 0.0)


def test_saving_and_gap_are_computed_from_the_closed_loops(cv):
    t = cv.table.set_index(["controller", "planned_on", "run_on"])
    for plant in ("datacenter", "datacenter-eplus"):
        base = t.loc[("rule-based", plant, plant), "daily_avg_power_kw"]
        pid = t.loc[("pid", plant, plant), "daily_avg_power_kw"]
        assert t.loc[("pid", plant, plant), "saving_pct"] == pytest.approx(
            100 * (1 - pid / base))
    row = cv.summary.set_index("controller").loc["pid"]
    assert row["gap_pts"] == pytest.approx(row["saving_pct[datacenter]"]
                                           - row["saving_pct[datacenter-eplus]"])
    assert row["replay_gap_pts[datacenter->datacenter-eplus]"] == pytest.approx(
        row["saving_pct[datacenter]"] - row["saving_pct[datacenter->datacenter-eplus]"])


def test_a_replay_plays_exactly_the_closed_loop_actions(cv):
    traj = cv.closed_loop.trajectories
    source = traj[(traj["plant"] == "datacenter") & (traj["controller"] == "hold")]
    rep = cv.replays.trajectories
    replay = rep[(rep["plant"] == "datacenter-eplus") & (rep["controller"] == "hold <- datacenter")]
    np.testing.assert_array_equal(source["TS_west"].to_numpy(), replay["TS_west"].to_numpy())
    assert cv.plot() is not None


def test_one_plant_is_not_a_cross_validation():
    with pytest.raises(ValueError, match="at least two plants"):
        toolkit.crossvalidate(["pid"], plants=["datacenter"])
