"""The paper's LSTM-attention dynamics model, its normalisation, training windows and training.

The model maps a window of the last ``W`` inputs ``x_t = (s_t, a_t)`` (state and action, each
z-scored) to the z-scored *change* of the state ``s_{t+1} - s_t`` (FACTS.md §1): one LSTM layer
(hidden 32), attention weights ``softmax_t(tanh(h_t) · w)``, their weighted sum of the hidden
states, ``tanh``, dropout 0.1 and a linear layer to the state size. On the data center the
state is the observation followed by the previous absolute action (5 + 4 = 9 values).

:meth:`DynamicsModel.rollout` predicts many action sequences from one shared history, either
by recomputing every window (``method="full"``) or incrementally (``method="incremental"``):
the LSTM runs over the shared history once per window start (batch 1) and only the
candidates' own steps are computed for all candidates, with the attention softmax updated
online. Both give the same numbers (to float32 rounding).

Torch stays inside :mod:`controllers.neural`; inputs and outputs of the public helpers are
numpy arrays unless a method says otherwise.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

#: ``DynamicsModel.rollout`` methods: exact full-window recomputation, its exact incremental
#: equivalent, and the cheaper stateful approximation (see :meth:`DynamicsModel.rollout`).
ROLLOUT_METHODS = ("incremental", "full", "stateful")

__all__ = ["ROLLOUT_METHODS", "Normalizer", "WindowDataset", "DynamicsModel", "TrainReport", "train",
           "make_states", "resolve_device", "guarded_epoch"]


def resolve_device(device: str | torch.device | None = "auto") -> torch.device:
    """``"auto"``/``None``: CUDA when available, else CPU; otherwise ``torch.device(device)``."""
    if device is None or device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but CUDA is not available")
    return device


def make_states(obs, actions, previous_action) -> np.ndarray:
    """States ``s_t = [obs_t, a_{t-1}]`` of one contiguous run of steps.

    Parameters
    ----------
    obs : array_like, shape (n + 1, n_obs)
        Observations ``o_0 … o_n`` (plant units), the last one after the last action.
    actions : array_like, shape (n, n_act)
        Absolute actions ``a_0 … a_{n-1}`` applied after each observation (plant units).
    previous_action : array_like, shape (n_act,)
        The action applied before ``o_0``.

    Returns
    -------
    numpy.ndarray, shape (n + 1, n_obs + n_act)
    """
    obs = np.asarray(obs, dtype=float)
    actions = np.asarray(actions, dtype=float).reshape(len(obs) - 1, -1)
    prev = np.vstack([np.asarray(previous_action, dtype=float)[None], actions])
    return np.hstack([obs, prev])


@dataclass
class Normalizer:
    """Z-score statistics (mean, standard deviation) of states, actions and state changes.

    Recompute with :meth:`fit` before every retrain (:func:`train` does). Standard deviations
    below ``min_std`` (constant columns) are raised to 1 so they pass through unscaled.
    """

    state_mean: np.ndarray
    state_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray
    delta_mean: np.ndarray
    delta_std: np.ndarray

    @classmethod
    def fit(cls, states, actions, deltas, min_std: float = 1e-6) -> "Normalizer":
        """Statistics of arrays of states, actions and deltas (rows; NaN rows ignored)."""
        def stats(x):
            x = np.asarray(x, dtype=float)
            x = x[np.all(np.isfinite(x), axis=1)]
            if len(x) < 2:
                raise ValueError("Normalizer.fit needs at least two finite rows")
            std = x.std(axis=0)
            return x.mean(axis=0), np.where(std < min_std, 1.0, std)
        return cls(*stats(states), *stats(actions), *stats(deltas))

    def inputs(self, states, actions):
        """Normalised model inputs ``[(s - μ_s)/σ_s, (a - μ_a)/σ_a]`` (numpy, last axis)."""
        return np.concatenate([(np.asarray(states) - self.state_mean) / self.state_std,
                               (np.asarray(actions) - self.action_mean) / self.action_std],
                              axis=-1)

    def delta(self, delta):
        """Normalised state change."""
        return (np.asarray(delta) - self.delta_mean) / self.delta_std

    def delta_inverse(self, delta_norm):
        """State change in plant units from its normalised value."""
        return np.asarray(delta_norm) * self.delta_std + self.delta_mean

    def tensors(self, device, dtype=torch.float32) -> dict:
        """The statistics as torch tensors on ``device`` (for batched planning)."""
        return {k: torch.as_tensor(getattr(self, k), dtype=dtype, device=device)
                for k in ("state_mean", "state_std", "action_mean", "action_std",
                          "delta_mean", "delta_std")}


class WindowDataset:
    """Training windows of ``window`` steps that never cross a gap or a segment boundary.

    Parameters
    ----------
    segments : iterable of (states, actions)
        Contiguous runs: ``states`` shape (n + 1, n_state) (see :func:`make_states`), ``actions``
        shape (n, n_act). Rows with a non-finite entry are gaps: no window contains them.
    window : int
        Window length ``W`` (steps).
    segment_steps : int, optional
        Cut each segment into pieces of this many steps (96 = whole days of 15-min steps),
        so windows never cross a day boundary. A day of 96 steps (97 states) gives
        ``96 - W + 1`` windows.

    Attributes
    ----------
    inputs : numpy.ndarray, shape (N, W, n_state + n_act)
        Raw (unnormalised) ``(s, a)`` windows.
    targets : numpy.ndarray, shape (N, n_state)
        Raw state change ``s_{t+1} - s_t`` after each window's last step.
    states, actions, deltas : numpy.ndarray
        All finite rows used, for :meth:`Normalizer.fit`.
    """

    def __init__(self, segments, window: int, segment_steps: int | None = None):
        if int(window) != window or window < 1:
            raise ValueError(f"window must be a positive integer, got {window!r}")
        if segment_steps is not None and (int(segment_steps) != segment_steps
                                          or segment_steps < 1):
            raise ValueError(f"segment_steps must be a positive integer, got {segment_steps!r}")
        self.window = W = int(window)
        inputs, targets, all_s, all_a, all_d = [], [], [], [], []
        n_state = n_act = None
        for states, actions in segments:
            states = np.asarray(states, dtype=float)
            actions = np.asarray(actions, dtype=float)
            if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions) + 1:
                raise ValueError("each segment needs states (n+1, n_state) and actions "
                                 f"(n, n_act); got {states.shape} and {actions.shape}")
            if n_state is None:
                n_state, n_act = states.shape[1], actions.shape[1]
            elif (states.shape[1], actions.shape[1]) != (n_state, n_act):
                raise ValueError("all segments need the same state and action sizes")
            n = len(actions)
            step = n if segment_steps is None else int(segment_steps)
            for start in range(0, n, step):
                s = states[start:start + step + 1]
                a = actions[start:start + step]
                m = len(a)
                if m < W:
                    continue
                good = np.all(np.isfinite(s[:m]), axis=1) & np.all(np.isfinite(a), axis=1)
                good_next = np.all(np.isfinite(s[1:m + 1]), axis=1)
                bad = np.concatenate([[0], np.cumsum(~good)])
                ends = np.arange(W - 1, m)            # last step t of each window
                ok = (bad[ends + 1] - bad[ends + 1 - W] == 0) & good_next[ends]
                ends = ends[ok]
                if len(ends):
                    idx = ends[:, None] + np.arange(1 - W, 1)[None]
                    inputs.append(np.concatenate([s[idx], a[idx]], axis=-1))
                    targets.append(s[ends + 1] - s[ends])
                transition = good & good_next
                all_s.append(s[:m][transition])
                all_a.append(a[transition])
                all_d.append((s[1:m + 1] - s[:m])[transition])
        if n_state is None:
            raise ValueError("WindowDataset needs at least one segment")
        self.n_state, self.n_act = n_state, n_act
        width = n_state + n_act
        self.inputs = np.concatenate(inputs) if inputs else np.empty((0, W, width))
        self.targets = np.concatenate(targets) if targets else np.empty((0, n_state))
        self.states = np.concatenate(all_s)
        self.actions = np.concatenate(all_a)
        self.deltas = np.concatenate(all_d)

    def __len__(self) -> int:
        return len(self.inputs)

    def normalizer(self) -> Normalizer:
        """z-score statistics of this data set."""
        return Normalizer.fit(self.states, self.actions, self.deltas)


class DynamicsModel(nn.Module):
    """LSTM-attention network predicting the normalised change of the state.

    Parameters
    ----------
    n_state, n_action : int
        Sizes of the state (9 on the data center) and action (4).
    hidden : int
        LSTM hidden size (paper: 32).
    dropout : float
        Dropout after the attention's ``tanh`` (paper: 0.1).
    device : str, optional
        ``"auto"`` (CUDA when available, else CPU), ``"cpu"`` or ``"cuda"``.

    Attributes
    ----------
    normalizer : Normalizer or None
        Statistics of the last training data (set by :func:`train`).
    optimizer : torch.optim.Adam or None
        Kept across retrains (created by the first :func:`train`).
    """

    def __init__(self, n_state: int, n_action: int, hidden: int = 32, dropout: float = 0.1,
                 device: str = "auto"):
        super().__init__()
        self.n_state, self.n_action, self.hidden = int(n_state), int(n_action), int(hidden)
        self.lstm = nn.LSTM(self.n_state + self.n_action, self.hidden, batch_first=True)
        self.attention = nn.Linear(self.hidden, 1, bias=False)
        self.dropout = nn.Dropout(float(dropout))
        self.head = nn.Linear(self.hidden, self.n_state)
        self.normalizer: Normalizer | None = None
        self.optimizer = None
        self.device = resolve_device(device)
        self.to(self.device)

    # ------------------------------------------------------------------ network
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised state change for normalised input windows ``x`` (batch, W, n_in)."""
        h, _ = self.lstm(x)
        return self._head(self._attend(h))

    def _attend(self, h):
        weights = torch.softmax(self.attention(torch.tanh(h)).squeeze(-1), dim=-1)
        return torch.einsum("bt,bth->bh", weights, h)

    def _head(self, context):
        return self.head(self.dropout(torch.tanh(context)))

    # --------------------------------------------------------------- prediction
    def _require_normalizer(self) -> Normalizer:
        if self.normalizer is None:
            raise RuntimeError("the dynamics model has no normalizer: train it first")
        return self.normalizer

    def predict(self, states, actions) -> np.ndarray:
        """Next state (plant units) after windows of states and actions.

        Parameters
        ----------
        states : array_like, shape (..., W, n_state)
        actions : array_like, shape (..., W, n_action)

        Returns
        -------
        numpy.ndarray, shape (..., n_state)
            ``s_{t+1}`` predicted from each window ending at ``t``.
        """
        norm = self._require_normalizer()
        states = np.asarray(states, dtype=float)
        x = norm.inputs(states, actions)
        lead = x.shape[:-2]
        xt = torch.as_tensor(x.reshape(-1, *x.shape[-2:]), dtype=torch.float32,
                             device=self.device)
        was_training = self.training
        self.eval()
        with torch.inference_mode():
            out = self(xt).cpu().numpy().astype(float)
        self.train(was_training)
        return states[..., -1, :] + norm.delta_inverse(out.reshape(*lead, self.n_state))

    def rollout(self, history_states, history_actions, state, actions, *,
                method: str = "incremental", action_columns=None) -> torch.Tensor:
        """Predicted states of many action sequences from one shared history (batched).

        Parameters
        ----------
        history_states : array_like or Tensor, shape (W - 1, n_state)
            States ``s_{t-W+1} … s_{t-1}`` (plant units).
        history_actions : array_like or Tensor, shape (W - 1, n_action)
            Actions applied after them.
        state : array_like or Tensor, shape (n_state,)
            Current state ``s_t``.
        actions : Tensor, shape (K, H, n_action)
            Candidate absolute action sequences ``a_t … a_{t+H-1}``; ``H ≤ W``.
        method : {"incremental", "full"}
            ``"full"`` runs the network on every whole window; ``"incremental"`` runs the LSTM
            over the history once per window start and only the candidates' own steps for all
            candidates (same result, far less work).
        action_columns : slice, optional
            State columns that hold the previous action (``slice(5, 9)`` on the data
            center): they are set to the applied action instead of predicted.

        Returns
        -------
        torch.Tensor, shape (K, H, n_state)
            Predicted ``ŝ_{t+1} … ŝ_{t+H}`` in plant units (float32, model's device).
        """
        if method not in ROLLOUT_METHODS:
            raise ValueError(f"method must be one of {ROLLOUT_METHODS}, got {method!r}")
        norm = self._require_normalizer()
        dev, f32 = self.device, torch.float32
        stats = norm.tensors(dev)
        hs = torch.as_tensor(history_states, dtype=f32, device=dev)
        ha = torch.as_tensor(history_actions, dtype=f32, device=dev)
        s0 = torch.as_tensor(state, dtype=f32, device=dev)
        actions = torch.as_tensor(actions, dtype=f32, device=dev)
        K, H, _ = actions.shape
        W = hs.shape[0] + 1
        if ha.shape[0] != W - 1:
            raise ValueError("history_states and history_actions need the same length")
        if H > W:
            raise ValueError(f"horizon {H} longer than the window {W} is not supported")
        a_norm = (actions - stats["action_mean"]) / stats["action_std"]
        x_hist = torch.cat([(hs - stats["state_mean"]) / stats["state_std"],
                            (ha - stats["action_mean"]) / stats["action_std"]], dim=-1)
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                if method == "full":
                    return self._rollout_full(x_hist, s0, actions, a_norm, stats,
                                              action_columns)
                return self._rollout_incremental(x_hist, s0, actions, a_norm, stats,
                                                 action_columns,
                                                 stateful=method == "stateful")
        finally:
            self.train(was_training)

    def _next_state(self, s, delta_norm, action, stats, action_columns):
        s_next = s + delta_norm * stats["delta_std"] + stats["delta_mean"]
        if action_columns is not None:
            s_next[:, action_columns] = action
        return s_next

    def _rollout_full(self, x_hist, s0, actions, a_norm, stats, action_columns):
        K, H, _ = actions.shape
        W = x_hist.shape[0] + 1
        seq = torch.empty(K, W - 1 + H, x_hist.shape[1], device=x_hist.device)
        seq[:, :W - 1] = x_hist
        s = s0.expand(K, -1)
        out = []
        for i in range(H):
            seq[:, W - 1 + i, :self.n_state] = (s - stats["state_mean"]) / stats["state_std"]
            seq[:, W - 1 + i, self.n_state:] = a_norm[:, i]
            s = self._next_state(s, self(seq[:, i:i + W]), actions[:, i], stats,
                                 action_columns)
            out.append(s)
        return torch.stack(out, dim=1)

    def _gate_weights(self):
        """LSTM weights with the gates reordered (i, f, o, g): one sigmoid over 3·hidden."""
        nh = self.hidden
        order = torch.cat([torch.arange(0, 2 * nh), torch.arange(3 * nh, 4 * nh),
                           torch.arange(2 * nh, 3 * nh)]).to(self.device)
        w_ih = self.lstm.weight_ih_l0[order]
        w_hh = self.lstm.weight_hh_l0[order]
        bias = (self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0)[order]
        return w_ih.t().contiguous(), w_hh.t().contiguous(), bias

    def _history_terms(self, x_hist, H, nw, w_ih, w_hh, bias, w_att):
        """LSTM over the history part of each window start, all starts in one batch.

        Row ``j`` (window start ``j``) is zeroed until its first position, so each row is the
        zero-state LSTM run over ``x_hist[j:]``. Returns its final ``(h, c)`` (nw, nh) and, per
        window ``j < H``, the attention terms over its history positions (start ``j``; for
        ``nw = 1`` every window reuses row 0's hidden states): max score ``m``, ``Σexp`` ``z``
        and ``Σexp·h`` ``S``.
        """
        L, nh, dev = x_hist.shape[0], self.hidden, x_hist.device
        h = torch.zeros(nw, nh, device=dev)
        c = torch.zeros(nw, nh, device=dev)
        states = torch.zeros(max(L, 1), nw, nh, device=dev)
        xp = torch.addmm(bias, x_hist, w_ih) if L else None                # (L, 4nh)
        for p in range(L):
            if p < nw:
                h[p:], c[p:] = 0.0, 0.0
            g = torch.addmm(xp[p], h, w_hh)
            g[:, :3 * nh].sigmoid_()
            g[:, 3 * nh:].tanh_()
            c = g[:, nh:2 * nh] * c + g[:, :nh] * g[:, 3 * nh:]
            h = g[:, 2 * nh:3 * nh] * torch.tanh(c)
            states[p] = h
        if L < nw:                       # windows made of candidates only start from zero
            h[L:], c[L:] = 0.0, 0.0
        pos = torch.arange(max(L, 1), device=dev)[:, None]
        start = torch.arange(H, device=dev)[None]
        hist = states[:, torch.arange(H, device=dev).clamp_max(nw - 1)]         # (L, H, nh)
        score = (torch.tanh(hist) @ w_att).masked_fill((pos < start) | (pos >= L), -torch.inf)
        m = score.max(0).values
        e = torch.exp(score - torch.where(torch.isfinite(m), m, 0.0))
        return h, c, m, e.sum(0), torch.einsum("lh,lhn->hn", e, hist)

    def _rollout_incremental(self, x_hist, s0, actions, a_norm, stats, action_columns,
                             stateful=False):
        K, H, _ = actions.shape
        nh = self.hidden
        dev = x_hist.device
        w_ih, w_hh, bias = self._gate_weights()
        w_att = self.attention.weight[0]
        # Window j starts at t-W+1+j. Its history part x_hist[j:] is shared by all
        # candidates: run the LSTM over it (batch 1) and keep its final (h, c) and its
        # attention terms (running max m, Σexp z, Σexp·h S). Stateful: one run from j = 0,
        # whose hidden states serve every window (an approximation of the trained model).
        nw = 1 if stateful else H
        h0, c0, m_hist, z_hist, S_hist = self._history_terms(x_hist, H, nw, w_ih, w_hh, bias,
                                                             w_att)
        h = h0[:, None].expand(nw, K, nh).contiguous()
        c = c0[:, None].expand(nw, K, nh).contiguous()
        m = m_hist[:, None].expand(H, K).contiguous()
        z = z_hist[:, None].expand(H, K).contiguous()
        S = S_hist[:, None].expand(H, K, nh).contiguous()
        gates = torch.empty(nw * K, 4 * nh, device=dev)
        tmp = torch.empty(nw * K, nh, device=dev)
        s = s0.expand(K, -1)
        out = []
        for i in range(H):
            # One LSTM step at position t+i with the shared input, for every open window
            # j ≥ i (stateful: the one carried state), then the online-softmax update.
            lo = 0 if stateful else i
            n = nw - lo
            x = torch.cat([(s - stats["state_mean"]) / stats["state_std"], a_norm[:, i]], 1)
            xp = torch.addmm(bias, x, w_ih)                           # (K, 4nh)
            g = gates[:n * K]
            torch.mm(h[lo:].view(n * K, nh), w_hh, out=g)
            g.view(n, K, 4 * nh).add_(xp)
            g[:, :3 * nh].sigmoid_()
            g[:, 3 * nh:].tanh_()
            cv, hv, t = c[lo:].view(n * K, nh), h[lo:].view(n * K, nh), tmp[:n * K]
            cv.mul_(g[:, nh:2 * nh]).addcmul_(g[:, :nh], g[:, 3 * nh:])
            torch.tanh(cv, out=t)
            torch.mul(g[:, 2 * nh:3 * nh], t, out=hv)
            torch.tanh(hv, out=t)
            score = (t @ w_att).view(n, K)
            if stateful:
                score = score.expand(H - i, K)
                hn_ = hv.view(1, K, nh).expand(H - i, K, nh)
            else:
                hn_ = hv.view(n, K, nh)
            m_new = torch.maximum(m[i:], score)
            scale = torch.exp(m[i:] - m_new)
            e = torch.exp(score - m_new)
            z[i:].mul_(scale).add_(e)
            S[i:].mul_(scale[..., None]).addcmul_(e[..., None], hn_)
            m[i:] = m_new
            # Window i is complete: its prediction gives the next input's state.
            context = S[i] / z[i][:, None]
            s = self._next_state(s, self._head(context), actions[:, i], stats, action_columns)
            out.append(s)
        return torch.stack(out, dim=1)


