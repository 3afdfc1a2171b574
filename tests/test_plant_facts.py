"""What controllers know of a plant comes from its spec, not from its name.

Observation timing, unmeasured loads, the rule-based action, the PID tuning, the
normalisation, the inputs' effects and the planning horizon are :class:`PlantSpec` fields
that each plant sets; a plant that declares nothing gets generic defaults, and a renamed
plant gets the same control as the original.
"""
from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import controllers
import plants
from controllers.estimators import default_loads, observation_timing
from controllers.ppo import ObsNormaliser
from plants.spec import AdditiveLoad, PIDGains, PlantSpec

ROOT = Path(__file__).resolve().parent.parent
DC = plants.plant_class("datacenter").plant_spec
SZ = plants.plant_class("single-zone").plant_spec
OBS = np.array([10.0, 24.5, 24.0, 1e5, 3e3])


def bare_spec(**fields) -> PlantSpec:
    """A one-zone plant that declares none of the controller facts."""
    return PlantSpec(name="bare", control_interval=60.0, observation_names=("T", "P"),
                     observation_units=("degC", "W"), action_names=("u", "v"),
                     action_units=("-", "-"), action_low=(0.0, 0.0), action_high=(1.0, 2.0),
                     action_max_change=(0.1, 0.1), comfort_band={"T": (20.0, 24.0)},
                     comfort_target={"T": 22.0}, control_loops=(("T", "u", -1),), **fields)


def renamed(spec: PlantSpec, name: str = "my-plant") -> PlantSpec:
    return dataclasses.replace(spec, name=name, family=name)


def test_a_plant_that_declares_nothing_gets_generic_defaults():
    spec = bare_spec()
    assert spec.observation_timing == "end" == observation_timing(spec)
    assert spec.baseline_action == spec.nominal_action == (0.5, 1.0)
    assert spec.pid_gains == PIDGains(kp=1.0, ki=0.1, kd=0.0, fixed=(None, None))
    assert spec.unmeasured_disturbances == () and spec.additive_loads == ()
    assert spec.planning_horizon_steps == 24
    assert spec.observation_offset == () and spec.observation_scale == ()
    assert spec.input_effects == {}
    assert spec.steps_per_day == 1440.0


def test_each_plant_declares_its_facts():
    eplus = plants.plant_class("datacenter-eplus").plant_spec
    for spec in (DC, eplus):            # one spec for both simulators of the data center
        assert spec.observation_timing == "average"
        assert spec.baseline_action == (16.0, 16.0, 7.0, 7.0)
        assert spec.pid_gains == PIDGains(0.6, 0.3, 0.0, (None, None, 7.0, 7.0))
        assert spec.unmeasured_disturbances == ()
        assert [load.name for load in spec.additive_loads] == ["Q_west", "Q_east"]
        assert spec.planning_horizon_steps == 24 and spec.steps_per_day == 96
        assert spec.observation_scale == (30.0, 30.0, 30.0, 1e5, 1e4)
        assert spec.input_effects["T_east"] == {"TS_east": 1, "F_east": -1}
    assert SZ.observation_timing == "end"
    assert SZ.pid_gains == PIDGains(1.5, 0.05, 0.0, (None, None))
    assert SZ.unmeasured_disturbances == ("Qo", "Mo") and SZ.additive_loads == ()
    assert SZ.planning_horizon_steps == 30 and SZ.baseline_action == SZ.nominal_action


@pytest.mark.parametrize("name", ["rule-based", "pid", "safe-exploration"])
def test_a_renamed_plant_gets_the_same_control(name):
    info = {"previous_action": np.array(DC.nominal_action)}
    actions = []
    for spec in (DC, renamed(DC)):
        ctrl = controllers.make(name, **({"building": False} if name == "rule-based" else {}))
        ctrl.reset(spec, None, 0)
        actions.append(ctrl.act(OBS, info))
    np.testing.assert_array_equal(actions[0], actions[1])
    mine = renamed(DC)
    assert observation_timing(mine) == "average"
    np.testing.assert_array_equal(ObsNormaliser(mine).offset, ObsNormaliser(DC).offset)


