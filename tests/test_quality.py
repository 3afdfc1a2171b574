"""Model quality: open-loop prediction, the H-step deviation percentage and the paper's table."""
import numpy as np
import pandas as pd
import pytest
import torch

from controllers.neural.dynamics import DynamicsModel, WindowDataset, train
from controllers.neural.quality import deviation_percent, open_loop
from toolkit.model_quality import deviation_table

torch.set_num_threads(1)

# Known system, state s = [y, p] with p the previous action (like mbrl's obs + a_{t-1}):
#   y_{t+1} = 0.6 y_t + 0.3 y_{t-1} + 0.5 p_t + 2,   p_{t+1} = a_t.
# Second order in y with a one-step action delay, so a window that slides wrongly, or a
# previous-action column that is not refreshed from the true action, gives wrong predictions.
A1, A2, B, C = 0.6, 0.3, 0.5, 2.0


def simulate(n, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.0, 2.0, (n, 1))
    y = np.empty(n + 1)
    p = np.empty(n + 1)
    y[0] = y[1] = 25.0
    p[0] = p[1] = 1.0
    p[1] = a[0, 0]
    for t in range(1, n):
        y[t + 1] = A1 * y[t] + A2 * y[t - 1] + B * p[t] + C
        p[t + 1] = a[t, 0]
    return np.stack([y, p], axis=1), a


class ExactModel(DynamicsModel):
    """The known system's exact normalised state change from the last two window steps.

    Predicts no change of the previous-action column: only ``action_columns`` makes it right.
    """

    def forward(self, x):
        st = self.normalizer.tensors(self.device)
        s = x[:, -2:, :2] * st["state_std"] + st["state_mean"]
        y_prev, y, p = s[:, 0, 0], s[:, 1, 0], s[:, 1, 1]
        delta = torch.stack([A1 * y + A2 * y_prev + B * p + C - y, torch.zeros_like(y)], 1)
        return (delta - st["delta_mean"]) / st["delta_std"]


@pytest.fixture(scope="module")
def system():
    states, actions = simulate(600)
    data = WindowDataset([(states, actions)], window=4)
    return states, actions, data.normalizer()


def exact_model(norm):
    model = ExactModel(2, 1, hidden=4, device="cpu")
    model.normalizer = norm
    return model


def truth(states, starts, H):
    return states[np.asarray(starts)[:, None] + 1 + np.arange(H)]


def slow_open_loop(model, states, actions, start, H, W, action_columns):
    """Reference: one start at a time through the public DynamicsModel.predict."""
    s_win = list(states[start - W + 1:start + 1])
    out = []
    for h in range(H):
        t = start + h
        nxt = model.predict(np.array(s_win[-W:]), actions[t - W + 1:t + 1])
        nxt[action_columns] = actions[t]
        out.append(nxt)
        s_win.append(nxt)
    return np.array(out)


# ------------------------------------------------------------------------- open_loop

def test_exact_model_has_zero_deviation(system):
    states, actions, norm = system
    model = exact_model(norm)
    starts = np.arange(3, 500, 7)
    pred = open_loop(model, states, actions, starts, 40, 4, action_columns=slice(1, 2))
    true = truth(states, starts, 40)
    assert pred.shape == (len(starts), 40, 2)
    np.testing.assert_allclose(pred, true, rtol=2e-5, atol=1e-3)
    assert deviation_percent(true[..., :1], pred[..., :1], mean=True) < 1e-3
    # Without refreshing the previous action from the true actions the prediction drifts.
    drift = open_loop(model, states, actions, starts, 40, 4)
    assert deviation_percent(true[..., :1], drift[..., :1], mean=True) > 0.5


def test_batched_equals_per_start_loop(system):
    states, actions, norm = system
    torch.manual_seed(3)
    model = DynamicsModel(2, 1, hidden=8, device="cpu")
    model.normalizer = norm
    model.train()                                 # open_loop must switch dropout off...
    starts = np.array([9, 10, 57, 123, 400])
    pred = open_loop(model, states, actions, starts, 12, 10, action_columns=[1], batch=2)
    assert model.training                         # ...and restore the mode afterwards
    for k, t in enumerate(starts):
        ref = slow_open_loop(model, states, actions, t, 12, 10, [1])
        np.testing.assert_allclose(pred[k], ref, rtol=1e-4, atol=1e-4)


