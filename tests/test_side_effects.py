"""Controllers change no process-wide state (issue 14, item 6).

The learners draw from their own generators (torch's and numpy's global ones are left where
the caller had them, Python's ``random`` too) and set no torch thread count: a controller's
``threads`` is a request that :func:`toolkit.rollout` applies around its loop and restores.
"""
import copy
import pickle
import random

import numpy as np
import pytest
import torch

import plants
import toolkit
from controllers.neural.dagger import DAggerController
from controllers.neural.mbrl import MBRLController
from controllers.neural.shooting import ShootingMPC
from controllers.ppo import PPOController
from toolkit.threads import torch_threads

# trained after one day, then planning (mbrl) and, for mbrl-dagger, its policy on day 3
MBRL = dict(init_steps=96, epochs=2, candidates=64, window=5, horizon=3, hidden=8,
            dataset_days=1, retrain_every_days=1, device="cpu")
DAGGER = dict(MBRL, policy_epochs=2, policy_hidden=8, label_capacity=100)
PPO = dict(train_timesteps=256, n_steps=128, batch_size=64, n_epochs=1, train_days=1)


def _global_state():
    """Everything a controller must leave as it found it."""
    return (torch.random.get_rng_state().clone(), np.random.get_state(), random.getstate(),
            torch.get_num_threads())


def _assert_unchanged(before):
    after = _global_state()
    assert torch.equal(before[0], after[0]), "torch's global generator moved"
    assert before[1][0] == after[1][0] and np.array_equal(before[1][1], after[1][1]) \
        and before[1][2:] == after[1][2:], "numpy's global generator moved"
    assert before[2] == after[2], "Python's random moved"
    assert before[3] == after[3], "the torch thread count changed"


def _drive(ctrl, days):
    """reset, act and observe (training included) in the bare loop, as a caller would."""
    env = plants.make("datacenter", days=days)
    obs, info = env.reset(seed=0)
    ctrl.reset(env.plant_spec, None, 0)
    for _ in toolkit.steps(env, ctrl, obs, info):
        pass
    env.close()
    return ctrl


@pytest.fixture
def odd_threads():
    """A thread count the learners do not ask for (their default is 2), restored after."""
    with torch_threads(1 if torch.get_num_threads() != 1 else 3) as _:
        yield torch.get_num_threads()


@pytest.mark.parametrize("cls, options, days, phase",
                         [(MBRLController, MBRL, 2, "mpc"),
                          (DAggerController, DAGGER, 3, "policy")])
def test_learners_leave_the_generators_and_threads_alone(odd_threads, cls, options, days,
                                                         phase):
    torch.manual_seed(1234)
    np.random.seed(1234)
    random.seed(1234)
    before = _global_state()
    ctrl = _drive(cls(**options), days)
    assert ctrl.trainings >= 1 and phase in {e["phase"] for e in ctrl.log}
    assert ctrl.planner is not None and ctrl.planner.threads == ctrl.threads == 2
    _assert_unchanged(before)
    assert torch.get_num_threads() == odd_threads


def test_ppo_leaves_the_generators_alone(tmp_path):
    torch.manual_seed(99)
    np.random.seed(99)
    random.seed(99)
    before = _global_state()
    ctrl = _drive(PPOController(**PPO), 1)            # trains in reset, acts
    assert ctrl.trained
    _assert_unchanged(before)
    path = ctrl.save(tmp_path / "policy.ckpt")
    _drive(PPOController(policy_path=str(path)), 0.25)       # rebuilt, then loaded
    pickle.loads(pickle.dumps(ctrl))                          # PPO.load seeds SB3's seed
    _assert_unchanged(before)


def test_ppo_training_is_the_same_with_the_generators_restored():
    """Restoring the global generators after training changes none of its draws."""
    env = plants.make("datacenter", days=1)
    obs, info = env.reset(seed=3)
    actions = []
    for outer in (0, 1):
        torch.manual_seed(outer)                 # whatever the caller's generators hold
        np.random.seed(outer)
        ctrl = PPOController(**PPO, seed=5).train("datacenter")
        ctrl.reset(env.plant_spec, None, 0)
        actions.append(ctrl.act(obs, info))
    np.testing.assert_array_equal(actions[0], actions[1])


class _CountsThreads:
    """A controller that asks for ``threads`` and records the count it acts under."""

    name = "threads-probe"
    needs_model = False

    def __init__(self, threads, fail_at=None):
        self.threads, self.fail_at, self.seen = threads, fail_at, []

    def reset(self, spec, model=None, seed=None):
        self.spec = spec

    def act(self, obs, info):
        self.seen.append(torch.get_num_threads())
        if len(self.seen) == self.fail_at:
            raise RuntimeError("boom")
        return np.asarray(self.spec.nominal_action, dtype=float)

    def observe(self, transition):
        pass


