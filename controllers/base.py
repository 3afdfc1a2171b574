"""The controller protocol and a small base class that validates options.

Every controller, from a fixed action to the neural-dynamics MPC, is driven the same way by
:func:`toolkit.rollout`: ``reset`` once per episode with the plant's spec (and its model, for
model-based control), ``act`` every step to get an *absolute* action in plant units, and
``observe`` after every step with what happened (learners use it; others ignore it).
"""
from __future__ import annotations

from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from plants.spec import PlantModel, PlantSpec, Transition

from .options import Configurable, option

__all__ = ["Controller", "BaseController", "weight_matrix", "set_plant_maker", "make_plant"]

# How a controller that trains on a simulator of its own (``ppo``) turns a plant registry name
# into a plant. Controllers do not import plants (the layers, tests/test_layers.py): the
# toolkit, which sits on both, installs plants.make here when it is imported.
_plant_maker = None


def set_plant_maker(maker) -> None:
    """Install ``maker(name, **options) -> plant`` for :func:`make_plant`.

    ``import toolkit`` installs :func:`plants.make`; a program that drives controllers
    without the toolkit may install its own.
    """
    global _plant_maker
    if not callable(maker):
        raise TypeError(f"a plant maker must be callable, got {maker!r}")
    _plant_maker = maker


def make_plant(name: str, **options):
    """Plant ``name`` built with ``options`` by the installed plant maker.

    Raises
    ------
    RuntimeError
        If none is installed: ``import toolkit``, or pass a plant factory instead of a name.
    """
    if _plant_maker is None:
        raise RuntimeError(f"no plant maker to build plant {name!r}: import toolkit (it "
                           "installs plants.make), or pass a plant factory instead of a name")
    return _plant_maker(name, **options)


def weight_matrix(value, n: int, what: str, owner: str):
    """A weight option given as ``n`` diagonal weights or an ``n``×``n`` matrix, checked.

    ``None`` passes through (the caller's default applies).
    """
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim <= 1:
        arr = np.diag(np.broadcast_to(arr, (n,)))
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
        raise ValueError(f"controller {owner!r}: {what} must be {n} weights or an {n}x{n} "
                         f"matrix, got shape {np.shape(value)}")
    return arr


@runtime_checkable
class Controller(Protocol):
    """What :func:`toolkit.rollout` needs from a controller.

    Attributes
    ----------
    name : str
        Label used in result tables.
    forecast_steps : int
        How many steps of disturbance forecast ``act`` wants in ``info["forecast"]`` (0: none).
    train_env_steps : int
        Environment steps this controller has learned from (0 for non-learners).
    needs_model : bool
        Optional. When False, :func:`toolkit.rollout` does not build the plant's casadi model
        for ``reset`` (it passes ``None``); objects without the attribute get the model.
    fallback_counts : dict
        Optional. ``{kind: steps}`` of the steps in which the controller fell back to a
        substitute action (the linear MPC's ``"slack"``, ``"plan"``, ``"hold"``), counted
        from ``reset`` on: :func:`toolkit.compare` reports the scored steps of each kind as
        the KPI column ``fallback_<kind>_steps``.
    """

    name: str

    def reset(self, spec: PlantSpec, model: PlantModel | None, seed: int | None) -> None:
        """Prepare for a new episode on the plant described by ``spec``."""

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        """Absolute action in plant units for observation ``obs``."""

    def observe(self, transition: Transition) -> None:
        """Receive the outcome of the last step (learners only)."""


class BaseController(Configurable):
    """Convenience base: declared options, spec bookkeeping, no-op ``observe``.

    Subclasses declare their options as annotated class attributes
    (:mod:`controllers.options`); construction rejects any other keyword, runs each option's
    check and makes each option an attribute. They implement :meth:`act` and may extend
    :meth:`reset` (call ``super().reset(...)`` first) and ``__post_init__`` (checks across
    options; call ``super().__post_init__()``).

    Parameters
    ----------
    name : str
        The label this instance reports (default the registry name of its class).
    """

    name: str = option("controller", lambda value, what: str(value))
    _TRAILING = ("name",)
    forecast_steps = 0
    needs_model = False

    def __init__(self, **options):
        self.spec: PlantSpec | None = None
        self.model: PlantModel | None = None
        self.train_env_steps = 0
        super().__init__(**options)

    def _owner(self, options: dict) -> str:
        return f"controller {options.get('name', type(self).name)!r}"

    def reset(self, spec: PlantSpec, model: PlantModel | None = None,
              seed: int | None = None) -> None:
        if self.needs_model and model is None:
            raise ValueError(f"controller {self.name!r} needs a plant model, and plant "
                             f"{spec.name!r} provided none")
        self.spec = spec
        self.model = model
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        raise NotImplementedError

    def observe(self, transition: Transition) -> None:
        return None

    def _vector_option(self, value, length: int, what: str) -> np.ndarray:
        """An option given as a scalar or a sequence, as a checked float array of ``length``."""
        arr = np.broadcast_to(np.asarray(value, dtype=float), (length,)).copy() \
            if np.ndim(value) == 0 else np.asarray(value, dtype=float)
        if arr.shape != (length,):
            raise ValueError(f"controller {self.name!r}: {what} must have {length} entries, "
                             f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"controller {self.name!r}: {what} has non-finite entries {arr}")
        return arr

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"{type(self).__name__}({opts})"
