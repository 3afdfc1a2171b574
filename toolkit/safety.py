"""The safety-aware action space, applied identically to every controller.

It is the paper's ``a(t) = clip(a(t-1) + clip(a_req - a(t-1), -Δ, Δ), a_min, a_max)``: the
requested absolute action is limited to the rate limit around the previous applied action and
then to the absolute bounds. A non-finite entry of a request is replaced by the previous
applied value. Every step where the applied action differs from the request is counted.
"""
from __future__ import annotations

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
    rate_limited, bounded, non_finite : numpy.ndarray of bool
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
        self.low, self.high, self.max_change = spec.low, spec.high, spec.max_change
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
        req = self.spec.as_action(requested)
        previous = np.asarray(previous, dtype=float)
        non_finite = ~np.isfinite(req)
        target = np.where(non_finite, previous, req)
        # np.minimum/np.maximum: several times cheaper than np.clip on 4-vectors (hot path).
        stepped = np.minimum(np.maximum(target, previous - self.max_change),
                             previous + self.max_change)
        action = np.minimum(np.maximum(stepped, self.low), self.high)
        rate_limited = stepped != target
        bounded = action != stepped
        intervened = bool(non_finite.any() or rate_limited.any() or bounded.any())
        self.interventions += intervened
        return SafetyResult(action, intervened, rate_limited, bounded, non_finite)
