"""Linear ARX models fitted by least squares to logged plant data.

What a user has on a real building (and on EnergyPlus, which exposes no equations) is a log of
sensor readings, actuator commands and the measured weather: :func:`fit_arx` turns such a log
into a multi-output ARX model ::

    y_k = c + Σ_{i=1..na} A_i y_{k-i} + Σ_{j=0..nb-1} B_j u_{k-j}
            + Σ_{l=0..nd_lags-1} E_l d_{k-l}

by one least-squares solve (``numpy.linalg.lstsq``) on regressors scaled to unit standard
deviation. The input and disturbance lags start at 0 because of how :func:`toolkit.rollout`
logs a step: row ``k`` of a trajectory holds the observation *after* step ``k`` (an interval
average on the data center, the end-of-step value on the single zone), the action applied
*during* step ``k`` and that step's disturbance, so ``u_k`` and ``d_k`` act on ``y_k``.

:meth:`ARXModel.to_state_space` writes the model as a (non-minimal) state-space model whose
state is the regressor history, ``ξ_k = [y_{k-1}, ..., y_{k-na}, u_{k-1}, ..., u_{k-nb+1},
d_{k-1}, ..., d_{k-nd_lags+1}]``, as a :class:`~controllers.linearize.DiscreteLinearModel`
(``ξ⁺ = A ξ + B u + E d + ...`` and ``y_k = C ξ_k + D u_k + F d_k + ...``): the form the linear
MPC consumes from either model source.

:func:`arx_from_trajectory` fits a model to a rollout trajectory DataFrame (observation
columns, action columns, ``d_<disturbance>`` columns). By default it leaves out disturbances
a real building does not measure (``spec.unmeasured_disturbances``: the single zone's
sensible and moisture loads); the intercept ``c`` absorbs their mean.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..linearize import DiscreteLinearModel

__all__ = ["ARXModel", "fit_arx", "arx_from_trajectory", "default_arx_outputs",
           "check_orders"]


@dataclass(frozen=True)
class ARXModel:
    """A multi-output ARX model ``y_k = c + Σ A_i y_{k-i} + Σ B_j u_{k-j} + Σ E_l d_{k-l}``.

    Attributes
    ----------
    A : numpy.ndarray
        ``(na, ny, ny)``: ``A[i-1]`` multiplies ``y_{k-i}``, ``i = 1..na`` (-).
    B : numpy.ndarray
        ``(nb, ny, nu)``: ``B[j]`` multiplies ``u_{k-j}``, ``j = 0..nb-1`` (output unit per
        input unit).
    E : numpy.ndarray
        ``(nd_lags, ny, nd)``: ``E[l]`` multiplies ``d_{k-l}`` (output unit per disturbance
        unit); ``nd_lags = 0`` for a model without disturbances.
    c : numpy.ndarray
        ``(ny,)`` intercept, output units.
    residual_std : numpy.ndarray
        ``(ny,)`` standard deviation of the one-step residuals on the fitting data, output
        units.
    y_mean, u_mean, d_mean : numpy.ndarray
        Means of the fitting data (the default operating point of :meth:`to_state_space`).
    y_std, u_std, d_std : numpy.ndarray
        Standard deviations of the fitting data (1 where a signal was constant): typical
        magnitudes for scaling.
    output_names, input_names, disturbance_names : tuple of str
        Names of the signals, when known.
    disturbance_index : tuple of int or None
        Positions of the model's disturbances in the plant's disturbance vector (as
        ``info["disturbance"]`` orders them); None when the model uses the whole vector.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    c: np.ndarray
    residual_std: np.ndarray
    y_mean: np.ndarray
    u_mean: np.ndarray
    d_mean: np.ndarray
    y_std: np.ndarray
    u_std: np.ndarray
    d_std: np.ndarray
    output_names: tuple = ()
    input_names: tuple = ()
    disturbance_names: tuple = ()
    disturbance_index: tuple | None = None

    @property
    def na(self) -> int:
        return self.A.shape[0]

    @property
    def nb(self) -> int:
        return self.B.shape[0]

    @property
    def nd_lags(self) -> int:
        return self.E.shape[0]

    @property
    def ny(self) -> int:
        return self.c.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[2]

    @property
    def nd(self) -> int:
        return self.E.shape[2]

    @property
    def lag(self) -> int:
        """Samples of history a prediction needs (``max(na, nb - 1, nd_lags - 1)``)."""
        return max(self.na, self.nb - 1, self.nd_lags - 1)

    def predict(self, y_past, u_past, d_past=None) -> np.ndarray:
        """One-step prediction of ``y_k`` from its regressors.

        Parameters
        ----------
        y_past : array_like
            ``(na, ny)``: ``y_{k-1}, ..., y_{k-na}`` (most recent first), output units.
        u_past : array_like
            ``(nb, nu)``: ``u_k, u_{k-1}, ..., u_{k-nb+1}`` (most recent first), input units.
        d_past : array_like, optional
            ``(nd_lags, nd)``: ``d_k, ..., d_{k-nd_lags+1}``, disturbance units.

        Returns
        -------
        numpy.ndarray
            ``(ny,)``, output units.
        """
        y_past = np.asarray(y_past, float).reshape(self.na, self.ny)
        u_past = np.asarray(u_past, float).reshape(self.nb, self.nu)
        y = self.c + np.einsum("ipq,iq->p", self.A, y_past)
        y = y + np.einsum("jpq,jq->p", self.B, u_past)
        if self.nd_lags:
            d_past = np.asarray(d_past, float).reshape(self.nd_lags, self.nd)
            y = y + np.einsum("lpq,lq->p", self.E, d_past)
        return y

    def one_step(self, y, u, d=None) -> np.ndarray:
        """One-step-ahead predictions over a data set, from the measured regressors.

        Parameters
        ----------
        y, u, d : array_like
            ``(T, ny)``, ``(T, nu)`` and ``(T, nd)`` data, as for :func:`fit_arx`.

        Returns
        -------
        numpy.ndarray
            ``(T, ny)``; the first :attr:`lag` rows, which lack history, are NaN.
        """
        y, u, d = _as_data(y, u, d, self.nd_lags)
        phi = _regressors(y, u, d, self.na, self.nb, self.nd_lags)
        out = np.full(y.shape, np.nan)
        out[self.lag:] = phi @ self._theta() + self.c
        return out

    def simulate(self, y_init, u, d=None) -> np.ndarray:
        """Free-run (multi-step) simulation from initial outputs, fed inputs and disturbances.

        Parameters
        ----------
        y_init : array_like
            ``(lag, ny)``: the outputs before the first simulated step, oldest first (the
            last :attr:`lag` measured rows); only the last ``na`` are used.
        u : array_like
            ``(T, nu)`` inputs. The first ``nb - 1`` rows are history (already applied), as
            are the first ``nd_lags - 1`` rows of ``d``: outputs are simulated from row
            :attr:`lag` on.
        d : array_like, optional
            ``(T, nd)`` disturbances.

        Returns
        -------
        numpy.ndarray
            ``(T, ny)``: ``y_init`` in the first :attr:`lag` rows, then the simulation.
        """
        y_init = np.asarray(y_init, float).reshape(-1, self.ny)
        u = np.asarray(u, float).reshape(-1, self.nu)
        T, p = len(u), self.lag
        if len(y_init) < p:
            raise ValueError(f"simulate needs {p} initial output rows, got {len(y_init)}")
        d = None if self.nd_lags == 0 else np.asarray(d, float).reshape(T, self.nd)
        y = np.empty((T, self.ny))
        y[:p] = y_init[-p:] if p else y_init[:0]
        for k in range(p, T):
            d_past = None if d is None else d[k - self.nd_lags + 1:k + 1][::-1]
            y[k] = self.predict(y[k - self.na:k][::-1], u[k - self.nb + 1:k + 1][::-1], d_past)
        return y

    def _theta(self) -> np.ndarray:
        """Stacked coefficients, rows in regressor order (see :func:`_regressors`)."""
        blocks = [self.A[i].T for i in range(self.na)] + [self.B[j].T for j in range(self.nb)]
        blocks += [self.E[l].T for l in range(self.nd_lags)]
        return np.vstack(blocks)

    def state_dimension(self) -> int:
        """Size of the state of :meth:`to_state_space`."""
        return self.ny * self.na + self.nu * (self.nb - 1) + self.nd * max(self.nd_lags - 1, 0)

    def to_state_space(self, u0=None, d0=None) -> DiscreteLinearModel:
        """The model as ``ξ⁺ = x0 + offset + A δξ + B δu + E δd`` and
        ``y = y0 + C δξ + D δu + F δd`` (deviations from ``x0``, ``u0``, ``d0``).

        The state ``ξ_k`` stacks the regressor history (module docstring); the outputs are
        ``y_k`` with ``u_k`` and ``d_k`` fed through (``D = B_0``, ``F = E_0``), like the
        interval averages of :func:`~controllers.linearize.linearize` with ``averaged=True``.

        Parameters
        ----------
        u0, d0 : array_like, optional
            Operating input and disturbance; default the fitting data's means.

        Returns
        -------
        DiscreteLinearModel
            With ``averaged=True``, ``dt`` NaN (an ARX model has no sample time of its own)
            and ``x0`` the stacked means of the fitting data (``offset`` is the drift there).
        """
        ny, nu, nd, na, nb, nl = self.ny, self.nu, self.nd, self.na, self.nb, self.nd_lags
        u0 = self.u_mean if u0 is None else np.asarray(u0, float)
        d0 = self.d_mean if d0 is None else np.asarray(d0, float)
        ku, kd = nu * (nb - 1), nd * max(nl - 1, 0)
        n = ny * na + ku + kd
        C = np.zeros((ny, n))
        C[:, :ny * na] = np.hstack(list(self.A))
        C[:, ny * na:ny * na + ku] = np.hstack(list(self.B[1:])) if ku else C[:, :0]
        C[:, ny * na + ku:] = np.hstack(list(self.E[1:])) if kd else C[:, :0]
        D = self.B[0]
        F = self.E[0] if nl else np.zeros((ny, nd))
        A = np.zeros((n, n))
        B = np.zeros((n, nu))
        E = np.zeros((n, nd))
        A[:ny] = C                                   # the newest y block is the prediction
        B[:ny], E[:ny] = D, F
        A[ny:ny * na, :ny * (na - 1)] = np.eye(ny * (na - 1))       # shift the y history
        if ku:
            B[ny * na:ny * na + nu] = np.eye(nu)
            A[ny * na + nu:ny * na + ku, ny * na:ny * na + ku - nu] = np.eye(ku - nu)
        if kd:
            o = ny * na + ku
            E[o:o + nd] = np.eye(nd)
            A[o + nd:, o:n - nd] = np.eye(kd - nd)
        g = np.zeros(n)
        g[:ny] = self.c
        x0 = np.concatenate([np.tile(self.y_mean, na), np.tile(u0, nb - 1),
                             np.tile(d0, max(nl - 1, 0))])
        offset = A @ x0 + B @ u0 + E @ d0 + g - x0
        y0 = C @ x0 + D @ u0 + F @ d0 + self.c
        lag_names = [f"{s}[k-{i}]" for i in range(1, na + 1) for s in self._names("y")]
        lag_names += [f"{s}[k-{j}]" for j in range(1, nb) for s in self._names("u")]
        lag_names += [f"{s}[k-{l}]" for l in range(1, nl) for s in self._names("d")]
        return DiscreteLinearModel(A=A, B=B, E=E, C=C, D=D, F=F, offset=offset, x0=x0, u0=u0,
                                   d0=d0, y0=y0, dt=float("nan"), averaged=True,
                                   state_names=tuple(lag_names),
                                   input_names=tuple(self._names("u")),
                                   disturbance_names=tuple(self._names("d")),
                                   output_names=tuple(self._names("y")))

    def _names(self, which):
        names, n = {"y": (self.output_names, self.ny), "u": (self.input_names, self.nu),
                    "d": (self.disturbance_names, self.nd)}[which]
        return list(names) if len(names) == n else [f"{which}{i}" for i in range(n)]


