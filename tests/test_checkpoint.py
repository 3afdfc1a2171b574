"""Checkpoints of the learning controllers: a restored controller continues exactly, and a
crafted file is refused with a named error before anything in it runs."""
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import plants
import toolkit
from controllers.neural.checkpoint import CheckpointError
from controllers.neural.dagger import DAggerController
from controllers.neural.mbrl import MBRLController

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
    applied = [step.safe.action for step in toolkit.steps(
        env, ctrl, obs, info, env.n_steps - start, previous=recorded[start - 1])]
    return np.array(applied), names


@pytest.mark.parametrize("cls, extra", [
    (MBRLController, {}), (DAggerController, {}),
    # an ensemble (each member's weights, Adam state, normaliser), CEM's warm start and
    # the flow demand's load travel too
    (MBRLController, dict(ensemble=2, sampler="cem", cover_flow_demand=True))])
def test_restored_controller_continues_identically(cls, extra, tmp_path):
    path = tmp_path / "ctrl.pt"
    ctrl = cls(checkpoint=path, checkpoint_every_days=1, **SMALL, **extra)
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
    ctrl._train()                # a retrain continues from the restored Adam state
    again._train()
    for name, param in ctrl.net.state_dict().items():
        assert torch.equal(param, again.net.state_dict()[name]), name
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


# ------------------------------------------------------------------ crafted files
class _Payload:
    """Unpickling this writes ``marker``: what a crafted checkpoint could do."""

    def __init__(self, marker):
        self.marker = Path(marker)

    def __reduce__(self):
        return (Path.write_text, (self.marker, "pwned"))


def _fresh_checkpoint(path, cls=MBRLController):
    """A valid checkpoint of a controller reset on the data center (no rollout: fast)."""
    ctrl = cls(**SMALL)
    ctrl.reset(plants.plant_class("datacenter").plant_spec, None, 0)
    return ctrl, ctrl.save(path)


def _rewrite(path, edit_manifest=None, edit_arrays=None):
    """Rewrite a checkpoint with its JSON and/or arrays edited in place."""
    with zipfile.ZipFile(path) as archive:
        manifest = json.loads(archive.read("checkpoint.json"))
        with np.load(io.BytesIO(archive.read("arrays.npz"))) as npz:
            arrays = dict(npz)
    if edit_manifest:
        edit_manifest(manifest)
    if edit_arrays:
        edit_arrays(manifest["state"], arrays)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("checkpoint.json", json.dumps(manifest))
        archive.writestr("arrays.npz", buffer.getvalue())


def _weight_key(state, name):
    """The arrays.npz key of network weight ``name`` in a checkpoint's JSON state."""
    net = dict(state["net"]["items"])
    tensor = dict(net["weights"]["items"])[name]
    return tensor["array"]["key"]


def test_a_pickle_is_refused_and_does_not_run(tmp_path):
    marker, path = tmp_path / "pwned", tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps(_Payload(marker)))
    pickle.loads(path.read_bytes())                 # the payload is live ...
    assert marker.exists()
    marker.unlink()
    with pytest.raises(CheckpointError, match="evil.pt is not a readable controller checkpoint"):
        MBRLController.load(path)
    assert not marker.exists()                      # ... and loading did not run it


def test_a_torch_file_is_refused_and_does_not_run(tmp_path):
    marker, path = tmp_path / "pwned", tmp_path / "evil.pt"
    # what the pickled checkpoints of format 1 looked like, with a payload inside
    torch.save({"format": 1, "controller": _Payload(marker)}, path)
    torch.load(path, weights_only=False)
    assert marker.exists()
    marker.unlink()
    with pytest.raises(CheckpointError, match="pickled torch file"):
        MBRLController.load(path)
    assert not marker.exists()


def test_a_pickled_array_in_a_checkpoint_is_refused_and_does_not_run(tmp_path):
    marker = tmp_path / "pwned"
    _, path = _fresh_checkpoint(tmp_path / "c.ckpt")

    def plant(state, arrays):
        arrays[state["_last_action"]["key"]] = np.array([_Payload(marker)], dtype=object)
    _rewrite(path, edit_arrays=plant)
    with pytest.raises(CheckpointError, match="Object arrays cannot be loaded"):
        MBRLController.load(path)
    assert not marker.exists()


def test_a_wrong_format_version_is_refused_naming_it(tmp_path):
    _, path = _fresh_checkpoint(tmp_path / "c.ckpt")
    _rewrite(path, edit_manifest=lambda m: m.update(version=3))
    with pytest.raises(CheckpointError, match="c.ckpt has checkpoint format version 3; this "
                                              "code reads version 2"):
        MBRLController.load(path)


