"""Discrete-time linear models of a :class:`~plants.spec.PlantModel`, and rank checks.

:func:`linearize` takes the casadi Jacobians of ``f`` and ``h`` at an operating point and holds
``u`` and ``d`` constant over each control interval (zero-order hold). The hold is *exact*: one
matrix exponential of the augmented generator ::

        d   [ x ]   [ A  B  E  f0  0 ] [ x ]
        --  [ u ] = [ 0  0  0  0   0 ] [ u ]      (u, d and the constant 1 are held)
        dt  [ d ]   [ 0  0  0  0   0 ] [ d ]
            [ 1 ]   [ 0  0  0  0   0 ] [ 1 ]
            [ z ]   [ I  0  0  0   0 ] [ z ]      (z integrates x: interval averages)

over one interval gives ``A_d = e^{A T}``, ``B_d``, ``E_d``, the drift of a non-equilibrium
point (``f0`` column) and, in the ``z`` rows, the *interval average* of the state, for plants
whose sensors report averages over the step (the data center).

:func:`controllability` and :func:`observability` report the rank of the Kalman matrices
(``control.ctrb`` / ``control.obsv``) on a scaled model, and name the deficient modes with the
Popov-Belevitch-Hautus test.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

import control

__all__ = ["DiscreteLinearModel", "ContinuousJacobians", "RankReport", "linearize",
           "continuous_jacobians", "jacobian_function", "controllability", "observability",
           "sensor_outputs", "resolve_operating_point"]


@dataclass(frozen=True)
class ContinuousJacobians:
    """Jacobians of a plant model at one point, per *model* time unit.

    Attributes
    ----------
    A, B, E : numpy.ndarray
        ``∂f/∂x`` (1/time unit), ``∂f/∂u`` and ``∂f/∂d`` (state unit per input or disturbance
        unit per time unit), shapes ``(nx, nx)``, ``(nx, nu)``, ``(nx, nd)``.
    C, D, F : numpy.ndarray
        ``∂h/∂x``, ``∂h/∂u``, ``∂h/∂d`` (output unit per state, input or disturbance unit).
    f0 : numpy.ndarray
        ``f(x, u, d)`` at the point, state units per time unit (zero at an equilibrium).
    y0 : numpy.ndarray
        ``h(x, u, d)`` at the point, output units.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    f0: np.ndarray
    y0: np.ndarray


