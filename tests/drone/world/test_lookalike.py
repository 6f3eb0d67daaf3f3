import numpy as np
import pytest

from flymimic.drone.eval.protocol import (
    ProtocolConfig,
    balanced_flights,
    fly_one,
    start_pose,
    summarise,
)
from flymimic.drone.policies.base import HoverPolicy
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.geometry import Primitive
from flymimic.drone.world.lookalike import lookalike_centres, looks_like
from flymimic.drone.world.objects import chair, red_camping_chair
from flymimic.drone.world.scene import instantiate, load_scene, scene_from_dict

RED = (0.78, 0.05, 0.06)  # the target chair's colour (objects.red_camping_chair)


def _chair(style, colour=RED, scale=1.1, x=0.0, y=0.0, yaw=0.0):
    return chair(
        x, y, yaw, np.random.default_rng(0), {"style": style, "colour": colour, "scale": scale}
    )


def test_a_twin_of_any_size_and_pose_looks_like_the_target_and_other_types_or_colours_do_not():
    target = red_camping_chair(0.0, 0.0, 0.3, np.random.default_rng(0), {})
    assert looks_like(target, target)
    assert looks_like(_chair("camping", scale=0.7, x=3.0, y=-1.0, yaw=2.0), target)
    assert looks_like(
        _chair("camping", colour=(0.86, 0.1, 0.1)), target
    )  # within the colour tolerance
    assert not looks_like(
        _chair("camping", colour=(0.1, 0.25, 0.7)), target
    )  # a blue camping chair
    assert not looks_like(
        _chair("camping", colour=(0.55, 0.05, 0.06)), target
    )  # a darker red, 0.23 off
    assert not looks_like(_chair("patio"), target)  # red, another type
    assert not looks_like(_chair("stool"), target)
    stretched = _chair("camping")
    stretched[0] = Primitive("box", stretched[0].anchor, (1.0, 0.5, 0.08), RED)  # a wider seat
    assert not looks_like(stretched, target)


def _chairs_scene(colour, styles=("camping",)):
    return scene_from_dict(
        {
            "name": "twins",
            "approach_heading_deg": [
                -10,
                10,
            ],  # the drone starts on the +x side, so chairs beyond the target face it
            "groups": [
                {
                    "kind": "chair",
                    "count": 6,
                    "ring": [3.0, 5.0],
                    "sector_deg": [140, 220],
                    "min_spacing": 1.0,
                    "params": {
                        "styles": list(styles),
                        "colours": [list(colour)],
                        "scale_range": [0.7, 1.3],
                    },
                }
            ],
        }
    )


def test_spans_cover_every_primitive_once_in_footprint_order():
    inst = instantiate(load_scene("urban_patio"), 3)
    assert len(inst.spans) == len(inst.footprints)
    assert [i for a, b in inst.spans for i in range(a, b)] == list(range(len(inst.primitives)))
    a, b = inst.spans[0]  # the target comes first
    assert inst.footprints[0][0] == "red_camping_chair" and looks_like(
        inst.primitives[a:b], red_camping_chair(0, 0, 0, np.random.default_rng(0), {})
    )


def test_every_red_camping_chair_and_nothing_else_is_a_lookalike():
    red = instantiate(_chairs_scene(RED), 0)
    n_chairs = sum(k == "chair" for k, *_ in red.footprints)
    centres = lookalike_centres(red, "red_camping_chair")
    assert n_chairs >= 3 and centres.shape == (n_chairs, 3)
    np.testing.assert_allclose(
        centres[:, :2], [(x, y) for k, x, y, _ in red.footprints if k == "chair"]
    )
    np.testing.assert_allclose(centres[:, 2], red.targets["red_camping_chair"][2])
    assert lookalike_centres(
        instantiate(_chairs_scene(RED, styles=("patio", "stool")), 0), "red_camping_chair"
    ).shape == (0, 3)
    assert lookalike_centres(
        instantiate(_chairs_scene((0.1, 0.25, 0.7)), 0), "red_camping_chair"
    ).shape == (0, 3)
    with pytest.raises(ValueError, match="no primitive spans"):
        lookalike_centres(type(red)(**{**red.__dict__, "spans": []}), "red_camping_chair")


def test_a_flight_counts_the_twins_in_its_first_frame_and_the_summary_keeps_the_count():
    cfg = ProtocolConfig(
        reach_timeout_s=0.3, hold_s=0.1
    )  # the count is taken at the start; end soon after
    counts = {}
    for colour in (RED, (0.1, 0.25, 0.7)):
        world = DroneWorld(_chairs_scene(colour), WorldConfig(renderer="none"))
        results = []
        for f in balanced_flights(3, seed=1):
            res, _ = fly_one(world, HoverPolicy(), f, cfg)
            world.reset(
                f.seed, start_pose(world.spec, f, cfg, world.config.camera.hfov_deg)
            )  # the same start again
            in_view = world.in_view(lookalike_centres(world.scene, world.target))
            assert res.lookalikes_in_view == int(in_view.sum())
            results.append(res)
        counts[colour] = [r.lookalikes_in_view for r in results]
        s = summarise(results, "twins", "hover")
        assert [f["lookalikes_in_view"] for f in s["per_flight"]] == counts[colour]
    assert sum(counts[RED]) > 0 and counts[(0.1, 0.25, 0.7)] == [0, 0, 0]


def test_in_view_agrees_with_the_target_view():
    world = DroneWorld("urban_lawn", WorldConfig(renderer="none"))
    f = balanced_flights(1, seed=2)[0]
    world.reset(f.seed, start_pose(world.spec, f, ProtocolConfig(), world.config.camera.hfov_deg))
    behind = world.camera_eye() - 5.0 * np.array(
        [np.cos(world.state.yaw), np.sin(world.state.yaw), 0.0]
    )
    assert world.target_view().in_view
    assert world.in_view(np.stack([world.target_position(), behind])).tolist() == [True, False]