@dataclass
class TrainReport:
    """What one call of :func:`train` did.

    Attributes
    ----------
    train_loss, val_loss : list of float
        Mean MSE (normalised units) per finished epoch; ``val_loss`` empty without a split.
    epochs : int
        Epochs finished.
    diverged : bool
        A non-finite loss appeared; the weights and optimiser state of the end of the last
        good epoch were restored and training stopped.
    n_train, n_val : int
        Windows used for training and validation.
    """

    train_loss: list = field(default_factory=list)
    val_loss: list = field(default_factory=list)
    epochs: int = 0
    diverged: bool = False
    n_train: int = 0
    n_val: int = 0
    message: str = ""


def guarded_epoch(module, batches, loss_of):
    """One epoch of ``module.optimizer`` steps; the mean loss, or None if anything went non-finite.

    Parameters
    ----------
    module : torch.nn.Module
        Has an ``optimizer`` attribute.
    batches : sequence of index tensors
        The epoch's mini-batches.
    loss_of : callable
        ``loss_of(indices) -> scalar loss tensor``.

    Returns
    -------
    float or None
        Sample-weighted mean loss; None when a loss or a parameter became NaN or infinite
        (the caller restores its last good weights).
    """
    module.train()
    total, count = 0.0, 0
    for idx in batches:
        loss = loss_of(idx)
        if not torch.isfinite(loss):
            return None
        module.optimizer.zero_grad()
        loss.backward()
        module.optimizer.step()
        total += float(loss.detach()) * len(idx)
        count += len(idx)
    if not all(bool(torch.isfinite(p).all()) for p in module.parameters()):
        return None
    if not np.isfinite(total) or count == 0:
        return None
    return total / count


