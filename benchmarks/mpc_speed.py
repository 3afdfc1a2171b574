"""Per-step solve time of the linear MPC (warm versus cold start) and of the nonlinear oracle.

Measured on the data center (SF, from 1 January) in closed loop, horizon 24 steps:

- **warm**: what ``linear-mpc`` does every step, :func:`controllers.mpc.qp.solve` with
  warm start on the QP built once at reset (new parameter values only);
- **cvxpy's problem.solve, warm**: the same run again with the controller solving through
  ``problem.solve(solver=cp.OSQP, warm_start=True)``, what it did before :func:`qp.solve`
  skipped the steps of ``problem.solve`` it does not need: the baseline, same process;
- **cvxpy's chain, warm**: the same run again with :class:`controllers.mpc.qp.DirectOSQP`
  turned off, so every warm solve maps its parameters through cvxpy's solving chain
  (``get_problem_data``, ``solve_via_data``, ``invert``): the previous :func:`qp.solve`;
- **cold**: right after, the *same* QP through ``problem.solve`` with ``warm_start=False``:
  a fresh OSQP solver (new factorisation, no initial iterate). All see the same parameter
  values, so the comparison is per QP. The controller's own solver is separate from cvxpy's,
  so these extra solves do not warm-start it.
- **rebuilt**: every 16th step, a new cvxpy problem is built and solved once: what a
  controller that did not keep its problem would pay (canonicalisation included).
- ``act``: the controller's whole decision as :func:`toolkit.rollout` times it (estimator,
  relinearisation, parameter update and the warm solve; the extra cold and rebuilt solves
  of this benchmark are taken out).
- the nonlinear oracle (``controllers.mpc.nonlinear.NonlinearMPCController``, "nonlinear-mpc")
  when it exists: its ``act`` time over a shorter run.

"solve" is the wall time of ``problem.solve`` (cvxpy's parameter mapping, OSQP, unpacking);
"osqp" the solver's own time. Target: linear MPC warm median ≤ 5 ms on the 2-core machine.
Timings depend on what else the machine runs; the script prints the load average.

Usage::

    python benchmarks/mpc_speed.py                    # 2 days, horizon 24
    python benchmarks/mpc_speed.py --days 7 --operating-point nominal
"""
from __future__ import annotations

import os

# Small matrices: one BLAS thread, set before numpy is imported.
os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse              # noqa: E402
import importlib             # noqa: E402
import multiprocessing as mp  # noqa: E402
import sys                   # noqa: E402
import time                  # noqa: E402
import warnings              # noqa: E402
from pathlib import Path     # noqa: E402

import cvxpy as cp           # noqa: E402
import numpy as np           # noqa: E402

import toolkit               # noqa: E402
from controllers.mpc.linear import LinearMPCController  # noqa: E402
from controllers.mpc.models import LinearizationSource  # noqa: E402
from controllers.mpc.qp import DEFAULT_SOLVER_OPTIONS  # noqa: E402

TARGET_MS = 5.0


class _TimedMPC(LinearMPCController):
    """linear-mpc that also times a cold solve and, now and then, a rebuilt problem."""

    rebuild_every = 16

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        self.times = {"warm": [], "warm_osqp": [], "warm_iter": [], "cvxpy": [],
                      "cvxpy_osqp": [], "cvxpy_iter": [], "cold": [], "cold_osqp": [],
                      "cold_iter": [], "rebuilt": [], "extra": []}

    def _solve(self):
        options = dict(DEFAULT_SOLVER_OPTIONS, **(self.solver_options or {}))
        prob = self.mpc.problem
        t0 = time.perf_counter()
        status = super()._solve()
        self.times["warm"].append(time.perf_counter() - t0)
        solution = self.mpc.solution
        self.times["warm_osqp"].append(solution.solve_s)
        self.times["warm_iter"].append(solution.iterations or 0)
        kept = [(v, None if v.value is None else v.value.copy()) for v in self.mpc.variables]
        t0 = time.perf_counter()
        prob.solve(solver=cp.OSQP, warm_start=False, **options)
        self.times["cold"].append(time.perf_counter() - t0)
        self._record("cold", prob)
        extra = self.times["cold"][-1]
        if self._k % self.rebuild_every == 1:
            saved = self.mpc
            t0 = time.perf_counter()
            fresh = self._build()
            for key, param in fresh.params.items():
                param.value = saved.params[key].value
            fresh.problem.solve(solver=cp.OSQP, warm_start=False, **options)
            self.times["rebuilt"].append(time.perf_counter() - t0)
            extra += self.times["rebuilt"][-1]
            self.mpc = saved
        self.times["extra"].append(extra)      # not part of the controller's own decision
        # Restore the warm solution as the controller's answer.
        for variable, value in kept:
            variable.save_value(value)
        return status

    def _record(self, kind, prob):
        stats = prob.solver_stats
        self.times[f"{kind}_osqp"].append(stats.solve_time or float("nan"))
        self.times[f"{kind}_iter"].append(stats.num_iters or 0)


