"""PPO baseline of the paper (model-free RL with stable-baselines3) behind the controller protocol.

The paper compares its model-based method with PPO trained on the same simulator and reward
(Zhang et al., BuildSys '19, §4.1 and §5.2.2). :class:`PPOController` trains a stable-baselines3
``PPO`` agent on a gymnasium wrapper of a toolkit plant, :class:`DeltaActionEnv`, which exposes
the paper's *safety-aware* action space ``a(t) = clip(a(t-1) + Δ·z, low, high)``,
``z ∈ [-1, 1]^n_act`` (Δ = the plant's rate limit) and a normalised observation joined with the
normalised previous action (5 + 4 = 9 values on the data center). At
:meth:`PPOController.act` the same vector is built from the observation and
``info["previous_action"]``, the policy's deterministic ``z`` is mapped to an absolute action,
so actions are always inside the bounds and the rate limit.

Training is expensive (the paper: 100 iterations of 7008 steps, ~20 simulated years), so:

* call :meth:`PPOController.train` once before :func:`toolkit.compare`; copies made by
  ``compare`` share the trained policy and do not retrain;
* or let :meth:`~PPOController.reset` train with ``train_timesteps`` when no policy exists
  (the training is kept by the controller and shared with its copies, so the copies
  ``compare`` makes of one controller for several scenarios train only once);
* or load a saved policy with ``policy_path=`` (see :meth:`PPOController.save`).

Requires the ``rl`` extra: ``pip install hvac-control-toolkit[rl]`` (stable-baselines3 >= 2.3).

>>> from controllers.ppo import PPOController
>>> ppo = PPOController(train_timesteps=7008 * 10)       # doctest: +SKIP
>>> ppo.train("datacenter", city="SF")                     # doctest: +SKIP
>>> toolkit.compare("datacenter", {"ppo": ppo, "pid": "pid"})   # doctest: +SKIP
"""
from __future__ import annotations

import contextlib
import copy
import io
import inspect
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np

from plants import checks
from plants.actions import SafeActions, delta_to_action
from plants.spec import PlantSpec

from .base import BaseController, make_plant
from .options import option

__all__ = ["PPOController", "DeltaActionEnv", "ObsNormaliser", "PAPER_PPO"]

#: The PPO settings of the paper's published code (github.com/vermouth1992/mbrl-hvac, named
#: in the paper's §5 footnote; the paper itself gives none).
PAPER_PPO = dict(n_steps=7008, batch_size=128, n_epochs=4, learning_rate=5e-3, gamma=0.95,
                 gae_lambda=0.98, clip_range=0.2, ent_coef=0.01, vf_coef=1.0,
                 max_grad_norm=0.5)

_TEMPERATURE_SCALE = {"degC": 30.0, "°C": 30.0, "C": 30.0, "K": 30.0, "degF": 54.0, "°F": 54.0,
                      "F": 54.0}


@contextlib.contextmanager
def _global_rngs_kept(device):
    """Run stable-baselines3 and give the process's random generators back as they were.

    SB3 seeds and draws from the global generators (``set_random_seed`` seeds Python's
    ``random``, numpy's and torch's; the policy's initialisation, the action sampling and
    the minibatch shuffles draw from them), and on CUDA sets cuDNN's ``deterministic`` and
    ``benchmark``. Inside the block they are SB3's, so its draws are what they would be
    without the block; after it the caller's states and flags are back.
    """
    import random

    import torch
    cuda = torch.cuda.is_available() and (torch.cuda.is_initialized() or device != "cpu")
    states = random.getstate(), np.random.get_state()
    cudnn = torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark
    try:
        with torch.random.fork_rng(devices=range(torch.cuda.device_count()) if cuda else []):
            yield
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = cudnn


def _require_sb3():
    try:
        import stable_baselines3
    except ImportError as exc:      # pragma: no cover - depends on the installation
        raise ImportError("the 'ppo' controller needs stable-baselines3: "
                          "pip install 'hvac-control-toolkit[rl]' "
                          "(or pip install 'stable-baselines3>=2.3')") from exc
    return stable_baselines3


