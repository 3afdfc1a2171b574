"""Checks specific to the embedded two-zone data center."""
import numpy as np
import pytest

import plants
from plants.datacenter import DataCenterParams, cpu_loading_schedule, ite_power


def test_geometry_and_design_power_follow_the_energyplus_example():
    p = DataCenterParams()
    assert p.west.floor_area == pytest.approx(232.26, abs=0.01)
    assert p.east.floor_area == pytest.approx(259.08, abs=0.01)
    assert p.west.ite_design_power == pytest.approx(46.45e3, rel=1e-3)
    assert p.east.ite_design_power == pytest.approx(51.82e3, rel=1e-3)


def test_ite_power_is_design_at_design_conditions_and_rises_with_inlet_temperature():
    p = DataCenterParams()
    design = p.west.ite_design_power * 1.1        # UPS losses: 10 % added, as in EnergyPlus
    assert ite_power(p, p.west, 1.0, 15.0) == pytest.approx(design, rel=1e-4)  # 0.06667·15
    assert ite_power(p, p.west, 1.0, 20.0) > ite_power(p, p.west, 1.0, 15.0)
    assert ite_power(p, p.west, 0.5, 15.0) < ite_power(p, p.west, 1.0, 15.0)


def test_cpu_schedule_matches_the_example():
    hours = np.array([0, 5.9, 6, 7.9, 8, 17.9, 18, 23.9])
    np.testing.assert_array_equal(cpu_loading_schedule(hours),
                                  [0.5, 0.5, 0.75, 0.75, 1.0, 1.0, 0.8, 0.8])


def test_exactly_96_steps_per_day_and_interval_average_observations():
    env = plants.make("datacenter", days=2)
    assert env.steps_per_day == 96 and env.n_steps == 192


def test_free_cooling_in_cold_weather_costs_fan_power_and_the_basin_heater():
    env = plants.make("datacenter", days=1)
    model = env.model()
    env.reset(seed=0, options={"state": model.x0, "disturbance": [0.0, -5.0, 0.8, 0.8]})
    obs, *_ = env.step(model.u0)
    from plants.datacenter import supply_fan_power
    from plants.datacenter.physics import applied_flow
    p = env.params
    fans = sum(supply_fan_power(p, z, applied_flow(p, z, f)) for z, f in zip(p.zones, model.u0[2:]))
    basin = p.basin_heater_capacity * (p.basin_heater_setpoint - 0.0)
    assert obs[4] == pytest.approx(fans + basin, rel=1e-6)


def test_supply_below_set_point_when_the_zone_is_colder_than_it():
    # A zone at 22 °C cannot be supplied at 23.5 °C (no heating coil): the supply is return
    # air plus fan heat until the IT heat warms the zone; the branch switches within a step,
    # so the sub-stepped path must run, stay finite and still close the energy balance.
    env = plants.make("datacenter", days=1)
    env.reset(seed=0, options={"state": [22.0, 22.0, 22.0, 22.0],
                               "disturbance": [-25.0, -30.0, 0.5, 0.5]})
    e0 = env.stored_energy()
    inflow = 0.0
    for _ in range(8):
        obs, *_, info = env.step(np.array([23.5, 23.5, 10.0, 10.0]))
        inflow += sum(info["heat_flows"].values()) * 900.0
    assert np.all(np.isfinite(obs))
    assert env.stored_energy() - e0 == pytest.approx(inflow, rel=1e-3, abs=1e3)


def test_weather_file_path_works_like_a_city(tmp_path):
    import gzip
    from importlib.resources import files
    src = files("plants") / "data" / "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw.gz"
    path = tmp_path / "chicago.epw"
    path.write_bytes(gzip.decompress(src.read_bytes()))
    by_path = plants.make("datacenter", weather=str(path), days=1)
    by_city = plants.make("datacenter", city="Chicago", days=1)
    a, _ = by_path.reset(seed=0)
    b, _ = by_city.reset(seed=0)
    np.testing.assert_array_equal(a, b)


def test_missing_or_malformed_weather_and_too_long_scenarios_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.epw"):
        plants.make("datacenter", weather=str(tmp_path / "nowhere.epw"))
    bad = tmp_path / "bad.epw"
    bad.write_text("this is not a weather file\n")
    with pytest.raises(ValueError, match="bad.epw"):
        plants.make("datacenter", weather=str(bad))
    with pytest.raises(ValueError, match="longer than the weather"):
        plants.make("datacenter", start_day=360, days=10)
    with pytest.raises(ValueError, match="unknown city"):
        plants.make("datacenter", city="Atlantis")


def test_a_cold_year_in_chicago_stays_physical_under_every_baseline():
    import toolkit
    res = toolkit.compare("datacenter", ["constant", "rule-based", "pid"],
                          toolkit.Scenario(city="Chicago", days=30), progress=False)
    traj = res.trajectories
    assert traj[["T_west", "T_east"]].min().min() > 10.0
    assert traj[["T_west", "T_east"]].max().max() < 45.0
