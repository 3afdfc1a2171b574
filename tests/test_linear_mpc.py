"""Linear MPC and ARX identification (issue 4, items 4 and 7; bad input)."""
import warnings

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg

import controllers
import plants
import toolkit
from controllers.mpc.arx import ARXModel, arx_from_trajectory, fit_arx
from controllers.mpc.linear import LinearMPCController
from controllers.mpc.models import (ARXSource, LinearizationSource, ModelSource,
                                    PredictionModel)
from controllers.mpc.qp import SOLVED
from plants.spec import PlantModel, PlantSpec
from toolkit import metrics
from toolkit.calibration import ReplayController, random_safe_actions

SF = dict(city="SF")


def _rollout(plant, ctrl, days, **scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return toolkit.rollout(plant, ctrl, toolkit.Scenario(days=days, **scenario))


def _identification_data(plant, days, seed=1, **scenario):
    spec = plants.make(plant, days=1).plant_spec
    n = int(round(days * 86400 / spec.control_interval))
    actions = random_safe_actions(spec, n, np.random.default_rng(seed))
    return toolkit.rollout(plant, ReplayController(actions),
                           toolkit.Scenario(days=days, seed=seed, **scenario)).trajectory


def _assert_safe(result):
    """Every requested action within the bounds and the rate limit of the previous one (to
    rounding: ``prev - Δ`` minus ``prev`` need not be exactly ``-Δ``)."""
    spec, traj = result.spec, result.trajectory
    req = traj[[f"{n}_req" for n in spec.action_names]].to_numpy()
    applied = traj[list(spec.action_names)].to_numpy()
    previous = np.vstack([np.asarray(spec.nominal_action)[None, :], applied[:-1]])
    assert np.all(np.isfinite(req))
    assert np.all(req >= spec.low) and np.all(req <= spec.high)
    assert np.all(np.abs(req - previous) <= spec.max_change * (1 + 1e-12))
    assert not traj["intervened"].any()


# ------------------------------------------------------------------- a tiny linear plant


def _linear_plant(Ac, Bc, dt=1.0, name="linear-test", measured=None):
    """A linear continuous-time plant (``y = x``; every state measured by default): its model
    and spec."""
    Ac, Bc = np.asarray(Ac, float), np.asarray(Bc, float)
    nx, nu = Bc.shape
    x, u, d = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", 1)
    f = ca.Function("f", [x, u, d], [ca.mtimes(ca.DM(Ac), x) + ca.mtimes(ca.DM(Bc), u)])
    h = ca.Function("h", [x, u, d], [x])
    xn = tuple(f"x{i}" for i in range(nx))
    un = tuple(f"u{j}" for j in range(nu))
    model = PlantModel(f=f, h=h, state_names=xn, input_names=un, disturbance_names=("d",),
                       output_names=xn, state_units=("-",) * nx, disturbance_units=("-",),
                       x0=np.zeros(nx), u0=np.zeros(nu), d0=np.zeros(1), time_unit=1.0,
                       measured_states=tuple(range(nx)) if measured is None
                       else tuple(measured))
    spec = PlantSpec(name=name, control_interval=dt, observation_names=xn,
                     observation_units=("-",) * nx, action_names=un,
                     action_units=("-",) * nu, action_low=(-1e3,) * nu,
                     action_high=(1e3,) * nu, action_max_change=(np.inf,) * nu,
                     nominal_action=(0.0,) * nu)
    return model, spec


# ---------------------------------------------------------------------------- the QP


@pytest.mark.parametrize("plant", ["datacenter", "single-zone"])
@pytest.mark.parametrize("operating_point", ["current", None])
def test_problem_is_dpp_and_built_once(plant, operating_point):
    env = plants.make(plant, days=1)
    ctrl = LinearMPCController(
        model_source=LinearizationSource(operating_point=operating_point))
    ctrl.reset(env.plant_spec, env.model(), seed=0)
    problem = ctrl.mpc.problem
    assert problem.is_dpp()
    assert ctrl.forecast_steps == ctrl.horizon == 24
    assert ctrl.uses_model and ctrl.source_kind == "linearization"
    # Relinearising makes the model matrices parameters; a fixed point keeps them constant.
    assert ("A" in ctrl.mpc.params) == (operating_point == "current")
    obs, info = env.reset(seed=0)
    info["forecast"] = env.forecast(ctrl.forecast_steps)
    ctrl.act(obs, info)
    assert ctrl.mpc.problem is problem and ctrl.last_status in SOLVED


def test_options_are_checked():
    with pytest.raises(TypeError, match="unknown option"):
        LinearMPCController(horizn=12)
    with pytest.raises(ValueError, match="model_source"):
        LinearMPCController(model_source="neural")
    with pytest.raises(ValueError, match="horizon"):
        LinearMPCController(horizon=0)
    assert LinearMPCController(model_source="arx").needs_model is False
    assert LinearMPCController().needs_model is False             # "auto": ARX without one
    assert LinearMPCController(model_source="linearization").needs_model is True
    assert LinearMPCController(model_source=LinearizationSource()).needs_model is True
    # Each source has its own options: an estimator is no option of the ARX source, nor of
    # the controller itself.
    with pytest.raises(TypeError, match="estimator"):
        ARXSource(estimator="kalman")
    with pytest.raises(TypeError, match="unknown option"):
        LinearMPCController(estimator="kalman")
    with pytest.raises(ValueError, match="warmup must be 'safe-exploration' or 'dither'"):
        ARXSource(warmup="prbs")
    with pytest.raises(ValueError, match="ARX order na must be an integer >= 1"):
        ARXSource(orders=(0, 1, 0))
    with pytest.raises(ValueError, match=r"orders must be \(na, nb, nd_lags\)"):
        ARXSource(orders=2)
    with pytest.raises(ValueError, match="warmup_steps"):
        ARXSource(warmup_steps=0)
    with pytest.raises(ValueError, match="operating_point"):
        LinearizationSource(operating_point="somewhere")
    env = plants.make("datacenter", days=1)
    with pytest.raises(ValueError, match="comfort outputs"):
        LinearMPCController(comfort_band={"T_attic": (20, 25)}).reset(env.plant_spec,
                                                                       env.model())


def test_registered():
    assert isinstance(controllers.make("linear-mpc"), LinearMPCController)


def test_model_sources_follow_the_protocol():
    env = plants.make("single-zone", days=1)
    spec, model = env.plant_spec, env.model()
    outputs = ("T3", "P_fan", "P_chw")
    for source in (LinearizationSource(), ARXSource()):
        assert isinstance(source, ModelSource)
        built = source.build(spec, model if source.needs_model else None, owner="test",
                             outputs=outputs)
        assert isinstance(built, PredictionModel)
    # "auto" picks the linearisation where the plant has a model, else ARX
    ctrl = LinearMPCController()
    ctrl.reset(spec, model, 0)
    assert ctrl.source_kind == "linearization" and ctrl.controllability.full
    ctrl.reset(spec, None, 0)
    assert ctrl.source_kind == "arx" and not ctrl.source.ready and ctrl.mpc is None


# ------------------------------------------------------------ closed-loop constraints


@pytest.mark.parametrize("plant, days, scenario", [("datacenter", 1.0, SF),
                                                    ("single-zone", 0.1, {})])
def test_bounds_and_rate_limits_hold_every_step(plant, days, scenario):
    ctrl = LinearMPCController()
    result = _rollout(plant, ctrl, days, **scenario)
    _assert_safe(result)
    assert all(e["status"] in SOLVED for e in ctrl.log)
    assert ctrl.fallback_counts["plan"] == ctrl.fallback_counts["hold"] == 0


def test_kalman_estimator_plugs_in():
    ctrl = LinearMPCController(model_source=LinearizationSource(estimator="kalman"))
    result = _rollout("single-zone", ctrl, 0.02)
    _assert_safe(result)
    assert "load_hat" in ctrl.log[-1]


# ------------------------------------------------------------------- MPC versus LQR


def test_unconstrained_long_horizon_mpc_matches_lqr():
    Ac = np.array([[-0.3, 0.2], [0.1, -0.5]])
    Bc = np.array([[1.0, 0.0], [0.3, 0.6]])
    model, spec = _linear_plant(Ac, Bc, dt=1.0)
    Q, R = np.diag([2.0, 1.0]), np.diag([0.5, 1.5])
    ctrl = LinearMPCController(objective="tracking", track=("x0", "x1"),
                               target={"x0": 0.0, "x1": 0.0}, Q=Q, R=R,
                               model_source=LinearizationSource(operating_point=None,
                                                                estimator=None),
                               horizon=80, move_weight=0.0,
                               bias_gain=0.0, comfort_band={},
                               solver_options={"eps_abs": 1e-10, "eps_rel": 1e-10,
                                               "max_iter": 100000})
    ctrl.reset(spec, model, seed=0)
    # Exact zero-order hold of the same plant, and the infinite-horizon LQR on it.
    M = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((2, 4))]]))
    A, B = M[:2, :2], M[:2, 2:]
    K, _, _ = control.dlqr(A, B, Q, R)
    gain = np.column_stack([ctrl.act(e, {"disturbance": np.zeros(1)})
                            for e in np.eye(2)])
    np.testing.assert_allclose(-gain, K, rtol=1e-5, atol=1e-7)
    assert not ctrl.mpc.S                                   # no band, no slack


