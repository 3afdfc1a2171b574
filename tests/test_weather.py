"""Tests of plants.weather: bundled TMY3 files, EPW parsing, errors, sampling, psychrometrics."""
from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from plants import weather
from plants.weather import CITIES, Weather, humidity_ratio, load, saturation_pressure

DATA = Path(weather.__file__).parent / "data"

# Annual mean dry bulb, °C, of the bundled TMY3 files (computed independently with pandas
# from the uncompressed EPW files) and their LOCATION names.
EXPECTED = {
    "SF": (13.794, "San Francisco Intl Ap"),
    "Golden": (9.761, "Denver Centennial  Golden   Nr"),
    "Chicago": (9.988, "Chicago Ohare Intl Ap"),
    "Sterling": (12.671, "Washington Dc Dulles IntL Ar"),
}


def _sf_lines() -> list[str]:
    with gzip.open(DATA / (CITIES["SF"] + ".gz"), "rt") as fh:
        return fh.read().splitlines()


def _write(tmp_path, lines, name="small.epw") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _small(n_days=2) -> list[str]:
    """Header + the first n_days of the SF file: a small valid EPW file."""
    return _sf_lines()[: 8 + 24 * n_days]


def _set_field(line: str, col: int, value: str) -> str:
    parts = line.split(",")
    parts[col] = value
    return ",".join(parts)


# --------------------------------------------------------------------------- bundled data

@pytest.mark.parametrize("city", list(CITIES))
def test_bundled_city_loads(city):
    w = load(city=city)
    mean, name = EXPECTED[city]
    assert isinstance(w, Weather)
    assert w.n_hours == 8760 and w.n_days == 365
    assert w.name == name
    assert Path(w.path).name == CITIES[city] + ".gz"
    for arr in (w.dry_bulb, w.dew_point, w.rel_humidity, w.pressure, w.humidity_ratio()):
        assert arr.shape == (8760,)
        assert np.all(np.isfinite(arr))
        assert not arr.flags.writeable          # shared cached object must not be mutated
    assert abs(w.dry_bulb.mean() - mean) < 0.01
    assert np.all(w.dew_point <= w.dry_bulb + 1e-9)
    assert 0 <= w.rel_humidity.min() and w.rel_humidity.max() <= 100
    assert 75_000 < w.pressure.min() and w.pressure.max() < 105_000


def test_bundled_values_match_first_records():
    w = load(city="SF")
    # 1999,1,1,1,... 7.2,5.6,90,102200 and the last record 11.1,10.6,97,101700
    assert (w.dry_bulb[0], w.dew_point[0], w.rel_humidity[0], w.pressure[0]) == (
        7.2, 5.6, 90.0, 102200.0)
    assert (w.dry_bulb[-1], w.dew_point[-1], w.rel_humidity[-1], w.pressure[-1]) == (
        11.1, 10.6, 97.0, 101700.0)


def test_climates_are_ordered_plausibly():
    mean = {c: load(city=c).dry_bulb.mean() for c in CITIES}
    assert 13.5 < mean["SF"] < 14.2
    assert 9.5 < mean["Chicago"] < 10.5
    assert 9.5 < mean["Golden"] < 10.5
    assert 12.3 < mean["Sterling"] < 13.0
    # Golden (1829 m) has the lowest pressure; SF the mildest winter.
    assert load(city="Golden").pressure.mean() < 83_000
    assert load(city="SF").dry_bulb.min() > load(city="Chicago").dry_bulb.min() + 20


@pytest.mark.parametrize("alias,key", [("sf", "SF"), ("San Francisco", "SF"),
                                       ("SAN FRANCISCO", "SF"), ("chicago", "Chicago"),
                                       (" Golden ", "Golden"), ("STERLING", "Sterling")])
def test_city_aliases_case_insensitive(alias, key):
    assert load(city=alias) is load(city=key)


