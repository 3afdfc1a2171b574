"""Every controller on the same scenarios: the toolkit's main experiment.

:func:`compare` turns (plant, controllers, scenarios) into small picklable
:class:`RolloutTask` objects, runs them in this process or on any
:class:`concurrent.futures.Executor`, computes the KPIs of every trajectory with
:mod:`toolkit.metrics` and gathers them in :class:`~toolkit.results.Results`.
"""
from __future__ import annotations

import copy
import logging
import sys
from concurrent.futures import Executor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, NamedTuple

import pandas as pd
from tqdm import tqdm   # the text bar: works in terminals and notebooks, no widgets

import controllers as controller_registry
import plants
from plants import checks
from plants.spec import PlantSpec

from . import metrics
from .results import ID_COLUMNS, Results
from .isolation import run_in_processes
from .rollout import RolloutError, build_plant, rollout
from .scenario import Scenario

logger = logging.getLogger(__name__)

__all__ = ["compare", "RolloutTask", "run_task", "run_task_in_worker", "CompareError",
           "build_tasks", "execute", "assemble", "describe_error", "error_key",
           "TaskOutcome"]


class CompareError(RuntimeError):
    """Some rollouts of a comparison failed; ``results`` holds the ones that finished."""

    def __init__(self, message: str, results: Results):
        super().__init__(message)
        self.results = results


@dataclass(frozen=True)
class RolloutTask:
    """Everything one rollout needs, small enough to ship to a worker process.

    Attributes
    ----------
    plant : str or callable
        Plant name or picklable factory.
    controller : str or Controller
        Registry name (built inside the worker) or a controller object (copied).
    controller_options : Mapping[str, Any]
        Options for a controller given by name.
    label : str
        Controller label in the results.
    scenario : Scenario
        The scenario.
    """

    plant: Any
    controller: Any
    controller_options: Mapping[str, Any]
    label: str
    scenario: Scenario

    def build_controller(self):
        if isinstance(self.controller, str):
            return controller_registry.make(self.controller, **dict(self.controller_options))
        return copy.deepcopy(self.controller)   # each rollout starts from the same state


class TaskOutcome(NamedTuple):
    """What one finished task gives: its KPI row, its trajectory (with the identifying
    columns first) and the spec of the plant it ran on."""

    row: dict
    trajectory: pd.DataFrame
    spec: PlantSpec


def run_task(task: RolloutTask, progress=None) -> TaskOutcome:
    """Run one task; return its KPI row, its trajectory and its plant's spec.

    The plant's KPIs (:func:`toolkit.metrics.kpis`) come from the scored steps; ``learn_s``
    (time in ``observe``) from all steps, and ``learn_envelope_violation`` /
    ``learn_peak_temp`` (:func:`toolkit.metrics.learning_kpis`) from the learning steps (NaN
    without learning days). A controller that counts its fallbacks (``fallback_counts``, see
    :mod:`toolkit.rollout`) adds ``fallback_<kind>_steps`` columns, its scored steps of each
    kind; in a table (integers, pandas ``Int64``), controllers without such counts get
    ``<NA>`` there (they have no such notion: 0 would say they never fell back).
    """
    controller = task.build_controller()
    result = rollout(task.plant, controller, task.scenario, progress=progress, label=task.label)
    row = {"plant": result.spec.name, "scenario": result.scenario, "controller": task.label,
           "is_oracle": bool(getattr(controller, "is_oracle", False))}
    scored = result.trajectory[result.trajectory["phase"] == "score"]
    if scored.empty:
        raise RolloutError(f"controller {task.label!r} on scenario {result.scenario!r}: the "
                           "episode ended before the scored period began")
    kpis = metrics.kpis(scored, result.spec, result.train_env_steps)
    for column, value in kpis.items():
        row[column] = value
        if column == "decision_ms_p95":     # learning time beside the decision time
            row["learn_s"] = result.learn_s
    row.setdefault("learn_s", result.learn_s)
    row.update(metrics.learning_kpis(result.trajectory, result.spec))
    row.update(steps=len(result.trajectory), wall_s=result.wall_s)
    # last, so the columns' place does not depend on which controller comes first
    for kind, count in (result.fallback_counts or {}).items():
        row[f"fallback_{kind}_steps"] = count
    traj = result.trajectory
    traj.insert(0, "controller", task.label)
    traj.insert(0, "scenario", result.scenario)
    traj.insert(0, "plant", result.spec.name)
    return TaskOutcome(row, traj, result.spec)


