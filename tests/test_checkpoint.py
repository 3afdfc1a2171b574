"""Checkpoints of the learning controllers: a restored controller continues exactly."""
import numpy as np
import pytest

import plants
import toolkit
from controllers.neural.dagger import DAggerController
from controllers.neural.mbrl import MBRLController
from plants.spec import Transition

SMALL = dict(init_steps=96 * 2, epochs=2, candidates=128, window=5, horizon=3, hidden=8,
             dataset_days=3, retrain_every_days=1, device="cpu", threads=1)
SCENARIO = toolkit.Scenario(city="SF", days=4)


def _continue(ctrl, trajectory, start):
    """Drive ``ctrl`` from step ``start`` on a plant brought there by replaying the
    recorded actions; return the actions it applies from then on."""
    spec = plants.make("datacenter").plant_spec
    names = list(spec.action_names)
    recorded = trajectory[names].to_numpy()
    env = toolkit.build_plant("datacenter", SCENARIO)
    obs, info = env.reset(seed=SCENARIO.seed)
    for k in range(start):
        obs, _, _, _, info = env.step(recorded[k])
    safety = toolkit.SafetyLayer(spec)
    previous = recorded[start - 1]
    applied = []
    for _ in range(start, env.n_steps):
        safe = safety.apply(ctrl.act(obs, info), previous)
        next_obs, reward, term, trunc, next_info = env.step(safe.action)
        ctrl.observe(Transition(obs, safe.action, reward, next_obs, term, trunc, next_info))
        applied.append(safe.action)
        previous, obs, info = safe.action, next_obs, next_info
    return np.array(applied), names


@pytest.mark.parametrize("cls", [MBRLController, DAggerController])
def test_restored_controller_continues_identically(cls, tmp_path):
    path = tmp_path / "ctrl.pt"
    ctrl = cls(checkpoint=path, checkpoint_every_days=1, **SMALL)
    result = toolkit.rollout("datacenter", ctrl, SCENARIO)
    assert path.is_file()
    restored = cls.load(path)
    start = restored._steps
    assert start == 3 * 96                  # the last automatic checkpoint: start of day 4
    assert restored.trained and restored.trainings == 2   # at steps 192 and 288
    assert restored.dataset_steps() == 3 * 96
    applied, names = _continue(restored, result.trajectory, start)
    expected = result.trajectory[names].to_numpy()[start:]
    np.testing.assert_array_equal(applied, expected)
    # the planner really acted after the restore (the comparison is not of PID steps)
    assert {e["phase"] for e in restored.log[start:]} - {"initial", "recovering"}
    assert restored.trainings == ctrl.trainings


def test_save_between_steps_and_load_errors(tmp_path):
    ctrl = MBRLController(**SMALL)
    toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
    path = ctrl.save(tmp_path / "manual.pt")
    again = MBRLController.load(path)
    for name, param in ctrl.net.state_dict().items():
        assert np.array_equal(param.numpy(), again.net.state_dict()[name].numpy()), name
    assert again.net.optimizer.state_dict()["state"].keys() == \
        ctrl.net.optimizer.state_dict()["state"].keys()
    np.testing.assert_array_equal(again.net.normalizer.state_mean,
                                  ctrl.net.normalizer.state_mean)
    assert not list(tmp_path.glob(".*.tmp"))            # the temporary file was renamed
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        MBRLController.load(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a readable controller checkpoint"):
        MBRLController.load(junk)
    with pytest.raises(ValueError, match="not a DAggerController checkpoint"):
        DAggerController.load(path)
    with pytest.raises(ValueError, match="checkpoint folder .* does not exist"):
        MBRLController(checkpoint=tmp_path / "nowhere" / "c.pt")
    with pytest.raises(ValueError, match="checkpoint_every_days"):
        MBRLController(checkpoint_every_days=0)