def test_uncontrollable_linearisation_is_reported_at_reset():
    # The input drives x0 only, and x1 is not coupled to it.
    model, spec = _linear_plant([[-0.3, 0.0], [0.0, -0.5]], [[1.0], [0.0]])
    ctrl = LinearMPCController(objective="tracking", track=("x0",), target={"x0": 0.0},
                               model_source=LinearizationSource(estimator=None),
                               comfort_band={})
    with pytest.raises(ValueError, match="uncontrollable.*x1"):
        ctrl.reset(spec, model)


def test_unobservable_linearisation_is_reported_at_reset():
    # Only x1 is measured, and x0 does not act on it.
    model, spec = _linear_plant([[-0.3, 0.0], [0.0, -0.5]], [[1.0], [1.0]], measured=(1,))
    ctrl = LinearMPCController(objective="tracking", track=("x1",), target={"x1": 0.0},
                               comfort_band={})
    with pytest.raises(ValueError, match="unobservable"):
        ctrl.reset(spec, model)


# --------------------------------------------------------------------------- ARX


def test_fit_arx_recovers_a_known_system():
    rng = np.random.default_rng(3)
    ny, nu, nd = 2, 2, 1
    A = np.stack([[[0.5, 0.1], [0.0, 0.6]], [[0.2, 0.0], [0.05, -0.1]]])
    B = rng.normal(size=(2, ny, nu))
    E = rng.normal(size=(2, ny, nd))
    c = np.array([1.0, -2.0])
    true = ARXModel(A=A, B=B, E=E, c=c, residual_std=np.zeros(ny), y_mean=np.zeros(ny),
                    u_mean=np.zeros(nu), d_mean=np.zeros(nd), y_std=np.ones(ny),
                    u_std=np.ones(nu), d_std=np.ones(nd))
    T = 400
    u, d = rng.normal(size=(T, nu)), rng.normal(size=(T, nd))
    y = true.simulate(np.zeros((2, ny)), u, d)
    fit = fit_arx(y, u, d, na=2, nb=2, nd_lags=2)
    for got, want in ((fit.A, A), (fit.B, B), (fit.E, E), (fit.c, c)):
        np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.all(fit.residual_std < 1e-6)
    np.testing.assert_allclose(fit.one_step(y, u, d)[2:], y[2:], atol=1e-8)
    # The state-space form reproduces the free-run simulation.
    ss = fit.to_state_space()
    xi = np.concatenate([y[1], y[0], u[1], d[1]])
    for k in range(2, 40):
        np.testing.assert_allclose(ss.output(xi, u[k], d[k]), y[k], atol=1e-8)
        xi = ss.step(xi, u[k], d[k])