def test_a_truncated_checkpoint_is_refused(tmp_path):
    _, path = _fresh_checkpoint(tmp_path / "c.ckpt")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="c.ckpt is not a readable controller checkpoint"):
        MBRLController.load(path)


def _set_class(state, name):
    state["_default"]["class"] = name


def _set_option(manifest, name, value):
    items = manifest["state"]["options"]["items"]
    items[:] = [pair for pair in items if pair[0] != name] + [[name, value]]


@pytest.mark.parametrize("edit_manifest, edit_arrays, message", [
    (lambda m: m.update(format="pickle"), None, "format 'pickle'"),
    (lambda m: m.update(cls=1), None, r"needs the entries \['class', 'format'"),
    (lambda m: m.update({"class": "os.system"}), None,
     "not a MBRLController checkpoint \\(found 'os.system'\\)"),
    (lambda m: _set_class(m["state"], "subprocess.Popen"), None,
     "_default: class 'subprocess.Popen' is not one a checkpoint may hold"),
    (lambda m: m["state"].pop("trainings"), None, r"lacks \['trainings'\]"),
    (lambda m: m["state"].update(surprise=1), None, r"has unknown \['surprise'\]"),
    (lambda m: m["state"].update(trainings="2"), None, "trainings is of type str, expected int"),
    (lambda m: m["state"].update(horizon=4), None, r"has unknown \['horizon'\]"),
    (lambda m: _set_option(m, "horizon", 99), None,
     "its options and plant do not make a MBRLController: ValueError: .*horizon"),
    (lambda m: m["state"].update(rng={"type": "numpy.Generator", "state": "x"}), None,
     "rng: bit generator .NoneType. is not one of"),
    (lambda m: m["state"].update(log={"type": "exec", "code": "print()"}), None,
     "log: not a value a checkpoint holds \\(type 'exec'\\)"),
    (None, lambda s, a: a.update({s["_last_action"]["key"]: np.zeros(5)}),
     r"_last_action has shape \(5,\)"),
    (None, lambda s, a: a.update({_weight_key(s, "head.bias"): np.zeros(3, np.float32)}),
     "net: weights do not fit: (?s:.*)size mismatch for head.bias"),
    (None, lambda s, a: a.update(stray=np.zeros(1)), "holds arrays nothing refers to"),
])
def test_an_edited_checkpoint_is_refused_naming_the_fault(tmp_path, edit_manifest, edit_arrays,
                                                          message):
    _, path = _fresh_checkpoint(tmp_path / "c.ckpt")
    _rewrite(path, edit_manifest, edit_arrays)
    with pytest.raises(CheckpointError, match=message):
        MBRLController.load(path)


def test_fresh_and_unreset_controllers_round_trip(tmp_path):
    ctrl, path = _fresh_checkpoint(tmp_path / "c.ckpt", DAggerController)
    again = DAggerController.load(path)
    assert again.planner is None and not again.trained and again._seed == ctrl._seed
    for mine, theirs in ((again, ctrl), (again._default, ctrl._default)):
        assert type(mine) is type(theirs)
        assert mine.rng.bit_generator.state == theirs.rng.bit_generator.state
    never_reset = MBRLController(**SMALL, name="mine").save(tmp_path / "n.ckpt")
    assert MBRLController.load(never_reset).name == "mine"


def test_save_names_what_it_cannot_store(tmp_path):
    ctrl, _ = _fresh_checkpoint(tmp_path / "c.ckpt")
    ctrl.surprise = object()
    with pytest.raises(TypeError, match="cannot checkpoint surprise: a builtins.object"):
        ctrl.save(tmp_path / "d.ckpt")


def test_automatic_checkpoints_go_where_load_is_told(tmp_path):
    ctrl = MBRLController(**SMALL, checkpoint=tmp_path / "auto.ckpt")
    ctrl.reset(plants.plant_class("datacenter").plant_spec, None, 0)
    path = ctrl.save(tmp_path / "auto.ckpt")
    assert MBRLController.load(path).checkpoint is None    # the file's path is not reused
    again = MBRLController.load(path, checkpoint=tmp_path / "next.ckpt")
    assert again.checkpoint == again.options["checkpoint"] == tmp_path / "next.ckpt"
    with pytest.raises(ValueError, match="is a folder"):
        MBRLController.load(path, checkpoint=tmp_path)
