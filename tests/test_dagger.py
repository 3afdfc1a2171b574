"""The ``mbrl-dagger`` controller (Algorithm 2), at tiny sizes so it runs on CPU in seconds."""
import time

import numpy as np
import pytest
import torch

import plants
import toolkit
from controllers.neural import dagger as dagger_module
from controllers.neural.dagger import (DAggerController, ImitationPolicy, PolicyInference,
                                      fit_policy)
from controllers.neural.mbrl import MBRLController
from plants.datacenter import DataCenterPlant
from plants.spec import Transition

# PID 1 day, MPC 1 day (its decisions are labels), policy 1 day (the MPC labels offline)
SMALL = dict(init_steps=96, epochs=2, candidates=128, window=5, horizon=3, hidden=8,
             dataset_days=2, retrain_every_days=1, policy_epochs=3, policy_hidden=8,
             device="cpu", label_capacity=150)
SCENARIO = toolkit.Scenario(city="SF", days=3)
SPEC = DataCenterPlant.plant_spec
ACTIONS = list(SPEC.action_names)
DELTA = np.minimum(SPEC.max_change, np.asarray(SPEC.high) - np.asarray(SPEC.low))


def _applied(result):
    return result.trajectory[ACTIONS].to_numpy()


@pytest.fixture(scope="module")
def run():
    ctrl = DAggerController(**SMALL)
    return ctrl, toolkit.rollout("datacenter", ctrl, SCENARIO)


def test_options_are_validated():
    with pytest.raises(TypeError):
        DAggerController(label_cap=3)
    for bad in (dict(label_capacity=0), dict(label_every=0), dict(policy_epochs=1.5),
                dict(policy_hidden=True), dict(window=3, horizon=4),
                dict(default="mbrl")):
        with pytest.raises(ValueError):
            DAggerController(**bad)
    ctrl = DAggerController()
    assert isinstance(ctrl, MBRLController) and ctrl.name == "mbrl-dagger"
    assert (ctrl.label_capacity, ctrl.label_every, ctrl.policy_epochs, ctrl.policy_hidden,
            ctrl.window, ctrl.candidates) == (10_000, 1, 30, 32, 20, 8192)


def test_policy_network_shape_and_range():
    torch.manual_seed(0)
    net = ImitationPolicy(9, 4, hidden=32).eval()
    assert net.lstm.input_size == 13 and net.lstm.hidden_size == 32
    assert net.fc.in_features == 32 + 9 and net.out.out_features == 4
    z = net(torch.randn(7, 19, 13) * 100, torch.randn(7, 9) * 100)
    assert z.shape == (7, 4) and bool((z.abs() <= 1).all())
    assert net.act_z(np.zeros((0, 13)), np.zeros(9)).shape == (4,)     # W = 1: no history
    # the numpy snapshot used for decisions is the same function as the torch module
    net.in_mean.copy_(torch.linspace(-3, 20, 13))
    net.in_std.copy_(torch.linspace(0.5, 9, 13))
    fast = PolicyInference(net)
    rng = np.random.default_rng(1)
    for length in (19, 4, 0):
        h, s = rng.normal(size=(length, 13)) * 5 + 10, rng.normal(size=9) * 5 + 10
        np.testing.assert_allclose(fast(h, s), net.act_z(h, s), atol=1e-5)


def test_full_size_policy_latency_is_measured_and_small():
    ctrl = DAggerController()                        # hidden 32, W = 20: 19 history steps
    ctrl.reset(SPEC, None, 0)
    hist, state = np.random.default_rng(0).normal(size=(19, 13)), np.zeros(9)
    for _ in range(20):
        ctrl.policy_z(hist, state)
    times = []
    for _ in range(200):
        t0 = time.perf_counter()
        ctrl.policy_z(hist, state)
        times.append((time.perf_counter() - t0) * 1e3)
    assert np.median(times) < 5.0                    # target < 1 ms; lenient for busy CI


def test_policy_fits_a_constant_action_expert():
    rng = np.random.default_rng(0)
    n = 512
    hist = rng.normal(size=(n, 4, 13)) + 20.0
    states = rng.normal(size=(n, 9)) * 5.0 + 20.0
    target = np.tile([0.5, -0.3, 0.2, -0.7], (n, 1))
    torch.manual_seed(0)
    net = ImitationPolicy(9, 4, hidden=8)
    report = fit_policy(net, hist, states, target, epochs=60, seed=0)
    assert report.epochs == 60 and not report.diverged
    loss = report.train_loss
    assert loss[-1] < 0.1 * loss[0] and loss[-1] < 0.03
    z = net(torch.as_tensor(hist[:16], dtype=torch.float32),
            torch.as_tensor(states[:16], dtype=torch.float32)).detach().numpy()
    assert np.mean((z - target[:16]) ** 2) < 0.01       # eval mode (no dropout)
    np.testing.assert_allclose(z, target[:16], atol=0.25)
    # the optimiser is kept: a second call continues from the fitted weights
    again = fit_policy(net, hist, states, target, epochs=1, seed=1)
    assert again.train_loss[0] < loss[0]


