"""Discrete LQR with integral action on the comfort temperatures, on an estimated state.

Design (at ``reset``), with the plant model linearised at its nominal point (or
``operating_point``) by :func:`~controllers.linearize.linearize`::

    [x; q]⁺ = [[A, 0], [Mx, I]] [x; q] + [B; Mu] u          (deviations)

where ``q`` integrates the tracking error of the observations in ``track`` once per step,
exactly as ``act`` does: ``q⁺ = q + (y_measured - target)``. The error ``y_measured`` after
step ``k`` is ``C (A x_k + B u_k)`` for sensors read at the end of the step (single zone) and
the interval average ``Cavg x_k + Davg u_k`` for averaging sensors (data center), so
``(Mx, Mu)`` follow the plant's :func:`~controllers.estimators.observation_timing`.
``control.dlqr`` gives ``K = [Kx, Kq]``.

Weights, Bryson's rule unless overridden (``Q``, ``R``, ``q_integral``):

- state: ``Q_ii = 1/max_dev_i²`` with ``max_dev`` 1 °C or 1 °F for temperatures and
  0.001 lb/lb for humidity ratios (:data:`~controllers.estimators.UNIT_SCALE`);
- input: ``R_jj = 1/max_du_j²`` with ``max_du = input_fraction × (high - low)``,
  ``input_fraction`` = 0.25 by default (2.5 K of supply set point and 1.9 kg/s of flow on the
  data center; 6 500 cfm and 37.5 gpm on the single zone);
- integral: ``1/(max_dev · n_i)²`` with ``n_i`` the plant's dominant time constant in steps
  (about 9 on the data center, 14 on the single zone): an error of one ``max_dev`` held for
  one time constant weighs as much as a state deviation of one ``max_dev``.

Law (every step), with ``x̂, ℓ̂`` from the estimator (:mod:`controllers.estimators`; the
reduced-order observer by default) and the measured part of ``d`` from ``info``::

    (x_s, u_s) = steady-state target for the set points, d and ℓ̂   (min ‖δu_s / max_du‖)
    u = u_s - Kx (x̂ - x_s) - Kq q

The target puts the estimated loads and the measured weather and IT load in as feedforward;
the integrator removes what the model gets wrong. Anti-windup by conditional integration:
an integrator channel does not integrate while an input it drives is held by a bound or by the
rate limit and the integration would push it further. The output is limited to the bounds and
the rate limits around ``info["previous_action"]``, so the safety layer does not intervene.

Controllers: ``lqr`` (:class:`LQRController`, on the reduced-order observer by default) and
``lqr+kalman`` (:class:`LQRKalmanController`, the extended Kalman filter).
"""
from __future__ import annotations

from typing import ClassVar, Mapping, Sequence

import control
import numpy as np
from numpy.typing import ArrayLike

from plants import checks
from plants.actions import feasible_interval

from .base import BaseController, weight_matrix
from .estimators import (augment_with_loads, build_estimator, default_loads,
                         observation_timing, typical_scale)
from .linearize import controllability, linearize, resolve_operating_point, sensor_outputs
from .options import option

__all__ = ["LQRController", "LQRKalmanController",
           "integral_augmentation", "bryson_weights", "steady_state_target"]


def integral_augmentation(A, B, Mx, Mu):
    """System with integrators of the tracked outputs appended to the state.

    Parameters
    ----------
    A, B : array_like
        Discrete transition (-) and input matrices (state unit per input unit).
    Mx, Mu : array_like
        Increment of the integrated error per step per state and per input unit (tracked
        output unit per state or input unit).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``[[A, 0], [Mx, I]]`` and ``[B; Mu]``.
    """
    A, B, Mx, Mu = (np.atleast_2d(np.asarray(v, float)) for v in (A, B, Mx, Mu))
    nx, nt = A.shape[0], Mx.shape[0]
    Ai = np.block([[A, np.zeros((nx, nt))], [Mx, np.eye(nt)]])
    return Ai, np.vstack([B, Mu])


