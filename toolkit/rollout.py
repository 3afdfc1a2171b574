"""The one loop that runs a controller on a plant.

:func:`rollout` resets both, then every step: ``act`` (timed) → safety layer → ``env.step`` →
``observe``. It records every step in a DataFrame; KPIs are computed from that afterwards, so
every controller is scored by the same code.

A rollout that runs longer than :data:`PROGRESS_LOG_S` logs its progress (step, share done,
elapsed and remaining wall time) on the ``toolkit.rollout`` logger at INFO level, so a long
rollout on a worker process shows in that worker's log.
"""
from __future__ import annotations

import inspect
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

import controllers as controller_registry
import plants
from controllers.base import BaseController
from plants.spec import PlantSpec, Transition

from .safety import SafetyLayer, SafetyResult
from .scenario import Scenario

__all__ = ["rollout", "RolloutResult", "RolloutError", "build_plant", "PROGRESS_LOG_S"]

logger = logging.getLogger(__name__)

#: Wall time between two progress lines of one rollout in the log, s.
PROGRESS_LOG_S = 30.0


class RolloutError(RuntimeError):
    """A rollout stopped: the message names the controller, the scenario and the step."""


@dataclass
class RolloutResult:
    """What one rollout produced.

    Attributes
    ----------
    trajectory : pandas.DataFrame
        One row per step (see :func:`rollout`).
    spec : PlantSpec
        The plant's spec.
    controller : str
        Controller label.
    scenario : str
        Scenario label.
    train_env_steps : int
        Steps the controller learned from, as it reported them.
    wall_s : float
        Wall time of the whole rollout, s.
    """

    trajectory: pd.DataFrame
    spec: PlantSpec
    controller: str
    scenario: str
    train_env_steps: int = 0
    wall_s: float = 0.0
    meta: dict = field(default_factory=dict)


def build_plant(plant, scenario: Scenario):
    """Build a fresh plant for ``scenario``.

    Parameters
    ----------
    plant : str or callable
        A registry name (:func:`plants.names`), or a factory. A factory that takes keyword
        arguments is called with the scenario's plant options (``city``/``weather``, ``days``,
        ``start_day`` and ``plant_options``); a zero-argument factory is called as it is.
    """
    if isinstance(plant, str):
        return plants.make(plant, **scenario.plant_kwargs())
    if callable(plant):
        try:
            takes_args = bool(inspect.signature(plant).parameters)
        except (TypeError, ValueError):
            takes_args = True
        return plant(**scenario.plant_kwargs()) if takes_args else plant()
    raise TypeError(f"plant must be a registry name or a factory, got {plant!r}")


def _non_finite(spec: PlantSpec, obs: np.ndarray, reward: float) -> str:
    """What is not finite in a plant's answer, for an error message."""
    bad = [nm for nm, v in zip(spec.observation_names, obs) if not math.isfinite(v)]
    if bad:
        return f"a non-finite observation of {bad}"
    return f"a non-finite reward ({reward!r})"


