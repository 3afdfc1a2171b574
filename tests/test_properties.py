"""Property tests (hypothesis) of the safety layer, the rollout loop and the KPI functions.

Whatever a controller returns (random, extreme, NaN, infinite or wrongly shaped actions), the
plant never receives an action outside its bounds or moving faster than its rate limit, and
every intervention is counted; two runs of a scenario with the same seed are identical; the
KPIs equal values computed by hand with plain loops.
"""
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import plants
import toolkit
from controllers.base import BaseController
from toolkit import metrics
from plants.actions import SafetyLayer

DataCenter = plants.plant_class("datacenter")
SPEC = DataCenter.plant_spec
LOW, HIGH, STEP = SPEC.low, SPEC.high, SPEC.max_change
DAY = toolkit.Scenario(city="SF", days=1)
N_STEPS = 96
FEW = settings(max_examples=25, deadline=None)

# Any float (NaN, ±inf, ±1e308 and subnormals included), the bounds themselves, huge values,
# and ordinary values around the actuators' range.
action_entry = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([-1e300, 1e300, -0.0, *SPEC.action_low, *SPEC.action_high]),
    st.floats(0.0, 30.0))
request = st.lists(action_entry, min_size=SPEC.n_act, max_size=SPEC.n_act)
wrong_action = st.sampled_from([np.zeros(SPEC.n_act - 1), np.zeros(SPEC.n_act + 1),
                                np.zeros((2, 2)), 18.0, None, "warm", [18, 18, "x", 7], []])


def within_rate_limit(applied, previous):
    return np.all(np.abs(applied - previous) <= STEP * (1 + 1e-12) + 1e-12)


# ---------------------------------------------------------------------------- safety layer
@FEW
@given(requests=st.lists(request, min_size=1, max_size=40),
       start=st.lists(st.floats(0.0, 1.0), min_size=SPEC.n_act, max_size=SPEC.n_act))
def test_safety_layer_output_is_always_bounded_rate_limited_and_counted(requests, start):
    layer = SafetyLayer(SPEC)
    previous = LOW + np.array(start) * (HIGH - LOW)
    expected_interventions = 0
    for req in requests:
        res = layer.apply(req, previous)
        assert np.all(np.isfinite(res.action))
        assert np.all(res.action >= LOW) and np.all(res.action <= HIGH)
        assert within_rate_limit(res.action, previous)
        changed = not np.array_equal(res.action, np.asarray(req, dtype=float))  # NaN differs
        assert res.intervened == changed
        assert list(res.non_finite) == [not math.isfinite(r) for r in req]
        expected_interventions += changed
        previous = res.action
    assert layer.interventions == expected_interventions


@FEW
@given(bad=wrong_action)
def test_safety_layer_refuses_wrongly_shaped_or_non_numeric_actions(bad):
    with pytest.raises((TypeError, ValueError), match="action must"):
        SafetyLayer(SPEC).apply(bad, np.array(SPEC.nominal_action))


# ---------------------------------------------------------------------------- rollout loop
class Recording(DataCenter):
    """The data center, logging every action it receives in ``self.received``."""

    def __init__(self, received: list, **options):
        super().__init__(**options)
        self.received = received

    def step(self, action):
        self.received.append(np.array(action, dtype=float))
        return super().step(action)


class Replay(BaseController):
    """Plays a schedule of requests in a loop; at ``bad_step`` returns ``bad`` instead."""

    name = "replay"
    schedule: tuple = ()
    bad_step: int | None = None
    bad: object = None

    def act(self, obs, info):
        k = info["step"]
        if k == self.bad_step:
            return self.bad
        return list(self.schedule[k % len(self.schedule)])


def run_recorded(controller):
    received = []
    factory = lambda **options: Recording(received, **options)   # noqa: E731
    return received, (lambda: toolkit.rollout(factory, controller, DAY))


@FEW
@given(schedule=st.lists(request, min_size=1, max_size=24))
def test_the_plant_never_receives_an_unsafe_action_and_every_intervention_is_counted(schedule):
    received, run = run_recorded(Replay(schedule=schedule))
    traj = run().trajectory
    assert len(received) == len(traj) == N_STEPS
    applied = np.array(received)
    assert np.all(applied >= LOW) and np.all(applied <= HIGH)
    assert within_rate_limit(applied, np.vstack([SPEC.nominal_action, applied[:-1]]))
    asked = np.array([schedule[k % len(schedule)] for k in range(N_STEPS)], dtype=float)
    changed = [not np.array_equal(a, r) for a, r in zip(applied, asked)]
    assert list(traj["intervened"]) == changed
    assert metrics.clipped_steps(traj) == sum(changed)
    np.testing.assert_array_equal(traj[list(SPEC.action_names)].to_numpy(), applied)
    np.testing.assert_array_equal(traj[[f"{n}_req" for n in SPEC.action_names]].to_numpy(),
                                  asked)


