"""Decision latency of the random-shooting MPC on the LSTM-attention model (issues 5 and 15).

One decision = sample K sequences, form the clipped absolute actions, roll all of them
through the model from one shared window, score and pick (``ShootingMPC.plan``). Measured at
the paper's size, K = 8192, H = 5, W = 20, hidden 32, for the rollouts of
:meth:`controllers.neural.DynamicsModel.rollout`:

- ``incremental`` (the default): exact; the LSTM runs over the shared history once per window
  start (one packed batch) and only the candidates' own steps are computed for all K —
  H(H+1)/2 candidate LSTM steps per decision instead of H·W. Two kernels: ``fused`` (the
  default on a CPU: numba, blocks of 128 candidates in cache, one pass per step,
  :mod:`controllers.neural.fused`) and ``torch`` (whole-tensor passes; any device);
- ``full``: every whole window recomputed for every candidate at every horizon step (the
  reference; the speed-up is measured against it in the same run);
- ``stateful``: one LSTM step per horizon step, the state carried past the window start (H
  candidate steps; an approximation of the trained model, reported for comparison).

Achieved GFLOP/s counts the LSTM (gate matmuls + cell), attention and head FLOPs of each
rollout and is set against a plain ``torch.mm`` of two 2048² float32 matrices on the same
threads. The weights are random: the cost does not depend on them. The rollout alone is then
timed for the two kernels on 2 threads and on 1, and for the previous incremental
implementation (kept below, :func:`legacy_rollout`), all interleaved in the same run, with
each one's largest deviation from the full-window reference. With a CUDA device the torch
kernel is also timed there. Timings depend on what else the machine runs (with 2 threads on
2 busy cores a single stalled thread can multiply a time); the script prints the load
average at the start and the end.

Usage::

    python benchmarks/shooting_speed.py
    python benchmarks/shooting_speed.py --threads 1 --repeats 30
    python benchmarks/shooting_speed.py --results     # also write results/shooting_speed.json
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse          # noqa: E402
import time              # noqa: E402

import sys               # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np       # noqa: E402
import torch             # noqa: E402

from controllers.neural import DynamicsModel, ShootingMPC, WindowDataset  # noqa: E402
from plants.datacenter import DataCenterPlant  # noqa: E402
from toolkit.threads import torch_threads  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from render_readme import cpu_ticks, steal_share, write_results  # noqa: E402

TARGET_MS = 12.0          # issue 15: the decision at the paper's size on 2 cores
TARGET_SHARE = 0.30       # ... at ≥ 30 % of torch.mm's GFLOP/s in the same run


def rollout_flops(method: str, K: int, H: int, W: int, n_in: int, nh: int, n_s: int) -> float:
    """FLOPs of one batched rollout (candidates' part; the batch-1 history runs excluded).

    ``incremental`` computes the input product ``w_ih·x`` once per horizon step (all windows
    share the step's input) and the recurrent product ``w_hh·h`` only from step 1 on (at step
    0 every window's state is still shared by the candidates).
    """
    x_mm, h_mm = 2 * 4 * nh * n_in, 2 * 4 * nh * nh
    cell = 4 * nh + 10 * nh                                     # bias, activations, c, h
    attend = 2 * nh + nh + 8 + 4 * nh                           # tanh·w, softmax, Σ e·h
    head = 2 * nh * n_s + 2 * nh
    if method == "full":
        steps, x_steps, h_steps, attend_positions = H * W, H * W, H * W, H * W
    elif method == "incremental":
        steps = H * (H + 1) // 2
        x_steps, h_steps, attend_positions = H, steps - H, steps
    else:
        steps, x_steps, h_steps = H, H, H - 1
        attend_positions = H * (H + 1) // 2
    return float(K) * (x_steps * x_mm + h_steps * h_mm + steps * cell
                       + attend_positions * attend + H * head)


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def matmul_gflops(repeats: int = 10, n: int = 2048) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    with torch.inference_mode():
        ms = median_ms(lambda: a @ b, repeats)
    return 2.0 * n ** 3 / (ms * 1e-3) / 1e9


# --------------------------------------------------------------------------------------------
# The previous exact incremental rollout (row-major (windows·K, 4nh) gates, online softmax with
# a running maximum, weights rebuilt every call), kept only to time it against the current one
# in the same run. ``legacy_rollout`` takes the arguments of ``DynamicsModel.rollout``.

def legacy_rollout(model, history_states, history_actions, state, actions, action_columns=None):
    """The previous ``DynamicsModel.rollout(method="incremental")`` (same numbers, slower)."""
    stats = model.normalizer.tensors(model.device)
    f32 = torch.float32
    hs = torch.as_tensor(history_states, dtype=f32)
    ha = torch.as_tensor(history_actions, dtype=f32)
    s0 = torch.as_tensor(state, dtype=f32)
    actions = torch.as_tensor(actions, dtype=f32)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            a_norm = (actions - stats["action_mean"]) / stats["action_std"]
            x_hist = torch.cat([(hs - stats["state_mean"]) / stats["state_std"],
                                (ha - stats["action_mean"]) / stats["action_std"]], dim=-1)
            return _legacy_rollout_incremental(model, x_hist, s0, actions, a_norm, stats,
                                               action_columns)
    finally:
        model.train(was_training)


def _legacy_gate_weights(self):
    """LSTM weights with the gates reordered (i, f, o, g): one sigmoid over 3·hidden."""
    nh = self.hidden
    order = torch.cat([torch.arange(0, 2 * nh), torch.arange(3 * nh, 4 * nh),
                       torch.arange(2 * nh, 3 * nh)]).to(self.device)
    w_ih = self.lstm.weight_ih_l0[order]
    w_hh = self.lstm.weight_hh_l0[order]
    bias = (self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0)[order]
    return w_ih.t().contiguous(), w_hh.t().contiguous(), bias

def _legacy_history_terms(self, x_hist, H, nw, w_ih, w_hh, bias, w_att):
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

def _legacy_rollout_incremental(self, x_hist, s0, actions, a_norm, stats, action_columns,
                         stateful=False):
    K, H, _ = actions.shape
    nh = self.hidden
    dev = x_hist.device
    w_ih, w_hh, bias = _legacy_gate_weights(self)
    w_att = self.attention.weight[0]
    # Window j starts at t-W+1+j. Its history part x_hist[j:] is shared by all
    # candidates: run the LSTM over it (batch 1) and keep its final (h, c) and its
    # attention terms (running max m, Σexp z, Σexp·h S). Stateful: one run from j = 0,
    # whose hidden states serve every window (an approximation of the trained model).
    nw = 1 if stateful else H
    h0, c0, m_hist, z_hist, S_hist = _legacy_history_terms(self, x_hist, H, nw, w_ih, w_hh, bias,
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=8192)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--window", type=int, default=20)
    parser.add_argument("--hidden", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--full-repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/shooting_speed.json")
    args = parser.parse_args(argv)
    with torch_threads(args.threads):      # restored after: main() may run inside a process
        return measure(args)


def _problem(args, device="cpu"):
    """A random model at the requested size and one decision's window."""
    spec = DataCenterPlant.plant_spec
    rng = np.random.default_rng(0)
    n_s, n_a = spec.n_obs + spec.n_act, spec.n_act
    torch.manual_seed(0)
    model = DynamicsModel(n_s, n_a, hidden=args.hidden, device=device)
    scale = np.array([5, 2, 2, 1e4, 2e3, 3, 3, 2, 2])
    mean = np.array([15, 23, 23, 1e5, 5e3, 18, 18, 6, 6])
    states = rng.normal(size=(400, n_s)) * scale + mean
    actions = states[1:, spec.n_obs:]
    model.normalizer = WindowDataset([(states, actions)], window=args.window).normalizer()
    W = args.window
    window = (states[:W - 1], actions[:W - 1], states[W - 1], actions[W - 2])
    return spec, model, window


def interleaved_ms(functions: dict, repeats: int) -> dict:
    """Median ms of each function, run in turns so that load hits all of them alike."""
    for fn in functions.values():
        fn()
    times = {name: [] for name in functions}
    for _ in range(repeats):
        for name, fn in functions.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: 1e3 * float(np.median(v)) for name, v in times.items()}


def measure(args) -> int:
    """The measurements of :func:`main` for its parsed ``args``."""
    spec, model, (hist_s, hist_a, state, prev) = _problem(args)
    n_s, n_a, W = model.n_state, model.n_action, args.window
    load = os.getloadavg()
    print(f"shooting MPC decision latency: K={args.candidates} H={args.horizon} W={W} "
          f"hidden={args.hidden}, torch {torch.__version__}, {args.threads} thread(s), "
          f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    ticks = cpu_ticks()
    peak = matmul_gflops()
    print(f"plain torch.mm 2048x2048 float32: {peak:.1f} GFLOP/s")
    t0 = time.perf_counter()
    ShootingMPC(model, spec, horizon=args.horizon, candidates=args.candidates, threads=None,
                seed=0, kernel="fused").plan(hist_s, hist_a, state, prev)
    print(f"first fused decision (numba compiles, or loads its on-disk cache): "
          f"{time.perf_counter() - t0:.1f} s")
    decisions = {}
    rows = []
    for label, method, kernel in (("incremental, fused", "incremental", "fused"),
                                  ("incremental, torch kernel", "incremental", "torch"),
                                  ("stateful", "stateful", "torch"),
                                  ("full", "full", "torch")):
        mpc = ShootingMPC(model, spec, horizon=args.horizon, candidates=args.candidates,
                          method=method, kernel=kernel if method == "incremental" else "auto",
                          threads=None, seed=0)
        reps = args.full_repeats if method == "full" else args.repeats
        ms = median_ms(lambda: mpc.plan(hist_s, hist_a, state, prev), reps)
        flops = rollout_flops(method, args.candidates, args.horizon, W, n_s + n_a,
                              args.hidden, n_s)
        gflops = flops / (ms * 1e-3) / 1e9
        decisions[label] = (ms, gflops)
        rows.append([f"decision, {label}", ms, gflops, 100 * gflops / peak])
        print(f"  {label:<26s} median {ms:9.2f} ms/decision over {reps:3d} runs, "
              f"{flops / 1e9:6.3f} GFLOP, {gflops:6.1f} GFLOP/s "
              f"({100 * gflops / peak:5.1f} % of torch.mm)")
    fused_ms = decisions["incremental, fused"][0]
    print(f"speed-up of the fused incremental decision over the torch kernel: "
          f"{decisions['incremental, torch kernel'][0] / fused_ms:.2f}x; over full-window "
          f"recomputation: {decisions['full'][0] / fused_ms:.1f}x")

    # the rollout alone: kernels, thread counts and the previous implementation, interleaved
    mpc = ShootingMPC(model, spec, horizon=args.horizon, candidates=args.candidates,
                      threads=None, seed=1)
    cand = mpc.absolute_actions(mpc.sample(), prev)
    cols = mpc.action_columns

    def run(kernel, threads=args.threads):
        def fn():
            with torch_threads(threads):
                return model.rollout(hist_s, hist_a, state, cand, kernel=kernel,
                                     action_columns=cols)
        return fn

    rollouts = {"fused": run("fused"), "fused, 1 thread": run("fused", 1),
                "torch kernel": run("torch"), "torch kernel, 1 thread": run("torch", 1),
                "previous implementation": lambda: legacy_rollout(model, hist_s, hist_a, state,
                                                                  cand, cols)}
    reference = model.rollout(hist_s, hist_a, state, cand, method="full", action_columns=cols)
    scale = torch.as_tensor(model.normalizer.delta_std, dtype=torch.float32)
    deviation = {name: float(torch.max(torch.abs(fn() - reference) / scale))
                 for name, fn in rollouts.items()}
    med = interleaved_ms(rollouts, args.repeats)
    print(f"rollout alone (incremental, interleaved, {args.repeats} runs each; deviation from "
          f"the full-window reference in state-change standard deviations):")
    for name, ms in med.items():
        ratio = ms / med["fused"]
        print(f"  {name:<26s} {ms:8.2f} ms  ({ratio:5.2f}x the fused kernel's time)  "
              f"max deviation {deviation[name]:.1e}")
        rows.append([f"rollout alone, {name}", ms, "", "",])
        rows[-1][2] = f"{ratio:.2f}x the fused kernel's time, deviation {deviation[name]:.1e}"
    print(f"  two threads against one: fused {med['fused, 1 thread'] / med['fused']:.2f}x, "
          f"torch kernel {med['torch kernel, 1 thread'] / med['torch kernel']:.2f}x")
    cuda = None
    if torch.cuda.is_available():
        _, gpu_model, _ = _problem(args, device="cuda")
        gpu = ShootingMPC(gpu_model, spec, horizon=args.horizon, candidates=args.candidates,
                          threads=None, seed=0)
        cuda = median_ms(lambda: (gpu.plan(hist_s, hist_a, state, prev),
                                  torch.cuda.synchronize()), args.repeats)
        print(f"  on {torch.cuda.get_device_name()}: decision (torch kernel) {cuda:.2f} ms")
        rows.append([f"decision on {torch.cuda.get_device_name()}, torch kernel", cuda, "", ""])
    else:
        print("  no CUDA device here: the GPU figure is not measured")
    load = os.getloadavg()
    stolen = steal_share(ticks, cpu_ticks())
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; CPU time "
          f"stolen by the hypervisor during the run: {100 * stolen:.1f} %")
    share = decisions["incremental, fused"][1] / peak
    ok = fused_ms <= TARGET_MS and share >= TARGET_SHARE
    print(f"{'PASS' if ok else 'FAIL'}: fused incremental decision {fused_ms:.2f} ms (target "
          f"≤ {TARGET_MS:.0f} ms) at {100 * share:.0f} % of torch.mm (target ≥ "
          f"{100 * TARGET_SHARE:.0f} %)")
    if args.results:
        write_results(
            "shooting_speed", order=72, section="Speed", title="Random-shooting decision",
            command="python benchmarks/shooting_speed.py --results"
            + (f" --repeats {args.repeats}" if args.repeats != 20 else ""),
            columns=["what", "median ms", "GFLOP/s or ratio", "% of torch.mm"],
            rows=rows, formats={"median ms": ".2f", "GFLOP/s or ratio": ".1f",
                                "% of torch.mm": ".1f"},
            description=(f"K = {args.candidates}, H = {args.horizon}, W = {W}, hidden "
                         f"{args.hidden}, {args.threads} threads; a plain `torch.mm` ran at "
                         f"{peak:.0f} GFLOP/s in the same run. Ratios are of medians "
                         "interleaved in the same run; deviations are from the full-window "
                         "reference, in state-change standard deviations."),
            notes=(f"Target (issue 15): ≤ {TARGET_MS:.0f} ms at ≥ {100 * TARGET_SHARE:.0f} % "
                   f"of `torch.mm`: {'met' if ok else 'not met'}. "
                   + ("" if cuda is not None else "No CUDA device on the measuring machine. ")
                   + f"Load average at the end {load[0]:.2f}; {100 * stolen:.1f} % of the "
                   "CPU time was stolen by the hypervisor."))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
