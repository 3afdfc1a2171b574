"""The candidates' part of the incremental rollout in one fused pass per block (numba).

:meth:`DynamicsModel._rollout_fast` computes the candidates' LSTM steps, attention and head
as whole-tensor passes: each of its dozen elementwise operations reads and writes tensors of
(4·hidden, windows, K) floats, 20 MB at the paper's size, so the planner waits on memory, not
on arithmetic. Here the K candidates are cut into blocks of :data:`BLOCK` (128) that stay in
the core's cache; for each block, at each horizon step and each open window, the gate matmul
is one small BLAS call (``np.dot``: numba calls scipy's single-threaded sgemm) and gates,
activations, cell update, attention score, online softmax and head are one loop over the
block's candidates, which the compiler vectorises.

Activations are a rational approximation of tanh (:func:`_tanh`, sigmoid as
``(1 + tanh(x/2))/2``), fitted for this module on [0, 9] (beyond 9, tanh is 1 in float32):
its largest error is 3.4e-7 in float32, against 6e-8 for ``np.tanh``. Over the horizon the
states agree with the torch rollout to about 1e-6 of a state-change standard deviation
(tested to 1e-5). Non-finite values propagate (a NaN weight gives NaN predictions, as the
torch rollout does), so the planner's non-finite guard still holds.

Blocks run on a small pool of Python threads (the kernel releases the GIL), one per torch
thread the caller allows: no numba threading layer, so nothing here competes with torch's
OpenMP pool or breaks in a forked child. The first call compiles (about 5 s; cached on disk
after).
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

__all__ = ["BLOCK", "rollout_candidates"]

#: Candidates per block: gates (128 × BLOCK floats) and states stay in L1/L2, and the gate
#: sgemm (128 × 32 @ 32 × BLOCK) runs near its single-core peak (measured: 110 GFLOP/s at
#: 128 against 82 at 256).
BLOCK = 128

# Compiler flags: fast reassociation, contraction and reciprocals, but no "no NaN / no inf"
# assumptions: a non-finite prediction must reach the planner's guard.
_FLAGS = {"contract", "arcp", "nsz", "afn", "reassoc"}
_JIT = dict(fastmath=_FLAGS, error_model="numpy", cache=True)

_F = np.float32
# tanh(x) ≈ x·P(x²)/Q(x²) on |x| ≤ 9: weighted least squares (Lawson iterations towards the
# minimax error) over 10⁵ points, largest error 5.3e-8 in float64 and 3.4e-7 evaluated in
# float32. Beyond |x| = 9 tanh rounds to ±1 in float32.
_P = tuple(_F(v) for v in (0.999999736609451, 0.12910714648785507, 0.002912028154485064,
                           9.195400518484183e-06, -1.2592229049378235e-08,
                           1.7841061196072115e-11))
_Q = tuple(_F(v) for v in (0.4624394770177475, 0.023726306555495607, 0.00022694571051832304))
_P0, _P1, _P2, _P3, _P4, _P5 = _P
_Q1, _Q2, _Q3 = _Q
_CLAMP = _F(9.0)
_ONE, _HALF = _F(1.0), _F(0.5)


@numba.njit(inline="always", **_JIT)
def _tanh(x):
    # the comparisons are false for NaN, which therefore passes through
    x = _CLAMP if x > _CLAMP else x
    x = -_CLAMP if x < -_CLAMP else x
    u = x * x
    p = ((((_P5 * u + _P4) * u + _P3) * u + _P2) * u + _P1) * u + _P0
    q = ((_Q3 * u + _Q2) * u + _Q1) * u + _ONE
    return x * p / q


@numba.njit(inline="always", **_JIT)
def _sigmoid(x):
    return _HALF + _HALF * _tanh(_HALF * x)


@numba.njit(nogil=True, **_JIT)
def _run_blocks(first, last, s0, a_raw, a_norm, in_mean, in_scale, w_x1, w_hh, hh0, c0,
                z0, S0, m0, fixed_shift, w_att, w_ctx, w_last, use_last, b_head, delta_std,
                delta_mean, act_lo, act_hi, out):
    """Blocks ``first … last - 1`` of the candidates; writes ``out`` (K, H, n_s).

    ``a_raw``/``a_norm`` are (H, n_a, K) feature-major; ``hh0``/``c0`` (4nh, H)/(nh, H) the
    windows' shared step-0 recurrent product and cell; ``z0``, ``S0``, ``m0`` their history
    attention terms; ``w_x1 = [w_ih | b]``, gates ordered (i, f, o, g).
    """
    H, n_a, K = a_raw.shape
    n_s = s0.shape[0]
    G, nh = w_hh.shape
    n_x = n_s + n_a
    for blk in range(first, last):
        k0 = blk * BLOCK
        nb = min(BLOCK, K - k0)
        s = np.empty((n_s, nb), np.float32)
        x1 = np.empty((n_x + 1, nb), np.float32)
        xp = np.empty((G, nb), np.float32)
        gh = np.empty((G, nb), np.float32)
        h = np.empty((H, nh, nb), np.float32)
        c = np.empty((H, nh, nb), np.float32)
        S = np.empty((H, nh, nb), np.float32)
        z = np.empty((H, nb), np.float32)
        m = np.empty((H, nb), np.float32)
        score = np.empty(nb, np.float32)
        weight = np.empty(nb, np.float32)      # exp(score − shift) of the new position
        rescale = np.empty(nb, np.float32)     # exp(old shift − new shift) of the old sums
        th_new = np.empty((nh, nb), np.float32)
        ctx = np.empty((nh, nb), np.float32)
        delta = np.empty((n_s, nb), np.float32)
        d_ctx = np.empty((n_s, nb), np.float32)
        for q in range(n_s):
            s[q, :] = s0[q]
        x1[n_x, :] = _ONE
        for i in range(H):
            # this step's input, the same for every open window: its gate product once
            for q in range(n_s):
                for b in range(nb):
                    x1[q, b] = (s[q, b] - in_mean[q]) * in_scale[q]
            for q in range(n_a):
                for b in range(nb):
                    x1[n_s + q, b] = a_norm[i, q, k0 + b]
            np.dot(w_x1, x1, xp)
            for w in range(i, H):
                hw, cw, Sw = h[w], c[w], S[w]
                if i == 0:     # every candidate starts from the window's shared history
                    for r in range(G):
                        gh[r, :] = hh0[r, w]
                    for u in range(nh):
                        cw[u, :] = c0[u, w]
                        Sw[u, :] = S0[u, w]
                    z[w, :] = z0[w]
                    m[w, :] = m0[w]
                else:
                    np.dot(w_hh, hw, gh)
                score[:] = 0.0
                for u in range(nh):
                    wa = w_att[u]
                    for b in range(nb):
                        gi = _sigmoid(gh[u, b] + xp[u, b])
                        gf = _sigmoid(gh[nh + u, b] + xp[nh + u, b])
                        go = _sigmoid(gh[2 * nh + u, b] + xp[2 * nh + u, b])
                        gg = _tanh(gh[3 * nh + u, b] + xp[3 * nh + u, b])
                        cn = gf * cw[u, b] + gi * gg
                        cw[u, b] = cn
                        hn = go * _tanh(cn)
                        hw[u, b] = hn
                        t = _tanh(hn)
                        th_new[u, b] = t
                        score[b] += wa * t
                if w == i and use_last:
                    for u in range(nh):     # window i's newest state feeds the head
                        ctx[u, :] = th_new[u, :]
                # online softmax over the window's positions: the new one joins the sums
                for b in range(nb):
                    if fixed_shift:          # |score| ≤ ‖w_att‖₁ ≤ 40: no shift needed
                        weight[b] = np.exp(score[b])
                        rescale[b] = _ONE
                    else:
                        mn = max(m[w, b], score[b])
                        rescale[b] = np.exp(m[w, b] - mn)
                        weight[b] = np.exp(score[b] - mn)
                        m[w, b] = mn
                    z[w, b] = z[w, b] * rescale[b] + weight[b]
                for u in range(nh):
                    for b in range(nb):
                        Sw[u, b] = Sw[u, b] * rescale[b] + weight[b] * hw[u, b]
            # window i is complete: its prediction is the next step's state
            if use_last:
                np.dot(w_last, ctx, delta)
            else:
                delta[:, :] = 0.0
            for u in range(nh):
                for b in range(nb):
                    ctx[u, b] = _tanh(S[i, u, b] / z[i, b])
            np.dot(w_ctx, ctx, d_ctx)
            for q in range(n_s):
                for b in range(nb):
                    # s' = (s + Δ·σ_Δ) + μ_Δ, the torch rollout's order
                    d = (d_ctx[q, b] + b_head[q]) + delta[q, b]
                    s[q, b] = (s[q, b] + d * delta_std[q]) + delta_mean[q]
            for q in range(act_lo, act_hi):
                for b in range(nb):
                    s[q, b] = a_raw[i, q - act_lo, k0 + b]
            for b in range(nb):
                for q in range(n_s):
                    out[k0 + b, i, q] = s[q, b]


_POOL: dict = {}
_POOL_LOCK = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """A pool of ``threads`` workers, made again in a forked child (threads do not fork)."""
    key = (os.getpid(), threads)
    with _POOL_LOCK:
        if key not in _POOL:
            _POOL[key] = ThreadPoolExecutor(threads, thread_name_prefix="fused-rollout")
        return _POOL[key]


def rollout_candidates(arrays: dict, threads: int = 1) -> np.ndarray:
    """Run the candidates' steps of the incremental rollout, fused per block.

    Parameters
    ----------
    arrays : dict
        float32 C-contiguous arrays prepared by ``DynamicsModel._rollout_fused``:
        ``s0`` (n_s,), ``a_raw`` and ``a_norm`` (H, n_a, K), ``in_mean``/``in_scale``
        (n_s,), ``w_x1`` (4nh, n_s + n_a + 1), ``w_hh`` (4nh, nh), ``hh0`` (4nh, H), ``c0``
        (nh, H), ``z0`` (H,), ``S0`` (nh, H), ``m0`` (H,), ``w_att`` (nh,), ``w_ctx`` and
        ``w_last`` (n_s, nh), ``b_head``, ``delta_std``, ``delta_mean`` (n_s,); and
        ``fixed_shift``, ``use_last`` (bool), ``act_lo``, ``act_hi`` (int: the state columns
        that take the applied action; equal when none).
    threads : int
        Worker threads; blocks are split evenly between them.

    Returns
    -------
    numpy.ndarray, shape (K, H, n_s), float32
        Predicted states in plant units.
    """
    H, _, K = arrays["a_raw"].shape
    out = np.empty((K, H, arrays["s0"].shape[0]), np.float32)
    blocks = -(-K // BLOCK)
    args = [arrays[k] for k in ("s0", "a_raw", "a_norm", "in_mean", "in_scale", "w_x1", "w_hh",
                                "hh0", "c0", "z0", "S0", "m0", "fixed_shift", "w_att", "w_ctx",
                                "w_last", "use_last", "b_head", "delta_std", "delta_mean",
                                "act_lo", "act_hi")]
    threads = max(1, min(int(threads), blocks))
    if threads == 1:
        _run_blocks(0, blocks, *args, out)
        return out
    bounds = np.linspace(0, blocks, threads + 1).round().astype(int)
    jobs = [_pool(threads).submit(_run_blocks, int(lo), int(hi), *args, out)
            for lo, hi in zip(bounds[:-1], bounds[1:])]
    for job in jobs:
        job.result()
    return out
