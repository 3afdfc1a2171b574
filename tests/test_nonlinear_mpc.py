"""The nonlinear MPC oracle (issue 4, item 5): protocol, optimality against the others,
exact state copy, and its bad-input handling."""
import copy
import dataclasses
import pickle

import numpy as np
import pandas as pd
import pytest

import controllers
import plants
import toolkit
from controllers.base import Controller
from controllers.mpc.nonlinear import (ACCEPTED_STATUSES, NonlinearMPCController,
                                       radau_coefficients)

DC_SCENARIO = toolkit.Scenario(city="SF", days=2)


def _oracle_entry(**options):
    """The registry name once ``controllers/__init__.py`` lists it, else an object."""
    if "nonlinear-mpc" in controllers.names():
        return ("nonlinear-mpc", options) if options else "nonlinear-mpc"
    return NonlinearMPCController(**options)


def _drive(env, ctrl, steps, spec=None, seed=0):
    """Run ``ctrl`` by hand on ``env`` (so tests can read the true state); returns actions."""
    obs, info = env.reset(seed=seed)
    spec = spec or env.plant_spec
    ctrl.reset(spec, env.model(), seed)
    return [(step.requested, step.info["previous_action"])
            for step in toolkit.steps(env, ctrl, obs, info, steps)]


def _assert_safe(spec, actions):
    for a, prev in actions:
        assert a.shape == (spec.n_act,) and np.all(np.isfinite(a))
        assert np.all(a >= spec.low - 1e-12) and np.all(a <= spec.high + 1e-12)
        assert np.all(np.abs(a - prev) <= spec.max_change + 1e-9)


# ------------------------------------------------------------------------------ basics


def test_radau_coefficients_integrate_and_differentiate_polynomials():
    tau, C, D, B = radau_coefficients(3)
    assert tau[0] == 0 and tau[-1] == pytest.approx(1.0)
    # Radau quadrature with 3 points is exact up to degree 4.
    for n in range(5):
        assert B @ tau[1:] ** n == pytest.approx(1.0 / (n + 1))
    # The derivative matrix differentiates the interpolant of t^3 exactly.
    assert (tau ** 3) @ C == pytest.approx(3 * tau[1:] ** 2)
    assert D @ tau ** 2 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="degree"):
        radau_coefficients(0)


def test_options_are_checked():
    with pytest.raises(TypeError, match="unknown option"):
        NonlinearMPCController(horizn=3)
    for bad in ({"horizon": 0}, {"horizon": 2.5}, {"scheme": "euler"}, {"substeps": 0},
                {"comfort_weight": -1.0}, {"comfort_margin": float("nan")},
                {"state_source": "oracle"}, {"max_iter": -1}, {"tol": 0.0},
                {"estimator_options": {"speedup": 2}}):
        with pytest.raises(ValueError):
            NonlinearMPCController(**bad)
    ctrl = NonlinearMPCController(horizon=5)
    assert ctrl.forecast_steps == 5 and ctrl.is_oracle and ctrl.needs_model
    assert isinstance(ctrl, Controller)
    if "nonlinear-mpc" in controllers.names():
        assert isinstance(controllers.make("nonlinear-mpc"), NonlinearMPCController)


def test_needs_a_model():
    env = plants.make("datacenter", days=0.1)
    with pytest.raises(ValueError, match="needs a plant model"):
        NonlinearMPCController().reset(env.plant_spec, None, 0)


# --------------------------------------------------------------------- the data center


