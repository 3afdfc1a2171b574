"""Quality of a learned dynamics model: open-loop prediction and the H-step deviation.

The paper (FACTS.md §1) scores its LSTM-attention model by the *H-step deviation percentage*

.. math::

    d_H = \\frac{1}{H} \\sum_{h=1}^{H}
          \\left\\| \\frac{o(t+h) - \\hat o(t+h)}{o(t+h)} \\right\\|

where :math:`\\hat o` is predicted *open loop*: the model starts from a true window of the last
``W`` (state, action) pairs and then feeds its own predictions back, given only the true
actions, for ``H = 96`` steps (a day of 15-min steps). This module provides

- :func:`open_loop`: that sliding-window prediction, batched over many start times in one
  torch batch (the loop runs over the ``H`` steps only);
- :func:`deviation_percent`: :math:`d_H` in %, per start (and averaged on request), with the
  norm and the guard against division by ~0 documented there;
- :func:`deviation_table`: the paper's table (window lengths × cities, mean :math:`d_H`) on
  any registered plant: collect data, train one model per (city, W), score held-out days.

``benchmarks/model_quality.py`` runs the table at full size (65 days of training data).

Example
-------
>>> from controllers.neural.quality import deviation_table
>>> table = deviation_table(windows=(3,), cities=("SF",), horizon=4, train_days=2,
...                         test_days=1, epochs=1, hidden=4, progress=False)
>>> table.shape, table.index.name, table.columns.name
((1, 1), 'window', 'city')
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from numbers import Integral, Real

import numpy as np
import pandas as pd
import torch

from .dynamics import DynamicsModel, WindowDataset, make_states, train

__all__ = ["open_loop", "deviation_percent", "deviation_table", "NORMS"]

#: Norms accepted by :func:`deviation_percent` for the ``||·||`` of the relative-error vector.
NORMS = ("mean", "l2", "max")


def _int_at_least(value, what: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ValueError(f"{what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- prediction

def open_loop(model: DynamicsModel, states, actions, starts, horizon: int, window: int, *,
              action_columns=None, batch: int = 4096) -> np.ndarray:
    """Open-loop ``horizon``-step predictions from many start times at once.

    From each start ``t`` the model sees the true window ``s_{t-W+1} … s_t`` with the actions
    ``a_{t-W+1} … a_t`` and predicts ``ŝ_{t+1}``; then the window slides by one step over its
    own prediction (with the true action ``a_{t+1}``), and so on up to ``ŝ_{t+H}``. Only the
    actions are taken from the data after ``t``; the state columns that hold the previous
    action (``action_columns``) are set from those true actions rather than predicted.

    Parameters
    ----------
    model : DynamicsModel
        A trained model (it needs its ``normalizer``); run in eval mode (no dropout), its
        training mode is restored afterwards.
    states : array_like, shape (n + 1, n_state)
        One contiguous run of true states ``s_0 … s_n`` (plant units; see
        :func:`~controllers.neural.dynamics.make_states`).
    actions : array_like, shape (n, n_act)
        The absolute actions ``a_0 … a_{n-1}`` applied after them (plant units).
    starts : array_like of int, shape (B,)
        Start times ``t`` (the index of the last true state of each window); each needs
        ``W - 1 <= t`` and ``t + horizon <= n``.
    horizon : int
        Steps ``H`` to predict (any length; the paper uses 96).
    window : int
        Window length ``W`` the model was trained with (the LSTM itself accepts any length).
    action_columns : slice or sequence of int, optional
        State columns holding the previous applied action (``slice(5, 9)`` on the data
        center); ``ŝ_{t+h}`` gets ``a_{t+h-1}`` there. ``None``: every column is predicted.
    batch : int
        Starts per torch batch (bounds memory: ``batch × (W + H) × (n_state + n_act)``
        floats).

    Returns
    -------
    numpy.ndarray, shape (B, horizon, n_state)
        ``ŝ_{t+1} … ŝ_{t+H}`` for every start, plant units (computed in float32). The matching
        truth is ``states[starts[:, None] + 1 + arange(horizon)]``.

    Raises
    ------
    RuntimeError
        If the model has no normalizer (never trained).
    ValueError
        On inconsistent shapes, starts out of range, or a non-finite value in a window or in
        an action that a prediction uses.
    """
    norm = getattr(model, "normalizer", None)
    if norm is None:
        raise RuntimeError("open_loop: the dynamics model has no normalizer: train it first")
    H = _int_at_least(horizon, "horizon", 1)
    W = _int_at_least(window, "window", 1)
    batch = _int_at_least(batch, "batch", 1)
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions) + 1:
        raise ValueError("open_loop needs states (n+1, n_state) and actions (n, n_act); got "
                         f"{states.shape} and {actions.shape}")
    ns, na = states.shape[1], actions.shape[1]
    if (ns, na) != (model.n_state, model.n_action):
        raise ValueError(f"data have {ns} state and {na} action columns; the model expects "
                         f"{model.n_state} and {model.n_action}")
    starts_arr = np.asarray(starts)
    if starts_arr.ndim != 1 or (starts_arr.size and not np.issubdtype(starts_arr.dtype,
                                                                      np.integer)):
        raise ValueError(f"starts must be a 1-d array of integers, got {starts!r}")
    starts_arr = starts_arr.astype(np.int64)
    n = len(actions)
    bad = (starts_arr < W - 1) | (starts_arr + H > n)
    if bad.any():
        raise ValueError(f"starts {starts_arr[bad][:5].tolist()} out of range: with window "
                         f"{W} and horizon {H} a start t needs {W - 1} <= t <= {n - H}")
    # Every state of each true window and every action up to a_{t+H-1} must be finite.
    s_ok = np.concatenate([[0], np.cumsum(~np.all(np.isfinite(states), axis=1))])
    a_ok = np.concatenate([[0], np.cumsum(~np.all(np.isfinite(actions), axis=1))])
    nonfinite = ((s_ok[starts_arr + 1] - s_ok[starts_arr + 1 - W] > 0)
                 | (a_ok[starts_arr + H] - a_ok[starts_arr + 1 - W] > 0))
    if nonfinite.any():
        raise ValueError(f"non-finite states or actions in the data used by starts "
                         f"{starts_arr[nonfinite][:5].tolist()}")
    out = np.empty((len(starts_arr), H, ns))
    dev = model.device
    stats = norm.tensors(dev)
    # torch.tensor copies: the inputs may be read-only views of a DataFrame.
    s_all = torch.tensor(states, dtype=torch.float32, device=dev)
    a_all = torch.tensor(actions, dtype=torch.float32, device=dev)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            for lo in range(0, len(starts_arr), batch):
                t = torch.as_tensor(starts_arr[lo:lo + batch], device=dev)
                out[lo:lo + batch] = _open_loop_batch(model, s_all, a_all, t, H, W, stats,
                                                      action_columns).cpu().numpy()
    finally:
        model.train(was_training)
    return out


def _open_loop_batch(model, s_all, a_all, t, H, W, stats, action_columns):
    """Open-loop prediction for the start tensor ``t`` (B,), tensors in plant units."""
    ns = s_all.shape[1]
    offsets = torch.arange(1 - W, H, device=t.device)
    act = a_all[t[:, None] + offsets]                     # a_{t-W+1} … a_{t+H-1}: (B, W+H-1, na)
    # One normalised input sequence per start; position W-1+i holds time t+i, and the
    # predicted states are written into it as they come, so window i is seq[:, i:i+W].
    seq = torch.empty(len(t), W + H - 1, ns + act.shape[2], device=t.device)
    seq[:, :, ns:] = (act - stats["action_mean"]) / stats["action_std"]
    seq[:, :W, :ns] = (s_all[t[:, None] + offsets[:W]] - stats["state_mean"]) / stats["state_std"]
    s = s_all[t]
    pred = torch.empty(len(t), H, ns, device=t.device)
    for i in range(H):
        s = s + model(seq[:, i:i + W]) * stats["delta_std"] + stats["delta_mean"]
        if action_columns is not None:
            s[:, action_columns] = act[:, W - 1 + i]      # ŝ_{t+i+1} carries a_{t+i}
        pred[:, i] = s
        if i + 1 < H:
            seq[:, W + i, :ns] = (s - stats["state_mean"]) / stats["state_std"]
    return pred


# --------------------------------------------------------------------------- deviation

def deviation_percent(observed, predicted, *, rel_floor: float = 0.1, floor=None,
                      norm: str = "mean", mean: bool = False):
    """The paper's H-step deviation ``d_H`` in %, per start (or averaged).

    ``d_H = 100 · 1/H Σ_h ||e(t+h)||`` with the element-wise relative error
    ``e_c = (o_c - ô_c) / max(|o_c|, f_c)`` over the observation components ``c``.

    **Norm.** The paper does not say which ``||·||``. The default ``"mean"`` is the mean
    absolute relative error over the components (the L1 norm divided by their number), so the
    figure reads as "the typical prediction is off by d % of the observed value" whatever the
    number of observations; the Euclidean norm (``"l2"``) grows with ``sqrt(n_obs)`` for the
    same per-component accuracy, and ``"max"`` reports the worst component.

    **Division by ~0.** Relative errors blow up where an observation crosses 0: ``T_out`` in
    °C in a Chicago winter, or a fan power near 0. Every denominator is floored at ``f_c``,
    by default ``rel_floor`` times the mean ``|o_c|`` of that component over all the data
    passed (10 %: a zone at 23 °C or a 100 kW IT load never reach the floor, while a 1 °C
    error on an outdoor temperature of 0.1 °C counts as 1 °C relative to the component's
    typical size rather than as 1000 %). This keeps the relative-error meaning of the paper for
    every value of ordinary size. Converting temperatures to K instead would make every
    temperature error look 10× smaller than in °C (1 K in 296 K is 0.3 %), which hides the
    zone-temperature errors a controller cares about; pass observations in K to get that
    reading (``floor`` and ``rel_floor`` then rarely matter).

    Parameters
    ----------
    observed, predicted : array_like, shape (..., H, n_obs)
        True and predicted observations ``o(t+1…t+H)`` (plant units), any leading axes
        (typically one per start).
    rel_floor : float
        ``f_c = rel_floor · mean|o_c|`` when ``floor`` is not given; ``0`` gives the pure
        relative error (an observed 0 then raises).
    floor : array_like, shape (n_obs,) or scalar, optional
        Absolute floors ``f_c`` (plant units), instead of ``rel_floor``.
    norm : {"mean", "l2", "max"}
        The norm of the relative-error vector at each step (see above).
    mean : bool
        Return the mean over all starts (a float) instead of the per-start values.

    Returns
    -------
    numpy.ndarray, shape (...) or float
        ``d_H`` in % per start (the leading axes of the input), or its mean.

    Raises
    ------
    ValueError
        On different shapes, fewer than 2 axes, a non-finite value, a negative floor, an
        unknown norm, or a zero denominator.
    """
    o = np.asarray(observed, dtype=float)
    p = np.asarray(predicted, dtype=float)
    if o.shape != p.shape:
        raise ValueError(f"observed {o.shape} and predicted {p.shape} differ in shape")
    if o.ndim < 2 or o.shape[-1] == 0 or o.shape[-2] == 0:
        raise ValueError(f"observed needs shape (..., H, n_obs) with H, n_obs >= 1, "
                         f"got {o.shape}")
    if norm not in NORMS:
        raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")
    if not np.all(np.isfinite(o)):
        raise ValueError("observed contains NaN or infinite values")
    if not np.all(np.isfinite(p)):
        raise ValueError("predicted contains NaN or infinite values (a diverged model?)")
    if floor is None:
        if not isinstance(rel_floor, Real) or not rel_floor >= 0:
            raise ValueError(f"rel_floor must be a number >= 0, got {rel_floor!r}")
        f = float(rel_floor) * np.abs(o).reshape(-1, o.shape[-1]).mean(axis=0)
    else:
        f = np.broadcast_to(np.asarray(floor, dtype=float), (o.shape[-1],))
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError(f"floor must be finite and >= 0, got {floor!r}")
    denom = np.maximum(np.abs(o), f)
    if np.any(denom == 0):
        raise ValueError("an observed value is 0 and its floor is 0: the relative error is "
                         "undefined (use rel_floor > 0 or floor)")
    e = np.abs(o - p) / denom
    if norm == "mean":
        step = e.mean(axis=-1)
    elif norm == "l2":
        step = np.sqrt((e ** 2).sum(axis=-1))
    else:
        step = e.max(axis=-1)
    d = 100.0 * step.mean(axis=-1)
    return float(d.mean()) if mean else d


# --------------------------------------------------------------------------- the table

def _trajectory_arrays(traj: pd.DataFrame, spec, what: str):
    """States and actions of one rollout trajectory (row k: action a_k, observation o_{k+1})."""
    obs_cols, act_cols = list(spec.observation_names), list(spec.action_names)
    missing = [c for c in obs_cols + act_cols if c not in traj.columns]
    if missing:
        raise ValueError(f"{what}: trajectory lacks the columns {missing}")
    obs = traj[obs_cols].to_numpy(dtype=float)
    act = traj[act_cols].to_numpy(dtype=float)
    if len(obs) < 2:
        raise ValueError(f"{what}: need at least 2 steps, got {len(obs)}")
    if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(act))):
        rows = np.flatnonzero(~(np.isfinite(obs).all(1) & np.isfinite(act).all(1)))
        raise ValueError(f"{what}: NaN or infinite observations/actions at steps "
                         f"{rows[:5].tolist()}")
    # The rollout does not record o_0: start at o_1, whose previous action is a_0.
    return make_states(obs, act[1:], act[0]), act[1:]


def _collect(plant, policy, spec, city, start_day, days, seed, plant_options):
    import toolkit
    from toolkit.calibration import ReplayController

    scenario = toolkit.Scenario(city=city, start_day=start_day, days=days, seed=seed,
                                plant_options=plant_options)
    if policy == "random":
        from toolkit.calibration import random_safe_actions
        n = int(round(days * 86400.0 / spec.control_interval))
        controller = ReplayController(random_safe_actions(spec, n, np.random.default_rng(seed)))
    else:
        controller = policy
    return toolkit.rollout(plant, controller, scenario).trajectory


def deviation_table(plant: str = "datacenter", windows=(5, 10, 15, 20),
                    cities=("SF", "Golden", "Chicago", "Sterling"), horizon: int = 96,
                    train_days: int = 65, test_days: int = 7, epochs: int = 30,
                    hidden: int = 32, seed: int = 0, data="random", *, batch: int = 128,
                    lr: float = 1e-3, train_start: int = 0,
                    test_start: int | None = None, stride: int = 1, rel_floor: float = 0.1,
                    floor=None,
                    norm: str = "mean", device: str = "auto", plant_options=None,
                    progress: bool = True, details: bool = False,
                    readout: str = "attention+last"):
    """The paper's table of H-step deviations: window lengths × cities, mean ``d_H`` in %.

    Per city: a training run of ``train_days`` days from day ``train_start`` and a held-out
    test run of ``test_days`` days from ``test_start`` (other days of the year, other load
    noise and other actions), both played on ``plant``. Per (city, W): a fresh
    :class:`~controllers.neural.dynamics.DynamicsModel` (state = observation + previous
    action, as in ``mbrl``) trained by :func:`~controllers.neural.dynamics.train` for
    ``epochs`` epochs on the training windows (days never crossed), then scored by
    :func:`deviation_percent` over the observation columns of :func:`open_loop` predictions
    from every ``stride``-th start of the test run. All windows share the same starts (those
    that fit the largest window), so a column compares the same predicted intervals.

    Parameters
    ----------
    plant : str
        A registered plant (:func:`plants.names`).
    windows : sequence of int
        Window lengths ``W`` (paper: 5, 10, 15, 20).
    cities : sequence of str
        Bundled weather (:data:`plants.weather.CITIES`), or keys of ``data`` when it is a
        mapping.
    horizon : int
        ``H``, steps predicted open loop (paper: 96 = one day of 15-min steps).
    train_days, test_days : int
        Days of training and of test data (paper: 65 days of training data).
    epochs : int
        Training epochs per model (paper: M = 30); 0 scores the untrained network.
    hidden : int
        LSTM hidden size (paper: 32).
    readout : {"attention+last", "attention"}
        The model's readout (:class:`~controllers.neural.dynamics.DynamicsModel`): the
        toolkit's default, or the paper's attention sum alone.
    batch, lr : int, float
        Mini-batch size and Adam learning rate of :func:`~controllers.neural.dynamics.train`
        (paper: 128 and 1e-3). On random-action data the paper's 30 epochs of batch 128 are
        too few optimiser steps for the network to learn much; smaller batches (more steps
        per epoch) help.
    seed : int
        Seeds the models, the training split, the plants' noise and the random actions (the
        test run uses ``seed + 1``).
    data : str or Mapping
        ``"random"``: random safe actions (:func:`toolkit.calibration.random_safe_actions`,
        the paper's exploration); a registered controller name: that controller acts (the
        same in both runs); or ``{city: (train_trajectory, test_trajectory)}`` of
        :func:`toolkit.rollout` trajectory DataFrames, used as they are (then ``train_days``,
        ``test_days`` and the start days are ignored).
    train_start : int
        Day of the year the training run starts (0 = 1 January).
    test_start : int, optional
        Day the test run starts; default right after the training run (the days a model
        trained on the first 65 days of Algorithm 1 would face next).
    stride : int
        Steps between evaluated starts.
    rel_floor, floor, norm : see :func:`deviation_percent`. The relative floor is weak where a
        component's mean magnitude is itself near 0 (``T_out`` in °C on winter days in
        Chicago, Golden, Sterling): an absolute ``floor`` per observation (e.g. a few °C for
        ``T_out``) then keeps its relative error meaningful.
    device : str
        ``"auto"``, ``"cpu"`` or ``"cuda"`` for the models.
    plant_options : Mapping, optional
        Extra plant options for both runs (e.g. ``{"load_noise": 0.0}``).
    progress : bool
        Show a tqdm bar over the (city, W) models.
    details : bool
        Also return a long table: per (window, city) the mean, median and standard deviation
        of ``d_H`` over the starts, the number of starts, training and validation windows,
        the last validation loss, the training time (s) and the mean relative error (%) of
        every observation component.

    Returns
    -------
    pandas.DataFrame or (pandas.DataFrame, pandas.DataFrame)
        Index ``window``, columns ``city``, values mean ``d_H`` (%); with ``details`` also the
        long table.

    Raises
    ------
    ValueError
        On an unknown plant, city or data policy; non-positive or non-integer windows,
        horizon, days or stride; a test run too short for the largest window plus the
        horizon; NaN in the data.
    """
    import controllers
    import plants
    from plants.weather import CITIES

    spec = plants.plant_class(plant).plant_spec      # ValueError naming the valid plants
    if isinstance(windows, (str, bytes)) or not hasattr(windows, "__iter__"):
        raise ValueError(f"windows must be a sequence of positive integers, got {windows!r}")
    windows = [_int_at_least(w, "every window", 1) for w in windows]
    if not windows or len(set(windows)) != len(windows):
        raise ValueError(f"windows must be non-empty and distinct, got {windows!r}")
    if isinstance(cities, str):
        cities = (cities,)
    cities = list(cities)
    if not cities or len(set(cities)) != len(cities):
        raise ValueError(f"cities must be non-empty and distinct, got {cities!r}")
    H = _int_at_least(horizon, "horizon", 1)
    epochs = _int_at_least(epochs, "epochs", 0)
    hidden = _int_at_least(hidden, "hidden", 1)
    batch = _int_at_least(batch, "batch", 1)
    if isinstance(lr, bool) or not isinstance(lr, Real) or not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a positive number, got {lr!r}")
    stride = _int_at_least(stride, "stride", 1)
    seed = _int_at_least(seed, "seed", 0)
    steps_per_day = 86400.0 / spec.control_interval
    if abs(steps_per_day - round(steps_per_day)) > 1e-9:
        raise ValueError(f"plant {plant!r} has a control interval of {spec.control_interval} s, "
                         "not a divisor of a day")
    steps_per_day = int(round(steps_per_day))
    if isinstance(data, Mapping):
        unknown = [c for c in cities if c not in data]
        if unknown:
            raise ValueError(f"data has no trajectories for cities {unknown}; it has "
                             f"{list(data)}")
    else:
        policies = ["random"] + controllers.names()
        if data not in policies:
            raise ValueError(f"data must be a mapping of trajectories or one of {policies}, "
                             f"got {data!r}")
        bad = [c for c in cities if c not in CITIES]
        if bad:
            raise ValueError(f"unknown cities {bad}; bundled cities: {list(CITIES)}")
        train_days = _int_at_least(train_days, "train_days", 1)
        test_days = _int_at_least(test_days, "test_days", 1)
        train_start = _int_at_least(train_start, "train_start", 0)
        test_start = (train_start + train_days if test_start is None
                      else _int_at_least(test_start, "test_start", 0))
    n_obs, n_act = spec.n_obs, spec.n_act
    action_columns = slice(n_obs, n_obs + n_act)
    W_max = max(windows)
    from tqdm.auto import tqdm

    bar = tqdm(total=len(cities) * len(windows), desc="deviation table", unit="model",
               disable=not progress)
    table = pd.DataFrame(np.nan, index=pd.Index(windows, name="window"),
                         columns=pd.Index(cities, name="city"))
    rows = []
    try:
        for city in cities:
            bar.set_postfix_str(f"{city}: data")
            if isinstance(data, Mapping):
                try:
                    train_traj, test_traj = data[city]
                except (TypeError, ValueError):
                    raise ValueError(f"data[{city!r}] must be a (train, test) pair of "
                                     "trajectory DataFrames") from None
            else:
                options = dict(plant_options or {})
                train_traj = _collect(plant, data, spec, city, train_start, train_days, seed,
                                      options)
                test_traj = _collect(plant, data, spec, city, test_start, test_days, seed + 1,
                                     options)
            s_train, a_train = _trajectory_arrays(train_traj, spec, f"{city} training data")
            s_test, a_test = _trajectory_arrays(test_traj, spec, f"{city} test data")
            starts = np.arange(W_max - 1, len(a_test) - H + 1, stride)
            if not len(starts):
                raise ValueError(f"{city} test data: {len(a_test)} usable steps are too few "
                                 f"for window {W_max} plus horizon {H}")
            truth = s_test[starts[:, None] + 1 + np.arange(H), :n_obs]
            for W in windows:
                bar.set_postfix_str(f"{city}: W={W}")
                dataset = WindowDataset([(s_train, a_train)], W, segment_steps=steps_per_day)
                if len(dataset) < 2:
                    raise ValueError(f"{city} training data give {len(dataset)} windows of "
                                     f"{W} steps; need more train_days")
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(seed)
                    model = DynamicsModel(n_obs + n_act, n_act, hidden=hidden, device=device,
                                          readout=readout)
                    t0 = time.perf_counter()
                    report = train(model, dataset, epochs, batch=batch, lr=lr, seed=seed)
                    train_s = time.perf_counter() - t0
                pred = open_loop(model, s_test, a_test, starts, H, W,
                                 action_columns=action_columns)[..., :n_obs]
                d = deviation_percent(truth, pred, rel_floor=rel_floor, floor=floor,
                                      norm=norm)
                table.loc[W, city] = d.mean()
                row = {"window": W, "city": city, "d_H_mean": d.mean(),
                       "d_H_median": float(np.median(d)), "d_H_std": d.std(),
                       "starts": len(starts), "train_windows": report.n_train,
                       "val_windows": report.n_val,
                       "val_loss": report.val_loss[-1] if report.val_loss else np.nan,
                       "diverged": report.diverged, "train_s": train_s}
                for c, name in enumerate(spec.observation_names):
                    # Per-component figure with the same floors as the table's.
                    row[f"err_{name}_pct"] = deviation_percent(
                        truth[..., c:c + 1], pred[..., c:c + 1], rel_floor=rel_floor,
                        floor=None if floor is None else np.broadcast_to(
                            np.asarray(floor, dtype=float), (n_obs,))[c], mean=True)
                rows.append(row)
                bar.update(1)
    finally:
        bar.close()
    if details:
        return table, pd.DataFrame(rows)
    return table
