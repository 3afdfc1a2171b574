"""Controller checkpoints that load without running anything stored in them.

A checkpoint is a zip archive of two members:

``checkpoint.json``
    ``{"format": "hvac-toolkit/controller-checkpoint", "version": 2, "class": "<module>.<class>",
    "state": {attribute: value, ...}}``, strict JSON (no ``NaN``).
``arrays.npz``
    Every numpy array and torch tensor of the state, one ``.npy`` member each, named by the key
    the JSON refers to (``"a0"``, ``"a1"``, …), read with ``allow_pickle=False``.

A value in ``state`` is JSON ``null``, a boolean, an integer, a string, a finite number or a
list of values, or an object whose ``"type"`` says what it stands for: ``float`` (NaN, ±inf),
``tuple``, ``dict`` (any keys), ``deque``, ``array`` and ``tensor`` (an ``arrays.npz`` key),
``scalar`` (a numpy scalar), ``table`` (a deque of equal tuples of numbers and arrays, stored as
columns), ``records`` (a list of dicts of numbers, strings and arrays, stored as columns),
``numpy.Generator`` (its bit generator's state), ``path``, ``object`` (an instance of one of a
fixed set of plain classes, rebuilt from its attributes without calling its ``__init__``) and
``ref`` (an object met before, so shared objects stay shared).

Reading uses only :mod:`json`, :mod:`zipfile` and ``numpy.lib.format.read_array`` with
``allow_pickle=False``: no pickle, no import chosen by the file, no code from it runs. The
classes an ``object`` may name are this package's registered controllers (not the learning
ones, which write their own state) and a few data classes (:data:`DATA_CLASSES`). Anything else
is refused with :class:`CheckpointError`, which names the file and what is wrong.
"""
from __future__ import annotations

import importlib
import io
import json
import math
import os
import zipfile
from collections import deque
from pathlib import Path, PurePath

import numpy as np
import torch

from .dynamics import Normalizer

__all__ = ["CheckpointError", "FORMAT", "VERSION", "Encoder", "Decoder", "write", "read",
           "controller_class"]

#: Format name and version written into every checkpoint (version 1 was a pickle).
FORMAT = "hvac-toolkit/controller-checkpoint"
VERSION = 2
MANIFEST, ARRAYS = "checkpoint.json", "arrays.npz"

#: Plain data classes a checkpoint may hold as ``object`` values: qualified name -> module.
DATA_CLASSES = {
    "plants.spec.PlantSpec": "plants.spec",
    "plants.spec.FlowDemand": "plants.spec",
    "plants.spec.PIDGains": "plants.spec",
    "plants.spec.AdditiveLoad": "plants.spec",
    "controllers.neural.dynamics.Normalizer": "controllers.neural.dynamics",
    "controllers.neural.dynamics.TrainReport": "controllers.neural.dynamics",
    "controllers.neural.dagger.PolicyReport": "controllers.neural.dagger",
}
# Registered controllers that write their own checkpoint (weights, planners), never held as
# plain objects inside another one.
_OWN_FORMAT = ("mbrl", "mbrl-dagger", "ppo")
# numpy bit generators whose state a checkpoint may restore
_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")
# the types a dict key may have (others would need hashing, which may run their code)
_KEY_TYPES = (str, int, float, bool, type(None))
# the kinds of a table column, and the numpy dtype each is stored as
_COLUMN_DTYPES = {"int": np.int64, "float": np.float64, "bool": np.bool_, "str": np.str_}


class CheckpointError(ValueError):
    """A file that is not a checkpoint this code can load; the message names file and fault."""


def qualified_name(cls) -> str:
    """``module.QualName`` of a class, as checkpoints name it."""
    return f"{cls.__module__}.{cls.__qualname__}"


# ------------------------------------------------------------------------------ classes
def _registered_controllers() -> dict:
    """Qualified class name -> registry name of every registered controller (no imports)."""
    import controllers
    return {target.replace(":", "."): name for name, target in controllers._REGISTRY.items()}


def controller_class(name: str):
    """The registered controller class whose qualified name is ``name``, or None."""
    registry_name = _registered_controllers().get(name)
    if registry_name is None:
        return None
    import controllers
    return controllers.controller_class(registry_name)