def test_datacenter_protocol_and_exact_state_copy():
    """Bounds and rate limits hold, and the model-propagated state is the plant's own."""
    env = plants.make("datacenter", days=0.25, city="SF")
    ctrl = NonlinearMPCController()
    actions = _drive(env, ctrl, 8)
    spec = env.plant_spec
    _assert_safe(spec, actions)
    assert ctrl.horizon_ == 24 and ctrl.forecast_steps == 24
    assert ctrl.scheme_ == "rk4" and ctrl.substeps_ >= 1
    assert ctrl.fallbacks == 0 and set(ctrl.log["status"]) <= set(ACCEPTED_STATUSES)
    assert ctrl.plan.shape == (24, spec.n_act)
    assert ctrl.predicted_states.shape == (25, 4)
    # Measured minus predicted interval averages: the exact model leaves nothing to correct.
    err = np.asarray(ctrl.log["prediction_error"][1:])
    assert np.all(err < 1e-5), err
    # The state each problem started from is the plant's true state at that step.
    env2 = plants.make("datacenter", days=0.25, city="SF")
    obs, info = env2.reset(seed=0)
    for k, (a, _) in enumerate(actions):
        np.testing.assert_allclose(ctrl.log["x_hat"][k], env2.state, atol=1e-5)
        obs, *_ = env2.step(a)
    # Copies for other processes (compare deep-copies controller objects) work after reset.
    pickle.dumps(ctrl)
    copy.deepcopy(ctrl)


def test_datacenter_oracle_bounds_pid_and_lqr():
    """Two days in SF: the oracle is the upper bound on comfort and on energy."""
    res = toolkit.compare("datacenter", {"pid": "pid", "lqr": "lqr",
                                         "nonlinear-mpc": _oracle_entry()},
                          DC_SCENARIO, progress=False)
    table = res.table.set_index("controller")
    oracle = table.loc["nonlinear-mpc"]
    for other in ("pid", "lqr"):
        assert oracle["tvr"] <= table.loc[other, "tvr"] + 1e-12
        assert oracle["comfort_violation_kh"] <= table.loc[other, "comfort_violation_kh"] + 1e-6
        assert oracle["energy_kwh"] <= table.loc[other, "energy_kwh"]
        assert table.loc[other, "regret_vs_oracle"] >= 0
    assert oracle["clipped_steps"] == 0          # the oracle respects the limits itself
    assert bool(oracle["is_oracle"]) and oracle["regret_vs_oracle"] == 0


# ------------------------------------------------------------------------ bad input


def test_ipopt_failure_falls_back_and_names_the_status():
    env = plants.make("datacenter", days=0.1, city="SF")
    ctrl = NonlinearMPCController(max_iter=1, horizon=6)
    actions = _drive(env, ctrl, 3)
    _assert_safe(env.plant_spec, actions)
    assert ctrl.fallbacks == 3
    assert ctrl.fallback_counts == {"slack": 0, "plan": 0, "hold": 3}
    assert ctrl.last_status == "Maximum_Iterations_Exceeded"
    assert all(ctrl.log["fallback"])
    # No plan ever: the previous action is held.
    for a, prev in actions:
        np.testing.assert_allclose(a, prev)
    # And through the rollout loop: no crash.
    result = toolkit.rollout("datacenter", NonlinearMPCController(max_iter=1, horizon=6),
                             toolkit.Scenario(city="SF", days=0.1))
    assert len(result.trajectory) == env.n_steps


def test_fallback_counts_reach_the_kpi_table_as_integers(tmp_path):
    failing = NonlinearMPCController(max_iter=1, horizon=6)
    res = toolkit.compare(controllers=["rule-based", failing],
                          scenarios=toolkit.Scenario(city="SF", days=0.1), progress=False)
    table = res.table.set_index("controller")
    steps = int(table.loc[failing.name, "steps"])
    assert table.loc[failing.name, "fallback_hold_steps"] == steps
    assert table.loc[failing.name, "fallback_plan_steps"] == 0
    assert table["fallback_hold_steps"].dtype == "Int64"
    assert table["fallback_hold_steps"].isna()["rule-based"]     # no such notion: not 0
    res.save(tmp_path)
    written = pd.read_csv(tmp_path / "kpis.csv", dtype=str).set_index("controller")
    assert written.loc[failing.name, "fallback_hold_steps"] == str(steps)     # not "10.0"
    assert written.loc[failing.name, "fallback_plan_steps"] == "0"


