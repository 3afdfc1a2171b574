"""BOPTEST's KPI names (Blum et al. 2021) next to the toolkit's own: thermal discomfort per zone,
HVAC energy and peak demand per floor area, computation time over the control step."""
import numpy as np
import pytest

import toolkit
from toolkit import metrics


@pytest.fixture(scope="module")
def pid_day():
    return toolkit.rollout("datacenter", "pid", toolkit.Scenario(city="SF", days=1))


def test_boptest_kpis_follow_their_definitions(pid_day):
    traj, spec = pid_day.trajectory, pid_day.spec
    assert spec.floor_area_m2 == pytest.approx(15.24 * 15.24 + 17.0 * 15.24)
    row = metrics.kpis(traj, spec)
    assert row["tdis_tot"] == pytest.approx(row["comfort_violation_kh"] / 2)   # two zones
    assert row["ener_tot"] == pytest.approx(row["hvac_energy_kwh"] / spec.floor_area_m2)
    peak_kw = traj["P_hvac"].max() / 1000.0
    assert row["pele_tot"] == pytest.approx(peak_kw / spec.floor_area_m2)
    assert row["pele_tot"] * spec.floor_area_m2 * 24 >= row["hvac_energy_kwh"]   # peak ≥ mean
    assert row["time_rat"] == pytest.approx(traj["decision_ms"].mean() / 1000 / 900.0)
    units = metrics.kpi_units(spec, ["tdis_tot", "ener_tot", "pele_tot", "time_rat"])
    assert units == {"tdis_tot": "K·h/zone", "ener_tot": "kWh/m²", "pele_tot": "kW/m²",
                     "time_rat": "-"}


def test_a_plant_without_a_floor_has_no_per_area_kpis():
    result = toolkit.rollout("single-zone", "pid", toolkit.Scenario(days=0.05))
    row = metrics.kpis(result.trajectory, result.spec)
    assert "tdis_tot" in row and "ener_tot" not in row and np.isfinite(row["tdis_tot"])
    with pytest.raises(ValueError, match="floor area"):
        metrics.ener_tot(result.trajectory, result.spec)
