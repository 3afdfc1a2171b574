"""Planning options beyond the paper: CEM sampling and a pessimistic dynamics ensemble."""
import numpy as np
import pytest
import torch

from controllers.neural import (DynamicsEnsemble, DynamicsModel, ShootingMPC, WindowDataset,
                                combine_reports)
from plants.datacenter import DataCenterPlant
from toy_planning import BEST_Z, PREV, ToyModel, toy_predictions

SPEC = DataCenterPlant.plant_spec
HIST = (np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9))


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One torch thread: these tiny batches only lose to thread hand-offs on shared cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class _SplitEnsemble:
    """Three toy members that agree except at low west flow (< 3 kg/s): there one member
    predicts the west zone 2 K warmer and one 2 K cooler, so their mean is the toy's."""

    n_state = 9

    def rollout(self, history_states, history_actions, state, actions, *, method,
                action_columns, kernel, threads):
        base = toy_predictions(actions)
        low_flow = (actions[..., 2] < 3.0).float()
        warm, cool = base.clone(), base.clone()
        warm[..., 1] += 2.0 * low_flow
        cool[..., 1] -= 2.0 * low_flow
        return torch.stack([base, warm, cool])


def _mpc(model=None, **kw):
    return ShootingMPC(ToyModel() if model is None else model, SPEC, horizon=5, threads=None, **kw)


def _optimum_value():
    return _mpc(candidates=1).plan(*HIST, PREV, z=BEST_Z[None]).value


# ------------------------------------------------------------------------------ CEM
def test_cem_beats_uniform_with_a_sixteenth_of_the_candidates():
    best = _optimum_value()
    for seed in range(4):
        cem = _mpc(candidates=512, seed=seed, sampler="cem").plan(*HIST, PREV)
        uniform = _mpc(candidates=8192, seed=seed).plan(*HIST, PREV)
        same_k = _mpc(candidates=512, seed=seed).plan(*HIST, PREV)
        assert cem.feasible and cem.violation == 0
        assert same_k.value < uniform.value < cem.value <= best + 1e-5
        assert best - cem.value < 0.7            # uniform at 8192: ≈ 0.8 below the optimum
        assert np.all(cem.action[:2] > 20.2)     # set points up towards 20.5 first


def test_cem_spends_exactly_k_candidates_and_respects_limits_on_every_step():
    model = ToyModel()
    mpc = _mpc(model, candidates=1000, seed=6, sampler="cem", cem_iterations=3)
    prev = np.array([23.2, 13.9, 9.6, 2.6])               # near the bounds: the clip acts
    plan = mpc.plan(*HIST, prev)
    assert [len(b) for b in model.batches] == [334, 333, 333]
    actions = torch.cat(model.batches).numpy()
    steps = np.diff(np.concatenate([np.broadcast_to(prev, (1000, 1, 4)), actions], 1), axis=1)
    assert np.all(np.abs(steps) <= SPEC.max_change + 1e-5)
    assert np.all(actions >= SPEC.low - 1e-6) and np.all(actions <= SPEC.high + 1e-6)
    np.testing.assert_array_equal(plan.sequence, actions[plan.index])
    assert np.all(np.abs(np.diff(np.vstack([prev, plan.sequence]), axis=0))
                  <= SPEC.max_change + 1e-5)


def test_cem_is_deterministic_for_a_seed_and_warm_starts():
    def run(seed):
        mpc = _mpc(candidates=300, seed=seed, sampler="cem")
        prev, out = PREV, []
        for _ in range(3):
            plan = mpc.plan(*HIST, prev)
            out.append(plan)
            prev = plan.action
        return out

    a, b, c = run(11), run(11), run(12)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.sequence, y.sequence)
        assert x.index == y.index and x.value == y.value
    assert not np.array_equal(a[0].sequence, c[0].sequence)
    # warm start: the shifted previous plan is candidate 0 of the next decision's first round
    model = ToyModel()
    mpc = _mpc(model, candidates=60, seed=1, sampler="cem")
    first = mpc.plan(*HIST, PREV)
    mpc.plan(*HIST, first.action)
    shifted = model.batches[3][0].numpy()      # from first.action: the rest of the old plan
    np.testing.assert_allclose(shifted[:4], first.sequence[1:], atol=1e-5)
    np.testing.assert_allclose(shifted[4], first.sequence[4], atol=1e-5)  # z = 0: held
    # another applied action, or reset(): start from 0 (hold the action)
    mpc.plan(*HIST, first.action + 0.5)
    np.testing.assert_allclose(model.batches[6][0], np.broadcast_to(first.action + 0.5, (5, 4)),
                               atol=1e-5)
    mpc.reset()
    mpc.plan(*HIST, PREV)
    np.testing.assert_allclose(model.batches[9][0], np.broadcast_to(PREV, (5, 4)), atol=1e-5)


