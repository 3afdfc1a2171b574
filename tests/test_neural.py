"""Neural dynamics model and random-shooting MPC (controllers.neural), small and on CPU."""
import numpy as np
import pytest
import torch

from controllers.neural import (DynamicsModel, ShootingMPC, WindowDataset, fused, make_states,
                                train)
from controllers.neural.dynamics import torch_on_one_thread
from plants.datacenter import DataCenterPlant
from toy_planning import BEST_Z, PREV, ToyModel

SPEC = DataCenterPlant.plant_spec


def _linear_segments(rng, n_segments=4, n=120):
    A = np.array([[0.9, 0.1], [-0.05, 0.8]])
    B = np.array([[0.5], [0.2]])
    segments = []
    for _ in range(n_segments):
        s = np.zeros((n + 1, 2))
        s[0] = rng.normal(size=2)
        a = rng.uniform(-1, 1, size=(n, 1))
        for t in range(n):
            s[t + 1] = A @ s[t] + B @ a[t]
        segments.append((s, a))
    return segments


def test_window_dataset_never_crosses_days_or_gaps(rng):
    obs = rng.normal(size=(2 * 96 + 1, 5))
    actions = rng.normal(size=(2 * 96, 4))
    states = make_states(obs, actions, np.zeros(4))
    assert states.shape == (193, 9)
    np.testing.assert_array_equal(states[1:, 5:], actions)
    data = WindowDataset([(states, actions)], window=20, segment_steps=96)
    assert len(data) == 2 * 77
    # window inputs of day 2 start at step 96 or later
    assert np.all(np.isin(data.inputs[77:, 0, :9], states[96:]).all(axis=1))
    states[50] = np.nan
    gapped = WindowDataset([(states, actions)], window=20, segment_steps=96)
    # windows containing step 50 (ends 50..69) and the one whose target is step 50 are gone
    assert len(gapped) == 2 * 77 - 21
    assert np.all(np.isfinite(gapped.inputs)) and np.all(np.isfinite(gapped.targets))
    with pytest.raises(ValueError):
        WindowDataset([(states, actions[:-1])], window=20)


def test_model_fits_known_linear_system(rng):
    torch.manual_seed(0)
    data = WindowDataset(_linear_segments(rng), window=5)
    model = DynamicsModel(2, 1, hidden=32, device="cpu")
    report = train(model, data, epochs=40, batch=128, lr=3e-3)
    assert report.epochs == 40 and not report.diverged
    assert report.train_loss[-1] < 0.1 * report.train_loss[0]
    assert report.val_loss[-1] < 0.1 * report.val_loss[0]
    test = _linear_segments(np.random.default_rng(7), n_segments=1)[0]
    s, a = test
    windows = np.stack([s[t - 4:t + 1] for t in range(4, 100)])
    acts = np.stack([a[t - 4:t + 1] for t in range(4, 100)])
    pred = model.predict(windows, acts)
    err = pred - s[5:101]
    delta_std = data.targets.std(axis=0)
    # one-step error well below the size of the changes it predicts (R² > 0.95 per state)
    assert np.all(np.sqrt(np.mean(err ** 2, axis=0)) < 0.2 * delta_std)
    first_optimizer = model.optimizer
    train(model, data, epochs=1)
    assert model.optimizer is first_optimizer        # kept across retrains


def test_nan_loss_keeps_last_good_weights(rng):
    data = WindowDataset(_linear_segments(rng, n_segments=1), window=5)
    model = DynamicsModel(2, 1, hidden=8, device="cpu")
    train(model, data, epochs=1)
    good = {k: v.clone() for k, v in model.state_dict().items()}
    data.targets[:] = np.nan
    data.deltas = data.deltas.copy()      # the normaliser still sees finite statistics
    report = train(model, data, epochs=3)
    assert report.diverged and report.epochs == 0 and "non-finite" in report.message
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, good[k], rtol=0, atol=0)


def _random_model(rng, hidden=32, readout="attention"):
    torch.manual_seed(1)
    model = DynamicsModel(9, 4, hidden=hidden, device="cpu", readout=readout)
    s = rng.normal(size=(300, 9)) * [5, 2, 2, 1e4, 2e3, 3, 3, 2, 2] + [15, 23, 23, 1e5, 5e3,
                                                                        18, 18, 6, 6]
    a = rng.normal(size=(299, 4))
    model.normalizer = WindowDataset([(s, a)], window=20).normalizer()
    return model, s, a


