"""A rollout: a fresh plant, the controller reset on it, the loop, the recorded trajectory.

:func:`rollout` builds the plant for a scenario, resets both, runs the loop of
:func:`toolkit.loop.steps` (``act`` (timed) → safety layer → ``env.step`` → ``observe``) and
records every step (:class:`toolkit.trajectory.TrajectoryRecorder`); KPIs are computed from
that record afterwards, so every controller is scored by the same code.

``observe`` is timed too (:attr:`RolloutResult.learn_s`): a learner trains and retrains there,
so its decision time (``decision_ms``, ``act`` only) and its learning time stay apart. The
learning time is a total, not a column, so trajectories stay reproducible apart from
``decision_ms``.

A controller that falls back now and then (the linear MPC plays its slack solution when the
comfort band cannot be held, or its last plan when the solver fails) may count those steps in
a ``fallback_counts`` attribute, ``{kind: steps}``, kept from its ``reset`` on; the rollout
reads it at the end of the learning period and at the end, and reports the scored period's
counts (:attr:`RolloutResult.fallback_counts`), which :func:`toolkit.compare` puts in the
KPI table as ``fallback_<kind>_steps``. Such expected conditions are counted there (and
logged once by the controller) rather than warned about on every run.

A rollout that runs longer than :data:`PROGRESS_LOG_S` logs its progress (step, share done,
elapsed and remaining wall time) on the ``toolkit.rollout`` logger at INFO level, so a long
rollout on a worker process shows in that worker's log. The time left is estimated from the
recent pace (:class:`TimeLeft`), so a slow planning phase after fast exploration does not look
fast.
"""
from __future__ import annotations

import inspect
import logging
import numbers
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import pandas as pd

import controllers as controller_registry
import plants
from controllers.base import set_plant_maker
from plants.spec import PlantSpec

from .loop import RolloutError, steps
from .scenario import Scenario
from .allocator import memory_kept
from .threads import ROLLOUT_BLAS_THREADS, blas_threads, torch_threads
from .trajectory import TrajectoryRecorder

__all__ = ["rollout", "RolloutResult", "RolloutError", "build_plant", "PROGRESS_LOG_S",
           "TimeLeft"]

logger = logging.getLogger(__name__)

#: Wall time between two progress lines of one rollout in the log, s.
PROGRESS_LOG_S = 30.0

