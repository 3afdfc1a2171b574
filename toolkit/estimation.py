"""A state and load estimator on its own, run over a recorded trajectory (do-mpc's estimator
apart from its controller).

The LQR family and the linear MPC run an estimator inside them (:mod:`controllers.estimators`:
the reduced-order observer and the extended Kalman filter). :func:`estimate` runs one over the
steps of any rollout, whoever controlled it, so its estimates of the unmeasured states and
loads can be set against what the plant recorded (on the single zone the trajectory keeps the
true internal load ``d_Qo``, which no sensor reads and the estimator never sees).

>>> import plants, toolkit
>>> env = plants.make("single-zone", days=0.1)
>>> result = toolkit.rollout("single-zone", "pid", toolkit.Scenario(days=0.1))
>>> table = toolkit.estimate(result.trajectory, result.spec, env.model(), "kalman")
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from controllers.estimators import make_estimator
from plants.spec import PlantModel, PlantSpec

__all__ = ["estimate"]


def estimate(trajectory: pd.DataFrame, spec: PlantSpec, model: PlantModel,
             estimator: str = "kalman", **options) -> pd.DataFrame:
    """State and load estimates after each step of one rollout's trajectory.

    The estimator starts at the first recorded observation (with that step's action and
    disturbance) and folds in every later step: its observation, the action applied and the
    disturbance, of which it reads only the measured entries.

    Parameters
    ----------
    trajectory : pandas.DataFrame
        One rollout's steps (:attr:`toolkit.RolloutResult.trajectory`, or one rollout of
        :attr:`toolkit.Results.trajectories`), with the spec's observation, action and
        ``d_<disturbance>`` columns.
    spec : PlantSpec
        The plant's spec; it must name its disturbances (``spec.disturbance_names``).
    model : PlantModel
        The model the estimator runs on (``env.model()``; a perturbed one shows robustness).
    estimator : {"kalman", "observer"}
        :class:`~controllers.estimators.AugmentedKalmanFilter` or
        :class:`~controllers.estimators.ReducedOrderObserver`.
    **options
        The estimator's options.

    Returns
    -------
    pandas.DataFrame
        Indexed like ``trajectory``: ``step``, then one column per state
        (``model.state_names``, state units) and per load (the estimator's ``loads.names``,
        load units).

    Raises
    ------
    ValueError
        If the trajectory holds several rollouts, lacks a column, or the spec names no
        disturbances.
    """
    ids = [c for c in ("plant", "scenario", "controller") if c in trajectory]
    if ids and len(trajectory[ids].drop_duplicates()) > 1:
        raise ValueError("estimate() runs over one rollout; select one (plant, scenario, "
                         "controller) of the trajectories first")
    if not spec.disturbance_names:
        raise ValueError(f"plant {spec.name!r} names no disturbances (spec.disturbance_names)")
    columns = (list(spec.observation_names), list(spec.action_names),
               [f"d_{n}" for n in spec.disturbance_names])
    missing = [c for group in columns for c in group if c not in trajectory]
    if missing:
        raise ValueError(f"the trajectory lacks the columns {missing}")
    if len(trajectory) == 0:
        raise ValueError("the trajectory is empty")
    obs, act, dist = (trajectory[group].to_numpy(dtype=float) for group in columns)
    est = make_estimator(estimator, **options)
    est.reset(spec, model)
    rows = [np.concatenate(est.initialize(obs[0], act[0], dist[0]))]
    for k in range(1, len(trajectory)):
        rows.append(np.concatenate(est.update(obs[k], act[k], dist[k])))
    names = list(model.state_names) + list(est.loads.names)
    table = pd.DataFrame(np.array(rows), columns=names, index=trajectory.index)
    table.insert(0, "step", trajectory["step"].to_numpy() if "step" in trajectory
                 else np.arange(len(trajectory)))
    return table