def test_trained_model_beats_untrained(system):
    states, actions, _ = system
    test_states, test_actions = simulate(300, seed=1)
    starts = np.arange(4, 300 - 24, 5)
    true = truth(test_states, starts, 24)[..., :1]
    data = WindowDataset([(states, actions)], window=5)
    scores = {}
    for epochs in (0, 40):
        torch.manual_seed(0)
        model = DynamicsModel(2, 1, hidden=16, dropout=0.0, device="cpu")
        train(model, data, epochs, lr=3e-3)
        pred = open_loop(model, test_states, test_actions, starts, 24, 5,
                         action_columns=slice(1, 2))
        scores[epochs] = deviation_percent(true, pred[..., :1], mean=True)
    assert scores[40] < 0.8, scores
    assert scores[40] < scores[0] / 3, scores


def test_open_loop_rejects_bad_input(system):
    states, actions, norm = system
    model = exact_model(norm)
    with pytest.raises(ValueError, match="out of range"):
        open_loop(model, states, actions, [2], 5, 4)           # window needs t >= 3
    with pytest.raises(ValueError, match="out of range"):
        open_loop(model, states, actions, [590], 20, 4)        # runs past the data
    with pytest.raises(ValueError, match="horizon"):
        open_loop(model, states, actions, [10], 0, 4)
    with pytest.raises(ValueError, match="integers"):
        open_loop(model, states, actions, [10.5], 5, 4)
    bad = states.copy()
    bad[8, 0] = np.nan                                         # in start 10's window s_7…s_10
    with pytest.raises(ValueError, match=r"non-finite.*\[10\]"):
        open_loop(model, bad, actions, [10, 30], 5, 4)
    bad_a = actions.copy()
    bad_a[13] = np.nan                                         # a_13 is used from start 10
    with pytest.raises(ValueError, match="non-finite"):
        open_loop(model, states, bad_a, [10], 5, 4)
    with pytest.raises(RuntimeError, match="normalizer"):
        open_loop(DynamicsModel(2, 1, hidden=4, device="cpu"), states, actions, [10], 5, 4)
    with pytest.raises(ValueError, match="model expects"):
        open_loop(model, np.hstack([states, states]), actions, [10], 5, 4)


# ------------------------------------------------------------------ deviation_percent

def test_deviation_percent_hand_computed():
    o = np.array([[[10.0, 100.0], [20.0, 200.0]],
                  [[10.0, 100.0], [10.0, 100.0]]])
    p = np.array([[[11.0, 100.0], [20.0, 150.0]],
                  [[13.0, 60.0], [10.0, 100.0]]])
    # start 0: steps |e| = [0.1, 0], [0, 0.25]; start 1: [0.3, 0.4], [0, 0]
    np.testing.assert_allclose(deviation_percent(o, p, rel_floor=0),
                               [100 * (0.05 + 0.125) / 2, 100 * 0.35 / 2])
    np.testing.assert_allclose(deviation_percent(o, p, rel_floor=0, norm="l2"),
                               [100 * (0.1 + 0.25) / 2, 100 * 0.5 / 2])
    np.testing.assert_allclose(deviation_percent(o, p, rel_floor=0, norm="max"),
                               [100 * (0.1 + 0.25) / 2, 100 * 0.4 / 2])
    assert deviation_percent(o, p, rel_floor=0, mean=True) == pytest.approx(
        (8.75 + 17.5) / 2)
    assert np.all(deviation_percent(o, o) == 0)


def test_deviation_percent_floors_near_zero():
    # absolute floor: the 0 °C reading is compared with 2 °C
    assert deviation_percent([[[0.0, 100.0]]], [[[1.0, 100.0]]], floor=[2.0, 1.0],
                             mean=True) == pytest.approx(25.0)
    # relative floor: 0.5 · mean|o| = 0.5; errors 1/0.5 and 0 over two steps
    assert deviation_percent([[[0.0], [2.0]]], [[[1.0], [2.0]]], rel_floor=0.5,
                             mean=True) == pytest.approx(100.0)
    # the floor never touches values above it
    assert deviation_percent([[[10.0], [30.0]]], [[[11.0], [30.0]]],
                             mean=True) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="undefined"):
        deviation_percent([[[0.0]]], [[[1.0]]], rel_floor=0)


