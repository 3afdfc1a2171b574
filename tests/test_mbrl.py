"""The ``mbrl`` controller (Algorithm 1), at tiny sizes so it runs on CPU in seconds."""
import numpy as np
import pytest

import plants
import toolkit
from controllers.neural import mbrl as mbrl_module
from controllers.neural.mbrl import MBRLController
from plants.datacenter import DataCenterPlant
from plants.spec import Transition

SMALL = dict(init_steps=96 * 2, epochs=2, candidates=256, window=5, horizon=3, hidden=8,
             dataset_days=3, retrain_every_days=1, device="cpu")
SCENARIO = toolkit.Scenario(city="SF", days=4)
SPEC = DataCenterPlant.plant_spec
ACTIONS = list(SPEC.action_names)


def _applied(result):
    return result.trajectory[ACTIONS].to_numpy()


@pytest.fixture(scope="module")
def runs():
    ctrl = MBRLController(**SMALL)
    learned = toolkit.rollout("datacenter", ctrl, SCENARIO)
    default = toolkit.rollout("datacenter", "safe-exploration", SCENARIO)
    return ctrl, learned, default


def test_options_are_validated():
    with pytest.raises(TypeError):
        MBRLController(epoch=3)
    for bad in (dict(init_steps=0), dict(epochs=1.5), dict(window=3, horizon=4),
                dict(gamma=0.0), dict(gamma=1.5), dict(candidates=True),
                dict(default="no-such-controller"), dict(default="mbrl"),
                dict(fallback="mbrl"), dict(fallback="nope"),
                dict(method="exact"), dict(dataset_days=-1)):
        with pytest.raises(ValueError):
            MBRLController(**bad)
    for bad in (dict(init_days=0), dict(init_days=1.5), dict(init_steps=0)):
        with pytest.raises(ValueError, match="init_"):
            MBRLController(**bad)
    ctrl = MBRLController()
    assert (ctrl.init_days, ctrl.init_steps, ctrl.dataset_days, ctrl.retrain_every_days,
            ctrl.epochs, ctrl.window, ctrl.horizon, ctrl.candidates, ctrl.hidden, ctrl.gamma,
            ctrl.default) == (65, None, 120, 7, 30, 20, 5, 8192, 32, 0.95, "safe-exploration")
    assert ctrl.name == "mbrl" and ctrl.needs_model is False
    # the paper's 65 days are 6240 steps of 15 min; init_steps, when given, replaces them
    ctrl.reset(SPEC)
    assert ctrl._next_train == 65 * 96
    ctrl = MBRLController(init_steps=100, init_days=3)
    ctrl.reset(SPEC)
    assert ctrl._next_train == 100


def test_protocol_on_the_plant():
    env = plants.make("datacenter", days=2)
    ctrl = MBRLController(**dict(SMALL, init_steps=96, dataset_days=1))
    obs, info = env.reset(seed=1)
    ctrl.reset(env.plant_spec, None, 1)
    for step in toolkit.steps(env, ctrl, obs, info):
        action = step.requested
        assert action.shape == (SPEC.n_act,) and np.all(np.isfinite(action))
        assert np.all(action >= SPEC.low - 1e-9) and np.all(action <= SPEC.high + 1e-9)
        assert not step.safe.intervened                # its actions obey the law already
    assert ctrl.train_env_steps == env.n_steps == 192
    assert ctrl.trainings == 2 and ctrl.trained
    assert ctrl.dataset_steps() <= 96               # FIFO of one day
    assert [e["phase"] for e in ctrl.log[:96]] == ["initial"] * 96
    assert {e["phase"] for e in ctrl.log[96:]} == {"mpc"}
    assert all(np.isfinite(e["plan_cost"]) and e["decision_ms"] >= 0 for e in ctrl.log[96:])
    # a non-finite observation: previous action held, counted, the network never sees it
    held = ctrl.act(np.full(SPEC.n_obs, np.nan), {"previous_action": action})
    np.testing.assert_array_equal(held, action)
    assert ctrl.sensor_faults == 1 and ctrl.log[-1]["phase"] == "fault"