def _object_class(name: str):
    """The class an ``object`` value may name, or None when it may not name ``name``."""
    if name in DATA_CLASSES:
        return getattr(importlib.import_module(DATA_CLASSES[name]), name.rsplit(".", 1)[1])
    if _registered_controllers().get(name) in (None, *_OWN_FORMAT):
        return None
    return controller_class(name)


# ----------------------------------------------------------------------------- encoding
class Encoder:
    """Turns a state (attribute values) into JSON values plus arrays for ``arrays.npz``.

    Call :meth:`encode` once per attribute; :attr:`arrays` then holds the arrays to write.
    An unsupported value raises ``TypeError`` naming where it sits (``where``).
    """

    def __init__(self):
        self.arrays: dict = {}
        self._seen: dict = {}       # id -> JSON of an object or array already written
        self._alive: list = []      # what _seen refers to, kept alive so ids stay unique

    def encode(self, value, where: str):
        """The JSON value of ``value`` (``where`` names it in error messages)."""
        kind = type(value)
        if value is None or kind in (bool, int, str):
            return value
        if kind is float:
            return value if math.isfinite(value) else {"type": "float", "value": repr(value)}
        if isinstance(value, np.generic):
            return self._scalar(value, where)
        if kind is list:
            return (self._records(value)
                    or [self.encode(v, f"{where}[{i}]") for i, v in enumerate(value)])
        if kind is tuple:
            return {"type": "tuple", "items": self.encode(list(value), where)}
        if kind is dict:
            if any(type(k) not in _KEY_TYPES for k in value):
                raise TypeError(f"{where}: dict keys must be strings, numbers, booleans or None")
            return {"type": "dict", "items": [[self.encode(k, f"{where} key"),
                                               self.encode(v, f"{where}[{k!r}]")]
                                              for k, v in value.items()]}
        if kind is deque:
            return self._table(value) or {"type": "deque", "maxlen": value.maxlen,
                                          "items": self.encode(list(value), where)}
        if kind is np.ndarray:
            return self._array(value, where)
        if isinstance(value, torch.Tensor):
            return {"type": "tensor",
                    "array": self._store(value.detach().cpu().numpy(), where)}
        if isinstance(value, np.random.Generator):
            return {"type": "numpy.Generator",
                    "state": self.encode(value.bit_generator.state, f"{where}.bit_generator")}
        if isinstance(value, PurePath):
            return {"type": "path", "value": str(value)}
        if _object_class(qualified_name(kind)) is kind:
            return self._object(value, where)
        raise TypeError(f"{where}: a {kind.__module__}.{kind.__qualname__} cannot be stored in "
                        "a checkpoint")

    def _scalar(self, value, where):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"{where}: numpy scalars of dtype {value.dtype} cannot be stored")
        return {"type": "scalar", "dtype": value.dtype.str, "value": self.encode(value.item(),
                                                                                 where)}

    def _array(self, value, where):
        """An array, once per object: the same array met again gets the same key."""
        if id(value) not in self._seen:
            self._seen[id(value)] = self._store(value, where)
            self._alive.append(value)
        return self._seen[id(value)]

    def _store(self, array, where):
        if array.dtype.hasobject:
            raise TypeError(f"{where}: arrays of Python objects cannot be stored")
        key = f"a{len(self.arrays)}"
        self.arrays[key] = array
        return {"type": "array", "key": key}

    def _object(self, value, where):
        if id(value) in self._seen:
            return self._seen[id(value)]
        ref = len(self._alive)
        self._seen[id(value)] = {"type": "ref", "id": ref}
        self._alive.append(value)
        attributes = {k: self.encode(v, f"{where}.{k}") for k, v in vars(value).items()}
        return {"type": "object", "class": qualified_name(type(value)), "id": ref,
                "attributes": attributes}

    def _table(self, items):
        """A deque of equal tuples (ints, floats, arrays of one shape) as columns, else None."""
        if not items or any(type(t) is not tuple or len(t) != len(items[0]) for t in items):
            return None
        columns = [_column([t[i] for t in items]) for i in range(len(items[0]))]
        if any(c is None for c in columns):
            return None
        return {"type": "table", "maxlen": items.maxlen, "kinds": [k for k, _ in columns],
                "columns": [self._store(a, "table") for _, a in columns]}

    def _records(self, items):
        """A list of dicts with str keys whose values per key are of one kind, as columns
        (a key may be missing from some dicts; each dict keeps its key order), else None."""
        if not items or any(type(d) is not dict for d in items):
            return None
        layouts, layout_of = [], []
        for d in items:
            keys = list(d)
            if keys not in layouts:
                layouts.append(keys)
            layout_of.append(layouts.index(keys))
        names = list(dict.fromkeys(k for keys in layouts for k in keys))
        if any(type(k) is not str for k in names):
            return None
        columns = {k: _column([d[k] for d in items if k in d]) for k in names}
        if any(c is None for c in columns.values()):
            return None
        return {"type": "records", "layouts": layouts,
                "layout": self._store(np.array(layout_of, dtype=np.int64), "records"),
                "kinds": {k: c[0] for k, c in columns.items()},
                "columns": {k: self._store(c[1], "records") for k, c in columns.items()}}


