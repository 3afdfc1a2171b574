"""``mbrl-dagger``: the paper's Algorithm 2 — an imitation policy trained on shooting-MPC labels.

:class:`DAggerController` extends :class:`~controllers.neural.mbrl.MBRLController` (Algorithm 1)
and keeps all of its machinery: the default controller's initial phase, the FIFO dataset of
whole days, the periodic retraining of the dynamics model, the sensor-fault hold.

Phases of ``act`` (``phase`` in :attr:`DAggerController.log`):

1. ``"initial"``: the default controller (``default``, inherited from ``mbrl``:
   ``safe-exploration``) acts until the dynamics model's first training.
2. ``"mpc"``: after it, and until the policy's first training, the shooting MPC acts (so the
   behaviour is defined); each of its decisions is also stored as a label.
3. ``"policy"``: once the policy is trained, :class:`ImitationPolicy` acts. The MPC only
   *labels*: in ``observe`` (outside ``act``, so the controller's decision time is the
   policy's) it plans for the same history and state the policy saw, and the pair
   (history + state, MPC action in the delta space) goes into a FIFO of ``label_capacity``
   pairs (oldest dropped first). ``label_every = k`` labels every k-th policy step only.

The policy is (re)trained every ``retrain_every_days`` days after the dynamics model's first
training, for ``policy_epochs`` epochs, by MSE on the labels (Adam, batch 128; model and
optimiser kept across retrains; inputs z-scored with statistics of the label set recomputed
before every training). A policy training whose loss turns non-finite keeps the last good
weights and counts ``policy_failures``.

Actions live in the safety-aware delta space (Zhang et al., BuildSys '19, §5.1.2): the policy
outputs ``z ∈ [-1, 1]^n_act`` and the applied action is ``clip(prev + Δ·z, low, high)`` with
``Δ = min(max_change, high - low)``, so bounds and rate limits hold by construction. Labels are the
MPC's *effective* ``z``: ``clip((a_mpc - prev) / Δ, -1, 1)`` (the same action, with no ambiguity
where the clip to the bounds is active).

Latency: ``policy_ms`` (policy forward through :class:`PolicyInference`, a numpy snapshot
of the network, input preparation included) and ``mpc_ms`` (one MPC
plan) are recorded per step in the log, and their medians are the attributes
:attr:`DAggerController.policy_ms` and :attr:`DAggerController.mpc_ms`.

Example
-------
>>> import toolkit
>>> from controllers.neural.dagger import DAggerController
>>> ctrl = DAggerController(init_steps=96, epochs=2, candidates=128, window=5, horizon=3,
...                         hidden=8, dataset_days=2, retrain_every_days=1,
...                         policy_epochs=3, policy_hidden=8)
>>> result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=3))
>>> [sum(e["phase"] == p for e in ctrl.log) for p in ("initial", "mpc", "policy")]
[96, 96, 96]
"""
from __future__ import annotations

import copy
import time
from collections import deque

import numpy as np
import torch
from torch import nn

from plants import checks
from plants.actions import delta_scale, delta_to_action

from ..options import option
from . import checkpoint as checkpoint_format
from .dynamics import guarded_epoch
from .mbrl import MBRLController
from .seeding import seeded

__all__ = ["ImitationPolicy", "PolicyInference", "DAggerController", "PolicyReport",
           "fit_policy"]


