"""Quality of a learned dynamics model: open-loop prediction and the H-step deviation.

The paper (Zhang et al., BuildSys '19, §5.3.1) scores its LSTM-attention model by the *H-step
deviation percentage*

.. math::

    d_H = \\frac{1}{H} \\sum_{h=1}^{H}
          \\left\\| \\frac{o(t+h) - \\hat o(t+h)}{o(t+h)} \\right\\|

where :math:`\\hat o` is predicted *open loop*: the model starts from a true window of the last
``W`` (state, action) pairs and then feeds its own predictions back, given only the true
actions, for ``H = 96`` steps (a day of 15-min steps). This module provides

- :func:`open_loop`: that sliding-window prediction, batched over many start times in one
  torch batch (the loop runs over the ``H`` steps only);
- :func:`deviation_percent`: :math:`d_H` in %, per start (and averaged on request), with the
  norm and the guard against division by ~0 documented there;
The paper's table of these deviations (window lengths × cities), which collects data on a
plant, is an experiment and lives in :func:`toolkit.model_quality.deviation_table`.
"""
from __future__ import annotations

from numbers import Integral, Real

import numpy as np
import torch

from .dynamics import DynamicsModel

__all__ = ["open_loop", "deviation_percent", "NORMS", "int_at_least"]

#: Norms accepted by :func:`deviation_percent` for the ``||·||`` of the relative-error vector.
NORMS = ("mean", "l2", "max")