def _column(values):
    """``(kind, array)`` of values that are all of one storable kind, else None."""
    kind = type(values[0])
    if any(type(v) is not kind for v in values):
        return None
    if kind is np.ndarray:
        first = values[0]
        if first.dtype.hasobject or any(v.shape != first.shape or v.dtype != first.dtype
                                        for v in values):
            return None
        return "array", np.stack(values)
    name = kind.__name__
    if name not in _COLUMN_DTYPES or (kind is str and any(v.endswith("\0") for v in values)):
        return None          # numpy's strings drop trailing NULs: not exact
    try:
        return name, np.array(values, dtype=_COLUMN_DTYPES[name])
    except OverflowError:    # an int beyond 64 bits
        return None


# ----------------------------------------------------------------------------- decoding
class Decoder:
    """Turns the JSON values of a checkpoint back into a state, with the file's arrays.

    Every malformed value raises :class:`CheckpointError` naming the file and where the value
    sits. After the last :meth:`decode`, :meth:`finish` checks that every array was used.
    """

    def __init__(self, arrays: dict, path):
        self.path = Path(path)
        self._arrays = arrays
        self._used: dict = {}       # array key -> the array handed out (shared stays shared)
        self._objects: dict = {}    # object id -> the object rebuilt

    def fail(self, where: str, problem: str):
        """Raise the :class:`CheckpointError` of ``problem`` at ``where``."""
        raise CheckpointError(f"checkpoint {self.path}: {where}: {problem}")

    def decode(self, node, where: str):
        """The value the JSON ``node`` stands for."""
        if node is None or type(node) in (bool, int, str, float):
            return node
        if type(node) is list:
            return [self.decode(v, f"{where}[{i}]") for i, v in enumerate(node)]
        kind = node.get("type") if type(node) is dict else None
        if type(kind) is not str or kind not in _DECODERS:
            found = kind if type(node) is dict else type(node).__name__
            self.fail(where, f"not a value a checkpoint holds (type {found!r})")
        return _DECODERS[kind](self, node, where)

    def decode_state(self, saved: dict) -> dict:
        """Attribute name -> value of a checkpoint's JSON ``state``."""
        try:
            return {name: self.decode(node, name) for name, node in saved.items()}
        except RecursionError:
            self.fail("state", "nested too deeply")

    def finish(self):
        """Refuse arrays that nothing in the state refers to."""
        unused = sorted(set(self._arrays) - set(self._used))
        if unused:
            self.fail("arrays.npz", f"holds arrays nothing refers to: {unused[:5]}")

    # the value types, one method each --------------------------------------------------
    def _fields(self, node, where, *names):
        """The entries ``names`` of ``node``, which must hold exactly those and its type."""
        if set(node) != {"type", *names}:
            self.fail(where, f"a {node['type']!r} value needs the entries {sorted(names)}, "
                             f"has {sorted(set(node) - {'type'})}")
        return [node[n] for n in names]

    def _float(self, node, where):
        (value,) = self._fields(node, where, "value")
        if value not in ("nan", "inf", "-inf"):
            self.fail(where, f"float {value!r} is not nan, inf or -inf")
        return float(value)

    def _tuple(self, node, where):
        (items,) = self._fields(node, where, "items")
        return tuple(self._list(items, where))

    def _list(self, items, where):
        value = self.decode(items, where)
        if type(value) is not list:
            self.fail(where, "items must be a list")
        return value

    def _dict(self, node, where):
        (items,) = self._fields(node, where, "items")
        pairs = self._list(items, where)
        if any(type(p) is not list or len(p) != 2 or type(p[0]) not in _KEY_TYPES
               for p in pairs):
            self.fail(where, "dict items must be [key, value] pairs with plain keys")
        return {k: v for k, v in pairs}

    def _deque(self, node, where):
        maxlen, items = self._fields(node, where, "maxlen", "items")
        return deque(self._list(items, where), maxlen=self._maxlen(maxlen, where))

    def _maxlen(self, maxlen, where):
        if maxlen is not None and (type(maxlen) is not int or maxlen < 0):
            self.fail(where, f"maxlen {maxlen!r} is not a non-negative integer or null")
        return maxlen

    def _array(self, node, where):
        (key,) = self._fields(node, where, "key")
        if type(key) is not str or key not in self._arrays:
            self.fail(where, f"refers to array {key!r}, which arrays.npz does not hold")
        if key not in self._used:
            self._used[key] = self._arrays[key]
        return self._used[key]

    def _tensor(self, node, where):
        (array,) = self._fields(node, where, "array")
        value = self.decode(array, where)
        if type(value) is not np.ndarray:
            self.fail(where, "a tensor needs an array")
        try:
            return torch.from_numpy(value.copy())
        except TypeError as exc:
            self.fail(where, f"cannot be a tensor: {exc}")

    def _scalar(self, node, where):
        dtype, value = self._fields(node, where, "dtype", "value")
        try:
            dtype = np.dtype(dtype)
        except TypeError:
            dtype = None
        if dtype is None or dtype.kind not in "biuf":
            self.fail(where, f"scalar dtype {node['dtype']!r} is not a number type")
        try:
            return dtype.type(self.decode(value, where))
        except (TypeError, ValueError, OverflowError) as exc:
            self.fail(where, f"not a {dtype} scalar: {exc}")

    def _generator(self, node, where):
        (state,) = self._fields(node, where, "state")
        state = self.decode(state, where)
        name = state.get("bit_generator") if type(state) is dict else None
        if type(name) is not str or name not in _BIT_GENERATORS:
            found = name if type(name) is str else type(name).__name__
            self.fail(where, f"bit generator {found!r} is not one of {_BIT_GENERATORS}")
        bit_generator = getattr(np.random, name)()
        try:
            bit_generator.state = state
        except Exception as exc:            # numpy checks the state: any complaint is the file's
            self.fail(where, f"not a {name} state: {type(exc).__name__}: {exc}")
        return np.random.Generator(bit_generator)

    def _path(self, node, where):
        (value,) = self._fields(node, where, "value")
        if type(value) is not str:
            self.fail(where, "a path must be a string")
        return Path(value)

    def _object(self, node, where):
        name, ref, attributes = self._fields(node, where, "class", "id", "attributes")
        cls = _object_class(name) if type(name) is str else None
        if cls is None:
            self.fail(where, f"class {name!r} is not one a checkpoint may hold")
        if type(ref) is not int or ref in self._objects:
            self.fail(where, f"object id {ref!r} is not a new integer")
        if type(attributes) is not dict:
            self.fail(where, "attributes must be a JSON object")
        obj = object.__new__(cls)           # no __init__, no __setstate__: nothing runs
        self._objects[ref] = obj
        vars(obj).update({k: self.decode(v, f"{where}.{k}") for k, v in attributes.items()})
        return obj

    def _ref(self, node, where):
        (ref,) = self._fields(node, where, "id")
        if type(ref) is not int or ref not in self._objects:
            self.fail(where, f"refers to object {ref!r}, which comes nowhere before")
        return self._objects[ref]

    def _table(self, node, where):
        maxlen, kinds, columns = self._fields(node, where, "maxlen", "kinds", "columns")
        if type(kinds) is not list or type(columns) is not list or len(kinds) != len(columns):
            self.fail(where, "a table needs as many kinds as columns")
        arrays = [self.decode(c, where) for c in columns]
        n = len(arrays[0]) if arrays and getattr(arrays[0], "ndim", 0) else 0
        values = [self._column(k, a, n, where) for k, a in zip(kinds, arrays)]
        return deque(zip(*values), maxlen=self._maxlen(maxlen, where))

    def _records(self, node, where):
        layouts, layout, kinds, columns = self._fields(node, where, "layouts", "layout",
                                                       "kinds", "columns")
        if (type(layouts) is not list or any(type(keys) is not list or any(
                type(k) is not str for k in keys) for keys in layouts)
                or type(kinds) is not dict or type(columns) is not dict
                or set(kinds) != set(columns)):
            self.fail(where, "records need layouts and one kind per column")
        layout = self.decode(layout, where)
        if (type(layout) is not np.ndarray or layout.dtype.kind != "i" or layout.ndim != 1
                or (len(layout) and not 0 <= layout.min() <= layout.max() < len(layouts))):
            self.fail(where, "the layout of each record must index the layouts")
        layout = layout.tolist()
        rows_with = {k: 0 for k in columns}
        for i in layout:
            for k in layouts[i]:
                if k not in rows_with:
                    self.fail(where, f"layout key {k!r} has no column")
                rows_with[k] += 1
        values = {k: iter(self._column(kinds[k], self.decode(columns[k], where), rows_with[k],
                                       f"{where}[{k!r}]"))
                  for k in columns}
        return [{k: next(values[k]) for k in layouts[i]} for i in layout]

    def _column(self, kind, array, n, where):
        """The values of one table column of ``n`` rows, as Python values or row arrays."""
        ok = (type(kind) is str and type(array) is np.ndarray and array.ndim >= 1
              and len(array) == n)
        if ok and kind == "array":
            return [row.copy() for row in array]
        if ok and kind in _COLUMN_DTYPES and array.ndim == 1 \
                and array.dtype.kind == np.dtype(_COLUMN_DTYPES[kind]).kind:
            return array.tolist()
        self.fail(where, f"a column of kind {kind!r} needs a 1-d array of {n} rows")


