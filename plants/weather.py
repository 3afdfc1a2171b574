"""Outdoor weather for the plants, read from EnergyPlus weather (EPW) files.

Plants need the outdoor dry-bulb temperature, humidity and pressure at every control
interval of an episode, plus a few intervals of look-ahead for the perfect forecast handed
to controllers. This module reads hourly EPW files (plain ``.epw`` or gzip-compressed
``.epw.gz``) into a :class:`Weather` object, refuses files that are malformed or contain
EPW missing-value markers (so a NaN weather input can never reach a plant), caches parsed
files because plants reload them every episode, and resamples the hourly records onto a
control grid with :meth:`Weather.sample`. The TMY3 files of the four cities of the paper
are bundled in ``plants/data`` (see its README) and are loaded with ``load(city=...)``.

>>> from plants import weather
>>> w = weather.load(city="SF")
>>> w.n_hours
8760
>>> w.sample("dry_bulb", start_day=0, n_steps=96, interval_s=900).shape
(96,)
"""
from __future__ import annotations

import functools
import gzip
import math
import numbers
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from . import checks

__all__ = ["CITIES", "FIELDS", "Weather", "load", "canonical_city", "humidity_ratio",
           "saturation_pressure"]

#: Short city name -> file name of the bundled TMY3 weather file (stored as ``<name>.gz``
#: in ``plants/data``).
CITIES: dict[str, str] = {
    "SF": "USA_CA_San.Francisco.Intl.AP.724940_TMY3.epw",
    "Golden": "USA_CO_Golden-NREL.724666_TMY3.epw",
    "Chicago": "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw",
    "Sterling": "USA_VA_Sterling-Washington.Dulles.Intl.AP.724030_TMY3.epw",
}

# Other accepted spellings (compared lower-case) -> key of CITIES.
_CITY_ALIASES = {
    "san francisco": "SF",
    "golden": "Golden",
    "chicago": "Chicago",
    "sterling": "Sterling",
}

#: Names accepted as ``field`` by :meth:`Weather.sample`, with their units.
FIELDS: dict[str, str] = {
    "dry_bulb": "°C",
    "dew_point": "°C",
    "rel_humidity": "%",
    "pressure": "Pa",
    "humidity_ratio": "kg water / kg dry air",
}

_N_HEADER = 8          # LOCATION ... DATA PERIODS
_N_FIELDS = 35         # fields of one EPW data record
# (0-based column, name used in messages) of the fields parsed from each record.
_COLUMNS = [(0, "year"), (1, "month"), (2, "day"), (3, "hour"), (4, "minute"),
            (6, "dry bulb"), (7, "dew point"), (8, "relative humidity"),
            (9, "atmospheric pressure")]
# Weather field -> (index in _COLUMNS, EPW missing-value marker, valid range). A value at
# or above the marker means "missing" (EPW convention); the valid ranges are the ones
# EnergyPlus enforces when it reads a weather file.
_CHECKS = {
    "dry_bulb": (5, 99.9, (-70.0, 70.0)),
    "dew_point": (6, 99.9, (-70.0, 70.0)),
    "rel_humidity": (7, 999.0, (0.0, 110.0)),
    "pressure": (8, 999999.0, (31000.0, 120000.0)),
}

_MW_RATIO = 0.621945   # molar mass of water / molar mass of dry air (ASHRAE 2017)


# --------------------------------------------------------------------------- psychrometrics

