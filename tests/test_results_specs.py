"""Results keep their plants' specs and units (issue 14, item 7): a plot or a saved file needs
no plant registry."""
import dataclasses
import json

import plants
import toolkit
from plants.spec_json import spec_from_json, spec_to_json

DAY = toolkit.Scenario(city="SF", days=1)


def unregistered_plant(**options):
    """The embedded data center under a name the registry does not know."""
    env = plants.make("datacenter", **options)
    env.plant_spec = dataclasses.replace(env.plant_spec, name="my-data-center")
    return env


def test_every_registered_spec_survives_json():
    for name in plants.names():
        spec = plants.make(name).plant_spec
        text = json.dumps(spec_to_json(spec), allow_nan=False)
        assert spec_from_json(json.loads(text)) == spec


def test_results_of_an_unregistered_plant_plot_save_and_load(tmp_path):
    results = toolkit.compare(unregistered_plant, ["rule-based", "pid"], DAY, progress=False)
    assert "my-data-center" not in plants.names()
    assert list(results.specs) == ["my-data-center"]
    results.plot()                                   # reads the spec the results carry
    results.save(tmp_path)
    units = json.loads((tmp_path / "units.json").read_text())
    assert units["trajectories"]["T_west"] == "degC"
    assert units["trajectories"]["F_west_req"] == "kg/s"
    assert units["kpis"]["comfort_violation_kh"] == "K·h"
    assert units["kpis"]["energy_kwh"] == "kWh"
    loaded = toolkit.Results.load(tmp_path)
    assert loaded.specs == results.specs
    loaded.plot()


def test_a_sweep_store_keeps_the_spec_and_units(tmp_path):
    grid = {"plant": "datacenter", "controllers": ["pid"], "scenarios": [{"days": 1}]}
    toolkit.sweep(grid, tmp_path, progress=False)
    from toolkit.store import ResultStore
    store = ResultStore(tmp_path)
    (key,) = store.keys()
    record = store.record(key)
    assert record["units"]["T_east"] == "degC" and record["units"]["step"] == "steps"
    assert store.spec(key) == plants.make("datacenter", days=1).plant_spec
    assert toolkit.Results.load(tmp_path).specs["datacenter"] == store.spec(key)
