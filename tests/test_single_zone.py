"""Tests of the single-zone VAV plant: physics, integration, seeding and the gymnasium contract."""
from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import plants
from plants import single_zone as sz
from plants.single_zone import NOMINAL_PARAMS, SingleZonePlant

P = NOMINAL_PARAMS
QUIET = dict(load_profile=0.0, load_noise=0.0)   # no profile, no noise: nominal disturbance


def reference_rhs(x, u, d):
    """The brief's equations transcribed independently in numpy (per hour)."""
    T2, T3, W3 = x
    f, gpm = u
    Qo, Mo, To, Wo = d
    rho, cp, hfg, Vs, Vhe, Ws, hw = (P[k] for k in ("rho", "cp", "hfg", "Vs", "Vhe", "Ws", "hw"))
    dT3 = (60 * f / Vs * (T2 - T3) - 60 * hfg * f / (cp * Vs) * (Ws - W3)
           + (Qo - hfg * Mo) / (rho * cp * Vs))
    dW3 = 60 * f / Vs * (Ws - W3) + Mo / (rho * Vs)
    dT2 = (60 * f / Vhe * (T3 - T2) + 0.25 * 60 * f / Vhe * (To - T3)
           - 60 * f * hw / (cp * Vhe) * ((0.25 * Wo + 0.75 * W3) - Ws)
           - 6000 * gpm / (rho * cp * Vhe))
    return np.array([dT2, dT3, dW3])


def run(env, actions, seed=0):
    """Reset and apply ``actions`` (one row per step); return stacked obs (incl. reset) and infos."""
    obs, info = env.reset(seed=seed)
    out, infos = [obs], []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        out.append(obs)
        infos.append(info)
    return np.array(out), infos


@pytest.fixture(scope="module")
def model():
    return SingleZonePlant(**QUIET).model()


# --------------------------------------------------------------------------- physics

def test_nominal_equilibrium(model):
    x0, u0, d0 = model.x0, model.u0, model.d0
    assert u0[0] == 17000.0 and x0[1] == 71.0
    assert u0[1] == pytest.approx(57.8, abs=0.1)                    # ~58 gpm chilled water
    assert x0[1] - x0[0] == pytest.approx(16.0, abs=0.01)            # Qo/(60 rho Cp f)
    assert x0[2] - P["Ws"] == pytest.approx(d0[1] / (60 * P["rho"] * u0[0]), rel=1e-12)
    dx = model.dynamics(x0, u0, d0)
    assert np.abs(dx[:2]).max() < 1e-6 and abs(dx[2]) < 1e-12
    np.testing.assert_allclose(reference_rhs(x0, u0, d0), 0.0, atol=1e-6)
    spec = SingleZonePlant.plant_spec
    assert np.all(spec.low < u0) and np.all(u0 < spec.high)
    np.testing.assert_allclose(spec.nominal_action, u0)


def test_model_equations_match_independent_transcription(model):
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = [rng.uniform(45, 65), rng.uniform(60, 85), rng.uniform(0.006, 0.014)]
        u = [rng.uniform(4000, 30000), rng.uniform(0, 150)]
        d = [rng.uniform(1e5, 4e5), rng.uniform(50, 300), rng.uniform(30, 105),
             rng.uniform(0.002, 0.02)]
        np.testing.assert_allclose(model.dynamics(x, u, d), reference_rhs(x, u, d),
                                   rtol=1e-10, atol=1e-6)


def test_power_model(model):
    x0, d0 = model.x0, model.d0
    y = model.output(x0, [P["fan_design_flow"], 0.0], d0)
    assert y[3] == pytest.approx(17000 * 2.0 / (6356 * 0.6) * 745.7, rel=1e-4)   # ~6.65 kW
    assert y[4] == 0.0
    y2 = model.output(x0, [2 * P["fan_design_flow"], 60.0], d0)
    assert y2[3] == pytest.approx(8 * y[3])                                      # cubic fan law
    chiller = 6000 * 60 * 0.29307107 / 4.5
    assert y2[4] == pytest.approx(chiller + P["P_pump_design"] * (60 / 150) ** 3)
    np.testing.assert_allclose(y2[:3], x0)