def test_phases_labels_and_latency_on_the_data_center(run):
    ctrl, result = run
    phases = [e["phase"] for e in ctrl.log]
    assert phases == ["initial"] * 96 + ["mpc"] * 96 + ["policy"] * 96
    assert ctrl.trainings == 3 and ctrl.training_failures == 0
    # policy trained one day after the dynamics' first training, then again at the end
    assert ctrl.policy_trainings == 2 and ctrl.policy_trained and ctrl.policy_failures == 0
    assert ctrl.policy_reports[0].n == 96 and ctrl.policy_reports[1].n == 150
    # every MPC decision and every policy step was labelled; the FIFO is capped
    assert len(ctrl.labels) == SMALL["label_capacity"] == 150
    pol = ctrl.log[192:]
    assert all(np.isfinite(e["mpc_ms"]) and np.isfinite(e["plan_cost"]) for e in pol)
    # the median, not every step: one descheduled step on a busy machine is not the policy
    assert all(e["policy_ms"] >= 0 for e in pol)
    assert np.median([e["policy_ms"] for e in pol]) < 5.0
    assert all(np.isnan(e["policy_ms"]) for e in ctrl.log[:192])
    assert 0 < ctrl.policy_ms < 5.0 and ctrl.mpc_ms > 0
    # the applied actions are the policy's z in the delta space, not the MPC's labels
    a = _applied(result)
    prev = np.vstack([SPEC.nominal_action, a])[:-1]
    z_pol = np.array([e["z"] for e in pol])
    np.testing.assert_allclose(a[192:], np.clip(prev[192:] + DELTA * z_pol, SPEC.low,
                                                SPEC.high), atol=1e-9)
    z_lab = np.array([z for _, _, z in list(ctrl.labels)[-96:]])
    assert not np.allclose(z_lab, z_pol, atol=1e-3)
    assert np.all(np.abs(z_lab) <= 1) and np.all(np.abs(z_pol) <= 1)
    # safety: bounds and rate limits on every step, no plant intervention
    assert not result.trajectory["intervened"].any()
    assert np.all(a >= SPEC.low) and np.all(a <= SPEC.high)
    assert np.all(np.abs(np.diff(np.vstack([SPEC.nominal_action, a]), axis=0))
                  <= SPEC.max_change + 1e-9)
    assert result.train_env_steps == ctrl.train_env_steps == 288


def test_same_seed_same_trajectory(run):
    _, result = run
    again = toolkit.rollout("datacenter", DAggerController(**SMALL), SCENARIO)
    cols = [c for c in result.trajectory.columns if c != "decision_ms"]
    np.testing.assert_array_equal(again.trajectory[cols].to_numpy(),
                                  result.trajectory[cols].to_numpy())


def test_protocol_label_every_and_sensor_fault():
    env = plants.make("datacenter", days=3)
    ctrl = DAggerController(**dict(SMALL, label_every=3, label_capacity=10_000))
    obs, info = env.reset(seed=1)
    ctrl.reset(env.plant_spec, None, 1)
    for step in toolkit.steps(env, ctrl, obs, info):
        assert step.requested.shape == (SPEC.n_act,) and np.all(np.isfinite(step.requested))
    action, obs, info = step.safe.action, step.next_obs, step.next_info
    pol = [e for e in ctrl.log if e["phase"] == "policy"]
    assert len(pol) == 96
    labelled = [np.isfinite(e["mpc_ms"]) for e in pol]
    assert labelled == [k % 3 == 0 for k in range(96)]
    assert len(ctrl.labels) == 96 + 32                  # MPC phase + every third policy step
    # a NaN observation: held, counted, never reaches the policy or the MPC
    n_labels = len(ctrl.labels)
    held = ctrl.act(np.full(SPEC.n_obs, np.nan), {"previous_action": action})
    np.testing.assert_array_equal(held, action)
    assert ctrl.sensor_faults == 1 and ctrl.log[-1]["phase"] == "fault"
    ctrl.observe(Transition(np.full(SPEC.n_obs, np.nan), held, 0.0, obs, False, False, info))
    assert len(ctrl.labels) == n_labels
    # then the warm default bridges the gap until the window is clean again
    assert ctrl.act(obs, info).shape == (SPEC.n_act,)
    assert ctrl.log[-1]["phase"] == "recovering"


def test_diverged_policy_training_keeps_the_mpc_acting(monkeypatch):
    real_fit = dagger_module.fit_policy

    def diverging(policy, *args, **kw):
        report = real_fit(policy, *args, **dict(kw, epochs=0))
        report.diverged = True
        return report

    monkeypatch.setattr(dagger_module, "fit_policy", diverging)
    ctrl = DAggerController(**SMALL)
    toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
    assert ctrl.policy_failures == ctrl.policy_trainings == 2 and not ctrl.policy_trained
    assert {e["phase"] for e in ctrl.log[96:]} == {"mpc"}
