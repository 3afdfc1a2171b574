"""Plants: the physics and simulators that controllers act on.

Each plant is a :class:`gymnasium.Env` whose ``step`` is one control interval, with a
:class:`~plants.spec.PlantSpec` in ``env.plant_spec`` and a casadi model from ``env.model()``.

>>> import plants
>>> plants.names()
['datacenter', 'single-zone', 'datacenter-eplus']
>>> env = plants.make("datacenter", city="SF", days=7)

They are also registered with gymnasium (:data:`GYMNASIUM_IDS`), so its ``make``, wrappers and
checkers work on them: ``gymnasium.make("hvac-toolkit/DataCenter-v0", days=7)`` once
``plants`` is imported, or ``gymnasium.make("plants:hvac-toolkit/DataCenter-v0")`` without.
"""
from __future__ import annotations

import importlib
import inspect

from .checks import reject_unknown_options
from .spec import PlantModel, PlantSpec, Transition

__all__ = ["names", "make", "plant_class", "plant_options", "PlantSpec", "PlantModel",
           "Transition", "GYMNASIUM_IDS"]

# name -> "module:class"; a new plant is one module plus one line here.
_REGISTRY = {
    "datacenter": "plants.datacenter.embedded:DataCenterPlant",
    "single-zone": "plants.single_zone:SingleZonePlant",
    "datacenter-eplus": "plants.datacenter.eplus:DataCenterEplusPlant",
}


def names() -> list[str]:
    """Names accepted by :func:`make`, in registry order."""
    return list(_REGISTRY)


def plant_class(name: str):
    """The class registered under ``name``; ``ValueError`` listing valid names otherwise."""
    try:
        target = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown plant {name!r}; available plants: {names()}") from None
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)


def plant_options(name: str) -> dict:
    """``{option: default}`` of plant ``name``: the keyword arguments its class declares
    (the one declaration that ``inspect.signature``, the CLI and the sweep read)."""
    parameters = inspect.signature(plant_class(name)).parameters.values()
    return {p.name: p.default for p in parameters if p.kind is inspect.Parameter.KEYWORD_ONLY}


def make(name: str, **options):
    """Build the plant ``name`` with keyword ``options`` (see each plant's docstring).

    Raises
    ------
    ValueError
        If ``name`` is not a registered plant.
    TypeError
        If an option is not understood by that plant (the message lists the valid ones).
    """
    reject_unknown_options(f"plant {name!r}", options, plant_options(name))
    return plant_class(name)(**options)


#: The gymnasium id of each registered plant (the episode ends itself: no ``TimeLimit``).
GYMNASIUM_IDS = {"datacenter": "hvac-toolkit/DataCenter-v0",
                 "single-zone": "hvac-toolkit/SingleZone-v0",
                 "datacenter-eplus": "hvac-toolkit/DataCenterEnergyPlus-v0"}


def _register_with_gymnasium() -> None:
    import gymnasium
    for name, env_id in GYMNASIUM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=_REGISTRY[name])


_register_with_gymnasium()
