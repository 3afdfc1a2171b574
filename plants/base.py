"""Machinery shared by every plant: the gymnasium ``Env`` skeleton.

:class:`PlantEnv` owns what is the same for all plants: the episode clock, seeding, the
disturbance table drawn at ``reset``, checking actions (shape, NaN, bounds), the perfect
forecast handed to controllers, and refusing to return a non-finite observation. A concrete
plant supplies its :class:`~plants.spec.PlantSpec`, how it draws disturbances, its initial
state, one physics step and its casadi model.
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from . import checks
from .reward import RewardTerms
from .spec import PlantModel, PlantSpec

__all__ = ["PlantEnv", "StatePlant"]


class PlantEnv(gym.Env):
    """Base class of the toolkit's plants.

    Subclasses set ``plant_spec`` and ``disturbance_names`` and implement
    :meth:`_draw_disturbances`, :meth:`_initial_state`, :meth:`_observe_initial` and
    :meth:`_advance`. A simulator that keeps its state to itself (EnergyPlus) derives from
    this class directly; one whose state and physics the toolkit owns derives from
    :class:`StatePlant`, which adds the true state, the stored energy and the casadi model.

    Parameters
    ----------
    days : float
        Episode length in days; the episode is truncated after ``days * steps_per_day`` steps.
    start_day : int
        Day of the year (0 = 1 January) the episode starts at midnight.
    lookahead_steps : int
        Extra disturbance rows drawn beyond the episode so forecasts near its end are full.
    """

    metadata = {"render_modes": []}
    plant_spec: PlantSpec
    disturbance_names: tuple = ()
    #: True for plants with a symbolic model (:class:`StatePlant`).
    has_model: bool = False
    #: True for plants that can run a step on their own built-in control
    #: (:meth:`step_building_control`): ``_advance`` then gets ``None`` for the action and
    #: reports ``"applied_action"`` in its extra info.
    has_building_control: bool = False

    def __init__(self, *, days: float, start_day: int, lookahead_steps: int):
        super().__init__()
        checks.number(days, "days", strict=True)
        checks.count(start_day, "start_day", minimum=0)
        spec = self.plant_spec
        self.steps_per_day = int(round(86400.0 / spec.control_interval))
        self.n_steps = int(round(days * self.steps_per_day))
        if self.n_steps < 1:
            raise ValueError(f"days={days} is shorter than one control step")
        self.days = float(days)
        self.start_day = int(start_day)
        self.lookahead_steps = int(lookahead_steps)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (spec.n_obs,), np.float64)
        self.action_space = gym.spaces.Box(spec.low, spec.high, (spec.n_act,), np.float64)
        self._low, self._high = spec.action_low, spec.action_high
        self._k = 0
        self._d = None          # disturbance table, drawn at reset
        self._last_action = np.array(spec.nominal_action, dtype=float)

    # ----------------------------------------------------------------- to be provided by plants
    def _draw_disturbances(self, rng: np.random.Generator) -> np.ndarray:
        """Disturbance table of shape ``(n_steps + lookahead_steps, nd)``, one row per step."""
        raise NotImplementedError

    def _initial_state(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def _advance(self, action: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, float, dict]:
        """Integrate one control interval from ``self._x``; return (obs, reward, extra info)."""
        raise NotImplementedError

    def _observe_initial(self) -> np.ndarray:
        """Observation at reset (before any step)."""
        raise NotImplementedError

    def assumptions(self) -> dict:
        """The modelling assumptions a result on this plant rests on, ``{name: text}``
        (none declared by default)."""
        return {}

    def describe(self) -> str:
        """The spec's summary (:meth:`PlantSpec.describe`) and the plant's assumptions."""
        lines = [self.plant_spec.describe()]
        assumptions = self.assumptions()
        if assumptions:
            lines.append("assumptions:")
            lines += [f"  {name}: {text}" for name, text in assumptions.items()]
        return "\n".join(lines)

    def model(self, mismatch: float = 0.0, seed: int | None = None) -> PlantModel:
        """Plants that keep their state to themselves have no symbolic model."""
        raise NotImplementedError(
            f"{self.plant_spec.name} has no symbolic model; identify one from data (e.g. the "
            "linear-mpc ARX option, model_source='arx') or use a sibling plant's model as a "
            "belief")

    # ----------------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seeds every random draw of the episode (gymnasium convention).
        options : dict, optional
            ``"disturbance"``: a ``(nd,)`` vector held for the whole episode, or a full
            ``(n_steps + lookahead_steps, nd)`` table, replacing the drawn disturbances (step
            tests, identification experiments); ``"state"``: the initial state ``(nx,)``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        checks.reject_unknown_options("reset()", options, ("disturbance", "state"))
        self._k = 0
        self._d = self._draw_disturbances(self.np_random)
        if "disturbance" in options:
            self._d = self._override(options["disturbance"], self._d, "disturbance")
        self._x = self._initial_state(self.np_random)
        if "state" in options:
            if not self.has_model:
                raise ValueError(f"{self.plant_spec.name} keeps its state to itself; the "
                                 "reset option 'state' is not available")
            self._x = self._override(options["state"], self._x[None, :], "state")[0]
        self._last_action = np.array(self.plant_spec.nominal_action, dtype=float)
        obs = self._checked(self._observe_initial(), "reset")
        return obs, self._info({})

    def step(self, action):
        if self._d is None:
            raise RuntimeError(f"{self.plant_spec.name}: call reset() before step()")
        if self._k >= self.n_steps:
            raise RuntimeError(f"{self.plant_spec.name}: the episode ended after {self.n_steps} "
                               "steps; call reset() to start a new one")
        requested = self.check_action(action).tolist()
        # Actuators saturate at their bounds (plain floats: this is the hot path).
        clipped = [lo if v < lo else (hi if v > hi else v)
                   for v, lo, hi in zip(requested, self._low, self._high)]
        a = np.array(clipped)
        obs, reward, extra = self._advance(a, self._d[self._k])
        extra["saturated"] = clipped != requested
        return self._finish_step(a, obs, reward, extra)

    def step_building_control(self):
        """One step under the building's own control instead of an action.

        The plant's built-in supervisory control runs the step (for the data center: the
        EnergyPlus example's set-point managers, thermostats and VAV boxes); nothing is
        actuated. ``info["applied_action"]`` reports what that control did, in action units
        (it may lie outside the action bounds, which bind controllers, not the building).

        Raises
        ------
        NotImplementedError
            If the plant has no built-in control (:attr:`has_building_control` is False).
        """
        if not self.has_building_control:
            raise NotImplementedError(f"{self.plant_spec.name} has no built-in control; "
                                      "give it an action")
        if self._d is None:
            raise RuntimeError(f"{self.plant_spec.name}: call reset() before step()")
        if self._k >= self.n_steps:
            raise RuntimeError(f"{self.plant_spec.name}: the episode ended after {self.n_steps} "
                               "steps; call reset() to start a new one")
        obs, reward, extra = self._advance(None, self._d[self._k])
        extra["saturated"] = False
        return self._finish_step(np.asarray(extra["applied_action"], dtype=float), obs, reward,
                                 extra)

    def _finish_step(self, applied, obs, reward, extra):
        self._k += 1
        self._last_action = applied
        obs = self._checked(obs, f"step {self._k - 1}")
        # The reward's two parts, from the observation (what the plants' reward reads).
        terms = self.__dict__.get("_reward_terms")
        if terms is None:
            spec = self.plant_spec
            terms = self._reward_terms = (RewardTerms.from_spec(spec),
                                          [spec.obs_index(n) for n in spec.comfort_band],
                                          [spec.obs_index(n) for n in spec.power_observations])
        reward_terms, temps, powers = terms
        total = 0.0
        for i in powers:
            total += obs[i]
        extra["comfort_term"], extra["energy_term"] = reward_terms.terms(
            [obs[i] for i in temps], total)
        truncated = self._k >= self.n_steps
        return obs, float(reward), False, truncated, self._info(extra)

    # ------------------------------------------------------------------------ helpers
    def _override(self, value, current: np.ndarray, what: str) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 1 and arr.shape[0] == current.shape[1]:
            arr = np.broadcast_to(arr, current.shape).copy()
        if arr.shape != current.shape:
            raise ValueError(f"{self.plant_spec.name}: reset option {what!r} must have shape "
                             f"({current.shape[1]},) or {current.shape}, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{self.plant_spec.name}: reset option {what!r} has non-finite "
                             "values")
        return arr

    def check_action(self, action) -> np.ndarray:
        """Return ``action`` as a float array, or raise naming what is wrong with it."""
        spec = self.plant_spec
        a = spec.as_action(action)
        if not math.isfinite(a.sum()):      # NaN and inf propagate through the sum
            bad = [n for n, v in zip(spec.action_names, a) if not np.isfinite(v)]
            raise ValueError(f"{spec.name}: action has non-finite values for {bad}: {a}")
        return a

    def forecast(self, n_steps: int) -> np.ndarray:
        """Perfect forecast of the disturbances for the current step and the next ``n_steps - 1``.

        Returns an array of shape ``(n_steps, nd)`` in the model's disturbance units. Rows past
        the drawn table repeat its last row.
        """
        if self._d is None:
            raise RuntimeError("call reset() before forecast()")
        n_steps = int(n_steps)
        if n_steps <= 0:
            return np.empty((0, self._d.shape[1]))
        idx = np.minimum(np.arange(self._k, self._k + n_steps), len(self._d) - 1)
        return self._d[idx].copy()

    @property
    def step_index(self) -> int:
        """Number of steps taken in the current episode."""
        return self._k

    @property
    def time_s(self) -> float:
        """Seconds since midnight of 1 January at the start of the current step."""
        return self.start_day * 86400.0 + self._k * self.plant_spec.control_interval

    def _info(self, extra: dict) -> dict[str, Any]:
        t = self.time_s
        info = {"step": self._k, "time_s": t, "hour_of_day": (t % 86400.0) / 3600.0,
                "day_of_year": int(t // 86400.0),
                "disturbance": self._d[min(self._k, len(self._d) - 1)].copy(),
                "previous_action": self._last_action.copy()}
        info.update(extra)
        return info

    def _checked(self, obs: np.ndarray, where: str) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        if not math.isfinite(obs.sum()):
            bad = [n for n, v in zip(self.plant_spec.observation_names, obs) if not np.isfinite(v)]
            raise FloatingPointError(f"{self.plant_spec.name}: non-finite observation {bad} at "
                                     f"{where}; state {self._x}")
        return obs


class StatePlant(PlantEnv):
    """A plant whose true state and physics the toolkit owns.

    Subclasses also set ``state_names`` and implement :meth:`stored_energy` and :meth:`model`.
    """

    has_model = True
    state_names: tuple = ()

    @property
    def state(self) -> np.ndarray:
        """The plant's true state (a copy); controllers must not read it."""
        return np.array(self._x, dtype=float)

    def stored_energy(self) -> float:
        """Heat stored in the plant relative to its reference, J (energy-balance tests)."""
        raise NotImplementedError

    def model(self, mismatch: float = 0.0, seed: int | None = None) -> PlantModel:
        """The controller's casadi belief of the physics (see :class:`~plants.spec.PlantModel`)."""
        raise NotImplementedError