def _as_data(y, u, d, nd_lags):
    y = np.asarray(y, float)
    y = y[:, None] if y.ndim == 1 else y
    u = np.asarray(u, float)
    u = u[:, None] if u.ndim == 1 else u
    T = len(y)
    if d is None:
        if nd_lags:
            raise ValueError("nd_lags > 0 needs disturbance data d")
        d = np.zeros((T, 0))
    d = np.asarray(d, float)
    d = d[:, None] if d.ndim == 1 else d
    if len(u) != T or len(d) != T:
        raise ValueError(f"y, u and d must have the same number of rows, got {len(y)}, "
                         f"{len(u)} and {len(d)}")
    for what, v in (("y", y), ("u", u), ("d", d)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"ARX data {what} has non-finite entries")
    return y, u, d


def _regressors(y, u, d, na, nb, nd_lags):
    """Rows ``[y_{k-1..k-na}, u_{k..k-nb+1}, d_{k..k-nd_lags+1}]`` for ``k = lag..T-1``."""
    T = len(y)
    p = max(na, nb - 1, nd_lags - 1)
    cols = [y[p - i:T - i] for i in range(1, na + 1)]
    cols += [u[p - j:T - j] for j in range(nb)]
    cols += [d[p - l:T - l] for l in range(nd_lags)]
    return np.hstack(cols)


