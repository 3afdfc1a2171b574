"""The paper's experiments on any plant, at three sizes: the code behind
``benchmarks/reproduce_paper.py`` and ``notebooks/03_paper_reproduction.ipynb``.

Zhang et al. (BuildSys '19) learn the data center's dynamics from 65 days of the default
controller, then run their model-based controller for a year and read its daily average power
and temperature violation rate (TVR) against the baselines; they also report the model's
H-step deviation, a study of M (epochs), H (horizon) and T (retrain period), and reward
against environment steps for their method and PPO. Each of those is one function here:

- :func:`main_comparison`: every controller on the same scenarios of every city, the
  learners with a learning phase (``Scenario.train_days``) before the scored window;
- :func:`deviation_table`: the H-step deviation table
  (:func:`toolkit.model_quality.deviation_table` at this size);
- :func:`hyperparameter_study`: ``mbrl`` with one of M, H, T changed at a time;
- :func:`learning_curves` and :func:`sample_efficiency`: reward against environment steps
  for ``mbrl`` and ``ppo``, and how many fewer steps ``mbrl`` needs to reach PPO's final
  reward.

Sizes (:data:`SIZES`): ``"quick"`` runs in about a minute (tests, the notebook's default),
``"medium"`` shortens the scored period to four weeks and PPO's training to 15 iterations
(hours on a laptop), ``"full"`` is the paper's (65 days, then a year; PPO 100 iterations of
7008 steps).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .compare import compare
from .scenario import Scenario

__all__ = ["ReproductionSize", "SIZES", "get_size", "paper_controllers", "main_comparison",
           "add_saving",
           "deviation_table", "hyperparameter_study", "learning_curves", "sample_efficiency",
           "CLASSICAL"]

#: Classical controllers put beside the learners (the oracle only where a size asks for it).
CLASSICAL = ("rule-based", "pid", "lqr+kalman", "linear-mpc")


@dataclass(frozen=True)
class ReproductionSize:
    """How big every experiment is.

    Attributes
    ----------
    name : str
    cities : tuple of str
        Bundled cities (:data:`plants.weather.CITIES`).
    init_days : int
        Days of the default controller's data before the first training (paper: 65); also
        the learning phase of every scored scenario.
    days : int
        Scored days after the learning phase (paper: a year).
    mbrl : dict
        Options of ``mbrl`` and ``mbrl-dagger`` (K, W, H, hidden, M, T...).
    ppo_timesteps : int
        PPO's training steps (paper: 100 iterations of 7008).
    ppo : dict
        Other PPO options (``n_steps`` is the iteration length).
    oracle : bool
        Whether the nonlinear-MPC oracle joins the main comparison (33 ms per decision).
    deviation : dict
        Arguments of :func:`toolkit.model_quality.deviation_table`.
    study : dict
        Values of each studied option: ``{"epochs": (...), "horizon": (...),
        "retrain_every_days": (...)}``.
    study_days : int
        Scored days of each study run.
    """

    name: str
    cities: tuple
    init_days: int
    days: int
    mbrl: dict
    ppo_timesteps: int
    ppo: dict = field(default_factory=dict)
    oracle: bool = False
    deviation: dict = field(default_factory=dict)
    study: dict = field(default_factory=dict)
    study_days: int = 7


_CITIES = ("SF", "Golden", "Chicago", "Sterling")
# threads=1: the rollouts of a comparison may run side by side in worker processes
_PAPER_MBRL = dict(epochs=30, window=20, horizon=5, candidates=8192, hidden=32,
                   retrain_every_days=7, dataset_days=120, threads=1)

#: The three sizes. ``full`` is the paper's; ``medium`` keeps the paper's model and planner
#: and shortens the scored period and PPO's training; ``quick`` shrinks everything.
SIZES = {
    "quick": ReproductionSize(
        name="quick", cities=("SF",), init_days=3, days=2,
        mbrl=dict(epochs=2, window=5, horizon=3, candidates=128, hidden=8,
                  retrain_every_days=1, dataset_days=4, threads=1),
        ppo_timesteps=2 * 96, ppo=dict(n_steps=96, batch_size=32, n_epochs=1),
        deviation=dict(windows=(3, 5), cities=("SF",), horizon=8, train_days=2, test_days=1,
                       epochs=2, hidden=8),
        study={"epochs": (1, 2), "horizon": (2, 3), "retrain_every_days": (1, 2)},
        study_days=1),
    "medium": ReproductionSize(
        name="medium", cities=_CITIES, init_days=65, days=28, mbrl=dict(_PAPER_MBRL),
        ppo_timesteps=7008 * 15, ppo=dict(n_steps=7008),
        deviation=dict(windows=(5, 10, 15, 20), cities=_CITIES, horizon=96, train_days=65,
                       test_days=14, epochs=30),
        study={"epochs": (30, 60, 90, 120), "horizon": (5, 10, 15, 20),
               "retrain_every_days": (3, 7, 10, 14)},
        study_days=7),
    "full": ReproductionSize(
        name="full", cities=_CITIES, init_days=65, days=365, mbrl=dict(_PAPER_MBRL),
        ppo_timesteps=7008 * 100, ppo=dict(n_steps=7008), oracle=True,
        deviation=dict(windows=(5, 10, 15, 20), cities=_CITIES, horizon=96, train_days=65,
                       test_days=30, epochs=30),
        study={"epochs": (30, 60, 90, 120), "horizon": (5, 10, 15, 20),
               "retrain_every_days": (3, 7, 10, 14)},
        study_days=28),
}


def get_size(size) -> ReproductionSize:
    """A :class:`ReproductionSize` from its name (``"quick"``, ``"medium"``, ``"full"``) or
    itself."""
    if isinstance(size, ReproductionSize):
        return size
    if size not in SIZES:
        raise ValueError(f"unknown reproduction size {size!r}; choose one of {list(SIZES)}")
    return SIZES[size]


def _scenario(size: ReproductionSize, city: str, days: int | None = None) -> Scenario:
    days = size.days if days is None else days
    # 65 learning days plus a scored year runs past one typical year: repeat it.
    repeat = size.init_days + days > 365
    return Scenario(city=city, days=days, train_days=size.init_days,
                    plant_options={"repeat_weather": True} if repeat else {})


def paper_controllers(size="quick", learners=("mbrl", "mbrl-dagger", "ppo"),
                      classical=CLASSICAL, seed: int = 0, **mbrl_options) -> dict:
    """``{label: (name, options)}`` of the paper's comparison at ``size``.

    Parameters
    ----------
    size : str or ReproductionSize
    learners : sequence of str
        Any of ``"mbrl"``, ``"mbrl-dagger"``, ``"ppo"``.
    classical : sequence of str
        Registered classical controllers (``nonlinear-mpc`` is added when the size asks for
        the oracle).
    seed : int
        PPO's training seed.
    **mbrl_options
        Overrides of the ``mbrl`` / ``mbrl-dagger`` options (for studies).
    """
    size = get_size(size)
    unknown = sorted(set(learners) - {"mbrl", "mbrl-dagger", "ppo"})
    if unknown:
        raise ValueError(f"unknown learner(s) {unknown}; choose from mbrl, mbrl-dagger, ppo")
    out = {name: (name, {}) for name in classical}
    if size.oracle and "nonlinear-mpc" not in out:
        out["nonlinear-mpc"] = ("nonlinear-mpc", {})
    learner_options = dict(size.mbrl, init_steps=size.init_days * 96, **mbrl_options)
    for name in learners:
        if name == "ppo":
            out[name] = (name, dict(size.ppo, train_timesteps=size.ppo_timesteps, seed=seed,
                                    train_days=min(365, max(1, size.init_days + size.days))))
        else:
            out[name] = (name, dict(learner_options))
    return out


def main_comparison(size="quick", cities=None, controllers=None, executor=None,
                    progress: bool = True):
    """Every controller on every city's scenario, scored on the days after learning.

    Parameters
    ----------
    size : str or ReproductionSize
    cities : sequence of str, optional
        Default: the size's cities.
    controllers : mapping, optional
        Default :func:`paper_controllers` at ``size``.
    executor : concurrent.futures.Executor, optional
        Passed to :func:`toolkit.compare`.
    progress : bool

    Returns
    -------
    Results
        ``Results.table`` gains ``saving_vs_rule_based_pct`` (daily average power below
        ``rule-based`` in the same scenario, %) when ``rule-based`` is in the comparison.
    """
    size = get_size(size)
    cities = size.cities if cities is None else tuple(cities)
    ctrls = paper_controllers(size) if controllers is None else controllers
    if controllers is None:     # one PPO object: the copies compare makes of it share a training
        import controllers as controller_registry
        ctrls["ppo"] = controller_registry.make(*ctrls["ppo"])
    results = compare("datacenter", ctrls, [_scenario(size, c) for c in cities],
                      executor=executor, progress=progress)
    if "rule-based" in set(results.table["controller"]):
        add_saving(results.table)
    return results


def add_saving(table: pd.DataFrame, reference: str = "rule-based") -> pd.DataFrame:
    """Add ``saving_vs_<reference>_pct``: daily average power below ``reference``'s in the
    same plant and scenario, % (in place; returns ``table``).

    Raises
    ------
    ValueError
        If ``reference`` is not among the table's controllers.
    """
    rows = table[table["controller"] == reference]
    if rows.empty:
        raise ValueError(f"no {reference!r} rows in the table to compare with")
    keys = ["plant", "scenario"] if "plant" in table else ["scenario"]
    ref = table[keys].merge(rows[keys + ["daily_avg_power_kw"]], on=keys, how="left")
    column = f"saving_vs_{reference.replace('-', '_')}_pct"
    table[column] = 100.0 * (1.0 - table["daily_avg_power_kw"].to_numpy()
                             / ref["daily_avg_power_kw"].to_numpy())
    return table


def deviation_table(size="quick", plant: str = "datacenter", progress: bool = True,
                    **overrides) -> pd.DataFrame:
    """The paper's H-step deviation table (% per window length and city) at ``size``."""
    from .model_quality import deviation_table as table
    args = dict(get_size(size).deviation, **overrides)
    return table(plant, progress=progress, **args)


