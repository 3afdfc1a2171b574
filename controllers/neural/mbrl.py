"""``mbrl``: the paper's Algorithm 1 — neural dynamics, random-shooting MPC, on-policy aggregation.

Everything happens online within one episode, through the controller protocol:

1. **Initial phase.** The default controller (``default``, ``safe-exploration``) acts for
   the first ``init_days`` days (paper: 65); every transition goes into the dataset.
2. **First training.** After the initial phase the LSTM-attention model
   (:class:`~controllers.neural.dynamics.DynamicsModel`) is trained for ``epochs`` epochs on
   the dataset's windows (days never crossed, gaps never crossed).
3. **MPC phase.** Every step :class:`~controllers.neural.shooting.ShootingMPC` plans from the
   last ``window`` states and actions and the first action of the best sequence is returned
   (absolute, inside the bounds and the rate limit). Transitions keep being aggregated into a
   FIFO of ``dataset_days`` days (whole oldest days dropped first), and the model is retrained
   every ``retrain_every_days`` days, keeping its weights and its Adam optimiser.

The state is the observation followed by the previous applied action (the observation is Zhang
et al., BuildSys '19, §5.1.2; the previous action joins it in the authors' code,
github.com/vermouth1992/mbrl-hvac), built with :func:`~controllers.neural.dynamics.make_states`.

Bad input
---------
A non-finite observation (sensor dropout), or one outside ``obs_range`` when that is given,
never reaches the network or the default controller: ``act`` holds the previous action,
counts ``sensor_faults`` and records ``phase="fault"`` in :attr:`MBRLController.log`. The
two transitions touching that observation are left out of the dataset, so no training
window contains it. Until ``window - 1`` clean transitions follow it the planner has no clean
history, and the default controller (kept warm on every clean step) acts instead, limited to
the rate limit around the previous action (``phase="recovering"``). A training run whose
loss turns non-finite keeps the last good weights (:func:`~controllers.neural.dynamics.train`
restores them) and counts ``training_failures``; if not one epoch of the first training
succeeded, the controller stays in the initial phase and tries again at the next retrain.

Example
-------
>>> import toolkit
>>> from controllers.neural.mbrl import MBRLController
>>> ctrl = MBRLController(init_steps=2 * 96, epochs=2, candidates=256, window=5,
...                       horizon=3, hidden=8, dataset_days=3, retrain_every_days=1)
>>> result = toolkit.rollout("datacenter", ctrl, toolkit.Scenario(city="SF", days=4))
>>> ctrl.trainings, result.train_env_steps
(3, 384)
"""
from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import numpy as np

from plants import checks
from plants.actions import feasible_interval
from plants.spec import PlantSpec

from ..base import BaseController
from ..options import option
from . import checkpoint as checkpoint_format
from .checkpoint import CheckpointError
from .dynamics import (READOUTS, ROLLOUT_KERNELS, DynamicsModel, WindowDataset, make_states,
                       resolve_device, train)
from .ensemble import DynamicsEnsemble, combine_reports
from .seeding import seeded
from .shooting import RewardTerms, ShootingMPC

__all__ = ["MBRLController", "CheckpointError"]