def check_orders(na, nb, nd_lags):
    """``(na, nb, nd_lags)`` as integers; ValueError unless ``na, nb >= 1`` and
    ``nd_lags >= 0``."""
    for what, v, least in (("na", na, 1), ("nb", nb, 1), ("nd_lags", nd_lags, 0)):
        if int(v) != v or v < least:
            raise ValueError(f"ARX order {what} must be an integer >= {least}, got {v!r}")
    return int(na), int(nb), int(nd_lags)


def _std(v):
    s = v.std(axis=0) if len(v) else np.ones(v.shape[1])
    return np.where(s > 0, s, 1.0)


def fit_arx(y, u, d=None, na: int = 2, nb: int = 2, nd_lags: int = 1, *,
            intercept: bool = True, output_names=(), input_names=(), disturbance_names=(),
            disturbance_index=None) -> ARXModel:
    """Fit a multi-output ARX model by linear least squares.

    Parameters
    ----------
    y : array_like
        ``(T, ny)`` outputs, output units (row ``k``: the observation after step ``k``).
    u : array_like
        ``(T, nu)`` inputs applied during step ``k``, input units.
    d : array_like, optional
        ``(T, nd)`` disturbances of step ``k``, disturbance units; needed when
        ``nd_lags > 0``.
    na : int, optional
        Output lags ``1..na`` (default 2; at least 1).
    nb : int, optional
        Input lags ``0..nb-1`` (default 2; at least 1).
    nd_lags : int, optional
        Disturbance lags ``0..nd_lags-1`` (default 1; 0 for none).
    intercept : bool, optional
        Fit the constant ``c`` (default True); else ``c = 0``.
    output_names, input_names, disturbance_names : sequence of str, optional
        Signal names, kept on the model.
    disturbance_index : sequence of int, optional
        Positions of the disturbances in the plant's disturbance vector (see
        :class:`ARXModel`).

    Returns
    -------
    ARXModel

    Raises
    ------
    ValueError
        If the data are too short for the orders, or not finite.

    Notes
    -----
    Each regressor is centred and scaled to unit standard deviation before the solve (powers
    in W next to temperatures in °C), then the coefficients are mapped back; regressors that
    do not vary get coefficient 0 (the intercept holds their effect). The fit is the
    equation-error (one-step) fit: unbiased for noise-free data or white equation noise.
    """
    na, nb, nd_lags = check_orders(na, nb, nd_lags)
    y, u, d = _as_data(y, u, d, nd_lags)
    phi = _regressors(y, u, d, na, nb, nd_lags)
    target = y[max(na, nb - 1, nd_lags - 1):]
    n_par = phi.shape[1] + int(intercept)
    if len(target) < n_par:
        raise ValueError(f"ARX orders (na={na}, nb={nb}, nd_lags={nd_lags}) need at least "
                         f"{n_par} usable rows, the data give {len(target)}")
    mean = phi.mean(axis=0) if intercept else np.zeros(phi.shape[1])
    scale = _std(phi)
    # A regressor that does not vary (outdoor air held constant, say) carries nothing the
    # intercept does not; left in, its rounding noise would get a huge coefficient.
    varies = phi.std(axis=0) > 1e-9 * (np.abs(phi).max(axis=0) + 1e-300)
    if not intercept:
        varies |= np.any(phi != 0, axis=0)
    theta = np.zeros((phi.shape[1], y.shape[1]))
    theta_s, *_ = np.linalg.lstsq((phi[:, varies] - mean[varies]) / scale[varies],
                                  target - (target.mean(axis=0) if intercept else 0.0),
                                  rcond=None)
    theta[varies] = theta_s / scale[varies, None]
    c = (target.mean(axis=0) - mean @ theta) if intercept else np.zeros(y.shape[1])
    ny, nu, nd = y.shape[1], u.shape[1], d.shape[1]
    i = 0
    A = np.stack([theta[i + k * ny:i + (k + 1) * ny].T for k in range(na)])
    i += na * ny
    B = np.stack([theta[i + k * nu:i + (k + 1) * nu].T for k in range(nb)])
    i += nb * nu
    E = (np.stack([theta[i + k * nd:i + (k + 1) * nd].T for k in range(nd_lags)])
         if nd_lags else np.zeros((0, ny, nd)))
    residual = target - (phi @ theta + c)
    return ARXModel(A=A, B=B, E=E, c=c, residual_std=residual.std(axis=0),
                    y_mean=y.mean(axis=0), u_mean=u.mean(axis=0), d_mean=d.mean(axis=0),
                    y_std=_std(y), u_std=_std(u), d_std=_std(d),
                    output_names=tuple(output_names), input_names=tuple(input_names),
                    disturbance_names=tuple(disturbance_names),
                    disturbance_index=None if disturbance_index is None
                    else tuple(int(k) for k in disturbance_index))


