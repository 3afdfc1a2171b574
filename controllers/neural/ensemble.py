"""An ensemble of LSTM-attention dynamics models, for pessimistic planning (beyond the paper).

:class:`DynamicsEnsemble` holds ``N`` :class:`~controllers.neural.dynamics.DynamicsModel`
members that differ in their initial weights (one seed each) and, optionally, in a bootstrap
resample of the training windows. Where the members disagree the model is uncertain;
:class:`~controllers.neural.shooting.ShootingMPC` scores every candidate under every member
and plans on a pessimistic combination (its ``pessimism`` option), so a sequence that any
member expects to leave the comfort band is treated as infeasible.

Its :meth:`DynamicsEnsemble.rollout` has the signature of :meth:`DynamicsModel.rollout` and
returns one prediction per member, shape (N, K, H, n_state); a planner tells the two apart
by that leading axis. Cost: one member rollout per member, so a decision costs about ``N``
times a single model's at the same ``K``.

All members are trained on the same :class:`~controllers.neural.dynamics.WindowDataset` and so
share its z-score statistics (a bootstrap resamples windows, not the statistics).
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from plants import checks

from .dynamics import DynamicsModel, Normalizer, TrainReport, WindowDataset, resolve_device, train
from .seeding import seeded

__all__ = ["DynamicsEnsemble", "combine_reports"]


def _member_seeds(seed: int | None, n: int) -> list:
    """``n`` independent 31-bit seeds derived from one (the same for the same ``seed``)."""
    return [int(s) % (2**31 - 1) for s in np.random.SeedSequence(seed).generate_state(n)]


class DynamicsEnsemble(nn.Module):
    """``N`` dynamics models with a batched rollout over all of them.

    Parameters
    ----------
    n_state, n_action : int
        Sizes of the state and action, as for :class:`DynamicsModel`.
    members : int
        N, number of models (≥ 1; 5 is a common choice).
    hidden : int
        LSTM hidden size of every member (paper: 32).
    dropout : float
        Dropout of every member (paper: 0.1).
    device : str, optional
        ``"auto"`` (CUDA when available, else CPU), ``"cpu"`` or ``"cuda"``.
    seed : int, optional
        Seeds the members' initial weights (member ``i`` gets its own seed derived from it) and,
        through :meth:`train_members`, their splits, shuffles and bootstrap resamples.
    bootstrap : bool
        Default of :meth:`train_members`: train each member on a resample with replacement of
        the windows (as many as there are) instead of all of them.
    readout : {"attention", "attention+last"}
        The members' readout (see :class:`~controllers.neural.dynamics.DynamicsModel`).

    Attributes
    ----------
    members : torch.nn.ModuleList of DynamicsModel
    """

    def __init__(self, n_state: int, n_action: int, members: int = 5, hidden: int = 32,
                 dropout: float = 0.1, device: str = "auto", seed: int | None = 0,
                 bootstrap: bool = False, readout: str = "attention"):
        super().__init__()
        checks.count(members, "members")
        self.n_state, self.n_action, self.hidden = int(n_state), int(n_action), int(hidden)
        self.bootstrap = bool(bootstrap)
        self.seed = seed
        self._device = resolve_device(device)
        built = []
        for s in _member_seeds(seed, int(members)):
            # fork: member initialisation must not move the caller's global torch RNG
            with seeded(s, self._device):
                built.append(DynamicsModel(n_state, n_action, hidden=hidden, dropout=dropout,
                                           device=str(self._device), readout=readout))
        self.members = nn.ModuleList(built)
        self._trainings = 0

    # -------------------------------------------------------------- attributes
    @property
    def n_members(self) -> int:
        """N, number of members."""
        return len(self.members)

    @property
    def device(self) -> torch.device:
        """Device of the members (all on one)."""
        return self._device

    @property
    def normalizer(self) -> Normalizer | None:
        """The members' z-score statistics (None until trained).

        All members are fitted on the same data, so they share one normaliser; this returns the
        first member's. Setting it sets every member's (e.g. to restore the statistics of
        unchanged weights after a failed retrain, as for a single :class:`DynamicsModel`).
        """
        return self.members[0].normalizer

    @normalizer.setter
    def normalizer(self, value: Normalizer | None) -> None:
        for m in self.members:
            m.normalizer = value

    # --------------------------------------------------------------- prediction
    def rollout(self, history_states, history_actions, state, actions, *,
                method: str = "incremental", action_columns=None,
                kernel: str = "auto", threads: int | None = None) -> torch.Tensor:
        """Every member's predicted states of many action sequences from one history.

        Parameters are those of :meth:`DynamicsModel.rollout`.

        Returns
        -------
        torch.Tensor, shape (N, K, H, n_state)
            Member ``n``'s ``ŝ_{t+1} … ŝ_{t+H}`` in plant units (float32, ensemble's device).
        """
        return torch.stack([m.rollout(history_states, history_actions, state, actions,
                                      method=method, action_columns=action_columns,
                                      kernel=kernel, threads=threads)
                            for m in self.members])

    def predict(self, states, actions, reduce: str | None = "mean") -> np.ndarray:
        """Next state (plant units) after windows, as :meth:`DynamicsModel.predict`.

        Parameters
        ----------
        states : array_like, shape (..., W, n_state)
        actions : array_like, shape (..., W, n_action)
        reduce : {"mean", None}
            ``"mean"``: the members' mean, shape (..., n_state); ``None``: every member's,
            shape (N, ..., n_state).
        """
        if reduce not in ("mean", None):
            raise ValueError(f"reduce must be 'mean' or None, got {reduce!r}")
        out = np.stack([m.predict(states, actions) for m in self.members])
        return out.mean(axis=0) if reduce == "mean" else out

    # ----------------------------------------------------------------- training
    def train_members(self, data: WindowDataset, epochs: int, batch: int = 128,
                      lr: float = 1e-3, split: float = 0.8, seed: int | None = None,
                      bootstrap: bool | None = None) -> list:
        """Train every member with :func:`~controllers.neural.dynamics.train` on ``data``.

        Each member keeps its own weights and Adam optimiser across calls, like a single model.
        Member ``i`` uses its own seed (derived from ``seed``) for its split and shuffle, for
        its dropout masks and, with ``bootstrap``, for its resample of the windows. A member
        whose training diverged before finishing an epoch keeps its previous statistics (its
        weights did not change).

        Parameters
        ----------
        data : WindowDataset
        epochs : int
            Passes over each member's training windows (paper: M = 30 per retrain).
        batch, lr, split
            As for :func:`~controllers.neural.dynamics.train`.
        seed : int, optional
            Seed of this call; default: the ensemble's seed plus the number of earlier calls,
            so successive retrains draw fresh splits yet repeat for the same history.
        bootstrap : bool, optional
            Resample the windows with replacement per member (default: the constructor's
            choice). The validation loss of a bootstrapped member is optimistic: a window
            drawn twice can fall on both sides of the split.

        Returns
        -------
        list of TrainReport
            One per member, in member order (see :func:`combine_reports`).
        """
        if not isinstance(data, WindowDataset):
            raise TypeError(f"data must be a WindowDataset, got {type(data).__name__}")
        if len(data) < 2:
            raise ValueError(f"need at least 2 training windows, got {len(data)}")
        bootstrap = self.bootstrap if bootstrap is None else bool(bootstrap)
        if seed is None:
            seed = (0 if self.seed is None else int(self.seed)) + 7919 * self._trainings
        reports = []
        for member, s in zip(self.members, _member_seeds(seed, self.n_members)):
            member_data = self._resample(data, s) if bootstrap else data
            previous = member.normalizer
            with seeded(s, self._device):
                report = train(member, member_data, epochs=epochs, batch=batch, lr=lr,
                               split=split, seed=s)
            if report.diverged and report.epochs == 0 and previous is not None:
                member.normalizer = previous
            reports.append(report)
        self._trainings += 1
        self.eval()
        return reports

    @staticmethod
    def _resample(data: WindowDataset, seed: int) -> WindowDataset:
        """A shallow copy of ``data`` whose windows are drawn with replacement.

        The rows behind the statistics (``states``, ``actions``, ``deltas``) are kept, so
        every member gets the same normaliser.
        """
        pick = np.random.default_rng(seed).integers(0, len(data), size=len(data))
        out = copy.copy(data)
        out.inputs, out.targets = data.inputs[pick], data.targets[pick]
        return out


def combine_reports(reports) -> TrainReport:
    """One :class:`TrainReport` summarising the members' reports of one retrain.

    Losses are the members' means per epoch (over the epochs all members finished),
    ``epochs`` the fewest any member finished, ``diverged`` whether any member diverged (its
    message names the member), ``n_train``/``n_val`` the first member's, ``seconds`` the
    members' sum.
    """
    reports = list(reports)
    if not reports:
        raise ValueError("combine_reports needs at least one report")
    epochs = min(r.epochs for r in reports)

    def mean_curve(name):
        curves = [getattr(r, name)[:epochs] for r in reports]
        if any(len(c) < epochs for c in curves):
            return []
        return [float(np.mean(col)) for col in zip(*curves)] if epochs else []

    messages = [f"member {i}: {r.message}" for i, r in enumerate(reports) if r.message]
    return TrainReport(train_loss=mean_curve("train_loss"), val_loss=mean_curve("val_loss"),
                       epochs=epochs, diverged=any(r.diverged for r in reports),
                       n_train=reports[0].n_train, n_val=reports[0].n_val,
                       message="; ".join(messages), seconds=sum(r.seconds for r in reports))