def _busy(stop) -> None:
    while not stop.is_set():
        pass


def _ms(values):
    v = np.asarray(values, float) * 1e3
    return float(np.median(v)), float(np.percentile(v, 95))


def _solve_through_problem(mpc, *, warm_start=True, solver_options=None):
    """The baseline: the whole of cvxpy's ``problem.solve``, as before ``qp.solve``."""
    from controllers.mpc.qp import QPSolution
    options = dict(DEFAULT_SOLVER_OPTIONS, **(solver_options or {}))
    try:
        mpc.problem.solve(solver=cp.OSQP, warm_start=bool(warm_start), **options)
    except cp.error.SolverError as exc:
        mpc.solution = QPSolution(f"solver_error: {exc}")
        return mpc.solution.status
    stats = mpc.problem.solver_stats
    mpc.solution = QPSolution(str(mpc.problem.status), float(mpc.problem.value or np.nan),
                              stats.solve_time or float("nan"), stats.num_iters)
    return mpc.solution.status


def baseline_warm(days: float, horizon: int, through: str = "problem.solve") -> float:
    """Median warm solve, ms, with the controller solving through ``problem.solve``, or
    through cvxpy's chain without :class:`~controllers.mpc.qp.DirectOSQP` (``"chain"``)."""
    module = importlib.import_module("controllers.mpc.linear")
    qp = importlib.import_module("controllers.mpc.qp")
    saved, saved_build = module.solve, qp.DirectOSQP.build
    if through == "problem.solve":
        module.solve = _solve_through_problem
    else:
        qp.DirectOSQP.build = classmethod(lambda cls, mpc: None)
    try:
        ctrl = LinearMPCController(horizon=horizon)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=days))
    finally:
        module.solve, qp.DirectOSQP.build = saved, saved_build
    return float(np.median([e["solve_ms"] for e in ctrl.log if e["status"] != "warmup"]))


def linear(days: float, horizon: int, operating_point):
    opts = {"horizon": horizon}
    if operating_point is not None:
        opts["model_source"] = LinearizationSource(
            operating_point=None if operating_point == "nominal" else operating_point)
    ctrl = _TimedMPC(**opts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=days))
    t = ctrl.times
    act = result.trajectory["decision_ms"].to_numpy() / 1e3 - np.asarray(t["extra"])
    rows = [("linear warm (solve)", *_ms(t["warm"]), np.median(t["warm_iter"])),
            ("linear warm (osqp)", *_ms(t["warm_osqp"]), np.median(t["warm_iter"])),
            ("linear cold (solve)", *_ms(t["cold"]), np.median(t["cold_iter"])),
            ("linear cold (osqp)", *_ms(t["cold_osqp"]), np.median(t["cold_iter"])),
            ("linear rebuilt problem", *_ms(t["rebuilt"]), float("nan")),
            ("linear act (whole decision)", *_ms(act), float("nan"))]
    return rows, len(t["warm"]), ctrl


