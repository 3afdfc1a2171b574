"""The plants are gymnasium environments by gymnasium's own means: registered ids, its
``make`` with its wrappers, and its environment checker; the reward's two parts are in
``info`` under Sinergym's names."""
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import plants

SIZES = {"datacenter": {"days": 1}, "single-zone": {"days": 0.05},
         "datacenter-eplus": {"days": 1}}


@pytest.mark.parametrize("name", plants.names())
def test_gymnasium_make_builds_the_plant_and_its_checker_passes(name):
    env = gymnasium.make(plants.GYMNASIUM_IDS[name], **SIZES[name])
    try:
        assert isinstance(env.unwrapped, plants.plant_class(name))
        assert env.spec.id == plants.GYMNASIUM_IDS[name]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)     # its advice on Box ranges
            check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("name", ["datacenter", "single-zone"])
def test_the_reward_terms_are_in_info_and_add_up_to_the_reward(name):
    env = gymnasium.wrappers.RecordEpisodeStatistics(
        gymnasium.make(plants.GYMNASIUM_IDS[name], **SIZES[name]))
    obs, info = env.reset(seed=0)
    spec = env.unwrapped.plant_spec
    rewards = []
    for _ in range(12):
        obs, reward, terminated, truncated, info = env.step(np.array(spec.nominal_action))
        assert info["comfort_term"] + info["energy_term"] == reward
        assert info["energy_term"] < 0                  # power costs reward
        rewards.append(reward)
    assert len(set(rewards)) > 1


def test_a_module_prefixed_id_imports_the_plants_itself():
    env = gymnasium.make("plants:hvac-toolkit/DataCenter-v0", days=1)
    assert env.unwrapped.plant_spec.name == "datacenter"
    env.close()
