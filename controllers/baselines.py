"""Baselines that need no model: a fixed action and the EnergyPlus example's own rule.

``rule-based`` is what the EnergyPlus example ``2ZoneDataCenterHVAC_wEconomizer`` does by
itself in the paper's comparison: every loop holds a fixed supply-air set point and a fixed
supply-fan flow, and the economizer, evaporative coolers and coil follow that set point. The
toolkit's defaults for each plant are listed in :data:`RULE_BASED_DEFAULTS`.
"""
from __future__ import annotations


from .base import BaseController

__all__ = ["ConstantController", "RuleBasedController", "RULE_BASED_DEFAULTS"]

#: Fixed actions of the rule-based controller per plant, in the plant's action units.
#: Data center: supply air at 16 °C and 7 kg/s per zone (the paper's fixed flow): this holds the
#: zones near the upper half of the 22–25 °C band at full IT load in San Francisco, and lets them
#: cool below the band at night, as a fixed rule does. Other plants: their nominal action.
RULE_BASED_DEFAULTS = {
    "datacenter": (16.0, 16.0, 7.0, 7.0),
}


class ConstantController(BaseController):
    """Applies the same absolute action every step.

    Parameters
    ----------
    action : array_like, optional
        Absolute action in plant units; default the plant's nominal action (the middle of the
        action bounds for the data center).
    """

    name = "constant"
    OPTIONS = {"action": None}

    def reset(self, spec, model=None, seed=None):
        super().reset(spec, model, seed)
        value = spec.nominal_action if self.action is None else self.action
        self._action = self._vector_option(value, spec.n_act, "action")

    def act(self, obs, info):
        return self._action.copy()


class RuleBasedController(ConstantController):
    """The EnergyPlus example's built-in control: fixed supply set points and flows.

    Parameters
    ----------
    action : array_like, optional
        Overrides the plant's entry in :data:`RULE_BASED_DEFAULTS`.
    """

    name = "rule-based"

    def reset(self, spec, model=None, seed=None):
        if self.action is None:
            default = RULE_BASED_DEFAULTS.get(spec.family, spec.nominal_action)
            self._action = self._vector_option(default, spec.n_act, "action")
            super(ConstantController, self).reset(spec, model, seed)
        else:
            super().reset(spec, model, seed)