def test_controllers_follow_a_changed_fact():
    info = {"previous_action": np.array(DC.nominal_action)}
    spec = dataclasses.replace(DC, baseline_action=(15.0, 15.0, 6.0, 6.0))
    ctrl = controllers.make("rule-based", building=False)
    ctrl.reset(spec, None, 0)
    np.testing.assert_array_equal(ctrl.act(OBS, info), [15.0, 15.0, 6.0, 6.0])
    # no gains: PID holds the nominal set points and its fixed flows
    spec = dataclasses.replace(DC, pid_gains=PIDGains(kp=0.0, ki=0.0, fixed=(None, None, 5.0,
                                                                             5.0)))
    ctrl = controllers.make("pid")
    ctrl.reset(spec, None, 0)
    np.testing.assert_array_equal(ctrl.act(OBS, info), [*DC.nominal_action[:2], 5.0, 5.0])
    assert observation_timing(dataclasses.replace(DC, observation_timing="end")) == "end"
    # declared effects: the other zone's inputs do not act on a zone (NaN)
    ctrl = controllers.make("safe-exploration")
    ctrl.reset(DC, None, 0)
    assert np.isnan(ctrl._sign[0, 1]) and ctrl._sign[0, 2] == -1
    ctrl.reset(dataclasses.replace(DC, input_effects={}), None, 0)
    np.testing.assert_array_equal(ctrl._sign, [[1, 0, 0, 0], [0, 1, 0, 0]])   # loops only
    offset = (20.0, 20.0, 20.0, 0.0, 0.0)
    norm = ObsNormaliser(dataclasses.replace(DC, observation_offset=offset))
    np.testing.assert_array_equal(norm.offset, offset)


def test_default_loads_are_the_ones_the_spec_declares():
    sz_model = plants.make("single-zone", days=1).model()
    loads = default_loads(SZ, sz_model)
    assert loads.names == ("Qo", "Mo") and loads.additive.shape[1] == 0
    generic = default_loads(dataclasses.replace(SZ, unmeasured_disturbances=()), sz_model)
    assert generic.names == tuple(f"w_{sz_model.state_names[i]}"
                                  for i in sz_model.measured_states)
    dc_model = plants.make("datacenter", days=1).model()
    loads = default_loads(DC, dc_model)
    assert loads.names == ("Q_west", "Q_east") and loads.units == ("W", "W")
    np.testing.assert_array_equal(loads.scale, [1000.0, 1000.0])
    # both kinds at once: the replaced disturbance first, then the additive loads
    both = default_loads(dataclasses.replace(DC, unmeasured_disturbances=("T_dew",)), dc_model)
    assert both.names == ("T_dew", "Q_west", "Q_east") and both.disturbance_index == (1,)
    np.testing.assert_array_equal(both.additive, loads.additive)
    wrong = dataclasses.replace(DC, additive_loads=(AdditiveLoad("Q", "W", "L_north", "P_ite"),))
    with pytest.raises(ValueError, match="L_north"):
        default_loads(wrong, dc_model)


@pytest.mark.parametrize("fields, match", [
    (dict(observation_timing="start"), "observation_timing"),
    (dict(baseline_action=(0.5, 3.0)), "baseline_action"),
    (dict(baseline_action=(0.5,)), "baseline_action"),
    (dict(pid_gains=PIDGains(fixed=(None,))), "pid_gains.fixed"),
    (dict(planning_horizon_steps=0), "planning_horizon_steps"),
    (dict(observation_offset=(0.0, 0.0)), "go together"),
    (dict(observation_offset=(0.0, 0.0), observation_scale=(1.0, 0.0)), "positive"),
    (dict(input_effects={"T": {"v": 2}}), "input_effects"),
    (dict(input_effects={"T": {"w": 1}}), "no action 'w'"),
])
def test_the_spec_refuses_wrong_facts(fields, match):
    with pytest.raises((ValueError, KeyError), match=match):
        bare_spec(**fields)


def _literals_outside_docstrings(tree: ast.AST):
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    return [node for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and id(node) not in docstrings]


def test_no_controller_names_a_plant_or_branches_on_its_family():
    """Plant knowledge lives in the spec: no string in ``controllers/`` is a plant's
    registry name (docstrings may name plants in examples), and nothing reads ``.family``."""
    names = set(plants.names())
    bad = []
    for path in sorted((ROOT / "controllers").rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        where = path.relative_to(ROOT)
        bad += [f"{where}:{node.lineno}: {node.value!r}"
                for node in _literals_outside_docstrings(tree) if node.value in names]
        bad += [f"{where}:{node.lineno}: .family" for node in ast.walk(tree)
                if isinstance(node, ast.Attribute) and node.attr == "family"]
    assert not bad, "plant knowledge outside the spec:\n  " + "\n  ".join(bad)
