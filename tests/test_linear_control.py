"""Linearisation, LQR with integral action, the load estimators (issue 4, items 1-3 and 7)."""
import control
import casadi as ca
import numpy as np
import pytest
import scipy.linalg

import plants
import toolkit
from controllers.base import Controller
from controllers.estimators import (AugmentedKalmanFilter, ReducedOrderObserver,
                                    default_loads, make_estimator)
from controllers.linearize import (continuous_jacobians, controllability, linearize,
                                   observability, sensor_outputs)
from controllers.lqr import LQRController, LQRKalmanController, steady_state_target
from plants.spec import PlantModel, PlantSpec

LQR_CLASSES = [LQRController, LQRKalmanController]
PLANTS = ["datacenter", "single-zone"]

STEP_SCENARIO = toolkit.Scenario(days=2.5 / 24, plant_options={
    "load_step": (0.5, 0.2), "load_profile": 0.0, "load_noise": 0.0})


@pytest.fixture(scope="module", params=PLANTS)
def plant(request):
    env = plants.make(request.param, days=0.25)
    return env, env.model()


# ------------------------------------------------------------------------- linearisation


def _finite_difference(fun, point, eps):
    cols = []
    for i in range(len(point)):
        step = np.zeros_like(point)
        step[i] = eps[i]
        cols.append((fun(point + step) - fun(point - step)) / (2 * eps[i]))
    return np.column_stack(cols)


def test_jacobians_match_finite_differences(plant):
    env, m = plant
    rng = np.random.default_rng(0)
    # Away from the equilibrium too: the Jacobians hold anywhere.
    x = m.x0 * (1 + 0.02 * rng.uniform(-1, 1, m.nx))
    u, d = m.u0 * 1.05, m.d0 * 0.97
    jac = continuous_jacobians(m, x, u, d)
    rel = 1e-6
    A = _finite_difference(lambda v: m.dynamics(v, u, d), x, rel * np.maximum(abs(x), 1e-3))
    B = _finite_difference(lambda v: m.dynamics(x, v, d), u, rel * np.maximum(abs(u), 1e-3))
    E = _finite_difference(lambda v: m.dynamics(x, u, v), d, rel * np.maximum(abs(d), 1e-3))
    C = _finite_difference(lambda v: m.output(v, u, d), x, rel * np.maximum(abs(x), 1e-3))
    for exact, approx in ((jac.A, A), (jac.B, B), (jac.E, E), (jac.C, C)):
        np.testing.assert_allclose(exact, approx, rtol=1e-5, atol=1e-9 * np.abs(exact).max())
    np.testing.assert_allclose(jac.f0, m.dynamics(x, u, d))


def test_zero_order_hold_is_exact(plant):
    env, m = plant
    dt = env.plant_spec.control_interval
    lin = linearize(m, m.x0, m.u0, m.d0, dt)
    jac = continuous_jacobians(m, m.x0, m.u0, m.d0)
    sys = control.ss(jac.A, np.hstack([jac.B, jac.E]), jac.C, np.hstack([jac.D, jac.F]))
    sysd = control.c2d(sys, dt / m.time_unit, "zoh")
    scale = np.abs(lin.A).max()
    np.testing.assert_allclose(lin.A, sysd.A, atol=1e-9 * scale)
    np.testing.assert_allclose(np.hstack([lin.B, lin.E]), sysd.B,
                               atol=1e-9 * np.abs(sysd.B).max())
    assert lin.dt == dt and np.allclose(lin.offset, 0.0, atol=1e-9)
    np.testing.assert_allclose(lin.y0, m.output(m.x0, m.u0, m.d0))


@pytest.mark.parametrize("name", PLANTS)
def test_linearisation_predicts_the_perturbed_nonlinear_plant(name):
    env = plants.make(name, days=0.25)
    m = env.model()
    spec = env.plant_spec
    lin = linearize(m, m.x0, m.u0, m.d0, spec.control_interval)
    for j in range(m.nu):
        du = np.zeros(m.nu)
        du[j] = 1e-3 * (spec.high[j] - spec.low[j])
        env.reset(seed=0, options={"state": m.x0, "disturbance": m.d0})
        env.step(m.u0 + du)
        # The state, not the observation: data-center observations are interval averages.
        moved = env.state - m.x0
        predicted = lin.step(m.x0, m.u0 + du, m.d0) - m.x0
        np.testing.assert_allclose(moved, predicted, rtol=2e-3,
                                   atol=1e-3 * np.abs(predicted).max())
    for k in range(m.nd):
        dd = np.zeros(m.nd)
        dd[k] = 1e-3 * max(abs(m.d0[k]), 1.0)
        env.reset(seed=0, options={"state": m.x0, "disturbance": m.d0 + dd})
        env.step(m.u0)
        predicted = lin.step(m.x0, m.u0, m.d0 + dd) - m.x0
        np.testing.assert_allclose(env.state - m.x0, predicted, rtol=2e-3,
                                   atol=max(1e-3 * np.abs(predicted).max(), 1e-9))