@pytest.mark.parametrize("horizon", [1, 5, 20])
@pytest.mark.parametrize("columns", [None, slice(5, 9)])
@pytest.mark.parametrize("readout", ["attention", "attention+last"])
@pytest.mark.parametrize("kernel", ["fused", "torch"])
def test_incremental_rollout_equals_full_window(rng, horizon, columns, readout, kernel):
    model, s, a = _random_model(rng, readout=readout)
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(64, horizon, 4)),
                              dtype=torch.float32)
    full = model.rollout(s[:19], a[:19], s[19], actions, method="full", action_columns=columns)
    fast = model.rollout(s[:19], a[:19], s[19], actions, method="incremental",
                         action_columns=columns, kernel=kernel)
    scale = torch.as_tensor(model.normalizer.delta_std, dtype=torch.float32)
    assert torch.max(torch.abs(full - fast) / scale) < 1e-5
    approx = model.rollout(s[:19], a[:19], s[19], actions, method="stateful",
                           action_columns=columns)
    assert approx.shape == full.shape and torch.isfinite(approx).all()
    with pytest.raises(ValueError):
        model.rollout(s[:19], a[:19], s[19], actions, method="fast")


def _toy_mpc(**kw):
    return ShootingMPC(ToyModel(), SPEC, horizon=5, threads=None, **kw)


def test_shooting_finds_known_optimum():
    mpc = _toy_mpc(candidates=4096, seed=3)
    z = mpc.sample().numpy()
    z[1234] = BEST_Z
    plan = mpc.plan(np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9), PREV, z=z)
    assert plan.index == 1234 and plan.feasible and plan.violation == 0
    np.testing.assert_allclose(plan.action, [20.5, 20.5, 3.5, 3.5])
    np.testing.assert_allclose(plan.sequence[:, 0], [20.5, 21.5, 21.5, 21.5, 21.5])
    np.testing.assert_allclose(plan.sequence[:, 2], [3.5, 2.5, 2.5, 2.5, 2.5])
    # from 18.5 °C no sequence keeps the band at the first step: the least violating wins
    low = mpc.plan(np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9),
                   PREV - [1, 1, 0, 0], z=z)
    assert not low.feasible and low.index == 1234 and low.violation == pytest.approx(1.0)
    # with fresh samples only, the choice is still close to the optimum's first step
    rough = _toy_mpc(candidates=8192, seed=4).plan(np.zeros((19, 9)), np.zeros((19, 4)),
                                                    np.zeros(9), PREV)
    assert rough.feasible and rough.action[0] > 20.0 and rough.action[2] < 4.0


def test_shooting_is_invariant_to_candidate_order():
    mpc = _toy_mpc(candidates=2048, seed=5)
    z = mpc.sample().numpy()
    z[7] = z[900]                        # an exact tie, broken by value not by position
    args = (np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9), PREV)
    first = mpc.plan(*args, z=z)
    perm = np.random.default_rng(0).permutation(len(z))
    again = mpc.plan(*args, z=z[perm])
    np.testing.assert_array_equal(first.action, again.action)
    np.testing.assert_array_equal(first.sequence, again.sequence)
    model, s, a = _random_model(np.random.default_rng(2))
    real = ShootingMPC(model, SPEC, horizon=5, candidates=512, threads=None, seed=1)
    z = real.sample().numpy()
    prev = np.array([18.0, 18.0, 6.0, 6.0])
    one = real.plan(s[:19], a[:19], s[19], prev, z=z)
    two = real.plan(s[:19], a[:19], s[19], prev, z=z[::-1].copy())
    np.testing.assert_allclose(one.action, two.action, atol=1e-6)


def test_delta_and_clip_limits_hold_on_every_step():
    mpc = _toy_mpc(candidates=1000, seed=6)
    prev = np.array([23.2, 13.9, 9.6, 2.6])               # near the bounds: the clip acts
    z = mpc.sample()
    actions = mpc.absolute_actions(z, prev).numpy()
    steps = np.diff(np.concatenate([np.broadcast_to(prev, (1000, 1, 4)), actions], 1), axis=1)
    assert np.all(np.abs(steps) <= SPEC.max_change + 1e-5)
    assert np.all(actions >= SPEC.low - 1e-6) and np.all(actions <= SPEC.high + 1e-6)
    assert np.any(actions == np.float32(SPEC.high[0])) and np.any(actions == SPEC.low[3])
    plan = mpc.plan(np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9), prev, z=z)
    assert np.all(np.abs(np.diff(np.vstack([prev, plan.sequence]), axis=0))
                  <= SPEC.max_change + 1e-5)
    with pytest.raises(ValueError):
        mpc.plan(np.zeros((19, 9)), np.zeros((19, 4)), np.zeros(9), prev, z=z[:, :3])
    with pytest.raises(ValueError):
        ShootingMPC(ToyModel(), SPEC, horizon=0)