def test_unknown_city_lists_valid_names():
    with pytest.raises(ValueError) as exc:
        load(city="Paris")
    msg = str(exc.value)
    assert "Paris" in msg
    for name in ["SF", "Golden", "Chicago", "Sterling", "San Francisco"]:
        assert name in msg


@pytest.mark.parametrize("kwargs", [{}, {"city": "SF", "weather": "x.epw"}])
def test_exactly_one_of_city_and_weather(kwargs):
    with pytest.raises(ValueError, match="exactly one"):
        load(**kwargs)


# --------------------------------------------------------------------------- caching

def test_cache_returns_same_object(tmp_path):
    assert load(city="SF") is load(city="SF")
    assert load(city="SF") is load(weather=DATA / (CITIES["SF"] + ".gz"))
    path = _write(tmp_path, _small())
    a = load(weather=path)
    assert load(weather=str(path)) is a
    # An edited file (new mtime/size) is parsed again.
    lines = _small()
    lines[8] = _set_field(lines[8], 6, "8.3")
    path.write_text("\n".join(lines) + "\n")
    later = path.stat().st_mtime_ns + 10**9
    os.utime(path, ns=(later, later))
    b = load(weather=path)
    assert b is not a
    assert b.dry_bulb[0] == 8.3 and a.dry_bulb[0] == 7.2