def hyperparameter_study(size="quick", city: str = "SF", parameters=None, executor=None,
                         progress: bool = True) -> pd.DataFrame:
    """``mbrl`` with one option changed at a time (the paper's study of M, H and T).

    Parameters
    ----------
    size : str or ReproductionSize
    city : str
    parameters : mapping, optional
        ``{option: values}``; default the size's ``study`` (``epochs``, ``horizon``,
        ``retrain_every_days``).
    executor : concurrent.futures.Executor, optional
    progress : bool

    Returns
    -------
    pandas.DataFrame
        One row per run: ``parameter``, ``value``, ``daily_avg_power_kw``, ``tvr``,
        ``mean_reward``, ``decision_ms_mean``, ``wall_s``.
    """
    size = get_size(size)
    parameters = size.study if parameters is None else dict(parameters)
    ctrls = {}
    for option, values in parameters.items():
        for value in values:
            if option == "horizon" and value > size.mbrl["window"]:
                raise ValueError(f"study value horizon={value} exceeds the window "
                                 f"({size.mbrl['window']})")
            ctrls[f"{option}={value}"] = ("mbrl", dict(size.mbrl, init_steps=size.init_days * 96,
                                                       **{option: value}))
    results = compare("datacenter", ctrls, [_scenario(size, city, size.study_days)],
                      executor=executor, progress=progress)
    table = results.table.copy()
    split = table["controller"].str.split("=", n=1, expand=True)
    table["parameter"], table["value"] = split[0], pd.to_numeric(split[1])
    return table[["parameter", "value", "daily_avg_power_kw", "tvr", "mean_reward",
                  "decision_ms_mean", "wall_s"]].reset_index(drop=True)


