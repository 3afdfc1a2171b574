"""An estimator run on its own over a recorded rollout estimates what no sensor reads."""
import numpy as np
import pytest

import plants
import toolkit


@pytest.fixture(scope="module")
def single_zone_pid():
    env = plants.make("single-zone", days=0.2)
    result = toolkit.rollout("single-zone", "pid", toolkit.Scenario(days=0.2))
    return env.model(), result


@pytest.mark.parametrize("estimator", ["kalman", "observer"])
def test_the_unmeasured_load_is_estimated_from_the_sensors(single_zone_pid, estimator):
    model, result = single_zone_pid
    table = toolkit.estimate(result.trajectory, result.spec, model, estimator)
    assert list(table.columns) == ["step", *model.state_names, "Qo", "Mo"]
    assert len(table) == len(result.trajectory) and np.isfinite(table.to_numpy()).all()
    true = result.trajectory["d_Qo"].to_numpy()           # recorded, never shown to it
    nominal = model.d0[list(model.disturbance_names).index("Qo")]
    late = slice(len(true) // 2, None)                      # after it has converged
    error = np.sqrt(np.mean((table["Qo"].to_numpy()[late] - true[late]) ** 2))
    assert error < 0.3 * np.sqrt(np.mean((nominal - true[late]) ** 2))
    # the measured zone temperature is followed closely
    assert np.abs(table["T3"].to_numpy()[late] - result.trajectory["T3"].to_numpy()[late]).max() < 0.1


def test_bad_input_is_named(single_zone_pid):
    model, result = single_zone_pid
    both = result.trajectory.assign(controller=["a", "b"] * (len(result.trajectory) // 2)
                                    + ["a"] * (len(result.trajectory) % 2))
    with pytest.raises(ValueError, match="one rollout"):
        toolkit.estimate(both, result.spec, model)
    with pytest.raises(ValueError, match=r"lacks the columns \['T3'\]"):
        toolkit.estimate(result.trajectory.drop(columns="T3"), result.spec, model)
    with pytest.raises(ValueError, match="unknown estimator"):
        toolkit.estimate(result.trajectory, result.spec, model, "magic")