def saturation_pressure(temp_c) -> np.ndarray:
    """Saturation pressure of water vapour, Pa.

    ASHRAE Handbook of Fundamentals (2017), ch. 1, eqs. (5) and (6) (Hyland and Wexler,
    1983): over ice at or below the triple point (0.01 °C), over liquid water above it, as
    EnergyPlus and psychrolib do.

    Parameters
    ----------
    temp_c : array_like
        Temperature, °C (valid from -100 to 200 °C).

    Returns
    -------
    numpy.ndarray
        Saturation vapour pressure, Pa, with the shape of ``temp_c``.
    """
    t = np.asarray(temp_c, dtype=float) + 273.15
    ln_ice = (-5.6745359e3 / t + 6.3925247 - 9.6778430e-3 * t + 6.2215701e-7 * t**2
              + 2.0747825e-9 * t**3 - 9.4840240e-13 * t**4 + 4.1635019 * np.log(t))
    ln_water = (-5.8002206e3 / t + 1.3914993 - 4.8640239e-2 * t + 4.1764768e-5 * t**2
                - 1.4452093e-8 * t**3 + 6.5459673 * np.log(t))
    return np.exp(np.where(t <= 273.16, ln_ice, ln_water))


def humidity_ratio(dew_point_c, pressure_pa) -> np.ndarray:
    """Humidity ratio of moist air from its dew point and total pressure.

    ``W = 0.621945 * p_w / (p - p_w)`` with the vapour pressure ``p_w`` equal to the
    saturation pressure at the dew point (ASHRAE Handbook of Fundamentals 2017, ch. 1,
    eqs. (20) and (36), Hyland-Wexler saturation pressure, see
    :func:`saturation_pressure`).

    Parameters
    ----------
    dew_point_c : array_like
        Dew-point temperature, °C.
    pressure_pa : array_like
        Total (barometric) pressure, Pa; broadcast against ``dew_point_c``.

    Returns
    -------
    numpy.ndarray
        Humidity ratio, kg water / kg dry air.

    Raises
    ------
    ValueError
        If an input is not finite or the vapour pressure is not below the total pressure.

    Examples
    --------
    >>> round(float(humidity_ratio(10.0, 101325.0)), 5)
    0.00763
    """
    dew = np.asarray(dew_point_c, dtype=float)
    p = np.asarray(pressure_pa, dtype=float)
    if not (np.all(np.isfinite(dew)) and np.all(np.isfinite(p))):
        raise ValueError("humidity_ratio: dew point and pressure must be finite")
    pw = saturation_pressure(dew)
    if np.any(pw >= p):
        raise ValueError("humidity_ratio: vapour pressure at the dew point is not below the "
                         "total pressure (pressure must be in Pa)")
    return _MW_RATIO * pw / (p - pw)


# --------------------------------------------------------------------------- Weather

