"""The paper's H-step deviation table of a learned dynamics model, on any registered plant.

:func:`deviation_table` collects a training and a held-out test run per city on the plant
(random safe actions by default, through :func:`toolkit.rollout`), trains one
:class:`~controllers.neural.dynamics.DynamicsModel` per (city, window length) and scores it
with :func:`~controllers.neural.quality.open_loop` and
:func:`~controllers.neural.quality.deviation_percent`. It sits in ``toolkit`` because it runs
plants; the model-side functions stay in :mod:`controllers.neural.quality`.
``benchmarks/model_quality.py`` runs the table at full size (65 days of training data).

Example
-------
>>> from toolkit.model_quality import deviation_table
>>> table = deviation_table(windows=(3,), cities=("SF",), horizon=4, train_days=2,
...                         test_days=1, epochs=1, hidden=4, progress=False)
>>> table.shape, table.index.name, table.columns.name
((1, 1), 'window', 'city')
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from numbers import Real

import numpy as np
import pandas as pd

from controllers.neural.dynamics import (DynamicsModel, WindowDataset, make_states,
                                        resolve_device, train)
from controllers.neural.quality import deviation_percent, int_at_least, open_loop
from controllers.neural.seeding import seeded

from .calibration import ReplayController, random_safe_actions
from .rollout import rollout
from .scenario import Scenario

__all__ = ["deviation_table"]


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
    scenario = Scenario(city=city, start_day=start_day, days=days, seed=seed,
                        plant_options=plant_options)
    if policy == "random":
        n = int(round(days * 86400.0 / spec.control_interval))
        controller = ReplayController(random_safe_actions(spec, n, np.random.default_rng(seed)))
    else:
        controller = policy
    return rollout(plant, controller, scenario).trajectory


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
    windows = [int_at_least(w, "every window", 1) for w in windows]
    if not windows or len(set(windows)) != len(windows):
        raise ValueError(f"windows must be non-empty and distinct, got {windows!r}")
    if isinstance(cities, str):
        cities = (cities,)
    cities = list(cities)
    if not cities or len(set(cities)) != len(cities):
        raise ValueError(f"cities must be non-empty and distinct, got {cities!r}")
    H = int_at_least(horizon, "horizon", 1)
    epochs = int_at_least(epochs, "epochs", 0)
    hidden = int_at_least(hidden, "hidden", 1)
    batch = int_at_least(batch, "batch", 1)
    if isinstance(lr, bool) or not isinstance(lr, Real) or not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a positive number, got {lr!r}")
    stride = int_at_least(stride, "stride", 1)
    seed = int_at_least(seed, "seed", 0)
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
        train_days = int_at_least(train_days, "train_days", 1)
        test_days = int_at_least(test_days, "test_days", 1)
        train_start = int_at_least(train_start, "train_start", 0)
        test_start = (train_start + train_days if test_start is None
                      else int_at_least(test_start, "test_start", 0))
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
                with seeded(seed, resolve_device(device)):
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
