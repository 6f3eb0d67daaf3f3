"""The colour-threshold baseline: it finds the chair's red in frames, steers by it, and flies."""

import numpy as np
import pytest

from flymimic.drone.eval.cells import policy_factory
from flymimic.drone.eval.protocol import (
    FlightSpec,
    ProtocolConfig,
    balanced_flights,
    run_flights,
    start_pose,
)
from flymimic.drone.policies.base import Policy
from flymimic.drone.policies.threshold import (
    ThresholdConfig,
    ThresholdFactory,
    ThresholdPilot,
    largest_blob,
    red_mask,
)
from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.drone_world import DroneWorld

CHAIR_RED = (199, 13, 15)  # the target chair's (0.78, 0.05, 0.06), 0-255
BRICK = (140, 64, 46)  # the patio's (0.55, 0.25, 0.18)


def _frame(square: tuple[int, int, int] | None = None, colour=CHAIR_RED) -> np.ndarray:
    """A grey 256x144 frame with a coloured square (centre col, centre row, side) on it."""
    frame = np.full((144, 256, 3), 110, np.uint8)
    if square is not None:
        col, row, side = square
        frame[row - side // 2 : row + side // 2, col - side // 2 : col + side // 2] = colour
    return frame


def test_it_never_reads_the_truth():
    pilot = ThresholdPilot()
    assert isinstance(pilot, Policy) and not hasattr(pilot, "observe_truth")
    assert isinstance(policy_factory("threshold")(0), ThresholdPilot)


def test_the_chairs_red_is_the_target_and_brick_or_grass_are_not():
    c = ThresholdConfig()
    assert red_mask(_frame((128, 72, 10)), c).sum() == 100
    for colour in (BRICK, (40, 97, 30), (31, 28, 94), (30, 8, 9)):  # brick, grass, blue, dark
        assert not red_mask(_frame((128, 72, 10), colour), c).any()
    # the chair in shade and haze, as rendered from 10 m, is still red
    assert red_mask(_frame((128, 72, 10), (94, 28, 31)), c).sum() == 100


def test_the_largest_blob_wins_and_its_centroid_is_from_the_image_centre():
    frame = _frame((60, 40, 20))
    frame[100:104, 200:204] = CHAIR_RED  # a smaller red thing
    blob = largest_blob(red_mask(frame, ThresholdConfig()), 4)
    assert (blob.u, blob.v, blob.height, blob.cut_off) == (60 - 128, 40 - 72, 20, False)
    assert largest_blob(red_mask(_frame(), ThresholdConfig()), 4) is None


def test_a_chair_cut_by_its_dark_armrests_is_one_blob():
    frame = _frame((128, 72, 40))
    frame[70:78] = 20  # a dark bar across the red: backrest above, seat below
    c = ThresholdConfig()
    assert largest_blob(red_mask(frame, c), 4).height == 18  # the taller half alone
    blob = largest_blob(red_mask(frame, c), 4, c.gap_px)
    assert blob.height == 40 and not blob.cut_off


def test_a_blob_cut_off_by_the_frame_is_not_flown_at():
    pilot = ThresholdPilot()
    frame = _frame((128, 15, 30))  # rows 0-29: the rest of it is above the frame
    assert largest_blob(red_mask(frame, pilot.config), 4, pilot.config.gap_px).cut_off
    vx, _, vz, _ = pilot.act(frame, 0.1)  # small, so far by its size, but cut off: no approach
    assert vx <= 0 and vz > 0


def test_it_turns_climbs_and_approaches_towards_the_blob():
    pilot = ThresholdPilot()
    vx, vy, vz, wz = pilot.act(_frame((60, 40, 12)), 0.1)  # far, up and to the left
    assert vx > 0.5 and vy == 0 and vz > 0 and wz > 0
    vx, _, vz, wz = pilot.act(_frame((200, 110, 12)), 0.1)  # far, down and to the right
    assert vx > 0 and vz < 0 and wz < 0
    c, f = pilot.config, CameraConfig().focal
    at_standoff = round(f * c.target_height / c.standoff)  # the chair's height in pixels there
    assert abs(pilot.act(_frame((128, 72, at_standoff)), 0.1)[0]) < 0.05  # holds
    assert pilot.act(_frame((128, 72, at_standoff + 20)), 0.1)[0] < 0  # too close: backs off


def test_before_a_sighting_it_creeps_ahead_and_after_one_turns_to_where_it_was():
    pilot = ThresholdPilot()
    assert list(pilot.act(_frame(), 0.1)) == [pilot.config.creep_speed, 0, 0, 0]
    pilot.act(_frame((240, 72, 10)), 0.1)  # seen on the right
    vx, _, vz, wz = pilot.act(_frame(), 0.1)
    assert wz == -pilot.config.search_yaw_rate and vx <= 0 and vz == 0
    pilot.reset()  # a new flight: nothing seen yet
    assert pilot.act(_frame(), 0.1)[0] == pilot.config.creep_speed


@pytest.mark.parametrize("env", ["training_woods", "urban_patio"])
def test_in_rendered_starts_the_blob_is_the_chair_and_its_size_gives_the_range(env):
    world = DroneWorld(env)
    try:
        for slot in ("left", "centre", "right"):
            flight = FlightSpec(seed=0, slot=slot)
            start = start_pose(world.spec, flight, ProtocolConfig(), world.config.camera.hfov_deg)
            frame = world.reset(flight.seed, start)
            view = world.target_view()
            c = ThresholdConfig()
            blob = largest_blob(red_mask(frame, c), c.min_pixels, c.gap_px)
            assert abs(blob.u - (view.pixel[0] - 128)) < 3  # the chair's column
            estimate = world.config.camera.focal * c.target_height / blob.height
            assert abs(estimate - view.distance) < 0.25 * view.distance  # calibrated up close
    finally:
        world.close()


@pytest.mark.slow  # three 10 m flights, ~5-10 s: CI runs it after the default suite
def test_it_flies_to_the_chair_from_10_m():
    results = run_flights("training_woods", ThresholdFactory(), balanced_flights(3, 0))
    assert sum(r.outcome == "success" for r in results) >= 2