def test_steady_state_holds_for_an_hour():
    env = SingleZonePlant(**QUIET)
    u0 = np.array(env.plant_spec.nominal_action)
    obs, infos = run(env, [u0] * 60)
    drift = np.abs(obs - obs[0]).max(axis=0)
    assert drift[0] < 1e-6 and drift[1] < 1e-6 and drift[2] < 1e-12     # degF, degF, lb/lb
    assert np.all(drift[3:] < 1e-6 * obs[0, 3:])                         # powers, W


def test_more_chilled_water_cools_and_costs_power():
    env = SingleZonePlant(**QUIET)
    u0 = np.array(env.plant_spec.nominal_action)
    base, _ = run(env, [u0] * 30)
    more, _ = run(env, [u0 + [0.0, 5.0]] * 30)
    assert more[-1, 0] < base[-1, 0] - 1.0        # T2 falls by more than a degree
    assert more[-1, 1] < base[-1, 1] - 1.0        # and so does T3
    assert more[-1, 4] > base[-1, 4] + 1000.0     # > 1 kW more chilled-water power
    assert more[-1, 3] == pytest.approx(base[-1, 3])


def test_sensible_load_step_raises_zone_temperature():
    u0 = np.array(SingleZonePlant.plant_spec.nominal_action)
    env = SingleZonePlant(load_step=(0.5, 0.2), **QUIET)
    obs, _ = run(env, [u0] * 120)
    d = env._d
    assert np.all(d[:30, 0] == d[0, 0]) and np.allclose(d[30:, 0], 1.2 * d[0, 0])
    np.testing.assert_allclose(obs[:31, 1], 71.0, atol=1e-6)         # quiet before the step
    assert obs[-1, 1] > 75.0                                         # several degF warmer after
    assert np.all(np.diff(obs[31:, 1]) > 0)


def test_zone_humidity_settles_near_supply_plus_moisture_load():
    env = SingleZonePlant(**QUIET)
    f = 12000.0
    # gpm that holds T3 = 71 degF at this flow, so only W3 moves.
    _, u = sz.equilibrium(flow=f)
    obs, _ = run(env, [u] * 90)
    expected = P["Ws"] + sz.NOMINAL_DISTURBANCE[1] / (60 * P["rho"] * f)
    assert obs[-1, 2] == pytest.approx(expected, rel=1e-4)
    assert obs[-1, 2] > obs[0, 2] + 5e-4           # it really moved from the 17 000 cfm value
    assert obs[-1, 1] == pytest.approx(71.0, abs=0.1)   # slow mode (~20 min) nearly decayed


def test_jacobian_matches_central_differences(model):
    x, u, d = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("d", 4)
    z = ca.vertcat(x, u, d)
    jac = ca.Function("J", [x, u, d], [ca.jacobian(model.f(x, u, d), z)])
    point = np.concatenate([model.x0 + [1.0, -2.0, 1e-3], model.u0 * [0.8, 1.2], model.d0])
    J = np.array(jac(point[:3], point[3:5], point[5:]))
    fd = np.zeros_like(J)
    for j in range(point.size):
        h = 1e-6 * max(abs(point[j]), 1e-3)
        hi, lo = point.copy(), point.copy()
        hi[j] += h
        lo[j] -= h
        fd[:, j] = (model.dynamics(hi[:3], hi[3:5], hi[5:])
                    - model.dynamics(lo[:3], lo[3:5], lo[5:])) / (2 * h)
    scale = np.abs(J).max(axis=1, keepdims=True)
    np.testing.assert_allclose(J / scale, fd / scale, atol=1e-6)


def test_cvodes_step_matches_scipy_bdf():
    env = SingleZonePlant(**QUIET)
    env.reset(seed=0)
    x0 = env._x.copy()
    d = env._d[0]
    a = np.array([19000.0, 66.0])                 # a jump in both inputs: the stiff transient
    obs, *_ = env.step(a)
    ref = solve_ivp(lambda t, x: reference_rhs(x, a, d), (0.0, 60.0 / 3600.0), x0,
                    method="BDF", rtol=1e-11, atol=[1e-9, 1e-9, 1e-13])
    assert ref.success
    err = np.abs(obs[:3] - ref.y[:, -1])
    assert err[0] < 1e-5 and err[1] < 1e-5 and err[2] < 2e-9     # degF, degF, lb/lb (~1e-7 rel)
    assert abs(obs[0] - x0[0]) > 0.5 and abs(obs[1] - x0[1]) > 0.2   # the step moved the state


