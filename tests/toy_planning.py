"""A toy data-center model with a known best action sequence, shared by the planner tests.

Zone temperature = supply set point + 2 K; HVAC power 1 kW per kg/s of flow. From
``PREV`` the best sequence raises both set points by 1 K twice (zones reach the 23.5 °C
target) and brings the flows down to the 2.5 kg/s minimum: ``BEST_Z``.
"""
import numpy as np
import torch

PREV = np.array([19.5, 19.5, 4.5, 4.5])
BEST_Z = np.array([[1, 1, -1, -1]] * 2 + [[0, 0, -1, -1]] * 3, dtype=float)


def toy_predictions(actions: torch.Tensor) -> torch.Tensor:
    """Predicted states (K, H, 9) of the toy model for absolute actions (K, H, 4)."""
    K, H, _ = actions.shape
    out = torch.zeros(K, H, 9)
    out[..., 0] = 10.0
    out[..., 1] = actions[..., 0] + 2.0
    out[..., 2] = actions[..., 1] + 2.0
    out[..., 3] = 1e5
    out[..., 4] = 1e3 * (actions[..., 2] + actions[..., 3])
    out[..., 5:] = actions
    return out


class ToyModel:
    """The toy model behind the rollout interface; records every candidate batch."""

    n_state = 9

    def __init__(self):
        self.batches = []

    def rollout(self, history_states, history_actions, state, actions, *, method,
                action_columns, kernel, threads):
        self.batches.append(actions.clone())
        return toy_predictions(actions)