def test_fit_arx_rejects_short_or_bad_data():
    with pytest.raises(ValueError, match="usable rows"):
        fit_arx(np.zeros((5, 1)), np.zeros((5, 1)), None, 2, 2, 0)
    with pytest.raises(ValueError, match="non-finite"):
        fit_arx(np.full((50, 1), np.nan), np.zeros((50, 1)), None, 1, 1, 0)
    with pytest.raises(ValueError, match="na"):
        fit_arx(np.zeros((50, 1)), np.zeros((50, 1)), None, 0, 1, 0)


def test_arx_from_trajectory_names_columns():
    traj = _identification_data("single-zone", 0.1)
    spec = plants.make("single-zone", days=1).plant_spec
    model = arx_from_trajectory(traj, spec)
    assert model.output_names == ("T3", "P_fan", "P_chw")
    # The unmeasured loads are left out; To and Wo are entries 2 and 3 of the disturbance.
    assert model.disturbance_names == ("To", "Wo") and model.disturbance_index == (2, 3)
    with pytest.raises(ValueError, match="lacks columns"):
        arx_from_trajectory(traj.drop(columns="T3"), spec)


@pytest.mark.parametrize("plant, id_days, days, scenario", [
    ("single-zone", 0.25, 0.1, {}), ("datacenter", 7, 1.0, SF)])