class ObsNormaliser:
    """``[(obs - offset) / scale, (a_prev - mid) / half_range]``: the policy's input.

    ``offset``/``scale`` default to the plant's ``spec.observation_offset`` and
    ``spec.observation_scale`` where it declares them (the data center: the paper's
    ``(x - [tc, tc, tc, 1e5, 5e3]) / [30, 30, 30, 1e5, 1e4]``, tc = 23.5 °C, the comfort
    target). For other plants: temperatures (by unit) are centred on the mean comfort target
    and scaled by a 30 K span; every other observation uses the mean and spread seen in
    ``probe`` (observations of a short run at the nominal action), or 0 / 1 without one. The
    previous action is mapped from its bounds to [-1, 1].
    """

    def __init__(self, spec: PlantSpec, offset=None, scale=None, probe: np.ndarray | None = None):
        n = spec.n_obs
        targets = list(spec.comfort_target.values())
        tc = float(np.mean(targets)) if targets else 0.0
        if spec.observation_scale:          # the plant declares its normalisation
            off = np.array(spec.observation_offset, dtype=float)
            sc = np.array(spec.observation_scale, dtype=float)
        else:
            off, sc = np.zeros(n), np.ones(n)
            for i, unit in enumerate(spec.observation_units):
                if unit in _TEMPERATURE_SCALE and targets:
                    off[i], sc[i] = tc, _TEMPERATURE_SCALE[unit]
                elif probe is not None and len(probe):
                    col = np.asarray(probe, dtype=float)[:, i]
                    off[i] = col.mean()
                    sc[i] = max(col.std(), 0.1 * abs(col.mean()), 1e-6)
        self.offset = off if offset is None else np.broadcast_to(
            np.asarray(offset, dtype=float), (n,)).copy()
        self.scale = sc if scale is None else np.broadcast_to(
            np.asarray(scale, dtype=float), (n,)).copy()
        if not (np.all(np.isfinite(self.offset)) and np.all(np.isfinite(self.scale))
                and np.all(self.scale > 0)):
            raise ValueError(f"observation normalisation must be finite with positive scales, "
                             f"got offset {self.offset}, scale {self.scale}")
        self.mid = (spec.high + spec.low) / 2.0
        self.half = (spec.high - spec.low) / 2.0

    @property
    def size(self) -> int:
        return len(self.offset) + len(self.mid)

    def __call__(self, obs, previous_action) -> np.ndarray:
        o = (np.asarray(obs, dtype=float) - self.offset) / self.scale
        a = (np.asarray(previous_action, dtype=float) - self.mid) / self.half
        return np.concatenate([o, a]).astype(np.float32)


class DeltaActionEnv(gym.Env):
    """A toolkit plant as the paper's RL environment: delta actions, normalised observations.

    Parameters
    ----------
    env : plants.base.PlantEnv
        The plant (any registered plant; its ``step`` returns the paper's reward on the data
        center).
    normaliser : ObsNormaliser, optional
        Default: :class:`ObsNormaliser` of the plant's spec.

    The action space is ``Box(-1, 1, (n_act,))``; ``step(z)`` applies
    ``clip(a_prev + Δ·z, low, high)`` (Δ = the spec's rate limit) and returns the plant's
    reward. Observations are ``normaliser(obs, a_prev)``; ``info`` is the plant's, with
    ``"action"`` (the absolute action applied) added.
    """

    metadata = {"render_modes": []}

    def __init__(self, env, normaliser: ObsNormaliser | None = None):
        super().__init__()
        self.env = env
        self.safe_env = SafeActions(env)
        self.spec_ = env.plant_spec
        self.normaliser = normaliser or ObsNormaliser(self.spec_)
        n = self.normaliser.size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.spec_.n_act,), np.float32)
        self.previous_action = np.array(self.spec_.nominal_action, dtype=float)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.safe_env.reset(seed=seed, options=options)
        self.previous_action = np.asarray(info["previous_action"], dtype=float).copy()
        return self.normaliser(obs, self.previous_action), info

    def to_action(self, z) -> np.ndarray:
        """Absolute action for delta ``z`` from the current previous action."""
        z = np.asarray(z, dtype=float).reshape(self.spec_.n_act)
        return delta_to_action(z, self.previous_action, self.spec_)

    def step(self, z):
        # Through the safety layer, as every controller is scored: a change of the law
        # reaches training and scoring alike (a delta action already obeys it).
        action = self.to_action(z)
        obs, reward, terminated, truncated, info = self.safe_env.step(action)
        self.previous_action = np.asarray(info["previous_action"], dtype=float).copy()
        info = dict(info, action=action)
        return (self.normaliser(obs, self.previous_action), float(reward), bool(terminated),
                bool(truncated), info)

    def close(self):
        self.env.close()


