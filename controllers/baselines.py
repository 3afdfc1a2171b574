"""Baselines that need no model: a fixed action, the building's own control, a random walk.

``rule-based`` is the paper's baseline: what the EnergyPlus example
``2ZoneDataCenterHVAC_wEconomizer`` does by itself. On a plant with a built-in control
(``plant.has_building_control``: both data-center simulators) the rollout lets the building
run itself — on EnergyPlus nothing the example controls is actuated, and the embedded plant
applies the same law (its single-zone cooling set-point manager and VAV boxes; see
:class:`plants.datacenter.DataCenterPlant`). On other plants it holds a fixed action,
the plant's ``spec.baseline_action`` (data center: 16 °C and 7 kg/s per zone). The fixed 16 °C / 7 kg/s rule of earlier versions is
``controllers.make("constant", action=(16, 16, 7, 7))``.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from plants import checks

from plants.actions import delta_scale, delta_to_action

from .base import BaseController
from .options import option

__all__ = ["ConstantController", "RuleBasedController", "RandomController"]


class ConstantController(BaseController):
    """Applies the same absolute action every step.

    Parameters
    ----------
    action : array_like, optional
        Absolute action in plant units; default the plant's nominal action (the middle of the
        action bounds for the data center).
    """

    name = "constant"
    action: ArrayLike | None = None

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        value = spec.nominal_action if self.action is None else self.action
        self._action = self._vector_option(value, spec.n_act, "action")

    def act(self, obs, info):
        return self._action.copy()


class RuleBasedController(ConstantController):
    """The building's own control where the plant has one, else a fixed action.

    Parameters
    ----------
    action : array_like, optional
        A fixed action instead (this also declines the building's control); default the
        plant's ``spec.baseline_action`` where there is no built-in control (or the
        building's control is declined with ``building=False``).
    building : bool
        Let a plant with a built-in control run on it (default True); :func:`toolkit.rollout`
        reads :attr:`defers_to_building`.
    """

    name = "rule-based"
    building: bool = True

    @property
    def defers_to_building(self) -> bool:
        """True when the rollout should let the building run itself (no action given)."""
        return bool(self.building) and self.action is None

    def reset(self, spec, model=None, seed=None):
        if self.action is None:
            self._action = self._vector_option(spec.baseline_action, spec.n_act, "action")
            super(ConstantController, self).reset(spec, model, seed)
        else:
            super().reset(spec, model, seed)


class RandomController(BaseController):
    """Random safe exploration: a seeded random walk in the safety-aware action space.

    Every ``hold`` steps a new ``z`` is drawn uniformly from ``[-scale, scale]^n_act`` and the
    action moves by ``Δ·z`` from the previous one (Δ = the rate limit), clipped to the bounds
    — the paper's random action sequences, used as exploration data for learned models
    (``mbrl``'s ``default``, the H-step deviation table).

    Parameters
    ----------
    hold : int
        Steps each draw is held (1: a new move every step).
    scale : float
        Largest move as a share of the rate limit, in (0, 1] (1).
    """

    name = "random"
    hold: int = option(1, checks.count)
    scale: float = option(1.0, checks.fraction)

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        self._delta = delta_scale(spec)
        self._k = 0
        self._z = np.zeros(spec.n_act)

    def act(self, obs, info):
        prev = np.asarray(info.get("previous_action", self.spec.nominal_action), dtype=float)
        if self._k % int(self.hold) == 0:
            self._z = self.rng.uniform(-self.scale, self.scale, self.spec.n_act)
        self._k += 1
        return delta_to_action(self._z, prev, self.spec, self._delta)
