"""The controller protocol, checked for every registered controller on every plant."""
import copy

import numpy as np
import pytest

import controllers
import plants
import toolkit
from controllers.base import Controller


# Learners at test size: their defaults are the paper's (PPO trains ~20 simulated years).
SMALL = {"ppo": dict(train_timesteps=256, n_steps=128, batch_size=64, n_epochs=1,
                     train_days=1)}


# Copies of one object share its trainings (PPO keeps them on the controller, not in the
# process): PPO trains once per plant here, as compare's copies of one controller do.
_SHARED = {name: controllers.make(name, **options) for name, options in SMALL.items()}


def make_small(name):
    if name in _SHARED:
        return copy.deepcopy(_SHARED[name])
    return controllers.make(name, **SMALL.get(name, {}))


def _needs_model(name):
    return bool(getattr(controllers.controller_class(name), "needs_model", False))


# Every controller on every plant it can run on: model-based controllers need a symbolic
# model, which the EnergyPlus plant does not have (test_model_based_controller_refuses_...).
PAIRS = [(c, p) for c in controllers.names() for p in plants.names()
         if plants.plant_class(p).has_model or not _needs_model(c)]


@pytest.fixture(params=controllers.names())
def controller_name(request):
    return request.param


@pytest.fixture
def env(plant_name):
    # EnergyPlus runs whole days; the others take a short episode.
    days = 0.25 if plants.plant_class(plant_name).has_model else 1
    return plants.make(plant_name, days=days)


def test_model_based_controllers_refuse_a_plant_without_a_model():
    # (linear-mpc does not need one: it identifies an ARX model there by itself)
    without = [p for p in plants.names() if not plants.plant_class(p).has_model]
    assert _needs_model("lqr") and not _needs_model("linear-mpc")
    for name in controllers.names():
        if _needs_model(name):
            for plant in without:
                with pytest.raises(toolkit.RolloutError, match="needs a plant model"):
                    toolkit.rollout(plant, controllers.make(name),
                                    toolkit.Scenario(city="SF", days=1))


def _model_for(ctrl, env):
    """The plant's model for a model-based controller; None for model-free ones."""
    wants = getattr(ctrl, "needs_model", False) or getattr(ctrl, "uses_model", False)
    return env.model() if wants and env.has_model else None


@pytest.mark.parametrize("controller_name, plant_name", PAIRS)
def test_controller_follows_the_protocol(controller_name, env):
    ctrl = make_small(controller_name)
    assert isinstance(ctrl, Controller)
    assert isinstance(ctrl.name, str) and ctrl.name
    spec = env.plant_spec
    model = _model_for(ctrl, env)
    obs, info = env.reset(seed=0)
    ctrl.reset(spec, model, 0)
    for step in toolkit.steps(env, ctrl, obs, info, 5):
        action = np.asarray(step.requested, dtype=float)
        assert action.shape == (spec.n_act,)
        assert np.all(np.isfinite(action))
    assert ctrl.train_env_steps >= 0


@pytest.mark.parametrize("controller_name, plant_name", PAIRS)
def test_controller_is_deterministic_for_a_seed(controller_name, env):
    def actions():
        ctrl = make_small(controller_name)
        model = _model_for(ctrl, env)
        obs, info = env.reset(seed=2)
        ctrl.reset(env.plant_spec, model, 2)
        return np.array([step.requested for step in toolkit.steps(env, ctrl, obs, info, 5)])

    np.testing.assert_array_equal(actions(), actions())


def test_unknown_controller_option_is_rejected(controller_name):
    with pytest.raises(TypeError, match="unknown option"):
        controllers.make(controller_name, definitely_not_an_option=1)


def test_unknown_controller_name_lists_valid_ones():
    with pytest.raises(ValueError, match="rule-based"):
        controllers.make("fuzzy-logic")


def test_constant_controller_checks_its_action():
    env = plants.make("datacenter", days=0.25)
    ctrl = controllers.make("constant", action=[1.0, 2.0])
    with pytest.raises(ValueError, match="4 entries"):
        ctrl.reset(env.plant_spec, None, 0)


