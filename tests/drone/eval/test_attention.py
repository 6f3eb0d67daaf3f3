import json

import numpy as np
import pytest
import torch
from PIL import Image

from flymimic.drone.eval.attention import (
    UNTRAINED_SEEDS,
    head_maps,
    mass_in_box,
    overlay,
    record_sequence,
    saliency,
    saliency_report,
    scored_against_untrained,
    target_box,
    untrained_head,
    untrained_saliency,
)
from flymimic.drone.eval.protocol import FlightSpec, ProtocolConfig, start_pose
from flymimic.drone.policies.learned import LearnedPolicy, pixel_policy_model
from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.dynamics import DroneState
from flymimic.drone.world.renderer import make_renderer
from flymimic.nn.saliency import head_saliency


@pytest.fixture(scope="module")
def world_config():
    """The GL renderer where EGL works (fast), else pybullet's TinyRenderer."""
    try:
        make_renderer(CameraConfig(), "gl").close()
        return WorldConfig(renderer="gl")
    except RuntimeError:
        return WorldConfig(renderer="tiny")


@pytest.fixture
def woods(world_config):
    world = DroneWorld("training_woods", world_config)
    start = start_pose(
        world.spec, FlightSpec(0, "centre"), ProtocolConfig(), world.config.camera.hfov_deg
    )
    world.reset(0, start, variant=None)
    yield world, start
    world.close()


def _place(world, start, distance, yaw_turn=0.0):
    """The drone on the start line ``distance`` m from the target (at the origin)."""
    p = start.position.copy()
    p[:2] *= distance / np.linalg.norm(p[:2])
    world.state = DroneState(position=p, yaw=float(np.arctan2(-p[1], -p[0]) + yaw_turn))


def _tiny_policy(core, seed):
    torch.manual_seed(seed)
    return LearnedPolicy(pixel_policy_model(core, 72, 128))


def test_target_box_contains_the_projected_centre_and_shrinks_as_the_drone_backs_off(woods):
    world, start = woods
    widths = []
    for d in (4.0, 7.0, 10.0):
        _place(world, start, d)
        view = world.target_view()
        x0, y0, x1, y1 = target_box(world)
        assert view.in_view
        assert x0 < view.pixel[0] < x1 and y0 < view.pixel[1] < y1
        widths.append((x1 - x0, y1 - y0))
    w = np.array(widths)
    assert (np.diff(w, axis=0) < 0).all()
    assert w[0, 0] / w[2, 0] == pytest.approx(10.0 / 4.0, rel=0.15)  # pinhole: size ~ 1 / distance


def test_target_box_is_none_when_the_target_is_behind(woods):
    world, start = woods
    _place(world, start, 6.0, yaw_turn=np.pi)
    assert world.target_view().in_view is False
    assert target_box(world) is None


def test_target_box_bounds_the_rendered_target(woods):
    world, start = woods
    _place(world, start, 4.0)
    frame = world.observe().astype(int)
    # the red camping chair's fabric (its legs and armrests are black)
    red = (frame[..., 0] > 2 * frame[..., 1] + 20) & (frame[..., 0] > 2 * frame[..., 2] + 20)
    rows, cols = np.nonzero(red)
    x0, y0, x1, y1 = target_box(world)
    assert red.sum() > 200
    assert (
        x0 - 1 <= cols.min()
        and cols.max() + 1 <= x1 + 1
        and y0 - 1 <= rows.min()
        and rows.max() + 1 <= y1 + 1
    )
    assert cols.max() + 1 - cols.min() > 0.8 * (x1 - x0)
    assert abs(rows.min() - y0) < 2  # the chair's back is its top


def test_target_box_is_clipped_to_the_image_when_the_drone_is_close(woods):
    world, start = woods
    _place(world, start, 1.0)
    x0, y0, x1, y1 = target_box(world)
    cam = world.config.camera
    assert 0 <= x0 < x1 <= cam.width and 0 <= y0 < y1 <= cam.height
    assert y1 == cam.height  # the chair's legs run off the bottom of the frame