@FEW
@given(schedule=st.lists(request, min_size=1, max_size=8), bad_step=st.integers(0, N_STEPS - 1),
       bad=wrong_action)
def test_a_wrongly_shaped_action_stops_the_rollout_before_the_plant_sees_it(schedule, bad_step,
                                                                            bad):
    received, run = run_recorded(Replay(schedule=schedule, bad_step=bad_step, bad=bad))
    with pytest.raises(toolkit.RolloutError,
                       match=rf"controller 'replay'.*unusable action at step {bad_step}:"):
        run()
    assert len(received) == bad_step
    if received:
        applied = np.array(received)
        assert np.all(applied >= LOW) and np.all(applied <= HIGH)


class RandomWalk(BaseController):
    """Random requests from the generator seeded by reset(seed), often out of range."""

    name = "random-walk"

    def act(self, obs, info):
        return self.rng.uniform(LOW - 3.0, HIGH + 3.0)


@FEW
@given(seed=st.integers(0, 2**32 - 1), controller=st.sampled_from(["pid", "rule-based",
                                                                  "random-walk"]))
def test_two_runs_with_the_same_seed_give_identical_trajectories(seed, controller):
    scenario = toolkit.Scenario(city="SF", days=1, seed=seed)
    make = (lambda: RandomWalk()) if controller == "random-walk" else (lambda: controller)
    first = toolkit.rollout("datacenter", make(), scenario).trajectory
    second = toolkit.rollout("datacenter", make(), scenario).trajectory
    pd.testing.assert_frame_equal(first.drop(columns="decision_ms"),
                                  second.drop(columns="decision_ms"), check_exact=True)
    other = toolkit.rollout("datacenter", make(), toolkit.Scenario(city="SF", days=1,
                                                                   seed=seed + 1)).trajectory
    assert not np.array_equal(first["d_L_west"], other["d_L_west"])


# ------------------------------------------------------------------------------------ KPIs
temperature = st.one_of(st.floats(15.0, 30.0),
                        st.sampled_from([22.0, 25.0, 21.999, 25.001]))   # the band's edges
step_values = st.tuples(temperature, temperature, st.floats(1e3, 2e5), st.floats(0.0, 5e4))


def by_hand(rows):
    """The KPIs with plain loops: days of 96 steps of 0.25 h, band 22–25 °C for both zones."""
    days = {}
    for k, row in enumerate(rows):
        days.setdefault(k // 96, []).append(row)
    daily_kw, daily_tvr = [], []
    for day in days.values():
        daily_kw.append(sum(p_ite + p_hvac for _, _, p_ite, p_hvac in day) / len(day) / 1000)
        outside = [any(t < 22.0 or t > 25.0 for t in (tw, te)) for tw, te, _, _ in day]
        daily_tvr.append(sum(outside) / len(day))
    kh = sum((max(22.0 - t, 0.0) + max(t - 25.0, 0.0)) * 0.25
             for tw, te, _, _ in rows for t in (tw, te))
    total = sum(p_ite + p_hvac for _, _, p_ite, p_hvac in rows)
    it = sum(p_ite for _, _, p_ite, _ in rows)
    return {"daily_avg_power_kw": sum(daily_kw) / len(daily_kw),
            "tvr": sum(daily_tvr) / len(daily_tvr), "comfort_violation_kh": kh,
            "pue": total / it, "energy_kwh": total * 0.25 / 1000}


@FEW
@given(rows=st.lists(step_values, min_size=1, max_size=3 * 96))
def test_kpis_agree_with_hand_computed_values(rows):
    t_west, t_east, p_ite, p_hvac = map(np.array, zip(*rows))
    traj = pd.DataFrame({"step": np.arange(len(rows)), "T_west": t_west, "T_east": t_east,
                         "P_ite": p_ite, "P_hvac": p_hvac})
    expected = by_hand(rows)
    for name, value in expected.items():
        got = metrics.KPI_FUNCTIONS[name](traj, SPEC)
        assert got == pytest.approx(value, rel=1e-9, abs=1e-12), name
