"""Decision latency of the random-shooting MPC on the LSTM-attention model (issue 5).

One decision = sample K sequences, form the clipped absolute actions, roll all of them
through the model from one shared window, score and pick (``ShootingMPC.plan``). Measured at
the paper's size, K = 8192, H = 5, W = 20, hidden 32, for three rollouts of
:meth:`controllers.neural.DynamicsModel.rollout`:

- ``incremental`` (the default): exact; the LSTM runs over the shared history once per window
  start (batch 1) and only the candidates' own steps are computed for all K — H(H+1)/2
  candidate LSTM steps per decision instead of H·W;
- ``full``: every whole window recomputed for every candidate at every horizon step (the
  reference; the speed-up is measured against it in the same run);
- ``stateful``: one LSTM step per horizon step, the state carried past the window start (H
  candidate steps; an approximation of the trained model, reported for comparison).

Achieved GFLOP/s counts the LSTM (gate matmuls + cell), attention and head FLOPs of each
rollout and is set against a plain ``torch.mm`` of two 2048² float32 matrices on the same
threads. The weights are random: the cost does not depend on them. Timings depend on what
else the machine runs; the script prints the load average.

Usage::

    python benchmarks/shooting_speed.py
    python benchmarks/shooting_speed.py --threads 1 --repeats 30
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse          # noqa: E402
import time              # noqa: E402

import numpy as np       # noqa: E402
import torch             # noqa: E402

from controllers.neural import DynamicsModel, ShootingMPC, WindowDataset  # noqa: E402
from plants.datacenter import DataCenterPlant  # noqa: E402

TARGET_MS = 25.0


def rollout_flops(method: str, K: int, H: int, W: int, n_in: int, nh: int, n_s: int) -> float:
    """FLOPs of one batched rollout (candidates' part; the batch-1 history runs excluded)."""
    lstm_step = 2 * 4 * nh * (n_in + nh) + 4 * nh + 10 * nh     # gate matmuls, bias, cell
    attend = 2 * nh + nh + 8 + 4 * nh                           # tanh·w, online softmax, Σ
    head = 2 * nh * n_s + 2 * nh
    if method == "full":
        steps = H * W
        attend_positions = H * W
    elif method == "incremental":
        steps = H * (H + 1) // 2
        attend_positions = steps
    else:
        steps = H
        attend_positions = H * (H + 1) // 2
    return float(K) * (steps * lstm_step + attend_positions * attend + H * head)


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=8192)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--window", type=int, default=20)
    parser.add_argument("--hidden", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--full-repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    spec = DataCenterPlant.plant_spec
    rng = np.random.default_rng(0)
    n_s, n_a = spec.n_obs + spec.n_act, spec.n_act
    torch.manual_seed(0)
    model = DynamicsModel(n_s, n_a, hidden=args.hidden, device="cpu")
    scale = np.array([5, 2, 2, 1e4, 2e3, 3, 3, 2, 2])
    mean = np.array([15, 23, 23, 1e5, 5e3, 18, 18, 6, 6])
    states = rng.normal(size=(400, n_s)) * scale + mean
    actions = states[1:, spec.n_obs:]
    model.normalizer = WindowDataset([(states, actions)], window=args.window).normalizer()
    W = args.window
    hist_s, hist_a, state = states[:W - 1], actions[:W - 1], states[W - 1]
    prev = actions[W - 2]
    load = os.getloadavg()
    print(f"shooting MPC decision latency: K={args.candidates} H={args.horizon} W={W} "
          f"hidden={args.hidden}, torch {torch.__version__}, {args.threads} thread(s), "
          f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    peak = matmul_gflops()
    print(f"plain torch.mm 2048x2048 float32: {peak:.1f} GFLOP/s")
    results = {}
    for method in ("incremental", "stateful", "full"):
        mpc = ShootingMPC(model, spec, horizon=args.horizon, candidates=args.candidates,
                          method=method, threads=None, seed=0)
        reps = args.full_repeats if method == "full" else args.repeats
        ms = median_ms(lambda: mpc.plan(hist_s, hist_a, state, prev), reps)
        flops = rollout_flops(method, args.candidates, args.horizon, W, n_s + n_a,
                              args.hidden, n_s)
        gflops = flops / (ms * 1e-3) / 1e9
        results[method] = ms
        print(f"  {method:<12s} median {ms:9.2f} ms/decision over {reps:3d} runs, "
              f"{flops / 1e9:6.3f} GFLOP, {gflops:6.1f} GFLOP/s "
              f"({100 * gflops / peak:5.1f} % of torch.mm)")
    print(f"speed-up of incremental over full-window recomputation: "
          f"{results['full'] / results['incremental']:.1f}x "
          f"(stateful approximation: {results['full'] / results['stateful']:.1f}x)")
    ok = results["incremental"] <= TARGET_MS
    print(f"{'PASS' if ok else 'FAIL'}: incremental median {results['incremental']:.2f} ms "
          f"vs target {TARGET_MS:.0f} ms")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