@dataclass(frozen=True, eq=False, repr=False)
class Weather:
    """Hourly weather of one EPW file.

    Record ``i`` (0-based) is the value at the end of hour ``i`` of the year, i.e. at
    ``(i + 1) * 3600`` s after 1 January 00:00 (EnergyPlus convention). The arrays are
    read-only, because one cached object is shared by every plant that loads the file.

    Attributes
    ----------
    name : str
        Location name from the EPW ``LOCATION`` line, e.g. ``"San Francisco Intl Ap"``.
    path : str
        File the data came from.
    dry_bulb : numpy.ndarray
        Outdoor dry-bulb temperature, °C, shape ``(n_hours,)``.
    dew_point : numpy.ndarray
        Outdoor dew-point temperature, °C, shape ``(n_hours,)``.
    rel_humidity : numpy.ndarray
        Outdoor relative humidity, %, shape ``(n_hours,)``.
    pressure : numpy.ndarray
        Atmospheric (station) pressure, Pa, shape ``(n_hours,)``.
    """

    name: str
    path: str
    dry_bulb: np.ndarray
    dew_point: np.ndarray
    rel_humidity: np.ndarray
    pressure: np.ndarray
    _humidity_ratio: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        n = None
        for key in ("dry_bulb", "dew_point", "rel_humidity", "pressure"):
            arr = np.array(getattr(self, key), dtype=float)   # private copy
            if arr.ndim != 1:
                raise ValueError(f"Weather.{key} must be 1-D, got shape {arr.shape}")
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise ValueError(f"Weather.{key} has {arr.size} values, dry_bulb has {n}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Weather.{key} contains non-finite values")
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        if n < 24 or n % 24:
            raise ValueError(f"Weather needs a whole number of days of hourly data, "
                             f"got {n} hours")
        w = humidity_ratio(self.dew_point, self.pressure)
        w.setflags(write=False)
        object.__setattr__(self, "_humidity_ratio", w)

    def __repr__(self):
        return (f"Weather(name={self.name!r}, path={self.path!r}, n_hours={self.n_hours})")

    @property
    def n_hours(self) -> int:
        """Number of hourly records (8760 for a typical year)."""
        return int(self.dry_bulb.size)

    @property
    def n_days(self) -> int:
        """Number of days of data, ``n_hours // 24``."""
        return self.n_hours // 24

    def humidity_ratio(self) -> np.ndarray:
        """Hourly humidity ratio, kg water / kg dry air, shape ``(n_hours,)``.

        Computed once from :attr:`dew_point` and :attr:`pressure` with the module function
        :func:`humidity_ratio`; the returned array is read-only.
        """
        return self._humidity_ratio

    def _hourly(self, field_name: str) -> np.ndarray:
        if field_name == "humidity_ratio":
            return self._humidity_ratio
        if field_name in _CHECKS:
            return getattr(self, field_name)
        raise ValueError(f"unknown weather field {field_name!r}; valid fields are "
                         f"{list(FIELDS)}")

    def sample(self, field: str, start_day: int, n_steps: int, interval_s: float,
               lookahead_steps: int = 0, repeat: bool = False) -> np.ndarray:
        """Weather of each control interval of an episode, as EnergyPlus sees it.

        Interval ``k`` gets the value EnergyPlus uses for its zone timestep: the hourly
        records linearly interpolated at the *end* of the interval, ``t_k = start_day * 86400
        + (k + 1) * interval_s`` seconds after 1 January 00:00 (record ``i`` sits at ``(i +
        1) * 3600`` s). In the episode's first hour EnergyPlus interpolates from the start
        day's own last record (its warm-up days repeat the start day), and so does this.
        Intervals past the end of the file wrap around to its beginning, as suits
        typical-year data. With this convention the embedded plant and EnergyPlus see the
        same outdoor air to rounding (tested), so one weather source serves an episode.

        Parameters
        ----------
        field : str
            One of ``"dry_bulb"`` (°C), ``"dew_point"`` (°C), ``"rel_humidity"`` (%),
            ``"pressure"`` (Pa), ``"humidity_ratio"`` (kg/kg); the humidity ratio is
            interpolated from its hourly values.
        start_day : int
            Day of the year the episode starts at midnight (0 = 1 January).
        n_steps : int
            Number of control intervals of the episode; they must all lie within the file.
        interval_s : float
            Length of one control interval, s.
        lookahead_steps : int, optional
            Extra intervals after the episode (for forecasts); these may wrap past the end
            of the file.
        repeat : bool, optional
            Let the episode itself run past the end of the file, continuing from its
            beginning: typical-year data repeated, for multi-year studies (the paper scores
            its second simulated year). Default False: such an episode is an error, so a
            too-long scenario is never silently wrapped.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_steps + lookahead_steps,)``, in the unit of ``field``.

        Raises
        ------
        ValueError
            If ``field`` is unknown, an argument is out of range, or the episode
            (``start_day * 86400 + n_steps * interval_s``) runs past the end of the data
            and ``repeat`` is False.
        """
        values = self._hourly(field)
        start_day = _as_count("start_day", start_day)
        n_steps = _as_count("n_steps", n_steps)
        lookahead_steps = _as_count("lookahead_steps", lookahead_steps)
        interval_s = checks.number(interval_s, "interval_s (s)", strict=True)
        n = values.size
        end_s = start_day * 86400.0 + n_steps * interval_s
        repeat = checks.switch(repeat, "repeat")
        if end_s > n * 3600.0 + 1e-6 and not repeat:
            raise ValueError(
                f"the scenario (start day {start_day}, {n_steps * interval_s / 86400:g} days) "
                f"is longer than the weather data ({self.n_days} days) in {self.path}; "
                "repeat the typical year with repeat_weather=True (--repeat-weather on the "
                "command line)")
        k = np.arange(n_steps + lookahead_steps, dtype=float)
        hours = (start_day * 86400.0 + (k + 1.0) * interval_s) / 3600.0 - 1.0
        i0 = np.floor(hours + 1e-9)         # an interval ending on the hour takes that record
        frac = np.maximum(hours - i0, 0.0)
        i0 = i0.astype(np.int64)
        a = values[np.mod(i0, n)]
        b = values[np.mod(i0 + 1, n)]
        first_hour = i0 < start_day * 24
        a[first_hour] = values[(start_day * 24 + 23) % n]
        return a + frac * (b - a)