_DECODERS = {"float": Decoder._float, "tuple": Decoder._tuple, "dict": Decoder._dict,
             "deque": Decoder._deque, "array": Decoder._array, "tensor": Decoder._tensor,
             "scalar": Decoder._scalar, "numpy.Generator": Decoder._generator,
             "path": Decoder._path, "object": Decoder._object, "ref": Decoder._ref,
             "table": Decoder._table, "records": Decoder._records}


# ----------------------------------------------------------------------------- the file
def write(path, class_name: str, state: dict, arrays: dict) -> Path:
    """Write a checkpoint atomically: a crash while writing leaves the previous file intact.

    Parameters
    ----------
    path : str or os.PathLike
        The file; its folder must exist.
    class_name : str
        Qualified name of the controller class that reads it back.
    state : dict
        Attribute name -> JSON value (from :class:`Encoder`).
    arrays : dict
        Array key -> numpy array (:attr:`Encoder.arrays`).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = Path(path)
    manifest = {"format": FORMAT, "version": VERSION, "class": class_name, "state": state}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            _write_archive(handle, manifest, arrays)
            handle.flush()
            os.fsync(handle.fileno())       # on disk before it replaces the old file
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)         # a failed or interrupted save leaves no .tmp
    return path


def _write_archive(handle, manifest: dict, arrays: dict) -> None:
    """The zip of ``checkpoint.json`` and ``arrays.npz`` into the open file ``handle``."""
    npz = io.BytesIO()
    np.savez(npz, allow_pickle=False, **arrays)
    with zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr(MANIFEST, json.dumps(manifest, allow_nan=False,
                                              separators=(",", ":")))
        archive.writestr(ARRAYS, npz.getvalue())


def read(path) -> tuple:
    """The class name, JSON state and arrays of a checkpoint, after checking its frame.

    Returns
    -------
    class_name : str
    state : dict
        Attribute name -> JSON value (decode each with :class:`Decoder`).
    arrays : dict
        Array key -> numpy array.

    Raises
    ------
    FileNotFoundError
        If ``path`` is not a file.
    CheckpointError
        If the file is not a zip of ``checkpoint.json`` and ``arrays.npz``, or its format or
        version is not this code's.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            members = sorted(archive.namelist())
            if members != sorted((MANIFEST, ARRAYS)):
                raise CheckpointError(_foreign_archive(path, members))
            manifest = json.loads(archive.read(MANIFEST).decode("utf-8"))
            arrays = _read_arrays(archive.read(ARRAYS), path)
    except CheckpointError:
        raise
    except Exception as exc:     # whatever a damaged zip or JSON raises: the file is at fault
        raise CheckpointError(f"{path} is not a readable controller checkpoint: "
                              f"{type(exc).__name__}: {exc}") from exc
    _check_manifest(manifest, path)
    return manifest["class"], manifest["state"], arrays


