"""Results as Parquet and as an xarray Dataset, with their units (issue 16, item 5)."""
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import toolkit
from toolkit.results import ID_COLUMNS

pq = pytest.importorskip("pyarrow.parquet")
xr = pytest.importorskip("xarray")

LONG = toolkit.Scenario(days=0.25)              # 24 data-center steps
SHORT = toolkit.Scenario(days=0.125, seed=1)    # 12


class FailsAtOnce:
    name = "fails"

    def reset(self, spec, model, seed):
        pass

    def act(self, obs, info):
        raise ZeroDivisionError("oops")

    def observe(self, transition):
        pass


@pytest.fixture(scope="module")
def results():
    """Two plants (°C and °F), two scenarios of different lengths, two controllers, one
    failed rollout."""
    return toolkit.compare(["datacenter", "single-zone"],
                           {"rule-based": "rule-based", "pid": "pid", "fails": FailsAtOnce()},
                           [LONG, SHORT], progress=False, raise_on_error=False)


# ------------------------------------------------------------------------------ Parquet
def test_parquet_round_trip_keeps_table_trajectories_errors_specs_and_units(results, tmp_path):
    assert results.errors and len(results.table) == 8      # the fixture has all it should
    out = results.to_parquet(tmp_path / "run")
    assert sorted(p.name for p in out.iterdir()) == [
        "errors.json", "kpis.parquet", "specs.json", "trajectories.parquet"]
    for back in (toolkit.Results.from_parquet(out), toolkit.Results.load(out)):
        pd.testing.assert_frame_equal(back.table, results.table)        # dtypes included
        pd.testing.assert_frame_equal(back.trajectories, results.trajectories)
        assert back.errors == results.errors
        assert back.specs == results.specs
        assert back.units() == results.units()
    units = results.units()
    # the units are in each file itself, for any Parquet reader ...
    stored = json.loads(pq.read_schema(out / "kpis.parquet").metadata[b"units"])
    assert stored == units["kpis"]
    assert stored["energy_kwh"] == "kWh" and stored["clipped_steps"] == "steps"
    assert stored["comfort_violation_kh"] == "K·h | degF·h"     # the two plants' units
    stored = json.loads(pq.read_schema(out / "trajectories.parquet").metadata[b"units"])
    assert stored == units["trajectories"] and stored["T_west"] == "degC"
    # ... and pandas gives them as attrs
    frame = pd.read_parquet(out / "trajectories.parquet")
    assert frame.attrs["units"] == units["trajectories"]
    assert pd.read_parquet(out / "kpis.parquet").attrs["units"]["time_rat"] == "-"


def test_parquet_of_empty_results_round_trips(tmp_path):
    empty = toolkit.Results(pd.DataFrame(columns=ID_COLUMNS), pd.DataFrame(),
                            {("datacenter", "s", "c"): "RolloutError: boom"})
    back = toolkit.Results.load(empty.to_parquet(tmp_path))
    pd.testing.assert_frame_equal(back.table, empty.table)
    pd.testing.assert_frame_equal(back.trajectories, empty.trajectories)
    assert back.errors == empty.errors


def test_parquet_refuses_a_file_and_a_directory_without_results(results, tmp_path):
    a_file = tmp_path / "taken"
    a_file.write_text("mine")
    with pytest.raises(FileExistsError, match="is a file; to_parquet writes a directory"):
        results.to_parquet(a_file)
    assert a_file.read_text() == "mine"
    with pytest.raises(FileNotFoundError, match="kpis.parquet missing"):
        toolkit.Results.from_parquet(tmp_path)
    with pytest.raises(FileNotFoundError, match="kpis.csv or kpis.parquet missing"):
        toolkit.Results.load(tmp_path)


@pytest.mark.parametrize("module, call", [
    ("pyarrow", lambda r, path: r.to_parquet(path)),
    ("pyarrow", lambda r, path: toolkit.Results.from_parquet(path)),
    ("xarray", lambda r, path: r.to_xarray()),
])
def test_a_missing_library_names_the_extra(results, tmp_path, monkeypatch, module, call):
    for name in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.setitem(sys.modules, name, None)     # import now fails
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match=rf"needs {module}: pip install "
                                          r"'hvac-control-toolkit\[analysis\]'"):
        call(results, tmp_path)


