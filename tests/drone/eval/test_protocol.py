import json
from dataclasses import asdict

import numpy as np
import pytest

from flymimic.drone.eval.protocol import (
    FlightResult,
    FlightSpec,
    Judge,
    ProtocolConfig,
    balanced_flights,
    finished_flights,
    flight_file,
    fly_one,
    run_flights,
    score_trajectory,
    start_pose,
    summarise,
)
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.scene import load_scene, scene_from_dict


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


def test_each_crash_names_what_it_hit_and_obstacles_count_only_when_solid():
    judge = Judge(ProtocolConfig())
    assert judge.update(0.1, 5.0, True, (0, 0), 1.5, "tree") == "crash" and judge.hit == "tree"
    judge = Judge(ProtocolConfig())
    assert judge.update(0.1, 0.2, True, (0, 0), 1.5) == "crash" and judge.hit == "target"
    judge = Judge(ProtocolConfig())
    assert judge.update(0.1, 5.0, True, (0, 0), 0.05) == "crash" and judge.hit == "ground"
    judge = Judge(ProtocolConfig(solid_obstacles=False))
    assert judge.update(0.1, 5.0, True, (0, 0), 1.5, "tree") is None and judge.hit is None


class _Sideways:
    """Flies left (body +y) at 2.5 m/s."""

    def reset(self) -> None:
        pass

    def act(self, frame, dt):
        return np.array([0.0, 2.5, 0.0, 0.0])


def test_flying_into_a_building_is_a_crash_that_names_the_building():
    # the start is 10 m west of the target, facing it; a block stands 4.5 m north of the
    # approach, beside the corridor (so the scene keeps it), across the drone's sideways path
    block = {
        "kind": "building",
        "positions": [[-8.0, 6.5]],
        "yaw_deg": 0,
        "params": {"width": [6, 6], "depth": [4, 4], "floors": [2, 3]},
    }
    spec = scene_from_dict(
        {"name": "block", "approach_heading_deg": 180, "target_yaw_deg": 0, "groups": [block]}
    )
    world = DroneWorld(spec, WorldConfig(renderer="none", wind_scale=0.0))
    flight = FlightSpec(0, "centre", 10.0)
    res, _ = fly_one(world, _Sideways(), flight, ProtocolConfig())
    assert res.outcome == "crash" and res.hit == "building" and res.start_redraws == 0
    y = res.path[-1][2]
    assert 4.5 - 0.45 - 0.26 <= y <= 4.5 - 0.45 + 1e-6  # the body meets the wall (step 0.25 m)
    assert summarise([res], "block", "sideways")["crashes_by_hit"] == {"building": 1}
    ghost, _ = fly_one(world, _Sideways(), flight, ProtocolConfig(solid_obstacles=False))
    assert ghost.outcome != "crash" and ghost.hit is None  # the old rule: it flies through


def test_flights_kept_before_crashes_named_what_they_hit_are_read_back(tmp_path):
    cfg = ProtocolConfig()
    flight = FlightSpec(4, "left", 10.0)
    flown_with = {"key": {"candidate": "expert"}, "protocol": asdict(cfg)}
    old = asdict(FlightResult(4, "left", 10.0, "crash", 3.0, 0.3, None))
    del old["hit"], old["start_redraws"]  # what a flight file held before
    path = flight_file(tmp_path, flight)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({**old, "flown_with": json.loads(json.dumps(flown_with))}))
    done = finished_flights(tmp_path, [flight], json.loads(json.dumps(flown_with)))
    (res,) = done.values()
    assert res.outcome == "crash" and res.hit is None and res.start_redraws == 0
    assert summarise([res], "x", "y")["crashes_by_hit"] == {"unknown": 1}