def run_task_in_worker(task: RolloutTask, progress=None) -> TaskOutcome:
    """:func:`run_task` as shipped to an executor's worker or a rollout's own process.

    Worker processes (a dask worker, a spawned pool process) often have no logging set up, so
    the progress lines that :func:`toolkit.rollout` logs for long rollouts would go nowhere;
    this gives the ``toolkit`` logger a stderr handler at INFO level there, unless the worker
    already configured logging (a forked process inherits its parent's handlers).
    """
    logger = logging.getLogger("toolkit")
    if not logger.handlers and not logging.getLogger().handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(
            "%(asctime)s %(name)s [pid %(process)d] %(levelname)s: %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
    return run_task(task, progress=progress)


def describe_task_briefly(task: RolloutTask) -> str:
    """The words that name a rollout in an error: controller, scenario, plant and seed."""
    return (f"rollout {task.label!r} on {task.scenario.name} (plant {_plant_name(task.plant)}, "
            f"seed {task.scenario.seed})")


def describe_error(error: BaseException) -> str:
    """One line for ``Results.errors``: the exception's type and message."""
    return f"{type(error).__name__}: {error}"


def _controller_entries(ctrls) -> list[tuple[str, Any, dict]]:
    """Normalise the ``controllers`` argument to ``[(label, name-or-object, options)]``."""
    if isinstance(ctrls, str):
        ctrls = [c.strip() for c in ctrls.split(",") if c.strip()]
    items = ctrls.items() if isinstance(ctrls, Mapping) else [(None, c) for c in ctrls]
    entries = []
    for label, c in items:
        options = {}
        if isinstance(c, tuple) and len(c) == 2 and isinstance(c[0], str):
            c, options = c[0], dict(c[1])          # ("pid", {"kp": 0.5})
        if isinstance(c, str):
            controller_registry.controller_class(c)    # unknown names fail before any work
            controller_registry.make(c, **options)     # and so do unknown options
            entries.append((label or c, c, options))
        elif all(hasattr(c, m) for m in ("reset", "act")):
            entries.append((label or getattr(c, "name", type(c).__name__), c, {}))
        else:
            raise TypeError(f"controllers must be names, Controller objects or a mapping "
                            f"label -> controller; got {c!r}")
    labels = [e[0] for e in entries]
    duplicates = sorted({lab for lab in labels if labels.count(lab) > 1})
    if duplicates:
        raise ValueError(f"controller labels must be unique; repeated: {duplicates} "
                         "(pass a dict {label: controller} to name them)")
    if not entries:
        raise ValueError("compare() needs at least one controller")
    return entries


def _plant_name(plant) -> str:
    return plant if isinstance(plant, str) else getattr(plant, "__name__", "plant")


def _steps_of(plant, scenario: Scenario) -> int | None:
    if isinstance(plant, str):
        interval = plants.plant_class(plant).plant_spec.control_interval
        # learning days are simulated too
        return int(round((scenario.train_days + scenario.days) * 86400.0 / interval))
    return None


def build_tasks(plant, controllers, scenarios) -> list[RolloutTask]:
    """Check the arguments of :func:`compare` and turn them into tasks.

    Everything that can be wrong with them (unknown plant, controller or option, a duplicate
    label, a city that does not exist, a period longer than the weather) fails here, before any
    rollout runs. Tasks are ordered plant × scenario × controller.

    Returns
    -------
    list of RolloutTask
    """
    plant_list = list(plant) if isinstance(plant, (list, tuple)) else [plant]
    if not plant_list:
        raise ValueError("compare() needs at least one plant")
    for p in plant_list:
        if isinstance(p, str):
            plants.plant_class(p)                      # unknown plant names fail early
    plant_names = [_plant_name(p) for p in plant_list]
    if len(set(plant_names)) != len(plant_names):
        raise ValueError(f"plants must be distinct, got {plant_names}")
    if scenarios is None:
        scenarios = [Scenario(city="SF")]
    elif isinstance(scenarios, Scenario):
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
        raise TypeError("scenarios must be a Scenario or a non-empty list of Scenario")
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ValueError(f"scenario labels must be unique, got {names}")
    for p in plant_list:     # a bad city, weather file or period fails here, before any work
        for s in scenarios:
            build_plant(p, s).close()
    entries = _controller_entries(controllers)
    return [RolloutTask(p, c, options, label, s) for p in plant_list for s in scenarios
            for label, c, options in entries]


def execute(tasks: list[RolloutTask], executor: Executor | None,
            on_done: Callable[[int, tuple | None, BaseException | None], Any],
            step_progress: Callable[[int], Any] | None = None, jobs: int | None = None) -> None:
    """Run ``tasks`` and call ``on_done(index, outcome, error)`` as each one finishes.

    Parameters
    ----------
    tasks : list of RolloutTask
    executor : concurrent.futures.Executor or None
        None runs the tasks in this process, or with ``jobs`` in child processes. On an
        executor every exception of a task is its failure. When a worker dies, a process pool
        breaks and fails every task in flight or pending with ``BrokenProcessPool``; those
        tasks are then run again, each in its own process (:mod:`toolkit.isolation`), so only
        the culprit fails, with an error that says how its process ended.
    on_done : callable
        ``on_done(index, TaskOutcome, None)`` after a success,
        ``on_done(index, None, exception)`` after a failure; called in this process, in
        completion order.
    step_progress : callable, optional
        Called with finished simulated steps, when the tasks run in this process or with
        ``jobs``.
    jobs : int, optional
        Without an executor: run every task in its own child process, this many at a time,
        so a rollout whose process dies fails alone (every exception is then its task's
        failure). Without either, only a :class:`~toolkit.rollout.RolloutError` is a task's
        failure; anything else is a bug and propagates.
    """
    if executor is not None and jobs is not None:
        raise ValueError("give either an executor or jobs, not both")
    if jobs is not None:
        run_in_processes(tasks, run_task_in_worker, jobs, on_done, describe_task_briefly,
                         step_progress=step_progress)
        return
    if executor is None:
        for i, task in enumerate(tasks):
            try:
                outcome = run_task(task, progress=step_progress)
            except RolloutError as exc:
                on_done(i, None, exc)
            else:
                on_done(i, outcome, None)
        return
    futures = {executor.submit(run_task_in_worker, task): i for i, task in enumerate(tasks)}
    broken = []                        # tasks failed by a worker's death, maybe not their own
    for future in as_completed(futures):
        try:
            outcome = future.result()
        except BrokenProcessPool:
            broken.append(futures[future])
        except Exception as exc:       # a failed rollout
            on_done(futures[future], None, exc)
        else:
            on_done(futures[future], outcome, None)
    if broken:
        broken.sort()
        logger.warning("a worker process died and broke the pool, failing %d rollouts; "
                       "running them again, each in its own process", len(broken))
        # The pool's size is private to it; it bounds how many processes the user allowed.
        workers = max(1, int(getattr(executor, "_max_workers", 1) or 1))
        run_in_processes([tasks[i] for i in broken], run_task_in_worker, workers,
                         lambda j, outcome, error: on_done(broken[j], outcome, error),
                         describe_task_briefly)


def error_key(task: RolloutTask) -> tuple[str, str, str]:
    """``(plant, scenario, controller)`` under which a failed task is listed in ``errors``."""
    return (_plant_name(task.plant), task.scenario.name, task.label)


def assemble(tasks: list[RolloutTask], outcomes: Mapping[int, TaskOutcome], errors: Mapping,
             raise_on_error: bool, note: str = "") -> Results:
    """Gather finished tasks into :class:`Results`, in task order, with the regret columns.

    Parameters
    ----------
    tasks : list of RolloutTask
    outcomes : mapping
        ``{task index: TaskOutcome}`` of the tasks that finished.
    errors : mapping
        ``{(plant, scenario, controller): message}`` of the tasks that failed.
    raise_on_error : bool
        Raise :class:`CompareError` (carrying the results) when ``errors`` is not empty.
    note : str
        A last line for the error message.
    """
    done = sorted(outcomes)
    rows = [outcomes[i].row for i in done]
    table = pd.DataFrame(rows, columns=None if rows else ID_COLUMNS)
    if rows:
        table = metrics.add_regret(table)
    trajs = [outcomes[i].trajectory for i in done]
    trajectories = pd.concat(trajs, ignore_index=True) if trajs else pd.DataFrame()
    specs = {outcomes[i].spec.name: outcomes[i].spec for i in done}
    results = Results(table, trajectories, errors, specs=specs)
    if errors and raise_on_error:
        listing = "\n".join(f"  {k}: {v}" for k, v in errors.items())
        message = f"{len(errors)} of {len(tasks)} rollouts failed:\n{listing}"
        raise CompareError(message + (f"\n{note}" if note else ""), results)
    return results


def compare(plant="datacenter", controllers=("rule-based", "pid"),
            scenarios: Iterable[Scenario] | Scenario | None = None,
            executor: Executor | None = None, progress: bool = True,
            raise_on_error: bool = True, jobs: int | None = None) -> Results:
    """Run every controller on every scenario of one or more plants and score them alike.

    Parameters
    ----------
    plant : str, callable or list of them
        Plant name (:func:`plants.names`) or a picklable factory (see
        :func:`toolkit.rollout.build_plant`); a list runs everything on each plant, so one
        table shows how far conclusions carry, e.g. ``["datacenter", "datacenter-eplus"]``.
        Every rollout gets a fresh plant.
    controllers : sequence, mapping or str
        Registry names, ``(name, options)`` pairs, Controller objects, or a mapping
        ``{label: controller}``; a comma-separated string of names also works. A controller
        *object* is copied for every rollout (so each scenario starts from the same state and
        rollouts can run in other processes): the object you pass is never changed.
    scenarios : Scenario or iterable of Scenario, optional
        Default: one week in San Francisco, seed 0.
    executor : concurrent.futures.Executor, optional
        Where rollouts run; default: one after the other in this process. Any
        ``concurrent.futures`` executor works: ``ProcessPoolExecutor(2)`` for the local cores,
        or a dask cluster through ``dask.distributed.Client("tcp://scheduler:8786")
        .get_executor()`` (``pip install -e ".[dask]"``). Each rollout ships as a small
        picklable :class:`RolloutTask` (plant name or factory, controller name and options or
        a controller object to copy, scenario); a controller given by name is built inside the
        worker. The results are those of the sequential run: every random draw is seeded by
        the scenario. A worker that dies fails only its own rollout (see :func:`execute`).
    progress : bool
        Show a tqdm progress bar (in simulated steps when they are known).
    raise_on_error : bool
        When a rollout fails, finish the others and then raise :class:`CompareError`
        (carrying the partial results); with False, record it in ``Results.errors``.
    jobs : int, optional
        Instead of an executor: run each rollout in its own child process of this machine,
        ``jobs`` at a time (what ``toolkit compare --jobs`` does). A rollout whose process
        dies (a segfault, ``os._exit``, the out-of-memory killer) then fails alone, with an
        error that names it and says how its process ended.

    Returns
    -------
    Results
    """
    if jobs is not None:
        jobs = checks.count(jobs, "jobs")
    tasks = build_tasks(plant, controllers, scenarios)
    steps = [_steps_of(t.plant, t.scenario) for t in tasks]
    in_steps = all(n is not None for n in steps)
    bar = tqdm(total=sum(steps) if in_steps else len(tasks), disable=not progress,
               unit=" steps" if in_steps else " rollouts", desc="compare", leave=False)
    outcomes, errors = {}, {}

    def on_done(i, outcome, error):
        if error is None:
            outcomes[i] = outcome
        else:
            errors[error_key(tasks[i])] = describe_error(error)
        if executor is not None or not in_steps:   # otherwise rollout() ticks steps
            bar.update(steps[i] if in_steps else 1)

    try:
        execute(tasks, executor, on_done, step_progress=bar.update if in_steps else None,
                jobs=jobs)
    finally:
        bar.close()
    return assemble(tasks, outcomes, errors, raise_on_error)
