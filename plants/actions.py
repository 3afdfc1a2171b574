"""The safety-aware action space of a plant: its one law, in every form a controller needs.

The law is the paper's (Zhang et al., BuildSys '19, §5.1.2): an action moves at most the rate
limit ``max_change`` from the previous applied action and stays within the bounds. Its forms:

- :class:`SafetyLayer`: a *requested* absolute action made safe,
  ``clip(a_prev + clip(a_req - a_prev, -max_change, max_change), low, high)``, with a
  non-finite entry replaced by the previous value and every intervention counted;
- :class:`SafeActions`: the same as a ``gymnasium.Wrapper`` around a plant, which
  :func:`toolkit.rollout` runs every controller through and PPO trains through;
- :func:`feasible_interval`: the actions reachable from ``a_prev``,
  ``[max(low, a_prev - max_change), min(high, a_prev + max_change)]``;
- :func:`delta_scale` and :func:`delta_to_action`: the delta space in which learners act,
  ``a = clip(a_prev + Δ·clip(z, -1, 1), low, high)`` with ``Δ = min(max_change, high - low)``
  (the whole range where a channel has no rate limit), so any ``z`` in ``[-1, 1]`` is safe;
  numpy arrays and torch tensors alike.

Controllers may import this module (beside :mod:`plants.spec`, whose limits it reads).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from plants.spec import PlantSpec

__all__ = ["SafetyLayer", "SafetyResult", "SafeActions", "UnsafeActionError",
           "feasible_interval", "delta_scale", "delta_to_action"]


def delta_scale(spec: PlantSpec) -> np.ndarray:
    """Δ of the delta space: the rate limit, or the whole range where it is larger (or there
    is none), per action (action units)."""
    return np.minimum(np.asarray(spec.max_change, dtype=float),
                      np.asarray(spec.high, dtype=float) - np.asarray(spec.low, dtype=float))


def feasible_interval(spec: PlantSpec, previous) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the actions the law allows after ``previous`` (action units)."""
    previous = np.asarray(previous, dtype=float)
    return (np.maximum(spec.low, previous - spec.max_change),
            np.minimum(spec.high, previous + spec.max_change))


def delta_to_action(z, previous, spec: PlantSpec, delta=None):
    """``clip(previous + Δ·clip(z, -1, 1), low, high)``: a delta-space action in plant units.

    Parameters
    ----------
    z : array_like or torch.Tensor
        Delta-space action(s), last axis the actions.
    previous : array_like or torch.Tensor
        The previous applied action(s), broadcast against ``z``.
    spec : PlantSpec
    delta : array_like, optional
        Δ, when the caller holds it already (default :func:`delta_scale`).

    Returns
    -------
    numpy.ndarray, or torch.Tensor for tensor input
    """
    delta = delta_scale(spec) if delta is None else delta
    if type(z).__module__.startswith("torch"):
        import torch
        like = dict(dtype=z.dtype, device=z.device)
        return torch.clamp(previous + torch.as_tensor(delta, **like) * z.clamp(-1.0, 1.0),
                           torch.as_tensor(spec.low, **like),
                           torch.as_tensor(spec.high, **like))
    z = np.clip(np.asarray(z, dtype=float), -1.0, 1.0)
    return np.clip(np.asarray(previous, dtype=float) + delta * z, spec.low, spec.high)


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


class UnsafeActionError(ValueError):
    """A controller's action that the safety layer cannot use (wrong shape, not numbers)."""


class SafeActions(gym.Wrapper):
    """A plant whose every action passes the :class:`SafetyLayer` first.

    ``step(requested)`` applies the law relative to the previous applied action and steps the
    plant with the safe action; :attr:`last` is what the layer did (the plant's ``info`` is
    passed on untouched). ``reset`` starts from the plant's nominal action, or from
    ``info["previous_action"]`` where the plant reports one.

    Parameters
    ----------
    env : PlantEnv
        The plant; its ``plant_spec`` gives the limits.

    Attributes
    ----------
    previous : numpy.ndarray
        The action applied last (settable, to continue from a given state).
    layer : SafetyLayer
        Counts the interventions.
    last : SafetyResult or None
        What the layer made of the last request.

    Raises
    ------
    UnsafeActionError
        From ``step``, for a request that is not a numeric action of the right shape.
    """

    def __init__(self, env):
        super().__init__(env)
        self.plant_spec = env.plant_spec
        self.layer = SafetyLayer(self.plant_spec)
        self.previous = np.array(self.plant_spec.nominal_action, dtype=float)
        self.last: SafetyResult | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.previous = np.array(info.get("previous_action", self.plant_spec.nominal_action),
                                 dtype=float)
        self.layer.reset()
        return obs, info

    def step(self, requested):
        try:
            safe = self.layer.apply(requested, self.previous)
        except (TypeError, ValueError) as exc:
            raise UnsafeActionError(str(exc)) from exc
        self.last = safe
        out = self.env.step(safe.action)
        self.previous = safe.action
        return out

    def step_building_control(self):
        """The plant's own control for one step (nothing actuated); see the plant."""
        out = self.env.unwrapped.step_building_control()
        applied = np.asarray(out[4]["applied_action"], dtype=float)
        untouched = np.zeros(self.plant_spec.n_act, dtype=bool)
        self.last = SafetyResult(applied, False, untouched, untouched, untouched)
        self.previous = applied
        return out