def test_solver_exception_uses_the_shifted_plan():
    env = plants.make("datacenter", days=0.25, city="SF")
    ctrl = NonlinearMPCController(horizon=8)
    obs, info = env.reset(seed=0)
    ctrl.reset(env.plant_spec, env.model(), 0)
    info["forecast"] = env.forecast(8)
    a = ctrl.act(obs, info)
    plan = ctrl.plan.copy()
    obs, _, _, _, info = env.step(a)

    def broken(**kwargs):
        raise RuntimeError("solver exploded")

    ctrl._solver = broken
    for k in (1, 2):
        info["forecast"] = env.forecast(8)
        prev = info["previous_action"]
        a = ctrl.act(obs, info)
        spec = env.plant_spec
        expected = np.clip(plan[k], np.maximum(spec.low, prev - spec.max_change),
                           np.minimum(spec.high, prev + spec.max_change))
        np.testing.assert_allclose(a, expected)
        assert ctrl.last_status.startswith("exception: RuntimeError: solver exploded")
        obs, _, _, _, info = env.step(a)
    assert ctrl.fallbacks == 2
    assert (ctrl.fallback_counts["plan"], ctrl.fallback_counts["hold"]) == (2, 0)
    # A forecast with NaN is refused before ipopt sees it.
    info["forecast"] = np.full((8, 4), np.nan)
    ctrl.act(obs, info)
    assert ctrl.last_status == "bad forecast" and ctrl.fallbacks == 3
    assert ctrl.fallback_counts["plan"] == 3       # the plan's third step: still one left


def test_unreachable_band_is_absorbed_by_the_slack():
    """A comfort band the actuators cannot reach: solved with slack, counted, no fallback."""
    env = plants.make("datacenter", days=0.1, city="SF")
    spec = dataclasses.replace(env.plant_spec,
                               comfort_band={"T_west": (5.0, 6.0), "T_east": (22.0, 25.0)},
                               comfort_target={"T_west": 5.5, "T_east": 23.5},
                               allowable_band={})   # the envelope must contain the band

    ctrl = NonlinearMPCController(horizon=6)
    actions = _drive(env, ctrl, 3, spec=spec)
    _assert_safe(spec, actions)
    assert ctrl.fallbacks == 0
    assert ctrl.slack_steps == 3 == ctrl.fallback_counts["slack"]
    assert max(ctrl.log["slack"]) > 10.0
    # It does the best it can: the west supply goes to its lowest, as fast as allowed.
    assert actions[-1][0][0] == pytest.approx(spec.nominal_action[0] - 3.0)


def test_non_finite_observation_does_not_crash():
    env = plants.make("datacenter", days=0.1, city="SF")
    ctrl = NonlinearMPCController(horizon=6)
    obs, info = env.reset(seed=0)
    ctrl.reset(env.plant_spec, env.model(), 0)
    info["forecast"] = env.forecast(6)
    a = ctrl.act(obs, info)
    obs, _, _, _, info = env.step(a)
    info["forecast"] = env.forecast(6)
    bad = obs.copy()
    bad[1] = np.nan
    a = ctrl.act(bad, info)          # the state copy goes on from the model alone
    assert np.all(np.isfinite(a)) and ctrl.fallbacks == 0


