"""The paper's LSTM-attention dynamics model, its normalisation, training windows and training.

The model maps a window of the last ``W`` inputs ``x_t = (s_t, a_t)`` (state and action, each
z-scored) to the z-scored *change* of the state ``s_{t+1} - s_t`` (Zhang et al., BuildSys '19,
§4.2.1 and §5.2.3; hidden size and dropout from the authors' code,
github.com/vermouth1992/mbrl-hvac): one LSTM layer (hidden 32), attention weights
``softmax_t(tanh(h_t) · w)``, their weighted sum of the hidden states, ``tanh``, dropout 0.1 and
a linear layer to the state size. On the data center the state is the observation followed by
the previous absolute action (5 + 4 = 9 values).

:meth:`DynamicsModel.rollout` predicts many action sequences from one shared history, either
by recomputing every window (``method="full"``) or incrementally (``method="incremental"``):
the LSTM runs over the shared history once per window start (one packed batch of at most
``H`` rows) and only the candidates' own steps are computed for all candidates, with the
attention sums updated step by step. Both give the same numbers (to float32 rounding). The
incremental path keeps its reordered weights per model (rebuilt when a parameter's version
or storage, or the normaliser, changes) and its scratch buffers per thread.

Torch stays inside :mod:`controllers.neural`; inputs and outputs of the public helpers are
numpy arrays unless a method says otherwise.
"""
from __future__ import annotations

import contextlib
import copy
import threading
import time
import weakref
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from plants import checks

#: ``DynamicsModel.rollout`` methods: exact full-window recomputation, its exact incremental
#: equivalent, and the cheaper stateful approximation (see :meth:`DynamicsModel.rollout`).
ROLLOUT_METHODS = ("incremental", "full", "stateful")
#: Kernels of the incremental rollout: numba's fused blocks on a CPU, torch's tensor passes
#: (any device), or ``"auto"``: fused on a CPU, torch elsewhere.
ROLLOUT_KERNELS = ("auto", "fused", "torch")
#: Readouts of :class:`DynamicsModel`: the paper's, and the paper's joined with the last state.
READOUTS = ("attention", "attention+last")

_NORM_FIELDS = ("state_mean", "state_std", "action_mean", "action_std", "delta_mean",
                "delta_std")
# Per-model weights of the fast rollout (see DynamicsModel._inference_weights); weak keys,
# so the cache never keeps a model alive and is not part of its state or pickle.
_FAST_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_WORKSPACES: dict = {}

__all__ = ["ROLLOUT_METHODS", "ROLLOUT_KERNELS", "Normalizer", "WindowDataset", "DynamicsModel", "TrainReport", "train",
           "make_states", "resolve_device", "guarded_epoch"]