def _build_plant(plant, city, days, start_day):
    """A plant from a factory (called with ``city``/``days``/``start_day`` if it takes keyword
    arguments) or a registry name (built by :func:`controllers.base.make_plant`: the toolkit
    provides the plants)."""
    kwargs = dict(days=days, start_day=start_day)
    if city is not None:
        kwargs["city"] = city
    if isinstance(plant, str):
        return make_plant(plant, **kwargs)
    if callable(plant):
        try:
            takes_args = bool(inspect.signature(plant).parameters)
        except (TypeError, ValueError):
            takes_args = True
        return plant(**kwargs) if takes_args else plant()
    raise TypeError(f"plant must be a registry name or a factory, got {plant!r}")


class PPOController(BaseController):
    """Proximal policy optimisation (stable-baselines3) in the safety-aware delta space.

    Options
    -------
    train_timesteps : int
        Environment steps ``reset`` trains for when no trained policy exists. Default
        ``7008 * 100`` = 700 800 steps, the paper's 100 iterations (~20 simulated years at
        15-min steps; tens of minutes on a laptop CPU).
    n_steps, batch_size, n_epochs : int
        PPO's rollout length, minibatch size and epochs per update; defaults are the
        paper's (:data:`PAPER_PPO`).
    learning_rate, gamma, gae_lambda, clip_range, ent_coef, vf_coef, max_grad_norm : float
        PPO's other settings; defaults are the paper's (:data:`PAPER_PPO`).
    policy_kwargs : dict, optional
        Passed to stable-baselines3 (e.g. ``{"net_arch": [64, 64]}``); default SB3's MLP.
    train_plant : str, optional
        Registry name of the plant ``reset`` trains on; default ``spec.name`` of the plant it is
        reset for (e.g. set ``"datacenter"`` to score on ``datacenter-eplus`` with a policy
        trained on the fast model).
    train_city : str
        Weather of the training plant (default ``"SF"``).
    train_days : float
        Episode length of the training plant in days (default 365: one year per episode).
    train_start_day : int
        Day of the year training episodes start (default 0).
    seed : int
        Seed of the training (policy initialisation, sampling, plant noise). Default 0.
    device : str
        Torch device for training and inference (default ``"cpu"``).
    policy_path : str, optional
        A policy saved by :meth:`save`; loaded instead of training. A stable-baselines3
        zip (``PPO.save``) is refused: loading one unpickles parts of it, which can run code.
    obs_offset, obs_scale : sequence, optional
        Override the observation normalisation (see :class:`ObsNormaliser`).
    cache : bool
        Keep the trainings made by ``reset`` (by their configuration) on this controller,
        shared with its copies (default True), so the copies :func:`toolkit.compare` makes of
        one controller object for its scenarios train once. Controllers built apart (a
        ``(name, options)`` pair gives one per rollout) share nothing: each trains.
    verbose : int
        stable-baselines3 verbosity (default 0).

    ``train_env_steps`` counts the environment steps the policy was trained on;
    ``learning_curve`` lists ``(env steps, mean reward per step)`` of every PPO iteration of
    the last training (reward against environment steps, as in the paper's figure). The
    scenario seed given to ``reset`` does not change the policy (the option ``seed`` does), so
    every scenario faces the same trained agent. Observations
    with NaN (sensor dropout) never reach the policy: the controller holds the previous action,
    counts the event in ``invalid_observations``.
    """

    name = "ppo"
    needs_model = False
    train_timesteps: int = option(7008 * 100, checks.count)
    n_steps: int = option(PAPER_PPO["n_steps"], checks.count)
    batch_size: int = option(PAPER_PPO["batch_size"], checks.count)
    n_epochs: int = option(PAPER_PPO["n_epochs"], checks.count)
    learning_rate: float = PAPER_PPO["learning_rate"]
    gamma: float = PAPER_PPO["gamma"]
    gae_lambda: float = PAPER_PPO["gae_lambda"]
    clip_range: float = PAPER_PPO["clip_range"]
    ent_coef: float = PAPER_PPO["ent_coef"]
    vf_coef: float = PAPER_PPO["vf_coef"]
    max_grad_norm: float = PAPER_PPO["max_grad_norm"]
    policy_kwargs: dict | None = None
    train_plant: str | None = None
    train_city: str = "SF"
    train_days: float = option(365.0, checks.number, strict=True)
    train_start_day: int = 0
    seed: int | None = 0
    device: str = "cpu"
    policy_path: str | None = None
    obs_offset: Sequence[float] | None = None
    obs_scale: Sequence[float] | None = None
    cache: bool = True
    verbose: int = 0

    def __post_init__(self):
        super().__post_init__()
        self._model = None          # the SB3 PPO, shared (read-only) between copies
        # trainings made by reset, by configuration: shared by this controller's copies only
        self._trainings: dict = {}
        self._normaliser: ObsNormaliser | None = None
        self._trained_for: str | None = None    # plant name the policy was trained on
        self.invalid_observations = 0
        self.learning_curve: list[tuple[int, float]] = []

    # ------------------------------------------------------------------ copying / pickling
    def __deepcopy__(self, memo):
        # The trained policy is only read after training: copies (compare makes one per
        # rollout) share it instead of duplicating the network and its optimiser.
        new = object.__new__(type(self))
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            new.__dict__[key] = (value if key in ("_model", "_trainings")
                                 else copy.deepcopy(value, memo))
        return new

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_trainings"] = {}       # a copy in another process trains (or not) on its own
        if state.get("_model") is not None:      # SB3 objects pickle badly: ship the zip bytes
            buf = io.BytesIO()
            state["_model"].save(buf)
            state["_model"] = None
            state["_model_bytes"] = buf.getvalue()
        return state

    def __setstate__(self, state):
        data = state.pop("_model_bytes", None)
        self.__dict__.update(state)
        if data is not None:
            from stable_baselines3 import PPO
            with _global_rngs_kept(str(self.device)):    # load() seeds them with the saved seed
                self._model = PPO.load(io.BytesIO(data), device=self.device)

    # ----------------------------------------------------------------------- training
    @property
    def trained(self) -> bool:
        return self._model is not None

    def _ppo_kwargs(self) -> dict:
        return {k: getattr(self, k) for k in PAPER_PPO}

    def make_env(self, plant, city=None, days=None, start_day=None) -> DeltaActionEnv:
        """The training environment: :class:`DeltaActionEnv` around a fresh ``plant``."""
        env = _build_plant(plant, self.train_city if city is None else city,
                           self.train_days if days is None else days,
                           self.train_start_day if start_day is None else start_day)
        spec = env.plant_spec
        probe = None
        # a plant without a declared normalisation: measure one on a short nominal run
        if not spec.observation_scale and (self.obs_offset is None or self.obs_scale is None):
            obs, _ = env.reset(seed=self.seed)
            rows = [obs]
            for _ in range(min(env.n_steps, env.steps_per_day) - 1):
                obs, *_ = env.step(spec.nominal_action)
                rows.append(obs)
            probe = np.asarray(rows)
        return DeltaActionEnv(env, ObsNormaliser(spec, self.obs_offset, self.obs_scale, probe))

    def train(self, plant, city: str | None = None, days: float | None = None,
              total_timesteps: int | None = None, start_day: int | None = None,
              seed: int | None = None, callback=None) -> "PPOController":
        """Train a fresh PPO policy on ``plant`` (a registry name or a factory).

        Parameters
        ----------
        plant : callable or str
            The plant to train on: a factory, called with ``city``, ``days`` and
            ``start_day`` when it takes keyword arguments, or a registry name
            (:func:`plants.names`), which the toolkit builds (``import toolkit`` provides
            the plants: :func:`controllers.base.make_plant`).
        city, days, start_day :
            Training weather and episode length; default the options ``train_city``,
            ``train_days``, ``train_start_day``.
        total_timesteps : int, optional
            Default the option ``train_timesteps``.
        seed : int, optional
            Default the option ``seed``.
        callback : optional
            A stable-baselines3 callback (e.g. to record the learning curve).

        Returns ``self``; ``train_env_steps`` becomes the number of steps trained.
        """
        sb3 = _require_sb3()
        from stable_baselines3.common.utils import set_random_seed
        seed = self.seed if seed is None else int(seed)
        total = self.train_timesteps if total_timesteps is None else int(total_timesteps)
        env = self.make_env(plant, city, days, start_day)
        with _global_rngs_kept(str(self.device)):
            set_random_seed(seed, using_cuda=str(self.device).startswith("cuda"))
            model = sb3.PPO("MlpPolicy", env, seed=seed, device=self.device,
                            verbose=self.verbose, policy_kwargs=self.policy_kwargs,
                            **self._ppo_kwargs())
            curve = _CurveCallback()
            model.learn(total_timesteps=total, progress_bar=False,
                        callback=curve if callback is None else [curve, callback])
        self.learning_curve = curve.points
        env.close()
        self._model = model
        self._normaliser = env.normaliser
        self._trained_for = env.spec_.name
        self.train_env_steps = int(model.num_timesteps)
        return self

    def save(self, path) -> Path:
        """Save the trained policy: its network, the network's layout and the observation
        normalisation, in a file that loads without running anything from it.

        The file is a controller checkpoint (:mod:`controllers.neural.checkpoint`, format
        ``"hvac-toolkit/controller-checkpoint"`` version 2, written atomically): a zip of
        ``checkpoint.json`` (``policy_kwargs``, the observation and action sizes, the
        normaliser's ``offset`` and ``scale`` in observation units, ``train_env_steps``, the
        plant trained on) and ``arrays.npz`` (the policy's ``state_dict`` as plain arrays).
        It is not a stable-baselines3 zip: ``PPO.load`` unpickles parts of those, so they can
        run code, and the optimiser and rollout settings they hold are not needed to act.

        Parameters
        ----------
        path : str or os.PathLike
            The file (written as given; no ``.zip`` is added).

        Returns
        -------
        pathlib.Path
            The file written.

        Raises
        ------
        RuntimeError
            If the controller has no trained policy.
        TypeError
            If ``policy_kwargs`` holds something other than numbers, strings, lists and
            dicts (e.g. an activation class).
        """
        if self._model is None:
            raise RuntimeError("nothing to save: train() the controller first")
        from .neural import checkpoint as checkpoint_format
        policy = self._model.policy
        state = {"policy_kwargs": self._model.policy_kwargs,
                 "observation_size": int(policy.observation_space.shape[0]),
                 "action_size": int(policy.action_space.shape[0]),
                 "weights": dict(policy.state_dict()),
                 "offset": self._normaliser.offset, "scale": self._normaliser.scale,
                 "train_env_steps": int(self.train_env_steps),
                 "trained_for": self._trained_for}
        encoder = checkpoint_format.Encoder()
        try:
            encoded = {k: encoder.encode(v, k) for k, v in state.items()}
        except TypeError as exc:
            raise TypeError(f"controller {self.name!r}: cannot save {exc}") from None
        return checkpoint_format.write(path, checkpoint_format.qualified_name(PPOController),
                                       encoded, encoder.arrays)

    def load(self, path, spec: PlantSpec) -> "PPOController":
        """Load a policy saved by :meth:`save` for plant ``spec``; nothing in the file runs.

        The stable-baselines3 model is rebuilt from this controller's PPO options and the
        file's ``policy_kwargs`` and sizes, then the saved weights are loaded into it. The
        options ``obs_offset``/``obs_scale``, when set, replace the saved normalisation.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        CheckpointError
            (a ``ValueError``) If the file is not a policy saved by :meth:`save` in format
            version 2 — a stable-baselines3 zip (``PPO.save``) included — or its entries,
            sizes or weights do not fit; the message names the file and the fault.
        """
        from .neural import checkpoint as checkpoint_format
        from .neural.checkpoint import CheckpointError
        path = Path(path)
        class_name, saved, arrays = checkpoint_format.read(path)
        if class_name != checkpoint_format.qualified_name(PPOController):
            raise CheckpointError(f"{path} is not a saved PPO policy (found {class_name!r})")
        decoder = checkpoint_format.Decoder(arrays, path)
        state = _checked_policy_state(decoder.decode_state(saved), path)
        try:
            model = self._rebuilt_model(state)
            model.policy.load_state_dict(state["weights"], strict=True)
        except Exception as exc:       # whatever the saved layout makes SB3 or torch raise
            raise CheckpointError(f"checkpoint {path}: the saved policy cannot be rebuilt: "
                                  f"{type(exc).__name__}: {exc}") from exc
        decoder.finish()
        offset = state["offset"] if self.obs_offset is None else self.obs_offset
        scale = state["scale"] if self.obs_scale is None else self.obs_scale
        try:
            normaliser = ObsNormaliser(spec, offset, scale)
        except ValueError as exc:
            raise CheckpointError(f"checkpoint {path}: its normalisation does not fit plant "
                                  f"{spec.name!r}: {exc}") from None
        model.num_timesteps = state["train_env_steps"]
        self._model, self._normaliser = model, normaliser
        self.train_env_steps = state["train_env_steps"]
        self._trained_for = state["trained_for"] or spec.name
        return self

    def _rebuilt_model(self, state: dict):
        """An untrained SB3 PPO of the saved layout (the weights are loaded after).

        This controller's PPO options stand in for the saved run's: they shape only further
        training, which a loaded policy never does (``train()`` starts a fresh one).
        """
        sb3 = _require_sb3()
        env = _SpacesOnly(state["observation_size"], state["action_size"])
        with warnings.catch_warnings(), _global_rngs_kept(str(self.device)):
            # SB3's advice on batch sizes concerns training, which a loaded policy never does;
            # the initial weights it draws (then replaced) come from a forked generator
            warnings.simplefilter("ignore", UserWarning)
            return sb3.PPO("MlpPolicy", env, device=self.device, verbose=0,
                           policy_kwargs=state["policy_kwargs"], **self._ppo_kwargs())

    def _cache_key(self, plant_name: str):
        return (self.train_plant or plant_name, self.train_city, float(self.train_days),
                int(self.train_start_day),
                int(self.train_timesteps), int(self.seed), str(self.device),
                repr(self.policy_kwargs), repr(self.obs_offset), repr(self.obs_scale),
                tuple(sorted(self._ppo_kwargs().items())))

    # ------------------------------------------------------------------- the protocol
    def reset(self, spec: PlantSpec, model=None, seed: int | None = None) -> None:
        """Train (or load) unless a policy for this plant exists; then ready to act.

        The policy is kept across resets; it is trained on ``plants.make(spec.name,
        city=train_city, days=train_days)``. A policy trained on another plant than
        ``spec.name`` is used if its input and output sizes fit (e.g. trained on
        ``datacenter``, scored on ``datacenter-eplus``).
        """
        super().reset(spec, model, seed)
        self.invalid_observations = 0
        if self._model is None and self.policy_path is not None:
            self.load(self.policy_path, spec)
        if self._model is None:
            key = self._cache_key(spec.name)
            if self.cache and key in self._trainings:
                self._model, self._normaliser, self.train_env_steps = self._trainings[key]
                self._trained_for = spec.name
            else:
                self.train(self.train_plant or spec.name)
                if self.cache:
                    self._trainings[key] = (self._model, self._normaliser,
                                            self.train_env_steps)
        n_in = self._normaliser.size
        if (self._model.observation_space.shape != (n_in,) or n_in != spec.n_obs + spec.n_act
                or self._model.action_space.shape != (spec.n_act,)):
            raise ValueError(f"controller {self.name!r}: the policy was trained on "
                             f"{self._trained_for!r} and does not fit plant {spec.name!r}")
        self._previous = np.array(spec.nominal_action, dtype=float)

    def act(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        spec = self.spec
        previous = np.asarray(info.get("previous_action", self._previous), dtype=float)
        obs = np.asarray(obs, dtype=float)
        if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(previous))):
            self.invalid_observations += 1
            hold = previous if np.all(np.isfinite(previous)) else self._previous
            self._previous = np.clip(hold, spec.low, spec.high)
            return self._previous.copy()
        x = self._normaliser(obs, previous)
        z, _ = self._model.predict(x, deterministic=True)
        action = delta_to_action(np.asarray(z, dtype=float).reshape(spec.n_act), previous, spec)
        self._previous = action
        return action