def _as_count(name, value) -> int:
    if not isinstance(value, numbers.Integral):     # counts of steps: no integral floats here
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return checks.count(value, name, minimum=0)


# --------------------------------------------------------------------------- loading

def load(city: str | None = None, weather: str | os.PathLike | None = None) -> Weather:
    """Load the weather of a bundled city or of an EPW file.

    Parsed files are cached (keyed on resolved path, modification time and size), so
    loading the same unchanged file again returns the same :class:`Weather` object.

    Parameters
    ----------
    city : str, optional
        One of :data:`CITIES` (``"SF"``, ``"Golden"``, ``"Chicago"``, ``"Sterling"``) or
        ``"San Francisco"``; case-insensitive. Reads the bundled TMY3 file.
    weather : str or os.PathLike, optional
        Path of an hourly EPW file, plain or gzip-compressed (``.epw.gz``).

    Returns
    -------
    Weather

    Raises
    ------
    ValueError
        If not exactly one of ``city`` and ``weather`` is given, the city is unknown (the
        message lists the valid ones), or the file is not a valid hourly EPW file or
        contains missing-value markers (the message names the file and the line).
    FileNotFoundError
        If the file does not exist.
    """
    if (city is None) == (weather is None):
        raise ValueError("give exactly one of city= (one of "
                         f"{list(CITIES)}) or weather= (path of an EPW file; --city or "
                         "--weather on the command line)")
    if city is not None:
        return _load_path(_bundled_path(city))
    path = Path(os.fspath(weather)).expanduser()
    if not path.is_file():
        hint = ""
        if isinstance(weather, str) and canonical_city(weather) is not None:
            hint = f"; to use the bundled weather of {weather!r} pass city={weather!r}"
        raise FileNotFoundError(f"weather file not found: {str(path)!r}{hint}")
    return _load_path(path)


def canonical_city(city) -> str | None:
    """The key of :data:`CITIES` that ``city`` names (any case, or an alias such as
    ``"San Francisco"``), or None."""
    if not isinstance(city, str):
        return None
    low = city.strip().lower()
    for key in CITIES:
        if key.lower() == low:
            return key
    return _CITY_ALIASES.get(low)


def _bundled_path(city) -> Path:
    key = canonical_city(city)
    if key is None:
        raise ValueError(f"unknown city {city!r}; valid cities are {list(CITIES)} "
                         "(case-insensitive; 'San Francisco' also means SF), or an EPW file: "
                         "weather= with its path (--weather on the command line)")
    res = resources.files(__package__ or "plants").joinpath("data", CITIES[key] + ".gz")
    path = Path(os.fspath(res)) if isinstance(res, os.PathLike) else None
    if path is None or not path.is_file():
        raise FileNotFoundError(
            f"bundled weather file for city {key!r} is missing: {str(res)!r} "
            "(is the package data installed?)")
    return path


def _load_path(path: Path) -> Weather:
    resolved = path.resolve()
    try:
        st = resolved.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"weather file not found: {str(path)!r}") from None
    return _parse_cached(str(resolved), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=32)
