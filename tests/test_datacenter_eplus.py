"""The data center on real EnergyPlus: the same contract as the embedded plant."""
import multiprocessing
import os
import threading
import time

import numpy as np
import pytest

import plants
import toolkit
from plants.datacenter.eplus import EnergyPlusError

HOLD = np.array([16.0, 16.0, 7.0, 7.0])


def run(env, action, seed=0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    truncated = False
    while not truncated:
        obs, _, _, truncated, _ = env.step(action)
        out.append(obs)
    return np.array(out)


def test_three_day_episode_has_96_steps_a_day_and_plausible_values():
    env = plants.make("datacenter-eplus", city="SF", days=3)
    obs = run(env, HOLD)
    assert len(obs) == 1 + 3 * 96
    assert np.all(np.isfinite(obs))
    assert 15 < obs[1:, 1:3].mean() < 30                  # zone temperatures, °C
    assert 50e3 < obs[1:, 3].mean() < 200e3               # IT power, W
    assert obs[1:, 4].min() > 0                           # HVAC power, W


def test_same_spec_as_the_embedded_plant_except_its_name():
    a = plants.plant_class("datacenter").plant_spec
    b = plants.plant_class("datacenter-eplus").plant_spec
    assert b.name == "datacenter-eplus"
    for field in ("observation_names", "action_names", "action_low", "action_high",
                  "action_max_change", "comfort_band", "control_interval"):
        assert getattr(a, field) == getattr(b, field)


def test_actuators_move_what_they_should():
    # Golden in July: warm enough that the coils, not only the economizer, carry the load.
    def mean_obs(action):
        env = plants.make("datacenter-eplus", city="Golden", start_day=190, days=1)
        return run(env, action)[48:].mean(axis=0)      # the second half: past the transient

    base = mean_obs(HOLD)
    colder = mean_obs(HOLD - np.array([2.0, 2.0, 0, 0]))
    more_flow = mean_obs(HOLD + np.array([0, 0, 2.0, 2.0]))
    assert colder[1] < base[1] and colder[2] < base[2]
    assert colder[4] > base[4]
    assert more_flow[1] < base[1] and more_flow[2] < base[2]
    assert more_flow[4] > base[4]


def test_two_episodes_in_a_row_are_identical():
    env = plants.make("datacenter-eplus", city="Chicago", days=1)
    first = run(env, HOLD, seed=3)
    second = run(env, HOLD, seed=3)
    np.testing.assert_array_equal(first, second)


def test_malformed_building_file_raises_with_the_error_file_tail(tmp_path):
    bad = tmp_path / "broken.epJSON"
    bad.write_text('{"Version": {"Version 1": {"version_identifier": "25.2"}}, '
                   '"Zone": {"West Zone": {"x_origin": "not a number"}}}')
    env = plants.make("datacenter-eplus", model=str(bad), days=1)
    start = time.monotonic()
    with pytest.raises(EnergyPlusError, match="eplusout.err|Severe|Fatal"):
        env.reset(seed=0)
    assert time.monotonic() - start < 60
    not_json = tmp_path / "garbage.epJSON"
    not_json.write_text("{ this is not json")
    with pytest.raises(ValueError, match="garbage.epJSON"):
        plants.make("datacenter-eplus", model=str(not_json))


def test_missing_weather_or_model_file_raises_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.epw"):
        plants.make("datacenter-eplus", weather=str(tmp_path / "nowhere.epw"))
    with pytest.raises(FileNotFoundError, match="nomodel.epJSON"):
        plants.make("datacenter-eplus", model=str(tmp_path / "nomodel.epJSON"))


def test_users_own_model_file_with_the_same_names_drives_the_same(tmp_path):
    from plants.datacenter.building import write_epjson
    from plants.datacenter.eplus import engine_version
    path = write_epjson(tmp_path / "my_datacenter.epJSON", version=engine_version())
    own = run(plants.make("datacenter-eplus", model=str(path), days=1), HOLD)
    default = run(plants.make("datacenter-eplus", days=1), HOLD)
    np.testing.assert_allclose(own, default)


def test_the_simplified_building_is_a_named_alternative():
    simplified = run(plants.make("datacenter-eplus", building="simplified", days=1), HOLD)
    official = run(plants.make("datacenter-eplus", days=1), HOLD)
    assert np.isfinite(simplified).all()
    assert np.abs(simplified[1:, 2] - official[1:, 2]).mean() > 0.5     # not the same building
    with pytest.raises(ValueError, match="unknown building 'offical'.*official"):
        plants.make("datacenter-eplus", building="offical")


def test_an_episode_runs_across_new_year_on_one_weather_source():
    # 30 December to 2 January; EnergyPlus's outdoor air, the disturbance handed to the
    # controller and the forecast are one source.
    env = plants.make("datacenter-eplus", city="Chicago", start_day=363, days=4,
                      repeat_weather=True)
    obs, info = env.reset(seed=0)
    forecast = env.forecast(4 * 96)
    seen, told = [], []
    truncated = False
    while not truncated:
        told.append(info["disturbance"][0])
        obs, _, _, truncated, info = env.step(HOLD)
        seen.append(obs[0])
    assert len(seen) == 4 * 96
    np.testing.assert_allclose(seen, told, atol=1e-9)
    np.testing.assert_allclose(seen, forecast[:, 0], atol=1e-9)
    # and the embedded plant is fed the same outdoor air
    embedded = plants.make("datacenter", city="Chicago", start_day=363, days=4,
                           repeat_weather=True)
    embedded.reset(seed=0)
    np.testing.assert_allclose(embedded.forecast(4 * 96)[:, 0], seen, atol=1e-9)


def test_a_controller_may_think_longer_than_the_step_timeout():
    env = plants.make("datacenter-eplus", days=1, step_timeout=0.5)
    env.reset(seed=0)
    env.step(HOLD)
    time.sleep(1.5)              # the controller thinks; EnergyPlus must wait, not abort
    obs = env.step(HOLD)[0]
    assert np.isfinite(obs).all()
    env.close()


def test_the_model_runs_on_the_engines_own_version_tag():
    from plants.datacenter.eplus import engine_version, model_version
    env = plants.make("datacenter-eplus", days=1)
    assert model_version(env._epjson) == engine_version() == env.engine
    assert engine_version() in __import__("plants").datacenter.eplus.CHECKED_ENGINES


def test_the_building_runs_itself_and_reports_what_it_did():
    env = plants.make("datacenter-eplus", days=1)
    env.reset(seed=0)
    for _ in range(48):
        obs, _, _, _, info = env.step_building_control()
    applied = info["applied_action"]
    assert 11.9 < applied[0] < 18.1 and 11.9 < applied[1] < 18.1     # its 12–18 °C manager
    assert 2.0 < applied[2] <= 6.25                                  # West fan's maximum
    assert np.array_equal(info["previous_action"], applied)
    env.close()


def test_close_stops_a_running_simulation_and_its_process():
    threads = threading.active_count()
    env = plants.make("datacenter-eplus", days=3)
    env.reset(seed=0)
    for _ in range(10):
        env.step(HOLD)
    (child,) = multiprocessing.active_children()        # EnergyPlus runs in its own process
    pid = child.pid
    assert threading.active_count() == threads          # and in no thread of this one
    env.close()
    assert multiprocessing.active_children() == []
    with pytest.raises(ProcessLookupError):              # ended and reaped
        os.kill(pid, 0)
    env.close()                          # closing twice is harmless


def test_whole_days_only():
    with pytest.raises(ValueError, match="whole days"):
        plants.make("datacenter-eplus", days=0.5)


def test_compare_puts_both_plants_in_one_table():
    res = toolkit.compare(["datacenter", "datacenter-eplus"], ["rule-based", "pid"],
                          toolkit.Scenario(city="SF", days=1), progress=False)
    assert list(res.table["plant"]) == ["datacenter"] * 2 + ["datacenter-eplus"] * 2
    assert res.table["tvr"].notna().all()
    d = res.trajectories.groupby("plant")["d_L_west"].apply(np.asarray)
    np.testing.assert_array_equal(d["datacenter"][:96], d["datacenter-eplus"][:96])


def test_parallel_episodes_in_processes_match_the_sequential_run():
    from concurrent.futures import ProcessPoolExecutor
    kwargs = dict(plant="datacenter-eplus", controllers=["rule-based", "pid"],
                  scenarios=toolkit.Scenario(city="Sterling", days=1), progress=False)
    seq = toolkit.compare(**kwargs)
    with ProcessPoolExecutor(2) as pool:
        par = toolkit.compare(**kwargs, executor=pool)
    cols = ["controller", "daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh"]
    assert seq.table[cols].equals(par.table[cols])


def test_it_power_follows_the_cpu_loading_of_the_same_step():
    hold = __import__("controllers").make("constant", action=HOLD)
    traj = toolkit.rollout("datacenter-eplus", hold,
                           toolkit.Scenario(city="SF", days=1, seed=4)).trajectory
    dp = np.diff(traj["P_ite"].to_numpy())
    dl = np.diff(traj["d_L_west"].to_numpy())
    same_step = np.corrcoef(dp, dl)[0, 1]
    one_late = np.corrcoef(dp[1:], dl[:-1])[0, 1]
    assert same_step > 0.9 and same_step > one_late


def test_zone_temperatures_answer_a_supply_move_one_step_later_not_two():
    # The room's supply passes its supply plenum, a zone EnergyPlus solves after the HVAC
    # step, so a colder supply at step k reaches the room in step k + 1. The room's mean
    # air temperature is reported in the zone reporting: read after the system timestep's
    # reporting instead, it is the step before's, and the move would show at k + 2.
    def zone_temps(action_at_10):
        env = plants.make("datacenter-eplus", city="SF", days=1)
        env.reset(seed=0)
        temps = []
        for k in range(12):
            obs, *_ = env.step(action_at_10 if k == 10 else HOLD)
            temps.append(obs[1:3])
        env.close()
        return np.array(temps)

    base = zone_temps(HOLD)
    colder = zone_temps(np.array([13.5, 13.5, 7.0, 7.0]))
    assert np.array_equal(base[:11], colder[:11])
    assert np.all(colder[11] < base[11] - 0.5)      # °C