def test_energy_balance_closes_over_a_day():
    env = SingleZonePlant(load_profile=0.1, load_noise=0.02, load_step=(6.0, 0.2))
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    u = np.array(env.plant_spec.nominal_action)
    e0, total, gross = env.stored_energy(), 0.0, 0.0
    dt = env.plant_spec.control_interval / env.model().time_unit
    truncated = False
    while not truncated:
        u = np.clip(u + rng.uniform(-1, 1, 2) * [300.0, 1.0], [12000, 40], [22000, 80])
        obs, _, _, truncated, info = env.step(u)
        flows = np.array(list(info["heat_flows"].values()))
        total += flows.sum() * dt
        gross += np.abs(flows).sum() * dt
    change = env.stored_energy() - e0
    assert env.step_index == 1440
    assert abs(change) > 1000.0                   # a real change of a degF or more
    assert abs(total - change) < 1e-2 * abs(change)
    assert abs(total - change) < 1e-8 * gross     # in fact exact to integration accuracy


def test_average_power_equals_instantaneous_for_constant_input(model):
    env = SingleZonePlant(**QUIET)
    env.reset(seed=0)
    a = np.array([21000.0, 70.0])
    obs, *_ = env.step(a)
    np.testing.assert_allclose(obs[3:], model.output(model.x0, a, model.d0)[3:], rtol=1e-9)


def test_reward_is_highest_at_target_and_penalises_power():
    reward = sz.SingleZonePlant._reward.value
    assert reward((71.0,), 0.0) == pytest.approx(1.0)
    assert reward((74.0,), 0.0) == pytest.approx(np.exp(-4.5) - 0.1)
    assert reward((71.0,), 30000.0) == pytest.approx(0.7)


# --------------------------------------------------------------------------- model and mismatch

def test_mismatch_changes_model_not_plant():
    env = SingleZonePlant(**QUIET)
    u0 = np.array(env.plant_spec.nominal_action)
    before, _ = run(env, [u0 + [500.0, 3.0]] * 10)
    m1 = env.model(mismatch=0.2, seed=7)
    m2 = env.model(mismatch=0.2, seed=7)
    m3 = env.model(mismatch=0.2, seed=8)
    after, _ = run(env, [u0 + [500.0, 3.0]] * 10)
    np.testing.assert_array_equal(before, after)
    assert env._params == NOMINAL_PARAMS
    assert env.model().params == NOMINAL_PARAMS
    assert m1.params == m2.params and m1.params != m3.params
    for name in sz.UNCERTAIN_PARAMS:
        ratio = m1.params[name] / NOMINAL_PARAMS[name]
        assert ratio != 1.0 and 0.8 <= ratio <= 1.2
    for name in ("rho", "cp", "oa_fraction"):
        assert m1.params[name] == NOMINAL_PARAMS[name]
    # Each model's operating point is an equilibrium of its own dynamics.
    assert np.abs(m1.dynamics(m1.x0, m1.u0, m1.d0)).max() < 1e-6
    assert m1.u0[1] != pytest.approx(env.model().u0[1])


def test_model_metadata(model):
    assert model.time_unit == 3600.0
    assert model.state_names == ("T2", "T3", "W3")
    assert model.input_names == ("f", "gpm")
    assert model.disturbance_names == ("Qo", "Mo", "To", "Wo")
    assert model.output_names == SingleZonePlant.plant_spec.observation_names
    assert model.measured_states == (0, 1, 2)
    assert model.f.size1_out(0) == 3 and model.h.size1_out(0) == 5


# --------------------------------------------------------------------------- seeding, gymnasium