@dataclass(frozen=True)
class DiscreteLinearModel:
    """``x⁺ = x0 + c + A δx + B δu + E δd`` and ``y = y0 + C δx + D δu + F δd``.

    Deviations are taken from the operating point: ``δx = x - x0``, ``δu = u - u0``,
    ``δd = d - d0``; ``u`` and ``d`` are held over the interval.

    Attributes
    ----------
    A, B, E : numpy.ndarray
        State transition (-), input (state unit per input unit) and disturbance (state unit
        per disturbance unit) matrices of one interval.
    C, D, F : numpy.ndarray
        Output matrices (output unit per state, input or disturbance unit). With
        ``averaged=True`` they map the state at the *start* of an interval, and the inputs held
        over it, to the outputs' average over that interval.
    offset : numpy.ndarray
        ``c``: the state's change over one interval when it starts at the operating point,
        state units; zero at an equilibrium.
    x0, u0, d0 : numpy.ndarray
        Operating point, in the model's state, input and disturbance units.
    y0 : numpy.ndarray
        Outputs for zero deviations (their interval average when ``averaged``), output units;
        ``h(x0, u0, d0)`` at an equilibrium.
    dt : float
        Sample time, s.
    averaged : bool
        Whether ``C, D, F, y0`` describe interval averages (else values at the sample instant).
    state_names, input_names, disturbance_names, output_names : tuple of str
        Names from the plant model.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F: np.ndarray
    offset: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    d0: np.ndarray
    y0: np.ndarray
    dt: float
    averaged: bool = False
    state_names: tuple = ()
    input_names: tuple = ()
    disturbance_names: tuple = ()
    output_names: tuple = ()

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def nd(self) -> int:
        return self.E.shape[1]

    def step(self, x, u, d) -> np.ndarray:
        """State after one interval from absolute ``x`` with absolute ``u``, ``d`` held."""
        return (self.x0 + self.offset + self.A @ (np.asarray(x, float) - self.x0)
                + self.B @ (np.asarray(u, float) - self.u0)
                + self.E @ (np.asarray(d, float) - self.d0))

    def output(self, x, u, d) -> np.ndarray:
        """Outputs (absolute) for absolute ``x``, ``u``, ``d`` (see ``averaged``)."""
        return (self.y0 + self.C @ (np.asarray(x, float) - self.x0)
                + self.D @ (np.asarray(u, float) - self.u0)
                + self.F @ (np.asarray(d, float) - self.d0))


def jacobian_function(model) -> ca.Function:
    """casadi function ``(x, u, d) -> (f, A, B, E, h, C, D, F)`` of a plant model.

    Built once per model by the estimators, which evaluate it every step.

    Parameters
    ----------
    model : PlantModel
        Plant model whose ``f`` and ``h`` are casadi functions of ``(x, u, d)``.
    """
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    d = ca.SX.sym("d", model.nd)
    f = model.f(x, u, d)
    h = model.h(x, u, d)
    return ca.Function("jacobians", [x, u, d],
                       [f, ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(f, d),
                        h, ca.jacobian(h, x), ca.jacobian(h, u), ca.jacobian(h, d)])


#: ``id(model) -> (model, jacobian_function(model))`` of the models linearised last: building
#: the symbolic Jacobians costs about 3 ms, evaluating them 0.1 ms, and the linear MPC
#: relinearises the same model every step. The model is held so that its id stays its own.
_JACOBIANS: dict[int, tuple[object, ca.Function]] = {}
_JACOBIANS_KEPT = 16


def _jacobians_of(model) -> ca.Function:
    """:func:`jacobian_function` of ``model``, built once per model object."""
    hit = _JACOBIANS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    function = jacobian_function(model)
    if len(_JACOBIANS) >= _JACOBIANS_KEPT:
        _JACOBIANS.pop(next(iter(_JACOBIANS)))           # the oldest
    _JACOBIANS[id(model)] = (model, function)
    return function


def _point(model, x, u, d):
    x, u, d = (np.asarray(v, dtype=float).ravel() for v in (x, u, d))
    for what, v, n in (("x", x, model.nx), ("u", u, model.nu), ("d", d, model.nd)):
        if v.shape != (n,):
            raise ValueError(f"operating point {what} must have {n} entries, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"operating point {what} has non-finite entries {v}")
    return x, u, d


def continuous_jacobians(model, x, u, d) -> ContinuousJacobians:
    """Jacobians of ``f`` and ``h`` of a plant model at ``(x, u, d)``.

    Parameters
    ----------
    model : PlantModel
        The plant model.
    x : array_like
        State, model state units (``model.state_units``).
    u : array_like
        Input, the plant's action units.
    d : array_like
        Disturbance, ``model.disturbance_units``.

    Returns
    -------
    ContinuousJacobians
        Per model time unit (``model.time_unit`` seconds).
    """
    x, u, d = _point(model, x, u, d)
    out = [np.asarray(v, dtype=float) for v in _jacobians_of(model)(x, u, d)]
    f0, A, B, E, y0, C, D, F = out
    return ContinuousJacobians(A=A, B=B, E=E, C=C, D=D, F=F, f0=f0.ravel(), y0=y0.ravel())


def linearize(model, x, u, d, dt, *, averaged: bool = False) -> DiscreteLinearModel:
    """Discrete-time linear model of a plant model around ``(x, u, d)``, exact zero-order hold.

    Parameters
    ----------
    model : PlantModel
        The plant model (casadi ``f`` per ``model.time_unit`` seconds, and ``h``).
    x : array_like
        Operating state, model state units.
    u : array_like
        Operating input, action units.
    d : array_like
        Operating disturbance, model disturbance units.
    dt : float
        Sample time, s (converted to model time units with ``model.time_unit``).
    averaged : bool, optional
        If True, ``C, D, F, y0`` give the outputs' average over the interval that starts at
        the sample (for sensors that report interval averages); default False, the value at
        the sample instant.

    Returns
    -------
    DiscreteLinearModel

    Notes
    -----
    The point need not be an equilibrium: its drift over one interval is ``offset``.
    """
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"sample time dt must be a positive number of seconds, got {dt!r}")
    x, u, d = _point(model, x, u, d)
    jac = continuous_jacobians(model, x, u, d)
    nx, nu, nd = model.nx, model.nu, model.nd
    T = float(dt) / float(model.time_unit)
    # Generator of [x; u; d; 1; z]: inputs and the drift are held, z integrates x.
    n_in = nu + nd + 1
    n = 2 * nx + n_in
    M = np.zeros((n, n))
    M[:nx, :nx] = jac.A
    M[:nx, nx:nx + n_in] = np.column_stack([jac.B, jac.E, jac.f0])
    M[nx + n_in:, :nx] = np.eye(nx)
    Phi = scipy.linalg.expm(M * T)
    held = slice(nx, nx + n_in)
    A = Phi[:nx, :nx]
    G = Phi[:nx, held]
    B, E, offset = G[:, :nu], G[:, nu:nu + nd], G[:, -1]
    C, D, F, y0 = jac.C, jac.D, jac.F, jac.y0
    if averaged:
        # Average state over the interval: (1/T)·z(T), with z(0) = 0.
        Zx = Phi[nx + n_in:, :nx] / T
        Zin = Phi[nx + n_in:, held] / T
        y0 = y0 + C @ Zin[:, -1]
        D = D + C @ Zin[:, :nu]
        F = F + C @ Zin[:, nu:nu + nd]
        C = C @ Zx
    return DiscreteLinearModel(A=A, B=B, E=E, C=C, D=D, F=F, offset=offset, x0=x, u0=u, d0=d,
                               y0=y0, dt=float(dt), averaged=bool(averaged),
                               state_names=tuple(model.state_names),
                               input_names=tuple(model.input_names),
                               disturbance_names=tuple(model.disturbance_names),
                               output_names=tuple(model.output_names))


def sensor_outputs(model, x=None, u=None, d=None) -> tuple:
    """Indices of the outputs that read one of ``model.measured_states`` directly.

    An output is a sensor of state ``i`` when its row of ``∂h/∂x`` is the unit vector ``e_i``
    and it does not depend on ``u`` or ``d``. Returned in the order of ``measured_states``.

    Parameters
    ----------
    model : PlantModel
        The plant model.
    x, u, d : array_like, optional
        Where to evaluate the Jacobians; default the model's nominal point.

    Raises
    ------
    ValueError
        If a measured state has no such output.
    """
    jac = continuous_jacobians(model, model.x0 if x is None else x,
                               model.u0 if u is None else u, model.d0 if d is None else d)
    found = []
    for i in model.measured_states:
        unit = np.zeros(model.nx)
        unit[i] = 1.0
        rows = [j for j in range(jac.C.shape[0])
                if np.allclose(jac.C[j], unit, atol=1e-12) and not np.any(jac.D[j])
                and not np.any(jac.F[j])]
        if not rows:
            raise ValueError(f"measured state {model.state_names[i]!r} has no output that "
                             "reads it directly")
        found.append(rows[0])
    return tuple(found)


# ------------------------------------------------------------------------------ rank checks


@dataclass(frozen=True)
class RankReport:
    """Result of :func:`controllability` or :func:`observability`.

    Attributes
    ----------
    property : str
        ``"controllable"`` or ``"observable"``.
    rank : int
        Numerical rank of the (scaled) Kalman controllability or observability matrix.
    n : int
        Number of states.
    deficient_modes : tuple of complex
        Eigenvalues of ``A`` that fail the PBH test (uncontrollable or unobservable modes).
    mode_states : tuple of str
        For each deficient mode, the state its eigenvector is mostly made of.
    """

    property: str
    rank: int
    n: int
    deficient_modes: tuple = ()
    mode_states: tuple = ()

    @property
    def full(self) -> bool:
        """True when the model has the property (full rank, no deficient mode)."""
        return self.rank == self.n and not self.deficient_modes

    def describe(self) -> str:
        """One line, e.g. ``"uncontrollable: rank 3 of 4; mode 0.368 (mostly 'x1')"``."""
        word = self.property if self.full else "un" + self.property
        text = f"{word}: rank {self.rank} of {self.n}"
        if self.deficient_modes:
            modes = ", ".join(f"{_fmt(l)} (mostly {s!r})"
                              for l, s in zip(self.deficient_modes, self.mode_states))
            text += f"; {'un' + self.property} mode(s) {modes}"
        return text


def _fmt(value: complex) -> str:
    value = complex(value)
    return f"{value.real:.4g}" if abs(value.imag) < 1e-12 else f"{value:.4g}"


def _scaled(A, M, scale_x, scale_m, left: bool):
    """``S⁻¹ A S`` and the scaled input (``left``) or output matrix, for numerical ranks."""
    sx = np.ones(A.shape[0]) if scale_x is None else np.asarray(scale_x, dtype=float)
    if left:        # input matrix: S_x⁻¹ B S_u
        sm = np.ones(M.shape[1]) if scale_m is None else np.asarray(scale_m, dtype=float)
        return A * sx[None, :] / sx[:, None], M * sm[None, :] / sx[:, None]
    sm = np.ones(M.shape[0]) if scale_m is None else np.asarray(scale_m, dtype=float)
    return A * sx[None, :] / sx[:, None], M * sx[None, :] / sm[:, None]


def _magnitude(values, n):
    """Default scale: the operating point's magnitude, 1 where it is zero or unknown."""
    if values is None:
        return np.ones(n)
    v = np.abs(np.asarray(values, dtype=float))
    return np.where(v > 0, v, 1.0)


