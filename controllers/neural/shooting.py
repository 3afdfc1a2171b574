"""Random-shooting MPC over a learned dynamics model, all candidates in one batch.

The method is the paper's (Zhang et al., BuildSys '19, §4.2.1, "Model Predictive Control";
K = 8192 in its Table 1).

Every decision samples ``K`` sequences ``z ∈ [-1, 1]^{H×n_act}`` i.i.d. uniform in the
safety-aware delta space; the absolute actions ``a_i = clip(a_{i-1} + Δ·z_i, low, high)`` are
formed inside the rollout, so every simulated action is one the plant would accept. Each
sequence is rolled through the model from the true recent window; its cost is the negative
discounted return ``-Σ_i γ^i r(ŝ_{t+i+1})`` with the paper's reward. The best sequence that
keeps every comfort-band temperature inside its band over the horizon wins (else the least
violating one) and its first action is returned. Exact ties are broken by the candidate's
values, so the choice does not depend on the candidates' order.

Two options go beyond the paper (both off by default, which is the paper's method):

- ``sampler="cem"``: the cross-entropy method. The same budget of ``K`` model evaluations is
  split over ``cem_iterations`` rounds (about ``K / iterations`` each, so a decision costs
  about as much as uniform shooting). Each round samples a per-dimension Gaussian in the delta
  space, clipped to [-1, 1], keeps its ``elite_fraction`` best candidates by the same
  feasibility-first rule and refits the Gaussian to them. The first round's mean is the
  previous decision's plan shifted by one step (when its first action was the one applied),
  else 0; its standard deviation ``cem_init_std`` (1) covers the whole of [-1, 1]. The answer
  is the best candidate of all rounds.
- a model whose ``rollout`` returns one prediction per member, shape (N, K, H, n_state)
  (:class:`~controllers.neural.ensemble.DynamicsEnsemble`): each candidate is scored under
  every member and the scores are combined by ``pessimism`` (see :class:`ShootingMPC`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from plants import checks
from plants.actions import delta_scale
from plants.reward import RewardTerms
from plants.spec import PlantSpec

from .dynamics import ROLLOUT_KERNELS, torch_on_one_thread

__all__ = ["ShootingMPC", "RewardTerms", "PlanResult", "SAMPLERS", "PESSIMISM"]

#: ``ShootingMPC(sampler=)``: the paper's i.i.d. uniform shooting, or the cross-entropy method.
SAMPLERS = ("uniform", "cem")
#: ``ShootingMPC(pessimism=)``: how an ensemble's per-member scores are combined.
PESSIMISM = ("worst", "mean-std", "mean")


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
        Position of the chosen candidate in the batch (CEM: in all rounds' candidates, in
        sampling order).
    members : numpy.ndarray, shape (N, H, n_state), optional
        With an ensemble, every member's prediction of the chosen sequence (``predicted`` is
        then their mean); None with a single model.
    """

    action: np.ndarray
    sequence: np.ndarray
    predicted: np.ndarray
    value: float
    violation: float
    feasible: bool
    index: int
    members: np.ndarray | None = None


