"""The on-disk store of finished rollouts behind :func:`toolkit.sweep`.

Every finished rollout is two files, named by its key::

    results/                          the store (any directory)
      toolkit-store.json              marks the directory as a store, with the format version
      rollouts/<key>.npz              the trajectory: one array per column, in order
      rollouts/<key>.json             the record: what ran, the code version, the KPI row

The key is a hash of everything that determines the rollout (:func:`task_key`): the plant,
the controller and its options, the label, every field of the scenario, and the code version
(:func:`code_version`: the package version, a hash of every file of ``plants/``,
``controllers/`` and ``toolkit/``, and the versions of Python and the dependencies). The
same rollout always lands under the same key, and a rollout of changed code under a new one.

Why this format:

- **One file per rollout, written where it finishes.** A sweep killed at any instant loses
  only the rollouts in flight. Each file is written under a temporary name in the same
  directory, flushed to disk, then renamed over its final name (``os.replace``, atomic on
  POSIX and Windows); the trajectory goes first and the record last, and a rollout is in the
  store exactly when its record is. A kill between the two leaves an orphan trajectory, which
  is ignored and overwritten. Writers never share a file, so there is no lock to corrupt;
  unlike SQLite, whose locking is unreliable on the network file systems that cluster jobs
  usually write to, this works on any file system that renames atomically.
- **Formats everybody already reads.** The record is JSON (KPIs, task, code version: readable
  in a text editor or with ``jq``); the trajectory is numpy's ``.npz`` (``np.load(path)``,
  or any zip reader plus the ``.npy`` format). Both store floats bit for bit, so results read
  back from the store equal the ones computed. An uncompressed ``.npz`` of a simulated
  data-center year (35 040 steps) takes about 50 ms to write and 6.6 MB of disk; CSV took 2–4 s,
  as long as the rollout itself, and Parquet would add pyarrow to the dependencies. Pickle
  was not used: it ties the store to library versions and runs code when loaded.

- **Files that vouch for themselves.** A record carries the SHA-256 of its trajectory file
  and of its own content, and its key is the hash of its own task, so a truncated, edited or
  swapped file is found (:meth:`ResultStore.problems`) instead of loading with wrong data.
  :meth:`~toolkit.results.Results.from_store` names every damaged file; a sweep moves them to
  ``damaged/`` and runs those rollouts again. Records are strict JSON: a missing value (a
  NaN KPI) is ``null``.

Failed rollouts are not stored: a re-run of the sweep tries them again.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import os
import pickle
import platform
import re
import tempfile
import zipfile
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from plants.spec_json import spec_from_json, spec_to_json

from .trajectory import trajectory_units

__all__ = ["ResultStore", "StoreDamaged", "is_store", "task_key", "describe_task", "code_version",
           "source_hash", "STORE_FORMAT"]

#: Format name and version written to ``toolkit-store.json``.
STORE_FORMAT = {"format": "hvac-toolkit-rollout-store", "version": 1}
_MARKER = "toolkit-store.json"
#: Version of a record's fields (1: before checksums, when the field was absent).
RECORD_VERSION = 2
_RECORD_FIELDS = ("key", "code_version", "task", "row", "columns")
_PACKAGE = "hvac-control-toolkit"
_SOURCE_PACKAGES = ("plants", "controllers", "toolkit")


# ------------------------------------------------------------------------------ code version
def source_hash(roots) -> str:
    """SHA-256 of every file under ``roots`` (paths and contents; caches skipped), hex.

    Parameters
    ----------
    roots : iterable of path
        Directories to hash; files are taken in sorted order of their path relative to their
        root, so the hash does not depend on where the tree lies or in which order the file
        system lists it.
    """
    digest = hashlib.sha256()
    for root in roots:
        root = Path(root)
        files = sorted(p for p in root.rglob("*") if p.is_file()
                       and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo"))
        for path in files:
            digest.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()


def _dependency_versions() -> dict[str, str]:
    try:
        requirements = metadata.requires(_PACKAGE) or []
    except metadata.PackageNotFoundError:
        return {}
    versions = {}
    for requirement in requirements:
        if "extra ==" in requirement:
            continue
        name = re.match(r"[A-Za-z0-9._-]+", requirement).group(0)
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The version of the code a rollout ran on, as part of its store key.

    ``"<package version>+<12 hex digits>"``, the digits hashing every file of the
    ``plants``, ``controllers`` and ``toolkit`` packages (source, weather, calibration) and the
    versions of Python and of every runtime dependency. Any edit of those files therefore
    starts a new set of keys: results of old code are kept in the store but not reused.
    Computed once per process.
    """
    import controllers
    import plants
    import toolkit

    roots = [Path(m.__file__).parent for m in (plants, controllers, toolkit)]
    try:
        version = metadata.version(_PACKAGE)
    except metadata.PackageNotFoundError:
        version = "unknown"
    digest = hashlib.sha256(source_hash(roots).encode())
    digest.update(json.dumps({"python": platform.python_version(),
                              **_dependency_versions()}, sort_keys=True).encode())
    return f"{version}+{digest.hexdigest()[:12]}"