def train(model: DynamicsModel, data: WindowDataset, epochs: int, batch: int = 128,
          lr: float = 1e-3, split: float = 0.8, seed: int | None = 0) -> TrainReport:
    """Fit ``model`` to ``data`` with MSE and Adam, keeping model and optimiser across calls.

    The normaliser is recomputed from ``data`` first. Windows are split at random (``seed``)
    into ``split`` for training and the rest for validation.

    Parameters
    ----------
    model : DynamicsModel
    data : WindowDataset
    epochs : int
        Passes over the training windows (paper: M = 30 per retrain).
    batch : int
        Mini-batch size (windows).
    lr : float
        Adam learning rate (also applied to a kept optimiser).
    split : float
        Training share of the windows, in (0, 1]; 1 means no validation.
    seed : int, optional
        Seed of the split and of the shuffling.

    Returns
    -------
    TrainReport
    """
    if int(epochs) != epochs or epochs < 0:
        raise ValueError(f"epochs must be a non-negative integer, got {epochs!r}")
    if int(batch) != batch or batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch!r}")
    if not 0.0 < split <= 1.0:
        raise ValueError(f"split must be in (0, 1], got {split!r}")
    if len(data) < 2:
        raise ValueError(f"need at least 2 training windows, got {len(data)}")
    if (data.n_state, data.n_act) != (model.n_state, model.n_action):
        raise ValueError("data and model disagree on the state or action size")
    norm = data.normalizer()
    model.normalizer = norm
    dev = model.device
    x = torch.as_tensor(norm.inputs(data.inputs[..., :data.n_state],
                                    data.inputs[..., data.n_state:]),
                        dtype=torch.float32, device=dev)
    y = torch.as_tensor(norm.delta(data.targets), dtype=torch.float32, device=dev)
    gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
    order = torch.randperm(len(x), generator=gen)
    n_train = max(1, int(round(split * len(x)))) if split < 1 else len(x)
    n_train = min(n_train, len(x) - 1) if split < 1 else n_train
    tr, va = order[:n_train], order[n_train:]
    if model.optimizer is None:
        model.optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    for group in model.optimizer.param_groups:
        group["lr"] = lr
    report = TrainReport(n_train=len(tr), n_val=len(va))
    loss_fn = nn.MSELoss()
    good = (copy.deepcopy(model.state_dict()), copy.deepcopy(model.optimizer.state_dict()))
    for epoch in range(int(epochs)):
        perm = tr[torch.randperm(len(tr), generator=gen)]
        batches = [perm[start:start + batch].to(dev) for start in range(0, len(perm), batch)]
        mean_loss = guarded_epoch(model, batches, lambda idx: loss_fn(model(x[idx]), y[idx]))
        if mean_loss is None:
            model.load_state_dict(good[0])
            model.optimizer.load_state_dict(good[1])
            report.diverged = True
            report.message = (f"non-finite loss in epoch {epoch + 1}: kept the weights of "
                              f"epoch {epoch}")
            break
        report.train_loss.append(mean_loss)
        if len(va):
            model.eval()
            with torch.no_grad():
                report.val_loss.append(float(loss_fn(model(x[va.to(dev)]), y[va.to(dev)])))
        report.epochs += 1
        good = (copy.deepcopy(model.state_dict()), copy.deepcopy(model.optimizer.state_dict()))
    model.eval()
    return report