def bryson_weights(max_state, max_input, max_integral=None):
    """Bryson's rule: ``Q = diag(1/max_state²)`` (plus integrators), ``R = diag(1/max_input²)``.

    Parameters
    ----------
    max_state : array_like
        Largest acceptable deviation of each state, state units.
    max_input : array_like
        Largest acceptable deviation of each input, input units.
    max_integral : array_like, optional
        Largest acceptable value of each integrated error, output unit × steps.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``Q`` and ``R``.
    """
    q = 1.0 / np.asarray(max_state, float) ** 2
    if max_integral is not None:
        q = np.concatenate([q, 1.0 / np.asarray(max_integral, float) ** 2])
    return np.diag(q), np.diag(1.0 / np.asarray(max_input, float) ** 2)


def steady_state_target(A, B, C, D, rhs_state, rhs_output, input_scale=None):
    """Steady state ``(δx_s, δu_s)`` with ``(A - I)δx + Bδu = -w`` and ``Cδx + Dδu = r``.

    With more inputs than tracked outputs the input deviation of least weighted norm
    ``‖δu / input_scale‖`` is chosen; with fewer, the outputs are met in least squares.

    Parameters
    ----------
    A, B : array_like
        Discrete transition and input matrices (stable ``A``).
    C, D : array_like
        Tracked-output rows of the output matrices.
    rhs_state : array_like
        ``w``: forced change of the state per step from disturbances and loads, state units.
    rhs_output : array_like
        ``r``: required output deviation, minus what disturbances already cause, output units.
    input_scale : array_like, optional
        Typical input deviations, input units (default 1).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``δx_s`` (state units) and ``δu_s`` (input units).
    """
    A, B, C, D = (np.atleast_2d(np.asarray(v, float)) for v in (A, B, C, D))
    nx, nu = B.shape
    s = np.ones(nu) if input_scale is None else np.asarray(input_scale, float)
    inv = np.linalg.inv(np.eye(nx) - A)
    Xu, xw = inv @ B, inv @ np.asarray(rhs_state, float)
    gain = C @ Xu + D                                   # steady-state output per input
    du = s * (np.linalg.pinv(gain * s[None, :]) @ (np.asarray(rhs_output, float) - C @ xw))
    return Xu @ du + xw, du