def test_target_box_fills_the_image_with_the_camera_inside_the_target(woods):
    world, start = woods
    _place(world, start, 0.2)
    world.state.position[2] = 0.8  # level with the chair's back: some of it is behind the camera
    cam = world.config.camera
    assert target_box(world) == (0.0, 0.0, float(cam.width), float(cam.height))


def test_mass_in_box_scores_one_for_a_map_on_the_box_and_the_area_for_a_uniform_map():
    h, w = 40, 60
    box = np.array([[10.0, 5.0, 30.0, 25.0]])
    inside = np.zeros((1, h, w))
    inside[0, 5:25, 10:30] = 1.0
    assert mass_in_box(inside, box)["in_box"] == pytest.approx(1.0)
    score = mass_in_box(np.ones((1, h, w)), box)
    assert score["in_box"] == pytest.approx(20 * 20 / (h * w))
    assert score["box_area"] == pytest.approx(20 * 20 / (h * w))
    # a box cutting pixels counts the fraction of each pixel inside it
    frac = mass_in_box(np.ones((1, h, w)), np.array([[10.5, 5.25, 30.0, 25.0]]))
    assert frac["in_box"] == pytest.approx(19.5 * 19.75 / (h * w))
    assert frac["box_area"] == pytest.approx(frac["in_box"])


def test_mass_in_box_skips_frames_without_a_box():
    rng = np.random.default_rng(0)
    maps = rng.uniform(size=(3, 20, 30))
    boxes = np.array([[2.0, 3.0, 12.0, 15.0], [np.nan] * 4, [5.0, 0.0, 30.0, 8.0]])
    score = mass_in_box(maps, boxes)
    alone = [mass_in_box(maps[i : i + 1], boxes[i : i + 1])["in_box"] for i in (0, 2)]
    assert score["frames"] == 2
    assert score["in_box"] == pytest.approx(np.mean(alone))
    none = mass_in_box(maps, np.full((3, 4), np.nan))
    assert none == {"in_box": None, "box_area": None, "frames": 0}


def test_saliency_maps_have_the_frame_size_and_lie_in_unit_range():
    frames = np.random.default_rng(1).integers(0, 256, size=(3, 144, 256, 3), dtype=np.uint8)
    maps = saliency(_tiny_policy("cfc", 0), frames)
    assert maps.shape == (3, 144, 256)
    assert maps.min() >= 0.0 and maps.max() <= 1.0
    assert maps.max() > 0.5 and maps.min() < 0.1  # normalised per frame, not a constant
    # at the camera's resolution no resizing happens: exactly the head's VisualBackProp
    torch.manual_seed(0)
    full = LearnedPolicy(pixel_policy_model("cfc", 144, 256))
    expect = head_saliency(full.model.head, torch.as_tensor(frames).float()).numpy()
    np.testing.assert_allclose(saliency(full, frames), expect, atol=1e-6)


def test_overlay_keeps_the_frame_size_and_outlines_the_box():
    frame = np.zeros((20, 30, 3), dtype=np.uint8)
    out = overlay(frame, np.zeros((20, 30)), (5.0, 4.0, 15.0, 12.0))
    assert out.shape == (20, 30, 3) and out.dtype == np.uint8
    assert (out[4, 5:15] == (255, 0, 255)).all() and (out[11, 5:15] == (255, 0, 255)).all()
    assert not (out[8, 8] == (255, 0, 255)).all()
    with pytest.raises(ValueError, match="does not match"):
        overlay(frame, np.zeros((10, 30)))


def test_record_sequence_is_deterministic_for_a_seed(world_config):
    f1, b1 = record_sequence("training_woods", 3, 5, world_config=world_config)
    f2, b2 = record_sequence("training_woods", 3, 5, world_config=world_config)
    f3, _ = record_sequence("training_woods", 4, 5, world_config=world_config)
    assert f1.shape == (5, 144, 256, 3) and f1.dtype == np.uint8 and b1.shape == (5, 4)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(b1, b2)
    assert not np.array_equal(f1, f3)
    assert np.isfinite(b1).all()  # the protocol starts with the target in view
    assert not np.array_equal(f1[0], f1[-1])  # the expert flies


