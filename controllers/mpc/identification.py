"""Online identification of an ARX model: excite the plant safely, record, fit.

An :class:`~controllers.mpc.models.ARXSource` without data identifies its model in closed
loop. :class:`OnlineIdentification` runs the warm-up for the linear MPC: for the first
``warmup_steps`` it chooses the action itself, by default with ``safe-exploration``
(:mod:`controllers.exploration`: the plant's PID with a bounded excitation guarded to keep
the zones inside the allowable envelope), or with ``warmup="dither"``: the plant's PID
(:mod:`controllers.pid`) with a small dither on every input (a zero-mean random walk of steps
up to ``excitation`` × the rate limit), within the bounds and rate limits, so the zone stays
near its set point while the data excite the model. Then it fits the ARX model
(:func:`~controllers.mpc.arx.fit_arx`) on the second half of what it saw (the first lets the
plant settle from wherever the episode started) and hands it over with the history that
starts its state.
"""
from __future__ import annotations

import numpy as np

from plants.actions import feasible_interval

from ..exploration import SafeExplorationController
from ..pid import PIDController
from .arx import fit_arx

__all__ = ["OnlineIdentification"]


class OnlineIdentification:
    """The warm-up of an ARX model identified online.

    Parameters
    ----------
    options : ARXSource
        Its ``orders``, ``disturbances``, ``warmup_steps``, ``warmup`` and ``excitation``.
    outputs : tuple of str
        The observations the model predicts.
    spec : PlantSpec
        The plant.
    rng : numpy.random.Generator
        Draws the dither (the controller's generator).
    seed : int or None
        Seed of the exploring or PID controller.

    Attributes
    ----------
    arx : ARXModel or None
        The fitted model, once :meth:`record` has fitted it.
    history : tuple of numpy.ndarray or None
        ``(y, u, d)`` rows that start the model's state (oldest first), with the model.
    """

    def __init__(self, options, outputs, spec, rng, seed):
        self.options, self.outputs, self.spec, self.rng = options, tuple(outputs), spec, rng
        # The disturbances the fit may read: the options', else those a real building
        # measures (a sensorless load such as the single zone's Qo/Mo is left out, as the
        # offline fit does); None: every entry.
        self.disturbances = options.disturbances
        if self.disturbances is None and spec.unmeasured_disturbances and spec.disturbance_names:
            self.disturbances = tuple(i for i, n in enumerate(spec.disturbance_names)
                                      if n not in spec.unmeasured_disturbances)
        self.data = {"y": [], "u": [], "d": []}
        self.arx = self.history = None
        self._dither = np.zeros(spec.n_act)
        self._explorer = None
        if options.warmup == "safe-exploration" and spec.control_loops:
            self._explorer = SafeExplorationController()
            self._explorer.reset(spec, None, seed)
        # The dither rides on PID (or the nominal action without control loops).
        self._baseline = (PIDController() if spec.control_loops and self._explorer is None
                          else None)
        if self._baseline is not None:
            self._baseline.reset(spec, None, seed)
        self._scale = spec.high - spec.low

    def steps(self, nd: int) -> int:
        """Warm-up length in steps: ``warmup_steps``, else twenty times the number of
        coefficients per output (``nd`` entries in the disturbance vector)."""
        opts = self.options
        if opts.warmup_steps is not None:
            return int(opts.warmup_steps)
        na, nb, nl = opts.orders
        nd = nd if self.disturbances is None else len(self.disturbances)
        return 20 * (len(self.outputs) * na + self.spec.n_act * nb + nd * nl + 1)

    def record(self, obs, u_prev, d_prev, nd: int) -> bool:
        """Record the step just taken (``u_prev`` applied during it with disturbance
        ``d_prev``, None before the first step, and ``obs`` after it); fit the model once the
        warm-up is over. True when :attr:`arx` and :attr:`history` are ready."""
        data = self.data
        if d_prev is not None:
            data["y"].append(obs)
            data["u"].append(u_prev)
            data["d"].append(d_prev)
        if len(data["y"]) < self.steps(nd):
            return False
        spec, opts = self.spec, self.options
        idx = [spec.obs_index(n) for n in self.outputs]
        # Fit on the second half: the first lets the plant settle from wherever the episode
        # started (on EnergyPlus, the building's own warm-up state, East room near 27 °C),
        # which otherwise biases the fit (TVR 0.14 against 0.045 on the official building).
        first = len(data["y"]) // 2
        y, u, dist = (np.asarray(data[k])[first:] for k in ("y", "u", "d"))
        if self.disturbances is not None:
            dist = dist[:, list(self.disturbances)]
        na, nb, nl = opts.orders
        self.arx = fit_arx(y[:, idx], u, dist if nl else None, na, nb, nl,
                           output_names=self.outputs, input_names=spec.action_names,
                           disturbance_index=self.disturbances)
        # The last row is pushed by the model's regular update of this step.
        self.history = (y[:-1, idx], u[:-1], np.asarray(data["d"])[first:-1])
        return True

    def excite(self, obs, info, u_prev) -> np.ndarray:
        """The identification move: safe exploration, or the PID baseline plus a dither,
        within bounds and rate limits.

        The PID keeps the zone near its set point while the dither, a zero-mean random walk
        (``z ← 0.8 z + excitation · Δmax · U(-1, 1)`` per input), moves every input
        independently of the feedback; without control loops the dither rides on the nominal
        action.
        """
        spec = self.spec
        if self._explorer is not None:
            return np.asarray(self._explorer.act(obs, info), dtype=float)
        step_size = np.where(np.isfinite(spec.max_change), spec.max_change,
                             0.05 * self._scale)
        self._dither = 0.8 * self._dither + (self.rng.uniform(-1.0, 1.0, spec.n_act)
                                             * self.options.excitation * step_size)
        base = (self._baseline.act(obs, info) if self._baseline is not None
                else np.asarray(spec.nominal_action, float))
        return np.clip(base + self._dither, *feasible_interval(spec, u_prev))