# ------------------------------------------------------------------------------------ keys
def _canonical(value, where: str, numbers: bool = False):
    """``value`` as plain JSON data (dicts, lists, str, numbers, bool, None).

    With ``numbers``, equal numbers become one value (a float with an integral value becomes
    that integer), as a store key needs: ``days: 1`` and ``days: 1.0`` are one rollout.
    """
    if isinstance(value, (str, bool, int)) or value is None:
        return value
    if isinstance(value, float):
        if not np.isfinite(value):
            if numbers:
                raise ValueError(f"{where}: {value!r} cannot be part of a rollout's store key "
                                 "(not a finite number)")
            return None                # JSON has no NaN: a missing value is null
        return int(value) if numbers and value.is_integer() else value
    if isinstance(value, np.generic):
        return _canonical(value.item(), where, numbers)
    if isinstance(value, np.ndarray):
        return _canonical(value.tolist(), where, numbers)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, (list, tuple)):
        return [_canonical(v, where, numbers) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v, f"{where}[{k!r}]", numbers) for k, v in value.items()}
    raise TypeError(f"{where}: {value!r} ({type(value).__name__}) cannot be part of a rollout's "
                    "store key; use numbers, strings, lists, dicts or numpy arrays")


def _callable_id(obj, what: str) -> str:
    """``module:qualname`` of a plant factory, refusing ones that name nothing stable."""
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None) or type(obj).__qualname__
    if module is None or "<lambda>" in qualname or "<locals>" in qualname:
        raise TypeError(f"{what} {obj!r} must be a module-level function or class to be part "
                        "of a store key (a lambda or a nested function has no stable name)")
    return f"{module}:{qualname}"


def describe_task(task) -> dict[str, Any]:
    """Everything that determines a :class:`~toolkit.compare.RolloutTask`, as JSON data.

    A plant or controller given by name is its name; a plant factory is its
    ``module:qualname``; a controller object is its class's ``module:qualname`` and the SHA-256
    of its pickle (its whole state, since the rollout starts from a copy of it).
    """
    if isinstance(task.plant, str):
        plant = task.plant
    else:
        plant = {"factory": _callable_id(task.plant, "plant factory")}
    if isinstance(task.controller, str):
        controller = task.controller
    else:
        try:
            state = pickle.dumps(task.controller, protocol=4)
        except Exception as exc:
            raise TypeError(f"controller {task.label!r} cannot be pickled, so it can neither "
                            f"ship to a worker nor be keyed in a store: {exc}") from exc
        cls = type(task.controller)
        controller = {"object": f"{cls.__module__}:{cls.__qualname__}",
                      "state_sha256": hashlib.sha256(state).hexdigest()}
    scenario = {f.name: getattr(task.scenario, f.name)
                for f in dataclasses.fields(task.scenario)}
    return {"plant": plant, "controller": controller, "label": task.label,
            "options": _canonical(dict(task.controller_options),
                                  f"options of controller {task.label!r}", numbers=True),
            "scenario": _canonical(scenario, f"scenario {task.scenario.name!r}",
                                   numbers=True)}


def task_key(task, version: str | None = None) -> str:
    """The store key of ``task``: 32 hex digits of a SHA-256.

    Parameters
    ----------
    task : RolloutTask
    version : str, optional
        Code version; default :func:`code_version`.
    """
    return _key_of(describe_task(task), version or code_version())


