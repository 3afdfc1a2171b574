"""Parameter sweeps that survive crashes: a grid of rollouts, each stored when it finishes.

A grid is a mapping (in Python, or a YAML file for ``toolkit sweep --grid``)::

    plant: datacenter               # or a list of plants
    controllers:
      - rule-based                  # a registry name
      - name: constant              # a name with fixed options
        options: {action: [18, 18, 7, 7]}
      - name: pid                   # a grid over options: one rollout per combination
        grid: {kp: [0.3, 0.6], ki: [0.1, 0.3]}
    scenarios:
      - {city: SF, days: 7}         # the fields of toolkit.Scenario
      - days: 7
        grid: {city: [Chicago, Golden], start_day: [0, 180]}
    seeds: [0, 1, 2]                # every scenario once per seed

Every plant × scenario × seed × controller is one rollout, keyed in a
:class:`~toolkit.store.ResultStore` by a hash of everything that determines it. A run skips
the rollouts the store already holds, runs the others (on any executor), and writes each to
the store as soon as it finishes; a sweep killed at any moment resumes where it stopped, having
lost only the rollouts that were in flight.

In Python, ``controllers`` entries may also be Controller objects and ``scenarios`` entries
:class:`~toolkit.scenario.Scenario` objects; ``plant`` may be a module-level factory.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import logging
from concurrent.futures import Executor
from pathlib import Path
from typing import Any, Mapping

from tqdm import tqdm

from .compare import (RolloutTask, TaskOutcome, assemble, build_tasks, describe_error,
                      error_key, execute)
from .rollout import build_plant
from .results import Results
from .scenario import Scenario
from .store import ResultStore, describe_task, task_key
from .store import code_version as current_code_version

__all__ = ["sweep", "Sweep", "expand_grid", "load_grid", "GRID_KEYS", "MAX_ROLLOUTS",
           "MAX_YAML_VALUES"]

logger = logging.getLogger(__name__)

#: Top-level keys of a grid.
GRID_KEYS = ("plant", "controllers", "scenarios", "seeds")
_CONTROLLER_KEYS = ("name", "label", "options", "grid")
_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(Scenario))
#: Scenario fields that :attr:`Scenario.name` shows; a grid over any other gets a label.
_NAMED_FIELDS = ("city", "weather", "start_day", "days", "train_days", "seed")


def _reject_unknown(where: str, mapping: Mapping, allowed) -> None:
    unknown = sorted(set(map(str, mapping)) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid keys are {list(allowed)}")


def _product(where: str, grid) -> list[dict]:
    """Every combination of a ``grid:`` mapping ``{key: [candidates]}``."""
    if not isinstance(grid, Mapping) or not grid:
        raise ValueError(f"{where}: 'grid' must be a non-empty mapping of key -> list of values")
    for key, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(f"{where}: grid values are non-empty lists of candidates; got "
                             f"{values!r} for {key!r} (put a fixed value under 'options' or "
                             "directly in the entry)")
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def _show(value) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def _controllers(entries) -> dict[str, Any]:
    """Grid ``controllers`` → ``{label: name | (name, options) | object}`` for compare."""
    if not isinstance(entries, (list, tuple)) or not entries:
        raise ValueError("sweep grid: 'controllers' must be a non-empty list")
    out: dict[str, Any] = {}

    def add(label, controller):
        if label in out:
            raise ValueError(f"sweep grid: controller label {label!r} appears twice; give the "
                             "entries distinct 'label's")
        out[label] = controller

    for i, entry in enumerate(entries):
        where = f"sweep grid: controllers[{i}]"
        if isinstance(entry, str):
            add(entry, entry)
        elif isinstance(entry, Mapping):
            _reject_unknown(where, entry, _CONTROLLER_KEYS)
            name = entry.get("name")
            if not isinstance(name, str):
                raise ValueError(f"{where}: needs 'name', a controller registry name")
            options = entry.get("options") or {}
            if not isinstance(options, Mapping):
                raise ValueError(f"{where}: 'options' must be a mapping")
            base = entry.get("label") or name
            if "grid" not in entry:
                add(base, (name, dict(options)))
                continue
            for combo in _product(where, entry["grid"]):
                clash = sorted(set(combo) & set(options))
                if clash:
                    raise ValueError(f"{where}: {clash} are both in 'options' and in 'grid'")
                label = base + " " + " ".join(f"{k}={_show(v)}" for k, v in combo.items())
                add(label, (name, {**options, **combo}))
        elif all(hasattr(entry, m) for m in ("reset", "act")):
            add(getattr(entry, "name", type(entry).__name__), entry)
        else:
            raise TypeError(f"{where}: a controller name, a mapping with 'name' or a Controller "
                            f"object; got {entry!r}")
    return out


def _scenario(where: str, fields: dict, shown: dict, seed: int | None) -> Scenario:
    """One Scenario; its label shows ``shown`` (grid values its default name would not)."""
    if seed is not None:
        fields = {**fields, "seed": seed}
    try:
        scenario = Scenario(**fields)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{where}: {exc}") from None
    label = fields.get("label")
    if label and seed is not None:
        label += f" s{seed}"
    if shown:
        label = (label or scenario.name) + " " + " ".join(f"{k}={_show(v)}"
                                                          for k, v in shown.items())
    return dataclasses.replace(scenario, label=label) if label else scenario


def _scenarios(entries, seeds) -> list[Scenario]:
    """Grid ``scenarios`` and ``seeds`` → the list of Scenario objects."""
    if entries is None:
        entries = [Scenario(city="SF")]
    if not isinstance(entries, (list, tuple)) or not entries:
        raise ValueError("sweep grid: 'scenarios' must be a non-empty list")
    if seeds is not None:
        if (not isinstance(seeds, (list, tuple)) or not seeds
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                           for s in seeds)):
            raise ValueError(f"sweep grid: 'seeds' must be a non-empty list of non-negative "
                             f"integers, got {seeds!r}")
    out = []
    for i, entry in enumerate(entries):
        where = f"sweep grid: scenarios[{i}]"
        if isinstance(entry, Scenario):
            if seeds is not None and entry.seed != 0:
                raise ValueError(f"{where}: has seed {entry.seed} and the grid has 'seeds'; "
                                 "set seeds in one place")
            variants = [({f: getattr(entry, f) for f in _SCENARIO_FIELDS}, {})]
        elif isinstance(entry, Mapping):
            _reject_unknown(where, entry, _SCENARIO_FIELDS + ("grid",))
            fixed = {k: v for k, v in entry.items() if k != "grid"}
            combos = [{}]
            if "grid" in entry:
                combos = _product(where, entry["grid"])
                _reject_unknown(f"{where} grid", entry["grid"],
                                [f for f in _SCENARIO_FIELDS if f != "label"])
            variants = []
            for combo in combos:
                if seeds is not None and "seed" in {**fixed, **combo}:
                    raise ValueError(f"{where}: sets 'seed' and the grid has 'seeds'; set "
                                     "seeds in one place")
                # an explicit label shows every grid value; a default name all but these
                shown = combo if fixed.get("label") else {
                    k: v for k, v in combo.items() if k not in _NAMED_FIELDS}
                variants.append(({**fixed, **combo}, shown))
        else:
            raise TypeError(f"{where}: a mapping of Scenario fields or a Scenario; got {entry!r}")
        for fields, shown in variants:
            for seed in (seeds if seeds is not None else [None]):
                out.append(_scenario(where, fields, shown, seed))
    return out


#: Largest grid :func:`expand_grid` accepts by default (``max_rollouts``).
MAX_ROLLOUTS = 5000


def expand_grid(grid: Mapping, max_rollouts: int | None = MAX_ROLLOUTS) -> list[RolloutTask]:
    """The rollouts of a sweep grid (see the module docstring), checked before any runs.

    Parameters
    ----------
    grid : mapping
        See the module docstring.
    max_rollouts : int or None
        Refuse a grid of more rollouts than this (default :data:`MAX_ROLLOUTS`; None: no
        limit), before building any of them.

    Returns
    -------
    list of RolloutTask
        Ordered plant × scenario (× seed) × controller.

    Raises
    ------
    ValueError, TypeError
        Naming the entry at fault: an unknown key, plant, controller, option or city, a grid
        value that is not a list, repeated labels.
    """
    if not isinstance(grid, Mapping):
        raise TypeError(f"a sweep grid is a mapping with keys {list(GRID_KEYS)}, got {grid!r}")
    _reject_unknown("sweep grid", grid, GRID_KEYS)
    if "controllers" not in grid:
        raise ValueError("sweep grid: 'controllers' is required")
    plant = grid.get("plant", "datacenter")
    controllers = _controllers(grid["controllers"])
    scenarios = _scenarios(grid.get("scenarios"), grid.get("seeds"))
    size = (len(plant) if isinstance(plant, (list, tuple)) else 1) * len(controllers) \
        * len(scenarios)
    if max_rollouts is not None and size > max_rollouts:
        raise ValueError(f"sweep grid: {size} rollouts ({len(controllers)} controllers × "
                         f"{len(scenarios)} scenarios and seeds"
                         + (f" × {len(plant)} plants" if isinstance(plant, (list, tuple))
                            else "") + f") is more than max_rollouts={max_rollouts}; "
                         "raise the limit (--max-rollouts) if you mean it")
    return build_tasks(plant, controllers, scenarios)


#: Most values a grid file may hold once its aliases (``*name``) are expanded: nested
#: anchors expand exponentially, and a few hundred bytes can stand for 10⁹ values.
MAX_YAML_VALUES = 100_000


def _expanded_size(node, sizes: dict) -> int:
    """Values under a composed YAML node with every alias expanded, counted without expanding
    (an alias is the same node object, so each node is counted once and memoised)."""
    known = sizes.get(id(node))
    if known is not None:
        return known
    children = node.value if isinstance(node.value, list) else []
    total = 1
    for child in children:
        if isinstance(child, tuple):               # a mapping's (key, value) pair
            total += sum(_expanded_size(part, sizes) for part in child)
        else:
            total += _expanded_size(child, sizes)
    sizes[id(node)] = total
    return total


def _grid_loader():
    """A safe YAML loader that refuses duplicate keys and documents that expand to more than
    :data:`MAX_YAML_VALUES` values."""
    import yaml

    class GridLoader(yaml.SafeLoader):
        def compose_document(self):
            node = super().compose_document()
            size = _expanded_size(node, {})
            if size > MAX_YAML_VALUES:
                raise yaml.YAMLError(f"its aliases expand to {size:.3g} values, more than "
                                     f"{MAX_YAML_VALUES}; a grid file needs no nested anchors")
            return node

        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    line = key_node.start_mark.line + 1
                    raise yaml.YAMLError(f"duplicate key {key!r} (line {line})")
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return GridLoader


def load_grid(path) -> dict:
    """Read a sweep grid from a YAML file (see the module docstring for its keys)."""
    import yaml

    path = Path(path)
    try:
        grid = yaml.load(path.read_text(), Loader=_grid_loader())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(grid, dict):
        raise ValueError(f"{path}: a sweep grid is a mapping with keys {list(GRID_KEYS)}")
    return grid


class Sweep:
    """A grid of rollouts bound to a store: what is done, what is missing, and running it.

    Parameters
    ----------
    grid : mapping
        See the module docstring; checked here, before anything runs.
    store : str or path
        The :class:`~toolkit.store.ResultStore` directory (created if needed).
    code_version : str, optional
        Part of every key; default :func:`toolkit.store.code_version` (package version and a
        hash of the source). Pin it only when you know that a change of the code does not
        change results.
    max_rollouts : int or None
        Refuse a larger grid (:func:`expand_grid`; default :data:`MAX_ROLLOUTS`).

    Attributes
    ----------
    tasks : list of RolloutTask
    keys : list of str
        The store key of each task.
    ran : list of str
        Keys run by the last :meth:`run` (it stores them as they finish).
    reused : list of str
        Keys the last :meth:`run` found in the store and did not run.
    set_aside : dict
        ``{key: [moved files]}`` of the damaged rollouts the last :meth:`run` moved to the
        store's ``damaged/`` folder and ran again.
    """

    def __init__(self, grid: Mapping, store="results", code_version: str | None = None,
                 max_rollouts: int | None = MAX_ROLLOUTS):
        self.tasks = expand_grid(grid, max_rollouts)
        self.store = ResultStore(store)
        self.code_version = code_version or current_code_version()
        self.keys = [task_key(t, self.code_version) for t in self.tasks]
        self.ran: list[str] = []
        self.reused: list[str] = []
        self.set_aside: dict[str, list] = {}

    def __repr__(self) -> str:
        # Not pending(): a repr must not read and hash every stored trajectory.
        missing = sum(k not in self.store for k in self.keys)
        return (f"Sweep({len(self.tasks)} rollouts, {missing} not stored, "
                f"store {str(self.store.path)!r})")

    def pending(self) -> list[str]:
        """Keys of the rollouts not in the store or damaged there, in task order."""
        damaged = self.store.damaged(self.keys)
        return [k for k in self.keys if k not in self.store or k in damaged]

    def run(self, executor: Executor | None = None, progress: bool = True,
            raise_on_error: bool = True, jobs: int | None = None) -> Results:
        """Run the missing rollouts, storing each as it finishes; return every result.

        Parameters
        ----------
        executor : concurrent.futures.Executor, optional
            As for :func:`toolkit.compare`: default in this process, or a
            ``ProcessPoolExecutor``, or ``dask.distributed.Client(address).get_executor()``.
            The store is written by this process only, so workers need no access to it. A
            worker that dies fails only its own rollout.
        progress : bool
            Show one tqdm bar: rollouts done of the total (stored ones count as done), and
            the time left at the current rate.
        raise_on_error : bool
            When rollouts fail, finish the others, then raise
            :class:`~toolkit.compare.CompareError` carrying the results; with False, record
            failures in ``Results.errors``. Either way failed rollouts are not stored, so a
            re-run retries them.
        jobs : int, optional
            Instead of an executor: each rollout in its own child process, ``jobs`` at a
            time (what ``toolkit sweep --jobs`` does), so a rollout whose process dies fails
            alone.

        Returns
        -------
        Results
            Every rollout of the grid that is in the store, in task order, read back from it.

        Notes
        -----
        Stored rollouts of the grid are verified first (:meth:`ResultStore.problems`); the
        files of a damaged one are moved to the store's ``damaged/`` folder (listed in
        :attr:`set_aside`, with a warning naming each file) and the rollout runs again.
        """
        self.set_aside = {}
        for key, problems in self.store.damaged(self.keys).items():
            moved = self.store.set_aside(key)
            self.set_aside[key] = moved
            logger.warning("stored rollout %s is damaged (%s); moved %s aside and running it "
                           "again", key, "; ".join(problems), ", ".join(map(str, moved)))
        todo = [i for i, k in enumerate(self.keys) if k not in self.store]
        todo_keys = {self.keys[i] for i in todo}
        self.reused = [k for k in self.keys if k not in todo_keys]
        self.ran = []
        errors = {}
        bar = tqdm(total=len(self.tasks), initial=len(self.reused), disable=not progress,
                   unit=" rollouts", desc="sweep", smoothing=0.1)
        if self.reused:
            bar.set_postfix_str(f"{len(self.reused)} from the store", refresh=False)

        def on_done(j, outcome, error):
            task, key = self.tasks[todo[j]], self.keys[todo[j]]
            if error is None:
                self.store.put(key, describe_task(task), self.code_version, outcome.row,
                               outcome.trajectory, outcome.spec)
                self.ran.append(key)
                logger.debug("stored %s: %s on %s", key, task.label, task.scenario.name)
            else:
                errors[error_key(task)] = describe_error(error)
                logger.warning("failed %s: %s on %s: %s", key, task.label, task.scenario.name,
                               errors[error_key(task)])
            bar.update(1)

        try:
            execute([self.tasks[i] for i in todo], executor, on_done, jobs=jobs)
        finally:
            bar.close()
        outcomes = {i: self._outcome(i, k) for i, k in enumerate(self.keys) if k in self.store}
        note = (f"{len(outcomes)} rollouts are in the store {self.store.path}; a re-run of the "
                "sweep runs only the missing ones")
        return assemble(self.tasks, outcomes, errors, raise_on_error, note=note)


    def _outcome(self, i: int, key: str) -> TaskOutcome:
        """Task ``i``'s stored outcome; its spec from the plant where the record has none."""
        spec = self.store.spec(key)
        if spec is None:                    # recorded before specs were kept
            env = build_plant(self.tasks[i].plant, self.tasks[i].scenario)
            spec = env.plant_spec
            env.close()
        return TaskOutcome(self.store.row(key), self.store.trajectory(key), spec)


def sweep(grid: Mapping, store="results", *, executor: Executor | None = None,
          progress: bool = True, raise_on_error: bool = True,
          code_version: str | None = None, jobs: int | None = None) -> Results:
    """Run a grid of rollouts into a result store, skipping those already there.

    ``toolkit.sweep(grid, store)`` is ``Sweep(grid, store, code_version).run(executor,
    progress, raise_on_error, jobs)``; see :class:`Sweep` for the parameters and the module
    docstring for the grid.

    Returns
    -------
    Results
        Every rollout of the grid, from the store.

    Examples
    --------
    >>> grid = {"controllers": ["rule-based", {"name": "pid", "grid": {"kp": [0.3, 0.6]}}],
    ...         "scenarios": [{"city": "SF", "days": 1}], "seeds": [0, 1]}
    >>> results = toolkit.sweep(grid, store="results/")          # doctest: +SKIP
    """
    return Sweep(grid, store, code_version).run(executor, progress, raise_on_error, jobs)
