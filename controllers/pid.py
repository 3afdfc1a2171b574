"""PID feedback from each controlled temperature to its paired actuator, with anti-windup.

The pairing comes from the plant (``PlantSpec.control_loops``): on the data center each zone
temperature drives its loop's supply-air set point; on the single zone the zone temperature
drives the chilled-water flow. Actions that are in no loop are held at a fixed value (the
data center's supply flows at the paper's 7 kg/s).

The discrete law, per loop, with error ``e = y - target`` and the plant's sign ``s``::

    u = u_ff - s · (Kp·e + Ki·Σe + Kd·Δy)

Anti-windup by conditional integration: the integral does not grow while the output is held
by a bound or by the rate limit and the error pushes further into that limit. The output is
limited to the bounds and the rate limit itself, so the safety layer never has to intervene.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from plants.actions import feasible_interval

from .base import BaseController

__all__ = ["PIDController"]


class PIDController(BaseController):
    """Decentralised PID on the plant's control loops.

    Parameters
    ----------
    kp, ki, kd : float or array_like, optional
        Proportional, integral (per step) and derivative (per step) gains, one per loop or one
        for all; default the plant's ``spec.pid_gains`` (:class:`~plants.spec.PIDGains`).
    target : float or array_like, optional
        Set point of each controlled observation; default the spec's comfort target.
    fixed_action : array_like, optional
        Full action vector whose entries outside the loops are applied as they are; default
        ``spec.pid_gains.fixed`` (the plant's nominal action where that is None).
    """

    name = "pid"
    kp: ArrayLike | None = None
    ki: ArrayLike | None = None
    kd: ArrayLike | None = None
    target: ArrayLike | None = None
    fixed_action: ArrayLike | None = None

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        if not spec.control_loops:
            raise ValueError(f"plant {spec.name!r} declares no control loops for PID")
        gains = spec.pid_gains
        n = len(spec.control_loops)
        self._y = np.array([spec.obs_index(o) for o, _, _ in spec.control_loops])
        self._u = np.array([spec.action_index(a) for _, a, _ in spec.control_loops])
        self._sign = np.array([s for _, _, s in spec.control_loops], dtype=float)
        self._kp = self._vector_option(gains.kp if self.kp is None else self.kp, n, "kp")
        self._ki = self._vector_option(gains.ki if self.ki is None else self.ki, n, "ki")
        self._kd = self._vector_option(gains.kd if self.kd is None else self.kd, n, "kd")
        targets = [spec.comfort_target.get(o) for o, _, _ in spec.control_loops]
        if self.target is None and None in targets:
            raise ValueError(f"plant {spec.name!r} has no comfort target for every loop; "
                             "pass target=")
        self._target = self._vector_option(targets if self.target is None else self.target,
                                           n, "target")
        if self.fixed_action is None:
            fixed = [spec.nominal_action[i] if v is None else v
                     for i, v in enumerate(gains.fixed)]
        else:
            fixed = self.fixed_action
        self._base = self._vector_option(fixed, spec.n_act, "fixed_action")
        self._base = np.clip(self._base, spec.low, spec.high)
        self._ff = np.asarray(spec.nominal_action, dtype=float)[self._u]
        self._integral = np.zeros(n)
        self._last_y = None

    def act(self, obs, info):
        spec = self.spec
        y = np.asarray(obs, dtype=float)[self._y]
        e = y - self._target
        dy = np.zeros_like(y) if self._last_y is None else y - self._last_y
        self._last_y = y
        prev = np.asarray(info.get("previous_action", spec.nominal_action), dtype=float)
        lo, hi = (bound[self._u] for bound in feasible_interval(spec, prev))

        def law(integral):
            return self._ff - self._sign * (self._kp * e + self._ki * integral + self._kd * dy)

        trial = self._integral + e
        raw = law(trial)
        limited = np.clip(raw, lo, hi)
        # Integrate only where the output is free, or where integrating moves it off the limit.
        pushes_further = np.sign(raw - limited) == np.sign(-self._sign * self._ki * e)
        frozen = (raw != limited) & pushes_further
        self._integral = np.where(frozen, self._integral, trial)
        action = self._base.copy()
        action[self._u] = np.clip(law(self._integral), lo, hi)
        return action
