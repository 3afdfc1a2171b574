"""A store that checks itself (issue 13, finding 4): each corruption is found, named, and healed
by a sweep; records are strict JSON; files are readable by the group."""
import json
import math
import stat

import pytest

import toolkit
from toolkit.store import ResultStore, StoreDamaged

GRID = {"controllers": ["rule-based", "pid"], "scenarios": [{"city": "SF", "days": 1}]}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A good store of GRID and its results."""
    path = tmp_path_factory.mktemp("reference")
    return path, toolkit.sweep(GRID, path, progress=False)


@pytest.fixture
def store(tmp_path, reference):
    """A fresh copy of the good store, with its keys in task order."""
    import shutil
    shutil.copytree(reference[0], tmp_path / "store")
    plan = toolkit.Sweep(GRID, tmp_path / "store")
    return ResultStore(tmp_path / "store"), plan.keys


def _truncate(path):
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])


def _edit_kpi(path):
    record = json.loads(path.read_text())
    record["row"]["energy_kwh"] *= 0.5
    path.write_text(json.dumps(record))


def _swap(a, b):
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)


CORRUPTIONS = {
    "truncated record": (lambda s, k: _truncate(s.rollouts / f"{k[0]}.json"), "not valid JSON"),
    "record not an object": (lambda s, k: (s.rollouts / f"{k[0]}.json").write_text("[1, 2]"),
                             "not a record"),
    "record lacks fields": (lambda s, k: (s.rollouts / f"{k[0]}.json").write_text("{}"),
                            "lacks"),
    "edited KPI": (lambda s, k: _edit_kpi(s.rollouts / f"{k[0]}.json"), "was changed"),
    "records swapped": (lambda s, k: _swap(s.rollouts / f"{k[0]}.json",
                                           s.rollouts / f"{k[1]}.json"),
                        "describes another rollout"),
    "truncated trajectory": (lambda s, k: _truncate(s.rollouts / f"{k[0]}.npz"),
                             "does not match the checksum"),
    "trajectories swapped": (lambda s, k: _swap(s.rollouts / f"{k[0]}.npz",
                                                s.rollouts / f"{k[1]}.npz"),
                             "does not match the checksum"),
    "trajectory missing": (lambda s, k: (s.rollouts / f"{k[0]}.npz").unlink(), "is missing"),
}


@pytest.mark.parametrize("corruption", sorted(CORRUPTIONS))
def test_each_corruption_is_named_and_a_sweep_runs_the_rollout_again(store, reference,
                                                                     corruption):
    store, keys = store
    damage, words = CORRUPTIONS[corruption]
    damage(store, keys)
    with pytest.raises(StoreDamaged, match=words) as info:
        toolkit.Results.load(store.path)
    assert keys[0] in info.value.damaged and f"{keys[0]}." in str(info.value)
    with pytest.warns(UserWarning, match=words):
        partial = toolkit.Results.from_store(store.path, damaged="skip")
    assert len(partial.table) == 2 - len(info.value.damaged)

    plan = toolkit.Sweep(GRID, store.path)
    assert set(plan.pending()) == set(info.value.damaged)
    healed = plan.run(progress=False)
    assert sorted(plan.ran) == sorted(info.value.damaged) == sorted(plan.set_aside)
    moved = list((store.path / "damaged").iterdir())
    assert moved and all(p.name.split(".")[0] in info.value.damaged for p in moved)
    assert store.damaged() == {}
    def energy(results):
        return dict(zip(results.table["controller"], results.table["energy_kwh"]))
    assert energy(healed) == energy(toolkit.Results.load(store.path)) == energy(reference[1])


def test_a_record_from_before_checksums_still_loads_and_its_trajectory_is_checked(store):
    store, keys = store
    path = store.rollouts / f"{keys[0]}.json"
    record = json.loads(path.read_text())
    for field in ("record_version", "trajectory_sha256", "record_sha256"):
        del record[field]
    path.write_text(json.dumps(record))
    assert store.problems(keys[0]) == []
    assert len(toolkit.Results.load(store.path).table) == 2
    _truncate(store.rollouts / f"{keys[0]}.npz")
    assert "cannot be read" in store.problems(keys[0])[0]


def _strict(text):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_records_are_strict_json_with_null_for_missing_values(store):
    store, keys = store
    row = _strict((store.rollouts / f"{keys[0]}.json").read_text())["row"]
    assert row["learn_envelope_violation"] is None          # NaN: no learning days
    assert math.isnan(store.row(keys[0])["learn_envelope_violation"])
    table = toolkit.Results.load(store.path).table
    assert table["learn_envelope_violation"].dtype.kind == "f"


def test_store_files_are_readable_by_the_group(store):
    store, keys = store
    for path in [store.path / "toolkit-store.json", *store.rollouts.iterdir()]:
        assert stat.S_IMODE(path.stat().st_mode) & stat.S_IRGRP, path


def test_a_non_finite_number_cannot_be_part_of_a_key(tmp_path):
    grid = {"controllers": [{"name": "pid", "options": {"kp": float("nan")}}],
            "scenarios": [{"city": "SF", "days": 1}]}
    with pytest.raises(ValueError, match="not a finite number"):
        toolkit.Sweep(grid, tmp_path)
