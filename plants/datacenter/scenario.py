"""What both data-center simulators share: the interface, the calendar, the disturbances and
the reward.

The embedded physics model (:mod:`.embedded`) and EnergyPlus (:mod:`.eplus`) are two
simulators of one building. Each holds a :class:`DataCenterScenario` (composition, not
inheritance), so the two cannot disagree on what a controller sees: the same
:data:`DATACENTER_SPEC`, the same weather samples, the same seeded CPU loading, the same
calendar and the same reward.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import weather as weather_data
from .. import checks
from ..reward import RewardTerms
from ..spec import AdditiveLoad, PIDGains, PlantSpec
from .physics import cpu_loading_schedule

__all__ = ["DATACENTER_SPEC", "ZONE_NAMES", "DISTURBANCE_NAMES", "DISTURBANCE_UNITS", "DataCenterScenario",
           "Calendar"]

#: The entries of ``info["disturbance"]``: outdoor dry-bulb and dew point, each zone's CPU
#: loading.
DISTURBANCE_NAMES = ("T_out", "T_dew", "L_west", "L_east")
DISTURBANCE_UNITS = ("degC", "degC", "-", "-")

DATACENTER_SPEC = PlantSpec(
    name="datacenter",
    control_interval=900.0,
    observation_names=("T_out", "T_west", "T_east", "P_ite", "P_hvac"),
    observation_units=("degC", "degC", "degC", "W", "W"),
    action_names=("TS_west", "TS_east", "F_west", "F_east"),
    action_units=("degC", "degC", "kg/s", "kg/s"),
    action_low=(13.5, 13.5, 2.5, 2.5),
    action_high=(23.5, 23.5, 10.0, 10.0),
    action_max_change=(1.0, 1.0, 1.0, 1.0),
    comfort_band={"T_west": (22.0, 25.0), "T_east": (22.0, 25.0)},
    comfort_target={"T_west": 23.5, "T_east": 23.5},
    # ASHRAE class A1 allowable inlet range (the comfort band is inside the recommended one)
    allowable_band={"T_west": (15.0, 32.0), "T_east": (15.0, 32.0)},
    kpi_columns=("daily_avg_power_kw", "tvr", "energy_kwh", "hvac_energy_kwh",
                 "comfort_violation_kh", "pue", "ite_air_deficit", "ITE_air_west_deficit",
                 "ITE_air_east_deficit", "ite_air_deficit_kgs",
                 "clipped_steps", "decision_ms_mean", "decision_ms_p95", "tdis_tot",
                 "ener_tot", "pele_tot", "time_rat", "train_env_steps"),
    # the two rooms of the official example: West 15.24 m × 15.24 m, East 17.0 m × 15.24 m
    # (plants/datacenter/building.py, _geometry; the plenums below them are not floor)
    floor_area_m2=15.24 * 15.24 + 17.0 * 15.24,
    power_observations=("P_ite", "P_hvac"),
    reference_power="P_ite",
    control_loops=(("T_west", "TS_west", 1), ("T_east", "TS_east", 1)),
    description="two-zone data center (fast physics model of the EnergyPlus example)",
    # What the servers see and draw (interval averages), from both simulators.
    signal_names=("T_inlet_west", "T_inlet_east", "ITE_air_west", "ITE_air_east"),
    signal_units=("degC", "degC", "kg/s", "kg/s"),
    flow_demand=(("ITE_air_west", "F_west"), ("ITE_air_east", "F_east")),
    # Both simulators report interval averages over the 15-min step.
    observation_timing="average",
    # Supply air at 16 °C and the paper's fixed 7 kg/s per zone (rule-based, building=False).
    baseline_action=(16.0, 16.0, 7.0, 7.0),
    # The supply-to-zone steady-state gain is ~1.6 K/K (IT power rises with the inlet
    # temperature) and the zone air settles within one 15-min step, so a moderate PI
    # (Kp 0.6, Ki 0.3 per step) tracks without ringing against the 1 K rate limit; the
    # flows stay at the paper's 7 kg/s.
    pid_gains=PIDGains(kp=0.6, ki=0.3, kd=0.0, fixed=(None, None, 7.0, 7.0)),
    # Weather and CPU loading are known (weather file, IT schedule); what no sensor reads is
    # an extra heat gain per zone, entering the air as IT heat does (scale 1 kW, about 2 %
    # of a zone's design IT power).
    additive_loads=(AdditiveLoad("Q_west", "W", "L_west", "P_ite", 1000.0),
                    AdditiveLoad("Q_east", "W", "L_east", "P_ite", 1000.0)),
    planning_horizon_steps=24,      # 6 h of 15-min steps
    # The paper's normalisation (the authors' code): temperatures about the comfort target
    # (23.5 °C) over 30 K, IT power about 100 kW over 100 kW, HVAC power about 5 kW over
    # 10 kW.
    observation_offset=(23.5, 23.5, 23.5, 1e5, 5e3),
    observation_scale=(30.0, 30.0, 30.0, 1e5, 1e4),
    # Each zone's supply set point warms it, its supply flow cools it; the other zone's
    # inputs do not reach it.
    input_effects={"T_west": {"TS_west": 1, "F_west": -1},
                   "T_east": {"TS_east": 1, "F_east": -1}},
    disturbance_names=DISTURBANCE_NAMES,
)

#: Zone names in the order of the spec's per-zone entries.
ZONE_NAMES = ("west", "east")

_MONTH_DAYS = (31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31)


@dataclass(frozen=True)
class Calendar:
    """The one calendar of an episode: 365-day years starting on 1 January of ``first_year``.

    Typical-year weather has no 29 February, so the calendar skips leap years: simulated year
    ``n`` (0, 1, ...) is the ``n``-th non-leap year from ``first_year`` on. The weather
    sampler repeats the file every 365 days and EnergyPlus's run period uses these years, so
    day ``k`` of an episode is the same date on both simulators, across 31 December too.

    Attributes
    ----------
    first_year : int
        A non-leap year whose 1 January is day 0 (2013: a Tuesday, like the example's 1991).
    """

    first_year: int = 2013

    def __post_init__(self):
        if _is_leap(self.first_year):
            raise ValueError(f"Calendar.first_year must not be a leap year, got {self.first_year}")

    def years(self, n: int) -> list[int]:
        """The first ``n`` non-leap years from :attr:`first_year`."""
        out, year = [], self.first_year
        while len(out) < n:
            if not _is_leap(year):
                out.append(year)
            year += 1
        return out

    def date(self, day: int) -> tuple[int, int, int]:
        """``(year, month, day_of_month)`` of episode day ``day`` (0 = 1 January of year 0)."""
        n_year, day_of_year = divmod(checks.count(day, "day", minimum=0), 365)
        month = 0
        while day_of_year >= _MONTH_DAYS[month]:
            day_of_year -= _MONTH_DAYS[month]
            month += 1
        return self.years(n_year + 1)[-1], month + 1, day_of_year + 1

    def spans_leap_day(self, first_day: int, last_day: int) -> bool:
        """True when the years from ``first_day`` to ``last_day`` are not consecutive (a
        leap year was skipped), which a single EnergyPlus run period cannot express."""
        y0, y1 = self.date(first_day)[0], self.date(last_day)[0]
        return y1 - y0 != last_day // 365 - first_day // 365


def _is_leap(year: int) -> bool:
    return year % 4 == 0 and (year % 100 != 0 or year % 400 == 0)


#: The paper's reward on the data center (per zone: each zone's band and target).
_REWARD = RewardTerms.from_spec(DATACENTER_SPEC)


class DataCenterScenario:
    """Weather, CPU loading, calendar and reward of one data-center episode setup.

    Parameters
    ----------
    city : str, optional
        One of the bundled weather files (``"SF"``, ``"Golden"``, ``"Chicago"``,
        ``"Sterling"``); default ``"SF"`` when ``weather`` is not given.
    weather : str or path, optional
        Any EnergyPlus ``.epw`` file, instead of ``city``.
    days : float
        Episode length, days (default 7).
    start_day : int
        Day of the year the episode starts at midnight (0 = 1 January).
    load_noise : float
        Relative standard deviation of the white noise on the CPU loading schedule (0.1),
        drawn per step from the reset seed; both zones share the one schedule, as the
        EnergyPlus example's two ITE objects do.
    repeat_weather : bool
        Let an episode run past the end of the weather file, repeating it every 365 days
        (multi-year studies on typical-year data). Default False: a too-long episode raises.
    lookahead_steps : int
        Disturbance rows drawn past the episode for forecasts (96: one day).
    """

    spec = DATACENTER_SPEC
    disturbance_names = DISTURBANCE_NAMES
    disturbance_units = DISTURBANCE_UNITS
    calendar = Calendar()

    def __init__(self, *, city=None, weather=None, days=7.0, start_day=0, load_noise=0.1,
                 repeat_weather=False, lookahead_steps=96):
        if city is None and weather is None:
            city = "SF"
        self.weather = weather_data.load(city=city, weather=weather)
        self.load_noise = checks.number(load_noise, "load_noise")
        self.repeat_weather = checks.switch(repeat_weather, "repeat_weather")
        self.days = days
        self.start_day = start_day
        self.lookahead_steps = int(lookahead_steps)
        self.steps_per_day = int(round(86400.0 / self.spec.control_interval))
        self.n_steps = int(round(float(days) * self.steps_per_day))
        dt = self.spec.control_interval
        self.t_out = self.weather.sample("dry_bulb", start_day, self.n_steps, dt,
                                         self.lookahead_steps, repeat=self.repeat_weather)
        self.t_dew = self.weather.sample("dew_point", start_day, self.n_steps, dt,
                                         self.lookahead_steps, repeat=self.repeat_weather)
        n = self.n_steps + self.lookahead_steps
        self.schedule = cpu_loading_schedule(((np.arange(n) + 0.5) * dt / 3600.0) % 24.0)

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """Disturbance table ``(n_steps + lookahead_steps, 4)``: ``T_out`` and ``T_dew`` (°C),
        then the noisy CPU loading of West and East (-), one row per control step."""
        noise = rng.standard_normal(len(self.schedule)) * self.load_noise
        loading = np.clip(self.schedule * (1.0 + noise), 0.0, 1.5)
        return np.column_stack([self.t_out, self.t_dew, loading, loading])

    def reward(self, temps, total_power: float) -> float:
        """The paper's reward for the zone temperatures (°C) and total power (W).

        Zhang et al., BuildSys '19, §5.1.2, with λ1 = 0.5, λ2 = 0.1, λP = 1e-5, in the signs
        of the authors' code (github.com/vermouth1992/mbrl-hvac).
        """
        return _REWARD.value(temps, total_power)