def int_at_least(value, what: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ValueError(f"{what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- prediction

def open_loop(model: DynamicsModel, states, actions, starts, horizon: int, window: int, *,
              action_columns=None, batch: int = 4096) -> np.ndarray:
    """Open-loop ``horizon``-step predictions from many start times at once.

    From each start ``t`` the model sees the true window ``s_{t-W+1} … s_t`` with the actions
    ``a_{t-W+1} … a_t`` and predicts ``ŝ_{t+1}``; then the window slides by one step over its
    own prediction (with the true action ``a_{t+1}``), and so on up to ``ŝ_{t+H}``. Only the
    actions are taken from the data after ``t``; the state columns that hold the previous
    action (``action_columns``) are set from those true actions rather than predicted.

    Parameters
    ----------
    model : DynamicsModel
        A trained model (it needs its ``normalizer``); run in eval mode (no dropout), its
        training mode is restored afterwards.
    states : array_like, shape (n + 1, n_state)
        One contiguous run of true states ``s_0 … s_n`` (plant units; see
        :func:`~controllers.neural.dynamics.make_states`).
    actions : array_like, shape (n, n_act)
        The absolute actions ``a_0 … a_{n-1}`` applied after them (plant units).
    starts : array_like of int, shape (B,)
        Start times ``t`` (the index of the last true state of each window); each needs
        ``W - 1 <= t`` and ``t + horizon <= n``.
    horizon : int
        Steps ``H`` to predict (any length; the paper uses 96).
    window : int
        Window length ``W`` the model was trained with (the LSTM itself accepts any length).
    action_columns : slice or sequence of int, optional
        State columns holding the previous applied action (``slice(5, 9)`` on the data
        center); ``ŝ_{t+h}`` gets ``a_{t+h-1}`` there. ``None``: every column is predicted.
    batch : int
        Starts per torch batch (bounds memory: ``batch × (W + H) × (n_state + n_act)``
        floats).

    Returns
    -------
    numpy.ndarray, shape (B, horizon, n_state)
        ``ŝ_{t+1} … ŝ_{t+H}`` for every start, plant units (computed in float32). The matching
        truth is ``states[starts[:, None] + 1 + arange(horizon)]``.

    Raises
    ------
    RuntimeError
        If the model has no normalizer (never trained).
    ValueError
        On inconsistent shapes, starts out of range, or a non-finite value in a window or in
        an action that a prediction uses.
    """
    norm = getattr(model, "normalizer", None)
    if norm is None:
        raise RuntimeError("open_loop: the dynamics model has no normalizer: train it first")
    H = int_at_least(horizon, "horizon", 1)
    W = int_at_least(window, "window", 1)
    batch = int_at_least(batch, "batch", 1)
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != 2 or actions.ndim != 2 or len(states) != len(actions) + 1:
        raise ValueError("open_loop needs states (n+1, n_state) and actions (n, n_act); got "
                         f"{states.shape} and {actions.shape}")
    ns, na = states.shape[1], actions.shape[1]
    if (ns, na) != (model.n_state, model.n_action):
        raise ValueError(f"data have {ns} state and {na} action columns; the model expects "
                         f"{model.n_state} and {model.n_action}")
    starts_arr = np.asarray(starts)
    if starts_arr.ndim != 1 or (starts_arr.size and not np.issubdtype(starts_arr.dtype,
                                                                      np.integer)):
        raise ValueError(f"starts must be a 1-d array of integers, got {starts!r}")
    starts_arr = starts_arr.astype(np.int64)
    n = len(actions)
    bad = (starts_arr < W - 1) | (starts_arr + H > n)
    if bad.any():
        raise ValueError(f"starts {starts_arr[bad][:5].tolist()} out of range: with window "
                         f"{W} and horizon {H} a start t needs {W - 1} <= t <= {n - H}")
    # Every state of each true window and every action up to a_{t+H-1} must be finite.
    s_ok = np.concatenate([[0], np.cumsum(~np.all(np.isfinite(states), axis=1))])
    a_ok = np.concatenate([[0], np.cumsum(~np.all(np.isfinite(actions), axis=1))])
    nonfinite = ((s_ok[starts_arr + 1] - s_ok[starts_arr + 1 - W] > 0)
                 | (a_ok[starts_arr + H] - a_ok[starts_arr + 1 - W] > 0))
    if nonfinite.any():
        raise ValueError(f"non-finite states or actions in the data used by starts "
                         f"{starts_arr[nonfinite][:5].tolist()}")
    out = np.empty((len(starts_arr), H, ns))
    dev = model.device
    stats = norm.tensors(dev)
    # torch.tensor copies: the inputs may be read-only views of a DataFrame.
    s_all = torch.tensor(states, dtype=torch.float32, device=dev)
    a_all = torch.tensor(actions, dtype=torch.float32, device=dev)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            for lo in range(0, len(starts_arr), batch):
                t = torch.as_tensor(starts_arr[lo:lo + batch], device=dev)
                out[lo:lo + batch] = _open_loop_batch(model, s_all, a_all, t, H, W, stats,
                                                      action_columns).cpu().numpy()
    finally:
        model.train(was_training)
    return out


def _open_loop_batch(model, s_all, a_all, t, H, W, stats, action_columns):
    """Open-loop prediction for the start tensor ``t`` (B,), tensors in plant units."""
    ns = s_all.shape[1]
    offsets = torch.arange(1 - W, H, device=t.device)
    act = a_all[t[:, None] + offsets]                     # a_{t-W+1} … a_{t+H-1}: (B, W+H-1, na)
    # One normalised input sequence per start; position W-1+i holds time t+i, and the
    # predicted states are written into it as they come, so window i is seq[:, i:i+W].
    seq = torch.empty(len(t), W + H - 1, ns + act.shape[2], device=t.device)
    seq[:, :, ns:] = (act - stats["action_mean"]) / stats["action_std"]
    seq[:, :W, :ns] = (s_all[t[:, None] + offsets[:W]] - stats["state_mean"]) / stats["state_std"]
    s = s_all[t]
    pred = torch.empty(len(t), H, ns, device=t.device)
    for i in range(H):
        s = s + model(seq[:, i:i + W]) * stats["delta_std"] + stats["delta_mean"]
        if action_columns is not None:
            s[:, action_columns] = act[:, W - 1 + i]      # ŝ_{t+i+1} carries a_{t+i}
        pred[:, i] = s
        if i + 1 < H:
            seq[:, W + i, :ns] = (s - stats["state_mean"]) / stats["state_std"]
    return pred


# --------------------------------------------------------------------------- deviation

def deviation_percent(observed, predicted, *, rel_floor: float = 0.1, floor=None,
                      norm: str = "mean", mean: bool = False):
    """The paper's H-step deviation ``d_H`` in %, per start (or averaged).

    ``d_H = 100 · 1/H Σ_h ||e(t+h)||`` with the element-wise relative error
    ``e_c = (o_c - ô_c) / max(|o_c|, f_c)`` over the observation components ``c``.

    **Norm.** The paper does not say which ``||·||``. The default ``"mean"`` is the mean
    absolute relative error over the components (the L1 norm divided by their number), so the
    figure reads as "the typical prediction is off by d % of the observed value" whatever the
    number of observations; the Euclidean norm (``"l2"``) grows with ``sqrt(n_obs)`` for the
    same per-component accuracy, and ``"max"`` reports the worst component.

    **Division by ~0.** Relative errors blow up where an observation crosses 0: ``T_out`` in
    °C in a Chicago winter, or a fan power near 0. Every denominator is floored at ``f_c``,
    by default ``rel_floor`` times the mean ``|o_c|`` of that component over all the data
    passed (10 %: a zone at 23 °C or a 100 kW IT load never reach the floor, while a 1 °C
    error on an outdoor temperature of 0.1 °C counts as 1 °C relative to the component's
    typical size rather than as 1000 %). This keeps the relative-error meaning of the paper for
    every value of ordinary size. Converting temperatures to K instead would make every
    temperature error look 10× smaller than in °C (1 K in 296 K is 0.3 %), which hides the
    zone-temperature errors a controller cares about; pass observations in K to get that
    reading (``floor`` and ``rel_floor`` then rarely matter).

    Parameters
    ----------
    observed, predicted : array_like, shape (..., H, n_obs)
        True and predicted observations ``o(t+1…t+H)`` (plant units), any leading axes
        (typically one per start).
    rel_floor : float
        ``f_c = rel_floor · mean|o_c|`` when ``floor`` is not given; ``0`` gives the pure
        relative error (an observed 0 then raises).
    floor : array_like, shape (n_obs,) or scalar, optional
        Absolute floors ``f_c`` (plant units), instead of ``rel_floor``.
    norm : {"mean", "l2", "max"}
        The norm of the relative-error vector at each step (see above).
    mean : bool
        Return the mean over all starts (a float) instead of the per-start values.

    Returns
    -------
    numpy.ndarray, shape (...) or float
        ``d_H`` in % per start (the leading axes of the input), or its mean.

    Raises
    ------
    ValueError
        On different shapes, fewer than 2 axes, a non-finite value, a negative floor, an
        unknown norm, or a zero denominator.
    """
    o = np.asarray(observed, dtype=float)
    p = np.asarray(predicted, dtype=float)
    if o.shape != p.shape:
        raise ValueError(f"observed {o.shape} and predicted {p.shape} differ in shape")
    if o.ndim < 2 or o.shape[-1] == 0 or o.shape[-2] == 0:
        raise ValueError(f"observed needs shape (..., H, n_obs) with H, n_obs >= 1, "
                         f"got {o.shape}")
    if norm not in NORMS:
        raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")
    if not np.all(np.isfinite(o)):
        raise ValueError("observed contains NaN or infinite values")
    if not np.all(np.isfinite(p)):
        raise ValueError("predicted contains NaN or infinite values (a diverged model?)")
    if floor is None:
        if not isinstance(rel_floor, Real) or not rel_floor >= 0:
            raise ValueError(f"rel_floor must be a number >= 0, got {rel_floor!r}")
        f = float(rel_floor) * np.abs(o).reshape(-1, o.shape[-1]).mean(axis=0)
    else:
        f = np.broadcast_to(np.asarray(floor, dtype=float), (o.shape[-1],))
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError(f"floor must be finite and >= 0, got {floor!r}")
    denom = np.maximum(np.abs(o), f)
    if np.any(denom == 0):
        raise ValueError("an observed value is 0 and its floor is 0: the relative error is "
                         "undefined (use rel_floor > 0 or floor)")
    e = np.abs(o - p) / denom
    if norm == "mean":
        step = e.mean(axis=-1)
    elif norm == "l2":
        step = np.sqrt((e ** 2).sum(axis=-1))
    else:
        step = e.max(axis=-1)
    d = 100.0 * step.mean(axis=-1)
    return float(d.mean()) if mean else d
