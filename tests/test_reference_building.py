"""The default ``datacenter-eplus`` building simulates like the official EnergyPlus example.

The official file (``2ZoneDataCenterHVAC_wEconomizer``, fetched and cached by
:mod:`plants.datacenter.reference`; a failed fetch fails the test) and the generated default
building are driven with the same action sequences through the same plant (``model=`` for
the file) in SF and Chicago. Acceptance: zone temperatures within 0.2 °C RMSE, total power
within 1 % and HVAC power within 3 %.
"""
import numpy as np
import pytest

import plants
from plants.datacenter.eplus import engine_version
from plants.datacenter.reference import check_sequences, load_official_example

DAYS = 7


def _run(env, actions):
    env.reset(seed=0)
    out = [env.step(a)[0] for a in actions]
    env.close()
    return np.array(out)


@pytest.fixture(scope="module")
def official():
    return load_official_example(engine_version())


@pytest.mark.parametrize("city", ["SF", "Chicago"])
def test_default_building_simulates_like_the_official_example(official, city):
    n = DAYS * 96
    for name, actions in check_sequences(n).items():
        ours = _run(plants.make("datacenter-eplus", city=city, days=DAYS), actions)
        ref = _run(plants.make("datacenter-eplus", city=city, days=DAYS, model=official),
                   actions)
        rmse = np.sqrt(((ours[:, 1:3] - ref[:, 1:3]) ** 2).mean(axis=0))
        total = (ours[:, 3] + ours[:, 4]).mean() / (ref[:, 3] + ref[:, 4]).mean() - 1
        hvac = ours[:, 4].mean() / ref[:, 4].mean() - 1
        assert rmse.max() < 0.2, f"{city} {name}: zone RMSE {rmse} °C"
        assert abs(total) < 0.01, f"{city} {name}: total power off by {100 * total:.2f} %"
        assert abs(hvac) < 0.03, f"{city} {name}: HVAC power off by {100 * hvac:.2f} %"


def test_a_model_of_another_version_is_an_error_naming_both(tmp_path):
    import json
    model = load_official_example("24.1")
    path = tmp_path / "old.epJSON"
    path.write_text(json.dumps(model))
    with pytest.raises(ValueError, match=r"EnergyPlus 24\.1 model .* engine is EnergyPlus "
                                         + engine_version().replace(".", r"\.")):
        plants.make("datacenter-eplus", model=str(path), days=1)
    env = plants.make("datacenter-eplus", model=str(path), retag_version=True, days=1)
    env.reset(seed=0)
    assert np.isfinite(env.step([16.0, 16.0, 7.0, 7.0])[0]).all()
    env.close()


def test_a_model_lacking_an_actuator_names_the_missing_object(official):
    import json
    # A valid building whose West fan has another name: it runs, but the plant cannot drive it.
    model = json.loads(json.dumps(official).replace("West Zone Supply Fan", "West Fan"))
    env = plants.make("datacenter-eplus", model=model, days=1)
    with pytest.raises(plants.datacenter.EnergyPlusError,
                       match="lacks .*mass-flow actuator on fan 'West Zone Supply Fan'"):
        env.reset(seed=0)
    env.close()