def _rollout_pair(model, s, a, actions, columns=slice(5, 9), kernel="auto"):
    full = model.rollout(s[:19], a[:19], s[19], actions, method="full", action_columns=columns)
    fast = model.rollout(s[:19], a[:19], s[19], actions, method="incremental",
                         action_columns=columns, kernel=kernel)
    scale = torch.as_tensor(model.normalizer.delta_std, dtype=torch.float32)
    return full, fast, float(torch.max(torch.abs(full - fast) / scale))


@pytest.mark.parametrize("horizon", [1, 4, 20])
@pytest.mark.parametrize("kernel", ["fused", "torch"])
def test_incremental_rollout_with_large_attention_weights_uses_running_maximum(rng, horizon,
                                                                               kernel):
    # ‖w_att‖₁ = 4000, far above the fixed-shift bound: scores reach ~±180, so exp(score)
    # without the running maximum would overflow float32
    model, s, a = _random_model(rng)
    with torch.no_grad():
        model.attention.weight.mul_(4000.0 / model.attention.weight.abs().sum())
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(32, horizon, 4)),
                              dtype=torch.float32)
    full, fast, dev = _rollout_pair(model, s, a, actions, kernel=kernel)
    assert torch.isfinite(fast).all() and dev < 1e-5


def test_fused_kernel_blocks_and_threads_give_the_torch_kernels_numbers(rng):
    # 300 candidates: two whole blocks of 128 and a partial one, split over two threads
    model, s, a = _random_model(rng, readout="attention+last")
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(300, 5, 4)),
                              dtype=torch.float32)
    args = (s[:19], a[:19], s[19], actions)
    reference = model.rollout(*args, action_columns=slice(5, 9), kernel="torch")
    one = model.rollout(*args, action_columns=slice(5, 9), kernel="fused")
    # blocks are independent: one thread or two, the same numbers to the bit (the rollout's
    # history part runs in torch on one thread, as here)
    with torch.inference_mode(), torch_on_one_thread(True):
        arrays = model._fused_arrays(*(torch.as_tensor(v, dtype=torch.float32) for v in args),
                                     slice(5, 9))
    for threads in (1, 2):
        blocks = torch.from_numpy(fused.rollout_candidates(arrays, threads=threads))
        torch.testing.assert_close(blocks, one, rtol=0, atol=0)
    scale = torch.as_tensor(model.normalizer.delta_std, dtype=torch.float32)
    assert float(torch.max(torch.abs(one - reference) / scale)) < 1e-5
    # each candidate's prediction is its own: reversing the candidates reverses the result,
    # to float32 rounding (a candidate's place in its block decides whether the vectorised
    # loop or its remainder computes it, and OpenBLAS's edge tiles round differently; on
    # some CPUs that is a last-bit difference, about 2e-7 relative); mixing candidates up
    # would differ by far more
    back = model.rollout(s[:19], a[:19], s[19], actions.flip(0), action_columns=slice(5, 9),
                         kernel="fused")
    torch.testing.assert_close(back.flip(0), one, rtol=1e-6, atol=0)


@pytest.mark.parametrize("kernel", ["fused", "torch"])
def test_a_nan_weight_gives_nan_predictions_not_numbers(rng, kernel):
    model, s, a = _random_model(rng)
    with torch.no_grad():
        model.lstm.weight_hh_l0[3, 0] = float("nan")
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(8, 5, 4)), dtype=torch.float32)
    pred = model.rollout(s[:19], a[:19], s[19], actions, action_columns=slice(5, 9),
                         kernel=kernel)
    assert torch.isnan(pred[:, :, :5]).all()


