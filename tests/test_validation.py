"""Bad input is refused before any work runs, with an error that names it (issue 13, item 4),
and equal numbers give one store key (item 3)."""
import subprocess
import sys
import time

import pytest

import plants
import toolkit
from toolkit.compare import build_tasks
from toolkit.store import task_key
from toolkit.sweep import expand_grid, load_grid


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_a_seed_must_be_a_non_negative_integer(seed):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        toolkit.Scenario(seed=seed)


def test_an_integral_float_seed_is_that_integer():
    assert toolkit.Scenario(seed=2.0).seed == 2 and isinstance(toolkit.Scenario(seed=2.0).seed,
                                                               int)


def test_equal_numbers_give_one_store_key():
    def key(days, kp):
        task, = build_tasks("datacenter", {"pid": ("pid", {"kp": kp})},
                            [toolkit.Scenario(city="SF", days=days)])
        return task_key(task, "v")
    assert key(1, 2) == key(1.0, 2.0)
    assert key(1, 2) != key(1.5, 2)


def test_a_grid_larger_than_the_limit_is_refused_before_anything_is_built():
    grid = {"controllers": [{"name": "pid", "grid": {"kp": list(range(100))}}],
            "scenarios": [{"days": 1, "grid": {"start_day": list(range(100))}}],
            "seeds": list(range(100))}
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="1000000 rollouts .* more than max_rollouts=5000"):
        expand_grid(grid)
    assert time.perf_counter() - t0 < 10.0
    assert len(expand_grid({"controllers": ["pid"], "scenarios": [{"days": 1}]},
                           max_rollouts=1)) == 1
    with pytest.raises(ValueError, match="non-negative integers"):
        expand_grid({"controllers": ["pid"], "seeds": [-1]})


def test_a_yaml_alias_bomb_and_duplicate_keys_are_refused(tmp_path):
    bomb = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for i, name in enumerate("bcdefghij"):        # 9 levels of 14: 14⁹ lists if expanded
        prev = "abcdefghij"[i]
        bomb.append(f"{name}: &{name} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, "
                    f"*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]")
    bomb.append("controllers: [pid]")
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(bomb) + "\n")
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"expand to 2.24e\+11 values, more than 100000"):
        load_grid(path)
    assert time.perf_counter() - t0 < 5.0
    path.write_text("controllers: [pid]\nseeds: [0]\ncontrollers: [rule-based]\n")
    with pytest.raises(ValueError, match="duplicate key 'controllers' .line 3."):
        load_grid(path)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "toolkit", *args], capture_output=True,
                          text=True, timeout=120)


def test_an_unwritable_out_fails_before_the_work():
    t0 = time.perf_counter()
    proc = _cli("compare", "--days", "7", "--out", "/dev/null/x", "--no-progress")
    assert proc.returncode == 2 and "error: --out /dev/null/x: cannot write" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert time.perf_counter() - t0 < 60.0          # a week of seven controllers takes longer


@pytest.mark.parametrize("args, message", [
    (("compare", "--jobs", "0"), "--jobs must be at least 1"),
    (("compare", "--seeds", "-1"), "--seeds: must be non-negative integers"),
    (("compare", "--seeds", "a"), "--seeds: must be comma-separated integers"),
    (("compare", "--plant", "nope"), "unknown plant 'nope'"),
    (("sweep", "--grid", "/nonexistent.yaml"), "/nonexistent.yaml"),
])
def test_cli_refuses_bad_numbers_with_exit_2(args, message):
    proc = _cli(*args, "--no-progress")
    assert proc.returncode == 2 and message in proc.stderr and "error:" in proc.stderr


def test_a_checkpoint_that_cannot_be_written_is_refused_when_the_controller_is_made(tmp_path):
    import controllers
    with pytest.raises(ValueError, match="is a folder"):
        controllers.make("mbrl", checkpoint=tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        controllers.make("mbrl", checkpoint=tmp_path / "missing" / "c.pt")


def test_a_failed_checkpoint_save_leaves_no_temporary_file(tmp_path, monkeypatch):
    import controllers
    import controllers.neural.checkpoint as checkpoint_module
    ctrl = controllers.make("mbrl", init_steps=96, epochs=1, candidates=16, window=4,
                            horizon=2, hidden=4)

    def fail(handle, *args, **kwargs):
        handle.write(b"PK")          # a save interrupted half-way
        raise KeyboardInterrupt
    monkeypatch.setattr(checkpoint_module, "_write_archive", fail)
    with pytest.raises(KeyboardInterrupt):
        ctrl.save(tmp_path / "c.pt")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("action", [["16", "16", "7", "7"], [True, False, True, True],
                                    [16, 16, 7, None]])
def test_an_action_must_be_real_numbers(action):
    import plants
    with pytest.raises(TypeError, match="action must be real numeric values"):
        plants.make("datacenter", days=1).plant_spec.as_action(action)


@pytest.mark.parametrize("name, option", [("linear-mpc", "cover_flow_demand"),
                                          ("mbrl", "bootstrap"), ("linear-mpc", "warm_start")])
def test_a_switch_option_must_be_a_boolean(name, option):
    import controllers
    with pytest.raises(ValueError, match=f"controller '{name}': {option} must be True or False, got 'no'"):
        controllers.make(name, **{option: "no"})
    assert getattr(controllers.make(name, **{option: True}), option) is True


@pytest.mark.parametrize("option", ["keep_output", "retag_version"])
def test_a_plant_switch_option_must_be_a_boolean(option):
    with pytest.raises(ValueError, match=f"{option} must be True or False, got 'no'"):
        plants.make("datacenter-eplus", days=1, **{option: "no"})
    assert plants.make("datacenter-eplus", days=1, **{option: True}) is not None