def test_explicit_candidates_are_scored_in_one_pass_with_either_sampler():
    z = _mpc(candidates=256, seed=2).sample().numpy()
    z[17] = BEST_Z
    cem_model = ToyModel()
    one = _mpc(candidates=256, seed=2).plan(*HIST, PREV, z=z)
    two = _mpc(cem_model, candidates=256, seed=2, sampler="cem").plan(*HIST, PREV, z=z)
    assert len(cem_model.batches) == 1 and one.index == two.index == 17
    np.testing.assert_array_equal(one.sequence, two.sequence)


# ------------------------------------------------------------------------- ensemble
def test_pessimistic_ensemble_avoids_a_sequence_one_member_expects_to_violate():
    mpc = _mpc(_SplitEnsemble(), candidates=256, seed=3)
    z = mpc.sample().numpy()
    z[10] = BEST_Z                                # the toy's optimum, flows at 2.5 kg/s
    z[20] = BEST_Z * [1, 1, 0, 0]                 # the same with the flows held at 4.5
    mean = _mpc(_SplitEnsemble(), candidates=256, pessimism="mean").plan(*HIST, PREV, z=z)
    assert mean.index == 10 and mean.violation == 0  # the mean trajectory stays in the band
    assert mean.members.shape == (3, 5, 9)
    np.testing.assert_allclose(mean.predicted, toy_predictions(torch.as_tensor(mean.sequence[None],
                                                                    dtype=torch.float32))[0])
    for how in ("worst", "mean-std"):
        plan = _mpc(_SplitEnsemble(), candidates=256, pessimism=how).plan(*HIST, PREV, z=z)
        assert plan.index != 10 and plan.feasible and plan.violation == 0
        west = plan.members[:, :, 1]              # every member keeps the west zone in band
        assert np.all((west >= 22.0) & (west <= 25.0))
        assert np.all(plan.sequence[:, 2] >= 3.0)
    # a member that expects the violation makes A score as its violation under "worst"
    worst = _mpc(_SplitEnsemble(), candidates=2, pessimism="worst").plan(
        *HIST, PREV, z=z[[10, 10]])
    assert not worst.feasible and worst.violation == pytest.approx(4 * 0.5, abs=1e-4)


def _trained_like(rng, hidden=8):
    torch.manual_seed(1)
    model = DynamicsModel(9, 4, hidden=hidden, device="cpu")
    s = rng.normal(size=(300, 9)) * [5, 2, 2, 1e4, 2e3, 3, 3, 2, 2] + [15, 23, 23, 1e5, 5e3,
                                                                        18, 18, 6, 6]
    a = rng.normal(size=(299, 4))
    model.normalizer = WindowDataset([(s, a)], window=20).normalizer()
    return model, s, a


def test_ensemble_of_identical_members_plans_like_the_single_model(rng):
    model, s, a = _trained_like(rng)
    ens = DynamicsEnsemble(9, 4, members=3, hidden=8, device="cpu")
    for m in ens.members:
        m.load_state_dict(model.state_dict())
    ens.normalizer = model.normalizer
    assert all(m.normalizer is model.normalizer for m in ens.members)
    prev = np.array([18.0, 18.0, 6.0, 6.0])
    window = (s[:19], a[:19], s[19], prev)
    z = ShootingMPC(model, SPEC, candidates=256, threads=None, seed=4).sample().numpy()
    single = ShootingMPC(model, SPEC, candidates=256, threads=None).plan(*window, z=z)
    pred = ens.rollout(*window[:3], torch.as_tensor(single.sequence[None], dtype=torch.float32),
                       action_columns=slice(5, 9))
    assert pred.shape == (3, 1, 5, 9)
    for how in ("worst", "mean-std", "mean"):
        plan = ShootingMPC(ens, SPEC, candidates=256, threads=None, pessimism=how).plan(
            *window, z=z)
        assert plan.index == single.index
        np.testing.assert_allclose(plan.sequence, single.sequence, atol=1e-6)
        np.testing.assert_allclose(plan.value, single.value, rtol=1e-5)
        np.testing.assert_allclose(plan.predicted, single.predicted, rtol=1e-5)
        assert single.members is None and plan.members.shape == (3, 5, 9)
    # and with CEM on top (same seed: same samples, same picks)
    one = ShootingMPC(model, SPEC, candidates=300, threads=None, seed=5, sampler="cem")
    many = ShootingMPC(ens, SPEC, candidates=300, threads=None, seed=5, sampler="cem")
    np.testing.assert_allclose(one.plan(*window).sequence, many.plan(*window).sequence,
                               atol=1e-6)


