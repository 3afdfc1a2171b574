"""The safety-aware action space, applied identically to every controller.

It is the paper's ``a(t) = clip(a(t-1) + clip(a_req - a(t-1), -Δ, Δ), a_min, a_max)``: the
requested absolute action is limited to the rate limit around the previous applied action and
then to the absolute bounds. A non-finite entry of a request is replaced by the previous
applied value. Every step where the applied action differs from the request is counted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plants.spec import PlantSpec

__all__ = ["SafetyLayer", "SafetyResult"]


@dataclass(frozen=True)
class SafetyResult:
    """Outcome of :meth:`SafetyLayer.apply` for one step.

    Attributes
    ----------
    action : numpy.ndarray
        The action the plant receives.
    intervened : bool
        True when ``action`` differs from the request.
    rate_limited, bounded, non_finite : tuple of bool
        Per action entry: held by the rate limit, by the bounds, or replaced because the
        request was NaN or infinite.
    """

    action: np.ndarray
    intervened: bool
    rate_limited: np.ndarray
    bounded: np.ndarray
    non_finite: np.ndarray


class SafetyLayer:
    """Bounds and rate limits of a plant's actuators.

    Parameters
    ----------
    spec : PlantSpec
        Gives ``action_low``, ``action_high`` and ``action_max_change``.
    """

    def __init__(self, spec: PlantSpec):
        self.spec = spec
        self._low, self._high = spec.action_low, spec.action_high
        self._max_change = spec.action_max_change
        self.interventions = 0

    def reset(self) -> None:
        """Zero the intervention count."""
        self.interventions = 0

    def apply(self, requested, previous) -> SafetyResult:
        """Make ``requested`` safe given the ``previous`` applied action.

        Raises
        ------
        TypeError, ValueError
            If ``requested`` is not numeric or does not have the action's shape (a controller
            bug, not something to quietly repair).
        """
        req = self.spec.as_action(requested).tolist()
        prev = np.asarray(previous, dtype=float).tolist()
        # Plain floats: this runs every step for every controller, and numpy's per-call cost
        # on 4-vectors would exceed the plant's own step.
        action, rate_limited, bounded, non_finite = [], [], [], []
        for r, p, lo, hi, dmax in zip(req, prev, self._low, self._high, self._max_change):
            bad = not math.isfinite(r)
            target = p if bad else r
            stepped = p - dmax if target < p - dmax else (p + dmax if target > p + dmax
                                                          else target)
            applied = lo if stepped < lo else (hi if stepped > hi else stepped)
            action.append(applied)
            rate_limited.append(stepped != target)
            bounded.append(applied != stepped)
            non_finite.append(bad)
        intervened = any(non_finite) or any(rate_limited) or any(bounded)
        self.interventions += intervened
        return SafetyResult(np.array(action), intervened, tuple(rate_limited), tuple(bounded),
                            tuple(non_finite))
