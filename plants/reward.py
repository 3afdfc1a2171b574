"""The plant's reward, defined once: the plants score each step with it and the planner
evaluates it on predicted observations.

:class:`RewardTerms` holds the paper's reward for a spec (Zhang et al., BuildSys '19,
§5.1.2, in the signs of the authors' code, github.com/vermouth1992/mbrl-hvac): a Gaussian
comfort bonus per zone, a linear penalty outside each zone's comfort band, and a price on
electric power. :meth:`RewardTerms.value` evaluates it on one step's plain floats (what a
plant returns from ``step``); :meth:`RewardTerms.evaluate` on a torch tensor of many
observations at once (what the shooting planner scores).

Controllers may import this module (beside :mod:`plants.spec`, whose bands it reads).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np

from .spec import PlantSpec

if TYPE_CHECKING:           # evaluate() works on tensors by their methods: no import here,
    import torch            # so that the plants (and the command line) start without torch

__all__ = ["RewardTerms"]


@dataclass(frozen=True)
class RewardTerms:
    """Indices and constants of the paper's reward on a plant's observation.

    ``r = w Σ_z exp(-λ1 (T_z - T_c)²) - λ2 Σ_z dist(T_z, [T_min + m, T_max - m]) - λP Σ P``
    with λ1 = 0.5 (1/K²), λ2 = 0.1 (1/K), λP = 1e-5 (1/W), the comfort bonus weight w = 1 and
    the band margin m = 0 (the paper's reward); the temperatures are the spec's comfort-band
    observations, the powers its power observations (W).

    Two documented departures, both options of :meth:`from_spec`:

    - ``comfort_bonus`` w: the paper's Gaussian bonus peaks at the band's centre, so its
      optimum holds the zones there whatever it costs; ``w = 0`` leaves energy against the
      band — the economic objective of the linear MPC and the oracle;
    - ``band_margin`` m (K): plan against a band tightened by m on both sides, a safety
      margin for the learned model's errors (the violation counted for feasibility too).
    """

    temperatures: tuple
    targets: tuple
    low: tuple
    high: tuple
    powers: tuple
    lambda_t: float = 0.5
    lambda_band: float = 0.1
    lambda_power: float = 1e-5
    comfort_bonus: float = 1.0

    @staticmethod
    def check_options(comfort_bonus: float = 1.0, band_margin: float = 0.0) -> None:
        """Refuse a ``comfort_bonus`` or ``band_margin`` that no plant accepts (``ValueError``).

        Whether the margin fits a plant's comfort band is checked by :meth:`from_spec`.
        """
        if not (np.isfinite(comfort_bonus) and comfort_bonus >= 0):
            raise ValueError(f"comfort_bonus must be a finite number >= 0, "
                             f"got {comfort_bonus!r}")
        if not (np.isfinite(band_margin) and band_margin >= 0):
            raise ValueError(f"band_margin must be a finite number >= 0, got {band_margin!r}")

    @classmethod
    def from_spec(cls, spec: PlantSpec, comfort_bonus: float = 1.0,
                  band_margin: float = 0.0) -> "RewardTerms":
        """The reward of ``spec``'s plant.

        Parameters
        ----------
        spec : PlantSpec
        comfort_bonus : float
            Weight w ≥ 0 of the Gaussian comfort bonus (1: the paper's).
        band_margin : float
            Margin m ≥ 0 (temperature unit) the planning band is tightened by on each side;
            less than half the band's width.
        """
        cls.check_options(comfort_bonus, band_margin)
        names = tuple(spec.comfort_band)
        widths = [hi - lo for lo, hi in spec.comfort_band.values()]
        if not (np.isfinite(band_margin) and 0 <= band_margin
                and all(2 * band_margin < w for w in widths)):
            raise ValueError(f"band_margin must be >= 0 and less than half the comfort band "
                             f"({min(widths, default=0)}), got {band_margin!r}")
        if not names:
            raise ValueError(f"plant {spec.name!r} has no comfort band for the reward")
        if any(n not in spec.comfort_target for n in names):
            raise ValueError(f"plant {spec.name!r} needs a comfort target for every band")
        return cls(temperatures=tuple(spec.obs_index(n) for n in names),
                   targets=tuple(spec.comfort_target[n] for n in names),
                   low=tuple(spec.comfort_band[n][0] + band_margin for n in names),
                   high=tuple(spec.comfort_band[n][1] - band_margin for n in names),
                   powers=tuple(spec.obs_index(n) for n in spec.power_observations),
                   comfort_bonus=float(comfort_bonus))

    def value(self, temps, total_power: float) -> float:
        """The reward of one step from its zone temperatures and total power (W): the sum of
        :meth:`terms`, whose parameters these are."""
        comfort, energy = self.terms(temps, total_power)
        return comfort + energy     # = comfort - λP·P, to the last bit

    def terms(self, temps, total_power: float) -> tuple[float, float]:
        """The reward of one step in its two parts, ``(comfort_term, energy_term)``: the
        comfort bonus less the band penalty, and ``-λP·P``; :meth:`value` is their sum. The
        names are Sinergym's (``info["comfort_term"]``, ``info["energy_term"]``).

        Parameters
        ----------
        temps : sequence of float
            The comfort observations, in the order of :attr:`temperatures`.
        total_power : float
            Sum of the power observations over the step, W.
        """
        comfort = 0.0
        for t, target, lo, hi in zip(temps, self.targets, self.low, self.high):
            outside = lo - t if t < lo else (t - hi if t > hi else 0.0)
            comfort += self.comfort_bonus * math.exp(-self.lambda_t * (t - target) ** 2) \
                - self.lambda_band * outside
        return comfort, -(self.lambda_power * total_power)

    def evaluate(self, obs: torch.Tensor):
        """Reward and band violation (K) of observations ``obs`` (..., n_obs) in plant units."""
        # In-place passes over column slices: the planner calls this on K·H rows every
        # decision, and list indexing plus fresh temporaries cost three times as much.
        t = _columns(obs, self.temperatures)
        mid = obs.new_tensor([(lo + hi) / 2 for lo, hi in zip(self.low, self.high)])
        half = obs.new_tensor([(hi - lo) / 2 for lo, hi in zip(self.low, self.high)])
        violation = (t - mid).abs_().sub_(half).clamp_min_(0.0).sum(-1)   # distance outside
        bonus = (t - obs.new_tensor(self.targets)).square_().mul_(-self.lambda_t).exp_()
        reward = bonus.sum(-1).mul_(self.comfort_bonus).sub_(violation, alpha=self.lambda_band)
        if self.powers:
            reward.sub_(_columns(obs, self.powers).sum(-1), alpha=self.lambda_power)
        return reward, violation


def _columns(obs: torch.Tensor, index) -> torch.Tensor:
    """``obs[..., index]``, as a view when the indices are consecutive."""
    index = list(index)
    if index == list(range(index[0], index[0] + len(index))):
        return obs.narrow(-1, index[0], len(index))
    return obs[..., index]