def learning_curves(size="quick", city: str = "SF", progress: bool = True) -> pd.DataFrame:
    """Reward per step against environment steps consumed, for ``mbrl`` and ``ppo``.

    ``mbrl``: the mean reward of each simulated day of one rollout (65 days of the default
    controller, then the planner), at the environment steps consumed by the end of that day.
    ``ppo``: the mean reward of every training iteration (stable-baselines3 rollouts of the
    stochastic policy) at the steps consumed by then.

    Returns
    -------
    pandas.DataFrame
        Columns ``controller``, ``env_steps``, ``reward`` (mean per step) and ``phase``
        (``"default"`` for mbrl's days of the default controller, else ``"learner"``).
    """
    import controllers
    from .rollout import rollout
    size = get_size(size)
    ctrls = paper_controllers(size, learners=("mbrl", "ppo"), classical=())
    rows = []
    name, options = ctrls["mbrl"]
    mbrl = controllers.make(name, **options)
    result = rollout("datacenter", mbrl, _scenario(size, city))
    traj = result.trajectory
    day = traj["step"].to_numpy() // 96
    daily = traj.groupby(day)["reward"].mean()
    init_days = size.init_days
    rows += [("mbrl", int((d + 1) * 96), float(r), "default" if d < init_days else "learner")
             for d, r in daily.items()]
    name, options = ctrls["ppo"]
    ppo = controllers.make(name, **options)
    ppo.train("datacenter", city=city)
    rows += [("ppo", int(steps), float(r), "learner") for steps, r in ppo.learning_curve]
    return pd.DataFrame(rows, columns=["controller", "env_steps", "reward", "phase"])


def sample_efficiency(curves: pd.DataFrame, smooth: int = 3) -> dict:
    """How many environment steps each learner needs to reach PPO's final reward.

    PPO's final reward is the mean of its last ``smooth`` points. Each curve is smoothed by
    a trailing mean of ``smooth`` points; a learner *reaches* the target at its first point at
    or above it among the points where it acted itself (``phase == "learner"``: mbrl's days of
    the default controller count as steps consumed, never as reaching the target).

    Returns
    -------
    dict
        ``target`` (reward per step), ``ppo_steps`` and ``mbrl_steps`` (None when never
        reached) and ``ratio`` = ``ppo_steps / mbrl_steps`` (None when undefined).
    """
    if smooth < 1:
        raise ValueError(f"smooth must be >= 1, got {smooth!r}")
    missing = {"mbrl", "ppo"} - set(curves["controller"])
    if missing:
        raise ValueError(f"curves lack {sorted(missing)}")
    out = {}
    ppo = curves[curves["controller"] == "ppo"].sort_values("env_steps")
    target = float(ppo["reward"].tail(smooth).mean())
    out["target"] = target
    for name in ("ppo", "mbrl"):
        c = curves[curves["controller"] == name].sort_values("env_steps")
        smoothed = c["reward"].rolling(smooth, min_periods=1).mean().to_numpy()
        own = (c["phase"] == "learner").to_numpy() if "phase" in c else np.ones(len(c), bool)
        hit = np.nonzero((smoothed >= target - 1e-12) & own)[0]
        out[f"{name}_steps"] = int(c["env_steps"].to_numpy()[hit[0]]) if len(hit) else None
    ok = out["ppo_steps"] and out["mbrl_steps"]
    out["ratio"] = out["ppo_steps"] / out["mbrl_steps"] if ok else None
    return out