def _rank(matrix, rtol):
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], np.finfo(float).tiny))) if s.size else 0


def _pbh(A, M, names, rtol, stack_rows: bool):
    """Eigenvalues λ of ``A`` where ``[A - λI, B]`` (or ``[A - λI; C]``) loses rank."""
    n = A.shape[0]
    lam, vecs = np.linalg.eig(A)
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(M, 2), 1.0)
    modes, states = [], []
    for k, l in enumerate(lam):
        shifted = A - l * np.eye(n)
        test = np.vstack([shifted, M]) if stack_rows else np.hstack([shifted, M])
        s = np.linalg.svd(test, compute_uv=False)
        if s[n - 1] <= rtol * scale:
            modes.append(complex(l) if abs(l.imag) > 0 else float(l.real))
            states.append(names[int(np.argmax(np.abs(vecs[:, k])))] if names else str(k))
    return tuple(modes), tuple(states)


def controllability(lin, *, inputs=None, state_scale=None, input_scale=None,
                    rtol: float = 1e-9) -> RankReport:
    """Is ``(A, B)`` of a linear model controllable?

    Parameters
    ----------
    lin : DiscreteLinearModel or tuple (A, B)
        The model.
    inputs : sequence of int, optional
        Columns of ``B`` that the controller uses; default all.
    state_scale, input_scale : array_like, optional
        Typical magnitude of each state and input (of all of ``B``'s columns), in their
        units; the test runs on the model scaled by them so that mixed units (°F next to
        lb/lb next to Btu/h) do not decide the numerical rank. Default: the magnitude of the
        operating point ``x0``, ``u0`` of a :class:`DiscreteLinearModel` (1 where it is zero),
        else 1.
    rtol : float, optional
        Singular values below ``rtol`` times the largest count as zero (dimensionless).

    Returns
    -------
    RankReport
    """
    A, B = (lin.A, lin.B) if hasattr(lin, "A") else lin
    A, B = np.atleast_2d(np.asarray(A, float)), np.asarray(B, float).reshape(len(A), -1)
    if state_scale is None:
        state_scale = _magnitude(getattr(lin, "x0", None), A.shape[0])
    if input_scale is None:
        input_scale = _magnitude(getattr(lin, "u0", None), B.shape[1])
    if inputs is not None:
        B = B[:, list(inputs)]
        if input_scale is not None:
            input_scale = np.asarray(input_scale, float)[list(inputs)]
    As, Bs = _scaled(A, B, state_scale, input_scale, left=True)
    names = getattr(lin, "state_names", ())
    modes, states = _pbh(As, Bs, names, rtol, stack_rows=False)
    return RankReport("controllable", _rank(control.ctrb(As, Bs), rtol), A.shape[0], modes,
                      states)