def test_out_of_range_observation_is_a_fault():
    with pytest.raises(ValueError):
        MBRLController(obs_range=([0.0, 1.0], [1.0, 0.0]))
    low = [np.nan, 0.0, 0.0, 0.0, 0.0]
    high = [np.nan, 60.0, 60.0, np.nan, np.nan]
    ctrl = MBRLController(**dict(SMALL, obs_range=(low, high)))
    ctrl.reset(SPEC, None, 0)
    prev = np.array(SPEC.nominal_action)
    obs = np.array([10.0, 23.0, 23.0, 9e4, 4e3])
    assert np.all(np.isfinite(ctrl.act(obs, {"previous_action": prev})))
    assert ctrl.sensor_faults == 0
    bad = obs.copy()
    bad[2] = 85.0                                        # a stuck sensor far off the scale
    np.testing.assert_array_equal(ctrl.act(bad, {"previous_action": prev}), prev)
    assert ctrl.sensor_faults == 1 and ctrl.log[-1]["phase"] == "fault"
    with pytest.raises(ValueError):
        MBRLController(obs_range=([0.0], [1.0])).reset(SPEC, None, 0)


def test_initial_phase_is_the_default_then_the_planner(runs):
    ctrl, learned, default = runs
    n0 = SMALL["init_steps"]
    np.testing.assert_array_equal(_applied(learned)[:n0], _applied(default)[:n0])
    # trained at 2 days, then after every further day (3 and 4)
    assert ctrl.trainings == 3 and ctrl.training_failures == 0
    assert all(r.epochs == SMALL["epochs"] and not r.diverged for r in ctrl.reports)
    assert [e["phase"] for e in ctrl.log[:n0]] == ["initial"] * n0
    assert {e["phase"] for e in ctrl.log[n0:]} == {"mpc"}
    after = _applied(learned)[n0:]
    assert not np.allclose(after, _applied(default)[n0:])   # the planner, not the explorer
    assert learned.train_env_steps == ctrl.train_env_steps == len(learned.trajectory) == 384
    assert ctrl.dataset_steps() == 3 * 96                   # FIFO: the last three days


def test_planned_actions_respect_bounds_and_rate_limits(runs):
    _, learned, _ = runs
    traj = learned.trajectory
    assert not traj["intervened"].any()
    req = traj[[f"{a}_req" for a in ACTIONS]].to_numpy()
    np.testing.assert_array_equal(req, _applied(learned))
    a = _applied(learned)
    assert np.all(a >= SPEC.low) and np.all(a <= SPEC.high)
    steps = np.diff(np.vstack([SPEC.nominal_action, a]), axis=0)
    assert np.all(np.abs(steps) <= SPEC.max_change + 1e-9)


def test_same_seed_same_trajectory(runs):
    _, learned, _ = runs
    again = toolkit.rollout("datacenter", MBRLController(**SMALL), SCENARIO)
    cols = [c for c in learned.trajectory.columns if c != "decision_ms"]
    np.testing.assert_array_equal(again.trajectory[cols].to_numpy(),
                                  learned.trajectory[cols].to_numpy())


class _DropoutSensor:
    """A sensor between the plant and a controller that drops T_west at step ``FAULT``:
    the controller sees NaN there (in ``act`` and in both transitions touching that
    observation) while the plant and the KPIs stay clean."""

    FAULT = 250

    def __init__(self, controller):
        self.controller = controller
        self.name = controller.name
        self._k = 0

    def __getattr__(self, attr):
        return getattr(self.controller, attr)

    def _drop(self, obs):
        obs = np.array(obs, dtype=float)
        obs[1] = np.nan
        return obs

    def reset(self, spec, model=None, seed=None):
        self._k = 0
        self.controller.reset(spec, model, seed)

    def act(self, obs, info):
        return self.controller.act(self._drop(obs) if self._k == self.FAULT else obs, info)

    def observe(self, t):
        k, self._k = self._k, self._k + 1
        if k == self.FAULT - 1:
            t = Transition(t.obs, t.action, t.reward, self._drop(t.next_obs), t.terminated,
                           t.truncated, t.info)
        elif k == self.FAULT:
            t = Transition(self._drop(t.obs), t.action, t.reward, t.next_obs, t.terminated,
                           t.truncated, t.info)
        self.controller.observe(t)


