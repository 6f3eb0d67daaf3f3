import numpy as np
import pytest

from flymimic.drone.eval.protocol import balanced_flights, run_flights
from flymimic.drone.policies.base import Truth
from flymimic.drone.policies.expert import ExpertConfig, ExpertFactory, ExpertPilot
from flymimic.drone.world.drone_world import WorldConfig

ENVS = ["training_woods", "alternative_woods", "urban_lawn", "urban_patio"]


@pytest.mark.slow  # 4 environments of expert flights, ~7 s: CI runs it after the default suite
@pytest.mark.parametrize("env", ENVS)
def test_expert_succeeds_in_every_flight_of_a_small_sample(env):
    # the expert sees the true state, so rendering is skipped here; bench/drone_world.py
    # flies the full 200 per environment with the renderer on
    results = run_flights(
        env, ExpertFactory(), balanced_flights(12, seed=100), world_cfg=WorldConfig(renderer="none")
    )
    assert [r.outcome for r in results] == ["success"] * 12


def test_expert_succeeds_from_the_range_test_distances():
    flights = [f for d in (20.0, 45.0) for f in balanced_flights(3, seed=200, distance=d)]
    results = run_flights(
        "training_woods", ExpertFactory(), flights, world_cfg=WorldConfig(renderer="none")
    )
    assert all(r.outcome == "success" for r in results)


def test_expert_succeeds_with_rendering_on():
    results = run_flights("urban_patio", ExpertFactory(), balanced_flights(1, seed=7))
    assert results[0].outcome == "success"
    assert results[0].closest_distance < 2.0


def test_expert_temperament_varies_between_flights():
    a, b = ExpertFactory()(1), ExpertFactory()(2)
    assert (a.delay, a.cruise, a.standoff) != (b.delay, b.cruise, b.standoff)
    assert 1.0 <= a.standoff <= 2.0


@pytest.mark.parametrize("z, climbs", [(0.5, True), (2.5, False)])
def test_searching_pilot_heads_for_its_transit_altitude(z, climbs):
    # the target behind the drone: the pilot turns towards it and meanwhile changes height
    # towards the transit altitude drawn for this target (here fixed at 1.6 m)
    pilot = ExpertPilot(4, ExpertConfig(transit_altitude=(1.6, 1.6), jitter=0.0))
    truth = Truth(0.0, np.array([0.0, 0.0, z]), 0.0, np.array([-8.0, 0.5, 0.4]))
    pilot.observe_truth(truth)
    vx, _, vz, wz = pilot.act(np.zeros((4, 4, 3), np.uint8), 0.1)
    assert pilot.phase == "search" and vx == 0.0 and abs(wz) == pytest.approx(0.7)
    assert (vz > 0.3) if climbs else (vz < -0.3)