def test_saliency_report_writes_the_grid_and_scores_every_policy(tmp_path, world_config):
    policies = {"cfc": _tiny_policy("cfc", 0), "lstm": _tiny_policy("lstm", 1)}
    report = saliency_report(
        policies, ["training_woods"], tmp_path, steps=5, world_config=world_config
    )
    assert set(report) == {"cfc", "lstm", "figure"}
    for name in policies:
        score = report[name]["training_woods"]
        assert set(score) == {
            "in_box",
            "box_area",
            "frames",
            "untrained_in_box",
            "untrained_in_box_each",
            "untrained_seeds",
        }
        assert score["frames"] == 5
        assert 0.0 <= score["in_box"] <= 1.0 and 0.0 < score["box_area"] < 1.0
        assert score["untrained_seeds"] == list(UNTRAINED_SEEDS)
        assert score["untrained_in_box"] == pytest.approx(np.mean(score["untrained_in_box_each"]))
    # cfc was built from seed 0, so its head is the first untrained one; lstm's (seed 1) the second
    cfc, lstm = report["cfc"]["training_woods"], report["lstm"]["training_woods"]
    assert cfc["untrained_in_box_each"][0] == pytest.approx(cfc["in_box"], abs=1e-6)
    assert lstm["untrained_in_box_each"][1] == pytest.approx(lstm["in_box"], abs=1e-6)
    # the two cores share one head construction: one untrained baseline
    assert cfc["untrained_in_box_each"] == pytest.approx(lstm["untrained_in_box_each"], abs=1e-6)
    # one sequence, shared by both policies
    assert (
        report["cfc"]["training_woods"]["box_area"] == report["lstm"]["training_woods"]["box_area"]
    )
    with Image.open(report["figure"]) as im:
        assert im.format == "PNG" and im.size[0] > im.size[1]
    assert json.loads((tmp_path / "saliency.json").read_text()) == json.loads(json.dumps(report))


def test_untrained_head_is_the_fresh_construction_with_the_policys_pixel_statistics():
    trained = _tiny_policy("cfc", 0)
    head = trained.model.head
    head.set_normalisation([0.2, 0.3, 0.4], [0.01, 0.02, 0.03])
    with torch.no_grad():  # "training": the weights move away from their initial draw
        for conv in head.convs:
            conv.weight.mul_(1.5).add_(0.01)
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    fresh = untrained_head(head, seed=0)
    np.testing.assert_array_equal(torch.rand(3), expected_next)  # the global generator untouched
    torch.manual_seed(0)
    constructed = pixel_policy_model("cfc", 72, 128).head  # seed 0, as _tiny_policy built it
    for a, b in zip(fresh.convs, constructed.convs, strict=True):
        torch.testing.assert_close(a.weight, b.weight)
    torch.testing.assert_close(fresh.mean, head.mean)
    torch.testing.assert_close(fresh.var, head.var)
    assert not fresh.training
    assert not torch.allclose(fresh.convs[0].weight, head.convs[0].weight)


def test_saliency_beside_the_untrained_head_differs_for_a_trained_head():
    frames = np.random.default_rng(2).integers(0, 256, size=(4, 72, 128, 3), dtype=np.uint8)
    boxes = np.tile([20.0, 10.0, 60.0, 40.0], (4, 1))
    policy = _tiny_policy("cfc", 9)  # weights that are none of the untrained seeds'
    maps, score = scored_against_untrained(policy, frames, boxes, seeds=(0, 1))
    np.testing.assert_allclose(maps, saliency(policy, frames))
    assert score["in_box"] == pytest.approx(mass_in_box(maps, boxes)["in_box"])
    each = [mass_in_box(untrained_saliency(policy, frames, s), boxes)["in_box"] for s in (0, 1)]
    assert score["untrained_in_box_each"] == pytest.approx(each)
    assert each[0] != pytest.approx(each[1])  # two draws, two baselines
    assert abs(score["in_box"] - score["untrained_in_box"]) > 1e-4
    np.testing.assert_allclose(
        untrained_saliency(policy, frames, 0),
        head_maps(untrained_head(policy.model.head, 0), frames),
    )
    none = scored_against_untrained(policy, frames, np.full((4, 4), np.nan), seeds=(0,))[1]
    assert none["in_box"] is None and none["untrained_in_box"] is None
