"""Random-shooting MPC over a learned dynamics model (FACTS.md §1), all candidates in one batch.

Every decision samples ``K`` sequences ``z ∈ [-1, 1]^{H×n_act}`` i.i.d. uniform in the
safety-aware delta space; the absolute actions ``a_i = clip(a_{i-1} + Δ·z_i, low, high)`` are
formed inside the rollout, so every simulated action is one the plant would accept. Each
sequence is rolled through the model from the true recent window; its cost is the negative
discounted return ``-Σ_i γ^i r(ŝ_{t+i+1})`` with the paper's reward. The best sequence that
keeps every comfort-band temperature inside its band over the horizon wins (else the least
violating one) and its first action is returned. Exact ties are broken by the candidate's
values, so the choice does not depend on the candidates' order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from plants.spec import PlantSpec

__all__ = ["ShootingMPC", "RewardTerms", "PlanResult"]


@dataclass(frozen=True)
class RewardTerms:
    """Indices and constants of the paper's reward on a plant's observation.

    ``r = Σ_z exp(-λ1 (T_z - T_c)²) - λ2 Σ_z dist(T_z, [T_min, T_max]) - λP Σ P`` with λ1 = 0.5
    (1/K²), λ2 = 0.1 (1/K), λP = 1e-5 (1/W); the temperatures are the spec's comfort-band
    observations, the powers its power observations (W).
    """

    temperatures: tuple
    targets: tuple
    low: tuple
    high: tuple
    powers: tuple
    lambda_t: float = 0.5
    lambda_band: float = 0.1
    lambda_power: float = 1e-5

    @classmethod
    def from_spec(cls, spec: PlantSpec) -> "RewardTerms":
        names = tuple(spec.comfort_band)
        if not names:
            raise ValueError(f"plant {spec.name!r} has no comfort band for the reward")
        if any(n not in spec.comfort_target for n in names):
            raise ValueError(f"plant {spec.name!r} needs a comfort target for every band")
        return cls(temperatures=tuple(spec.obs_index(n) for n in names),
                   targets=tuple(spec.comfort_target[n] for n in names),
                   low=tuple(spec.comfort_band[n][0] for n in names),
                   high=tuple(spec.comfort_band[n][1] for n in names),
                   powers=tuple(spec.obs_index(n) for n in spec.power_observations))

    def evaluate(self, obs: torch.Tensor):
        """Reward and band violation (K) of observations ``obs`` (..., n_obs) in plant units."""
        t = obs[..., list(self.temperatures)]
        target = obs.new_tensor(self.targets)
        below = (obs.new_tensor(self.low) - t).clamp_min(0.0)
        above = (t - obs.new_tensor(self.high)).clamp_min(0.0)
        violation = (below + above).sum(-1)
        reward = torch.exp(-self.lambda_t * (t - target) ** 2).sum(-1) \
            - self.lambda_band * violation
        if self.powers:
            reward = reward - self.lambda_power * obs[..., list(self.powers)].sum(-1)
        return reward, violation


@dataclass
class PlanResult:
    """One decision of :meth:`ShootingMPC.plan`.

    Attributes
    ----------
    action : numpy.ndarray
        First absolute action of the chosen sequence (plant units).
    sequence : numpy.ndarray, shape (H, n_act)
        The chosen absolute action sequence.
    predicted : numpy.ndarray, shape (H, n_state)
        Its predicted states.
    value : float
        Its discounted return.
    violation : float
        Its summed band violation over the horizon, K·steps (0: feasible).
    feasible : bool
        Whether any candidate kept every band.
    index : int
        Position of the chosen candidate in the batch.
    """

    action: np.ndarray
    sequence: np.ndarray
    predicted: np.ndarray
    value: float
    violation: float
    feasible: bool
    index: int


class ShootingMPC:
    """Random-shooting MPC on a dynamics model.

    Parameters
    ----------
    model : DynamicsModel
        Anything with ``rollout(history_states, history_actions, state, actions, method=,
        action_columns=)`` returning predicted states (K, H, n_state) as a tensor.
    spec : PlantSpec
        Bounds, rate limits (Δ), comfort band and power observations.
    horizon : int
        H, steps (paper: 5).
    candidates : int
        K, sequences per decision (paper: 8192).
    gamma : float
        Discount of the return (0.95), applied as ``γ^i`` at step ``i``.
    method : {"incremental", "full", "stateful"}
        Rollout of :meth:`DynamicsModel.rollout`.
    obs_columns : slice, optional
        State columns holding the observation (default: the first ``spec.n_obs``).
    action_columns : slice or None, optional
        State columns holding the previous action (default: the ``spec.n_act`` after the
        observation, when the state is that wide; ``None`` otherwise).
    threads : int or None
        ``torch.set_num_threads`` at construction (default 2); ``None`` leaves it.
    seed : int, optional
        Seed of the candidate sampling.
    """

    def __init__(self, model, spec: PlantSpec, horizon: int = 5, candidates: int = 8192,
                 gamma: float = 0.95, method: str = "incremental", obs_columns=None,
                 action_columns="auto", threads: int | None = 2, seed: int | None = None):
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if int(candidates) != candidates or candidates < 1:
            raise ValueError(f"candidates must be a positive integer, got {candidates!r}")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        self.model, self.spec = model, spec
        self.horizon, self.candidates, self.gamma = int(horizon), int(candidates), float(gamma)
        self.method = method
        self.obs_columns = slice(0, spec.n_obs) if obs_columns is None else obs_columns
        if isinstance(action_columns, str):
            if action_columns != "auto":
                raise ValueError(f"action_columns must be a slice, None or 'auto', "
                                 f"got {action_columns!r}")
            n_state = getattr(model, "n_state", spec.n_obs)
            action_columns = (slice(spec.n_obs, spec.n_obs + spec.n_act)
                              if n_state == spec.n_obs + spec.n_act else None)
        self.action_columns = action_columns
        self.reward = RewardTerms.from_spec(spec)
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.device = getattr(model, "device", torch.device("cpu"))
        self.generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence(seed).generate_state(1)[0]))
        f32 = dict(dtype=torch.float32, device=self.device)
        self._low = torch.as_tensor(spec.low, **f32)
        self._high = torch.as_tensor(spec.high, **f32)
        self._delta = torch.as_tensor(np.minimum(spec.max_change, spec.high - spec.low), **f32)
        self._discount = self.gamma ** torch.arange(self.horizon, **f32)

    def sample(self) -> torch.Tensor:
        """K fresh sequences ``z`` (K, H, n_act), i.i.d. uniform in [-1, 1]."""
        z = torch.rand(self.candidates, self.horizon, self.spec.n_act,
                       generator=self.generator)
        return (2.0 * z - 1.0).to(self.device)

    def absolute_actions(self, z: torch.Tensor, previous_action) -> torch.Tensor:
        """``a_i = clip(a_{i-1} + Δ·z_i, low, high)`` for every sequence (K, H, n_act)."""
        a = torch.as_tensor(previous_action, dtype=torch.float32, device=self.device)
        a = a.expand(z.shape[0], -1)
        out = torch.empty_like(z)
        for i in range(z.shape[1]):
            a = torch.minimum(torch.maximum(a + self._delta * z[:, i], self._low), self._high)
            out[:, i] = a
        return out

    def plan(self, history_states, history_actions, state, previous_action,
             z=None) -> PlanResult:
        """Choose the next action.

        Parameters
        ----------
        history_states : array_like, shape (W - 1, n_state)
            The states before the current one (plant units).
        history_actions : array_like, shape (W - 1, n_act)
            The actions applied after them.
        state : array_like, shape (n_state,)
            Current state.
        previous_action : array_like, shape (n_act,)
            The action applied last (the sequences start from it).
        z : array_like, shape (K', H, n_act), optional
            Candidate sequences in the delta space instead of fresh samples (values outside
            [-1, 1] are clipped).

        Returns
        -------
        PlanResult
        """
        with torch.inference_mode():
            z = self.sample() if z is None else torch.as_tensor(
                z, dtype=torch.float32, device=self.device).clamp(-1.0, 1.0)
            if z.ndim != 3 or z.shape[1:] != (self.horizon, self.spec.n_act):
                raise ValueError(f"z must have shape (K, {self.horizon}, {self.spec.n_act}), "
                                 f"got {tuple(z.shape)}")
            actions = self.absolute_actions(z, previous_action)
            pred = self.model.rollout(history_states, history_actions, state, actions,
                                      method=self.method, action_columns=self.action_columns)
            reward, violation = self.reward.evaluate(pred[..., self.obs_columns])
            value = (reward * self._discount).sum(-1)
            total_violation = violation.sum(-1)
            bad = ~torch.isfinite(value)
            value = torch.where(bad, torch.full_like(value, -torch.inf), value)
            total_violation = torch.where(bad, torch.full_like(value, torch.inf),
                                          total_violation)
            feasible = total_violation <= 0.0
            if bool(feasible.any()):
                score = torch.where(feasible, value, torch.full_like(value, -torch.inf))
                best = score == score.max()
            else:
                least = total_violation == total_violation.min()
                score = torch.where(least, value, torch.full_like(value, -torch.inf))
                best = score == score.max()
            ties = torch.nonzero(best).flatten().cpu().numpy()
            if len(ties) > 1:        # order-independent: the smallest sequence (lexicographic)
                flat = z[ties].reshape(len(ties), -1).cpu().numpy()
                ties = ties[np.lexsort(flat.T[::-1])]
            k = int(ties[0])
            seq = actions[k].cpu().numpy().astype(float)
            return PlanResult(action=seq[0].copy(), sequence=seq,
                              predicted=pred[k].cpu().numpy().astype(float),
                              value=float(value[k]), violation=float(total_violation[k]),
                              feasible=bool(feasible.any()), index=k)
