"""The paper's neural-dynamics control: LSTM-attention model and shooting MPC.

The method is Zhang et al., BuildSys '19, §4.2 (Algorithms 1 and 2) and §5.2.

Torch is used only inside this package; its public helpers take and return numpy arrays.

- :mod:`.dynamics`: :class:`DynamicsModel`, :class:`Normalizer`, :class:`WindowDataset`,
  :func:`train`, :func:`make_states`.
- :mod:`.shooting`: :class:`ShootingMPC` (random shooting in the safety-aware delta space).
- :mod:`.ensemble`: :class:`DynamicsEnsemble` (N models, for pessimistic planning).
"""
from .dynamics import (DynamicsModel, Normalizer, TrainReport, WindowDataset, make_states,
                       resolve_device, train)
from .shooting import PlanResult, RewardTerms, ShootingMPC
from .ensemble import DynamicsEnsemble, combine_reports
from .quality import deviation_percent, open_loop

__all__ = ["DynamicsModel", "Normalizer", "TrainReport", "WindowDataset", "make_states",
           "resolve_device", "train", "ShootingMPC", "PlanResult", "RewardTerms",
           "DynamicsEnsemble", "combine_reports", "deviation_percent", "open_loop"]