class ImitationPolicy(nn.Module):
    """The paper's imitation policy (Zhang et al., BuildSys '19, §4.2.1 and Algorithm 2; the
    layers are those of the authors' code, github.com/vermouth1992/mbrl-hvac).

    An LSTM (``n_state + n_act`` → ``hidden``) over the ``W - 1`` history steps, dropout on
    its last output, joined with the current state → ``hidden`` → ReLU6 → ``n_act`` → tanh.
    Inputs are z-scored inside the module with the buffers ``in_mean``/``in_std`` (set by
    :func:`fit_policy` from the label set).

    Parameters
    ----------
    n_state, n_act : int
        State (9 on the data center) and action (4) sizes; the LSTM input is their sum (13).
    hidden : int
        LSTM and hidden-layer size (32).
    dropout : float
        Dropout on the LSTM's last output (0.5).
    """

    def __init__(self, n_state: int, n_act: int, hidden: int = 32, dropout: float = 0.5):
        super().__init__()
        self.n_state, self.n_act, self.hidden = int(n_state), int(n_act), int(hidden)
        n_in = self.n_state + self.n_act
        self.lstm = nn.LSTM(n_in, self.hidden, batch_first=True)
        self.dropout = nn.Dropout(float(dropout))
        self.fc = nn.Linear(self.hidden + self.n_state, self.hidden)
        self.out = nn.Linear(self.hidden, self.n_act)
        self.register_buffer("in_mean", torch.zeros(n_in))
        self.register_buffer("in_std", torch.ones(n_in))
        self.optimizer = None

    def forward(self, history: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """``z`` (B, n_act) in [-1, 1] from raw ``history`` (B, L, n_state + n_act) and raw
        ``state`` (B, n_state), plant units (normalised here). ``L = 0`` is allowed."""
        s = (state - self.in_mean[:self.n_state]) / self.in_std[:self.n_state]
        if history.shape[1] > 0:
            _, (h, _) = self.lstm((history - self.in_mean) / self.in_std)
            last = h[-1]
        else:
            last = s.new_zeros(s.shape[0], self.hidden)
        x = torch.cat([self.dropout(last), s], dim=-1)
        return torch.tanh(self.out(nn.functional.relu6(self.fc(x))))

    def act_z(self, history, state) -> np.ndarray:
        """``z`` (n_act,) for one history (L, n_state + n_act) and state, numpy in and out."""
        with torch.inference_mode():
            h = torch.as_tensor(np.asarray(history, dtype=np.float32))[None]
            s = torch.as_tensor(np.asarray(state, dtype=np.float32))[None]
            return self(h, s)[0].numpy().astype(float)


class PolicyInference:
    """A numpy (float64) snapshot of an :class:`ImitationPolicy` for single decisions.

    The same function as the torch module in ``eval`` mode (to float32 rounding), without
    torch's per-operation dispatch and thread pool: about 0.25–0.5 ms per decision for
    hidden 32 over 19 history steps on a 2-core CPU, against 0.25–1 ms for the torch
    module (slower right after a large MPC batch has filled the caches). Take a new snapshot
    after every training.
    """

    def __init__(self, policy: ImitationPolicy):
        nh, ns = policy.hidden, policy.n_state
        sd = {k: v.detach().cpu().double().numpy() for k, v in policy.state_dict().items()}
        # gates reordered (i, f, o, g): one sigmoid over 3·nh, one tanh over nh
        order = np.r_[0:2 * nh, 3 * nh:4 * nh, 2 * nh:3 * nh]
        self.nh, self.ns = nh, ns
        self.mean, self.std = sd["in_mean"], sd["in_std"]
        self.w_ih = sd["lstm.weight_ih_l0"][order].T.copy()
        self.w_hh = sd["lstm.weight_hh_l0"][order].T.copy()
        self.bias = (sd["lstm.bias_ih_l0"] + sd["lstm.bias_hh_l0"])[order]
        self.w_fc_h = sd["fc.weight"][:, :nh].T.copy()
        self.w_fc_s = sd["fc.weight"][:, nh:].T.copy()
        self.b_fc = sd["fc.bias"]
        self.w_out, self.b_out = sd["out.weight"].T.copy(), sd["out.bias"]

    def __call__(self, history, state) -> np.ndarray:
        nh = self.nh
        history = np.asarray(history, dtype=float)
        s = (np.asarray(state, dtype=float) - self.mean[:self.ns]) / self.std[:self.ns]
        h = np.zeros(nh)
        if len(history):
            xp = ((history - self.mean) / self.std) @ self.w_ih + self.bias
            c = np.zeros(nh)
            for x in xp:
                g = x + h @ self.w_hh
                sg = 1.0 / (1.0 + np.exp(-g[:3 * nh]))
                c = sg[nh:2 * nh] * c + sg[:nh] * np.tanh(g[3 * nh:])
                h = sg[2 * nh:] * np.tanh(c)
        y = np.clip(h @ self.w_fc_h + s @ self.w_fc_s + self.b_fc, 0.0, 6.0)
        return np.tanh(y @ self.w_out + self.b_out)


class PolicyReport:
    """What one :func:`fit_policy` call did: ``train_loss`` per epoch, ``epochs``,
    ``diverged``, ``n``."""

    def __init__(self, n: int):
        self.train_loss: list = []
        self.epochs = 0
        self.diverged = False
        self.n = n

    def __repr__(self):
        return (f"PolicyReport(n={self.n}, epochs={self.epochs}, diverged={self.diverged}, "
                f"train_loss={[round(x, 5) for x in self.train_loss]})")


def fit_policy(policy: ImitationPolicy, histories, states, z, epochs: int, batch: int = 128,
               lr: float = 1e-3, seed: int = 0) -> PolicyReport:
    """Fit ``policy`` to labels by MSE with Adam (optimiser kept on the policy across calls).

    Parameters
    ----------
    histories : array_like, shape (N, L, n_state + n_act)
    states : array_like, shape (N, n_state)
    z : array_like, shape (N, n_act)
        Target actions in the delta space, in [-1, 1].
    epochs, batch, lr, seed
        Passes, mini-batch size, Adam learning rate, shuffling seed.

    The input statistics (``in_mean``/``in_std``) are recomputed from the labels first. A
    non-finite loss restores the weights of the last good epoch and stops (``diverged``).
    """
    hist = torch.as_tensor(np.asarray(histories, dtype=np.float32))
    st = torch.as_tensor(np.asarray(states, dtype=np.float32))
    y = torch.as_tensor(np.asarray(z, dtype=np.float32))
    n = len(y)
    report = PolicyReport(n)
    if n < 1:
        return report
    rows = torch.cat([hist.reshape(-1, hist.shape[-1]),
                      torch.cat([st, torch.zeros(n, policy.n_act)], 1)]) \
        if hist.shape[1] else torch.cat([st, torch.zeros(n, policy.n_act)], 1)
    mean = rows.mean(0)
    std = rows.std(0, unbiased=False) if len(rows) > 1 else torch.ones_like(mean)
    std = torch.where(std < 1e-6, torch.ones_like(std), std)
    if hist.shape[1] == 0:      # action statistics unused without a history
        mean[policy.n_state:], std[policy.n_state:] = 0.0, 1.0
    else:
        a = hist[..., policy.n_state:].reshape(-1, policy.n_act)
        mean[policy.n_state:] = a.mean(0)
        sa = a.std(0, unbiased=False)
        std[policy.n_state:] = torch.where(sa < 1e-6, torch.ones_like(sa), sa)
    old_stats = (policy.in_mean.clone(), policy.in_std.clone())
    policy.in_mean.copy_(mean)
    policy.in_std.copy_(std)
    if policy.optimizer is None:
        policy.optimizer = torch.optim.Adam(policy.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(int(seed))
    loss_fn = nn.MSELoss()
    good = (copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.optimizer.state_dict()))
    for epoch in range(int(epochs)):
        perm = torch.randperm(n, generator=gen)
        batches = [perm[start:start + batch] for start in range(0, n, batch)]
        mean_loss = guarded_epoch(policy, batches,
                                  lambda idx: loss_fn(policy(hist[idx], st[idx]), y[idx]))
        if mean_loss is None:
            policy.load_state_dict(good[0])
            policy.optimizer.load_state_dict(good[1])
            if epoch == 0:
                policy.in_mean.copy_(old_stats[0])
                policy.in_std.copy_(old_stats[1])
            report.diverged = True
            break
        report.train_loss.append(mean_loss)
        report.epochs += 1
        good = (copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.optimizer.state_dict()))
    policy.eval()
    return report