def _parse_cached(path: str, mtime_ns: int, size: int) -> Weather:
    # mtime_ns and size are only part of the cache key: an edited file is parsed again.
    return _parse(path)


def _read_text(path: str) -> str:
    with open(path, "rb") as fh:
        raw = fh.read()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise ValueError(f"{path}: not a readable gzip file ({exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _parse(path: str) -> Weather:
    lines = _read_text(path).splitlines()
    if not lines or not lines[0].startswith("LOCATION,"):
        raise ValueError(f"{path}: not an EPW weather file (line 1 is not a LOCATION header)")
    if len(lines) < _N_HEADER:
        raise ValueError(f"{path}: not an EPW weather file (only {len(lines)} lines, the "
                         f"header alone has {_N_HEADER})")
    name = lines[0].split(",")[1].strip() if lines[0].count(",") >= 1 else ""
    periods = lines[_N_HEADER - 1]
    if not periods.startswith("DATA PERIODS,"):
        raise ValueError(f"{path}: line {_N_HEADER} should be the DATA PERIODS header, got "
                         f"{periods[:40]!r}")
    per_hour = periods.split(",")[2].strip() if periods.count(",") >= 2 else ""
    if per_hour != "1":
        raise ValueError(f"{path}: only hourly EPW files are supported (DATA PERIODS says "
                         f"{per_hour!r} records per hour)")

    records = lines[_N_HEADER:]
    while records and not records[-1].strip():
        records.pop()
    n = len(records)
    first_line = _N_HEADER + 1          # 1-based line number of records[0]

    for i, rec in enumerate(records):
        if rec.count(",") != _N_FIELDS - 1:
            raise ValueError(f"{path}: line {first_line + i}: expected {_N_FIELDS} "
                             f"comma-separated fields in an EPW record, found "
                             f"{rec.count(',') + 1}")
    if n < 24 or n % 24:
        raise ValueError(f"{path}: {n} hourly records; an hourly EPW file needs a whole "
                         "number of days (a multiple of 24, at least 24)")

    cols = [c for c, _ in _COLUMNS]
    table = [rec.split(",", 10) for rec in records]
    try:
        data = np.array([[r[c] for c in cols] for r in table], dtype=float)
    except ValueError:
        data = None
    if data is None or not np.all(np.isfinite(data)):
        for i, r in enumerate(table):
            for c, label in _COLUMNS:
                try:
                    ok = math.isfinite(float(r[c]))
                except ValueError:
                    ok = False
                if not ok:
                    raise ValueError(f"{path}: line {first_line + i}: field {c + 1} "
                                     f"({label}) is not a finite number: {r[c]!r}")
        raise AssertionError("unreachable")  # pragma: no cover

    month, day, hour = data[:, 1], data[:, 2], data[:, 3]
    bad = np.flatnonzero(hour != np.arange(n) % 24 + 1)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}: line {first_line + i}: hour is {hour[i]:g}, expected "
                         f"{i % 24 + 1} (records must be hourly, hours 1-24 in order, "
                         "no gaps)")
    if month[0] != 1 or day[0] != 1:
        raise ValueError(f"{path}: line {first_line}: data start on {month[0]:g}/{day[0]:g}, "
                         "but the weather data must start on 1 January")

    fields = {}
    for key, (j, marker, (lo, hi)) in _CHECKS.items():
        values = data[:, j]
        bad = np.flatnonzero(values >= marker)
        what = "the EPW missing-value marker"
        if not bad.size:
            bad = np.flatnonzero((values < lo) | (values > hi))
            what = f"outside the valid range [{lo:g}, {hi:g}]"
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{path}: line {first_line + i} (record {i}, month {month[i]:g} day "
                f"{day[i]:g} hour {hour[i]:g}): {key} = {values[i]:g} is {what}; "
                f"{bad.size} record(s) affected. Fill the gaps before using this file.")
        fields[key] = values
    return Weather(name=name, path=path, **fields)