def observability(lin, measured=None, *, state_scale=None, output_scale=None,
                  rtol: float = 1e-9) -> RankReport:
    """Is ``(A, C)`` of a linear model observable from the ``measured`` outputs?

    Parameters
    ----------
    lin : DiscreteLinearModel or tuple (A, C)
        The model.
    measured : sequence of int, optional
        Rows of ``C`` that are measured; default all.
    state_scale, output_scale : array_like, optional
        Typical magnitude of each state and of each *measured* output; default the magnitude
        of ``x0`` and ``y0`` of a :class:`DiscreteLinearModel` (see :func:`controllability`).
    rtol : float, optional
        Relative singular-value threshold of the rank decisions (dimensionless).

    Returns
    -------
    RankReport
    """
    A, C = (lin.A, lin.C) if hasattr(lin, "A") else lin
    A, C = np.atleast_2d(np.asarray(A, float)), np.atleast_2d(np.asarray(C, float))
    if state_scale is None:
        state_scale = _magnitude(getattr(lin, "x0", None), A.shape[0])
    if output_scale is None:
        output_scale = _magnitude(getattr(lin, "y0", None), C.shape[0])
        output_scale = output_scale if measured is None else output_scale[list(measured)]
    if measured is not None:
        C = C[list(measured), :]
    As, Cs = _scaled(A, C, state_scale, output_scale, left=False)
    names = getattr(lin, "state_names", ())
    modes, states = _pbh(As, Cs, names, rtol, stack_rows=True)
    return RankReport("observable", _rank(control.obsv(As, Cs), rtol), A.shape[0], modes,
                      states)


