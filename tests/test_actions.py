"""One safety law in every form (issue 14, item 3): the layer, the wrapper, the feasible
interval and the delta map agree, in numpy and torch."""
import numpy as np
import pytest
import torch

import plants
from controllers.ppo import DeltaActionEnv
from plants.actions import (SafeActions, SafetyLayer, UnsafeActionError, delta_scale,
                            delta_to_action, feasible_interval)


@pytest.mark.parametrize("name", ["datacenter", "single-zone"])
def test_the_layer_the_interval_and_the_delta_map_agree(name):
    spec = plants.make(name).plant_spec
    rng = np.random.default_rng(0)
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    layer = SafetyLayer(spec)
    for _ in range(200):
        previous = rng.uniform(low, high)
        requested = rng.uniform(low - (high - low), high + (high - low))
        lo, hi = feasible_interval(spec, previous)
        safe = layer.apply(requested, previous).action
        assert np.all(lo <= safe) and np.all(safe <= hi)
        np.testing.assert_array_equal(safe, np.clip(requested, lo, hi))
        z = rng.uniform(-1.5, 1.5, spec.n_act)
        action = delta_to_action(z, previous, spec)
        np.testing.assert_array_equal(layer.apply(action, previous).action, action)
        tensor = delta_to_action(torch.as_tensor(z), torch.as_tensor(previous), spec)
        np.testing.assert_array_equal(tensor.numpy(), action)
    assert np.all(delta_scale(spec) <= np.asarray(spec.max_change))


def test_the_wrapper_is_the_layer_and_refuses_unusable_actions():
    env = SafeActions(plants.make("datacenter", days=1))
    env.reset(seed=0)
    layer = SafetyLayer(env.plant_spec)
    previous = np.array(env.plant_spec.nominal_action)
    for requested in ([30.0, 5.0, 0.0, 9.0], [16.0, 16.0, 7.0, 7.0], [np.nan, 16.0, 7.0, 7.0]):
        expected = layer.apply(requested, previous).action
        env.step(requested)
        np.testing.assert_array_equal(env.last.action, expected)
        previous = expected
    with pytest.raises(UnsafeActionError):
        env.step([1.0, 2.0])


def test_ppo_trains_through_the_same_wrapper_and_its_deltas_obey_the_law():
    env = DeltaActionEnv(plants.make("datacenter", days=1))
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, 4))
    assert isinstance(env.safe_env, SafeActions) and env.safe_env.layer.interventions == 0


@pytest.mark.parametrize("name", ["datacenter", "single-zone"])
def test_the_plant_and_the_planner_evaluate_one_reward(name):
    from plants.reward import RewardTerms
    env = plants.make(name, days=1)
    spec = env.plant_spec
    terms = RewardTerms.from_spec(spec)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(5):
        obs, reward, *_ = env.step(rng.uniform(spec.low, spec.high))
        temps = [obs[spec.obs_index(z)] for z in spec.comfort_band]
        power = sum(obs[spec.obs_index(p)] for p in spec.power_observations)
        assert terms.value(temps, power) == reward
        planned, _ = terms.evaluate(torch.as_tensor(obs[None], dtype=torch.float64))
        assert float(planned[0]) == pytest.approx(reward, rel=1e-12, abs=1e-12)


def test_the_reward_is_per_zone():
    import dataclasses

    from plants.reward import RewardTerms
    spec = plants.make("datacenter").plant_spec
    other = dataclasses.replace(spec, comfort_band={"T_west": (22.0, 25.0),
                                                    "T_east": (18.0, 27.0)})
    hot = (26.0, 26.0)
    assert RewardTerms.from_spec(spec).value(hot, 0.0) < \
        RewardTerms.from_spec(other).value(hot, 0.0)