def test_same_seed_same_trajectory_different_seed_differs():
    u0 = np.array(SingleZonePlant.plant_spec.nominal_action)
    env = SingleZonePlant(days=0.1)
    a, _ = run(env, [u0] * 60, seed=11)
    b, _ = run(SingleZonePlant(days=0.1), [u0] * 60, seed=11)
    c, _ = run(env, [u0] * 60, seed=12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_disturbance_profile_and_noise():
    env = SingleZonePlant(load_profile=0.1, load_noise=0.0)
    env.reset(seed=0)
    Qo = env._d[:1440, 0] / sz.NOMINAL_DISTURBANCE[0]
    assert env._d.shape == (1440 + 60, 4)
    assert np.argmax(Qo) // 60 == 14 or np.argmax(Qo) // 60 == 15   # peak at 15:00
    assert Qo.max() == pytest.approx(1.1, abs=1e-4) and Qo.mean() == pytest.approx(1.0)
    np.testing.assert_allclose(env.forecast(3), env._d[:3])
    noisy = SingleZonePlant(load_profile=0.0, load_noise=0.02)
    noisy.reset(seed=0)
    rel = noisy._d[:, :2] / sz.NOMINAL_DISTURBANCE[:2] - 1.0
    assert rel.std() == pytest.approx(0.02, rel=0.1)
    np.testing.assert_array_equal(noisy._d[:, 2:], np.tile(sz.NOMINAL_DISTURBANCE[2:], (1500, 1)))


def test_outdoor_air_from_weather_is_converted_to_degF(monkeypatch):
    class FakeWeather:
        def sample(self, field, start_day, n_steps, interval_s, lookahead_steps=0):
            value = {"dry_bulb": 30.0, "humidity_ratio": 0.012}[field]
            return np.full(n_steps + lookahead_steps, value)

    import plants.weather
    monkeypatch.setattr(plants.weather, "load", lambda city=None, weather=None: FakeWeather())
    env = SingleZonePlant(city="anywhere", days=0.5)
    env.reset(seed=0)
    np.testing.assert_allclose(env._d[:, 2], 86.0)
    np.testing.assert_allclose(env._d[:, 3], 0.012)


def test_bundled_city_weather():
    env = SingleZonePlant(city="SF", days=1, start_day=180)
    env.reset(seed=0)
    To, Wo = env._d[:, 2], env._d[:, 3]
    assert 40.0 < To.min() < To.max() < 100.0 and To.std() > 1.0
    assert 0.002 < Wo.min() < Wo.max() < 0.02


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env
    env = plants.make("single-zone", days=0.05)
    assert isinstance(env, SingleZonePlant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")        # the unbounded observation box is intended
        check_env(env.unwrapped)


# --------------------------------------------------------------------------- options and errors

def test_bad_options_raise():
    with pytest.raises(TypeError, match="load_nosie"):
        SingleZonePlant(load_nosie=0.1)
    with pytest.raises(TypeError):
        plants.make("single-zone", seed=1)
    with pytest.raises(TypeError):
        SingleZonePlant(1.0)
    for bad in (dict(load_profile=-0.1), dict(load_profile=1.0), dict(load_noise=-1),
                dict(load_step=(1.0,)), dict(load_step=(-1.0, 0.2)), dict(load_step=(1.0, -1.5)),
                dict(days=0), dict(start_day=-1)):
        with pytest.raises(ValueError):
            SingleZonePlant(**bad)
    with pytest.raises(ValueError):
        SingleZonePlant().model(mismatch=-0.1)


def test_step_checks():
    env = SingleZonePlant(days=1 / 1440)
    with pytest.raises(RuntimeError, match="reset"):
        env.step([17000.0, 58.0])
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step([17000.0])
    env.step([17000.0, 58.0])
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step([17000.0, 58.0])


def test_integrator_failure_names_step_and_state():
    env = SingleZonePlant(**QUIET)
    env.reset(seed=0)
    env.step(env.plant_spec.nominal_action)

    def failing(**kwargs):
        raise RuntimeError("CV_CONV_FAILURE")

    env._integrator = failing
    with pytest.raises(RuntimeError, match=r"CVODES failed in step 1 from state .*71\.0"):
        env.step(env.plant_spec.nominal_action)