def _foreign_archive(path, members) -> str:
    """Why a zip that is not a checkpoint of this format is refused."""
    if any(m == "data.pkl" or m.endswith("/data.pkl") for m in members):
        return (f"{path} is a pickled torch file (the checkpoint format before version "
                f"{VERSION}): it is not loaded, since unpickling can run any code")
    if "data" in members and "policy.pth" in members:
        return (f"{path} is a stable-baselines3 zip (PPO.save): it is not loaded, since "
                "stable-baselines3 unpickles parts of it, which can run any code")
    return (f"{path} is not a readable controller checkpoint: a zip of {members[:5]}, not of "
            f"{MANIFEST} and {ARRAYS}")


def _read_arrays(data: bytes, path) -> dict:
    """The arrays of ``arrays.npz`` (one ``.npy`` member each), never unpickled."""
    arrays = {}
    with zipfile.ZipFile(io.BytesIO(data)) as npz:
        for member in npz.namelist():
            if not member.endswith(".npy"):
                raise CheckpointError(f"checkpoint {path}: arrays.npz holds {member!r}, "
                                      "not a .npy array")
            with npz.open(member) as handle:
                arrays[member[:-4]] = np.lib.format.read_array(handle, allow_pickle=False)
    return arrays


def _check_manifest(manifest, path) -> None:
    keys = ("format", "version", "class", "state")
    if type(manifest) is not dict or set(manifest) != set(keys):
        found = sorted(manifest) if type(manifest) is dict else type(manifest).__name__
        raise CheckpointError(f"{path} is not a controller checkpoint: {MANIFEST} needs the "
                              f"entries {sorted(keys)}, has {found}")
    if manifest["format"] != FORMAT:
        raise CheckpointError(f"{path} is not a controller checkpoint: format "
                              f"{manifest['format']!r}, expected {FORMAT!r}")
    if manifest["version"] != VERSION:
        raise CheckpointError(f"{path} has checkpoint format version {manifest['version']!r}; "
                              f"this code reads version {VERSION}")
    if type(manifest["class"]) is not str or type(manifest["state"]) is not dict:
        raise CheckpointError(f"{path} is not a controller checkpoint: 'class' must be a "
                              "string and 'state' a JSON object")


