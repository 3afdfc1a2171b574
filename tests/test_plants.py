"""Physics checks run on every registered plant (parametrised over ``plants.names()``).

A new plant must add one entry to ``RESPONSES`` (which action moves which observation, and in
which direction); the test fails, rather than skips, for a plant without one.
"""
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import plants

# Each entry: (action to change, relative change, {observation: expected sign of its change})
# measured one step after the change from the nominal equilibrium, plus the disturbance to hold.
RESPONSES = {
    "datacenter": {
        # Summer afternoon (30 °C, dew point 15 °C) so the coil works, not only the economizer.
        "disturbance": [30.0, 15.0, 0.8, 0.8],
        "moves": [
            ("TS_west", -1.0, {"T_west": -1, "P_hvac": +1}),
            ("TS_east", -1.0, {"T_east": -1, "P_hvac": +1}),
            ("F_west", +1.0, {"T_west": -1, "P_hvac": +1}),
            ("F_east", +1.0, {"T_east": -1, "P_hvac": +1}),
        ],
    },
    "single-zone": {
        "disturbance": None,
        "moves": [
            ("gpm", +5.0, {"T2": -1, "T3": -1, "P_chw": +1}),
            ("f", +1000.0, {"P_fan": +1}),
        ],
    },
}

SHORT = {"days": 1}
#: Plants with a symbolic model and an exposed state: the physics checks run on these.
MODEL_PLANTS = [n for n in plants.names() if plants.plant_class(n).has_model]


def make(name, **kw):
    return plants.make(name, **{**SHORT, **kw})


@pytest.fixture(params=plants.names())
def name(request):
    return request.param


@pytest.fixture(params=MODEL_PLANTS)
def model_name(request):
    return request.param


def test_plants_without_a_model_say_so(name):
    if plants.plant_class(name).has_model:
        assert make(name).model().nx > 0
    else:
        with pytest.raises(NotImplementedError, match="no symbolic model"):
            make(name).model()


def test_every_plant_has_response_expectations(model_name):
    assert model_name in RESPONSES, f"add the expected actuator responses of {model_name!r} to RESPONSES"


# The checker recommends normalised spaces; the plants act in physical units by design.
@pytest.mark.filterwarnings("ignore:.*(symmetric and normalized|infinity):UserWarning")
def test_gymnasium_env_checker_passes(name):
    env = make(name)
    check_env(env, skip_render_check=True)


def test_spec_matches_spaces(name):
    env = make(name)
    spec = env.plant_spec
    assert env.observation_space.shape == (spec.n_obs,)
    np.testing.assert_array_equal(env.action_space.low, spec.low)
    np.testing.assert_array_equal(env.action_space.high, spec.high)
    assert np.all(spec.low <= np.array(spec.nominal_action))
    assert np.all(np.array(spec.nominal_action) <= spec.high)
    for obs, (lo, hi) in spec.comfort_band.items():
        assert lo < spec.comfort_target[obs] < hi


def test_model_nominal_point_is_equilibrium_inside_bounds(model_name):
    env = make(model_name)
    model = env.model()
    spec = env.plant_spec
    dx = model.dynamics(model.x0, model.u0, model.d0)
    scale = np.maximum(np.abs(model.x0), 1e-3)
    assert np.all(np.abs(dx) / scale < 1e-9)
    assert np.all(model.u0 >= spec.low) and np.all(model.u0 <= spec.high)
    y = model.output(model.x0, model.u0, model.d0)
    assert y.shape == (spec.n_obs,) and np.all(np.isfinite(y))


def test_plant_holds_steady_state_at_nominal_point(model_name):
    env = make(model_name)
    model = env.model()
    obs, _ = env.reset(seed=0, options={"state": model.x0, "disturbance": model.d0})
    for _ in range(10):
        obs, *_ = env.step(model.u0)
    np.testing.assert_allclose(env.state, model.x0, rtol=1e-6, atol=1e-6)
    y = model.output(model.x0, model.u0, model.d0)
    np.testing.assert_allclose(obs, y, rtol=1e-6, atol=1e-6)


def test_actuator_responses_are_monotone(model_name):
    env = make(model_name)
    spec = env.plant_spec
    model = env.model()
    table = RESPONSES[model_name]
    d = model.d0 if table["disturbance"] is None else np.array(table["disturbance"])

    def one_step(action):
        env.reset(seed=0, options={"state": model.x0, "disturbance": d})
        env.step(model.u0)          # settle the interval averages at the nominal action
        obs, *_ = env.step(action)
        return obs

    base = one_step(model.u0)
    for action_name, change, expected in table["moves"]:
        u = model.u0.copy()
        u[spec.action_index(action_name)] += change
        moved = one_step(u)
        for obs_name, sign in expected.items():
            i = spec.obs_index(obs_name)
            delta = moved[i] - base[i]
            assert np.sign(delta) == sign, (
                f"{action_name} {change:+g}: {obs_name} changed by {delta:+.4g}, expected sign "
                f"{sign:+d}")