def _check_checkpoint_path(value, owner: str) -> None:
    """Refuse a ``checkpoint=`` that is not a writable file path (or None) before any work."""
    if value is None:
        return
    if not isinstance(value, (str, os.PathLike)):
        raise ValueError(f"controller {owner!r}: checkpoint must be a file path or None, "
                         f"got {value!r}")
    target = Path(value).expanduser().resolve()
    folder = target.parent
    if target.is_dir():
        raise ValueError(f"controller {owner!r}: checkpoint {target} is a folder; give the "
                         "file to write")
    if not folder.is_dir():
        raise ValueError(f"controller {owner!r}: checkpoint folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"controller {owner!r}: checkpoint folder {folder} is not writable")


class MBRLController(BaseController):
    """Model-based RL with on-policy data aggregation (the paper's Algorithm 1).

    Parameters
    ----------
    init_days : int
        Days of the default controller's data before the first training (paper: 65 days,
        6240 steps of 15 min on the data center).
    init_steps : int or None
        The same in steps; when given it replaces ``init_days`` (None: ``init_days`` whole
        days of the plant's steps).
    dataset_days : int
        FIFO capacity in days (paper: 120): when more than ``dataset_days`` days of steps are
        held, whole oldest days are dropped.
    retrain_every_days : int
        T: retrain after every this many days of steps following the first training (7).
    epochs : int
        M: epochs per (re)training (30).
    window : int
        W: steps of history the model sees (20).
    horizon : int
        H: planning horizon, steps (5); at most ``window``.
    candidates : int
        K: sampled sequences per decision (8192).
    hidden : int
        LSTM hidden size (32).
    readout : {"attention+last", "attention"}
        The dynamics model's readout (:class:`~controllers.neural.dynamics.DynamicsModel`):
        the attention sum joined with the last hidden state (default), or the paper's
        attention sum alone, which does not learn from exploratory data at the paper's
        training budget (see ``benchmarks/README.md``).
    gamma : float
        Discount of the planned return, in (0, 1] (0.95).
    default : str
        Registered controller that acts during the initial phase and collects the first data
        (built with :func:`controllers.make`). ``"safe-exploration"`` (default): bounded
        excitation of every input around PID, with every zone kept in the plant's allowable
        envelope (ASHRAE A1 15–32 °C on the data center; see
        :mod:`controllers.exploration` and ``benchmarks/exploration.py``). ``"random"``: the
        paper's random walk in the safety-aware action space, which covers the whole action
        range but drives the data center's zones above 35 °C in about half the steps. The
        building's own controller (``"pid"``) gives data in which the flows never move, and
        the planner then exploits what the model never saw (``benchmarks/README.md``).
    fallback : str
        Registered controller that acts while the planner has no clean history after a sensor
        fault (``"pid"``); it sees every clean step, so it is warm when needed. When it equals
        ``default`` one controller does both.
    device : str
        ``"auto"`` (CUDA when available, else CPU), ``"cpu"`` or ``"cuda"``.
    threads : int or None
        Torch threads this controller asks for (2, the target laptop's cores): the caller
        sets them around its work and restores them after (:func:`toolkit.rollout` does,
        :func:`toolkit.threads.torch_threads`); the controller itself sets none. ``None``:
        no request, torch's setting as the caller has it.
    method : str
        Rollout of the planner: ``"incremental"`` (exact, fast), ``"full"`` or ``"stateful"``.
    kernel : str
        How the incremental rollout runs: ``"auto"`` (numba's fused blocks on a CPU, torch on
        a GPU), ``"fused"`` or ``"torch"`` (:meth:`DynamicsModel.rollout`).
    obs_range : (array_like, array_like) or None
        Plausible ``(low, high)`` of every observation (NaN: no limit on that side); an
        observation outside it is a sensor fault like a non-finite one. ``None``: only
        non-finite values are faults.
    sampler : {"uniform", "cem"}
        How the planner draws its K sequences: the paper's i.i.d. uniform shooting, or the
        cross-entropy method (K split over ``cem_iterations`` rounds, each refitting a
        Gaussian in the delta space to the best ``elite_fraction``; see
        :class:`~controllers.neural.shooting.ShootingMPC`). Beyond the paper.
    cem_iterations : int
        CEM rounds per decision (3).
    elite_fraction : float
        Share of each CEM round kept as elites, in (0, 1] (0.1).
    ensemble : int
        Number of dynamics models (1: the paper's single model). Above 1, a
        :class:`~controllers.neural.ensemble.DynamicsEnsemble` of differently seeded members
        is trained on the same data and the planner scores every sequence pessimistically
        (``pessimism``). Beyond the paper.
    pessimism : {"worst", "mean-std", "mean"}
        Ensemble scoring: the worst member's return and violation, mean − κ·std, or the
        plain mean (not pessimistic).
    kappa : float
        κ of ``"mean-std"`` (1.0).
    bootstrap : bool
        Train each ensemble member on a bootstrap resample of the windows (False).
    comfort_bonus : float
        Weight of the reward's Gaussian comfort bonus in the planner's cost (1: the paper's
        reward; 0: energy against the comfort band, the economic objective of the linear MPC
        and the oracle). See :class:`~controllers.neural.shooting.RewardTerms`.
    band_margin : float
        The planner keeps the predicted zone temperatures this far (K) inside the comfort band,
        a margin for the model's errors (0: the paper's).
    cover_flow_demand : bool
        The planner treats a supply flow below the demand the plant declares
        (``spec.flow_demand_model``: the data center's server air, at the current CPU
        loading) as a band violation, so it plays sequences that cover it whenever one
        exists (default False, as the paper). Beyond the paper.
    checkpoint : str or os.PathLike or None
        File the controller writes itself to (:meth:`save`) every ``checkpoint_every_days``
        days of steps, at the start of ``act`` — a step boundary, so :meth:`load` gives a
        controller that continues exactly (``load(path, checkpoint=path)`` goes on writing
        there). ``None``: no automatic checkpoints.
    checkpoint_every_days : int
        Period of the automatic checkpoints, days (7).

    Attributes
    ----------
    train_env_steps : int
        Environment steps observed (every ``observe`` call, faulty ones included).
    trainings : int
        Training runs done.
    training_failures : int
        Training runs that hit a non-finite loss (last good weights kept).
    sensor_faults : int
        Steps whose observation was non-finite (previous action held).
    log : list of dict
        One entry per ``act``: ``step``, ``phase`` (``"initial"``, ``"mpc"``, ``"fault"``,
        ``"recovering"``), ``plan_cost`` (negative discounted return of the chosen sequence,
        NaN without a plan), ``violation`` (its predicted band violation), ``decision_ms``.
    reports : list of TrainReport
        What every training run did.
    """

    name = "mbrl"
    needs_model = False
    _warm_start = True           # CEM warm start from the last plan (DAgger labels: False)
    init_days: int = option(65, checks.count)
    init_steps: int | None = option(None, checks.count)
    dataset_days: int = option(120, checks.count)
    retrain_every_days: int = option(7, checks.count)
    epochs: int = option(30, checks.count)
    window: int = option(20, checks.count)
    horizon: int = option(5, checks.count)
    candidates: int = option(8192, checks.count)
    hidden: int = option(32, checks.count)
    readout: str = option("attention+last", checks.one_of(*READOUTS))
    gamma: float = option(0.95, checks.fraction)
    default: str = "safe-exploration"
    fallback: str = "pid"
    device: str = "auto"
    threads: int | None = option(2, checks.count, optional=True)
    method: str = option("incremental", checks.one_of("incremental", "full", "stateful"))
    kernel: str = option("auto", checks.one_of(*ROLLOUT_KERNELS))
    obs_range: tuple | None = None
    sampler: str = "uniform"
    cem_iterations: int = option(3, checks.count)
    elite_fraction: float = 0.1
    ensemble: int = option(1, checks.count)
    pessimism: str = "worst"
    kappa: float = 1.0
    bootstrap: bool = False
    comfort_bonus: float = 1.0
    band_margin: float = 0.0
    cover_flow_demand: bool = False
    checkpoint: str | os.PathLike | None = None
    checkpoint_every_days: int = option(7, checks.count)

    def __post_init__(self):
        super().__post_init__()
        owner = self.name
        if self.horizon > self.window:
            raise ValueError(f"controller {owner!r}: horizon ({self.horizon}) must not exceed "
                             f"window ({self.window})")
        import controllers
        for what in ("default", "fallback"):
            value = getattr(self, what)
            if not isinstance(value, str) or value not in controllers.names():
                raise ValueError(f"controller {owner!r}: {what} must be a registered "
                                 f"controller name, one of {controllers.names()}, "
                                 f"got {value!r}")
            if value == "mbrl" or controllers.controller_class(value) is type(self):
                raise ValueError(f"controller {owner!r}: {what} cannot be the mbrl controller")
        try:
            self._device = resolve_device(self.device)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"controller {owner!r}: device {self.device!r}: {exc}") from None
        if self.obs_range is not None:
            try:
                low, high = (np.asarray(v, dtype=float).reshape(-1) for v in self.obs_range)
            except (TypeError, ValueError):
                raise ValueError(f"controller {owner!r}: obs_range must be a (low, high) "
                                 f"pair, got {self.obs_range!r}") from None
            if low.shape != high.shape or np.any(low > high):
                raise ValueError(f"controller {owner!r}: obs_range needs low <= high of the "
                                 f"same length, got {self.obs_range!r}")
            self._obs_low = np.where(np.isnan(low), -np.inf, low)
            self._obs_high = np.where(np.isnan(high), np.inf, high)
        # a bad planner option fails here, not after 65 days of data collection
        self._check_planner_options()
        _check_checkpoint_path(self.checkpoint, owner)
        self.trained = False
        self.trainings = self.training_failures = self.sensor_faults = 0
        self.log: list = []
        self.reports: list = []

    # ------------------------------------------------------------- checkpoints
    #: Attributes :meth:`save` writes as weights and planner state, which :meth:`load` pours
    #: into freshly built objects instead of restoring them field by field.
    _REBUILT = ("net", "planner")
    #: Attributes a loaded controller recomputes rather than reads: the device (resolved on
    #: the loading machine); the options' attributes come from the saved ``options``.
    _NOT_SAVED = ("_device",)

    @classmethod
    def _not_saved(cls) -> set:
        """Names :meth:`save` leaves out (the options' own attributes included)."""
        return set(cls._NOT_SAVED) | set(cls.OPTIONS) | {"name"}

    def save(self, path) -> Path:
        """Write everything this controller has learned and holds to ``path``.

        The file holds the whole controller — options, counters, logs, the network's weights
        and Adam state, its normaliser, the FIFO dataset and history, the default and
        fallback controllers, every random generator's state, the planner's warm start — so
        :meth:`load` continues exactly where this one stands, bit for bit on the same
        machine and code version. Call it between steps (after ``observe``, before the next
        ``act``). The file is replaced atomically: a crash while writing leaves the previous
        checkpoint intact, and no temporary file.

        Format (:mod:`controllers.neural.checkpoint`, ``"hvac-toolkit/controller-checkpoint"``
        version 2): a zip of ``checkpoint.json`` (format name and version, the class, the
        controller's attributes as typed JSON values) and ``arrays.npz`` (every array and
        tensor, the weights included, as plain ``.npy`` arrays). Nothing in it is pickled,
        so loading runs no code from the file. Size: the weights with their Adam state (three
        times the weights), plus about 0.16 kB per step held in the FIFO (120 days: 1.9 MB),
        0.1 kB per logged step and, for ``mbrl-dagger``, 1 kB per label at ``window=20``
        (10 000 labels: 10 MB).

        Parameters
        ----------
        path : str or os.PathLike
            Checkpoint file; its folder must exist.

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        TypeError
            If an attribute cannot be stored (e.g. a default controller holding a plant
            model or a foreign object); the message says which.
        """
        encoder = checkpoint_format.Encoder()
        try:
            state = {name: encoder.encode(value, name)
                     for name, value in self._checkpoint_state().items()}
        except TypeError as exc:
            raise TypeError(f"controller {self.name!r}: cannot checkpoint {exc}") from None
        return checkpoint_format.write(path, checkpoint_format.qualified_name(type(self)),
                                       state, encoder.arrays)

    @classmethod
    def load(cls, path, checkpoint=None) -> "MBRLController":
        """A controller restored from a :meth:`save` file, ready for its next ``act``.

        Nothing from the file is executed: it is read as JSON and plain arrays, a controller
        is built from the saved options (and reset on the saved plant, when the saved one
        had been), and the saved state is checked against it — every attribute present and
        of the same type, arrays of the same shape, weights of the same names and shapes —
        before it replaces that fresh controller's.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save` (of this class or a subclass).
        checkpoint : str or os.PathLike or None
            Where the restored controller writes its automatic checkpoints (every saved
            ``checkpoint_every_days``); pass ``path`` to go on as before. Default None: no
            automatic checkpoints. The saved ``checkpoint=`` is not reused: it comes from
            the file, and a crafted file could aim it at any file of yours.

        Returns
        -------
        MBRLController
            Of the class named in the file.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        CheckpointError
            (a ``ValueError``) If the file is not a checkpoint of this class in format
            version 2: not a zip of ``checkpoint.json`` and ``arrays.npz`` (a pickle, an
            older pickled checkpoint, a truncated file), another format name or version,
            an unknown class, missing or unknown entries, values of the wrong type or shape.
            The message names the file and the fault.
        ValueError
            If ``checkpoint`` is a folder or in a missing or unwritable folder.
        """
        path = Path(path)
        _check_checkpoint_path(checkpoint, cls.name)
        class_name, saved, arrays = checkpoint_format.read(path)
        found = checkpoint_format.controller_class(class_name)
        if found is None or not issubclass(found, cls):
            raise CheckpointError(f"{path} is not a {cls.__name__} checkpoint "
                                  f"(found {class_name!r})")
        decoder = checkpoint_format.Decoder(arrays, path)
        state = decoder.decode_state(saved)
        ctrl = found._fresh(state, path, checkpoint)
        checkpoint_format.check_attributes(path, state, ctrl, not_saved=found._not_saved(),
                                           rebuilt=found._REBUILT)
        ctrl._restore_state(state, path)
        decoder.finish()
        return ctrl

    def _checkpoint_state(self) -> dict:
        """The attributes :meth:`save` writes: as they are, but the network as weights and
        the planner as its changing state."""
        state = {k: v for k, v in vars(self).items() if k not in self._not_saved()}
        if "net" in state:                      # reset() has run
            state["net"] = checkpoint_format.module_state(self.net)
            state["planner"] = None if self.planner is None else self.planner.get_state()
        return state

    @classmethod
    def _fresh(cls, state: dict, path, checkpoint) -> "MBRLController":
        """A new controller of the saved options (``checkpoint=`` replaced), reset on the
        saved plant when the saved one had been: the frame :meth:`_restore_state` fills."""
        options, spec = state.get("options"), state.get("spec")
        if type(options) is not dict or not (spec is None or isinstance(spec, PlantSpec)):
            raise CheckpointError(f"checkpoint {path}: needs the options (a dict) and the "
                                  "plant spec (or null)")
        options = {k: v for k, v in options.items() if k != "checkpoint"}
        if checkpoint is not None:
            options["checkpoint"] = checkpoint
        try:
            ctrl = cls(**options)
            if spec is not None:
                ctrl.reset(spec, None, state.get("_seed"))
        except Exception as exc:     # whatever the saved options make our code raise
            raise CheckpointError(f"checkpoint {path}: its options and plant do not make a "
                                  f"{cls.__name__}: {type(exc).__name__}: {exc}") from exc
        return ctrl

    def _restore_state(self, state: dict, path) -> None:
        """Replace this fresh controller's attributes with the checked saved ``state``
        (but its options, which it was built from)."""
        rebuilt = {k: state.pop(k) for k in self._REBUILT if k in state}
        vars(self).update({k: v for k, v in state.items() if k != "options"})
        if "net" not in rebuilt:                # saved before its first reset
            return
        checkpoint_format.load_module_state(self.net, rebuilt["net"], path, "net")
        self.planner = None
        if rebuilt["planner"] is not None:
            self.planner = self._build_planner()
            try:
                self.planner.set_state(rebuilt["planner"])
            except ValueError as exc:
                raise CheckpointError(f"checkpoint {path}: planner: {exc}") from None

    # ----------------------------------------------------------------- episode
    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        import controllers
        steps_per_day = spec.steps_per_day
        if abs(steps_per_day - round(steps_per_day)) > 1e-9:
            raise ValueError(f"controller {self.name!r}: plant {spec.name!r} has a control "
                             f"interval of {spec.control_interval} s, not a divisor of a day")
        self.steps_per_day = int(round(steps_per_day))
        self._seed = int(self.rng.integers(2**31 - 1)) if seed is None else int(seed)
        # the band margin must fit this plant's band, and the demand exist: fail now, not
        # after the initial phase
        self._reward(spec)
        self._flow_demand(spec)
        self._default = controllers.make(self.default)
        self._fallback = (self._default if self.fallback == self.default
                          else controllers.make(self.fallback))
        for what, ctrl in (("default", self._default), ("fallback", self._fallback)):
            if getattr(ctrl, "needs_model", True) and model is None:
                raise ValueError(f"controller {self.name!r}: {what} controller {ctrl.name!r} "
                                 f"needs a plant model, which mbrl does not ask for")
        self._default.reset(spec, model, self._seed)
        if self._fallback is not self._default:
            self._fallback.reset(spec, model, self._seed)
        n_obs, n_act = spec.n_obs, spec.n_act
        self._n_obs, self._n_act = n_obs, n_act
        if self.obs_range is not None and self._obs_low.shape != (n_obs,):
            raise ValueError(f"controller {self.name!r}: obs_range has "
                             f"{self._obs_low.size} entries, plant {spec.name!r} has "
                             f"{n_obs} observations")
        with seeded(self._seed, self._device):
            if self.ensemble > 1:
                self.net = DynamicsEnsemble(n_obs + n_act, n_act, members=self.ensemble,
                                            hidden=self.hidden, device=str(self._device),
                                            seed=self._seed, bootstrap=bool(self.bootstrap),
                                            readout=self.readout)
            else:
                self.net = DynamicsModel(n_obs + n_act, n_act, hidden=self.hidden,
                                         device=str(self._device), readout=self.readout)
        self.planner = None
        self.trained = False
        self.trainings = self.training_failures = self.sensor_faults = 0
        self.train_env_steps = 0
        self.log = []
        self.reports = []
        # dataset: clean transitions (step, day, obs, previous action, action, next obs)
        self._data: deque = deque()
        self._history: deque = deque(maxlen=self.window)   # (step, state, action), contiguous
        self._steps = 0                                       # observe() calls this episode
        self._next_train = (self.init_days * self.steps_per_day if self.init_steps is None
                            else self.init_steps)
        self._retrain_steps = self.retrain_every_days * self.steps_per_day
        self._last_action = np.asarray(spec.nominal_action, dtype=float).copy()
        self._act_prev = None          # previous action seen by act() for the current step
        self._saved_at = None          # step of the last automatic checkpoint

    # ------------------------------------------------------------------- acting
    def act(self, obs, info):
        if (self.checkpoint is not None and self._steps > 0
                and self._steps % (self.checkpoint_every_days * self.steps_per_day) == 0
                and self._saved_at != self._steps):
            self._saved_at = self._steps
            self.save(self.checkpoint)
        t0 = time.perf_counter()
        spec = self.spec
        obs = np.asarray(obs, dtype=float).reshape(-1)
        prev = np.asarray(info.get("previous_action", self._last_action),
                          dtype=float).reshape(-1)
        if prev.shape != (self._n_act,) or not np.all(np.isfinite(prev)):
            prev = self._last_action.copy()
        self._act_prev = prev
        entry = self._new_entry()
        if not self._valid(obs):
            self.sensor_faults += 1
            entry["phase"] = "fault"
            action = prev.copy()
        else:
            # The fallback sees every clean step, so it is warm when needed.
            fallback = np.asarray(self._fallback.act(obs, info), dtype=float)
            history = self._clean_history()
            if not self.trained:
                action = (fallback if self._fallback is self._default
                          else np.asarray(self._default.act(obs, info), dtype=float))
            else:
                lo, hi = feasible_interval(spec, prev)
                if history is None:
                    # the fallback may sit far from the planner's last action (PID's fixed
                    # flows): move towards it within the rate limit
                    entry["phase"] = "recovering"
                    action = np.clip(fallback, lo, hi)
                else:
                    hs, ha = history
                    state = np.concatenate([obs, prev])
                    if self.planner.flow_demand is not None:
                        d = np.asarray(info["disturbance"], dtype=float)
                        self.planner.load = d[list(self.planner.flow_demand.load_index)]
                    action = self._decide(hs, ha, state, prev, lo, hi, entry)
        entry["decision_ms"] = (time.perf_counter() - t0) * 1e3
        self.log.append(entry)
        return action

    def _new_entry(self) -> dict:
        """This step's log entry, before anything is decided."""
        return {"step": self._steps, "phase": "initial", "plan_cost": float("nan"),
                "violation": float("nan")}

    def _decide(self, hs, ha, state, prev, lo, hi, entry) -> np.ndarray:
        """The trained controller's action from a clean history (subclasses change this)."""
        plan = self.planner.plan(hs, ha, state, prev)
        # float64 re-clip: the float32 plan must not trip the safety layer
        action = np.clip(np.asarray(plan.action, dtype=float), lo, hi)
        entry.update(phase="mpc", plan_cost=-float(plan.value), violation=float(plan.violation))
        return action

    def _valid(self, obs) -> bool:
        """Whether an observation may reach the network (finite, inside ``obs_range``)."""
        if obs.shape != (self._n_obs,) or not np.all(np.isfinite(obs)):
            return False
        if self.obs_range is not None:
            return bool(np.all(obs >= self._obs_low) and np.all(obs <= self._obs_high))
        return True

    def _clean_history(self):
        """States and actions of the last ``window - 1`` clean contiguous steps, or None."""
        need = self.window - 1
        hist = self._history
        if need == 0:
            return (np.empty((0, self._n_obs + self._n_act)), np.empty((0, self._n_act)))
        if len(hist) < need or hist[-1][0] != self._steps - 1:
            return None
        items = list(hist)[-need:]
        if items[-1][0] - items[0][0] != need - 1:
            return None
        return (np.array([s for _, s, _ in items]), np.array([a for _, _, a in items]))

    # ---------------------------------------------------------------- learning
    def observe(self, transition):
        k = self._steps
        self._steps += 1
        self.train_env_steps += 1
        action = np.asarray(transition.action, dtype=float).reshape(-1)
        obs = np.asarray(transition.obs, dtype=float).reshape(-1)
        next_obs = np.asarray(transition.next_obs, dtype=float).reshape(-1)
        prev = self._act_prev if self._act_prev is not None else self._last_action
        self._act_prev = None
        clean = (self._valid(obs) and self._valid(next_obs)
                 and action.shape == (self._n_act,) and np.all(np.isfinite(action))
                 and np.all(np.isfinite(prev)))
        if clean:
            self._data.append((k, k // self.steps_per_day, obs.copy(), prev.copy(),
                               action.copy(), next_obs.copy()))
            self._history.append((k, np.concatenate([obs, prev]), action.copy()))
            self._drop_old_days()
        else:
            self._history.clear()
        if action.shape == (self._n_act,) and np.all(np.isfinite(action)):
            self._last_action = action.copy()
        if self._steps >= self._next_train:
            self._train()

    def _drop_old_days(self):
        capacity = self.dataset_days * self.steps_per_day
        while len(self._data) > capacity:
            oldest = self._data[0][1]
            while self._data and self._data[0][1] == oldest:
                self._data.popleft()

    def dataset_segments(self):
        """Contiguous runs of clean steps within one day, as (states, actions) pairs."""
        segments, run = [], []

        def close():
            if run:
                obs = [r[2] for r in run] + [run[-1][5]]
                acts = np.array([r[4] for r in run])
                segments.append((make_states(np.array(obs), acts, run[0][3]), acts))

        for rec in self._data:
            if run and (rec[0] != run[-1][0] + 1 or rec[1] != run[-1][1]):
                close()
                run = []
            run.append(rec)
        close()
        return segments

    def dataset_steps(self) -> int:
        """Clean transitions held in the FIFO."""
        return len(self._data)

    def _train(self):
        segments = self.dataset_segments()
        data = (WindowDataset(segments, window=self.window, segment_steps=self.steps_per_day)
                if segments else None)
        if data is None or len(data) < 2:
            self._next_train = self._steps + 1     # not enough clean windows yet: try again
            return
        self._next_train = self._steps + self._retrain_steps
        previous_norm = self.net.normalizer
        run_seed = self._seed + 7919 * self.trainings
        with seeded(run_seed, self._device):
            if self.ensemble > 1:
                # each member keeps its own statistics when it fails (train_members)
                report = combine_reports(self.net.train_members(
                    data, epochs=self.epochs, batch=128, lr=1e-3, split=0.8, seed=run_seed))
            else:
                report = train(self.net, data, epochs=self.epochs, batch=128, lr=1e-3,
                               split=0.8, seed=run_seed)
        self.trainings += 1
        self.reports.append(report)
        if report.diverged:
            self.training_failures += 1
            if report.epochs == 0 and previous_norm is not None and self.ensemble == 1:
                self.net.normalizer = previous_norm     # weights unchanged: keep their stats
        if report.epochs > 0 or (self.trained and not report.diverged):
            self.trained = True
        if self.trained and self.planner is None:
            self.planner = self._build_planner()

    def _build_planner(self) -> ShootingMPC:
        """The shooting MPC over the trained network (after the first training, or on load)."""
        return ShootingMPC(self.net, self.spec, seed=self._seed, threads=self.threads,
                           reward=self._reward(self.spec),
                           flow_demand=self._flow_demand(self.spec), **self._planner_options())

    def _flow_demand(self, spec):
        """The plant's flow demand when ``cover_flow_demand``, else None."""
        if not self.cover_flow_demand:
            return None
        if spec.flow_demand_model is None:
            raise ValueError(f"controller {self.name!r}: cover_flow_demand=True, but plant "
                             f"{spec.name!r} declares no flow demand (spec.flow_demand_model)")
        return spec.flow_demand_model

    def _reward(self, spec):
        """The planner's reward on ``spec`` (``comfort_bonus``, ``band_margin`` applied)."""
        try:
            return RewardTerms.from_spec(spec, comfort_bonus=float(self.comfort_bonus),
                                         band_margin=float(self.band_margin))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"controller {self.name!r}: {exc}") from None

    def _planner_options(self) -> dict:
        """ShootingMPC options of this controller."""
        return dict(horizon=self.horizon, candidates=self.candidates, gamma=self.gamma,
                    method=self.method, kernel=self.kernel, sampler=self.sampler,
                    cem_iterations=self.cem_iterations, elite_fraction=self.elite_fraction,
                    pessimism=self.pessimism, kappa=self.kappa, warm_start=self._warm_start)

    def _check_planner_options(self) -> None:
        """Refuse planner and reward options that no plant makes valid, before any plant is
        known (whether ``band_margin`` fits the comfort band is checked at ``reset``)."""
        options = {k: v for k, v in self._planner_options().items()
                   if k not in ("method", "kernel", "warm_start")}
        try:
            ShootingMPC.check_options(**options)
            RewardTerms.check_options(float(self.comfort_bonus), float(self.band_margin))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"controller {self.name!r}: {exc}") from None
