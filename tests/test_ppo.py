"""The PPO baseline (stable-baselines3) behind the controller protocol, with tiny trainings."""
from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest

import stable_baselines3  # noqa: F401,E402  (the rl extra is part of the test install)

import plants
import toolkit
from controllers.ppo import PAPER_PPO, DeltaActionEnv, ObsNormaliser, PPOController
from plants.actions import delta_to_action

TINY = dict(train_timesteps=512, n_steps=256, batch_size=64, n_epochs=1, train_days=2)


@pytest.fixture(scope="module")
def trained():
    """One tiny training shared by the tests that only need some trained policy."""
    return PPOController(**TINY).train("datacenter")


def _within_rate(action, previous, spec):
    return np.all(np.abs(action - previous) <= spec.max_change + 1e-9)


def test_defaults_are_the_papers():
    c = PPOController()
    assert c.name == "ppo" and c.needs_model is False
    assert c.train_timesteps == 7008 * 100
    for key, value in PAPER_PPO.items():
        assert getattr(c, key) == value
    assert (c.gamma, c.gae_lambda, c.clip_range, c.ent_coef, c.vf_coef) == \
        (0.95, 0.98, 0.2, 0.01, 1.0)
    assert (c.learning_rate, c.n_steps, c.n_epochs, c.batch_size, c.max_grad_norm) == \
        (5e-3, 7008, 4, 128, 0.5)
    assert c.train_city == "SF" and c.train_days == 365 and c.device == "cpu"
    with pytest.raises(TypeError):
        PPOController(bogus=1)
    with pytest.raises(ValueError):
        PPOController(n_steps=0)


def test_normaliser_is_the_papers_on_the_datacenter():
    spec = plants.make("datacenter", days=1).plant_spec
    norm = ObsNormaliser(spec)
    tc = 23.5
    obs = np.array([10.0, 24.0, 22.0, 1.2e5, 8e3])
    x = norm(obs, spec.nominal_action)
    expected = (obs - [tc, tc, tc, 1e5, 5e3]) / [30, 30, 30, 1e5, 1e4]
    assert x.shape == (9,)
    np.testing.assert_allclose(x[:5], expected, rtol=1e-6)
    np.testing.assert_allclose(x[5:], 0.0, atol=1e-7)       # nominal = middle of the bounds
    np.testing.assert_allclose(norm(obs, spec.high)[5:], 1.0, rtol=1e-6)
    np.testing.assert_allclose(norm(obs, spec.low)[5:], -1.0, rtol=1e-6)