def resolve_operating_point(model, point, owner: str = "controller"):
    """The ``(x, u, d)`` operating point a controller option names, as checked arrays.

    Parameters
    ----------
    model : PlantModel
        Supplies the nominal point and the sizes.
    point : None, str, dict or sequence
        ``None`` (or a string such as ``"nominal"``/``"current"``, resolved by the caller
        later): the model's nominal point; a dict with any of ``"x"``, ``"u"``, ``"d"``
        overriding the nominal values; or a sequence ``(x, u, d)``.
    owner : str
        Name used in error messages.
    """
    if point is None or isinstance(point, str):
        x, u, d = model.x0, model.u0, model.d0
    elif isinstance(point, dict):
        unknown = sorted(set(point) - {"x", "u", "d"})
        if unknown:
            raise ValueError(f"{owner}: operating_point keys are 'x', 'u', 'd'; got {unknown}")
        x, u, d = point.get("x", model.x0), point.get("u", model.u0), point.get("d", model.d0)
    else:
        x, u, d = point
    out = []
    for value, n, what in ((x, model.nx, "x"), (u, model.nu, "u"), (d, model.nd, "d")):
        arr = np.asarray(value, dtype=float).ravel()
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{owner}: operating_point {what} must be {n} finite numbers, "
                             f"got {value!r}")
        out.append(arr)
    return tuple(out)