def nonlinear(days: float):
    try:
        module = importlib.import_module("controllers.mpc.nonlinear")
        cls = getattr(module, "NonlinearMPCController")
    except (ImportError, AttributeError) as exc:
        return None, f"nonlinear oracle: controllers/mpc/nonlinear.py with " \
                     f"NonlinearMPCController is missing ({type(exc).__name__}: {exc})"
    ctrl = cls()
    result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=days))
    ms = result.trajectory["decision_ms"].to_numpy()
    return ("nonlinear oracle act", float(np.median(ms)), float(np.percentile(ms, 95)),
            float("nan")), f"nonlinear oracle: {len(ms)} steps ({days:g} days)"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=float, default=2.0, help="linear MPC run, days")
    parser.add_argument("--horizon", type=int, default=24, help="steps (default 24)")
    parser.add_argument("--operating-point", choices=("current", "nominal"), default=None,
                        help="linearisation point (default: the controller's default)")
    parser.add_argument("--nonlinear-days", type=float, default=0.5,
                        help="nonlinear oracle run, days (default 0.5)")
    parser.add_argument("--busy", type=int, default=0,
                        help="busy-loop processes beside the linear MPC's run (default 0)")
    parser.add_argument("--results", action="store_true",
                        help="write benchmarks/results/mpc_speed.json")
    args = parser.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.2f} (2-core machine: ~0 means idle)")
    stop = mp.Event()
    busy = [mp.Process(target=_busy, args=(stop,), daemon=True) for _ in range(args.busy)]
    for p in busy:
        p.start()
    try:
        rows, n, ctrl = linear(args.days, args.horizon, args.operating_point)
        base = baseline_warm(args.days, args.horizon)
        chain = baseline_warm(args.days, args.horizon, through="chain")
        load = os.getloadavg()[0]
    finally:
        stop.set()
        for p in busy:
            p.join(5)
    if args.busy:
        print(f"with {args.busy} busy loop(s) beside it")
    print(f"linear-mpc on datacenter SF, {args.days:g} days = {n} steps, horizon "
          f"{args.horizon}, operating_point={ctrl.source_options.operating_point!r}, "
          f"cvxpy {cp.__version__}, OSQP settings {DEFAULT_SOLVER_OPTIONS}")
    extra, note = nonlinear(args.nonlinear_days)
    if extra is not None:
        rows.append(extra)
    print(f"{'':30s} {'median ms':>10s} {'p95 ms':>10s} {'iters':>7s}")
    for name, med, p95, it in rows:
        its = "" if np.isnan(it) else f"{it:7.0f}"
        print(f"{name:30s} {med:10.2f} {p95:10.2f} {its:>7s}")
    print(note)
    warm = rows[0][1]
    print(f"baseline, the controller through cvxpy's problem.solve: warm median {base:.2f} ms; "
          f"ratio baseline / qp.solve {base / warm:.2f} (same process)")
    print(f"baseline, through cvxpy's chain without DirectOSQP: warm median {chain:.2f} ms; "
          f"ratio {chain / warm:.2f} (same process)")
    verdict = "PASS" if warm <= TARGET_MS else "FAIL"
    print(f"target: linear MPC warm median <= {TARGET_MS:g} ms: {verdict} ({warm:.2f} ms)")
    print(f"load average during the runs: {load:.2f}, after: {os.getloadavg()[0]:.2f}")
    if args.results:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from render_readme import write_results
        table = [[name, med, p95, "" if np.isnan(it) else it] for name, med, p95, it in rows]
        table += [["linear warm through cvxpy's chain (previous qp.solve)", chain, "", ""],
                  ["linear warm through cvxpy's problem.solve", base, "", ""]]
        write_results(
            "mpc_speed", order=74, section="Speed", title="Model predictive control",
            command="python benchmarks/mpc_speed.py --results"
            + (f" --busy {args.busy}" if args.busy else ""),
            columns=["what", "median ms", "p95 ms", "OSQP iterations"], rows=table,
            formats={"median ms": ".2f", "p95 ms": ".2f", "OSQP iterations": ".0f"},
            description=(f"`linear-mpc` on the embedded data center (SF), {args.days:g} days "
                         f"= {n} steps, horizon {args.horizon}; the baselines ran in the same "
                         f"process. {args.busy} busy-loop process(es) beside it; load average "
                         f"{load:.2f} during the runs."),
            notes=(f"Warm solves go straight to OSQP (`controllers.mpc.qp.DirectOSQP`): "
                   f"{chain / warm:.2f}× faster than through cvxpy's chain and "
                   f"{base / warm:.2f}× faster than `problem.solve`, with the same actions "
                   f"to the bit (`tests/test_linear_mpc.py`). Target ≤ {TARGET_MS:g} ms: "
                   f"{'met' if warm <= TARGET_MS else 'not met'}."))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