# A controller that trains on a plant of its own (ppo) and is given a registry name gets the
# plant through the toolkit, which sits on both layers: controllers do not import plants
# (tests/test_layers.py).
set_plant_maker(plants.make)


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
    learn_s : float
        Wall time spent in the controller's ``observe`` (training and retraining), learning
        and scored periods together, s.
    fallback_counts : dict or None
        ``{kind: steps}``: scored steps in which the controller fell back, by kind, as its
        ``fallback_counts`` attribute counted them (learning steps left out); None for a
        controller without that attribute.
    """

    trajectory: pd.DataFrame
    spec: PlantSpec
    controller: str
    scenario: str
    train_env_steps: int = 0
    wall_s: float = 0.0
    meta: dict = field(default_factory=dict)
    learn_s: float = 0.0
    fallback_counts: dict | None = None


class TimeLeft:
    """Remaining wall time of a rollout from the recent pace of each phase.

    A learner is fast while it explores and slow once it plans, so the average pace since the
    start underestimates what is left. The pace here is that of the last ``window`` steps
    (one day) of the current phase; the scored phase's steps are estimated at the learning
    phase's recent pace until the scored phase has a pace of its own.

    Parameters
    ----------
    n_steps : int
        Steps of the rollout.
    train_steps : int
        Steps of the learning (``"train"``) phase at its start.
    window : int
        Steps over which the pace is measured (a day's).
    """

    def __init__(self, n_steps: int, train_steps: int, window: int):
        self.n_steps, self.train_steps = int(n_steps), int(train_steps)
        self.window = max(int(window), 1)
        self._marks: list[tuple[int, float]] = []       # (steps done, wall s) of the phase
        self._phase_train = None

    def mark(self, steps_done: int, now: float) -> None:
        """Record that ``steps_done`` steps were finished at wall time ``now`` (s)."""
        in_train = steps_done <= self.train_steps
        if in_train != self._phase_train:       # a new phase: its pace starts afresh
            self._marks = [self._marks[-1]] if self._marks and not in_train else []
            self._phase_train = in_train
        self._marks.append((int(steps_done), float(now)))
        while len(self._marks) > 2 and self._marks[-1][0] - self._marks[1][0] >= self.window:
            self._marks.pop(0)

    def seconds_left(self) -> float:
        """Estimated wall time to finish, s (NaN before two marks)."""
        if len(self._marks) < 2:
            return float("nan")
        (k0, t0), (k1, t1) = self._marks[0], self._marks[-1]
        pace = (t1 - t0) / max(k1 - k0, 1)
        return pace * (self.n_steps - k1)


def _fallback_counts(controller, where: str) -> dict | None:
    """A copy of ``controller.fallback_counts`` (``{kind: steps}``), checked; None without one.

    Raises
    ------
    RolloutError
        When the attribute is not a mapping of names (str) to counts (non-negative integers).
    """
    counts = getattr(controller, "fallback_counts", None)
    if counts is None:
        return None
    if not isinstance(counts, Mapping) or not all(
            isinstance(kind, str) and kind and isinstance(n, numbers.Integral)
            and not isinstance(n, bool) and n >= 0 for kind, n in counts.items()):
        raise RolloutError(f"{where}: fallback_counts must map fallback kinds (str) to counts "
                           f"of steps (non-negative int), got {counts!r}")
    return {kind: int(n) for kind, n in counts.items()}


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
        Its ``trajectory`` has the columns described in :mod:`toolkit.trajectory`.

    Raises
    ------
    RolloutError
        When the controller raises or returns an unusable action, or the plant fails or
        returns a non-finite observation or reward (which would corrupt every KPI); the
        message names the controller, scenario and step.
    """
    # Small linear algebra on one BLAS thread, from the controller's design (reset) on; on a
    # worker set to return freed memory at once (dask's), freed memory kept for reuse.
    with blas_threads(ROLLOUT_BLAS_THREADS), memory_kept():
        return _rollout(plant, controller, scenario, progress, label)


def _rollout(plant, controller, scenario, progress, label) -> RolloutResult:
    """:func:`rollout`'s body, inside its thread limits."""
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
    try:
        model = env.model() if wants_model and getattr(env, "has_model", False) else None
        obs, info = env.reset(seed=scenario.seed)     # a simulator starts here
    except BaseException:
        env.close()       # also on Ctrl-C or SIGTERM during start-up: no folder left behind
        raise
    try:
        controller.reset(spec, model, scenario.seed)
    except Exception as exc:
        env.close()
        raise RolloutError(f"{where}: reset() raised: {type(exc).__name__}: {exc}") from exc
    n = env.n_steps
    recorder = TrajectoryRecorder(spec, n, env.disturbance_names)
    # A controller that defers to the building (rule-based) lets a plant with a built-in
    # control run itself; on other plants it acts like any controller.
    building_control = bool(getattr(controller, "defers_to_building", False)
                            and getattr(env, "has_building_control", False))
    learn_ns = 0                    # wall time in observe(): a learner's training
    log_every = PROGRESS_LOG_S
    next_log = time.perf_counter() + log_every
    train_steps = int(round(scenario.train_days * 86400.0 / spec.control_interval))
    time_left = TimeLeft(n, train_steps, round(86400.0 / spec.control_interval))
    time_left.mark(0, time.perf_counter())
    # the controller's fallback counts when the scored period starts
    counts_before = _fallback_counts(controller, where) if train_steps == 0 else None
    try:
        # the controller's thread request (mbrl: option threads), restored after
        with torch_threads(getattr(controller, "threads", None)):
            for step in steps(env, controller, obs, info, n, building_control=building_control,
                              where=where):
                recorder.record(step)
                learn_ns += step.observe_ns
                k = step.k
                if k + 1 == train_steps:
                    counts_before = _fallback_counts(controller, where)
                if (k + 1) % 96 == 0:
                    if progress is not None:
                        progress(96)
                    now = time.perf_counter()
                    time_left.mark(k + 1, now)
                    if now >= next_log:
                        next_log = now + log_every
                        logger.info("%s: step %d/%d (%.0f %%), %.0f s elapsed, about %.1f s left",
                                    where, k + 1, n, 100.0 * (k + 1) / n, now - start_wall,
                                    time_left.seconds_left())
    except BaseException:
        env.close()     # a simulator process or thread must not outlive its rollout
        raise
    used = recorder.used
    if progress is not None and used % 96:
        progress(used % 96)
    env.close()
    wall = time.perf_counter() - start_wall
    if wall >= log_every:
        logger.info("%s: finished %d steps in %.0f s", where, used, wall)
    traj = recorder.frame(env.start_day * 86400.0, train_steps)
    counts = _fallback_counts(controller, where)
    if counts is not None:
        counts = {kind: n - (counts_before or {}).get(kind, 0) for kind, n in counts.items()}
    return RolloutResult(trajectory=traj, spec=spec, controller=name, scenario=scenario.name,
                         train_env_steps=int(getattr(controller, "train_env_steps", 0) or 0),
                         wall_s=time.perf_counter() - start_wall, learn_s=learn_ns * 1e-9,
                         fallback_counts=counts)