def test_averaged_outputs_match_the_data_center_observation():
    env = plants.make("datacenter", days=0.25)
    m = env.model()
    lin = linearize(m, m.x0, m.u0, m.d0, 900.0, averaged=True)
    du = np.array([0.5, -0.3, 0.2, -0.1])
    x_start = m.x0 + np.array([0.3, -0.2, 0.1, 0.4])
    env.reset(seed=0, options={"state": x_start, "disturbance": m.d0})
    obs, *_ = env.step(m.u0 + du)
    predicted = lin.output(x_start, m.u0 + du, m.d0)
    idx = [1, 2]                                            # the zone temperatures
    np.testing.assert_allclose(obs[idx], predicted[idx], atol=2e-3)
    # An instantaneous linearisation would be far off: the air moves within the step.
    inst = linearize(m, m.x0, m.u0, m.d0, 900.0)
    assert np.abs(inst.output(x_start, m.u0 + du, m.d0)[idx] - obs[idx]).max() > 0.05


def test_rank_helpers_name_the_deficient_mode():
    A = np.diag([0.5, 0.9])
    assert controllability((A, np.array([[1.0], [1.0]]))).full
    report = controllability((A, np.array([[1.0], [0.0]])))
    assert not report.full and report.rank == 1
    assert report.deficient_modes == (0.9,) and report.mode_states == ("1",)
    assert "uncontrollable" in report.describe()
    obs = observability((A, np.array([[1.0, 0.0], [0.0, 1.0]])), measured=[0])
    assert not obs.full and obs.deficient_modes == (0.9,)
    env = plants.make("single-zone", days=0.25)
    m = env.model()
    lin = linearize(m, m.x0, m.u0, m.d0, 60.0)
    # Mixed units (degF next to lb/lb): scaled (by default by the operating point) the
    # test is reliable; unscaled, the weak f -> W3 path looks like an uncontrollable mode.
    assert controllability(lin, state_scale=[1, 1, 1e-3], input_scale=[1e4, 1e2]).full
    assert controllability(lin).full
    assert not controllability((lin.A, lin.B)).full
    assert observability(lin, sensor_outputs(m)).full


# ------------------------------------------------------------------------------ LQR