def _curve_callback_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class CurveCallback(BaseCallback):
        """Records (env steps, mean reward per step) at the end of every rollout."""

        def __init__(self):
            super().__init__()
            self.points: list[tuple[int, float]] = []

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            rewards = self.model.rollout_buffer.rewards
            self.points.append((int(self.model.num_timesteps), float(np.mean(rewards))))

    return CurveCallback


def _CurveCallback():
    return _curve_callback_class()()


class _SpacesOnly(gym.Env):
    """An environment that only declares its spaces: what rebuilding a saved policy needs."""

    def __init__(self, n_obs: int, n_act: int):
        super().__init__()
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n_act,), np.float32)

    def reset(self, *, seed=None, options=None):
        raise NotImplementedError("a loaded policy is not trained further")

    def step(self, action):
        raise NotImplementedError("a loaded policy is not trained further")


# what PPOController.save writes, and the type each entry must have
_POLICY_ENTRIES = {"policy_kwargs": (dict, type(None)), "observation_size": int,
                   "action_size": int, "weights": dict, "offset": np.ndarray,
                   "scale": np.ndarray, "train_env_steps": int, "trained_for": (str, type(None))}


def _checked_policy_state(state: dict, path) -> dict:
    """``state`` when it holds exactly the entries of a saved policy, of their types."""
    from .neural.checkpoint import CheckpointError
    if set(state) != set(_POLICY_ENTRIES):
        raise CheckpointError(f"checkpoint {path}: a saved policy needs the entries "
                              f"{sorted(_POLICY_ENTRIES)}, has {sorted(state)}")
    for name, kind in _POLICY_ENTRIES.items():
        if not isinstance(state[name], kind) or isinstance(state[name], bool):
            raise CheckpointError(f"checkpoint {path}: {name} is of type "
                                  f"{type(state[name]).__name__}")
    if min(state["observation_size"], state["action_size"]) < 1:
        raise CheckpointError(f"checkpoint {path}: the observation and action sizes must be "
                              "positive")
    return state