def check_attributes(path, state: dict, fresh, not_saved=(), rebuilt=()) -> None:
    """Refuse a state whose attributes are not those of the ``fresh`` controller it fills.

    Names must match exactly (but for ``not_saved``, which the fresh controller recomputes);
    where both values are set, their types must match, and for arrays their shape and dtype
    too (a wrong-size buffer fails here, not a day later). ``rebuilt`` values (network
    weights, a planner's state) are loaded into the fresh objects, which check them.
    """
    expected_names = set(vars(fresh)) - set(not_saved)
    missing, extra = sorted(expected_names - set(state)), sorted(set(state) - expected_names)
    if missing or extra:
        raise CheckpointError(f"checkpoint {path}: the state of a {type(fresh).__name__} "
                              f"lacks {missing} and has unknown {extra}")
    for name, value in state.items():
        expected = getattr(fresh, name)
        if name in rebuilt or value is None or expected is None:
            continue
        if type(value) is not type(expected):
            raise CheckpointError(f"checkpoint {path}: {name} is of type "
                                  f"{type(value).__name__}, expected {type(expected).__name__}")
        if type(value) is np.ndarray and (value.shape, value.dtype) != (expected.shape,
                                                                        expected.dtype):
            raise CheckpointError(f"checkpoint {path}: {name} has shape {value.shape} "
                                  f"({value.dtype}), expected {expected.shape} "
                                  f"({expected.dtype})")