def _linear_data(rng, n_segments=3, n=80):
    A = np.array([[0.9, 0.1], [-0.05, 0.8]])
    segments = []
    for _ in range(n_segments):
        s = np.zeros((n + 1, 2))
        s[0] = rng.normal(size=2)
        u = rng.uniform(-1, 1, size=(n, 1))
        for t in range(n):
            s[t + 1] = A @ s[t] + [0.5, 0.2] * u[t]
        segments.append((s, u))
    return WindowDataset(segments, window=5)


def test_train_members_is_seeded_and_members_differ(rng):
    data = _linear_data(rng)
    state = torch.random.get_rng_state()

    def fitted(bootstrap):
        ens = DynamicsEnsemble(2, 1, members=3, hidden=8, device="cpu", seed=7,
                               bootstrap=bootstrap)
        reports = ens.train_members(data, epochs=3)
        return ens, reports

    ens, reports = fitted(False)
    assert torch.equal(torch.random.get_rng_state(), state)   # the caller's RNG is untouched
    assert len(reports) == 3 and all(r.epochs == 3 and not r.diverged for r in reports)
    assert all(r.train_loss[-1] < r.train_loss[0] for r in reports)
    again, _ = fitted(False)
    x = data.inputs[:10]
    preds = ens.predict(x[..., :2], x[..., 2:], reduce=None)
    assert preds.shape == (3, 10, 2)
    np.testing.assert_array_equal(preds, again.predict(x[..., :2], x[..., 2:], reduce=None))
    assert not np.allclose(preds[0], preds[1])                # different seeds
    np.testing.assert_allclose(ens.predict(x[..., :2], x[..., 2:]), preds.mean(0))
    boot, boot_reports = fitted(True)
    assert boot_reports[0].train_loss != reports[0].train_loss
    # every member is normalised by the whole data set's statistics, bootstrap or not
    np.testing.assert_array_equal(boot.members[2].normalizer.state_mean,
                                  data.normalizer().state_mean)
    first_optimizer = ens.members[0].optimizer
    ens.train_members(data, epochs=1)
    assert ens.members[0].optimizer is first_optimizer       # kept across retrains
    summary = combine_reports(reports)
    assert summary.epochs == 3 and not summary.diverged
    np.testing.assert_allclose(summary.train_loss,
                               np.mean([r.train_loss for r in reports], axis=0))
    assert ens.n_members == 3 and ens.device == torch.device("cpu")


# ------------------------------------------------------------------------ validation
@pytest.mark.parametrize("kw, message", [
    (dict(sampler="random"), "sampler"),
    (dict(pessimism="max"), "pessimism"),
    (dict(cem_iterations=0), "cem_iterations"),
    (dict(cem_iterations=1.5), "cem_iterations"),
    (dict(elite_fraction=0.0), "elite_fraction"),
    (dict(elite_fraction=1.5), "elite_fraction"),
    (dict(cem_init_std=0.0), "cem_init_std"),
    (dict(cem_min_std=-0.1), "cem_min_std"),
    (dict(kappa=-1.0), "kappa"),
    (dict(sampler="cem", candidates=5, cem_iterations=3), "2 candidates per round"),
])
def test_option_errors_name_the_problem(kw, message):
    kw.setdefault("candidates", 64)
    with pytest.raises(ValueError, match=message):
        _mpc(**kw)


def test_ensemble_errors():
    with pytest.raises(ValueError, match="members"):
        DynamicsEnsemble(9, 4, members=0)
    ens = DynamicsEnsemble(2, 1, members=2, hidden=4, device="cpu")
    with pytest.raises(TypeError, match="WindowDataset"):
        ens.train_members([(np.zeros((10, 2)), np.zeros((9, 1)))], epochs=1)
    with pytest.raises(ValueError, match="reduce"):
        ens.predict(np.zeros((1, 5, 2)), np.zeros((1, 5, 1)), reduce="median")
    with pytest.raises(RuntimeError, match="normalizer"):
        ens.predict(np.zeros((1, 5, 2)), np.zeros((1, 5, 1)))
    with pytest.raises(ValueError):
        combine_reports([])


def test_cem_planner_with_an_ensemble_resumes_identically_after_pickling(rng, tmp_path):
    # a pickled planner (copies sent to worker processes) keeps its warm start and generator
    model, s, a = _trained_like(rng)
    ens = DynamicsEnsemble(9, 4, members=2, hidden=8, device="cpu", seed=3)
    ens.normalizer = model.normalizer
    mpc = ShootingMPC(ens, SPEC, candidates=120, threads=None, seed=8, sampler="cem")
    window = (s[:19], a[:19], s[19])
    first = mpc.plan(*window, np.array([18.0, 18.0, 6.0, 6.0]))
    torch.save(mpc, tmp_path / "planner.pt")
    restored = torch.load(tmp_path / "planner.pt", weights_only=False)
    one, two = mpc.plan(*window, first.action), restored.plan(*window, first.action)
    np.testing.assert_array_equal(one.sequence, two.sequence)
    np.testing.assert_array_equal(one.members, two.members)
