"""``safe-exploration``: bounded excitation around a stabilising PID, kept inside an envelope.

System identification in practice excites a plant *around* a controller that keeps it stable,
not with an open-loop random walk. This controller adds a bounded random excitation ``o`` (a
random walk or a PRBS) to the plant's PID action (:class:`~controllers.pid.PIDController`)::

    a = clip(a_pid + o, max(low, prev - Δ), min(high, prev + Δ))

where Δ is the rate limit, so bounds and rate limits hold by construction. A guard keeps every
controlled temperature inside an *envelope* (default: the plant's ``allowable_band``, the ASHRAE
class A1 allowable 15–32 °C inlet range on the data center):

- Each zone's headroom to either envelope edge is taken at the last observation and at its
  linear extrapolation ``lookahead_s`` ahead (15 min: one step of the data center, whose
  zone air moves with time constants of about 35 min, so the trend of the last step goes on
  through the next).
- Within ``2·margin`` of an edge the excitation that pushes the zone *towards that edge* is
  pulled back towards PID's action: multiplied by ``clip((d - margin) / margin, 0, 1)``, so it
  is gone at ``margin`` from the edge (counted in :attr:`guard_steps`). Excitation that pushes
  the zone away from the edge is left alone: pulling back a raised flow would heat the zone,
  because PID's set point has adapted to it.
- When a zone is outside the envelope or trending out of it, exploration stops: the
  excitation no longer moves, its outward part is dropped at once (within the rate limit)
  and its inward part is frozen, so PID acts, helped where the excitation helps, until every
  zone is back ``2·margin`` inside the envelope (counted in :attr:`fallback_steps`). A heat
  wave that PID cannot hold either thus ends in plain PID control; the controller never
  raises mid-run. A non-finite observation holds the previous action (a fallback step too).

Which inputs act on which zone, and in which direction, comes from the plant's
``spec.input_effects`` (data center: each zone's supply set point warms it, its supply flow
cools it, the other zone's inputs do not act on it). On a plant that declares none, a zone's
control-loop input has the loop's sign and every other input an unknown one, pulled back
near either edge.

Units follow the plant: the default envelope is ``spec.allowable_band`` where the plant has
one, else the A1 range in the comfort temperatures' unit (``degC``, ``degF`` or ``K``); the
default margin is 2 K (3.6 °F). The envelope must contain the comfort band and lie within the
plausible physical range of a conditioned room, :data:`PHYSICAL_RANGE_C` (5–45 °C: below
it coils freeze and condensation forms, above it equipment and people are harmed long before
any HVAC model stays valid).

Measured against ``random`` on the embedded data center: ``benchmarks/exploration.py``.

Example
-------
>>> import toolkit
>>> result = toolkit.rollout("datacenter", "safe-exploration", toolkit.Scenario(days=2))
>>> zones = result.trajectory[["T_west", "T_east"]]
>>> bool(((zones >= 15) & (zones <= 32)).all().all())
True
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike

from plants import checks
from plants.actions import delta_scale, feasible_interval

from .base import BaseController
from .options import option

__all__ = ["SafeExplorationController", "PHYSICAL_RANGE_C", "A1_ALLOWABLE_C"]

#: ASHRAE class A1 allowable inlet air range, °C (the default envelope where a plant has no
#: ``allowable_band``).
A1_ALLOWABLE_C = (15.0, 32.0)

#: Plausible range of a conditioned room's air, °C: an envelope must lie within it.
PHYSICAL_RANGE_C = (5.0, 45.0)

#: Default guard margin, K.
MARGIN_K = 2.0

# unit -> (scale, offset) from °C: value = scale * degC + offset; differences scale only
_UNITS = {"degC": (1.0, 0.0), "degF": (1.8, 32.0), "K": (1.0, 273.15)}

SIGNALS = ("walk", "prbs")


def _from_celsius(values, unit: str) -> tuple:
    scale, offset = _UNITS[unit]
    return tuple(scale * v + offset for v in values)


class SafeExplorationController(BaseController):
    """Bounded excitation around PID with an envelope guard (see the module docstring).

    Parameters
    ----------
    envelope : (float, float) or Mapping[str, (float, float)], optional
        Allowable ``(low, high)`` of every controlled temperature, or per temperature, in the
        observation's unit; default the plant's ``allowable_band``, else ASHRAE A1 (15–32 °C)
        in the plant's unit. Must contain the comfort band and lie within
        :data:`PHYSICAL_RANGE_C`.
    margin : float, optional
        Guard distance to the envelope's edge, temperature unit; the excitation is pulled
        back from ``2·margin`` and gone at ``margin``. Default 2 K (3.6 °F).
    amplitude : float or array_like
        Largest excitation per input as a share of its bound range ``high - low``, in
        [0, 1] (0.5: ±5 K on the supply set points, ±3.75 kg/s on the flows; PID's
        integral takes back part of the set-point excitation).
    step : float
        Largest move of a random-walk excitation per draw as a share of the rate limit, in
        (0, 1] (1.0).
    hold : int
        Steps each draw is held (1).
    signal : {"walk", "prbs"}
        ``"walk"``: a bounded random walk of the excitation; ``"prbs"``: every ``hold`` steps
        each input's excitation is ``±amplitude`` with a random sign.
    pid : Mapping, optional
        Options of the stabilising :class:`~controllers.pid.PIDController`.
    lookahead_s : float
        How far ahead the guard extrapolates each zone's trend, s (900: one step of the data
        center, whose zone air has time constants of about 35 min; about the single zone's
        14-min time constant).

    Attributes
    ----------
    guard_steps : int
        Steps of this episode in which the guard scaled the excitation down.
    fallback_steps : int
        Steps in which exploration had stopped and PID acted alone, or a non-finite
        observation held the previous action.
    fallback_counts : dict
        ``fallback_steps`` by kind, as :func:`toolkit.compare` reports them
        (``fallback_<kind>_steps``): ``"pid"`` (exploration stopped, PID alone) and
        ``"hold"`` (a non-finite observation: the previous action held).
    """

    name = "safe-exploration"
    envelope: tuple | Mapping | None = None
    margin: float | None = option(None, checks.number, strict=True)
    amplitude: ArrayLike = 0.5
    step: float = option(1.0, checks.fraction)
    hold: int = option(1, checks.count)
    signal: str = option("walk", checks.one_of(*SIGNALS))
    pid: dict | None = None
    lookahead_s: float = option(900.0, checks.number)

    def __post_init__(self):
        super().__post_init__()
        try:
            amp = np.asarray(self.amplitude, dtype=float)
        except (TypeError, ValueError):
            amp = np.array([np.nan])
        if amp.ndim > 1 or not np.all((amp >= 0.0) & (amp <= 1.0)):
            raise ValueError(f"controller {self.name!r}: amplitude must be a share of the "
                             f"bound range in [0, 1] (scalar or one per input), got "
                             f"{self.amplitude!r}")
        if self.pid is not None and not isinstance(self.pid, dict):
            raise ValueError(f"controller {self.name!r}: pid must be a dict of PID options, "
                             f"got {self.pid!r}")
        import controllers
        self._pid = controllers.make("pid", **(self.pid or {}))   # bad PID options fail now

    # ----------------------------------------------------------------- episode
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        self._zones = tuple(o for o, _, _ in spec.control_loops) or tuple(spec.comfort_band)
        if not self._zones:
            raise ValueError(f"controller {self.name!r}: plant {spec.name!r} has no "
                             "controlled temperatures to keep in an envelope")
        self._zone_idx = np.array([spec.obs_index(z) for z in self._zones])
        low, high, margins = [], [], []
        for zone in self._zones:
            lo, hi, margin = self._envelope_of(spec, zone)
            low.append(lo), high.append(hi), margins.append(margin)
        self._env_low, self._env_high = np.array(low), np.array(high)
        self._margin = np.array(margins)
        # effect of each input on each zone: +1 warms, -1 cools, 0 unknown, NaN none
        # the plant's declared effects; actions it does not list for a zone do not act on it
        effects = spec.input_effects
        self._sign = np.zeros((len(self._zones), spec.n_act))
        for z, zone in enumerate(self._zones):
            if effects:
                self._sign[z] = [effects.get(zone, {}).get(a, np.nan) for a in spec.action_names]
            for obs_name, act_name, sign in spec.control_loops:
                if obs_name == zone:
                    self._sign[z, spec.action_index(act_name)] = sign
        self._delta = delta_scale(spec)
        self._amp = self._vector_option(self.amplitude, spec.n_act, "amplitude") \
            * (spec.high - spec.low)
        self._pid.reset(spec, model, seed)
        self._pid_prev = np.asarray(spec.nominal_action, dtype=float).copy()
        self._offset = np.zeros(spec.n_act)
        self._move = np.zeros(spec.n_act)
        self._last_y = None
        self._k = 0
        self._exploring = True
        self.guard_steps = self.fallback_steps = self._held_steps = 0

    @property
    def fallback_counts(self) -> dict:
        """``{"pid", "hold": steps}`` since :meth:`reset` (see the class's attributes)."""
        return {"pid": self.fallback_steps - self._held_steps, "hold": self._held_steps}

    def _envelope_of(self, spec, zone: str) -> tuple[float, float, float]:
        """``(low, high, margin)`` for ``zone``, checked against the band and physics."""
        unit = spec.observation_units[spec.obs_index(zone)]
        if unit not in _UNITS and (self.envelope is None or self.margin is None):
            raise ValueError(f"controller {self.name!r}: {zone!r} is in {unit!r}, not one of "
                             f"{sorted(_UNITS)}; pass envelope= and margin=")
        if self.envelope is None:
            env = spec.allowable_band.get(zone) or _from_celsius(A1_ALLOWABLE_C, unit)
        elif isinstance(self.envelope, dict):
            if zone not in self.envelope:
                raise ValueError(f"controller {self.name!r}: envelope has no entry for "
                                 f"{zone!r} (it has {sorted(self.envelope)})")
            env = self.envelope[zone]
        else:
            env = self.envelope
        try:
            lo, hi = (float(v) for v in env)
        except (TypeError, ValueError):
            raise ValueError(f"controller {self.name!r}: envelope must be (low, high) or a "
                             f"mapping of them, got {env!r}") from None
        band = spec.comfort_band.get(zone)
        if band is not None and not (lo <= band[0] and band[1] <= hi):
            raise ValueError(f"controller {self.name!r}: envelope {(lo, hi)} of {zone!r} is "
                             f"narrower than the comfort band {band} ({unit}); it must "
                             "contain it")
        if unit in _UNITS:
            phys = _from_celsius(PHYSICAL_RANGE_C, unit)
            if not (phys[0] <= lo < hi <= phys[1]):
                raise ValueError(f"controller {self.name!r}: envelope {(lo, hi)} of {zone!r} "
                                 f"is outside the physical range {phys} ({unit}); it must "
                                 "lie within it")
        margin = MARGIN_K * _UNITS.get(unit, (1.0,))[0] if self.margin is None \
            else float(self.margin)
        return lo, hi, margin

    # ------------------------------------------------------------------- acting
    def act(self, obs, info):
        spec = self.spec
        prev = np.asarray(info.get("previous_action", spec.nominal_action), dtype=float)
        if prev.shape != (spec.n_act,) or not np.all(np.isfinite(prev)):
            prev = self._pid_prev.copy()
        obs = np.asarray(obs, dtype=float).reshape(-1)
        y = obs[self._zone_idx] if obs.shape == (spec.n_obs,) else np.full(len(self._zones),
                                                                           np.nan)
        self._k += 1
        if not np.all(np.isfinite(y)):
            self.fallback_steps += 1    # nothing to guard with: hold, do not feed PID a NaN
            self._held_steps += 1
            self._last_y = None
            return np.clip(prev, spec.low, spec.high)
        trend = np.zeros_like(y) if self._last_y is None else y - self._last_y
        self._last_y = y
        ahead = y + trend * (float(self.lookahead_s) / self.spec.control_interval)
        up = self._env_high - np.maximum(y, ahead)      # headroom to the upper edge
        down = np.minimum(y, ahead) - self._env_low     # and to the lower one
        # PID from its own previous output: its rate limit and anti-windup see its own path
        pid = np.asarray(self._pid.act(obs, dict(info, previous_action=self._pid_prev)),
                         dtype=float)
        self._pid_prev = pid
        if np.any(up < 0.0) or np.any(down < 0.0):
            self._exploring = False
        elif not self._exploring and np.all(np.minimum(up, down) >= 2.0 * self._margin):
            self._exploring = True
        if self._exploring:
            self._excite()
            self._offset *= self._pull_back(up, down)
            if np.any(np.minimum(up, down) < 2.0 * self._margin):
                self.guard_steps += 1
        else:
            self.fallback_steps += 1
            self._offset *= self._pull_back(np.where(up < 0, -np.inf, np.inf),
                                            np.where(down < 0, -np.inf, np.inf))
        lo, hi = feasible_interval(spec, prev)
        action = np.clip(pid + self._offset, lo, hi)
        # what was applied is the excitation now: a clipped move is not stored up
        self._offset = action - pid
        return action

    def _pull_back(self, up: np.ndarray, down: np.ndarray) -> np.ndarray:
        """Per-input factor in [0, 1] on the excitation, from each zone's headroom ``up`` to
        its upper and ``down`` to its lower edge: only what pushes a zone towards a near
        edge shrinks (an input of unknown direction towards either)."""
        g_up = np.clip((up - self._margin) / self._margin, 0.0, 1.0)[:, None]
        g_down = np.clip((down - self._margin) / self._margin, 0.0, 1.0)[:, None]
        push = self._sign * self._offset[None, :]       # > 0: warms the zone, < 0: cools it
        gain = np.where(push > 0, g_up, np.where(push < 0, g_down, 1.0))
        gain = np.where(self._sign == 0, np.minimum(g_up, g_down), gain)
        return np.where(np.isnan(self._sign), 1.0, gain).min(axis=0)

    def _excite(self) -> None:
        """Advance the excitation signal by one step (new draw every ``hold`` steps)."""
        new_draw = (self._k - 1) % self.hold == 0
        n = self.spec.n_act
        if self.signal == "prbs":
            if new_draw:
                self._offset = self._amp * self.rng.choice((-1.0, 1.0), n)
            return
        if new_draw:
            self._move = self.rng.uniform(-1.0, 1.0, n) * self.step * self._delta
        self._offset = np.clip(self._offset + self._move, -self._amp, self._amp)