class DAggerController(MBRLController):
    """Imitation of the shooting MPC with on-policy labelling (the paper's Algorithm 2).

    Takes every option of :class:`~controllers.neural.mbrl.MBRLController` and:

    Parameters
    ----------
    label_capacity : int
        FIFO of (history + state, MPC label) pairs (10 000).
    label_every : int
        While the policy acts, the MPC labels every this many steps (1: every step).
    policy_epochs : int
        Epochs per policy (re)training (30).
    policy_hidden : int
        Policy LSTM / hidden-layer size (32).

    Attributes
    ----------
    policy : ImitationPolicy
    policy_trained : bool
    policy_trainings, policy_failures : int
        Policy training runs, and those that hit a non-finite loss.
    policy_reports : list of PolicyReport
    log : list of dict
        As for ``mbrl`` plus ``policy_ms`` (policy forward, NaN when it did not act),
        ``mpc_ms`` (the MPC's plan for this step — acting or labelling — NaN when none)
        and ``z`` (the applied action in the delta space, policy steps only).
    policy_ms, mpc_ms : float
        Median of the logged latencies (NaN when none yet).
    """

    name = "mbrl-dagger"
    _warm_start = False          # the MPC also labels states out of order: no CEM warm start
    label_capacity: int = option(10_000, checks.count)
    label_every: int = option(1, checks.count)
    policy_epochs: int = option(30, checks.count)
    policy_hidden: int = option(32, checks.count)

    def __post_init__(self):
        super().__post_init__()
        owner = self.name
        if "mbrl-dagger" in (self.default, self.fallback):
            raise ValueError(f"controller {owner!r}: default and fallback cannot be a "
                             f"learning controller")
        self.policy_trained = False
        self.policy_trainings = self.policy_failures = 0
        self.policy_reports: list = []

    # ----------------------------------------------------------------- episode
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        n_state = self._n_obs + self._n_act
        with seeded(self._seed + 104729):
            self.policy = ImitationPolicy(n_state, self._n_act, hidden=self.policy_hidden)
        self.policy.eval()
        self._inference = PolicyInference(self.policy)
        self.policy_trained = False
        self.policy_trainings = self.policy_failures = 0
        self.policy_reports = []
        self.labels: deque = deque(maxlen=self.label_capacity)   # (history, state, z)
        self._delta = delta_scale(spec)
        self._next_policy_train = None     # set at the dynamics model's first training
        self._policy_steps = 0
        self._pending = None               # what the MPC labels in observe (policy steps)

    # -------------------------------------------------------------- checkpoints
    _REBUILT = MBRLController._REBUILT + ("policy",)
    _NOT_SAVED = MBRLController._NOT_SAVED + ("_inference",)   # a snapshot of the policy

    def _checkpoint_state(self) -> dict:
        state = super()._checkpoint_state()
        if "policy" in state:
            state["policy"] = checkpoint_format.module_state(self.policy)
        return state

    def _restore_state(self, state: dict, path) -> None:
        policy = state.pop("policy", None)
        super()._restore_state(state, path)
        if policy is not None:
            checkpoint_format.load_module_state(self.policy, policy, path, "policy")
            self._inference = PolicyInference(self.policy)

    # ------------------------------------------------------------------ helpers
    def _z_of(self, action, prev) -> np.ndarray:
        """Effective delta-space value of an absolute action taken after ``prev``."""
        d = self._delta
        safe = np.where(d > 0, d, 1.0)
        return np.where(d > 0, np.clip((action - prev) / safe, -1.0, 1.0), 0.0)

    def _add_label(self, hs, ha, state, action, prev):
        hist = np.concatenate([hs, ha], axis=1).astype(np.float32)
        self.labels.append((hist, np.asarray(state, dtype=np.float32),
                            self._z_of(action, prev).astype(np.float32)))

    def _plan(self, hs, ha, state, prev, lo, hi):
        t0 = time.perf_counter()
        plan = self.planner.plan(hs, ha, state, prev)
        action = np.clip(np.asarray(plan.action, dtype=float), lo, hi)
        return action, plan, (time.perf_counter() - t0) * 1e3

    def policy_z(self, history, state) -> np.ndarray:
        """The policy's ``z`` for a history (L, n_state + n_act) and a state (numpy
        snapshot of the current weights, see :class:`PolicyInference`)."""
        return self._inference(history, state)

    @property
    def policy_ms(self) -> float:
        vals = [e["policy_ms"] for e in self.log if np.isfinite(e.get("policy_ms", np.nan))]
        return float(np.median(vals)) if vals else float("nan")

    @property
    def mpc_ms(self) -> float:
        vals = [e["mpc_ms"] for e in self.log if np.isfinite(e.get("mpc_ms", np.nan))]
        return float(np.median(vals)) if vals else float("nan")

    # ------------------------------------------------------------------- acting
    def _new_entry(self) -> dict:
        self._pending = None
        entry = super()._new_entry()
        entry.update(policy_ms=float("nan"), mpc_ms=float("nan"))
        return entry

    def _decide(self, hs, ha, state, prev, lo, hi, entry) -> np.ndarray:
        """The policy acts once trained (the MPC labels its state in ``observe``); the MPC
        acts, and labels, before that."""
        if self.policy_trained:
            tp = time.perf_counter()
            z = self.policy_z(np.concatenate([hs, ha], axis=1), state)
            action = delta_to_action(z, prev, self.spec, self._delta)
            entry.update(phase="policy", z=z, policy_ms=(time.perf_counter() - tp) * 1e3)
            if self._policy_steps % self.label_every == 0:
                self._pending = (hs, ha, state, prev, lo, hi)
            self._policy_steps += 1
            return action
        action, plan, ms = self._plan(hs, ha, state, prev, lo, hi)
        self._add_label(hs, ha, state, action, prev)
        entry.update(phase="mpc", plan_cost=-float(plan.value),
                     violation=float(plan.violation), mpc_ms=ms)
        return action

    # ---------------------------------------------------------------- learning
    def observe(self, transition):
        if self._pending is not None:
            # offline labelling: the MPC's answer for the state the policy acted in
            hs, ha, state, prev, lo, hi = self._pending
            self._pending = None
            action, plan, ms = self._plan(hs, ha, state, prev, lo, hi)
            self._add_label(hs, ha, state, action, prev)
            if self.log and self.log[-1]["step"] == self._steps:
                self.log[-1].update(mpc_ms=ms, plan_cost=-float(plan.value),
                                    violation=float(plan.violation))
        was_trained = self.trained
        super().observe(transition)
        if self.trained and not was_trained and self._next_policy_train is None:
            self._next_policy_train = self._steps + self._retrain_steps
        if (self._next_policy_train is not None and self._steps >= self._next_policy_train):
            self._next_policy_train = self._steps + self._retrain_steps
            self._train_policy()

    def _train_policy(self):
        if len(self.labels) < 2:
            return
        hist = np.stack([h for h, _, _ in self.labels])
        states = np.stack([s for _, s, _ in self.labels])
        z = np.stack([z for _, _, z in self.labels])
        run_seed = self._seed + 15485863 + 7919 * self.policy_trainings
        with seeded(run_seed):
            report = fit_policy(self.policy, hist, states, z, epochs=self.policy_epochs,
                                seed=run_seed)
        self.policy_trainings += 1
        self.policy_reports.append(report)
        self._inference = PolicyInference(self.policy)
        if report.diverged:
            self.policy_failures += 1
        if report.epochs > 0:
            self.policy_trained = True
