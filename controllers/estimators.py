"""State and load estimation for model-based control: reduced-order observer, Kalman filter.

Both estimators work on the plant model *augmented with its unmeasured loads* as constant
(random-walk) states, ``z = [x; ℓ]`` with ``dℓ/dt = 0`` (:func:`augment_with_loads`):

- single zone: the sensible and moisture loads ``Qo`` (Btu/h) and ``Mo`` (lb/h) are
  disturbances no sensor reads; they become states, while ``To`` and ``Wo`` (weather) are
  measured and come from ``info["disturbance"]``. The sensors are ``T2, T3, W3``.
- data center: outdoor air and the CPU loading schedule are known (weather file, IT schedule:
  ``info["disturbance"]``), and a per-zone additive heat gain ``Q_west, Q_east`` (W) that
  enters the zone air like the IT heat is estimated, together with the two internal-mass
  temperatures. The sensors are the zone air temperatures.

Both share one prediction: for fixed ``u`` and ``d`` the models of both plants are affine in
the state (the flow multiplies the state: bilinear), so the step from the current estimate
with the Jacobian *at that estimate* — one matrix exponential of ``[[A, I, 0], [0, 0, 0],
[I, 0, 0]]`` — is exact for them (for a general model it is the exponential-Euler step). The
same exponential gives the interval average, for sensors that report averages over the step
(``spec.observation_timing == "average"``: the data center); then the observation of step
``k``, received at the next decision, corrects the estimate of ``x_k`` before it is propagated
to ``x_{k+1}``. Instantaneous sensors (``"end"``, the single zone) correct after the
prediction.

They differ in the correction gain:

- :class:`ReducedOrderObserver` (Luenberger / Gopinath): the sensed combination ``C z`` is
  taken as measured, and only its complement ``w = T z`` is estimated, with the error
  dynamics ``A22 - L A12`` placed by ``control.place``. Poles: each continuous-time observer
  time constant is the plant's dominant (slowest) time constant divided by ``speedup``
  (default 4), spread by ``spread`` (default ±20 %) so the poles are distinct, and mapped to
  discrete time with ``exp(-dt/τ)``. ``L`` is designed once on the nominal linearisation;
  with averaging sensors the sensed combination depends on the flow, so ``Q`` is rebuilt
  from the current Jacobian every step (``T`` and ``L`` fixed). Single zone: τ_dom = 13.8 min (zone air), poles 0.70
  and 0.78 per 1-min step; data center: τ_dom = 2.3 h (internal mass), poles 0.58, 0.63,
  0.66 and 0.69 per 15-min step.
- :class:`AugmentedKalmanFilter` (filterpy): loads as random walks with per-step standard
  deviations ``load_std``; the extended filter relinearises at the current estimate every
  step (``filterpy.kalman.ExtendedKalmanFilter``), the linear one uses the nominal
  linearisation (``filterpy.kalman.KalmanFilter``).

Common interface: ``reset(spec, model)``, ``initialize(y, u, d)`` with the first observation,
then ``update(y, u_prev, d_prev) -> (x_hat, load_hat)`` once per step with the observation,
the action applied during the step that produced it and that step's disturbance vector (its
unmeasured entries are ignored).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

import control
from plants.spec import PlantModel

from .linearize import (continuous_jacobians, jacobian_function, linearize, observability,
                        sensor_outputs)
from .options import Configurable

__all__ = ["LoadModel", "default_loads", "augment_with_loads", "observation_timing",
           "typical_scale", "UNIT_SCALE", "ReducedOrderObserver",
           "AugmentedKalmanFilter", "ESTIMATORS", "make_estimator", "build_estimator"]

#: Typical magnitude of a deviation per unit (Bryson scales, noise levels, rank scaling).
UNIT_SCALE = {"degC": 1.0, "degF": 1.0, "K": 1.0, "lb/lb": 1e-3, "kg/kg": 1e-3}


def observation_timing(spec) -> str:
    """``"average"`` or ``"end"``: how the plant's sensors report
    (:attr:`~plants.spec.PlantSpec.observation_timing`)."""
    return spec.observation_timing


def typical_scale(units) -> np.ndarray:
    """Typical deviation for each unit name (:data:`UNIT_SCALE`, 1 for unknown units)."""
    return np.array([UNIT_SCALE.get(u, 1.0) for u in units], dtype=float)


# ------------------------------------------------------------------------ the loads


@dataclass(frozen=True)
class LoadModel:
    """The unmeasured loads an estimator adds to the plant model as states.

    Attributes
    ----------
    names, units : tuple of str
        Load names and units, in state order: first the replaced disturbances, then the
        additive loads.
    disturbance_index : tuple of int
        Entries of ``d`` that no sensor reads: each is replaced by a load state.
    additive : numpy.ndarray
        ``(nx, n_additive)``: rate of change of each state per unit of each additive load,
        state unit per load unit per model time unit.
    nominal : numpy.ndarray
        Initial (operating-point) value of each load, load units.
    scale : numpy.ndarray
        Typical magnitude of a change of each load, load units.
    """

    names: tuple
    units: tuple
    disturbance_index: tuple
    additive: np.ndarray
    nominal: np.ndarray
    scale: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)


def default_loads(spec, model: PlantModel) -> LoadModel:
    """The unmeasured loads of a plant model, as the plant's spec declares them.

    - ``spec.unmeasured_disturbances`` (single zone: ``Qo`` and ``Mo``) become load states
      in place of those disturbances, starting from their nominal values (scale 10 % of
      nominal);
    - ``spec.additive_loads`` (data center: a heat gain per zone, W, entering the zone air
      as IT heat does) are added as states at 0, with the scale each declares;
    - a plant that declares neither gets an additive rate on each measured state (scale
      one typical deviation per hour).

    Parameters
    ----------
    spec : PlantSpec
        The plant's spec.
    model : PlantModel
        The plant model (it must have every disturbance and output the spec names).
    """
    nx = model.nx
    unmeasured, additive = spec.unmeasured_disturbances, spec.additive_loads
    if unmeasured or additive:
        dist, outs = list(model.disturbance_names), list(model.output_names)
        missing = ([n for n in unmeasured if n not in dist]
                   + [a.disturbance for a in additive if a.disturbance not in dist]
                   + [a.output for a in additive if a.output not in outs])
        if missing:
            raise ValueError(f"plant {spec.name!r}: its model has no disturbance or output "
                             f"{missing} that the spec's unmeasured loads name")
        idx = tuple(dist.index(n) for n in unmeasured)
        replaced = np.asarray(model.d0, float)[list(idx)]
        G = np.zeros((nx, len(additive)))
        if additive:
            jac = continuous_jacobians(model, model.x0, model.u0, model.d0)
            for j, load in enumerate(additive):
                # one unit of load moves the state as one unit more of the output caused by
                # the disturbance does: that disturbance's column of ∂f/∂d over ∂y/∂d
                col, row = dist.index(load.disturbance), outs.index(load.output)
                G[:, j] = jac.E[:, col] / jac.F[row, col]
        return LoadModel(names=tuple(unmeasured) + tuple(a.name for a in additive),
                         units=tuple(model.disturbance_units[i] for i in idx)
                         + tuple(a.unit for a in additive),
                         disturbance_index=idx, additive=G,
                         nominal=np.concatenate([replaced, np.zeros(len(additive))]),
                         scale=np.concatenate([0.1 * np.abs(replaced),
                                               [a.scale for a in additive]]))
    measured = list(model.measured_states)
    G = np.zeros((nx, len(measured)))
    G[measured, range(len(measured))] = 1.0
    hours = 3600.0 / model.time_unit
    units = tuple(f"{model.state_units[i]}/time" for i in measured)
    scale = typical_scale([model.state_units[i] for i in measured]) / hours
    return LoadModel(names=tuple(f"w_{model.state_names[i]}" for i in measured), units=units,
                     disturbance_index=(), additive=G, nominal=np.zeros(len(measured)),
                     scale=scale)


def augment_with_loads(model: PlantModel, loads: LoadModel) -> PlantModel:
    """The plant model with the loads as extra, constant states ``z = [x; ℓ]``.

    Inputs and disturbances are unchanged; the replaced entries of ``d`` are ignored by the
    augmented ``f`` and ``h`` (the load states take their place).

    Parameters
    ----------
    model : PlantModel
        The plant model.
    loads : LoadModel
        The loads to add.
    """
    nx, nl = model.nx, loads.n
    nr = len(loads.disturbance_index)
    z = ca.SX.sym("z", nx + nl)
    u = ca.SX.sym("u", model.nu)
    d = ca.SX.sym("d", model.nd)
    x = z[:nx]
    entries = [d[i] for i in range(model.nd)]
    for k, i in enumerate(loads.disturbance_index):
        entries[i] = z[nx + k]
    d_full = ca.vertcat(*entries)
    dx = model.f(x, u, d_full)
    if loads.additive.shape[1]:
        dx = dx + ca.mtimes(ca.DM(loads.additive), z[nx + nr:])
    f = ca.Function("f_loads", [z, u, d], [ca.vertcat(dx, ca.SX.zeros(nl))],
                    ["z", "u", "d"], ["dz"])
    h = ca.Function("h_loads", [z, u, d], [model.h(x, u, d_full)], ["z", "u", "d"], ["y"])
    return PlantModel(f=f, h=h, state_names=tuple(model.state_names) + tuple(loads.names),
                      input_names=model.input_names, disturbance_names=model.disturbance_names,
                      output_names=model.output_names,
                      state_units=tuple(model.state_units) + tuple(loads.units),
                      disturbance_units=model.disturbance_units,
                      x0=np.concatenate([model.x0, loads.nominal]), u0=np.asarray(model.u0),
                      d0=np.asarray(model.d0), time_unit=model.time_unit,
                      params=model.params, measured_states=tuple(model.measured_states))


# -------------------------------------------------------------------- shared machinery


class _Estimator(Configurable):
    """Declared options, the augmented model, the exact local step and the timing logic."""

    kind = "estimator"

    def _owner(self, options):
        return self.kind

    def __post_init__(self):
        self.z = None

    # ----------------------------------------------------------------- set-up
    def reset(self, spec, model: PlantModel, *, loads: LoadModel | None = None,
              timing: str | None = None) -> None:
        """Build the load-augmented model and design the gains.

        Parameters
        ----------
        spec : PlantSpec
            The plant's spec (sample time, name).
        model : PlantModel
            The plant model.
        loads : LoadModel, optional
            Default :func:`default_loads`.
        timing : {"end", "average"}, optional
            Sensor timing; default :func:`observation_timing`.

        Raises
        ------
        ValueError
            If the load-augmented linearisation is unobservable from the sensors.
        """
        self.spec, self.plant_model = spec, model
        self.loads = default_loads(spec, model) if loads is None else loads
        self.timing = observation_timing(spec) if timing is None else timing
        if self.timing not in ("end", "average"):
            raise ValueError(f"timing must be 'end' or 'average', got {self.timing!r}")
        self.model = augment_with_loads(model, self.loads)
        self.nx, self.nz = model.nx, self.model.nx
        self.dt = float(spec.control_interval)
        self._T = self.dt / float(model.time_unit)       # model time units per step
        self.sensors = sensor_outputs(model)             # observation index per measured state
        self.S = np.zeros((len(self.sensors), self.nz))
        self.S[range(len(self.sensors)), list(model.measured_states)] = 1.0
        self._jac = jacobian_function(self.model)
        self.scale = np.concatenate([typical_scale(model.state_units), self.loads.scale])
        self._sensor_scale = self.scale[list(model.measured_states)]
        self.lin = linearize(self.model, self.model.x0, model.u0, model.d0, self.dt,
                             averaged=self.timing == "average")
        report = observability(self.lin, self.sensors, state_scale=self.scale,
                               output_scale=self._sensor_scale)
        if not report.full:
            raise ValueError(f"{self.kind}: the linearisation of plant {spec.name!r} with loads "
                             f"{list(self.loads.names)} is unobservable from sensors "
                             f"{[model.output_names[i] for i in self.sensors]}: "
                             f"{report.describe()}")
        self.observability = report
        self.z = None
        self._design()

    def _design(self) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------- the model step
    def _local(self, z, u, d):
        """Exact affine step at ``z``: next state, interval-average state and Jacobians."""
        f0, A = (np.asarray(v, dtype=float) for v in self._jac(z, u, d)[:2])
        n = self.nz
        M = np.zeros((3 * n, 3 * n))
        M[:n, :n] = A
        M[:n, n:2 * n] = np.eye(n)
        M[2 * n:, :n] = np.eye(n)
        Phi = scipy.linalg.expm(M * self._T)
        gamma = Phi[:n, n:2 * n]                 # ∫ e^{Aτ} dτ over the step
        gamma_avg = Phi[2 * n:, n:2 * n] / self._T
        f0 = f0.ravel()
        return (z + gamma @ f0, z + gamma_avg @ f0, Phi[:n, :n], gamma / self._T)

    def _equilibrium(self, z, u, d, iterations: int = 3):
        """Physical states at rest for ``u``, ``d`` and the loads of ``z`` (Newton steps)."""
        z = z.copy()
        nx = self.nx
        for _ in range(iterations):
            f0, A = (np.asarray(v, dtype=float) for v in self._jac(z, u, d)[:2])
            try:
                z[:nx] -= np.linalg.solve(A[:nx, :nx], f0.ravel()[:nx])
            except np.linalg.LinAlgError:
                break
        return z

    # ------------------------------------------------------------- public interface
    def initialize(self, y, u, d):
        """Start from the first observation (taken as instantaneous: no step has passed).

        The unmeasured states start at rest for the action ``u`` and disturbance ``d`` with
        the loads at their nominal values; the measured states are set to the sensors.

        Parameters
        ----------
        y : array_like
            Observation vector, the plant's observation units.
        u : array_like
            The action in force (the plant's nominal action at reset), action units.
        d : array_like
            Disturbance vector, model disturbance units (unmeasured entries ignored).

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            ``x_hat`` (state units) and ``load_hat`` (load units).
        """
        if self.z is None and not hasattr(self, "lin"):
            raise RuntimeError(f"{self.kind}: call reset() before initialize()")
        u, d = np.asarray(u, float), np.asarray(d, float)
        z = self._equilibrium(np.asarray(self.model.x0, float).copy(), u, d)
        z[list(self.plant_model.measured_states)] = np.asarray(y, float)[list(self.sensors)]
        self.z = z
        self._start()
        return self.estimate

    def update(self, y, u_prev, d_prev):
        """Fold in the observation of the step just taken.

        Parameters
        ----------
        y : array_like
            Observation after the step, observation units.
        u_prev : array_like
            Action applied during that step (``info["previous_action"]``), action units.
        d_prev : array_like
            Disturbance vector of that step, model disturbance units (unmeasured entries
            ignored).

        Returns
        -------
        (numpy.ndarray, numpy.ndarray)
            ``x_hat`` for the next decision (state units) and ``load_hat`` (load units).
        """
        if self.z is None:
            raise RuntimeError(f"{self.kind}: call initialize() with the first observation "
                               "before update()")
        m = np.asarray(y, float)[list(self.sensors)]
        u, d = np.asarray(u_prev, float), np.asarray(d_prev, float)
        self._step(m, u, d)
        return self.estimate

    @property
    def estimate(self):
        """``(x_hat, load_hat)`` now: state units and load units."""
        return self.z[:self.nx].copy(), self.z[self.nx:].copy()

    def _start(self) -> None:
        pass

    def _step(self, m, u, d) -> None:
        raise NotImplementedError


# -------------------------------------------------------------- reduced-order observer


class ReducedOrderObserver(_Estimator):
    """Reduced-order (Luenberger-Gopinath) observer of the unmeasured states and loads.

    With ``Q = [Cm; T]`` (``Cm``: sensed combination, ``T``: an orthonormal complement), the
    sensed part is taken from the sensors and ``w = T z`` is estimated with error dynamics
    ``w⁺ - ŵ⁺ = (A22 - L A12)(w - ŵ)`` in the coordinates ``Q z``; the correction of the
    full estimate is ``Q⁻¹ [I; L] ν`` for the innovation ``ν``, so ``Cm ẑ`` matches the
    sensors exactly after each update.

    Parameters
    ----------
    speedup : float, optional
        Observer time constants are the plant's dominant time constant divided by this
        (dimensionless, default 4).
    spread : float, optional
        Relative spread of the observer time constants around that value, so that the poles
        are distinct (dimensionless, default 0.2: ±20 %).
    poles : array_like, optional
        Discrete-time observer poles (dimensionless, inside the unit circle), one per
        estimated coordinate; overrides ``speedup`` and ``spread``.
    """

    kind = "reduced-order observer"
    speedup: float = 4.0
    spread: float = 0.2
    poles: ArrayLike | None = None

    def _design(self):
        lin = self.lin
        A = lin.A
        Cm = lin.C[list(self.sensors)]
        n, p = self.nz, Cm.shape[0]
        # Dominant time constant of the physical model (the load states are integrators).
        eig = np.linalg.eigvals(A[:self.nx, :self.nx])
        slowest = np.max(np.abs(eig))
        self.dominant_time_constant = -self.dt / np.log(min(slowest, 1 - 1e-12))   # s
        if self.poles is None:
            tau = self.dominant_time_constant / float(self.speedup)
            factors = 1.0 + float(self.spread) * np.linspace(-1.0, 1.0, n - p)
            poles = np.exp(-self.dt / (tau * factors))
        else:
            poles = np.asarray(self.poles, dtype=complex if np.iscomplexobj(self.poles)
                               else float)
            if poles.shape != (n - p,) or np.any(np.abs(poles) >= 1):
                raise ValueError(f"{self.kind}: poles must be {n - p} values inside the unit "
                                 f"circle, got {self.poles!r}")
        self.observer_poles = poles
        # Work in units scaled to typical deviations: the gain is found on a well-conditioned
        # problem and then mapped back.
        s, sm = self.scale, self._sensor_scale
        Cs = Cm * s[None, :] / sm[:, None]
        self._T_s = scipy.linalg.null_space(Cs).T           # (n - p, n), orthonormal rows
        Qinv = np.linalg.inv(np.vstack([Cs, self._T_s]))
        As = A * s[None, :] / s[:, None]
        Abar = np.vstack([Cs, self._T_s]) @ As @ Qinv
        A12, A22 = Abar[:p, p:], Abar[p:, p:]
        self.L = control.place(A22.T, A12.T, poles).T         # (n - p, p), scaled units
        self._gain = self._gain_for(Cm)

    def _gain_for(self, Cm):
        """Full-state correction gain ``S Q⁻¹ [I; L]`` for sensed combination ``Cm``."""
        s, sm = self.scale, self._sensor_scale
        Qinv = np.linalg.inv(np.vstack([Cm * s[None, :] / sm[:, None], self._T_s]))
        p = Cm.shape[0]
        return s[:, None] * (Qinv @ np.vstack([np.eye(p), self.L])) / sm[None, :]

    def _step(self, m, u, d):
        z_next, z_avg, _, dz_avg = self._local(self.z, u, d)
        if self.timing == "average":
            # The average of step k corrects the estimate of x_k, which is then propagated.
            gain = self._gain_for(self.S @ dz_avg)
            z = self.z + gain @ (m - self.S @ z_avg)
            self.z = self._local(z, u, d)[0]
        else:
            self.z = z_next + self._gain @ (m - self.S @ z_next)


# ------------------------------------------------------------------------ Kalman filter


class AugmentedKalmanFilter(_Estimator):
    """Kalman filter on the load-augmented model, with filterpy.

    Parameters
    ----------
    extended : bool, optional
        True (default): extended filter, the transition and sensor Jacobians taken at the
        current estimate every step (the models are bilinear in the flow); False: a linear
        filter on the nominal linearisation.
    load_std : float or array_like, optional
        Standard deviation of each load's random-walk increment per step, load units; default
        10 % of the load's typical magnitude (:class:`LoadModel` ``scale``).
    state_std : float or array_like, optional
        Process-noise standard deviation of each physical state per step, state units;
        default 1 % of its typical deviation (1 °C, 1 °F, 0.001 lb/lb).
    sensor_std : float or array_like, optional
        Sensor noise standard deviation, sensor units; default 2 % of the typical deviation.
    initial_std : float or array_like, optional
        Initial standard deviation of every augmented state, state and load units; default
        one typical magnitude.
    """

    kind = "Kalman filter"
    extended: bool = True
    load_std: ArrayLike | None = None
    state_std: ArrayLike | None = None
    sensor_std: ArrayLike | None = None
    initial_std: ArrayLike | None = None

    def _vector(self, value, default, n, what):
        v = default if value is None else np.broadcast_to(np.asarray(value, float), (n,))
        v = np.asarray(v, dtype=float)
        if v.shape != (n,) or np.any(~np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"{self.kind}: {what} must be {n} non-negative numbers, got "
                             f"{value!r}")
        return v.copy()

    def _design(self):
        nx, nz, p = self.nx, self.nz, len(self.sensors)
        state_scale = self.scale[:nx]
        q = np.concatenate([self._vector(self.state_std, 0.01 * state_scale, nx, "state_std"),
                            self._vector(self.load_std, 0.1 * self.loads.scale, nz - nx,
                                         "load_std")])
        r = self._vector(self.sensor_std, 0.02 * self._sensor_scale, p, "sensor_std")
        self.Qn = np.diag(q ** 2)
        self.Rn = np.diag(np.maximum(r, 1e-300) ** 2)
        self.P0 = np.diag(self._vector(self.initial_std, self.scale, nz, "initial_std") ** 2)
        if self.extended:
            self.filter = ExtendedKalmanFilter(dim_x=nz, dim_z=p)
        else:
            self.filter = KalmanFilter(dim_x=nz, dim_z=p)
            lin = self.lin
            self.filter.F = lin.A.copy()
            self.filter.H = lin.C[list(self.sensors)].copy()
        self.filter.Q = self.Qn.copy()
        self.filter.R = self.Rn.copy()

    def _start(self):
        self.filter.x = self.z.reshape(-1, 1).copy()
        self.filter.P = self.P0.copy()

    @property
    def P(self) -> np.ndarray:
        """Covariance of the augmented estimate now (state and load units squared)."""
        return np.array(self.filter.P)

    def _step(self, m, u, d):
        kf = self.filter
        if not self.extended:
            self._step_linear(m, u, d)
            return
        z = kf.x.ravel()
        z_next, z_avg, Phi, dz_avg = self._local(z, u, d)
        if self.timing == "average":
            # Correct x_k with the average of step k, then propagate with the same step.
            H = self.S @ dz_avg
            m_hat = (self.S @ z_avg).reshape(-1, 1)
            kf.update(m.reshape(-1, 1), HJacobian=lambda _x: H, Hx=lambda _x: m_hat)
            z_next = self._local(kf.x.ravel(), u, d)[0]
            self._predict(z_next, Phi)
        else:
            self._predict(z_next, Phi)
            kf.update(m.reshape(-1, 1), HJacobian=lambda _x: self.S,
                      Hx=lambda x: (self.S @ x.ravel()).reshape(-1, 1))
        self.z = kf.x.ravel().copy()

    def _predict(self, z_next, Phi):
        kf = self.filter
        kf.F = Phi
        # The mean is propagated by the exact local step, the covariance by its Jacobian.
        kf.predict_x = lambda _u=0: setattr(kf, "x", z_next.reshape(-1, 1))
        kf.predict()

    def _step_linear(self, m, u, d):
        kf, lin = self.filter, self.lin
        du, dd = u - lin.u0, d - lin.d0
        zx = kf.x.ravel() - lin.x0
        forced = lin.offset + lin.B @ du + lin.E @ dd
        meas = m - (lin.y0 + lin.D @ du + lin.F @ dd)[list(self.sensors)]
        kf.x = zx.reshape(-1, 1)
        if self.timing == "average":
            kf.update(meas.reshape(-1, 1))
            kf.x = kf.F @ kf.x + forced.reshape(-1, 1)
            kf.P = kf.F @ kf.P @ kf.F.T + kf.Q
        else:
            kf.x = kf.F @ kf.x + forced.reshape(-1, 1)
            kf.P = kf.F @ kf.P @ kf.F.T + kf.Q
            kf.update(meas.reshape(-1, 1))
        kf.x = kf.x + lin.x0.reshape(-1, 1)
        self.z = kf.x.ravel().copy()


#: Estimator names accepted by :func:`make_estimator` and by the LQR's ``estimator`` option.
ESTIMATORS = {"observer": ReducedOrderObserver, "kalman": AugmentedKalmanFilter}


def make_estimator(name: str, **options):
    """Build estimator ``name`` (``"observer"`` or ``"kalman"``) with keyword options."""
    try:
        cls = ESTIMATORS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown estimator {name!r}; available: {sorted(ESTIMATORS)}") \
            from None
    return cls(**options)


def build_estimator(kind, options, spec, model, *, loads, timing, owner: str):
    """The estimator a controller option names, reset for the plant; ``None`` for ``kind=None``.

    ``kind=None`` means full state feedback: allowed only when the plant measures every state,
    and then ``options`` must be empty. ``owner`` names the controller in error messages.
    """
    options = dict(options or {})
    if kind is None:
        missing = [model.state_names[i] for i in range(model.nx)
                   if i not in model.measured_states]
        if missing:
            raise ValueError(f"controller {owner!r}: estimator=None needs every state "
                             f"measured; plant {spec.name!r} does not measure {missing}")
        if options:
            raise ValueError(f"controller {owner!r}: estimator_options given without "
                             "an estimator")
        return None
    est = make_estimator(kind, **options)
    est.reset(spec, model, loads=loads, timing=timing)
    return est