class ShootingMPC:
    """Random-shooting MPC on a dynamics model.

    Parameters
    ----------
    model : DynamicsModel
        Anything with ``rollout(history_states, history_actions, state, actions, method=,
        action_columns=, kernel=, threads=)`` returning predicted states (K, H, n_state) as a
        tensor.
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
    kernel : {"auto", "fused", "torch"}
        How the incremental rollout computes the candidates' steps (see
        :meth:`DynamicsModel.rollout`; ``"auto"``: numba's fused blocks on a CPU).
    obs_columns : slice, optional
        State columns holding the observation (default: the first ``spec.n_obs``).
    action_columns : slice or None, optional
        State columns holding the previous action (default: the ``spec.n_act`` after the
        observation, when the state is that wide; ``None`` otherwise).
    threads : int or None
        The torch thread count this planner asks for (default 2), kept as :attr:`threads`;
        the planner sets none itself: its caller applies it around the planning
        (:func:`toolkit.threads.torch_threads`, as :func:`toolkit.rollout` does for
        ``mbrl``). ``None``: no request.
    seed : int, optional
        Seed of the candidate sampling.
    sampler : {"uniform", "cem"}
        ``"uniform"``: the paper's ``K`` i.i.d. uniform sequences. ``"cem"``: the cross-entropy
        method with the same total of ``K`` sequences per decision, split over
        ``cem_iterations`` rounds (the first round takes the remainder of ``K / iterations``).
    cem_iterations : int
        CEM rounds per decision (3); ``K // cem_iterations`` must be at least 2.
    elite_fraction : float
        Share of each round's candidates, in (0, 1], whose mean and standard deviation give
        the next round's Gaussian (0.1; at least one elite).
    cem_init_std : float
        First round's standard deviation in the delta space (1.0: with the clip to [-1, 1]
        every value, the bounds included, is likely).
    cem_min_std : float
        Floor of the refitted standard deviation (0.05), so a round never collapses to one
        sequence.
    warm_start : bool
        CEM's first mean is the previous plan shifted by one step (last step 0) when the
        ``previous_action`` given to :meth:`plan` is that plan's first action (1e-4
        tolerance); otherwise, and after :meth:`reset`, it is 0 (hold the action).
    pessimism : {"worst", "mean-std", "mean"}
        Only for an ensemble model (predictions (N, K, H, n_state)); ignored with a single
        model. ``"worst"`` (default): a candidate's return is its lowest over the members and
        its violation its highest. ``"mean-std"``: return ``mean - κ·std`` and violation
        ``mean + κ·std`` over the members (population std). ``"mean"``: the members' mean
        trajectory is scored like a single model's (not pessimistic; the reference). Since
        violations are non-negative, under ``"worst"`` and ``"mean-std"`` a candidate is
        feasible only if every member keeps it in the band.
    kappa : float
        κ ≥ 0 of ``"mean-std"`` (1.0).
    reward : RewardTerms, optional
        The planning reward; default the paper's (:meth:`RewardTerms.from_spec`).
    flow_demand : FlowDemand, optional
        A demand each supply flow must cover (``spec.flow_demand_model``: the data center's
        server air). A candidate's shortfall below it over the horizon (flow unit·steps, a
        kg/s counting as a kelvin of band violation) is added to its violation, so a
        feasible candidate covers the demand at every step. Needs :attr:`load` (the pairs'
        current loads, held over the horizon) set before :meth:`plan`.
    """

    def __init__(self, model, spec: PlantSpec, horizon: int = 5, candidates: int = 8192,
                 gamma: float = 0.95, method: str = "incremental", obs_columns=None,
                 action_columns="auto", threads: int | None = 2, seed: int | None = None,
                 sampler: str = "uniform", cem_iterations: int = 3, elite_fraction: float = 0.1,
                 cem_init_std: float = 1.0, cem_min_std: float = 0.05, warm_start: bool = True,
                 pessimism: str = "worst", kappa: float = 1.0, reward: RewardTerms | None = None,
                 flow_demand=None, kernel: str = "auto"):
        self.check_options(horizon=horizon, candidates=candidates, gamma=gamma,
                           sampler=sampler, cem_iterations=cem_iterations,
                           elite_fraction=elite_fraction, cem_init_std=cem_init_std,
                           cem_min_std=cem_min_std, pessimism=pessimism, kappa=kappa)
        self.model, self.spec = model, spec
        self.horizon, self.candidates, self.gamma = int(horizon), int(candidates), float(gamma)
        self.method = method
        if kernel not in ROLLOUT_KERNELS:
            raise ValueError(f"kernel must be one of {ROLLOUT_KERNELS}, got {kernel!r}")
        self.kernel = kernel
        self.obs_columns = slice(0, spec.n_obs) if obs_columns is None else obs_columns
        if isinstance(action_columns, str):
            if action_columns != "auto":
                raise ValueError(f"action_columns must be a slice, None or 'auto', "
                                 f"got {action_columns!r}")
            n_state = getattr(model, "n_state", spec.n_obs)
            action_columns = (slice(spec.n_obs, spec.n_obs + spec.n_act)
                              if n_state == spec.n_obs + spec.n_act else None)
        self.action_columns = action_columns
        if reward is not None and not isinstance(reward, RewardTerms):
            raise TypeError(f"reward must be a RewardTerms or None, got {type(reward).__name__}")
        self.reward = RewardTerms.from_spec(spec) if reward is None else reward
        self.threads = None if threads is None else int(threads)   # a request: not applied
        self.device = getattr(model, "device", torch.device("cpu"))
        self.generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence(seed).generate_state(1)[0]))
        f32 = dict(dtype=torch.float32, device=self.device)
        self._low = torch.as_tensor(spec.low, **f32)
        self._high = torch.as_tensor(spec.high, **f32)
        self._delta = torch.as_tensor(delta_scale(spec), **f32)
        self._discount = self.gamma ** torch.arange(self.horizon, **f32)
        self._init_options(sampler, cem_iterations, elite_fraction, cem_init_std, cem_min_std,
                           warm_start, pessimism, kappa)
        self.flow_demand = flow_demand
        self.load = None
        if flow_demand is not None:
            obs_names = np.array(spec.observation_names)[self.obs_columns].tolist()
            missing = [n for n in flow_demand.temperatures if n not in obs_names]
            if missing:
                raise ValueError(f"flow_demand needs the predicted temperatures {missing}")
            self._demand_index = (
                [obs_names.index(n) for n in flow_demand.temperatures],
                [spec.action_index(n) for n in flow_demand.flows],
                [spec.action_index(n) for n in flow_demand.setpoints])

    @staticmethod
    def check_options(horizon: int = 5, candidates: int = 8192, gamma: float = 0.95,
                      sampler: str = "uniform", cem_iterations: int = 3,
                      elite_fraction: float = 0.1, cem_init_std: float = 1.0,
                      cem_min_std: float = 0.05, pessimism: str = "worst",
                      kappa: float = 1.0) -> None:
        """Refuse planner options that are wrong whatever the model and the plant.

        The checks :class:`ShootingMPC` makes before it looks at its model and spec, so a
        controller can check its planner's options before it has either (see the class
        docstring for their meaning).

        Raises
        ------
        ValueError
            Naming the first bad option and its value.
        """
        checks.count(horizon, "horizon")
        checks.count(candidates, "candidates")
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
        if pessimism not in PESSIMISM:
            raise ValueError(f"pessimism must be one of {PESSIMISM}, got {pessimism!r}")
        checks.count(cem_iterations, "cem_iterations")
        if not 0.0 < elite_fraction <= 1.0:
            raise ValueError(f"elite_fraction must be in (0, 1], got {elite_fraction!r}")
        if not (np.isfinite(cem_init_std) and cem_init_std > 0.0):
            raise ValueError(f"cem_init_std must be positive, got {cem_init_std!r}")
        if not (np.isfinite(cem_min_std) and cem_min_std >= 0.0):
            raise ValueError(f"cem_min_std must be non-negative, got {cem_min_std!r}")
        checks.number(kappa, "kappa")
        per_round = int(candidates) // int(cem_iterations)
        if sampler == "cem" and per_round < 2:
            raise ValueError(f"sampler 'cem' needs at least 2 candidates per round: "
                             f"candidates={int(candidates)} over cem_iterations="
                             f"{int(cem_iterations)} gives {per_round}")

    def _init_options(self, sampler, cem_iterations, elite_fraction, cem_init_std,
                      cem_min_std, warm_start, pessimism, kappa):
        """Store the sampler and ensemble options (checked by :meth:`check_options`)."""
        self.sampler, self.pessimism, self.kappa = sampler, pessimism, float(kappa)
        self.cem_iterations, self.elite_fraction = int(cem_iterations), float(elite_fraction)
        self.cem_init_std, self.cem_min_std = float(cem_init_std), float(cem_min_std)
        self.warm_start = bool(warm_start)
        per_round = self.candidates // self.cem_iterations
        # K split over the rounds, the remainder to the first: exactly K evaluations in all
        sizes = [per_round] * self.cem_iterations
        sizes[0] += self.candidates - per_round * self.cem_iterations
        self._cem_sizes = sizes
        self._cem_elites = [max(1, int(round(self.elite_fraction * n))) for n in sizes]
        self._last = None            # (z, first action) of the previous decision: warm start

    def reset(self) -> None:
        """Forget the previous plan, so CEM's next first round starts from 0 (new episode)."""
        self._last = None

    def get_state(self) -> dict:
        """What changes from decision to decision, for checkpoints.

        Returns
        -------
        dict
            ``generator`` (the random generator's state, a uint8 tensor), ``last`` (the
            previous plan's ``z`` (H, n_act) and first action (n_act,), CEM's warm start, or
            None) and ``load`` (the flow demand's loads, or None).
        """
        return {"generator": self.generator.get_state(), "last": self._last, "load": self.load}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` into a planner built with the same options.

        Raises
        ------
        ValueError
            If an entry is missing, unknown or of the wrong type or shape.
        """
        if type(state) is not dict or set(state) != {"generator", "last", "load"}:
            raise ValueError("a planner state needs the entries generator, last and load")
        generator, last, load = state["generator"], state["last"], state["load"]
        shapes = ((self.horizon, self.spec.n_act), (self.spec.n_act,))
        if last is not None and (type(last) is not tuple or len(last) != 2 or any(
                not isinstance(t, torch.Tensor) or tuple(t.shape) != s
                for t, s in zip(last, shapes))):
            raise ValueError(f"the previous plan must be tensors of shapes {shapes}")
        if load is not None and type(load) is not np.ndarray:
            raise ValueError("the flow demand's load must be an array or None")
        if not isinstance(generator, torch.Tensor) or generator.dtype != torch.uint8:
            raise ValueError("the generator state must be a uint8 tensor")
        try:
            self.generator.set_state(generator)
        except RuntimeError as exc:
            raise ValueError(f"not a generator state: {exc}") from None
        f32 = dict(dtype=torch.float32, device=self.device)
        self._last = None if last is None else tuple(t.to(**f32) for t in last)
        self.load = load

    def _uses_fused(self) -> bool:
        """Whether this planner's rollouts run the fused kernel (``kernel`` and the device)."""
        return self.method == "incremental" and (
            self.kernel == "fused" or (self.kernel == "auto" and self.device.type == "cpu"))

    def sample(self) -> torch.Tensor:
        """K fresh sequences ``z`` (K, H, n_act), i.i.d. uniform in [-1, 1]."""
        # uniform_(-1, 1) draws the same numbers as 2·rand - 1 (bit for bit), in one pass
        z = torch.empty(self.candidates, self.horizon, self.spec.n_act).uniform_(
            -1.0, 1.0, generator=self.generator)
        return z.to(self.device)

    def absolute_actions(self, z: torch.Tensor, previous_action) -> torch.Tensor:
        """``a_i = clip(a_{i-1} + Δ·z_i, low, high)`` for every sequence (K, H, n_act)."""
        a = torch.as_tensor(previous_action, dtype=torch.float32, device=self.device)
        a = a.expand(z.shape[0], -1)
        out = self._delta * z                 # every step's Δ·z_i in one pass, then in place
        for i in range(z.shape[1]):
            a = torch.clamp(out[:, i].add_(a), self._low, self._high, out=out[:, i])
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
            [-1, 1] are clipped). Scored in one pass whatever the sampler (no CEM rounds).

        Returns
        -------
        PlanResult
        """
        window = (history_states, history_actions, state, previous_action)
        # With the fused kernel, torch runs the planner's small tensor work on one thread and
        # the kernel gets the threads torch was allowed: torch's idle OpenMP workers would
        # otherwise spin on the same cores (measured: 136 ms a decision instead of 46 on 2).
        self._workers = torch.get_num_threads()
        with torch.inference_mode(), torch_on_one_thread(self._uses_fused()):
            if z is None and self.sampler == "cem":
                return self._plan_cem(*window)
            z = self.sample() if z is None else torch.as_tensor(
                z, dtype=torch.float32, device=self.device).clamp(-1.0, 1.0)
            if z.ndim != 3 or z.shape[1:] != (self.horizon, self.spec.n_act):
                raise ValueError(f"z must have shape (K, {self.horizon}, {self.spec.n_act}), "
                                 f"got {tuple(z.shape)}")
            actions, pred, value, total_violation = self._evaluate(z, *window)
            k = self._choose(z, value, total_violation)
            return self._result(z[k], actions[k], pred[..., k, :, :], value[k],
                                total_violation[k], bool((total_violation <= 0.0).any()), k)

    # ------------------------------------------------------------------ scoring
    def _evaluate(self, z, history_states, history_actions, state, previous_action):
        """Absolute actions, predictions, return and violation (K) of the candidates ``z``."""
        actions = self.absolute_actions(z, previous_action)
        pred = self.model.rollout(history_states, history_actions, state, actions,
                                  method=self.method, action_columns=self.action_columns,
                                  kernel=self.kernel, threads=self._workers)
        value, total_violation = self._score(pred)
        if self.flow_demand is not None:
            total_violation = total_violation + self._shortfall(actions, pred)
        return actions, pred, value, total_violation

    def _shortfall(self, actions, pred):
        """Each candidate's summed shortfall below the flow demand (K), flow unit·steps; an
        ensemble's worst member (or mean + κ·std, as the violation)."""
        if self.load is None:
            raise RuntimeError("ShootingMPC: set .load before plan() when flow_demand is given")
        demand = self.flow_demand
        obs = pred[..., self.obs_columns]
        temps, flows, setpoints = self._demand_index
        total = 0.0
        for i in range(len(demand.flows)):
            temperature = obs[..., temps[i]]                           # (K, H) or (N, K, H)
            delivered = actions[..., flows[i]].clamp(max=demand.max_flow[i])       # (K, H)
            need = None
            for c0, c_load, c_set, c_temp in demand.pieces[i]:
                piece = (c0 + c_load * float(self.load[i])) + c_set * actions[..., setpoints[i]] \
                    + c_temp * temperature
                need = piece if need is None else torch.maximum(need, piece)
            total = total + torch.relu(need - delivered).sum(-1)
        if total.ndim == 2:                                  # (members, candidates)
            if self.pessimism == "mean":
                total = total.mean(0)
            elif self.pessimism == "worst":
                total = total.max(0).values
            else:
                total = total.mean(0) + self.kappa * total.std(0, unbiased=False)
        return total

    def _score(self, pred):
        """Discounted return and summed band violation per candidate (K each).

        ``pred`` is (K, H, n_state), or (N, K, H, n_state) for an ensemble, whose member scores
        are combined by ``self.pessimism``. A non-finite return counts as ``-inf`` with an
        infinite violation, so such a candidate is never chosen over a finite one.
        """
        ensemble = pred.ndim == 4
        if ensemble and self.pessimism == "mean":
            pred = pred.mean(0)
        reward, violation = self.reward.evaluate(pred[..., self.obs_columns])
        value = (reward * self._discount).sum(-1)
        total_violation = violation.sum(-1)
        if value.ndim == 2:                                  # (members, candidates)
            if self.pessimism == "worst":
                value = value.min(0).values
                total_violation = total_violation.max(0).values
            else:                                            # mean-std
                value = value.mean(0) - self.kappa * value.std(0, unbiased=False)
                total_violation = total_violation.mean(0) \
                    + self.kappa * total_violation.std(0, unbiased=False)
        bad = ~torch.isfinite(value)
        value = torch.where(bad, torch.full_like(value, -torch.inf), value)
        total_violation = torch.where(bad, torch.full_like(value, torch.inf), total_violation)
        return value, total_violation

    @staticmethod
    def _choose(z, value, total_violation) -> int:
        """Index of the best candidate: feasible by best return, else least violation.

        Exact ties go to the lexicographically smallest ``z``, so the choice does not depend
        on the candidates' order.
        """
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
        return int(ties[0])

    def _result(self, z_k, actions_k, pred_k, value_k, violation_k, feasible, index):
        """The :class:`PlanResult` of one chosen candidate; remembered for CEM's warm start."""
        self._last = (z_k.clone(), actions_k[0].clone())
        seq = actions_k.cpu().numpy().astype(float)
        pred_k = pred_k.cpu().numpy().astype(float)
        members = pred_k if pred_k.ndim == 3 else None
        return PlanResult(action=seq[0].copy(), sequence=seq,
                          predicted=pred_k.mean(0) if members is not None else pred_k,
                          value=float(value_k), violation=float(violation_k),
                          feasible=feasible, index=index, members=members)

    # ---------------------------------------------------------------------- CEM
    def _warm_mean(self, previous_action) -> torch.Tensor:
        """First CEM mean (H, n_act): the previous plan shifted by one step, or 0."""
        mean = torch.zeros(self.horizon, self.spec.n_act, device=self.device)
        if not self.warm_start or self._last is None:
            return mean
        z_last, applied = self._last
        prev = torch.as_tensor(previous_action, dtype=torch.float32, device=self.device)
        # only when the last plan's first action was applied: its tail still starts here
        if prev.shape == applied.shape and bool(torch.all(torch.abs(prev - applied) <= 1e-4)):
            mean[:-1] = z_last[1:]
        return mean

    @staticmethod
    def _ranking(value, total_violation) -> torch.Tensor:
        """Candidates best first by the feasibility-first rule (stable, so deterministic).

        Violations are non-negative and zero exactly when feasible, so sorting by
        (violation, -return) puts feasible candidates first by return, then the rest by
        violation.
        """
        order = torch.argsort(-value, stable=True)
        return order[torch.argsort(total_violation[order], stable=True)]

    def _plan_cem(self, history_states, history_actions, state, previous_action):
        """CEM decision: ``cem_iterations`` rounds sharing the budget of ``K`` candidates."""
        window = (history_states, history_actions, state, previous_action)
        shape = (self.horizon, self.spec.n_act)
        mean = self._warm_mean(previous_action)
        std = torch.full(shape, self.cem_init_std, device=self.device)
        bests, offset, feasible = [], 0, False
        for size, n_elite in zip(self._cem_sizes, self._cem_elites):
            eps = torch.randn(size, *shape, generator=self.generator).to(self.device)
            z = (mean + std * eps).clamp(-1.0, 1.0)
            z[0] = mean              # the current mean itself (round 1: the warm start)
            actions, pred, value, violation = self._evaluate(z, *window)
            k = self._choose(z, value, violation)
            bests.append((z[k], actions[k], pred[..., k, :, :], value[k], violation[k],
                          offset + k))
            feasible = feasible or bool((violation <= 0.0).any())
            elites = z[self._ranking(value, violation)[:n_elite]]
            mean = elites.mean(0)
            std = elites.std(0, unbiased=False).clamp_min(self.cem_min_std)
            offset += size
        # the best of all rounds, by the same rule and tie-break as one round
        j = self._choose(torch.stack([b[0] for b in bests]),
                         torch.stack([b[3] for b in bests]),
                         torch.stack([b[4] for b in bests]))
        z_k, actions_k, pred_k, value_k, violation_k, index = bests[j]
        return self._result(z_k, actions_k, pred_k, value_k, violation_k, feasible, index)