def test_arx_model_source_runs_without_a_plant_model(plant, id_days, days, scenario):
    traj = _identification_data(plant, id_days, **scenario)
    ctrl = LinearMPCController(model_source=ARXSource(data=traj))
    result = _rollout(plant, ctrl, days, **scenario)
    assert ctrl.model is None                     # needs_model False: rollout passed none
    _assert_safe(result)
    assert all(e["status"] in SOLVED for e in ctrl.log)
    assert metrics.tvr(result.trajectory, result.spec) <= 0.05
    for name, (lo, hi) in result.spec.comfort_band.items():
        assert lo < result.trajectory[name].iloc[len(result.trajectory) // 4:].mean() < hi


def test_arx_model_source_runs_on_energyplus():
    # EnergyPlus has no equations: identify on a week of safe random moves, control two days.
    traj = _identification_data("datacenter-eplus", 7, start_day=14, **SF)
    ctrl = LinearMPCController(model_source=ARXSource(data=traj))
    result = _rollout("datacenter-eplus", ctrl, 2, **SF)
    assert ctrl.model is None
    _assert_safe(result)
    assert all(e["status"] in SOLVED for e in ctrl.log)
    # The official building starts from its own control's warm-up (East zone near 27 °C):
    # judge comfort once the first six hours have pulled it into the band.
    traj = result.trajectory
    assert metrics.tvr(traj.iloc[24:], result.spec) <= 0.1
    assert metrics.daily_avg_power_kw(traj, result.spec) < 110.0  # the building's own: ~123 kW
    assert np.all(np.abs(traj[["T_west", "T_east"]].iloc[8:].mean() - 23.5) < 0.3)


def test_linear_mpc_identifies_arx_by_itself_on_energyplus():
    ctrl = LinearMPCController(model_source=ARXSource(warmup_steps=96), horizon=8)
    result = _rollout("datacenter-eplus", ctrl, 2, **SF)
    assert ctrl.source_kind == "arx" and ctrl.arx is not None
    assert ctrl.log[95]["status"] == "warmup" and ctrl.log[96]["status"] in SOLVED
    # the warm-up explores safely: both rooms inside the A1 envelope, inputs moving
    warm = result.trajectory.iloc[:96]
    assert warm[["T_west", "T_east"]].max().max() < 32.0
    assert warm["F_west"].std() > 0.2 and warm["TS_west"].std() > 0.2
    ctrl2 = LinearMPCController(horizon=8)
    _rollout("datacenter", ctrl2, 0.25, **SF)
    assert ctrl2.source_kind == "linearization"


def test_arx_online_identification_after_warmup():
    ctrl = LinearMPCController(model_source=ARXSource(warmup_steps=120), horizon=12)
    result = _rollout("single-zone", ctrl, 200 / 1440)
    statuses = [e["status"] for e in ctrl.log]
    assert statuses[:120] == ["warmup"] * 120 and all(s in SOLVED for s in statuses[120:])
    assert ctrl.arx is not None and ctrl.mpc.problem.is_dpp()
    _assert_safe(result)


# --------------------------------------------------------------------- bad input


def test_unreachable_comfort_band_plays_the_slack_solution(caplog):
    band = {"T_west": (10.0, 11.0), "T_east": (10.0, 11.0)}     # below any supply air
    ctrl = LinearMPCController(comfort_band=band, target={"T_west": 10.5, "T_east": 10.5})
    import logging
    import warnings
    with warnings.catch_warnings(record=True) as caught, \
            caplog.at_level(logging.INFO, logger="controllers.mpc.linear"):
        warnings.simplefilter("always")
        result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(days=0.25, **SF))
    # an expected condition: logged once, counted, not a warning on every run
    said = [r for r in caplog.records if "comfort band cannot always be held" in r.message]
    assert len(said) == 1 and "fallback_counts" in said[0].message
    assert not [w for w in caught if "comfort band" in str(w.message)]
    n = len(result.trajectory)
    assert ctrl.fallbacks == ctrl.fallback_counts["slack"] == n
    assert all(e["fallback"] == "slack" and e["slack"] > 5 for e in ctrl.log)
    _assert_safe(result)
    # It does what it can: the coldest supply air it is allowed.
    coldest = result.spec.action_low[0]
    assert result.trajectory["TS_west"].iloc[-1] == pytest.approx(coldest, abs=1e-3)