class LQRController(BaseController):
    """Discrete LQR with integral action and an estimator for the unmeasured state and loads.

    Parameters
    ----------
    estimator : {"observer", "kalman", None}, optional
        State and load estimator: the reduced-order observer (default), the extended Kalman
        filter, or None (state feedback from the sensors; only for plants whose every state
        is measured, loads held at nominal, offset removed by the integrator alone).
    estimator_options : dict, optional
        Keyword options of the estimator (see :mod:`controllers.estimators`).
    track : sequence of str, optional
        Observations to track with integral action; default the comfort temperatures
        (``spec.comfort_target``). E.g. ``("T3", "W3")`` on the single zone.
    target : mapping or sequence of float, optional
        Set point of each tracked observation, its unit; default the comfort target, else
        the model's value at the operating point.
    operating_point : mapping or tuple, optional
        ``{"x": ..., "u": ..., "d": ...}`` or ``(x, u, d)`` (model units) to linearise at;
        default the model's nominal point ``(x0, u0, d0)``.
    Q : array_like, optional
        State weight (``nx`` weights or an ``nx × nx`` matrix, 1/state unit²); default
        Bryson's rule with ``max_state``.
    R : array_like, optional
        Input weight (``nu`` weights or matrix, 1/input unit²); default Bryson's rule with
        ``input_fraction``.
    q_integral : float or array_like, optional
        Weight of each integrated error, 1/(output unit × step)²; default Bryson's rule with
        the dominant time constant (module docstring).
    max_state : float or array_like, optional
        Bryson's largest state deviation, state units; default by unit (1 °C, 1 °F,
        0.001 lb/lb).
    input_fraction : float, optional
        Bryson's largest input deviation as a fraction of each input's range (default 0.25).

    Attributes
    ----------
    lin : DiscreteLinearModel
        Linearisation of the load-augmented model at the operating point (after ``reset``).
    A_aug, B_aug, Q_aug, R_input : numpy.ndarray
        The design problem: plant plus integrators, and its weights.
    K, riccati, closed_loop_poles : numpy.ndarray
        ``control.dlqr``'s gain ``[Kx, Kq]``, Riccati solution and closed-loop eigenvalues.
    estimator_ : ReducedOrderObserver or AugmentedKalmanFilter or None
        The estimator in use.
    log : dict of list
        Per ``act``: ``"x_hat"`` (state estimate), ``"load_hat"`` (load estimate, in the
        units of :func:`~controllers.estimators.default_loads`) and ``"u_target"`` (the
        steady-state input), for plots of estimates against the true loads.
    """

    name = "lqr"
    needs_model = True
    estimator: str | None = option("observer", checks.one_of("observer", "kalman", None))
    estimator_options: dict | None = None
    track: Sequence[str] | None = None
    target: Mapping[str, float] | Sequence[float] | None = None
    operating_point: Mapping | tuple | None = None
    Q: ArrayLike | None = None
    R: ArrayLike | None = None
    q_integral: ArrayLike | None = None
    max_state: ArrayLike | None = None
    input_fraction: float = option(0.25, checks.number, strict=True)

    # ------------------------------------------------------------------------ design
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        name = self.name
        self.timing = observation_timing(spec)
        x0, u0, d0 = self._operating_point(model)
        nx, nu = model.nx, model.nu
        self.loads = default_loads(spec, model)
        aug = augment_with_loads(model, self.loads)
        ell0 = np.asarray(self.loads.nominal, float)
        z0 = np.concatenate([x0, ell0])
        dt = spec.control_interval
        self.lin = linearize(aug, z0, u0, d0, dt)
        lin = self.lin
        self._x0, self._u0, self._d0, self._ell0 = x0, u0, d0, ell0
        self.A, self.B = lin.A[:nx, :nx], lin.B[:nx]
        # Steady-state effect of disturbances and loads (replaced entries of d carry none).
        self._E, self._G = lin.E[:nx], lin.A[:nx, nx:]
        # Tracked outputs and their set points.
        track = tuple(spec.comfort_target) if self.track is None else tuple(self.track)
        if not track:
            raise ValueError(f"controller {name!r}: plant {spec.name!r} has no comfort target; "
                             "pass track=")
        self._track_obs = np.array([spec.obs_index(t) for t in track])
        self._track_out = [list(model.output_names).index(t) for t in track]
        self.track_names = track
        self._target = self._targets(track, spec, lin)
        Ct, Dt = lin.C[self._track_out, :nx], lin.D[self._track_out]
        self._Ct, self._Dt = Ct, Dt
        self._Ft, self._Cl = lin.F[self._track_out], lin.C[self._track_out, nx:]
        if self.timing == "average":
            avg = linearize(aug, z0, u0, d0, dt, averaged=True)
            Mx, Mu = avg.C[self._track_out, :nx], avg.D[self._track_out]
        else:
            Mx, Mu = Ct @ self.A, Ct @ self.B + Dt
        self.A_aug, self.B_aug = integral_augmentation(self.A, self.B, Mx, Mu)
        # Weights.
        state_scale = (typical_scale(model.state_units) if self.max_state is None
                       else self._vector_option(self.max_state, nx, "max_state"))
        self._input_scale = self.input_fraction * (spec.high - spec.low)
        nt = len(track)
        slowest = np.max(np.abs(np.linalg.eigvals(self.A)))
        self.dominant_steps = -1.0 / np.log(min(slowest, 1 - 1e-12))   # time constant, steps
        out_scale = typical_scale([spec.observation_units[i] for i in self._track_obs])
        Qb, Rb = bryson_weights(state_scale, self._input_scale,
                                out_scale * max(self.dominant_steps, 1.0))
        # Designed weights get their own attributes: the options stay as given.
        Qx = weight_matrix(self.Q, nx, "Q", name)
        self.Q_state = Qb[:nx, :nx] if Qx is None else Qx
        self.R_input = Rb if self.R is None else weight_matrix(self.R, nu, "R", name)
        qi = (np.diag(Qb)[nx:] if self.q_integral is None
              else self._vector_option(self.q_integral, nt, "q_integral"))
        self.Q_aug = np.block([[self.Q_state, np.zeros((nx, nt))],
                               [np.zeros((nt, nx)), np.diag(qi)]])
        # Uncontrollable or unobservable linearisations are reported here, before any step.
        report = controllability((self.A_aug, self.B_aug),
                                 state_scale=np.concatenate([state_scale, out_scale]),
                                 input_scale=self._input_scale)
        if not report.full:
            states = list(model.state_names) + [f"∫{t}" for t in track]
            modes = ", ".join(f"{m:.4g} (mostly {states[int(s)]!r})" for m, s in
                              zip(report.deficient_modes, report.mode_states)) or "none found"
            raise ValueError(f"controller {name!r}: the linearisation of plant {spec.name!r} "
                             f"with integrators on {list(track)} is uncontrollable "
                             f"(rank {report.rank} of {report.n}); uncontrollable mode(s): "
                             f"{modes}")
        self.controllability = report
        self.K, self.riccati, self.closed_loop_poles = control.dlqr(self.A_aug, self.B_aug,
                                                                    self.Q_aug, self.R_input)
        self.K = np.asarray(self.K)
        self._Kx, self._Kq = self.K[:, :nx], self.K[:, nx:]
        self.estimator_ = self._build_estimator(spec, model)
        self._integral = np.zeros(nt)
        self._d_prev = None
        self.log = {"x_hat": [], "load_hat": [], "u_target": []}

    def _operating_point(self, model):
        return resolve_operating_point(model, self.operating_point, f"controller {self.name!r}")

    def _targets(self, track, spec, lin):
        if self.target is None:
            values = [spec.comfort_target.get(t, lin.y0[list(lin.output_names).index(t)])
                      for t in track]
        elif isinstance(self.target, dict):
            unknown = sorted(set(self.target) - set(track))
            if unknown:
                raise ValueError(f"controller {self.name!r}: targets {unknown} are not "
                                 f"tracked; tracked are {list(track)}")
            values = [self.target.get(t, spec.comfort_target.get(
                t, lin.y0[list(lin.output_names).index(t)])) for t in track]
        else:
            values = self.target
        return self._vector_option(values, len(track), "target")

    def _build_estimator(self, spec, model):
        est = build_estimator(self.estimator, self.estimator_options, spec, model,
                              loads=self.loads, timing=self.timing, owner=self.name)
        if est is None:
            self._sensors = sensor_outputs(model)
        return est

    # -------------------------------------------------------------------------- law
    def _estimate(self, obs, info):
        u_prev = np.asarray(info.get("previous_action", self.spec.nominal_action), float)
        d = np.asarray(info.get("disturbance", self._d0), float)
        first = self._d_prev is None
        est = self.estimator_
        if est is None:
            x_hat = self._x0.copy()
            x_hat[list(self.model.measured_states)] = obs[list(self._sensors)]
            ell = self._ell0.copy()
        elif first:
            x_hat, ell = est.initialize(obs, u_prev, d)
        else:
            x_hat, ell = est.update(obs, u_prev, self._d_prev)
        self._d_prev = d
        return x_hat, ell, d, u_prev, first

    def act(self, obs, info):
        spec = self.spec
        obs = np.asarray(obs, dtype=float)
        x_hat, ell, d, prev, first = self._estimate(obs, info)
        # Feedforward: the measured disturbances and the estimated loads, through the
        # steady-state target (deviations; replaced entries of d have zero columns in E).
        dd, dl = d - self._d0, ell - self._ell0
        forced = self._E @ dd + self._G @ dl
        need = self._target - (self.lin.y0[self._track_out] + self._Ft @ dd + self._Cl @ dl)
        dx_s, du_s = steady_state_target(self.A, self.B, self._Ct, self._Dt, forced, need,
                                         self._input_scale)
        feedforward = self._u0 + du_s - self._Kx @ (x_hat - self._x0 - dx_s)
        lo, hi = feasible_interval(spec, prev)
        error = np.zeros_like(self._integral) if first else obs[self._track_obs] - self._target
        trial = self._integral + error
        raw = feedforward - self._Kq @ trial
        limited = np.clip(raw, lo, hi)
        # Freeze an integrator channel whose increment pushes a held input further.
        held = np.sign(raw - limited)                            # +1 above hi, -1 below lo
        push = np.sign(-self._Kq * error[None, :])                # (nu, nt) effect of the step
        frozen = np.any((held[:, None] != 0) & (push == held[:, None]), axis=0)
        self._integral = np.where(frozen, self._integral, trial)
        action = np.clip(feedforward - self._Kq @ self._integral, lo, hi)
        self.log["x_hat"].append(x_hat)
        self.log["load_hat"].append(ell)
        self.log["u_target"].append(self._u0 + du_s)
        return action


class LQRKalmanController(LQRController):
    """:class:`LQRController` with the extended Kalman filter (``estimator="kalman"``)."""

    name = "lqr+kalman"
    estimator: ClassVar[str] = "kalman"     # fixed: not an option of this controller
