"""The controller protocol and a small base class that validates options.

Every controller, from a fixed action to the neural-dynamics MPC, is driven the same way by
:func:`toolkit.rollout`: ``reset`` once per episode with the plant's spec (and its model, for
model-based control), ``act`` every step to get an *absolute* action in plant units, and
``observe`` after every step with what happened (learners use it; others ignore it).
"""
from __future__ import annotations

import inspect

from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from plants import checks
from plants.spec import PlantModel, PlantSpec, Transition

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
    """

    name: str

    def reset(self, spec: PlantSpec, model: PlantModel | None, seed: int | None) -> None:
        """Prepare for a new episode on the plant described by ``spec``."""

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        """Absolute action in plant units for observation ``obs``."""

    def observe(self, transition: Transition) -> None:
        """Receive the outcome of the last step (learners only)."""


class BaseController:
    """Convenience base: option validation, spec bookkeeping, no-op ``observe``.

    Subclasses declare ``OPTIONS = {name: default}``; ``__init__`` rejects any other keyword,
    and each option becomes an attribute. They implement :meth:`act` and may extend
    :meth:`reset` (call ``super().reset(...)`` first).
    """

    name = "controller"
    OPTIONS: dict = {}
    forecast_steps = 0
    needs_model = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # ``inspect.signature``, ``help()`` and notebooks' completion show the declared
        # options, not ``(**options)``, for a class that takes its options through this
        # ``__init__`` (one whose own ``__init__`` takes only ``**options``).
        init = inspect.signature(cls.__init__).parameters.values()
        if [p.kind for p in init][1:] == [inspect.Parameter.VAR_KEYWORD]:
            cls.__signature__ = inspect.Signature(
                [inspect.Parameter(key, inspect.Parameter.KEYWORD_ONLY, default=default)
                 for key, default in cls.OPTIONS.items()]
                + [inspect.Parameter("name", inspect.Parameter.KEYWORD_ONLY,
                                     default=cls.name)])

    def __init__(self, **options):
        checks.reject_unknown_options(f"controller {self.name!r}", options,
                                      [*self.OPTIONS, "name"])
        for key, default in self.OPTIONS.items():
            value = options.get(key, default)
            # A switch is a switch: "no" or 0 must not silently mean True or False.
            if isinstance(default, bool):
                value = checks.switch(value, f"controller {self.name!r}: option {key!r}")
            setattr(self, key, value)
        if "name" in options:
            self.name = str(options["name"])
        self.options = dict(options)
        self.spec: PlantSpec | None = None
        self.model: PlantModel | None = None
        self.train_env_steps = 0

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