# ----------------------------------------------------------------------- torch modules
# Learned attributes a network (or one of its submodules) keeps beside its weights.
_MODULE_EXTRAS = ("normalizer", "optimizer", "_trainings")
_EXTRA_TYPES = {"normalizer": Normalizer, "_trainings": int}


def module_state(module) -> dict:
    """Weights, train/eval flags and learned extras (normaliser, Adam state) of a network.

    Parameters
    ----------
    module : torch.nn.Module
        A network whose submodules may carry the attributes ``normalizer``, ``optimizer``
        (``torch.optim.Adam`` or None) and ``_trainings``.

    Returns
    -------
    dict
        ``weights`` (its ``state_dict``), ``training`` (each submodule's flag, by name) and
        ``extras`` (submodule name -> those attributes, the optimiser as its state dict).
    """
    extras = {}
    for name, sub in module.named_modules():
        own = {a: vars(sub)[a] for a in _MODULE_EXTRAS if a in vars(sub)}
        optimizer = own.get("optimizer")
        if optimizer is not None:
            if type(optimizer) is not torch.optim.Adam:
                raise TypeError(f"{name or 'network'}: only Adam optimisers are checkpointed, "
                                f"got {type(optimizer).__name__}")
            own["optimizer"] = optimizer.state_dict()
        if own:
            extras[name] = own
    return {"weights": dict(module.state_dict()),
            "training": {name: sub.training for name, sub in module.named_modules()},
            "extras": extras}


def load_module_state(module, state, path, where: str) -> None:
    """Load :func:`module_state` output into a freshly built ``module`` of the same layout.

    Raises
    ------
    CheckpointError
        If the entries, weight names or shapes do not fit ``module``.
    """
    def fail(problem):
        raise CheckpointError(f"checkpoint {path}: {where}: {problem}")

    if type(state) is not dict or set(state) != {"weights", "training", "extras"}:
        fail("a network needs the entries weights, training and extras")
    subs = dict(module.named_modules())
    training, extras = state["training"], state["extras"]
    if type(training) is not dict or set(training) != set(subs):
        fail(f"train/eval flags for {list(training)[:5] if type(training) is dict else '?'}, "
             f"expected for {list(subs)[:5]}")
    if type(extras) is not dict or not set(extras) <= set(subs):
        fail("extras of submodules the network does not have")
    try:
        module.load_state_dict(state["weights"], strict=True)
    except Exception as exc:    # torch names missing, unexpected and misshapen weights
        fail(f"weights do not fit: {type(exc).__name__}: {exc}")
    for name, flag in training.items():
        subs[name].training = bool(flag)
    for name, own in extras.items():
        if type(own) is not dict or not set(own) <= set(vars(subs[name])) & set(_MODULE_EXTRAS):
            fail(f"extras of {name or 'the network'} are not among {_MODULE_EXTRAS}")
        for attr, value in own.items():
            if value is not None and attr == "optimizer":
                value = _adam(subs[name], value, fail)
            elif value is not None and not isinstance(value, _EXTRA_TYPES[attr]):
                fail(f"{name or 'network'}.{attr} is a {type(value).__name__}")
            setattr(subs[name], attr, value)


def _adam(module, state, fail):
    """An Adam optimiser over ``module``'s parameters with a saved state dict."""
    optimizer = torch.optim.Adam(module.parameters())
    try:
        optimizer.load_state_dict(state)
    except Exception as exc:    # torch checks the state: any complaint is the file's
        fail(f"Adam state does not fit: {type(exc).__name__}: {exc}")
    return optimizer