@contextlib.contextmanager
def torch_on_one_thread(active: bool):
    """Torch's intra-op pool at one thread inside the block when ``active`` (restored after)."""
    if not active:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _workspace(device, **sizes) -> dict:
    """Scratch tensors of the fast rollout, reused from call to call.

    Fresh buffers of tens of MB cost page faults on every call. One flat buffer per name is
    kept per thread and device (so concurrent rollouts in threads never share one) and grown
    when needed; smaller calls (CEM's rounds) take a leading part of it, shaped to size.
    """
    K, H, nw, nh = sizes["K"], sizes["H"], sizes["nw"], sizes["nh"]
    shapes = {"hx": (nh + sizes["n_in"] + 1, nw, K), "a_fm": (H, sizes["n_a"], K),
              "a_norm": (H, sizes["n_a"], K), "s": (H, sizes["n_s"], K),
              "g": (4 * nh * nw * K,), "t": (nh * nw * K,), "c": (nh, nw, K),
              "S": (nh, H, K), "z": (H, K), "m": (H, K)}
    flat = _WORKSPACES.setdefault((threading.get_ident(), str(device)), {})
    buffers = {}
    for name, shape in shapes.items():
        numel = int(np.prod(shape))
        if name not in flat or flat[name].numel() < numel:
            flat[name] = torch.empty(numel, device=device)
        buffers[name] = flat[name][:numel].view(shape)
    return buffers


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
        checks.count(window, "window")
        if segment_steps is not None:
            checks.count(segment_steps, "segment_steps")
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
    readout : {"attention", "attention+last"}
        What the output layer sees: the paper's attention-weighted sum of the hidden states
        alone, or that sum joined with the last hidden state. The softmax average dilutes
        the newest step — the only one that carries the action being scored — over the
        whole window; with random-action data the paper's readout stayed at the variance of
        the targets (validation MSE ≈ 0.97 in normalised units after 150 epochs, W = 20,
        65 days) where the joined readout reached 0.35.

    Attributes
    ----------
    normalizer : Normalizer or None
        Statistics of the last training data (set by :func:`train`).
    optimizer : torch.optim.Adam or None
        Kept across retrains (created by the first :func:`train`).
    """

    def __init__(self, n_state: int, n_action: int, hidden: int = 32, dropout: float = 0.1,
                 device: str = "auto", readout: str = "attention"):
        super().__init__()
        if readout not in READOUTS:
            raise ValueError(f"readout must be one of {READOUTS}, got {readout!r}")
        self.n_state, self.n_action, self.hidden = int(n_state), int(n_action), int(hidden)
        self.readout = readout
        self.lstm = nn.LSTM(self.n_state + self.n_action, self.hidden, batch_first=True)
        self.attention = nn.Linear(self.hidden, 1, bias=False)
        self.dropout = nn.Dropout(float(dropout))
        width = self.hidden * (2 if readout == "attention+last" else 1)
        self.head = nn.Linear(width, self.n_state)
        self.normalizer: Normalizer | None = None
        self.optimizer = None
        self.device = resolve_device(device)
        self.to(self.device)

    # ------------------------------------------------------------------ network
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised state change for normalised input windows ``x`` (batch, W, n_in)."""
        h, _ = self.lstm(x)
        context = self._attend(h)
        if self.readout == "attention+last":
            context = torch.cat([context, h[:, -1]], dim=-1)
        return self._head(context)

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
                method: str = "incremental", action_columns=None,
                kernel: str = "auto", threads: int | None = None) -> torch.Tensor:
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
        method : {"incremental", "full", "stateful"}
            ``"full"`` runs the network on every whole window; ``"incremental"`` runs the LSTM
            over the history once per window start and only the candidates' own steps for all
            candidates (same result, far less work); ``"stateful"`` carries one LSTM state
            from the first window's start past later window starts (H candidate steps; an
            approximation of the trained model). Both fast methods always use eval-mode
            maths (no dropout).
        action_columns : slice, optional
            State columns that hold the previous action (``slice(5, 9)`` on the data
            center): they are set to the applied action instead of predicted.
        kernel : {"auto", "fused", "torch"}
            How ``"incremental"`` computes the candidates' steps: ``"fused"`` in cache-sized
            blocks of candidates, one compiled pass per step (:mod:`controllers.neural.fused`;
            CPU only, tanh and sigmoid by a rational approximation: about 1e-6 of a state-change
            standard deviation from ``"torch"``), or ``"torch"`` as whole-tensor passes.
            ``"auto"`` takes ``"fused"`` on a CPU and ``"torch"`` on any other device.
        threads : int, optional
            Worker threads of the fused kernel (default: torch's thread count). A caller that
            keeps torch at one thread around the rollout (as :class:`ShootingMPC` does, so
            that torch's idle OpenMP workers do not spin on the cores the kernel uses) gives
            the count here.

        Returns
        -------
        torch.Tensor, shape (K, H, n_state)
            Predicted ``ŝ_{t+1} … ŝ_{t+H}`` in plant units (float32, model's device).
        """
        if method not in ROLLOUT_METHODS:
            raise ValueError(f"method must be one of {ROLLOUT_METHODS}, got {method!r}")
        if kernel not in ROLLOUT_KERNELS:
            raise ValueError(f"kernel must be one of {ROLLOUT_KERNELS}, got {kernel!r}")
        norm = self._require_normalizer()
        dev, f32 = self.device, torch.float32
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
        fused = self._fused_kernel(kernel, method, action_columns)
        if method != "full":           # eval-mode maths throughout: dropout never applies
            with torch.inference_mode():
                if fused:
                    return self._rollout_fused(hs, ha, s0, actions, action_columns, threads)
                return self._rollout_fast(hs, ha, s0, actions, action_columns,
                                          stateful=method == "stateful")
        stats = norm.tensors(dev)
        a_norm = (actions - stats["action_mean"]) / stats["action_std"]
        x_hist = torch.cat([(hs - stats["state_mean"]) / stats["state_std"],
                            (ha - stats["action_mean"]) / stats["action_std"]], dim=-1)
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                return self._rollout_full(x_hist, s0, actions, a_norm, stats, action_columns)
        finally:
            self.train(was_training)

    def _fused_kernel(self, kernel, method, action_columns) -> bool:
        """Whether the fused kernel runs this rollout (``"fused"`` where it cannot: an error)."""
        contiguous = action_columns is None or (isinstance(action_columns, slice)
                                                and action_columns.step in (None, 1))
        if kernel == "torch" or (kernel == "auto" and (method != "incremental" or not contiguous
                                                       or self.device.type != "cpu")):
            return False
        if method != "incremental":
            raise ValueError(f"kernel='fused' runs method='incremental' only, got {method!r}")
        if self.device.type != "cpu":
            raise ValueError(f"kernel='fused' runs on the CPU; this model is on {self.device}")
        if not contiguous:
            raise ValueError("kernel='fused' needs action_columns as a slice with step 1, "
                             f"got {action_columns!r}")
        return True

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

    # ------------------------------------------------------------ fast inference
    #: Largest ``‖w_att‖₁`` for which the attention softmax is computed without a running
    #: maximum: every score is then in [-40, 40], so exp never overflows or underflows.
    _FIXED_SHIFT_BOUND = 40.0

    def _inference_weights(self):
        """Weights of the fast rollout, rebuilt only when a parameter or the normaliser changes.

        Feature-major (gates along rows, candidates along columns): the LSTM gates reordered
        to (i, f, o, g) so one ``sigmoid_`` covers a contiguous block. The cache
        key holds each parameter with its storage pointer and in-place version counter (an
        optimiser step or ``load_state_dict`` bumps it) and the normaliser's arrays.
        """
        norm = self._require_normalizer()
        params = tuple(self.parameters())
        key = tuple((p, p.data_ptr(), p._version) for p in params)
        stats = tuple(np.asarray(getattr(norm, k), dtype=float) for k in _NORM_FIELDS)
        cached = _FAST_CACHE.get(self)
        if (cached is not None and len(cached[0]) == len(key)
                and all(a[0] is b[0] and a[1:] == b[1:] for a, b in zip(cached[0], key))
                and all(np.array_equal(a, b) for a, b in zip(cached[1], stats))):
            return cached[2]
        nh, dev, f32 = self.hidden, self.device, torch.float32
        with torch.inference_mode():
            order = torch.cat([torch.arange(0, 2 * nh), torch.arange(3 * nh, 4 * nh),
                               torch.arange(2 * nh, 3 * nh)]).to(dev)
            t = {k: torch.as_tensor(v, dtype=f32, device=dev)
                 for k, v in zip(_NORM_FIELDS, stats)}
            w_att = self.attention.weight[0].detach().clone()
            weights = {
                "w_ih": self.lstm.weight_ih_l0.detach()[order].contiguous(),      # (4nh, n_in)
                "w_hh": self.lstm.weight_hh_l0.detach()[order].contiguous(),      # (4nh, nh)
                "bias": (self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0).detach()[order][:, None]
                .contiguous(),
                "w_att": w_att[None].contiguous(),                                # (1, nh)
                "fixed_shift": float(w_att.abs().sum()) <= self._FIXED_SHIFT_BOUND,
                "w_head": self.head.weight.detach().clone(),                     # (n_s, nh)
                "b_head": self.head.bias.detach()[:, None].clone(),
                "delta_std": t["delta_std"][:, None], "delta_mean": t["delta_mean"][:, None],
                "in_mean": torch.cat([t["state_mean"], t["action_mean"]])[:, None],
                "in_scale": (1.0 / torch.cat([t["state_std"], t["action_std"]]))[:, None],
            }
            weights["w_aug"] = torch.cat([weights["w_hh"], weights["w_ih"], weights["bias"]],
                                         dim=1)                        # (4nh, nh + n_in + 1)
        _FAST_CACHE[self] = (key, stats, weights)
        return weights

    def _history_fast(self, x_hist, H, nw, wt):
        """Shared LSTM runs over the history, one per window start, in one packed ``nn.LSTM``.

        Row ``r`` is the zero-state run over ``x_hist[r:]`` (normalised inputs, (L, n_in)).
        Window ``j < H`` uses row ``min(j, nw - 1)`` from absolute position ``j`` on
        (``nw = H``: its own row; stateful ``nw = 1``: row 0's states serve every window).

        Returns
        -------
        h0, c0 : Tensor, shape (nh, nw)
            Final states of each row (zero for rows without history), feature-major.
        z, S : Tensor, shape (H, 1) and (nh, H, 1)
            Per window, ``Σ exp(score - shift)`` and ``Σ exp(score - shift)·h`` over its
            history positions.
        m : Tensor, shape (H, 1), or None
            The windows' running maximum score (the shift); None with the fixed shift 0.
        """
        L, nh, dev = x_hist.shape[0], self.hidden, x_hist.device
        h0 = torch.zeros(nh, nw, device=dev)
        c0 = torch.zeros(nh, nw, device=dev)
        z = torch.zeros(H, 1, device=dev)
        S = torch.zeros(nh, H, 1, device=dev)
        m = None if wt["fixed_shift"] else torch.full((H, 1), -torch.inf, device=dev)
        rows = min(nw, L)                       # rows with at least one history position
        if rows == 0:
            return h0, c0, z, S, m
        lengths = L - torch.arange(rows)
        pos = torch.arange(L)
        idx = (torch.arange(rows)[:, None] + pos[None]).clamp_max(L - 1)      # (rows, L)
        packed = nn.utils.rnn.pack_padded_sequence(x_hist[idx.to(dev)], lengths,
                                                   batch_first=True)
        out, (hn, cn) = self.lstm(packed)
        states, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True,
                                                     total_length=L)         # (rows, L, nh)
        h0[:, :rows], c0[:, :rows] = hn[0].t(), cn[0].t()
        # window j: row r_j, local positions q with r_j + q >= j and q < L - r_j
        j = torch.arange(H)
        r = j.clamp_max(nw - 1)
        valid = (pos[None] >= (j - r)[:, None]) & (pos[None] < (L - r)[:, None])   # (H, L)
        valid &= (r < rows)[:, None]
        hist = states[r.clamp_max(rows - 1).to(dev)]                          # (H, L, nh)
        score = (torch.tanh(hist) @ wt["w_att"][0]).masked_fill(~valid.to(dev), -torch.inf)
        if m is not None:
            m = score.max(1, keepdim=True).values
            score = score - torch.where(torch.isfinite(m), m, 0.0)
        e = torch.exp(score)                                                  # 0 if invalid
        z[:, 0] = e.sum(1)
        S[:, :, 0] = torch.einsum("jl,jln->nj", e, hist)
        return h0, c0, z, S, m

    def _rollout_fast(self, hs, ha, s0, actions, action_columns, stateful=False):
        """Incremental (or stateful) rollout, feature-major, with the cached weights.

        Every candidate tensor is (features, windows, K), so each gate is a contiguous block
        and every elementwise op is one long vectorised loop. The history (shared by all
        candidates) runs at batch size ≤ H; at horizon step 0 the windows' recurrent states
        are still shared, so their ``w_hh`` product is (4nh, nw) and broadcast.
        """
        wt = self._inference_weights()
        K, H, n_a = actions.shape
        nh, n_s, dev = self.hidden, self.n_state, hs.device
        n_in = n_s + n_a
        x_hist = torch.cat([hs, ha], dim=-1).sub_(wt["in_mean"][:, 0]).mul_(wt["in_scale"][:, 0])
        nw = 1 if stateful else H
        h0, c0, z0, S0, m0 = self._history_fast(x_hist, H, nw, wt)
        w_hh, w_aug, w_att = wt["w_hh"], wt["w_aug"], wt["w_att"]
        ws = _workspace(dev, K=K, H=H, nw=nw, nh=nh, n_in=n_in, n_s=n_s, n_a=n_a)
        hx, a_fm, a_norm, s_buf = ws["hx"], ws["a_fm"], ws["a_norm"], ws["s"]
        g_buf, t_buf, c, S, z, m = ws["g"], ws["t"], ws["c"], ws["S"], ws["z"], None
        # rows of hx: h (nh), the step's normalised input (n_in), 1 (bias): every window's
        # gates w_hh·h + w_ih·x + b come from one matmul with w_aug = [w_hh | w_ih | b]
        h, x_rows = hx[:nh], slice(nh, nh + n_in)
        hx[nh + n_in].fill_(1.0)
        a_fm.copy_(actions.permute(1, 2, 0))                                  # (H, n_a, K)
        torch.sub(a_fm, wt["in_mean"][n_s:], out=a_norm).mul_(wt["in_scale"][n_s:])
        if m0 is not None:
            m = ws["m"]
            m.copy_(m0.expand(H, K))
        s = s0[:, None].expand(n_s, K)
        for i in range(H):
            lo = 0 if stateful else i
            n = nw - lo
            torch.sub(s, wt["in_mean"][:n_s], out=hx[nh:nh + n_s, lo]).mul_(wt["in_scale"][:n_s])
            hx[nh + n_s:nh + n_in, lo] = a_norm[i]
            g = g_buf[:4 * nh * n * K].view(4 * nh, n, K)
            if i == 0:       # shared recurrent states: (4nh, nw) broadcast over candidates
                xp = torch.mm(w_aug[:, nh:], hx[nh:, 0])                      # (4nh, K)
                torch.add(xp[:, None, :], (w_hh @ h0)[:, :, None], out=g)
            else:
                if n > 1:    # the same input for every open window
                    hx[x_rows, lo + 1:] = hx[x_rows, lo:lo + 1]
                torch.mm(w_aug, hx[:, lo:].flatten(1), out=g.view(4 * nh, n * K))
            # one sigmoid_ and one tanh_ over contiguous blocks (sigmoid as 1 + tanh(x/2)
            # with an affine pass measured no faster: the transcendentals dominate)
            g[:3 * nh].sigmoid_()
            g[3 * nh:].tanh_()
            gi, gf, go, gg = g[:nh], g[nh:2 * nh], g[2 * nh:3 * nh], g[3 * nh:]
            th = t_buf[:nh * n * K].view(nh, n, K)
            if i == 0:
                torch.mul(gf, c0[:, :, None], out=c).addcmul_(gi, gg)
                torch.tanh(c, out=th)
                torch.mul(go, th, out=h)
                hv, cv = h, c
            else:
                hv, cv = h[:, lo:], c[:, lo:]
                cv.mul_(gf).addcmul_(gi, gg)
                torch.tanh(cv, out=th)
                torch.mul(go, th, out=hv)
            # attention of the new position, for every window still open (j ≥ i)
            torch.tanh(hv, out=th)
            score = torch.mm(w_att, th.view(nh, n * K)).view(n, K)
            if stateful:
                score, hv = score.expand(H - i, K), hv.expand(nh, H - i, K)
            if m is None:                        # fixed shift 0: |score| ≤ ‖w_att‖₁ ≤ 40
                e = score.exp_() if not stateful else score.exp()
            else:                                # running maximum (online softmax)
                m_new = torch.maximum(m[i:], score)
                scale = torch.exp(m[i:] - m_new)
                e = torch.exp(score - m_new)
                m[i:] = m_new
                if i == 0:   # the history terms (·, 1) broadcast into the candidates' sums
                    torch.mul(z0, scale, out=z)
                    torch.mul(S0, scale, out=S)
                else:
                    z[i:].mul_(scale)
                    S[:, i:].mul_(scale)
            if i == 0 and m is None:
                torch.add(z0, e, out=z)
                torch.addcmul(S0, e, hv, out=S)
            else:
                z[i:].add_(e)
                S[:, i:].addcmul_(e, hv)
            # window i is complete: its prediction is the next step's state
            ctx = torch.mul(S[:, i], z[i].reciprocal()).tanh_()
            # s' = (s + Δ·σ_Δ) + μ_Δ in the reference's order: no drift of one ulp per step
            delta = torch.addmm(wt["b_head"], wt["w_head"][:, :nh], ctx)
            if self.readout == "attention+last":
                # window i's newest hidden state, tanh'd above for its attention score
                delta.addmm_(wt["w_head"][:, nh:], th[:, 0])
            s = torch.addcmul(s, delta, wt["delta_std"], out=s_buf[i]).add_(wt["delta_mean"])
            if action_columns is not None:
                s[action_columns] = a_fm[i]
        return s_buf.permute(2, 0, 1).contiguous()

    def _rollout_fused(self, hs, ha, s0, actions, action_columns, threads=None):
        """The incremental rollout with the candidates' steps in numba's fused blocks.

        The shared history runs in torch as for :meth:`_rollout_fast`; the candidates' part
        runs in :func:`controllers.neural.fused.rollout_candidates` on ``threads`` workers
        (default: as many as torch may use).
        """
        from . import fused          # numba compiles on first use: only for who needs it

        workers = torch.get_num_threads() if threads is None else checks.count(threads,
                                                                               "threads")
        with torch_on_one_thread(True):   # no idle OpenMP workers spinning beside the kernel
            arrays = self._fused_arrays(hs, ha, s0, actions, action_columns)
        return torch.from_numpy(fused.rollout_candidates(arrays, threads=workers))

    def _fused_arrays(self, hs, ha, s0, actions, action_columns) -> dict:
        """The inputs of :func:`controllers.neural.fused.rollout_candidates` (float32 numpy):
        the cached weights, the candidates' actions feature-major, and the windows' shared
        history terms (computed here, in torch)."""
        wt = self._inference_weights()
        K, H, n_a = actions.shape
        nh, n_s = self.hidden, self.n_state
        x_hist = torch.cat([hs, ha], dim=-1).sub_(wt["in_mean"][:, 0]).mul_(wt["in_scale"][:, 0])
        h0, c0, z0, S0, m0 = self._history_fast(x_hist, H, H, wt)
        a_fm = actions.permute(1, 2, 0)                                       # (H, n_a, K)
        a_norm = (a_fm - wt["in_mean"][n_s:]) * wt["in_scale"][n_s:]
        last = self.readout == "attention+last"
        cols = action_columns if action_columns is not None else slice(0, 0)
        lo, hi, _ = cols.indices(n_s)

        def arr(t):
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)

        weights = wt.get("fused")       # kept with the weights' cache entry: same lifetime
        if weights is None or weights["use_last"] != last:
            weights = wt["fused"] = {
                "in_mean": arr(wt["in_mean"][:n_s, 0]), "in_scale": arr(wt["in_scale"][:n_s, 0]),
                "w_x1": arr(torch.cat([wt["w_ih"], wt["bias"]], dim=1)), "w_hh": arr(wt["w_hh"]),
                "w_att": arr(wt["w_att"][0]), "w_ctx": arr(wt["w_head"][:, :nh]),
                "w_last": arr(wt["w_head"][:, nh:]) if last else np.zeros((n_s, nh), np.float32),
                "use_last": last, "b_head": arr(wt["b_head"][:, 0]),
                "delta_std": arr(wt["delta_std"][:, 0]),
                "delta_mean": arr(wt["delta_mean"][:, 0])}
        return {
            **weights,
            "s0": arr(s0), "a_raw": arr(a_fm), "a_norm": arr(a_norm),
            "hh0": arr(wt["w_hh"] @ h0), "c0": arr(c0), "z0": arr(z0[:, 0]),
            "S0": arr(S0[:, :, 0]),
            "m0": np.zeros(H, np.float32) if m0 is None else arr(m0[:, 0]),
            "fixed_shift": m0 is None, "act_lo": lo, "act_hi": max(lo, hi),
        }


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
    seconds : float
        Wall time of the call, s.
    """

    train_loss: list = field(default_factory=list)
    val_loss: list = field(default_factory=list)
    epochs: int = 0
    diverged: bool = False
    n_train: int = 0
    n_val: int = 0
    message: str = ""
    seconds: float = 0.0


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
    checks.count(epochs, "epochs", minimum=0)
    checks.count(batch, "batch")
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
    started = time.perf_counter()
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
    report.seconds = time.perf_counter() - started
    return report