def test_nan_observation_holds_the_action_and_is_kept_out_of_the_data():
    ctrl = MBRLController(**SMALL)
    result = toolkit.rollout("datacenter", _DropoutSensor(ctrl),
                             toolkit.Scenario(city="SF", days=3))
    f = _DropoutSensor.FAULT
    a = _applied(result)
    assert ctrl.sensor_faults == 1
    assert ctrl.log[f]["phase"] == "fault"
    np.testing.assert_array_equal(a[f], a[f - 1])                    # held
    # the planner needs window - 1 clean steps again; the warm PID bridges the gap
    assert [e["phase"] for e in ctrl.log[f + 1:f + SMALL["window"]]] == \
        ["recovering"] * (SMALL["window"] - 1)
    assert ctrl.log[f + SMALL["window"]]["phase"] == "mpc"
    assert np.all(np.isfinite(a)) and not result.trajectory["intervened"].any()
    assert ctrl.train_env_steps == 288
    # both transitions touching the NaN are skipped; no window in the data contains it
    assert ctrl.dataset_steps() == 288 - 2
    for states, actions in ctrl.dataset_segments():
        assert np.all(np.isfinite(states)) and np.all(np.isfinite(actions))
    assert ctrl.trainings == 2 and ctrl.training_failures == 0


def test_diverged_training_is_counted_and_the_default_keeps_acting(monkeypatch):
    real_train = mbrl_module.train

    def diverging(model, data, **kw):
        report = real_train(model, data, **dict(kw, epochs=0))
        report.diverged, report.message = True, "non-finite loss in epoch 1"
        return report

    monkeypatch.setattr(mbrl_module, "train", diverging)
    ctrl = MBRLController(**SMALL)
    result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
    pid = toolkit.rollout("datacenter", "safe-exploration", toolkit.Scenario(city="SF", days=3))
    assert ctrl.training_failures == ctrl.trainings == 2 and not ctrl.trained
    # no good weights ever: the default controller acted throughout
    np.testing.assert_array_equal(_applied(result), _applied(pid))


@pytest.mark.parametrize("options", [dict(sampler="cem", cem_iterations=2),
                                     dict(ensemble=2, pessimism="worst"),
                                     dict(ensemble=2, pessimism="mean-std", sampler="cem")])
def test_cem_and_ensemble_options_plan_within_limits(options):
    ctrl = MBRLController(**SMALL, **options)
    result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
    phases = {e["phase"] for e in ctrl.log}
    assert "mpc" in phases
    applied = _applied(result)
    steps = np.abs(np.diff(applied, axis=0))
    assert np.all(steps <= SPEC.max_change + 1e-9)
    assert np.all(applied >= SPEC.low - 1e-9) and np.all(applied <= SPEC.high + 1e-9)
    assert result.trajectory["intervened"].sum() == 0
    if options.get("ensemble", 1) > 1:
        assert ctrl.net.n_members == 2
        assert ctrl.planner.pessimism == options["pessimism"]
    if options.get("sampler") == "cem":
        assert ctrl.planner.sampler == "cem"


def test_planner_options_are_checked_at_construction():
    with pytest.raises(ValueError, match="sampler"):
        MBRLController(sampler="bogus")
    with pytest.raises(ValueError, match="elite_fraction"):
        MBRLController(sampler="cem", elite_fraction=1.5)
    with pytest.raises(ValueError, match="pessimism"):
        MBRLController(ensemble=3, pessimism="optimistic")
    with pytest.raises(ValueError, match="ensemble"):
        MBRLController(ensemble=0)


def test_reward_options_reach_the_planner():
    ctrl = MBRLController(**SMALL, comfort_bonus=0.0, band_margin=0.5)
    toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
    reward = ctrl.planner.reward
    assert reward.comfort_bonus == 0.0
    assert reward.low == (22.5, 22.5) and reward.high == (24.5, 24.5)
    with pytest.raises(ValueError, match="band_margin"):
        MBRLController(band_margin=-0.5)         # wrong on any plant: at construction
    with pytest.raises(ValueError, match="comfort_bonus"):
        MBRLController(comfort_bonus=-1.0)
    # half the data center's 3 K band: known to be wrong once the plant is
    with pytest.raises(ValueError, match="band_margin"):
        MBRLController(band_margin=1.5).reset(SPEC)
