"""Experiments: rollouts behind one safety layer, KPIs, comparisons, sweeps, results, the CLI.

>>> import toolkit
>>> results = toolkit.compare("datacenter", ["rule-based", "pid"],
...                           [toolkit.Scenario(city="SF", days=1)], progress=False)
>>> sorted(results.table["controller"])
['pid', 'rule-based']
"""
from plants.actions import SafeActions, SafetyLayer, SafetyResult

from .compare import CompareError, RolloutTask, compare, run_task
from .crossvalidate import CrossValidation, crossvalidate
from .estimation import estimate
from .loop import Step, steps
from .results import Results
from .rollout import RolloutError, RolloutResult, build_plant, rollout
from .scenario import Scenario
from .store import ResultStore
from .sweep import Sweep, sweep

__all__ = ["compare", "crossvalidate", "CrossValidation", "estimate", "rollout", "steps", "Step",
           "Scenario", "Results", "SafetyLayer", "SafetyResult", "SafeActions", "RolloutResult",
           "RolloutError", "CompareError", "RolloutTask", "run_task", "build_plant", "sweep",
           "Sweep", "ResultStore"]