def test_zone_energy_balance_closes_over_a_day(model_name):
    env = make(model_name)
    spec = env.plant_spec
    dt = spec.control_interval / env.model().time_unit
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    e0 = env.stored_energy()
    inflow, gross = 0.0, 0.0
    action = np.array(spec.nominal_action)
    for _ in range(env.n_steps):
        # a random walk within the rate limits exercises every regime of the model
        action = np.clip(action + rng.uniform(-0.5, 0.5, spec.n_act) * spec.max_change,
                         spec.low, spec.high)
        *_, info = env.step(action)
        flows = info["heat_flows"]
        inflow += sum(flows.values()) * dt
        gross += sum(abs(v) for v in flows.values()) * dt
    stored = env.stored_energy() - e0
    assert abs(stored - inflow) <= 0.01 * gross, (stored, inflow, gross)


def test_casadi_jacobian_matches_finite_differences(model_name, rng):
    import casadi as ca
    model = make(model_name).model()
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    d = ca.SX.sym("d", model.nd)
    jac = ca.Function("J", [x, u, d], [ca.jacobian(model.f(x, u, d), ca.vertcat(x, u))])
    for scale in (0.0, 0.02):        # at the nominal point and near it
        x0 = model.x0 * (1 + scale * rng.uniform(-1, 1, model.nx))
        u0 = model.u0 * (1 + scale * rng.uniform(-1, 1, model.nu))
        analytic = np.asarray(jac(x0, u0, model.d0))
        z0 = np.concatenate([x0, u0])
        numeric = np.zeros_like(analytic)
        for j in range(len(z0)):
            h = 1e-6 * max(abs(z0[j]), 1e-3)
            zp, zm = z0.copy(), z0.copy()
            zp[j] += h
            zm[j] -= h
            fp = model.dynamics(zp[:model.nx], zp[model.nx:], model.d0)
            fm = model.dynamics(zm[:model.nx], zm[model.nx:], model.d0)
            numeric[:, j] = (fp - fm) / (2 * h)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-4,
                                   atol=1e-6 * np.abs(analytic).max())


def test_plant_step_matches_its_model_integrated_by_scipy(model_name):
    env = make(model_name)
    model = env.model()
    spec = env.plant_spec
    u = model.u0 + 0.1 * (spec.high - spec.low) * np.where(np.arange(model.nu) % 2, -1, 1)
    u = np.clip(u, spec.low, spec.high)
    env.reset(seed=0, options={"state": model.x0, "disturbance": model.d0})
    env.step(u)
    span = spec.control_interval / model.time_unit
    ref = solve_ivp(lambda t, x: model.dynamics(x, u, model.d0), (0, span), model.x0,
                    method="BDF", rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(env.state, ref.y[:, -1], rtol=1e-5, atol=1e-7)


def test_same_seed_same_trajectory_different_seed_differs(name):
    def run(seed):
        env = make(name)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(30):
            obs, *_ = env.step(np.array(env.plant_spec.nominal_action))
            out.append(obs)
        return np.array(out)

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_model_mismatch_perturbs_parameters_not_the_plant(model_name):
    env = make(model_name)
    nominal = env.model()
    perturbed = env.model(mismatch=0.2, seed=1)
    assert nominal.params != perturbed.params
    assert env.model(mismatch=0.2, seed=1).params == perturbed.params
    assert env.model().params == nominal.params


def test_bad_actions_are_rejected_with_names(name):
    env = make(name)
    env.reset(seed=0)
    n = env.plant_spec.n_act
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(n + 1))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.full(n, np.nan))
    with pytest.raises(TypeError, match="numeric"):
        env.step(["a"] * n)


def test_out_of_bounds_action_saturates_and_is_reported(name):
    env = make(name)
    env.reset(seed=0)
    *_, info = env.step(env.plant_spec.high * 10)
    assert info["saturated"]
    *_, info = env.step(np.array(env.plant_spec.nominal_action))
    assert not info["saturated"]


def test_unknown_options_are_rejected(name):
    with pytest.raises(TypeError, match="unknown option"):
        make(name, colour="red")
    env = make(name)
    with pytest.raises(TypeError, match="unknown option"):
        env.reset(options={"colour": 1})
    with pytest.raises(ValueError, match="disturbance"):
        env.reset(options={"disturbance": [1.0]})


def test_episode_is_truncated_after_its_days(name):
    days = 0.25 if plants.plant_class(name).has_model else 1     # EnergyPlus: whole days
    env = make(name, days=days)
    env.reset(seed=0)
    steps = 0
    while True:
        *_, truncated, _ = env.step(np.array(env.plant_spec.nominal_action))
        steps += 1
        if truncated:
            break
    assert steps == env.n_steps == int(round(days * 86400 / env.plant_spec.control_interval))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array(env.plant_spec.nominal_action))


def test_unknown_plant_name_lists_valid_ones():
    with pytest.raises(ValueError, match="datacenter"):
        plants.make("warehouse")


def test_forecast_is_the_future_disturbance_table(name):
    env = make(name)
    env.reset(seed=5)
    assert len(env.disturbance_names) == env.forecast(1).shape[1]
    first = env.forecast(4)
    *_, info = env.step(np.array(env.plant_spec.nominal_action))
    np.testing.assert_array_equal(env.forecast(3), first[1:4])
    np.testing.assert_array_equal(info["disturbance"], first[1])


def test_spec_description_names_every_sensor_and_actuator(name):
    spec = make(name).plant_spec
    text = spec.describe()
    for n in spec.observation_names + spec.action_names:
        assert n in text