def test_the_fused_kernels_tanh_is_within_its_stated_error_and_keeps_nan():
    x = np.linspace(-12.0, 12.0, 24001).astype(np.float32)
    approx = np.array([fused._tanh(v) for v in x])
    assert np.max(np.abs(approx - np.tanh(x.astype(float)))) < 4e-7
    assert np.isnan(fused._tanh(np.float32("nan")))
    assert fused._sigmoid(np.float32(0.0)) == 0.5


def test_rollout_kernel_is_checked(rng):
    model, s, a = _random_model(rng)
    actions = torch.zeros(4, 5, 4)
    with pytest.raises(ValueError, match="kernel must be one of"):
        model.rollout(s[:19], a[:19], s[19], actions, kernel="numba")
    with pytest.raises(ValueError, match="incremental"):
        model.rollout(s[:19], a[:19], s[19], actions, method="full", kernel="fused")
    with pytest.raises(ValueError, match="slice with step 1"):
        model.rollout(s[:19], a[:19], s[19], actions, action_columns=slice(5, 9, 2),
                      kernel="fused")
    with pytest.raises(ValueError, match="kernel must be one of"):
        ShootingMPC(model, SPEC, kernel="gpu")


def test_stateful_rollout_equals_one_continuous_lstm_run(rng):
    # reference: the LSTM runs once over history + candidate steps from the first window's
    # start; window i attends over its W positions of that single run
    model, s, a = _random_model(rng)
    model.eval()
    norm, H, W = model.normalizer, 5, 20
    actions = 18 + 3 * rng.uniform(-1, 1, size=(8, H, 4))
    got = model.rollout(s[:19], a[:19], s[19], torch.as_tensor(actions, dtype=torch.float32),
                        method="stateful", action_columns=slice(5, 9)).numpy()
    for k in range(len(actions)):
        states, acts = list(s[:19]), list(a[:19])
        state = s[19]
        for i in range(H):
            states.append(state)
            acts.append(actions[k, i])
            x = torch.as_tensor(norm.inputs(np.array(states), np.array(acts))[None],
                                dtype=torch.float32)
            with torch.no_grad():
                h, _ = model.lstm(x)
                delta = model._head(model._attend(h[:, i:i + W]))[0].numpy()
            state = state + norm.delta_inverse(delta)
            state[5:9] = actions[k, i]
            np.testing.assert_allclose(got[k, i], state, rtol=1e-5,
                                       atol=1e-5 * norm.delta_std.max())


def test_rollout_weight_cache_follows_training_and_normaliser(rng):
    model, s, a = _random_model(rng, hidden=16)
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(16, 5, 4)),
                              dtype=torch.float32)
    _, before, dev = _rollout_pair(model, s, a, actions)
    assert dev < 1e-5
    # an optimiser step changes the weights in place (same tensors, new version)
    data = WindowDataset([(s, a)], window=20)
    norm = model.normalizer
    train(model, data, epochs=1, batch=64, lr=1e-2)
    model.normalizer = norm
    _, after, dev = _rollout_pair(model, s, a, actions)
    assert dev < 1e-5 and not torch.allclose(before, after)
    # load_state_dict copies into the same tensors: back to the first weights
    state = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        model.head.bias.add_(1.0)
    _, shifted, dev = _rollout_pair(model, s, a, actions)
    assert dev < 1e-5 and not torch.allclose(after, shifted)
    model.load_state_dict(state)
    torch.testing.assert_close(_rollout_pair(model, s, a, actions)[1], after, rtol=0, atol=0)
    # a replaced parameter tensor and a new normaliser are noticed too
    with torch.no_grad():
        model.attention.weight = torch.nn.Parameter(-model.attention.weight)
    _, flipped, dev = _rollout_pair(model, s, a, actions)
    assert dev < 1e-5 and not torch.allclose(after, flipped)
    model.normalizer = WindowDataset([(s[::-1].copy(), a[::-1].copy())], window=20).normalizer()
    _, renormed, dev = _rollout_pair(model, s, a, actions)
    assert dev < 1e-5 and not torch.allclose(flipped, renormed)


def test_plan_after_retrain_uses_the_new_weights(rng):
    model, s, a = _random_model(rng, hidden=16)
    fast = ShootingMPC(model, SPEC, horizon=5, candidates=256, threads=None, seed=2)
    full = ShootingMPC(model, SPEC, horizon=5, candidates=256, method="full", threads=None)
    z = fast.sample().numpy()
    prev = np.array([18.0, 18.0, 6.0, 6.0])
    args = (s[:19], a[:19], s[19], prev)
    first = fast.plan(*args, z=z)
    with torch.no_grad():                     # what an optimiser step does: in place
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    second, reference = fast.plan(*args, z=z), full.plan(*args, z=z)
    assert not np.allclose(first.predicted, second.predicted)
    assert second.index == reference.index
    np.testing.assert_allclose(second.predicted, reference.predicted, rtol=1e-5,
                               atol=1e-5 * model.normalizer.delta_std.max())


