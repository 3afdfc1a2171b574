"""Where the linear MPC's prediction model comes from: one protocol, two sources.

The controller (:mod:`controllers.mpc.linear`) asks its ``model_source`` for a
:class:`PredictionModel` at every ``reset``: a linear model ``x⁺ = A x + B u + w_k``,
``y_k = C x_{k+s} + D u_k + v_k`` with a state it keeps up to date from the observations. Two
sources implement :class:`ModelSource`, each with its own options:

- :class:`LinearizationSource`: the plant's :class:`~plants.spec.PlantModel` with its
  unmeasured loads as constant states (:func:`~controllers.estimators.augment_with_loads`),
  linearised by :func:`~controllers.linearize.linearize` (exact zero-order hold; interval
  averages where the sensors report them, ``spec.observation_timing``); state and loads from
  an estimator (:mod:`controllers.estimators`).
- :class:`ARXSource`: a linear ARX model of the comfort and power observations
  (:mod:`controllers.mpc.arx`), needing no plant model; its state is the measured history. It
  is fitted on given data or identified online (:mod:`controllers.mpc.identification`).

A source is chosen with ``LinearMPCController(model_source=...)``: one of these objects, or
the name ``"linearization"`` or ``"arx"`` for the source with its default options, or
``"auto"`` (:func:`resolve_source`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Protocol, runtime_checkable

import numpy as np

from plants import checks

from ..estimators import augment_with_loads, build_estimator, default_loads, typical_scale
from ..linearize import controllability, linearize, resolve_operating_point, sensor_outputs
from .arx import ARXModel, arx_from_trajectory, check_orders

__all__ = ["ModelSource", "PredictionModel", "LinearizationSource", "ARXSource",
           "LinearizedModel", "ARXPredictor", "SOURCES", "check_source", "resolve_source"]


@runtime_checkable
class PredictionModel(Protocol):
    """What the linear MPC needs of its prediction model at run time.

    States and inputs are deviations from the model's origin ``x0`` (inside the source) and
    ``u0``; outputs are absolute, in their own units.

    Attributes
    ----------
    outputs : tuple of str
        Names of the modelled outputs (observation names).
    nx : int
        State dimension.
    state_scale : numpy.ndarray
        Typical deviation of each state, state units (the QP's scaling).
    u0 : numpy.ndarray
        Origin of the input deviations, action units (fixed for the episode, so the input
        bounds are constants of the QP).
    u_ref : numpy.ndarray
        The input that ``input_weight`` and ``R`` pull towards, action units.
    end_of_step : bool
        Outputs read the state at the end of each step (``s = 1``) instead of its start.
    varying : bool
        The matrices change every step (they become parameters of the QP).
    ready : bool
        False while the model is still to be identified online.
    """

    outputs: tuple
    nx: int
    state_scale: np.ndarray
    u0: np.ndarray
    u_ref: np.ndarray
    end_of_step: bool
    varying: bool
    ready: bool

    def update(self, obs, u_prev, d_prev, d_now) -> None:
        """Fold in the observation of the step just taken (``d_prev`` its disturbance, None
        before the first step; ``d_now`` the current one)."""

    def state(self) -> np.ndarray:
        """The current state, deviation from ``x0``, state units."""

    def forcing(self, d_forecast) -> tuple:
        """State forcing ``w_k`` (N, nx) and output offsets ``v_k`` (N, ny) for the
        disturbance forecast (N, nd), physical units."""

    def matrices(self) -> tuple:
        """``(A, B, C, D)`` at the current point, physical units."""

    def bias_forcing(self, bias, rows) -> np.ndarray:
        """What the output bias on the modelled outputs ``rows`` adds to the state forcing."""

    def estimates(self) -> dict:
        """Estimates to log this step (name to array)."""


@runtime_checkable
class ModelSource(Protocol):
    """Options of one kind of prediction model, and its factory.

    Attributes
    ----------
    kind : str
        Short name (``"linearization"``, ``"arx"``), in logs and error messages.
    needs_model : bool
        Whether :meth:`build` needs the plant's :class:`~plants.spec.PlantModel`.
    """

    kind: str
    needs_model: bool

    def build(self, spec, model, *, owner: str, outputs: tuple) -> PredictionModel:
        """The prediction model for plant ``spec`` (and its ``model``, or None).

        ``outputs`` are the observations the controller uses (comfort, tracked, power), for
        a source that models only some; ``owner`` names the controller in error messages.
        """


# --------------------------------------------------------------------- linearisation


@dataclass(frozen=True, eq=False)
class LinearizationSource:
    """The plant model linearised, with an estimator for its state and unmeasured loads.

    Parameters
    ----------
    operating_point : "current", None, "nominal", mapping or tuple, optional
        Linearisation point: ``"current"`` (default) relinearises every step at the estimate,
        the previous action and the current disturbance (both plants are bilinear in the flow,
        and the economic optimum lies far from the nominal point: the data center runs at
        3-5 kg/s instead of 7, where a fixed linearisation mispredicts the zone temperatures
        by tenths of a kelvin); the model's nominal point (None or ``"nominal"``), or
        ``{"x", "u", "d"}`` / ``(x, u, d)`` in model units fix it.
    estimator : {"observer", "kalman", None}, optional
        State and load estimator (default the reduced-order observer; None needs every state
        measured). The loads are held constant over the horizon; the measured disturbances
        follow ``info["forecast"]``.
    estimator_options : dict, optional
        Options of the estimator (:mod:`controllers.estimators`).
    """

    operating_point: Any = "current"
    estimator: str | None = "observer"
    estimator_options: dict | None = None

    kind: ClassVar[str] = "linearization"
    needs_model: ClassVar[bool] = True

    def __post_init__(self):
        op = self.operating_point
        if isinstance(op, str) and op not in ("current", "nominal"):
            raise ValueError(f"LinearizationSource: operating_point must be 'current', "
                             f"'nominal' (or None), a dict or (x, u, d); got {op!r}")

    def build(self, spec, model, *, owner, outputs=()) -> LinearizedModel:
        """The linearisation of ``model`` (its own outputs, all of them; ``outputs`` unused)."""
        return LinearizedModel(self, spec, model, owner)


class LinearizedModel:
    """The run-time model of :class:`LinearizationSource` (see :class:`PredictionModel`).

    Attributes
    ----------
    controllability : RankReport
        The rank test of the first linearisation (an uncontrollable one is an error).
    lin : DiscreteLinearModel
        The current linearisation of the model with its loads.
    x_hat, ell : numpy.ndarray
        Current state (model state units) and load estimates (load units).
    """

    def __init__(self, options: LinearizationSource, spec, model, owner: str):
        self.options, self.spec, self.model, self.owner = options, spec, model, owner
        self.timing = spec.observation_timing
        self.end_of_step = self.timing == "end"
        self.loads = default_loads(spec, model)
        self.aug = augment_with_loads(model, self.loads)
        self.nx = model.nx
        self.outputs = tuple(model.output_names)
        self.state_scale = typical_scale(model.state_units)
        # Input weights pull towards the model's nominal input.
        self.u_ref = model.u0
        self.current = options.operating_point == "current"
        self.varying = self.current
        x0, u0, d0 = resolve_operating_point(model, options.operating_point,
                                             f"controller {owner!r}")
        self._linearize(x0, np.asarray(self.loads.nominal, float), u0, d0)
        self._check_controllable()
        self.estimator = build_estimator(options.estimator, options.estimator_options, spec,
                                         model, loads=self.loads, timing=self.timing,
                                         owner=owner)
        if self.estimator is None:
            self._sensors = sensor_outputs(model)
        self.x_hat, self.ell = x0.copy(), self.ell0.copy()
        self.ready = True

    def _linearize(self, x0, ell0, u0, d0):
        nx = self.nx
        lin = linearize(self.aug, np.concatenate([x0, ell0]), u0, d0,
                        self.spec.control_interval, averaged=self.timing == "average")
        self.lin = lin
        # The decision variables stay relative to the first point's input (``u0``), so that
        # the bounds are constants of the QP; a relinearisation at another input
        # (``u_lin``) shifts the forcing instead.
        self.x0, self.ell0, self.u_lin, self.d0 = x0, ell0, u0, d0
        if not hasattr(self, "u0"):
            self.u0 = u0
        self.A, self.B = lin.A[:nx, :nx], lin.B[:nx]
        self.E, self.G, self.offset = lin.E[:nx], lin.A[:nx, nx:], lin.offset[:nx]
        self.C, self.Cl = lin.C[:, :nx], lin.C[:, nx:]
        self.D, self.F, self.y0 = lin.D, lin.F, lin.y0

    def _check_controllable(self):
        report = controllability((self.A, self.B), state_scale=self.state_scale,
                                 input_scale=self.spec.high - self.spec.low)
        self.controllability = report
        if not report.full:
            raise ValueError(f"controller {self.owner!r}: the linearisation of plant "
                             f"{self.spec.name!r} is {report.describe()} (states "
                             f"{list(self.model.state_names)})")

    def update(self, obs, u_prev, d_prev, d_now):
        """Fold in the observation of the step just taken; relinearise at the estimate when
        the operating point is ``"current"``."""
        est = self.estimator
        if est is None:
            self.x_hat = self.x0.copy() if not self.current else self.x_hat.copy()
            self.x_hat[list(self.model.measured_states)] = obs[list(self._sensors)]
        elif d_prev is None:
            self.x_hat, self.ell = est.initialize(obs, u_prev, d_now)
        else:
            self.x_hat, self.ell = est.update(obs, u_prev, d_prev)
        if self.current:
            self._linearize(self.x_hat, self.ell, u_prev, d_now)

    def state(self):
        return self.x_hat - self.x0

    def forcing(self, d_forecast):
        dd = d_forecast - self.d0
        dl = self.ell - self.ell0
        du = self.u0 - self.u_lin
        W = self.offset + dd @ self.E.T + self.G @ dl + self.B @ du
        V = self.y0 + dd @ self.F.T + self.Cl @ dl + self.D @ du
        return W, V

    def matrices(self):
        return self.A, self.B, self.C, self.D

    def bias_forcing(self, bias, rows):
        """The bias is an output disturbance here: it does not enter the state."""
        return np.zeros(self.nx)

    def estimates(self):
        return {"x_hat": self.x_hat.copy(), "load_hat": self.ell.copy()}


# ------------------------------------------------------------------------------ ARX


@dataclass(frozen=True, eq=False)
class ARXSource:
    """A linear ARX model of the observations: fitted on ``data``, or identified online.

    Parameters
    ----------
    data : pandas.DataFrame or ARXModel, optional
        A rollout trajectory to fit on (:func:`~controllers.mpc.arx.arx_from_trajectory`),
        e.g. of :func:`toolkit.calibration.random_safe_actions` played by
        :class:`~toolkit.calibration.ReplayController`, or a fitted model. None (default):
        identify online over ``warmup_steps`` (:mod:`controllers.mpc.identification`).
    orders : tuple of int, optional
        ``(na, nb, nd_lags)`` of the fit (default ``(2, 3, 2)``: two output lags, inputs at
        lags 0-2 and disturbances at lags 0-1; a second-order zone with interval-average
        sensors has exactly this form, and EnergyPlus answers a move one step later).
    outputs : sequence of str, optional
        Modelled observations; default the comfort outputs (of the controller's
        ``comfort_band`` when given), the tracked ones and the power observations.
    disturbances : sequence of int, optional
        Online identification only: entries of the disturbance vector to use; default
        those not in the plant's ``spec.unmeasured_disturbances`` (all where it declares
        none or no ``spec.disturbance_names``).
    warmup_steps : int, optional
        Online identification: steps of excitation before the fit, which uses the second
        half of them (the first lets the plant settle); default twenty times the number of
        coefficients per output.
    warmup : {"safe-exploration", "dither"}, optional
        Online identification: the excitation of the warm-up. The default
        (:mod:`controllers.exploration`: the plant's PID with a bounded excitation guarded to
        keep the zones inside the allowable envelope) excites the plant enough for a useful
        model on the official EnergyPlus building (the dither's small moves gave an ARX model
        that let the West room drift to 28 °C).
    excitation : float, optional
        Online identification with ``warmup="dither"``: the dither's largest step as a
        fraction of each input's rate limit (default 0.25: the zones stay within about 2 K of
        their set points on both plants; at 0.5 the single zone's air flow swings drive it
        30 °F off).
    """

    data: Any = None
    orders: tuple = (2, 3, 2)
    outputs: tuple | None = None
    disturbances: tuple | None = None
    warmup_steps: int | None = None
    warmup: str = "safe-exploration"
    excitation: float = 0.25

    kind: ClassVar[str] = "arx"
    needs_model: ClassVar[bool] = False

    def __post_init__(self):
        try:
            na, nb, nl = self.orders
        except (TypeError, ValueError):
            raise ValueError(f"ARXSource: orders must be (na, nb, nd_lags), got "
                             f"{self.orders!r}") from None
        object.__setattr__(self, "orders", check_orders(na, nb, nl))
        if self.warmup not in ("safe-exploration", "dither"):
            raise ValueError(f"ARXSource: warmup must be 'safe-exploration' or 'dither', got "
                             f"{self.warmup!r}")
        if self.warmup_steps is not None:
            checks.count(self.warmup_steps, "ARXSource: warmup_steps")
        checks.number(self.excitation, "ARXSource: excitation")

    def build(self, spec, model, *, owner, outputs=()) -> ARXPredictor:
        """The ARX model of ``outputs`` (or of ``self.outputs``); not ready until identified
        when there are no ``data``. ``model`` is not used."""
        outputs = tuple(outputs) if self.outputs is None else tuple(self.outputs)
        arx = self.data
        if arx is not None and not isinstance(arx, ARXModel):
            na, nb, nl = self.orders
            arx = arx_from_trajectory(arx, spec, outputs, na, nb, nl)
        return ARXPredictor(spec, arx, outputs, owner)


class ARXPredictor:
    """The run-time model of :class:`ARXSource`: the ARX model in state-space form
    (:meth:`~controllers.mpc.arx.ARXModel.to_state_space`), its state the measured history
    (see :class:`PredictionModel`).

    Attributes
    ----------
    arx : ARXModel or None
        The model in use (None until :meth:`set_model`; so are ``nx``, ``state_scale``,
        ``u0`` and ``u_ref``).
    """

    varying = False
    end_of_step = False                  # y_k depends on u_k: the averaged form

    def __init__(self, spec, arx: ARXModel | None, outputs: tuple, owner: str):
        self.spec, self.owner = spec, owner
        self.ready = False
        self.outputs = (arx.output_names if arx is not None and arx.output_names
                        else tuple(outputs))
        self._obs_idx = [spec.obs_index(n) for n in self.outputs]
        self._history = None
        # Until a model is set (online identification), there is no state space.
        self.arx = self.ss = self.nx = self.state_scale = self.u0 = self.u_ref = None
        if arx is not None:
            self.set_model(arx)

    def set_model(self, arx: ARXModel, history=None):
        """Use ``arx`` from now on; ``history`` ``(y, u, d)`` seeds the state
        (:meth:`seed_history`)."""
        name = self.owner
        if tuple(arx.output_names) and tuple(arx.output_names) != self.outputs:
            raise ValueError(f"controller {name!r}: the ARX model's outputs "
                             f"{list(arx.output_names)} differ from {list(self.outputs)}")
        if arx.nu != self.spec.n_act or arx.ny != len(self.outputs):
            raise ValueError(f"controller {name!r}: the ARX model has {arx.ny} outputs and "
                             f"{arx.nu} inputs; expected {len(self.outputs)} and "
                             f"{self.spec.n_act} (plant {self.spec.name!r})")
        self.arx = arx
        self.ss = ss = arx.to_state_space()
        self.nx = ss.A.shape[0]
        self.u0, self.d0, self.x0 = ss.u0, ss.d0, ss.x0
        # Input weights pull towards the data's mean input.
        self.u_ref = ss.u0
        # Typical magnitudes of the stacked history: the data's standard deviations.
        self.state_scale = np.concatenate([np.tile(arx.y_std, arx.na),
                                           np.tile(arx.u_std, arx.nb - 1),
                                           np.tile(arx.d_std, max(arx.nd_lags - 1, 0))])
        self._d_idx = (None if arx.disturbance_index is None
                       else list(arx.disturbance_index))
        if history is not None:
            self.seed_history(*history)
        self.ready = True

    def _d(self, d):
        d = np.asarray(d, float)
        return d if self._d_idx is None else d[..., self._d_idx]

    def seed_history(self, y, u, d):
        """Start the history from logged rows ``(T, ·)``, oldest first (observations in
        output order, absolute actions, full disturbance vectors)."""
        arx = self.arx
        self._history = {"y": list(np.asarray(y, float)[::-1][:arx.na]),
                         "u": list(np.asarray(u, float)[::-1][:arx.nb - 1]),
                         "d": list(np.asarray(d, float)[::-1][:max(arx.nd_lags - 1, 0)])}

    def update(self, obs, u_prev, d_prev, d_now):
        """Push ``y_{k-1}`` (this observation), ``u_{k-1}`` and ``d_{k-1}``."""
        y = np.asarray(obs, float)[self._obs_idx]
        if self._history is None:
            # No step yet: the first observation and the nominal action stand for the past.
            a = self.arx
            self.seed_history([y] * a.na, [u_prev] * a.nb, [d_now] * max(a.nd_lags, 1))
            return
        a, h = self.arx, self._history
        h["y"] = ([y] + h["y"])[:a.na]
        h["u"] = ([u_prev] + h["u"])[:a.nb - 1]
        h["d"] = ([d_prev] + h["d"])[:max(a.nd_lags - 1, 0)]

    def xi(self):
        """The state ``ξ_k`` from the history (absolute)."""
        h = self._history
        parts = h["y"] + h["u"] + [self._d(v) for v in h["d"]]
        return np.concatenate(parts)

    def state(self):
        return self.xi() - self.x0

    def forcing(self, d_forecast):
        dd = self._d(d_forecast) - self.d0
        W = self.ss.offset + dd @ self.ss.E.T
        V = self.ss.y0 + dd @ self.ss.F.T
        return W, V

    def matrices(self):
        return self.ss.A, self.ss.B, self.ss.C, self.ss.D

    def bias_forcing(self, bias, rows):
        """The bias is an equation error of the ARX model: it enters the newest output block
        of the history as well, so the predicted outputs feed it back as measured ones do."""
        w = np.zeros(self.nx)
        w[list(rows)] = bias
        return w

    def estimates(self):
        return {}


# ------------------------------------------------------------------------ choosing one

#: The sources ``model_source`` names, with their default options.
SOURCES = {"linearization": LinearizationSource, "arx": ARXSource}


def check_source(value, owner: str):
    """The ``model_source`` that ``value`` stands for, checked: ``"auto"``, a name of
    :data:`SOURCES`, a :class:`ModelSource`, or a mapping ``{"kind": name, **options}``
    (what a sweep's grid file or the command line can write, e.g. ``{"kind": "arx",
    "orders": [2, 3, 2]}``), built into that source. ValueError naming ``owner`` otherwise."""
    if isinstance(value, Mapping):
        options = dict(value)
        kind = options.pop("kind", None)
        if kind not in SOURCES:
            raise ValueError(f"controller {owner!r}: a model_source mapping needs 'kind', one "
                             f"of {list(SOURCES)}; got {value!r}")
        if "orders" in options and isinstance(options["orders"], list):
            options["orders"] = tuple(options["orders"])      # YAML and JSON give lists
        try:
            return SOURCES[kind](**options)
        except TypeError as exc:
            raise TypeError(f"controller {owner!r}: model_source {kind!r}: {exc}") from None
    named = isinstance(value, str)
    if (value == "auto" or value in SOURCES) if named else isinstance(value, ModelSource):
        return value
    raise ValueError(f"controller {owner!r}: model_source must be 'auto', "
                     f"{', '.join(repr(k) for k in SOURCES)}, a mapping with 'kind' or a "
                     f"source object (LinearizationSource(...), ARXSource(...)); got {value!r}")


def resolve_source(value, model) -> ModelSource:
    """The source object a ``model_source`` option stands for on a plant with ``model``.

    ``"auto"``: the linearisation when the plant gives a model, else an ARX model identified
    online (as on EnergyPlus); a name: that source with its default options.
    """
    if isinstance(value, str):
        if value == "auto":
            value = "linearization" if model is not None else "arx"
        return SOURCES[value]()
    return value