def test_slack_fallbacks_are_counted_in_the_kpi_table():
    """Issue 16, item 5: the expected condition is a count in the table (scored steps only),
    not a warning; a controller with no notion of fallback gets NaN, not 0."""
    band = {"T_west": (10.0, 11.0), "T_east": (10.0, 11.0)}     # unreachable from step 0
    ctrl = LinearMPCController(comfort_band=band, target={"T_west": 10.5, "T_east": 10.5},
                               horizon=8)
    scenario = toolkit.Scenario(days=2 / 24, train_days=1 / 24, **SF)    # 4 learning steps
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*comfort band")     # counted, not warned
        res = toolkit.compare("datacenter", {"mpc": ctrl, "pid": "pid"}, scenario,
                              progress=False)
    rows = res.table.set_index("controller")
    assert rows.loc["mpc", "fallback_slack_steps"] == 8 == rows.loc["mpc", "steps"] - 4
    assert rows.loc["mpc", "fallback_plan_steps"] == rows.loc["mpc", "fallback_hold_steps"] == 0
    assert np.isnan(rows.loc["pid", ["fallback_slack_steps", "fallback_plan_steps",
                                     "fallback_hold_steps"]].astype(float)).all()
    assert res.units()["kpis"]["fallback_slack_steps"] == "steps"
    # the printed summary shows the kinds someone fell back on, and only those
    summary = res.summary()
    assert "fallback_slack_steps" in summary.columns
    assert not {"fallback_plan_steps", "fallback_hold_steps"} & set(summary.columns)


class _FlakyMPC(LinearMPCController):
    """Fails to converge (OSQP stopped after one iteration) at chosen steps."""

    fail_at = ()

    def _solve(self):
        if self._k - 1 not in self.fail_at:
            return super()._solve()
        saved, self.solver_options = self.solver_options, {"max_iter": 1}
        try:
            return super()._solve()
        finally:
            self.solver_options = saved