def test_deviation_percent_rejects_bad_input():
    o = np.ones((2, 3, 2))
    with pytest.raises(ValueError, match="shape"):
        deviation_percent(o, o[:, :2])
    with pytest.raises(ValueError, match="H, n_obs"):
        deviation_percent(np.ones(3), np.ones(3))
    with pytest.raises(ValueError, match="norm"):
        deviation_percent(o, o, norm="l3")
    bad = o.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="observed contains NaN"):
        deviation_percent(bad, o)
    with pytest.raises(ValueError, match="predicted contains NaN"):
        deviation_percent(o, bad)
    with pytest.raises(ValueError, match="floor"):
        deviation_percent(o, o, floor=-1.0)


# -------------------------------------------------------------------- deviation_table

TINY = dict(windows=(3, 5), horizon=8, train_days=2, test_days=1, epochs=1, hidden=4,
            progress=False)


def test_exported_from_the_package():
    import controllers.neural as neural
    import toolkit.model_quality as model_quality
    assert neural.open_loop is open_loop and model_quality.deviation_table is deviation_table


def test_deviation_table_shape_and_labels():
    table, details = deviation_table(cities=("SF", "Chicago"), details=True, **TINY)
    assert table.shape == (2, 2)
    assert list(table.index) == [3, 5] and table.index.name == "window"
    assert list(table.columns) == ["SF", "Chicago"] and table.columns.name == "city"
    assert np.all(np.isfinite(table.to_numpy())) and np.all(table.to_numpy() > 0)
    assert len(details) == 4
    assert {"d_H_mean", "starts", "err_T_out_pct", "err_P_hvac_pct"} <= set(details.columns)
    # the table is the mean of the details; all windows are scored on the same starts
    sf5 = details[(details.city == "SF") & (details.window == 5)].iloc[0]
    assert table.loc[5, "SF"] == pytest.approx(sf5.d_H_mean)
    assert details.starts.nunique() == 1 and details.starts.iloc[0] == 96 - 1 - 5 - 8 + 2
    # same seed, same table
    again = deviation_table(cities=("SF", "Chicago"), **TINY)
    pd.testing.assert_frame_equal(table, again)


def test_deviation_table_from_given_trajectories():
    import toolkit
    from toolkit.calibration import collect, random_safe_actions
    from plants.datacenter import DataCenterPlant

    spec = DataCenterPlant.plant_spec
    rng = np.random.default_rng(0)
    runs = [collect("datacenter", toolkit.Scenario(city="SF", start_day=d, days=n),
                    random_safe_actions(spec, 96 * n, rng)).trajectory
            for d, n in ((0, 2), (40, 1))]
    table = deviation_table(cities=("mine",), data={"mine": tuple(runs)}, **TINY)
    assert list(table.columns) == ["mine"] and np.all(np.isfinite(table.to_numpy()))
    broken = runs[1].copy()
    broken.loc[10, "T_west"] = np.nan
    with pytest.raises(ValueError, match="mine test data: NaN.*\\[10\\]"):
        deviation_table(cities=("mine",), data={"mine": (runs[0], broken)}, **TINY)
    with pytest.raises(ValueError, match="no trajectories for cities"):
        deviation_table(cities=("SF",), data={"mine": tuple(runs)}, **TINY)


@pytest.mark.parametrize("change, message", [
    (dict(plant="nope"), "unknown plant"),
    (dict(cities=("Paris",)), "unknown cities"),
    (dict(horizon=0), "horizon"),
    (dict(windows=(0, 5)), "window"),
    (dict(windows=(2.5,)), "window"),
    (dict(windows=5), "windows must be a sequence"),
    (dict(windows=()), "non-empty"),
    (dict(data="nope"), "data must be"),
    (dict(train_days=0), "train_days"),
    (dict(horizon=96), "too few"),
    (dict(batch=0), "batch"),
    (dict(lr=-1.0), "lr"),
])
def test_deviation_table_rejects_bad_input(change, message):
    args = dict(TINY, cities=("SF",))
    args.update(change)
    with pytest.raises(ValueError, match=message):
        deviation_table(**args)


def test_deviation_table_absolute_floor_lowers_near_zero_errors():
    base = deviation_table(cities=("Chicago",), windows=(3,), horizon=8, train_days=2,
                           test_days=1, epochs=1, hidden=4, progress=False)
    # a 10 °C floor on T_out (near 0 °C in a Chicago January), none on the others
    floored = deviation_table(cities=("Chicago",), windows=(3,), horizon=8, train_days=2,
                              test_days=1, epochs=1, hidden=4, progress=False,
                              floor=[10.0, 0.0, 0.0, 0.0, 0.0])
    assert floored.iloc[0, 0] < base.iloc[0, 0]