def test_cover_flow_demand_cuts_the_server_air_shortfall():
    """The FlowDemand constraints keep the supply air at the servers' demand: the mean
    shortfall falls by a large factor, to about what exceeds the fans' maximum (which no
    flow covers) plus the affine approximation's error; every solve succeeds."""
    scenario = toolkit.Scenario(city="SF", days=1)
    results, ctrls = {}, {}
    for covered in (False, True):
        ctrls[covered] = NonlinearMPCController(cover_flow_demand=covered)
        results[covered] = toolkit.rollout("datacenter", ctrls[covered], scenario)
    spec = results[True].spec
    model = spec.flow_demand_model
    assert model is not None and ctrls[True].fallbacks == 0

    def shortfall(traj, capped=False):
        gaps = []
        for i, (flow, zone) in enumerate((("F_west", "west"), ("F_east", "east"))):
            demand = traj[f"ITE_air_{zone}"].to_numpy(float)
            if capped:              # the part a flow up to the fan's maximum can cover
                demand = np.minimum(demand, model.max_flow[i])
            gaps.append(np.maximum(demand - traj[f"{flow}_applied"].to_numpy(float), 0.0))
        return float(np.mean(np.sum(gaps, axis=0)))

    before, after = (shortfall(results[c].trajectory) for c in (False, True))
    assert after < before / 3.0
    # The coverable part: about 0.115 kg/s without, under 0.01 with (the affine demand is
    # within a few per cent of the plant's).
    before, after = (shortfall(results[c].trajectory, capped=True) for c in (False, True))
    assert after < before / 8.0
    # The requests stay within the cap (5 % above each fan's maximum), the comfort holds.
    traj = results[True].trajectory
    for i, flow in enumerate(model.flows):
        assert traj[flow].max() <= 1.05 * model.max_flow[i] + 1e-6
    assert ctrls[True]._block == ctrls[False]._block + len(model.flows)
    energy = [results[c].trajectory[list(spec.power_observations)].sum().sum()
              for c in (False, True)]
    assert energy[1] < 1.01 * energy[0]


def test_cover_flow_demand_needs_a_declared_demand():
    env = plants.make("single-zone", days=0.1)
    assert env.plant_spec.flow_demand_model is None
    ctrl = NonlinearMPCController(horizon=5, cover_flow_demand=True)
    with pytest.raises(ValueError, match="cover_flow_demand"):
        ctrl.reset(env.plant_spec, env.model(), 0)
    # Without the option the same plant builds, and the weight is checked like the others.
    NonlinearMPCController(horizon=5).reset(env.plant_spec, env.model(), 0)
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="demand_slack_weight"):
            NonlinearMPCController(demand_slack_weight=bad)


# ------------------------------------------------------------------------ single zone


def test_single_zone_holds_the_band():
    scenario = toolkit.Scenario(days=40 / 1440, plant_options={"load_step": (0.1, 0.2)})
    ctrl = NonlinearMPCController(horizon=20)
    result = toolkit.rollout("single-zone", ctrl, scenario)
    traj, spec = result.trajectory, result.spec
    lo, hi = spec.comfort_band["T3"]
    assert traj["T3"].between(lo, hi).all()
    assert ctrl.scheme_ == "collocation"        # the coil state is stiff
    assert ctrl.fallbacks == 0
    assert traj["intervened"].sum() == 0
    # Every state is measured at the end of the step, so the copy is the plant's; the
    # collocation's one-step prediction misses by little (T2 is resolved quasi-statically).
    assert np.nanmax(ctrl.log["prediction_error"]) < 0.05


def test_single_zone_protocol_with_the_observer():
    env = plants.make("single-zone", days=0.1)
    ctrl = NonlinearMPCController(horizon=10, state_source="observer")
    actions = _drive(env, ctrl, 5)
    _assert_safe(env.plant_spec, actions)
    assert ctrl.fallbacks == 0
    assert np.all(np.abs(ctrl.log["x_hat"][-1][1] - env.state[1]) < 0.1)


def test_output_limits_are_soft_constraints_on_other_outputs():
    env = plants.make("single-zone", days=0.1)
    ctrl = NonlinearMPCController(horizon=10, output_limits={"T2": (45.0, None)})
    _drive(env, ctrl, 12)
    assert ctrl.soft_outputs == ("T3", "T2") and ctrl.fallbacks == 0
    assert np.all(ctrl.predicted_states[1:, 0] > 45.0 - 0.05)
    for bad, err in (({"T9": (0, 1)}, ValueError), ({"T3": (60, 80)}, ValueError),
                     ({"T2": (50, 40)}, ValueError), ({"T2": 3}, ValueError),
                     ([("T2", (0, 1))], TypeError)):
        with pytest.raises(err):
            NonlinearMPCController(output_limits=bad).reset(env.plant_spec, env.model(), 0)