def test_solver_failure_plays_the_shifted_plan_and_names_the_status():
    ctrl = _FlakyMPC()
    ctrl.fail_at = (0, 5, 6, 7)
    plans = {}
    decide = ctrl._decide

    def spy(status, prev, step):
        out = decide(status, prev, step)
        plans[step] = None if ctrl.plan is None else ctrl.plan.copy()
        return out

    ctrl._decide = spy
    with pytest.warns(RuntimeWarning, match="OSQP returned status 'user_limit'"):
        result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(days=0.15, **SF))
    log = ctrl.log
    assert log[0]["fallback"] == "hold"                     # nothing solved yet
    assert [log[k]["fallback"] for k in (5, 6, 7)] == ["plan"] * 3
    assert all(log[k]["status"] == "user_limit" for k in (0, 5, 6, 7))
    assert ctrl.fallback_counts == {"slack": ctrl.fallback_counts["slack"], "plan": 3,
                                    "hold": 1}
    applied = result.trajectory[list(result.spec.action_names)].to_numpy()
    np.testing.assert_allclose(applied[0], result.spec.nominal_action)
    spec = result.spec
    for k in (5, 6, 7):         # the plan solved at step 4, kept within the rate limit
        lo = np.maximum(spec.low, applied[k - 1] - spec.max_change)
        hi = np.minimum(spec.high, applied[k - 1] + spec.max_change)
        np.testing.assert_allclose(applied[k], np.clip(plans[4][k - 4], lo, hi), atol=1e-12)
        np.testing.assert_allclose(applied[k], plans[4][k - 4], atol=1e-2)
    _assert_safe(result)


# -------------------------------------------------------------------- performance


def test_datacenter_comfort_and_power_against_pid():
    scenario = dict(days=2, **SF)
    mpc = _rollout("datacenter", LinearMPCController(), **scenario)
    pid = _rollout("datacenter", controllers.make("pid"), **scenario)
    spec = mpc.spec
    tvr_mpc, tvr_pid = (metrics.tvr(r.trajectory, spec) for r in (mpc, pid))
    power_mpc, power_pid = (metrics.daily_avg_power_kw(r.trajectory, spec)
                            for r in (mpc, pid))
    assert tvr_mpc <= tvr_pid
    # Colder supply air at lower flow: the IT power falls with its inlet temperature.
    assert 0.6 * power_pid < power_mpc < power_pid
    temps = mpc.trajectory[["T_west", "T_east"]].iloc[8:]
    assert np.all(np.abs(temps.mean() - 23.5) < 0.2)


def test_online_arx_leaves_out_the_disturbances_a_building_does_not_measure():
    # The single zone's Qo and Mo (sensible and moisture loads) have no sensor; the offline
    # fit leaves them out, and so must the online one.
    spec = plants.make("single-zone").plant_spec
    ctrl = LinearMPCController(model_source=ARXSource(warmup_steps=60))
    _rollout("single-zone", ctrl, 0.1)
    fitted = ctrl._identification.arx
    measured = [i for i, n in enumerate(spec.disturbance_names)
                if n not in spec.unmeasured_disturbances]
    assert list(fitted.disturbance_index) == measured == [2, 3]


def test_a_model_source_mapping_is_the_source_a_grid_file_can_name():
    """A sweep's grid (and its store key) holds JSON: {"kind": "arx", ...} builds the source."""
    from controllers.mpc.models import ARXSource
    from toolkit.store import task_key
    from toolkit.sweep import expand_grid
    ctrl = LinearMPCController(model_source={"kind": "arx", "orders": [1, 2, 1],
                                             "warmup_steps": 300})
    assert isinstance(ctrl.model_source, ARXSource) and ctrl.model_source.orders == (1, 2, 1)
    assert not ctrl.needs_model                                  # ARX needs no plant model
    tasks = expand_grid({"plant": "datacenter", "scenarios": [{"city": "SF", "days": 1}],
                         "controllers": [{"name": "linear-mpc", "grid": {"model_source": [
                             {"kind": "arx", "orders": [1, 2, 1]},
                             {"kind": "arx", "orders": [2, 3, 2]}]}}]})
    keys = {task_key(t, version="v") for t in tasks}
    assert len(keys) == 2                                        # distinct, hashable keys
    with pytest.raises(ValueError, match="needs 'kind'"):
        LinearMPCController(model_source={"orders": [1, 2, 1]})
    with pytest.raises(TypeError, match="model_source 'arx'.*ordrs"):
        LinearMPCController(model_source={"kind": "arx", "ordrs": [1, 2, 1]})