def _key_of(description: dict, version: str) -> str:
    """The key of a task's description (:func:`describe_task`) under a code version."""
    material = {"task": description, "code_version": version}
    text = json.dumps(material, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _record_digest(record: dict) -> str:
    """SHA-256 of a record's content, without its own ``record_sha256`` field."""
    body = {k: v for k, v in record.items() if k != "record_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


# ----------------------------------------------------------------------------------- store
def is_store(path) -> bool:
    """Whether the directory ``path`` holds a result store."""
    return (Path(path) / _MARKER).is_file()


@functools.cache
def _new_file_mode() -> int:
    """The mode an ordinary new file gets here: 0666 less the umask.

    ``mkstemp`` makes its files 0600, which would hide a shared store from the group.
    """
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _write_atomically(path: Path, write) -> None:
    """Call ``write(file)`` on a temporary file next to ``path``, then rename it to ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _new_file_mode())
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _column_array(name: str, series: pd.Series) -> np.ndarray:
    values = series.to_numpy()
    if values.dtype.kind in "biuf":
        return values
    if all(isinstance(v, str) for v in values):
        return np.asarray(values, dtype=str)
    raise TypeError(f"trajectory column {name!r} holds {series.dtype} values that are neither "
                    "numbers nor strings; the store keeps only those")


class ResultStore:
    """A directory of finished rollouts, one record and one trajectory per key.

    Parameters
    ----------
    path : str or path
        The store's directory; created (with its ``rollouts/`` folder and marker file) when
        ``create`` is true. Other files in it are left alone, so it may be the directory
        ``toolkit compare`` writes to.
    create : bool
        With False, a directory that is not a store is an error.

    Raises
    ------
    FileNotFoundError
        ``create`` is False and ``path`` is not a store.
    ValueError
        The marker names another format or a newer version.
    """

    def __init__(self, path, create: bool = True):
        self.path = Path(path)
        self.rollouts = self.path / "rollouts"
        marker = self.path / _MARKER
        if not marker.exists():
            if not create:
                raise FileNotFoundError(f"{self.path} is not a rollout store ({_MARKER} is "
                                        "missing)")
            self.rollouts.mkdir(parents=True, exist_ok=True)
            text = json.dumps(STORE_FORMAT, indent=2).encode()
            _write_atomically(marker, lambda fh: fh.write(text))
        found = json.loads(marker.read_text())
        if (found.get("format") != STORE_FORMAT["format"]
                or found.get("version", 0) > STORE_FORMAT["version"]):
            raise ValueError(f"{marker} describes {found}, not a store this toolkit reads "
                             f"({STORE_FORMAT})")
        self.rollouts.mkdir(exist_ok=True)

    def __repr__(self) -> str:
        return f"ResultStore({str(self.path)!r}, {len(self)} rollouts)"

    def _record_path(self, key: str) -> Path:
        if not re.fullmatch(r"[0-9a-f]{32}", key):
            raise ValueError(f"{key!r} is not a store key (32 hex digits)")
        return self.rollouts / f"{key}.json"

    def __contains__(self, key: str) -> bool:
        return self._record_path(key).exists()

    def keys(self) -> list[str]:
        """Keys of every stored rollout, sorted."""
        return sorted(p.stem for p in self.rollouts.glob("*.json")
                      if re.fullmatch(r"[0-9a-f]{32}", p.stem))

    def __len__(self) -> int:
        return len(self.keys())

    def put(self, key: str, task: dict, version: str, row: dict,
            trajectory: pd.DataFrame, spec=None) -> None:
        """Store one finished rollout (trajectory first, then the record that commits it).

        Parameters
        ----------
        key : str
            From :func:`task_key`.
        task : dict
            From :func:`describe_task`.
        version : str
            The code version in the key.
        row : dict
            The rollout's KPI row (plain numbers and strings; NaN is written as ``null``).
        trajectory : pandas.DataFrame
            Its trajectory; columns of numbers, booleans or strings.
        spec : PlantSpec, optional
            The plant's spec, kept in the record (:mod:`plants.spec_json`) with the unit of
            every trajectory column, so the rollout can be read without the plant registry.
        """
        record_path = self._record_path(key)
        arrays = {name: _column_array(name, trajectory[name]) for name in trajectory.columns}
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        content = buffer.getvalue()
        _write_atomically(record_path.with_suffix(".npz"), lambda fh: fh.write(content))
        record = {"record_version": RECORD_VERSION, "key": key, "code_version": version,
                  "task": task, "row": _canonical(row, "KPI row"),
                  "columns": list(trajectory.columns),
                  "trajectory_sha256": hashlib.sha256(content).hexdigest(),
                  **({} if spec is None else
                     {"spec": spec_to_json(spec),
                      "units": trajectory_units(spec, trajectory.columns)}),
                  "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        record["record_sha256"] = _record_digest(record)
        text = json.dumps(record, indent=1, allow_nan=False).encode()
        _write_atomically(record_path, lambda fh: fh.write(text))

    def record(self, key: str) -> dict:
        """The JSON record of ``key``, as written (not verified: see :meth:`problems`).

        Raises
        ------
        KeyError
            ``key`` is not stored.
        StoreDamaged
            Its record file is not a JSON object (truncated, overwritten).
        """
        path = self._record_path(key)
        try:
            text = path.read_bytes()
        except FileNotFoundError:
            raise KeyError(f"rollout {key} is not in the store {self.path}") from None
        try:
            record = json.loads(text)
        except ValueError as exc:           # also a UnicodeDecodeError
            raise StoreDamaged(self, {key: [f"{path.name} is not valid JSON ({exc})"]}
                               ) from None
        if not isinstance(record, dict):
            raise StoreDamaged(self, {key: [f"{path.name} holds a {type(record).__name__}, "
                                            "not a record"]})
        return record

    def row(self, key: str) -> dict:
        """The KPI row of ``key``, with the record's ``null`` values back as NaN."""
        return {name: float("nan") if value is None else value
                for name, value in self.record(key)["row"].items()}

    def spec(self, key: str):
        """The plant spec kept with ``key``, or None for a record written without one."""
        data = self.record(key).get("spec")
        return None if data is None else spec_from_json(data)

    def trajectory(self, key: str) -> pd.DataFrame:
        """The trajectory of ``key``, columns in their original order (not verified)."""
        columns = self.record(key)["columns"]
        path = self._record_path(key).with_suffix(".npz")
        try:
            with np.load(path, allow_pickle=False) as data:
                return pd.DataFrame({name: data[name] for name in columns})
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise StoreDamaged(self, {key: [f"{path.name} cannot be read ({exc})"]}) from None

    def problems(self, key: str) -> list[str]:
        """What is wrong with the stored rollout ``key``; empty when it is intact.

        Checks that the record is a JSON object with every field, that its key is the hash of
        its own task and code version (a record copied under another name is caught), that
        its content matches its ``record_sha256`` (an edited KPI is caught) and that the
        trajectory file matches the record's ``trajectory_sha256`` (a truncated, edited or
        swapped ``.npz`` is caught). Records written before checksums existed (no
        ``record_version``) get every check that does not need one, and their trajectory
        must load with the record's columns.
        """
        path = self._record_path(key)
        try:
            record = self.record(key)
        except StoreDamaged as exc:
            return exc.damaged[key]
        found = []
        missing = [f for f in _RECORD_FIELDS if f not in record]
        if missing:
            return [f"{path.name} lacks {missing}"]
        try:
            own_key = _key_of(record["task"], record["code_version"])
        except (TypeError, ValueError) as exc:
            own_key = f"unhashable ({exc})"
        if record["key"] != key or own_key != key:
            found.append(f"{path.name} describes another rollout (its task hashes to "
                         f"{own_key}, its key field is {record['key']!r})")
        trajectory_path = path.with_suffix(".npz")
        if "record_version" not in record:            # written before checksums
            try:
                self.trajectory(key)
            except StoreDamaged as exc:
                found.extend(exc.damaged[key])
            except KeyError:
                found.append(f"{trajectory_path.name} lacks columns the record lists")
            return found
        if record.get("record_sha256") != _record_digest(record):
            found.append(f"{path.name} was changed after it was written (its content does not "
                         "match its record_sha256)")
        try:
            digest = hashlib.sha256(trajectory_path.read_bytes()).hexdigest()
        except FileNotFoundError:
            found.append(f"{trajectory_path.name} is missing")
        else:
            if digest != record.get("trajectory_sha256"):
                found.append(f"{trajectory_path.name} does not match the checksum in "
                             f"{path.name} (truncated, edited or swapped)")
        return found

    def damaged(self, keys=None) -> dict[str, list[str]]:
        """``{key: problems}`` of every damaged rollout among ``keys`` (default: all)."""
        found = {}
        for key in self.keys() if keys is None else keys:
            if key in self:
                problems = self.problems(key)
                if problems:
                    found[key] = problems
        return found

    def set_aside(self, key: str) -> list[Path]:
        """Move the files of ``key`` into the store's ``damaged/`` folder; return where.

        The key is then missing, so a sweep runs its rollout again. Files are renamed with a
        time stamp, so nothing already set aside is overwritten.
        """
        record_path = self._record_path(key)
        folder = self.path / "damaged"
        folder.mkdir(exist_ok=True)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
        moved = []
        for path in (record_path, record_path.with_suffix(".npz")):
            if path.exists():
                target = folder / f"{path.name}.{stamp}"
                os.replace(path, target)
                moved.append(target)
        return moved

    def code_versions(self) -> dict[str, int]:
        """``{code version: number of stored rollouts}``."""
        counts: dict[str, int] = {}
        for key in self.keys():
            version = self.record(key)["code_version"]
            counts[version] = counts.get(version, 0) + 1
        return counts


class StoreDamaged(ValueError):
    """Stored rollouts whose files are damaged; ``damaged`` maps each key to its problems."""

    def __init__(self, store: ResultStore, damaged: dict[str, list[str]]):
        self.store = store
        self.damaged = damaged
        lines = "\n".join(f"  {problem}" for problems in damaged.values()
                          for problem in problems)
        super().__init__(
            f"{len(damaged)} damaged rollout(s) in the store {store.path} (files in "
            f"{store.rollouts}):\n{lines}\nA sweep of their grid moves them to "
            f"{store.path / 'damaged'} and runs them again; ResultStore.set_aside(key) does "
            "the first part by hand.")