def rollout(plant, controller, scenario: Scenario | None = None, *,
            progress: Callable[[int], Any] | None = None, label: str | None = None
            ) -> RolloutResult:
    """Run ``controller`` on a fresh ``plant`` for one scenario.

    Parameters
    ----------
    plant : str or callable
        Plant name or factory (see :func:`build_plant`).
    controller : Controller or str
        Any object following :class:`controllers.Controller` (used as it is, so a learner
        keeps what it learned), or a registry name.
    scenario : Scenario, optional
        Default ``Scenario()`` (the plant's default weather, 7 days, seed 0).
    progress : callable, optional
        Called with a number of finished steps now and then (for progress bars).
    label : str, optional
        Controller label in the result; default ``controller.name``.

    Returns
    -------
    RolloutResult
        ``trajectory`` columns: ``step``, ``time_s``, one column per observation (interval
        averages over the step), per applied action, per requested action (``<name>_req``),
        per disturbance (``d_<name>``), ``reward``, ``intervened``, ``decision_ms`` and
        ``phase`` (``"train"`` during the scenario's learning days, then ``"score"``).

    Raises
    ------
    RolloutError
        When the controller raises or returns an unusable action, or the plant fails or
        returns a non-finite observation or reward (which would corrupt every KPI); the
        message names the controller, scenario and step.
    """
    scenario = scenario or Scenario()
    if isinstance(controller, str):
        controller = controller_registry.make(controller)
    name = label or getattr(controller, "name", type(controller).__name__)
    where = f"controller {name!r} on scenario {scenario.name!r}"
    start_wall = time.perf_counter()
    env = build_plant(plant, scenario)
    spec: PlantSpec = env.plant_spec
    # A plant's model goes to controllers that need it or can use it, where the plant has one.
    wants_model = getattr(controller, "needs_model", True) or getattr(controller, "uses_model",
                                                                      False)
    model = env.model() if wants_model and getattr(env, "has_model", False) else None
    obs, info = env.reset(seed=scenario.seed)
    try:
        controller.reset(spec, model, scenario.seed)
    except Exception as exc:
        env.close()
        raise RolloutError(f"{where}: reset() raised: {type(exc).__name__}: {exc}") from exc
    safety = SafetyLayer(spec)
    forecast_steps = int(getattr(controller, "forecast_steps", 0) or 0)
    n = env.n_steps
    nd = info["disturbance"].shape[0]
    obs_log = np.empty((n, spec.n_obs))
    act_log = np.empty((n, spec.n_act))
    req_log = np.empty((n, spec.n_act))
    dist_log = np.empty((n, nd))
    reward_log = np.empty(n)
    intervened_log = np.zeros(n, dtype=bool)
    decision_ms = np.empty(n)
    applied_log = np.empty((n, spec.n_act))
    previous = np.array(spec.nominal_action, dtype=float)
    # A controller that defers to the building (rule-based) lets a plant with a built-in
    # control run itself; on other plants it acts like any controller.
    building_control = bool(getattr(controller, "defers_to_building", False)
                            and getattr(env, "has_building_control", False))
    # Controllers that keep the base class's no-op observe() skip building Transitions.
    observes = getattr(type(controller), "observe", None) is not BaseController.observe
    log_every = PROGRESS_LOG_S
    next_log = time.perf_counter() + log_every
    k = 0
    try:
        for k in range(n):
            if forecast_steps:
                info["forecast"] = env.forecast(forecast_steps)
            if building_control:
                # The building runs itself: no decision, no safety layer, nothing actuated.
                decision_ms[k] = 0.0
                try:
                    next_obs, reward, terminated, truncated, next_info = \
                        env.step_building_control()
                except Exception as exc:
                    raise RolloutError(f"{where}: plant {spec.name!r} failed at step {k}: "
                                       f"{type(exc).__name__}: {exc}") from exc
                requested = np.asarray(next_info["applied_action"], dtype=float)
                untouched = np.zeros(spec.n_act, dtype=bool)
                safe = SafetyResult(requested, False, untouched, untouched, untouched)
            else:
                t0 = time.perf_counter_ns()
                try:
                    requested = controller.act(obs, info)
                except Exception as exc:
                    raise RolloutError(f"{where}: act() raised at step {k}: "
                                       f"{type(exc).__name__}: {exc}") from exc
                decision_ms[k] = (time.perf_counter_ns() - t0) * 1e-6
                try:
                    safe = safety.apply(requested, previous)
                except (TypeError, ValueError) as exc:
                    raise RolloutError(f"{where}: unusable action at step {k}: {exc}") from exc
                try:
                    next_obs, reward, terminated, truncated, next_info = env.step(safe.action)
                except Exception as exc:
                    raise RolloutError(f"{where}: plant {spec.name!r} failed at step {k}: "
                                       f"{type(exc).__name__}: {exc}") from exc
            applied_log[k] = next_info.get("applied_action", safe.action)
            next_obs = np.asarray(next_obs, dtype=float)
            if not (math.isfinite(next_obs.sum()) and math.isfinite(reward)):
                raise RolloutError(f"{where}: plant {spec.name!r} returned "
                                   f"{_non_finite(spec, next_obs, reward)} at step {k}; the "
                                   "rollout stops so that no KPI is computed from it")
            if observes:
                try:
                    controller.observe(Transition(obs, safe.action, reward, next_obs, terminated,
                                                  truncated, next_info))
                except Exception as exc:
                    raise RolloutError(f"{where}: observe() raised at step {k}: "
                                       f"{type(exc).__name__}: {exc}") from exc
            obs_log[k] = next_obs
            act_log[k] = safe.action
            req_log[k] = requested          # as asked, NaN included (shape already checked)
            dist_log[k] = info["disturbance"]
            reward_log[k] = reward
            intervened_log[k] = safe.intervened
            previous, obs, info = safe.action, next_obs, next_info
            if (k + 1) % 96 == 0:
                if progress is not None:
                    progress(96)
                now = time.perf_counter()
                if now >= next_log:
                    next_log = now + log_every
                    elapsed = now - start_wall
                    logger.info("%s: step %d/%d (%.0f %%), %.0f s elapsed, about %.0f s left",
                                where, k + 1, n, 100.0 * (k + 1) / n, elapsed,
                                elapsed * (n - k - 1) / (k + 1))
            if terminated or truncated:
                break
    except BaseException:
        env.close()     # a simulator process or thread must not outlive its rollout
        raise
    used = k + 1
    if progress is not None and used % 96:
        progress(used % 96)
    env.close()
    wall = time.perf_counter() - start_wall
    if wall >= log_every:
        logger.info("%s: finished %d steps in %.0f s", where, used, wall)
    dt = spec.control_interval
    steps = np.arange(used)
    columns = {"step": steps, "time_s": env.start_day * 86400.0 + steps * dt}
    columns.update({nm: obs_log[:used, i] for i, nm in enumerate(spec.observation_names)})
    columns.update({nm: act_log[:used, i] for i, nm in enumerate(spec.action_names)})
    columns.update({f"{nm}_req": req_log[:used, i] for i, nm in enumerate(spec.action_names)})
    columns.update({f"{nm}_applied": applied_log[:used, i]
                    for i, nm in enumerate(spec.action_names)})
    dnames = env.disturbance_names
    columns.update({f"d_{nm}": dist_log[:used, i] for i, nm in enumerate(dnames)})
    columns.update(reward=reward_log[:used], intervened=intervened_log[:used],
                   decision_ms=decision_ms[:used])
    train_steps = int(round(scenario.train_days * 86400.0 / dt))
    columns["phase"] = np.where(steps < train_steps, "train", "score")
    traj = pd.DataFrame(columns)
    return RolloutResult(trajectory=traj, spec=spec, controller=name, scenario=scenario.name,
                         train_env_steps=int(getattr(controller, "train_env_steps", 0) or 0),
                         wall_s=time.perf_counter() - start_wall)
