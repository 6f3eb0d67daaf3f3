import numpy as np
import pytest

from flymimic.drone.eval.protocol import (
    ProtocolConfig,
    balanced_flights,
    fly_one,
    run_flights,
    score_trajectory,
    start_pose,
    summarise,
)
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.scene import load_scene


def _traj(seconds, distance, in_view=True, offset=(0.0, 0.0), dt=0.1):
    t = np.arange(1, int(round(seconds / dt)) + 1) * dt
    d = (
        np.broadcast_to(np.asarray(distance, float), t.shape)
        if np.ndim(distance) == 0
        else np.asarray(distance)
    )
    v = (
        np.broadcast_to(np.asarray(in_view), t.shape)
        if np.ndim(in_view) == 0
        else np.asarray(in_view)
    )
    o = np.broadcast_to(np.asarray(offset, float), (len(t), 2))
    return t, d, v, o


def test_ten_seconds_centred_within_two_metres_is_success_at_ten_seconds_of_hold():
    t = np.arange(1, 301) * 0.1
    d = np.where(t < 5.0 - 1e-9, 10.0 - t * 1.5, 1.5)  # approach, then hover at 1.5 m from t = 5 s
    outcome, when = score_trajectory(t, d, np.ones_like(t, bool), np.zeros((len(t), 2)))
    assert outcome == "success"
    assert when == pytest.approx(15.0, abs=0.11)


def test_hold_is_restarted_when_target_leaves_the_centre():
    t, d, v, o = _traj(40.0, 1.5)
    o = o.copy()
    o[(t > 8.0) & (t < 8.5), 0] = 0.6  # a brief off-centre moment breaks the hold
    outcome, when = score_trajectory(t, d, v, o)
    assert outcome == "success"
    assert when == pytest.approx(18.5, abs=0.11)


def test_target_out_of_view_beyond_grace_is_loss_of_target():
    t, d, _, o = _traj(30.0, 8.0)
    v = t < 3.0  # lost from 3 s on and never recovered
    outcome, when = score_trajectory(t, d, v, o)
    assert outcome == "lost_target"
    assert when == pytest.approx(3.0 + ProtocolConfig().lost_grace_s, abs=0.11)


def test_short_loss_of_view_is_recovered():
    t, d, v, o = _traj(30.0, 1.5)
    v = ~((t > 1.0) & (t < 2.0))
    assert score_trajectory(t, d, v, o)[0] == "success"


def test_hovering_with_target_in_sight_but_far_is_timeout_at_thirty_seconds():
    t, d, v, o = _traj(45.0, 9.0)
    outcome, when = score_trajectory(t, d, v, o)
    assert outcome == "timeout"
    assert when == pytest.approx(30.0, abs=0.11)


def test_hold_under_way_at_the_deadline_may_finish():
    t = np.arange(1, 451) * 0.1
    d = np.where(t < 25.0, 5.0, 1.5)
    outcome, when = score_trajectory(t, d, np.ones_like(t, bool), np.zeros((len(t), 2)))
    assert (outcome, round(when, 1)) == ("success", 35.0)


def test_range_test_deadline_scales_with_start_distance():
    t, d, v, o = _traj(200.0, 9.0)
    assert score_trajectory(t, d, v, o, distance_start=45.0)[1] == pytest.approx(135.0, abs=0.11)
    fixed = ProtocolConfig(timeout_scales_with_distance=False)
    assert score_trajectory(t, d, v, o, cfg=fixed, distance_start=45.0)[1] == pytest.approx(
        30.0, abs=0.11
    )


def test_flying_into_the_target_is_a_crash():
    t, d, v, o = _traj(10.0, 0.2)
    assert score_trajectory(t, d, v, o)[0] == "crash"


def test_starts_are_balanced_and_put_the_target_in_view_at_its_slot():
    spec = load_scene("urban_lawn")
    flights = balanced_flights(6, seed=3)
    assert [f.slot for f in flights] == ["left", "centre", "right"] * 2
    world = DroneWorld(spec, WorldConfig(renderer="none"))
    cfg = ProtocolConfig()
    offsets, alts = [], []
    for f in flights[:3]:
        start = start_pose(spec, f, cfg, world.config.camera.hfov_deg)
        world.reset(f.seed, start)
        view = world.target_view()
        assert view.in_view
        assert view.distance == pytest.approx(10.0, rel=0.08)
        offsets.append(view.offset[0])
        alts.append(start.position[2])
    assert offsets[0] < -0.25 < offsets[1] < 0.25 < offsets[2]
    assert alts[0] < alts[1] < alts[2]


def test_flight_seed_alone_fixes_start_and_wind():
    world = DroneWorld("training_woods", WorldConfig(renderer="none"))
    from flymimic.drone.policies.base import HoverPolicy

    f = balanced_flights(1, seed=11)[0]
    a, _ = fly_one(world, HoverPolicy(), f, ProtocolConfig())
    b, _ = fly_one(world, HoverPolicy(), f, ProtocolConfig())
    assert a.path == b.path
    assert a.outcome == "timeout"  # hovering with no intent is the thesis's timeout case


def test_summary_counts_outcomes():
    from flymimic.drone.eval.protocol import FlightResult

    rs = [
        FlightResult(i, "centre", 10.0, o, 1.0, 1.0, None)
        for i, o in enumerate(["success", "success", "timeout", "lost_target"])
    ]
    s = summarise(rs, "urban_patio", "expert")
    assert s["success_rate"] == 0.5
    assert s["outcomes"] == {"success": 2, "lost_target": 1, "timeout": 1, "crash": 0}
    assert len(s["per_flight"]) == 4


@pytest.mark.slow
def test_parallel_workers_give_the_same_results_as_one_process():
    from flymimic.drone.policies.expert import ExpertFactory

    flights = balanced_flights(2, seed=5)
    one = run_flights("urban_lawn", ExpertFactory(), flights)
    two = run_flights("urban_lawn", ExpertFactory(), flights, workers=2)
    assert [r.path for r in one] == [r.path for r in two]