def test_import_toolkit_leaves_xarray_unimported():
    # (pyarrow is imported by pandas itself where it is installed)
    out = subprocess.run([sys.executable, "-c",
                          "import sys, toolkit; print('xarray' in sys.modules)"],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------------------- xarray
def test_xarray_dataset_has_the_trajectories_and_kpis_with_units(results):
    ds = results.to_xarray()
    table, traj, units = results.table, results.trajectories, results.units()
    # dimensions in the table's order (not sorted), the longest rollout's steps
    assert list(ds["plant"].values) == ["datacenter", "single-zone"]
    assert list(ds["scenario"].values) == [LONG.name, SHORT.name]
    assert list(ds["controller"].values) == ["rule-based", "pid"]     # the failed one: none
    assert ds.sizes["step"] == traj["step"].max() + 1
    assert ds["T_west"].dims == ("plant", "scenario", "controller", "step")
    assert ds["energy_kwh"].dims == ("plant", "scenario", "controller")
    assert "time_s" in ds.coords and ds["time_s"].dims == ds["T_west"].dims
    # every trajectory and KPI column is there, with its unit
    for column in traj.columns.drop([*ID_COLUMNS, "step"]):
        assert ds[column].attrs["units"] == units["trajectories"][column], column
    for column in table.columns.drop(ID_COLUMNS):
        assert ds[column].attrs["units"] == units["kpis"][column], column
    assert ds["T_west"].attrs["units"] == "degC" and ds["P_hvac"].attrs["units"] == "W"
    assert ds["time_s"].attrs["units"] == "s" and ds["step"].attrs["units"] == "steps"
    assert ds["comfort_violation_kh"].attrs["units"] == "K·h | degF·h"
    assert ds["daily_avg_power_kw"].attrs["long_name"] == "daily average power"
    # values where the DataFrames have them
    for i in (0, 5, len(traj) // 2, len(traj) - 1):
        row = traj.iloc[i]
        at = ds.sel(plant=row["plant"], scenario=row["scenario"], controller=row["controller"],
                    step=row["step"])
        for column in ("time_s", "reward", "decision_ms", "phase"):
            assert at[column].item() == row[column], (i, column)
    for i in (0, 3, len(table) - 1):
        row = table.iloc[i]
        at = ds.sel(plant=row["plant"], scenario=row["scenario"], controller=row["controller"])
        for column in ("energy_kwh", "tvr", "steps", "is_oracle"):
            assert at[column].item() == row[column], (i, column)
    # NaN past the end of the shorter scenario and for another plant's observations
    short = ds["T_west"].sel(plant="datacenter", scenario=SHORT.name, controller="pid")
    assert np.isfinite(short.values[:12]).all() and np.isnan(short.values[12:]).all()
    assert np.isnan(ds["T_west"].sel(plant="single-zone")).all()


def test_xarray_has_a_code_version_dimension_for_results_of_several_versions(results):
    two = toolkit.Results(
        pd.concat([results.table.assign(code_version=v) for v in ("a", "b")],
                  ignore_index=True),
        pd.concat([results.trajectories.assign(code_version=v) for v in ("a", "b")],
                  ignore_index=True), specs=results.specs)
    ds = two.to_xarray()
    assert list(ds["code_version"].values) == ["a", "b"]
    assert ds["energy_kwh"].dims == ("plant", "scenario", "controller", "code_version")
    np.testing.assert_array_equal(ds["energy_kwh"].sel(code_version="a"),
                                  ds["energy_kwh"].sel(code_version="b"))


def test_xarray_refuses_ambiguous_results(results):
    twice = toolkit.Results(pd.concat([results.table, results.table], ignore_index=True),
                            results.trajectories, specs=results.specs)
    with pytest.raises(ValueError, match="KPI table have several rows for .*'datacenter'"):
        twice.to_xarray()
    clash = toolkit.Results(results.table.assign(reward=1.0), results.trajectories,
                            specs=results.specs)
    with pytest.raises(ValueError, match=r"KPI columns \['reward'\] have the names of "
                                         "trajectory columns"):
        clash.to_xarray()