def test_wrapper_maps_delta_to_rate_limited_clipped_action():
    env = DeltaActionEnv(plants.make("datacenter", days=1))
    spec = env.spec_
    x, info = env.reset(seed=0)
    assert env.action_space.shape == (4,) and env.observation_space.shape == (9,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert x.shape == (9,) and np.all(np.isfinite(x))
    prev = np.array(spec.nominal_action)
    np.testing.assert_allclose(env.to_action(np.ones(4)), np.clip(prev + spec.max_change,
                                                                   spec.low, spec.high))
    np.testing.assert_allclose(env.to_action(-np.ones(4)), np.clip(prev - spec.max_change,
                                                                    spec.low, spec.high))
    # Drive to the upper bounds: +1 saturates at high, then -1 steps down by exactly Δ.
    for _ in range(12):
        x, r, term, trunc, info = env.step(np.ones(4, dtype=np.float32))
        assert np.isfinite(r)
        assert np.all(info["action"] <= spec.high) and np.all(info["action"] >= spec.low)
    np.testing.assert_allclose(env.previous_action, spec.high)
    np.testing.assert_allclose(env.to_action(np.ones(4)), spec.high)
    np.testing.assert_allclose(env.to_action(-np.ones(4)), spec.high - spec.max_change)
    np.testing.assert_allclose(env.to_action(5 * np.ones(4)), spec.high)   # z clipped to ±1
    # previous_action seen by the policy is the applied action
    np.testing.assert_allclose(x[5:], 1.0, rtol=1e-6)
    np.testing.assert_allclose(delta_to_action(np.zeros(4), spec.low, spec), spec.low)


def test_protocol_reset_trains_and_actions_are_safe():
    c = PPOController(**TINY, cache=False)
    env = plants.make("datacenter", days=1)
    spec = env.plant_spec
    obs, info = env.reset(seed=0)
    c.reset(spec, None, 0)
    assert c.trained
    assert c.train_env_steps >= TINY["train_timesteps"]
    for step in toolkit.steps(env, c, obs, info, 20):
        a = step.requested
        assert a.shape == (4,) and np.all(np.isfinite(a))
        assert np.all(a >= spec.low) and np.all(a <= spec.high)
        assert _within_rate(a, step.info["previous_action"], spec)
    # a second reset keeps the policy (no retraining)
    model = c._model
    c.reset(spec, None, 1)
    assert c._model is model and c.train_env_steps >= TINY["train_timesteps"]


def test_nan_observation_holds_previous_action(trained):
    env = plants.make("datacenter", days=1)
    obs, info = env.reset(seed=0)
    trained.reset(env.plant_spec, None, 0)
    bad = obs.copy()
    bad[1] = np.nan
    a = trained.act(bad, info)
    np.testing.assert_allclose(a, info["previous_action"])
    assert trained.invalid_observations == 1


def test_same_seed_same_policy():
    """On CPU stable-baselines3 with a fixed seed is bit-reproducible (checked exactly)."""
    env = plants.make("datacenter", days=1)
    obs, info = env.reset(seed=3)
    spec = env.plant_spec
    actions = []
    for _ in range(2):
        c = PPOController(**TINY, seed=7).train("datacenter")
        c.reset(spec, None, 0)
        actions.append(c.act(obs, info))
    np.testing.assert_array_equal(actions[0], actions[1])


def test_copies_share_policy_and_pickle(trained, tmp_path):
    env = plants.make("datacenter", days=1)
    obs, info = env.reset(seed=0)
    spec = env.plant_spec
    trained.reset(spec, None, 0)
    a = trained.act(obs, info)
    dup = copy.deepcopy(trained)
    assert dup._model is trained._model and dup.train_env_steps == trained.train_env_steps
    back = pickle.loads(pickle.dumps(trained))
    back.reset(spec, None, 0)
    np.testing.assert_allclose(back.act(obs, info), a, rtol=1e-6)
    path = tmp_path / "ppo_policy.zip"
    trained.save(path)
    loaded = PPOController(policy_path=str(path))
    loaded.reset(spec, None, 0)
    assert loaded.train_env_steps == trained.train_env_steps
    np.testing.assert_array_equal(loaded.act(obs, info), a)      # the same weights


class _Payload:
    """Unpickling this writes ``marker``: what a crafted policy file could do."""

    def __init__(self, marker):
        self.marker = Path(marker)

    def __reduce__(self):
        return (Path.write_text, (self.marker, "pwned"))


def test_a_stable_baselines3_zip_is_refused_and_does_not_run(trained, tmp_path):
    import base64
    import json
    import zipfile

    import cloudpickle
    from stable_baselines3 import PPO
    from controllers.neural.checkpoint import CheckpointError
    genuine, crafted, marker = tmp_path / "sb3.zip", tmp_path / "crafted.zip", tmp_path / "pwned"
    trained._model.save(genuine)
    # PPO.load unpickles every ":serialized:" entry of the zip's "data": add one
    with zipfile.ZipFile(genuine) as src, zipfile.ZipFile(crafted, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "data":
                entries = json.loads(data)
                entries["extra"] = {":serialized:": base64.b64encode(
                    cloudpickle.dumps(_Payload(marker))).decode()}
                data = json.dumps(entries)
            dst.writestr(item, data)
    PPO.load(crafted)                                    # the payload is live ...
    assert marker.exists()
    marker.unlink()
    spec = plants.plant_class("datacenter").plant_spec
    for path in (genuine, crafted):
        with pytest.raises(CheckpointError, match="is a stable-baselines3 zip"):
            PPOController().load(path, spec)
    assert not marker.exists()                           # ... and PPOController did not run it
    saved = trained.save(tmp_path / "policy.ckpt")
    with zipfile.ZipFile(saved) as archive:
        manifest = json.loads(archive.read("checkpoint.json"))
        arrays = archive.read("arrays.npz")
    manifest["state"]["action_size"] = 3
    with zipfile.ZipFile(saved, "w") as archive:
        archive.writestr("checkpoint.json", json.dumps(manifest))
        archive.writestr("arrays.npz", arrays)
    with pytest.raises(CheckpointError, match="cannot be rebuilt(?s:.*)size mismatch"):
        PPOController().load(saved, spec)


def test_compare_runs_and_reports_train_env_steps():
    res = toolkit.compare("datacenter", {"ppo": PPOController(**TINY)},
                          toolkit.Scenario(city="SF", days=1), progress=False)
    row = res.table.iloc[0]
    assert row["controller"] == "ppo"
    assert row["train_env_steps"] >= TINY["train_timesteps"]
    assert np.isfinite(row["daily_avg_power_kw"]) and 0.0 <= row["tvr"] <= 1.0


def test_compare_with_pretrained_does_not_retrain(trained):
    steps = trained.train_env_steps
    res = toolkit.compare("datacenter", {"ppo": trained},
                          [toolkit.Scenario(city="SF", days=1),
                           toolkit.Scenario(city="Chicago", days=1)], progress=False)
    assert list(res.table["train_env_steps"]) == [steps, steps]


def test_train_on_factory_records_learning_curve():
    def factory(**kw):
        return plants.make("datacenter", load_noise=0.0, **kw)

    c = PPOController(**TINY).train(factory, city="Chicago", days=1, total_timesteps=256)
    assert c.train_env_steps == 256
    assert len(c.learning_curve) == 1
    steps, reward = c.learning_curve[0]
    assert steps == 256 and np.isfinite(reward)


def test_train_plant_option_and_mismatched_plant():
    c = PPOController(**TINY, train_plant="datacenter")
    spec = plants.make("single-zone", days=1).plant_spec
    with pytest.raises(ValueError, match="does not fit"):
        c.reset(spec, None, 0)      # trained on the data center: 9 inputs, 4 outputs


def test_a_plant_name_is_built_by_the_toolkit_a_factory_needs_nothing(monkeypatch):
    """Controllers do not import plants: ``train("datacenter")`` builds the plant through the
    plant maker the toolkit installs (``import toolkit``); a factory works without one."""
    import controllers.base
    monkeypatch.setattr(controllers.base, "_plant_maker", None)
    with pytest.raises(RuntimeError, match="import toolkit"):
        PPOController(**TINY).train("datacenter")

    def factory(**kw):
        return plants.make("datacenter", **kw)

    assert PPOController(**TINY).train(factory, total_timesteps=256).train_env_steps == 256