def test_rollout_applies_the_controllers_thread_request_and_restores_it(odd_threads):
    scenario = toolkit.Scenario(city="SF", days=0.25)
    probe = _CountsThreads(threads=2)
    toolkit.rollout("datacenter", probe, scenario)
    assert set(probe.seen) == {2} and torch.get_num_threads() == odd_threads
    failing = _CountsThreads(threads=2, fail_at=3)
    with pytest.raises(toolkit.RolloutError, match="boom"):
        toolkit.rollout("datacenter", failing, scenario)
    assert torch.get_num_threads() == odd_threads
    no_request = _CountsThreads(threads=None)
    toolkit.rollout("datacenter", no_request, scenario)
    assert set(no_request.seen) == {odd_threads}


def test_mbrl_plans_under_its_thread_request_in_a_rollout(odd_threads, monkeypatch):
    seen = []
    plan = ShootingMPC.plan

    def recording(self, *args, **kwargs):
        seen.append(torch.get_num_threads())
        return plan(self, *args, **kwargs)

    monkeypatch.setattr(ShootingMPC, "plan", recording)
    ctrl = MBRLController(**MBRL, threads=2)
    toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=2))
    assert seen and set(seen) == {2}
    assert torch.get_num_threads() == odd_threads


def test_a_planner_keeps_its_thread_request_without_applying_it(odd_threads):
    model = MBRLController(**MBRL)
    model.reset(plants.make("datacenter", days=1).plant_spec, None, 0)
    planner = ShootingMPC(model.net, model.spec, candidates=16, threads=3)
    assert planner.threads == 3 and torch.get_num_threads() == odd_threads
    assert ShootingMPC(model.net, model.spec, candidates=16, threads=None).threads is None


def test_torch_threads_restores_and_checks():
    start = torch.get_num_threads()
    with torch_threads(None):
        assert torch.get_num_threads() == start
    with pytest.raises(RuntimeError):
        with torch_threads(1):
            assert torch.get_num_threads() == 1
            raise RuntimeError
    assert torch.get_num_threads() == start
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            with torch_threads(bad):
                pass


def _count_trainings(monkeypatch):
    calls = []
    train = PPOController.train

    def counting(self, *args, **kwargs):
        calls.append(self)
        return train(self, *args, **kwargs)

    monkeypatch.setattr(PPOController, "train", counting)
    return calls


def test_ppo_trainings_are_shared_by_copies_not_by_the_process(monkeypatch):
    calls = _count_trainings(monkeypatch)
    spec = plants.make("datacenter", days=1).plant_spec
    original = PPOController(**PPO)
    first, second = copy.deepcopy(original), copy.deepcopy(original)   # as compare does
    first.reset(spec, None, 0)
    second.reset(spec, None, 1)
    assert len(calls) == 1 and second._model is first._model
    apart = PPOController(**PPO)            # same configuration, built apart: its own training
    apart.reset(spec, None, 0)
    assert len(calls) == 2 and apart._model is not first._model
    uncached = PPOController(**PPO, cache=False)
    a, b = copy.deepcopy(uncached), copy.deepcopy(uncached)
    a.reset(spec, None, 0)
    b.reset(spec, None, 0)
    assert len(calls) == 4
    back = pickle.loads(pickle.dumps(copy.deepcopy(original)))
    assert back._trainings == {} and back._trainings is not original._trainings


def test_seeded_seeds_and_restores_only_the_generators_the_work_uses():
    import torch

    from controllers.neural.seeding import seeded
    before = torch.random.get_rng_state()
    with seeded(5):
        inside = torch.rand(3)
    assert torch.equal(torch.random.get_rng_state(), before)        # the caller's stream
    assert torch.equal(inside, torch.rand(3, generator=torch.Generator().manual_seed(5)))


def test_rollout_holds_blas_at_one_thread_and_restores_it():
    """Small linear algebra runs on one BLAS thread inside a rollout (a busy machine would
    make every LQR decision wait for a second core); the caller's limits come back after.
    Run in a fresh interpreter with BLAS's default threads (the tests' own process has one),
    which is more than one on a machine of two or more cores."""
    import json
    import os
    import subprocess
    import sys
    script = """
import json
import scipy.linalg
from threadpoolctl import threadpool_info
import toolkit
from controllers.base import BaseController

def blas():
    return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

seen = []

class Probe(BaseController):
    name = "probe"

    def act(self, obs, info):
        seen.append(blas())
        return self.spec.nominal_action

before = blas()
toolkit.rollout("datacenter", Probe(), toolkit.Scenario(days=0.25))
print(json.dumps({"before": before, "inside": seen, "after": blas()}))
"""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    counts = json.loads(out.stdout.strip().splitlines()[-1])
    assert counts["before"] and max(counts["before"]) > 1, \
        f"BLAS runs one thread by default here ({counts['before']}): the test needs 2+ cores"
    assert counts["inside"] and all(c == [1] * len(c) for c in counts["inside"])
    assert counts["after"] == counts["before"]


def test_the_command_line_and_the_toolkit_start_without_torch():
    """torch takes seconds to import: ``toolkit --help`` and ``import toolkit`` do without it
    (the learners import it when they are built)."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c",
                          "import sys, toolkit, toolkit.cli, plants.datacenter; "
                          "print('torch' in sys.modules)"],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "False"