def test_solve_gives_what_cvxpys_problem_solve_gives():
    """qp.solve runs only the steps of problem.solve that the controller needs; on the same
    parameters it returns the same solution, bit for bit, and cvxpy's optimal value."""
    import cvxpy as cp

    from controllers.mpc.qp import DEFAULT_SOLVER_OPTIONS, solve
    env = plants.make("datacenter", days=0.25, **SF)
    ctrl = LinearMPCController()
    obs, info = env.reset(seed=0)
    ctrl.reset(env.plant_spec, env.model(), 0)
    for _ in toolkit.steps(env, ctrl, obs, info, 6):
        pass
    mpc = ctrl.mpc
    assert solve(mpc, warm_start=False) in SOLVED
    mine = (mpc.U.value.copy(), mpc.X.value.copy(), mpc.S.value.copy(), mpc.solution)
    mpc.problem.solve(solver=cp.OSQP, warm_start=False, **DEFAULT_SOLVER_OPTIONS)
    np.testing.assert_array_equal(mine[0], mpc.U.value)
    np.testing.assert_array_equal(mine[1], mpc.X.value)
    np.testing.assert_array_equal(mine[2], mpc.S.value)
    assert mine[3].status == mpc.problem.status
    assert mine[3].cost == pytest.approx(mpc.problem.value, rel=1e-6)   # OSQP precision
    assert mine[3].iterations == mpc.problem.solver_stats.num_iters


def _linear_mpc_run(steps=24, **options):
    env = plants.make("datacenter", days=0.5, **SF)
    ctrl = LinearMPCController(**options)
    obs, info = env.reset(seed=0)
    ctrl.reset(env.plant_spec, env.model(), 0)
    actions = [step.safe.action.copy() for step in toolkit.steps(env, ctrl, obs, info, steps)]
    return ctrl, np.array(actions)


@pytest.mark.parametrize("objective", ["economic", "tracking"])
def test_warm_solves_go_straight_to_osqp_with_cvxpys_numbers(monkeypatch, objective):
    """After the first solve, DirectOSQP maps the parameters into OSQP itself; every action
    is the one cvxpy's whole path gives, bit for bit, and so is each solve's outcome."""
    from controllers.mpc import qp
    options = {"objective": objective}
    direct, fast = _linear_mpc_run(**options)
    assert isinstance(direct.mpc.direct, qp.DirectOSQP)
    monkeypatch.setattr(qp.DirectOSQP, "build", classmethod(lambda cls, mpc: None))
    through_cvxpy, reference = _linear_mpc_run(**options)
    assert through_cvxpy.mpc.direct is False
    np.testing.assert_array_equal(fast, reference)
    mine, theirs = direct.mpc.solution, through_cvxpy.mpc.solution
    assert (mine.status, mine.iterations) == (theirs.status, theirs.iterations)
    assert mine.cost == theirs.cost                     # OSQP's objective plus cvxpy's offset
    np.testing.assert_array_equal(direct.mpc.S.value, through_cvxpy.mpc.S.value)


def test_a_direct_map_that_differs_from_cvxpys_data_is_not_used(monkeypatch):
    """build() checks its map against cvxpy's data for the current parameters: a map that
    is off by anything leaves the problem on cvxpy's path, with the same actions."""
    from controllers.mpc import qp
    _, reference = _linear_mpc_run(steps=8)
    real = qp.DirectOSQP._data

    def off_by_a_little(self, mpc):
        q, d, a, l, u = real(self, mpc)
        return q + 1e-12, d, a, l, u

    monkeypatch.setattr(qp.DirectOSQP, "_data", off_by_a_little)
    ctrl, actions = _linear_mpc_run(steps=8)
    assert ctrl.mpc.direct is False
    np.testing.assert_array_equal(actions, reference)


def test_a_cold_solve_between_warm_ones_rebuilds_the_direct_path():
    from controllers.mpc import qp
    from controllers.mpc.qp import solve
    ctrl, _ = _linear_mpc_run(steps=4)
    mpc = ctrl.mpc
    first = mpc.direct
    assert solve(mpc, warm_start=False) in SOLVED and mpc.direct is None
    assert solve(mpc) in SOLVED
    assert isinstance(mpc.direct, qp.DirectOSQP) and mpc.direct is not first
    assert mpc.direct.solver is mpc.solver_cache["OSQP"][0]
