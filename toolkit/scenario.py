"""What a rollout is run on: weather, period and the seed of every random draw."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from plants import checks
from plants.weather import canonical_city

__all__ = ["Scenario"]


@dataclass(frozen=True)
class Scenario:
    """One experimental condition; every controller in a comparison faces the same one.

    Parameters
    ----------
    city : str, optional
        Bundled weather (``"SF"``, ``"Golden"``, ``"Chicago"``, ``"Sterling"``).
    weather : str, optional
        Path to any EPW file, instead of ``city``.
    start_day : int
        Day of the year the plant starts (0 = 1 January): the learning period's first day,
        and the scored period's when ``train_days`` is 0.
    days : float
        Length of the scored period, days.
    train_days : float
        Days of learning before the scored period (default 0). The plant runs from
        ``start_day`` for ``train_days + days``; learners learn throughout, and the KPIs cover
        only the last ``days`` (the trajectory's ``phase`` column says which is which).
    seed : int
        Seed of the plant's random draws (IT-load noise, ...) and of the controller.
    label : str, optional
        Name in result tables; default built from the fields.
    plant_options : Mapping[str, Any]
        Extra keyword options for the plant (e.g. ``{"load_noise": 0.0}``).
    """

    city: str | None = None
    weather: str | None = None
    start_day: int = 0
    days: float = 7.0
    seed: int = 0
    train_days: float = 0.0
    label: str | None = None
    plant_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.city is not None and self.weather is not None:
            raise ValueError("a Scenario takes city or weather, not both")
        if isinstance(self.city, str) and canonical_city(self.city):
            # "sf" and "San Francisco" are SF: one spelling in labels and store keys
            object.__setattr__(self, "city", canonical_city(self.city))
        if not (isinstance(self.days, (int, float)) and self.days > 0):
            raise ValueError(f"Scenario.days must be positive, got {self.days!r}")
        checks.count(self.start_day, "Scenario.start_day", minimum=0)
        if not (isinstance(self.train_days, (int, float)) and self.train_days >= 0):
            raise ValueError(f"Scenario.train_days must be >= 0, got {self.train_days!r}")
        object.__setattr__(self, "seed", checks.count(self.seed, "Scenario.seed", minimum=0))
        for key in ("city", "weather", "days", "start_day"):
            if key in self.plant_options:
                raise ValueError(f"set {key!r} on the Scenario itself, not in plant_options")
        object.__setattr__(self, "plant_options", dict(self.plant_options))

    @property
    def name(self) -> str:
        """Label used in result tables."""
        if self.label:
            return self.label
        if self.weather is not None:
            from pathlib import Path
            where = Path(self.weather).stem
        else:
            where = self.city or "default"
        hours = self.days * 24.0
        length = f"{self.days:g}" if hours >= 24 or hours != round(hours) else f"{hours:g}h"
        train = f" train{self.train_days:g}" if self.train_days else ""
        return f"{where} d{self.start_day}+{length}{train} s{self.seed}"

    def plant_kwargs(self) -> dict:
        """Keyword options that build the plant for this scenario."""
        kwargs = dict(self.plant_options, days=self.train_days + self.days,
                      start_day=int(self.start_day))
        if self.city is not None:
            kwargs["city"] = self.city
        if self.weather is not None:
            kwargs["weather"] = self.weather
        return kwargs