@pytest.mark.parametrize("name", PLANTS)
def test_lqr_gain_solves_the_discrete_riccati_equation(name):
    env = plants.make(name, days=0.25)
    ctrl = LQRController()
    ctrl.reset(env.plant_spec, env.model(), 0)
    A, B, Q, R = ctrl.A_aug, ctrl.B_aug, ctrl.Q_aug, ctrl.R_input
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(ctrl.K, K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(ctrl.riccati, P, rtol=1e-6, atol=1e-9 * np.abs(P).max())
    assert np.all(np.abs(np.linalg.eigvals(A - B @ K)) < 1)
    # Bryson's rule by default, overridable.
    nx = env.model().nx
    assert np.allclose(np.diag(R), 1 / (0.25 * (env.plant_spec.high - env.plant_spec.low)) ** 2)
    custom = LQRController(R=np.diag(R) * 4, q_integral=1.0)
    custom.reset(env.plant_spec, env.model(), 0)
    assert np.allclose(custom.Q_aug[nx:, nx:], np.eye(len(ctrl.track_names)))
    assert not np.allclose(custom.K, ctrl.K)


def test_steady_state_target_meets_the_set_point():
    env = plants.make("datacenter", days=0.25)
    m = env.model()
    lin = linearize(m, m.x0, m.u0, m.d0, 900.0)
    rhs = lin.E @ np.array([3.0, 0.0, 0.1, -0.1])
    dx, du = steady_state_target(lin.A, lin.B, lin.C[[1, 2]], lin.D[[1, 2]], rhs,
                                 np.array([0.5, -0.5]), input_scale=[2.5, 2.5, 1.9, 1.9])
    np.testing.assert_allclose((lin.A - np.eye(4)) @ dx + lin.B @ du, -rhs, atol=1e-9)
    np.testing.assert_allclose(lin.C[[1, 2]] @ dx, [0.5, -0.5], atol=1e-9)


@pytest.mark.parametrize("cls", [LQRController, LQRKalmanController])
def test_lqr_rejects_the_single_zone_load_step_and_estimates_the_load(cls):
    ctrl = cls()
    result = toolkit.rollout("single-zone", ctrl, STEP_SCENARIO)
    traj = result.trajectory
    after = traj[traj["time_s"] >= 1.5 * 3600]           # an hour after the 20 % step
    assert np.abs(after["T3"] - 71.0).max() < 0.5
    assert np.abs(traj["T3"] - 71.0).max() < 1.5           # the PID's peak is 3.6 degF
    load_hat = np.array(ctrl.log["load_hat"])
    # load_hat[k] is the estimate when action k is chosen, from observations up to step k-1.
    q_true = traj["d_Qo"].to_numpy()
    late = traj["time_s"].to_numpy() >= 1.5 * 3600
    assert np.abs(load_hat[late, 0] / q_true[late] - 1).max() < 0.05
    assert np.abs(load_hat[late, 1] / traj["d_Mo"].to_numpy()[late] - 1).max() < 0.05
    assert result.trajectory["intervened"].sum() == 0      # bounds and rates respected


def test_lqr_does_not_read_the_unmeasured_loads():
    env = plants.make("single-zone", days=0.25, load_step=(0.0, 0.2), load_noise=0.0)
    m = env.model()

    def actions(corrupt):
        ctrl = LQRController()
        obs, info = env.reset(seed=0)
        ctrl.reset(env.plant_spec, m, 0)
        out = []
        for _ in range(10):
            seen = dict(info, disturbance=info["disturbance"].copy())
            if corrupt:
                seen["disturbance"][:2] = [1e9, -1e9]        # Qo and Mo: not measured
            out.append(ctrl.act(obs, seen))
            obs, _, _, _, info = env.step(out[-1])
        return np.array(out)

    np.testing.assert_array_equal(actions(False), actions(True))


def test_lqr_holds_the_data_center_at_least_as_well_as_pid():
    scenario = toolkit.Scenario(city="SF", days=2, plant_options={"load_noise": 0.0})
    results = toolkit.compare("datacenter", {"pid": "pid", "lqr": LQRController()}, scenario,
                              progress=False)
    table = results.table.set_index("controller")
    assert table.loc["lqr", "tvr"] <= table.loc["pid", "tvr"]
    assert table.loc["lqr", "clipped_steps"] == 0
    traj = results.trajectories
    second_day = traj[(traj["controller"] == "lqr") & (traj["step"] >= 96)]
    for zone in ("T_west", "T_east"):
        assert abs(second_day[zone].mean() - 23.5) < 0.1
        assert np.abs(second_day[zone] - 23.5).max() < 1.0


def test_lqr_integral_does_not_wind_up_against_a_bound():
    env = plants.make("datacenter", days=1)
    spec = env.plant_spec
    ctrl = LQRController(target=[10.0, 10.0])            # unreachable: supply pinned low
    obs, info = env.reset(seed=0)
    ctrl.reset(spec, env.model(), 0)
    *_, last = toolkit.steps(env, ctrl, obs, info, 40)
    a = last.requested
    assert np.allclose(a[:2], spec.low[:2]) and np.allclose(a[2:], spec.high[2:])
    # Without anti-windup the integral would be 40 steps of a > 10 K error.
    assert np.all(np.abs(ctrl._integral) < 30.0)
    ctrl._target[:] = 23.5
    *_, last = toolkit.steps(env, ctrl, last.next_obs, last.next_info, 3,
                             previous=last.safe.action)
    assert np.all(last.requested[:2] > spec.low[:2])


def test_lqr_options_are_checked():
    env = plants.make("datacenter", days=0.25)
    with pytest.raises(ValueError, match="does not measure"):
        LQRController(estimator=None).reset(env.plant_spec, env.model(), 0)
    with pytest.raises(ValueError, match="estimator must be one of"):
        LQRController(estimator="magic")                # refused when it is made
    with pytest.raises(ValueError, match="4x4"):
        LQRController(Q=np.ones((2, 2))).reset(env.plant_spec, env.model(), 0)
    with pytest.raises(TypeError, match="unknown option"):
        LQRKalmanController(estimator="observer")


def _toy(f_rows, measured):
    """A two-state, one-input plant with sensors on both states."""
    x, u, d = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("d", 1)
    f = ca.Function("f", [x, u, d], [ca.vertcat(*f_rows(x, u, d))])
    h = ca.Function("h", [x, u, d], [ca.vertcat(x[0], x[1])])
    spec = PlantSpec(name="toy", control_interval=1.0, observation_names=("y0", "y1"),
                     observation_units=("degC", "degC"), action_names=("a",),
                     action_units=("-",), action_low=(-10.0,), action_high=(10.0,),
                     action_max_change=(np.inf,), comfort_band={"y0": (-1.0, 1.0)},
                     comfort_target={"y0": 0.0})
    model = PlantModel(f=f, h=h, state_names=("x0", "x1"), input_names=("a",),
                       disturbance_names=("w",), output_names=("y0", "y1"),
                       state_units=("degC", "degC"), disturbance_units=("-",),
                       x0=np.zeros(2), u0=np.zeros(1), d0=np.zeros(1), measured_states=measured)
    return spec, model


def test_uncontrollable_and_unobservable_linearisations_are_reported_at_reset():
    spec, model = _toy(lambda x, u, d: (-x[0] + u[0], -x[1] + d[0]), (0, 1))
    with pytest.raises(ValueError, match=r"uncontrollable.*'x1'"):
        LQRController().reset(spec, model, 0)
    spec, model = _toy(lambda x, u, d: (-x[0] + u[0], -2 * x[1] + u[0]), (0,))
    for estimator in ("observer", "kalman"):
        with pytest.raises(ValueError, match=r"unobservable.*'x1'"):
            LQRController(estimator=estimator).reset(spec, model, 0)
    # A controllable, observable toy works.
    spec, model = _toy(lambda x, u, d: (-x[0] + x[1] + u[0], -2 * x[1] + u[0]), (0,))
    ctrl = LQRController()
    ctrl.reset(spec, model, 0)
    assert np.isfinite(ctrl.act(np.zeros(2), {"previous_action": np.zeros(1),
                                              "disturbance": np.zeros(1)})).all()


# ------------------------------------------------------------------------- estimators


def test_reduced_order_observer_places_its_poles(plant):
    env, m = plant
    obs = ReducedOrderObserver()
    obs.reset(env.plant_spec, m)
    Cm = obs.lin.C[list(obs.sensors)]
    gain = obs._gain_for(Cm)
    # Error dynamics of the full estimate: (I - K Cm) A has the placed poles plus zeros
    # (the sensed part is exact after each correction).
    closed = (np.eye(obs.nz) - gain @ Cm) @ obs.lin.A
    eig = np.sort(np.abs(np.linalg.eigvals(closed)))
    expected = np.sort(np.concatenate([np.abs(obs.observer_poles), np.zeros(len(obs.sensors))]))
    np.testing.assert_allclose(eig, expected, atol=1e-6)
    tau = obs.dominant_time_constant / 4.0
    assert np.all(obs.observer_poles < np.exp(-env.plant_spec.control_interval / tau / 1.21))
    np.testing.assert_allclose(Cm @ gain, np.eye(len(obs.sensors)), atol=1e-9)


@pytest.mark.parametrize("estimator", ["observer", "kalman"])
def test_data_center_heat_gain_is_estimated(estimator):
    """The estimator is told a CPU loading 0.1 lower than the truth: the missing IT heat
    appears as the additive heat gain of each zone, from the averaged zone temperatures."""
    env = plants.make("datacenter", days=2, load_noise=0.0)
    m = env.model()
    spec = env.plant_spec
    est = make_estimator(estimator)
    est.reset(spec, m)
    assert est.timing == "average"
    obs, info = env.reset(seed=0)
    told = lambda dist: dist - np.array([0.0, 0.0, 0.1, 0.1])
    est.initialize(obs, info["previous_action"], told(info["disturbance"]))
    u = np.array(m.u0)
    for _ in range(192):        # two days: the calibrated mass is slow (time constants 10-14 h)
        d = info["disturbance"]
        obs, _, _, _, info = env.step(u)
        x_hat, load_hat = est.update(obs, info["previous_action"], told(d))
    jac = continuous_jacobians(m, m.x0, m.u0, m.d0)
    c_air = 1.0 / default_loads(spec, m).additive[[0, 2], [0, 1]]
    missing = 0.1 * jac.E[[0, 2], [2, 3]] * c_air            # W of IT heat not accounted for
    np.testing.assert_allclose(load_hat, missing, rtol=0.05)
    np.testing.assert_allclose(x_hat, env.state, atol=0.05)


def test_kalman_covariance_converges():
    env = plants.make("single-zone", days=0.25, load_profile=0.0, load_noise=0.0)
    m = env.model()
    spec = env.plant_spec
    for extended in (True, False):
        kf = AugmentedKalmanFilter(extended=extended)
        kf.reset(spec, m)
        obs, info = env.reset(seed=0)
        kf.initialize(obs, info["previous_action"], info["disturbance"])
        history = []
        for _ in range(120):
            d = info["disturbance"]
            obs, _, _, _, info = env.step(m.u0)
            kf.update(obs, info["previous_action"], d)
            history.append(kf.P)
        scale = np.sqrt(np.outer(np.diag(history[-1]), np.diag(history[-1])))
        change = np.abs(history[-1] - history[-2]) / scale
        assert change.max() < 1e-8, f"extended={extended}"
    # The linear filter's posterior is the steady-state Kalman filter's (Riccati) covariance.
    A, C = kf.lin.A, kf.lin.C[list(kf.sensors)]
    s = kf.scale
    As, Cs = A * s[None, :] / s[:, None], C * s[None, :]
    Qs, Rs = kf.Qn / np.outer(s, s), kf.Rn
    prior = scipy.linalg.solve_discrete_are(As.T, Cs.T, Qs, Rs)
    post = prior - prior @ Cs.T @ np.linalg.solve(Cs @ prior @ Cs.T + Rs, Cs @ prior)
    np.testing.assert_allclose(kf.P / np.outer(s, s), post, rtol=1e-4,
                               atol=1e-8 * np.abs(post).max())


# --------------------------------------------------------------- the controller protocol


@pytest.mark.parametrize("cls", LQR_CLASSES)
def test_lqr_controllers_follow_the_protocol(cls, plant):
    env, model = plant
    ctrl = cls()
    assert isinstance(ctrl, Controller) and ctrl.needs_model
    assert isinstance(ctrl.name, str) and ctrl.name
    spec = env.plant_spec
    obs, info = env.reset(seed=0)
    ctrl.reset(spec, model, 0)
    for step in toolkit.steps(env, ctrl, obs, info, 5):
        action = step.requested
        assert action.shape == (spec.n_act,) and np.all(np.isfinite(action))
        assert np.all(action >= spec.low) and np.all(action <= spec.high)
        assert np.all(np.abs(action - step.info["previous_action"]) <= spec.max_change + 1e-9)
        assert not step.safe.intervened             # within the limits: the layer left it
    assert ctrl.train_env_steps == 0


@pytest.mark.parametrize("cls", LQR_CLASSES)
def test_lqr_controllers_are_deterministic_for_a_seed(cls, plant):
    env, model = plant

    def actions():
        ctrl = cls()
        obs, info = env.reset(seed=2)
        ctrl.reset(env.plant_spec, model, 2)
        return np.array([step.requested for step in toolkit.steps(env, ctrl, obs, info, 5)])

    np.testing.assert_array_equal(actions(), actions())


@pytest.mark.parametrize("cls", LQR_CLASSES)
def test_unknown_lqr_option_is_rejected(cls):
    with pytest.raises(TypeError, match="unknown option"):
        cls(definitely_not_an_option=1)
    with pytest.raises(TypeError, match="unknown option"):
        make_estimator("observer", definitely_not_an_option=1)


def test_a_models_jacobians_are_built_once_and_give_the_same_linearisation(monkeypatch):
    """The linear MPC relinearises every step: the symbolic Jacobians (about 3 ms to build)
    are built once per model object, and the cached function gives the same numbers."""
    import controllers.linearize as module
    model = plants.make("datacenter", days=0.25).model()
    point = (model.x0, model.u0, model.d0)
    fresh = linearize(model, *point, 900.0)
    builds = []
    real = module.jacobian_function
    monkeypatch.setattr(module, "jacobian_function", lambda m: builds.append(m) or real(m))
    monkeypatch.setattr(module, "_JACOBIANS", {})
    first = linearize(model, *point, 900.0)
    again = linearize(model, *point, 900.0)
    assert len(builds) == 1
    for name in ("A", "B", "E", "C", "D", "F", "offset"):
        np.testing.assert_array_equal(getattr(first, name), getattr(fresh, name))
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name))
    other = plants.make("datacenter", days=0.25).model()       # another object: its own
    linearize(other, *point, 900.0)
    assert len(builds) == 2
