"""A :class:`~plants.spec.PlantSpec` to and from plain JSON data, for files that outlive a run.

Saved results and stored rollouts keep the spec of the plant that made them, so a plot or an
analysis of a file needs no plant registry (the plant may be unregistered, renamed or
changed since). The encoding follows the dataclass fields, so a field added to the spec is
saved without changes here:

- numbers, strings, booleans and None stay as they are; ``inf`` and ``-inf`` (rate limits
  without a limit) become the strings ``"inf"`` and ``"-inf"``, NaN becomes ``"nan"``, since
  JSON has none of them;
- tuples and lists become lists, and mappings objects (their keys are strings);
- a nested dataclass of :mod:`plants.spec` (such as ``FlowDemand``) becomes
  ``{"dataclass": "<name>", "fields": {...}}``; no other class is read back, so a file names
  nothing that could run.

Reading turns lists back into tuples (every sequence field of the spec is a tuple) and builds
the spec through its constructor, so its checks run on what a file holds.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

from . import spec as spec_module
from .spec import PlantSpec

__all__ = ["spec_to_json", "spec_from_json"]

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _encode(value: Any, where: str) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if hasattr(value, "item") and getattr(value, "shape", None) == ():   # a numpy scalar
        return _encode(value.item(), where)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        name = type(value).__name__
        if getattr(spec_module, name, None) is not type(value):
            raise TypeError(f"{where}: {name} is not a dataclass of plants.spec")
        return {"dataclass": name,
                "fields": {f.name: _encode(getattr(value, f.name), f"{where}.{f.name}")
                           for f in dataclasses.fields(value)}}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        items = value.tolist() if hasattr(value, "tolist") else value
        return [_encode(v, f"{where}[{i}]") for i, v in enumerate(items)]
    if isinstance(value, dict):
        return {str(k): _encode(v, f"{where}[{k!r}]") for k, v in value.items()}
    raise TypeError(f"{where}: {type(value).__name__} values cannot be saved")


def _decode(value: Any, where: str) -> Any:
    if isinstance(value, str):
        return _NON_FINITE.get(value, value)
    if isinstance(value, list):
        return tuple(_decode(v, f"{where}[{i}]") for i, v in enumerate(value))
    if isinstance(value, dict):
        if set(value) == {"dataclass", "fields"}:
            cls = getattr(spec_module, str(value["dataclass"]), None)
            if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
                raise ValueError(f"{where}: {value['dataclass']!r} is not a dataclass of "
                                 "plants.spec")
            return cls(**{k: _decode(v, f"{where}.{k}") for k, v in value["fields"].items()})
        return {k: _decode(v, f"{where}[{k!r}]") for k, v in value.items()}
    return value


def spec_to_json(spec: PlantSpec) -> dict:
    """``spec`` as JSON data (see the module docstring)."""
    return _encode(spec, "spec")["fields"]


def spec_from_json(data: dict) -> PlantSpec:
    """The :class:`PlantSpec` that :func:`spec_to_json` wrote.

    Raises
    ------
    ValueError
        ``data`` is not a spec: unknown fields, or values the spec's checks refuse.
    """
    if not isinstance(data, dict):
        raise ValueError(f"a saved plant spec is a JSON object, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(PlantSpec)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"a saved plant spec has unknown fields {unknown}")
    try:
        return PlantSpec(**{k: _decode(v, f"spec.{k}") for k, v in data.items()})
    except TypeError as exc:
        raise ValueError(f"a saved plant spec cannot be read: {exc}") from None