def test_reward_terms_comfort_bonus_and_band_margin_by_hand():
    import torch
    from controllers.neural.shooting import RewardTerms
    from plants.datacenter import DataCenterPlant
    spec = DataCenterPlant.plant_spec
    obs = torch.tensor([[10.0, 23.5, 25.2, 1e5, 5e3]])      # east 0.2 K above the band
    paper = RewardTerms.from_spec(spec)
    r, v = paper.evaluate(obs)
    bonus = 1.0 + np.exp(-0.5 * 1.7 ** 2)
    assert float(v) == pytest.approx(0.2, abs=1e-5)
    assert float(r) == pytest.approx(bonus - 0.1 * 0.2 - 1.05, abs=1e-5)
    economic = RewardTerms.from_spec(spec, comfort_bonus=0.0, band_margin=0.5)
    r, v = economic.evaluate(obs)
    assert float(v) == pytest.approx(0.7, abs=1e-5)          # against 22.5 - 24.5
    assert float(r) == pytest.approx(-0.1 * 0.7 - 1.05, abs=1e-5)
    with pytest.raises(ValueError, match="band_margin"):
        RewardTerms.from_spec(spec, band_margin=1.5)


def test_rollouts_of_changing_sizes_reuse_scratch_buffers_correctly(rng):
    # CEM rounds call the rollout with different K: each must see only its own candidates
    model, s, a = _random_model(rng, hidden=16)
    actions = torch.as_tensor(18 + 3 * rng.uniform(-1, 1, size=(48, 5, 4)), dtype=torch.float32)
    first = _rollout_pair(model, s, a, actions)
    for k, horizon in [(7, 5), (48, 3), (30, 5)]:
        full, fast, dev = _rollout_pair(model, s, a, actions[:k, :horizon])
        assert fast.shape == (k, horizon, 9) and dev < 1e-5
    torch.testing.assert_close(_rollout_pair(model, s, a, actions)[1], first[1], rtol=0, atol=0)


def test_readout_joins_the_last_hidden_state():
    torch.manual_seed(0)
    paper = DynamicsModel(9, 4, hidden=8, device="cpu", dropout=0.0)
    joined = DynamicsModel(9, 4, hidden=8, device="cpu", dropout=0.0, readout="attention+last")
    assert joined.head.in_features == 16 and paper.head.in_features == 8
    joined.lstm.load_state_dict(paper.lstm.state_dict())
    joined.attention.load_state_dict(paper.attention.state_dict())
    with torch.no_grad():       # zero weights on the last state: the paper's network again
        joined.head.weight[:, :8] = paper.head.weight
        joined.head.weight[:, 8:] = 0.0
        joined.head.bias[:] = paper.head.bias
    x = torch.randn(5, 6, 13)
    torch.testing.assert_close(joined.eval()(x), paper.eval()(x))
    with torch.no_grad():
        joined.head.weight[:, 8:] = 1.0
    h, _ = joined.lstm(x)
    extra = torch.tanh(h[:, -1]).sum(-1, keepdim=True)
    torch.testing.assert_close(joined(x), paper(x) + extra)
    with pytest.raises(ValueError, match="readout"):
        DynamicsModel(9, 4, readout="last")


def test_reward_terms_on_scattered_columns_by_hand():
    import torch
    from controllers.neural.shooting import RewardTerms
    terms = RewardTerms(temperatures=(2, 0), targets=(20.0, 21.0), low=(19.0, 20.0),
                        high=(22.0, 23.0), powers=(3, 1))
    obs = torch.tensor([[24.0, 1000.0, 18.0, 500.0]])
    r, v = terms.evaluate(obs)
    # T at column 2 is 18 (1 K below 19), at column 0 is 24 (1 K above 23)
    assert float(v) == pytest.approx(2.0)
    expected = np.exp(-0.5 * 4) + np.exp(-0.5 * 9) - 0.1 * 2.0 - 1e-5 * 1500.0
    assert float(r) == pytest.approx(expected, rel=1e-6)