def test_pid_tracks_the_comfort_target_on_the_data_center():
    results = toolkit.compare("datacenter", ["pid"], toolkit.Scenario(
        city="SF", days=2, plant_options={"load_noise": 0.0}), progress=False)
    traj = results.trajectories
    second_day = traj[traj["step"] >= 96]
    for zone in ("T_west", "T_east"):
        assert abs(second_day[zone].mean() - 23.5) < 0.3
    assert results.table.loc[0, "tvr"] < 0.05
    assert results.table.loc[0, "clipped_steps"] == 0    # PID respects the limits itself


def test_pid_recovers_from_the_single_zone_load_step():
    scenario = toolkit.Scenario(days=0.5, plant_options={
        "load_step": (1.0, 0.2), "load_profile": 0.0, "load_noise": 0.0})
    traj = toolkit.compare("single-zone", ["pid"], scenario, progress=False).trajectories
    after = traj[traj["time_s"] >= 3 * 3600]        # two hours after the step
    assert np.abs(after["T3"] - 71.0).max() < 0.5


def test_pid_integral_does_not_wind_up_against_a_bound():
    env = plants.make("datacenter", days=1)
    spec = env.plant_spec
    ctrl = controllers.make("pid", target=10.0)     # unreachable: set point pinned low
    obs, info = env.reset(seed=0)
    ctrl.reset(spec, None, 0)
    *_, last = toolkit.steps(env, ctrl, obs, info, 40)
    assert np.allclose(last.requested[:2], spec.low[:2])
    # Integral frozen at saturation: one step with a reachable target un-pins the output.
    ctrl._target[:] = 30.0
    a = ctrl.act(last.next_obs, last.next_info)
    assert np.all(a[:2] > spec.low[:2])


def test_plants_of_one_family_get_the_same_controller_defaults():
    a = plants.plant_class("datacenter").plant_spec
    b = plants.plant_class("datacenter-eplus").plant_spec
    assert a.family == b.family == "datacenter"
    for name in ("rule-based", "pid"):
        obs = np.array([10.0, 24.5, 24.0, 1e5, 3e3])
        info = {"previous_action": np.array(a.nominal_action)}
        actions = []
        for spec in (a, b):
            ctrl = controllers.make(name)
            ctrl.reset(spec, None, 0)
            actions.append(ctrl.act(obs, info))
        np.testing.assert_array_equal(actions[0], actions[1])


def test_random_controller_walks_within_scale_hold_and_seed():
    scenario = toolkit.Scenario(city="SF", days=1, seed=4)
    spec = plants.make("datacenter").plant_spec
    ctrl = controllers.make("random", hold=4, scale=0.5)
    a = toolkit.rollout("datacenter", ctrl, scenario).trajectory[list(spec.action_names)]
    steps = np.diff(a.to_numpy(), axis=0)
    assert np.all(np.abs(steps) <= 0.5 * spec.max_change + 1e-12)
    assert np.abs(steps).max() > 0.1                       # it does move
    again = toolkit.rollout("datacenter", controllers.make("random", hold=4, scale=0.5),
                            scenario).trajectory[list(spec.action_names)]
    np.testing.assert_array_equal(a.to_numpy(), again.to_numpy())
    # a draw is held for 4 steps (actions 0-3, 4-7, ...) unless a bound clips the walk
    inside = (a.to_numpy()[1:] > spec.low) & (a.to_numpy()[1:] < spec.high)
    for first in (0, 4, 8):
        held = np.isclose(steps[first:first + 3], steps[first]) | ~inside[first:first + 3]
        assert held.all()
    assert not np.allclose(steps[2], steps[3])             # a new draw after the hold
    for bad in (dict(hold=0), dict(scale=0.0), dict(scale=2.0)):
        with pytest.raises(ValueError):
            controllers.make("random", **bad)
