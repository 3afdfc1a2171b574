"""A rollout's trajectory: the per-step record, its columns and their units.

:class:`TrajectoryRecorder` keeps what each :class:`~toolkit.loop.Step` gives in
preallocated arrays and turns them into the DataFrame :func:`toolkit.rollout` returns, one
row per step. Its columns: ``step``, ``time_s``, one column per observation (interval
averages over the step), per applied action, per requested action (``<name>_req``), per
action as the plant reports having applied it (``<name>_applied``), per plant signal
(``spec.signal_names``, NaN where the plant reported none), per disturbance (``d_<name>``),
``reward``, ``intervened``, ``decision_ms`` (``act`` wall time, ms) and ``phase``
(``"train"`` during the scenario's learning days, then ``"score"``).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from plants.spec import PlantSpec

__all__ = ["TrajectoryRecorder", "trajectory_units"]


class TrajectoryRecorder:
    """Per-step logs of one rollout.

    Parameters
    ----------
    spec : PlantSpec
    n_steps : int
        Steps at most.
    disturbance_names : sequence of str
        The plant's disturbances (``env.disturbance_names``), in ``info["disturbance"]``
        order.
    """

    def __init__(self, spec: PlantSpec, n_steps: int, disturbance_names):
        self.spec = spec
        self.disturbance_names = tuple(disturbance_names)
        n, n_act = n_steps, spec.n_act
        self.obs = np.empty((n, spec.n_obs))
        self.action = np.empty((n, n_act))
        self.requested = np.empty((n, n_act))
        self.applied = np.empty((n, n_act))
        self.signals = np.full((n, len(spec.signal_names)), np.nan)
        self.disturbance = np.empty((n, len(self.disturbance_names)))
        self.reward = np.empty(n)
        self.intervened = np.zeros(n, dtype=bool)
        self.decision_ms = np.empty(n)
        self.used = 0

    def record(self, step) -> None:
        """Keep one :class:`~toolkit.loop.Step`."""
        k = step.k
        self.applied[k] = step.next_info.get("applied_action", step.safe.action)
        signals = step.next_info.get("signals")
        if signals:
            self.signals[k] = [signals.get(nm, np.nan) for nm in self.spec.signal_names]
        self.obs[k] = step.next_obs
        self.action[k] = step.safe.action
        self.requested[k] = step.requested     # as asked, NaN included (shape already checked)
        self.disturbance[k] = step.info["disturbance"]
        self.reward[k] = step.reward
        self.intervened[k] = step.safe.intervened
        self.decision_ms[k] = step.decision_ms
        self.used = k + 1

    def frame(self, start_s: float, train_steps: int) -> pd.DataFrame:
        """The recorded steps as a DataFrame (see the module docstring).

        Parameters
        ----------
        start_s : float
            Time of the first step from the start of the year, s.
        train_steps : int
            Steps of the learning phase at the start.
        """
        used, spec = self.used, self.spec
        steps = np.arange(used)
        columns = {"step": steps, "time_s": start_s + steps * spec.control_interval}
        columns.update({nm: self.obs[:used, i] for i, nm in enumerate(spec.observation_names)})
        columns.update({nm: self.action[:used, i] for i, nm in enumerate(spec.action_names)})
        columns.update({f"{nm}_req": self.requested[:used, i]
                        for i, nm in enumerate(spec.action_names)})
        columns.update({f"{nm}_applied": self.applied[:used, i]
                        for i, nm in enumerate(spec.action_names)})
        columns.update({nm: self.signals[:used, i] for i, nm in enumerate(spec.signal_names)})
        columns.update({f"d_{nm}": self.disturbance[:used, i]
                        for i, nm in enumerate(self.disturbance_names)})
        columns.update(reward=self.reward[:used], intervened=self.intervened[:used],
                       decision_ms=self.decision_ms[:used])
        columns["phase"] = np.where(steps < train_steps, "train", "score")
        return pd.DataFrame(columns)


def trajectory_units(spec: PlantSpec, columns) -> dict:
    """The unit of each trajectory column in ``columns`` (``""`` where it has none or the
    plant does not say: labels, the phase, disturbances)."""
    units = {"step": "steps", "time_s": "s", "reward": "-", "intervened": "-",
             "decision_ms": "ms"}
    units.update(zip(spec.observation_names, spec.observation_units))
    units.update(zip(spec.signal_names, spec.signal_units))
    for name, unit in zip(spec.action_names, spec.action_units):
        units.update({name: unit, f"{name}_req": unit, f"{name}_applied": unit})
    return {c: units.get(c, "") for c in columns}