def default_arx_outputs(spec) -> tuple:
    """The outputs an MPC needs: the comfort temperatures, then the power observations."""
    return tuple(spec.comfort_band) + tuple(p for p in spec.power_observations
                                            if p not in spec.comfort_band)


def arx_from_trajectory(traj, spec, outputs=None, na: int = 2, nb: int = 2,
                        nd_lags: int = 1, disturbances=None) -> ARXModel:
    """Fit an ARX model to a rollout trajectory.

    Parameters
    ----------
    traj : pandas.DataFrame
        ``toolkit.rollout(...).trajectory``: observation columns, the applied action columns
        and ``d_<name>`` disturbance columns, one row per step.
    spec : PlantSpec
        The plant's spec (names the observations and actions).
    outputs : sequence of str, optional
        Observations to model; default :func:`default_arx_outputs` (comfort temperatures and
        power observations).
    na, nb, nd_lags : int, optional
        Orders, see :func:`fit_arx`.
    disturbances : sequence of str, optional
        Disturbance names (without ``d_``) to use; default every ``d_`` column except the
        plant's ``spec.unmeasured_disturbances`` (no sensor of a real installation reads them;
        the linearisation source estimates them as loads instead).

    Returns
    -------
    ARXModel
        With names and ``disturbance_index`` (positions among the trajectory's ``d_``
        columns, which follow the plant's disturbance vector).
    """
    outputs = default_arx_outputs(spec) if outputs is None else tuple(outputs)
    missing = [c for c in list(outputs) + list(spec.action_names) if c not in traj.columns]
    if missing:
        raise ValueError(f"trajectory lacks columns {missing} for plant {spec.name!r}")
    all_d = [c[2:] for c in traj.columns if c.startswith("d_")]
    if disturbances is None:
        disturbances = [n for n in all_d if n not in spec.unmeasured_disturbances]
    unknown = [n for n in disturbances if n not in all_d]
    if unknown:
        raise ValueError(f"trajectory has no disturbance columns {['d_' + n for n in unknown]}; "
                         f"it has {['d_' + n for n in all_d]}")
    d = traj[[f"d_{n}" for n in disturbances]].to_numpy(float) if disturbances else None
    return fit_arx(traj[list(outputs)].to_numpy(float),
                   traj[list(spec.action_names)].to_numpy(float), d,
                   na, nb, nd_lags if disturbances else 0, output_names=outputs,
                   input_names=spec.action_names, disturbance_names=tuple(disturbances),
                   disturbance_index=[all_d.index(n) for n in disturbances])
