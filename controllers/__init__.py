"""Controllers: decision makers that map an observation to an absolute action.

>>> import controllers
>>> controllers.names()
['constant', 'rule-based', 'random', 'safe-exploration', 'pid', 'lqr', 'lqr+kalman', 'linear-mpc', 'nonlinear-mpc', 'mbrl', 'mbrl-dagger', 'ppo']
>>> ctrl = controllers.make("pid", kp=0.5)

Every controller follows :class:`~controllers.base.Controller`: ``reset(spec, model, seed)``,
``act(obs, info) -> action`` and ``observe(transition)``.

Exploration for learned models: ``random`` (the paper's random walk in the safety-aware
action space, which overheats the data center's zones) and ``safe-exploration`` (bounded
excitation around PID that keeps every zone in an allowable envelope; the default of
``mbrl`` and ``mbrl-dagger``).
"""
from __future__ import annotations

import importlib

from .base import BaseController, Controller

__all__ = ["names", "make", "Controller", "BaseController"]

# name -> "module:class"; a new controller is one module plus one line here.
_REGISTRY = {
    "constant": "controllers.baselines:ConstantController",
    "rule-based": "controllers.baselines:RuleBasedController",
    "random": "controllers.baselines:RandomController",
    "safe-exploration": "controllers.exploration:SafeExplorationController",
    "pid": "controllers.pid:PIDController",
    "lqr": "controllers.lqr:LQRController",
    "lqr+kalman": "controllers.lqr:LQRKalmanController",
    "linear-mpc": "controllers.mpc.linear:LinearMPCController",
    "nonlinear-mpc": "controllers.mpc.nonlinear:NonlinearMPCController",
    "mbrl": "controllers.neural.mbrl:MBRLController",
    "mbrl-dagger": "controllers.neural.dagger:DAggerController",
    "ppo": "controllers.ppo:PPOController",
}


def names() -> list[str]:
    """Names accepted by :func:`make`, in registry order."""
    return list(_REGISTRY)


def controller_class(name: str):
    """The class registered under ``name``; ``ValueError`` listing valid names otherwise."""
    try:
        target = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller {name!r}; available controllers: "
                         f"{names()}") from None
    module, cls = target.split(":")
    return getattr(importlib.import_module(module), cls)


def make(name: str, **options) -> Controller:
    """Build controller ``name`` with keyword ``options`` (see each controller's docstring).

    Raises
    ------
    ValueError
        If ``name`` is not a registered controller.
    TypeError
        If an option is not understood by that controller.
    """
    return controller_class(name)(**options)
