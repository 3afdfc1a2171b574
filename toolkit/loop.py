"""The bare control loop, one step at a time: ``act`` (timed) → safety layer → ``env.step`` →
``observe``.

:func:`steps` is the loop that :func:`toolkit.rollout` runs and records; it is public so that
a test or a study that needs to look at each step (drive a controller from a given state,
check every action, stop early) does not write a loop of its own that differs from the one
that scores controllers. It yields a :class:`Step` after each plant step.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from controllers.base import BaseController
from plants.spec import PlantSpec, Transition

from plants.actions import SafeActions, SafetyResult, UnsafeActionError

__all__ = ["steps", "Step", "RolloutError"]


class RolloutError(RuntimeError):
    """A rollout stopped: the message names the controller, the scenario and the step."""


@dataclass
class Step:
    """One step of the loop.

    Attributes
    ----------
    k : int
        Step index from the start of the loop.
    obs, info :
        What the controller acted on.
    requested : numpy.ndarray
        The action the controller asked for (NaN included, as it asked).
    safe : SafetyResult
        What the safety layer made of it; ``safe.action`` went to the plant.
    reward : float
    next_obs : numpy.ndarray
        The plant's observation after the step (interval averages over it).
    next_info : dict
    terminated, truncated : bool
    decision_ms : float
        Wall time of ``act``, ms (0 where the building controlled itself).
    observe_ns : int
        Wall time of ``observe``, ns (0 for a controller that does not learn).
    """

    k: int
    obs: np.ndarray
    info: dict
    requested: np.ndarray
    safe: SafetyResult
    reward: float
    next_obs: np.ndarray
    next_info: dict
    terminated: bool
    truncated: bool
    decision_ms: float
    observe_ns: int


def _non_finite(spec: PlantSpec, obs: np.ndarray, reward: float) -> str:
    """What is not finite in a plant's answer, for an error message."""
    bad = [nm for nm, v in zip(spec.observation_names, obs) if not math.isfinite(v)]
    if bad:
        return f"a non-finite observation of {bad}"
    return f"a non-finite reward ({reward!r})"


def steps(env, controller, obs, info, n_steps: int | None = None, *,
          previous=None, observe: bool = True, building_control: bool = False,
          where: str = "") -> Iterator[Step]:
    """Run ``controller`` on ``env`` from ``(obs, info)``, yielding each :class:`Step`.

    Parameters
    ----------
    env : PlantEnv or plants.actions.SafeActions
        A plant already reset (its spec is ``env.plant_spec``); every action reaches it
        through the safety layer (:class:`~plants.actions.SafeActions`, wrapped here if it
        is not already).
    controller : Controller
        Already reset on that spec.
    obs, info :
        The plant's current observation and info (from ``reset`` or the last step).
    n_steps : int, optional
        Steps to run at most; default ``env.n_steps``. The loop also ends after a step that
        terminates or truncates the episode.
    previous : array_like, optional
        The action applied in the step before, for the rate limits; default the wrapper's
        (the plant's nominal action for a fresh wrapper, as after a reset).
    observe : bool
        Call ``controller.observe`` after each step (skipped for a controller that keeps the
        base class's no-op ``observe``).
    building_control : bool
        Let a plant with a built-in control run itself (``env.step_building_control``): no
        decision, no safety layer, nothing actuated.
    where : str
        How errors name the run, e.g. ``"controller 'pid' on scenario 'SF d0+7 s0'"``.

    Yields
    ------
    Step

    Raises
    ------
    RolloutError
        When the controller raises or returns an unusable action, or the plant fails or
        returns a non-finite observation or reward (which would corrupt every KPI).
    """
    spec: PlantSpec = env.plant_spec
    where = where or f"controller {getattr(controller, 'name', type(controller).__name__)!r}"
    safe_env = env if isinstance(env, SafeActions) else SafeActions(env)
    if previous is not None:
        safe_env.previous = np.array(previous, dtype=float)
    forecast_steps = int(getattr(controller, "forecast_steps", 0) or 0)
    # Controllers that keep the base class's no-op observe() skip building Transitions.
    observes = observe and getattr(type(controller), "observe", None) is not \
        BaseController.observe
    plant = safe_env.unwrapped
    for k in range(plant.n_steps if n_steps is None else n_steps):
        if forecast_steps:
            info["forecast"] = plant.forecast(forecast_steps)
        if building_control:
            decision_ms = 0.0
            try:
                next_obs, reward, terminated, truncated, next_info = \
                    safe_env.step_building_control()
            except Exception as exc:
                raise RolloutError(f"{where}: plant {spec.name!r} failed at step {k}: "
                                   f"{type(exc).__name__}: {exc}") from exc
            requested = safe_env.last.action
        else:
            t0 = time.perf_counter_ns()
            try:
                requested = controller.act(obs, info)
            except Exception as exc:
                raise RolloutError(f"{where}: act() raised at step {k}: "
                                   f"{type(exc).__name__}: {exc}") from exc
            decision_ms = (time.perf_counter_ns() - t0) * 1e-6
            try:
                next_obs, reward, terminated, truncated, next_info = safe_env.step(requested)
            except UnsafeActionError as exc:
                raise RolloutError(f"{where}: unusable action at step {k}: {exc}") from exc
            except Exception as exc:
                raise RolloutError(f"{where}: plant {spec.name!r} failed at step {k}: "
                                   f"{type(exc).__name__}: {exc}") from exc
        safe: SafetyResult = safe_env.last
        next_obs = np.asarray(next_obs, dtype=float)
        if not (math.isfinite(next_obs.sum()) and math.isfinite(reward)):
            raise RolloutError(f"{where}: plant {spec.name!r} returned "
                            f"{_non_finite(spec, next_obs, reward)} at step {k}; the "
                            "rollout stops so that no KPI is computed from it")
        observe_ns = 0
        if observes:
            t0 = time.perf_counter_ns()
            try:
                controller.observe(Transition(obs, safe.action, reward, next_obs, terminated,
                                              truncated, next_info))
            except Exception as exc:
                raise RolloutError(f"{where}: observe() raised at step {k}: "
                                f"{type(exc).__name__}: {exc}") from exc
            observe_ns = time.perf_counter_ns() - t0
        yield Step(k, obs, info, requested, safe, reward, next_obs, next_info, terminated,
                   truncated, decision_ms, observe_ns)
        previous, obs, info = safe.action, next_obs, next_info
        if terminated or truncated:
            return