def test_plain_and_gzip_files_agree(tmp_path):
    lines = _small(3)
    plain = _write(tmp_path, lines, "a.epw")
    gz = tmp_path / "a.epw.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    a, b = load(weather=plain), load(weather=gz)
    assert a.n_hours == b.n_hours == 72
    assert a.name == b.name == "San Francisco Intl Ap"
    for key in ("dry_bulb", "dew_point", "rel_humidity", "pressure"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    np.testing.assert_array_equal(a.dry_bulb, load(city="SF").dry_bulb[:72])


def test_crlf_and_trailing_blank_lines_accepted(tmp_path):
    path = tmp_path / "crlf.epw"
    path.write_bytes(("\r\n".join(_small()) + "\r\n\r\n").encode())
    assert load(weather=path).n_hours == 48


# --------------------------------------------------------------------------- errors

def test_missing_file_raises_file_not_found(tmp_path):
    missing = tmp_path / "nope.epw"
    with pytest.raises(FileNotFoundError, match="nope.epw"):
        load(weather=missing)


def test_city_name_passed_as_weather_gets_hint():
    with pytest.raises(FileNotFoundError, match="city="):
        load(weather="SF")


def _bad(tmp_path, lines, match, name="bad.epw"):
    path = _write(tmp_path, lines, name)
    with pytest.raises(ValueError) as exc:
        load(weather=path)
    msg = str(exc.value)
    assert name in msg, msg
    assert match in msg, msg
    return msg


def test_garbage_text(tmp_path):
    _bad(tmp_path, ["this is not", "a weather file"], "LOCATION")


def test_binary_garbage(tmp_path):
    path = tmp_path / "junk.epw.gz"
    path.write_bytes(b"\x1f\x8b\x08garbage" + bytes(range(256)))
    with pytest.raises(ValueError, match="junk.epw.gz"):
        load(weather=path)


def test_empty_file(tmp_path):
    _bad(tmp_path, [""], "LOCATION")


def test_wrong_column_count(tmp_path):
    lines = _small()
    lines[20] = lines[20] + ",1.0"            # line 21 of the file
    _bad(tmp_path, lines, "line 21")
    lines = _small()
    lines[30] = ",".join(lines[30].split(",")[:10])
    _bad(tmp_path, lines, "line 31")


def test_blank_line_inside_data(tmp_path):
    lines = _small()
    lines[15] = ""
    _bad(tmp_path, lines, "line 16")


def test_non_numeric_value(tmp_path):
    lines = _small()
    lines[11] = _set_field(lines[11], 7, "abc")   # dew point on line 12
    msg = _bad(tmp_path, lines, "line 12")
    assert "dew point" in msg and "abc" in msg
    lines = _small()
    lines[11] = _set_field(lines[11], 6, "nan")
    _bad(tmp_path, lines, "dry bulb")


@pytest.mark.parametrize("col,marker,key", [(6, "99.9", "dry_bulb"), (7, "99.9", "dew_point"),
                                            (8, "999", "rel_humidity"),
                                            (9, "999999", "pressure")])
def test_missing_value_markers(tmp_path, col, marker, key):
    lines = _small()
    lines[8 + 29] = _set_field(lines[8 + 29], col, marker)   # record 29 = day 2, hour 6
    msg = _bad(tmp_path, lines, "line 38")
    assert key in msg and "missing" in msg
    assert "day 2 hour 6" in msg


def test_out_of_range_value(tmp_path):
    lines = _small()
    lines[9] = _set_field(lines[9], 9, "101.3")     # pressure in kPa, not Pa
    _bad(tmp_path, lines, "valid range")


@pytest.mark.parametrize("n_records", [0, 10, 23, 25, 47])
def test_record_count_not_whole_days(tmp_path, n_records):
    lines = _sf_lines()[: 8 + n_records]
    _bad(tmp_path, lines, "multiple of 24")


def test_hours_out_of_order(tmp_path):
    lines = _small()
    lines[12], lines[13] = lines[13], lines[12]
    _bad(tmp_path, lines, "line 13")


def test_not_starting_on_first_of_january(tmp_path):
    lines = _sf_lines()
    _bad(tmp_path, lines[:8] + lines[8 + 24: 8 + 72], "1 January")


def test_subhourly_file_refused(tmp_path):
    lines = _small()
    lines[7] = lines[7].replace("DATA PERIODS,1,1,", "DATA PERIODS,1,4,")
    _bad(tmp_path, lines, "hourly")


# --------------------------------------------------------------------------- sample

def test_sample_at_exact_record_times_returns_records():
    w = load(city="Chicago")
    # interval 7200 s: interval k ends at 7200 (k + 1) s = the time of record 2k + 1.
    got = w.sample("dry_bulb", start_day=0, n_steps=100, interval_s=7200)
    np.testing.assert_array_equal(got, w.dry_bulb[1:201:2])
    got = w.sample("pressure", start_day=40, n_steps=12, interval_s=7200)
    np.testing.assert_array_equal(got, w.pressure[40 * 24 + 1: 40 * 24 + 25: 2])


def test_sample_interpolates_at_the_end_of_each_interval():
    w = load(city="SF")
    x = w.dry_bulb
    # hourly intervals after the first: interval k ends on record k of the day.
    got = w.sample("dry_bulb", start_day=3, n_steps=24, interval_s=3600)
    i = 3 * 24 + np.arange(24)
    np.testing.assert_allclose(got[1:], x[i[1:]], rtol=0, atol=1e-12)
    # 15-min intervals on day 10: interval 5 ends at 1.5 h, halfway from record 0 of that
    # day (1 h) to record 1 (2 h).
    got = w.sample("dew_point", start_day=10, n_steps=96, interval_s=900)
    d = w.dew_point
    assert got[5] == pytest.approx(d[240] + 0.5 * (d[241] - d[240]), abs=1e-12)
    assert got.shape == (96,)


def test_sample_first_hour_starts_from_the_start_days_last_record():
    # EnergyPlus's rule: its warm-up days repeat the start day, so the hour before the
    # episode's first record is that day's last one.
    w = load(city="Golden")
    x = w.dry_bulb
    for day in (0, 100):
        got = w.sample("dry_bulb", start_day=day, n_steps=4, interval_s=900)
        frac = np.array([900, 1800, 2700, 3600]) / 3600
        last, first = x[day * 24 + 23], x[day * 24]
        np.testing.assert_allclose(got, last + frac * (first - last), atol=1e-12)


def test_sample_lookahead_wraps_to_start_of_file():
    w = load(city="Sterling")
    got = w.sample("dry_bulb", start_day=364, n_steps=96, interval_s=900, lookahead_steps=192)
    assert got.shape == (288,)
    # past the file's end the records continue from its beginning (no first-hour rule there)
    np.testing.assert_allclose(got[100:], w.sample("dry_bulb", 0, 192, 900)[4:], atol=1e-12)
    np.testing.assert_allclose(got[96:100], w.dry_bulb[-1] + np.arange(1, 5) / 4
                               * (w.dry_bulb[0] - w.dry_bulb[-1]), atol=1e-12)
    np.testing.assert_allclose(got[:96], w.sample("dry_bulb", 364, 96, 900), atol=1e-12)


def test_sample_lookahead_within_file_continues():
    w = load(city="SF")
    a = w.sample("rel_humidity", 100, 96, 900, lookahead_steps=48)
    b = w.sample("rel_humidity", 100, 144, 900)
    np.testing.assert_array_equal(a, b)


def test_sample_whole_year_fits_one_more_step_does_not():
    w = load(city="SF")
    assert w.sample("dry_bulb", 0, 365 * 96, 900).shape == (365 * 96,)
    assert w.sample("dry_bulb", 358, 7 * 96, 900, lookahead_steps=96).shape == (8 * 96,)
    with pytest.raises(ValueError, match=r"start day 0, 365.01 days.*\(365 days\)"):
        w.sample("dry_bulb", 0, 365 * 96 + 1, 900)
    with pytest.raises(ValueError, match=r"start day 360, 7 days.*longer than the weather "
                                         r"data \(365 days\)"):
        w.sample("dry_bulb", 360, 7 * 96, 900)


def test_sample_too_long_for_small_file(tmp_path):
    w = load(weather=_write(tmp_path, _small(2)))
    assert w.sample("dry_bulb", 1, 24, 3600).shape == (24,)
    with pytest.raises(ValueError, match=r"\(2 days\)"):
        w.sample("dry_bulb", 1, 25, 3600)


def test_sample_unknown_field_and_bad_arguments():
    w = load(city="SF")
    with pytest.raises(ValueError, match="dry_bulb"):
        w.sample("temperature", 0, 10, 900)
    with pytest.raises(ValueError, match="interval_s"):
        w.sample("dry_bulb", 0, 10, 0)
    with pytest.raises(ValueError, match="start_day"):
        w.sample("dry_bulb", -1, 10, 900)
    with pytest.raises(ValueError, match="lookahead_steps"):
        w.sample("dry_bulb", 0, 10, 900, lookahead_steps=-1)


def test_sample_all_fields_finite_and_writable():
    w = load(city="Chicago")
    for f in weather.FIELDS:
        s = w.sample(f, 200, 96, 900, lookahead_steps=12)
        assert s.shape == (108,) and np.all(np.isfinite(s))
        s[0] = 0.0                      # a fresh array, not a view of the cache


# --------------------------------------------------------------------------- psychrometrics

def test_saturation_pressure_matches_reference():
    # Reference values: psychrolib 2.5.0 GetSatVapPres (same ASHRAE 2017 equations).
    t = [-10.0, 0.0, 10.0, 20.0, 30.0]
    ref = [259.9028649521791, 611.1535708907679, 1227.9952754407796, 2338.8037000739814,
           4246.030243592604]
    np.testing.assert_allclose(saturation_pressure(t), ref, rtol=1e-10)


def test_humidity_ratio_plausible_and_vectorised():
    w10 = humidity_ratio(10.0, 101325.0)
    assert 0.0075 < w10 < 0.0078
    assert float(w10) == pytest.approx(0.0076300537032615865, rel=1e-10)   # psychrolib
    assert float(humidity_ratio(-5.0, 80000.0)) == pytest.approx(0.0031392050891625796,
                                                                 rel=1e-10)
    w = humidity_ratio(np.array([-20.0, 0.0, 15.0, 25.0]), 101325.0)
    assert w.shape == (4,) and np.all(np.diff(w) > 0)
    assert humidity_ratio(10.0, 80000.0) > w10        # same dew point, lower pressure
    with pytest.raises(ValueError):
        humidity_ratio(10.0, 101.325)                  # kPa by mistake
    with pytest.raises(ValueError):
        humidity_ratio(np.nan, 101325.0)


def test_weather_humidity_ratio_consistent():
    w = load(city="Sterling")
    hr = w.humidity_ratio()
    np.testing.assert_allclose(hr, humidity_ratio(w.dew_point, w.pressure))
    assert 0.0002 < hr.min() and hr.max() < 0.025
    got = w.sample("humidity_ratio", 0, 50, 7200)
    np.testing.assert_array_equal(got, hr[1:101:2])


def test_weather_can_be_built_directly():
    n = 48
    w = Weather(name="synthetic", path="<memory>", dry_bulb=np.full(n, 20.0),
                dew_point=np.full(n, 10.0), rel_humidity=np.full(n, 52.0),
                pressure=np.full(n, 101325.0))
    assert w.n_hours == n
    np.testing.assert_allclose(w.sample("humidity_ratio", 0, 4, 900),
                               humidity_ratio(10.0, 101325.0))
    with pytest.raises(ValueError):
        Weather(name="x", path="", dry_bulb=np.full(n, np.nan), dew_point=np.zeros(n),
                rel_humidity=np.zeros(n), pressure=np.full(n, 1e5))


def test_sample_repeat_continues_from_the_start_of_the_file():
    w = load(city="SF")
    year = w.sample("dry_bulb", 0, 365 * 96, 900)
    long = w.sample("dry_bulb", 300, 130 * 96, 900, repeat=True)
    # the same values past each episode's first hour (where each starts from its own day)
    np.testing.assert_array_equal(long[4:65 * 96], year[300 * 96 + 4:])
    np.testing.assert_array_equal(long[65 * 96 + 4:], year[4:65 * 96])
    with pytest.raises(ValueError, match="repeat must be True or False"):
        w.sample("dry_bulb", 0, 96, 900, repeat="yes")


def test_datacenter_runs_past_the_year_only_when_asked():
    import plants
    with pytest.raises(ValueError, match="repeat_weather=True"):
        plants.make("datacenter", city="SF", start_day=360, days=10)
    env = plants.make("datacenter", city="SF", start_day=360, days=10, repeat_weather=True)
    jan = plants.make("datacenter", city="SF", start_day=0, days=5)
    np.testing.assert_array_equal(env.unwrapped.scenario.t_out[5 * 96 + 4:10 * 96],
                                  jan.unwrapped.scenario.t_out[4:5 * 96])
    with pytest.raises(ValueError, match="repeat_weather must be True or False"):
        plants.make("datacenter", city="SF", repeat_weather=1)


def test_messages_name_the_command_lines_flags_too():
    with pytest.raises(ValueError, match=r"--weather on the command line"):
        load(city="Paris")
    env_days = 400
    import plants
    with pytest.raises(ValueError, match=r"--repeat-weather"):
        plants.make("datacenter", days=env_days)


def test_a_scenario_spells_a_bundled_city_one_way():
    import toolkit
    assert toolkit.Scenario(city="sf").city == "SF"
    assert toolkit.Scenario(city="San Francisco").name == toolkit.Scenario(city="SF").name
    assert toolkit.Scenario(city="Paris").city == "Paris"     # refused when the plant loads it


def test_the_command_line_names_the_data_centers_city_and_repeats_weather_on_request():
    from toolkit.cli import _scenarios, build_parser
    args = build_parser().parse_args(["compare", "--plant", "datacenter-eplus",
                                      "--repeat-weather", "--days", "2"])
    (scenario,) = _scenarios(args)
    assert scenario.city == "SF" and scenario.name.startswith("SF ")   # not "default"
    assert scenario.plant_options == {"repeat_weather": True}
    args = build_parser().parse_args(["compare", "--city", "sf,chicago"])
    assert [s.city for s in _scenarios(args)] == ["SF", "Chicago"]
