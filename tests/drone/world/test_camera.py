import numpy as np
import pytest

from flymimic.drone.world.camera import CameraConfig, project
from flymimic.drone.world.geometry import Primitive
from flymimic.drone.world.renderer import make_renderer
from flymimic.drone.world.scene import GroundSpec, SceneInstance, SceneSpec


def test_point_on_optical_axis_projects_to_image_centre():
    cam = CameraConfig(tilt_deg=0.0)
    pix, depth = project(np.array([[5.0, 0.0, 2.0]]), np.array([0.0, 0.0, 2.0]), 0.0, cam)
    np.testing.assert_allclose(pix[0], [128.0, 72.0])
    assert depth[0] == pytest.approx(5.0)


def test_known_point_lands_on_expected_pixel():
    # yaw 90 deg looks along +y; a point 10 m ahead, 1 m to the right (+x) and 0.5 m up
    cam = CameraConfig(tilt_deg=0.0, hfov_deg=90.0)  # fx = 128 px
    pix, _ = project(np.array([[1.0, 10.0, 1.5]]), np.array([0.0, 0.0, 1.0]), np.pi / 2, cam)
    np.testing.assert_allclose(pix[0], [128 + 12.8, 72 - 6.4], atol=1e-9)


def test_tilt_moves_a_horizon_point_up_in_the_image():
    cam = CameraConfig(tilt_deg=-10.0)
    pix, _ = project(np.array([[50.0, 0.0, 1.0]]), np.array([0.0, 0.0, 1.0]), 0.0, cam)
    assert pix[0, 1] == pytest.approx(72 - cam.focal * np.tan(np.deg2rad(10.0)))


def test_point_behind_camera_has_negative_depth():
    _, depth = project(np.array([[-3.0, 0.0, 1.0]]), np.zeros(3), 0.0, CameraConfig())
    assert depth[0] < 0


def _marker_scene(point) -> SceneInstance:
    """A black world with one small white unlit cube at ``point``."""
    prim = Primitive("box", tuple(point), (0.3, 0.3, 0.3), (1.0, 1.0, 1.0), "emissive")
    lighting = {
        "sun_dir": np.array([0.0, 0.0, 1.0]),
        "sun_intensity": 0.0,
        "sun_colour": np.zeros(3),
        "ambient": 0.0,
        "sky_zenith": np.zeros(3),
        "sky_horizon": np.zeros(3),
        "fog_colour": np.zeros(3),
        "fog_density": 0.0,
        "glare": 0.0,
        "shadow_strength": 0.0,
    }
    return SceneInstance(
        SceneSpec(name="marker"),
        None,
        [prim],
        GroundSpec("matte", (0.0, 0.0, 0.0)),
        {},
        {},
        lighting,
        [],
        0.0,
    )


@pytest.mark.parametrize("backend", ["gl", "tiny"])
def test_rendered_marker_centroid_matches_projection(backend, gl_renderer):
    cam = CameraConfig()
    renderer = gl_renderer if backend == "gl" else make_renderer(cam, "tiny")
    point = np.array([8.0, 2.0, 2.5])
    eye, yaw = np.array([0.0, 0.0, 1.5]), 0.1
    renderer.load(_marker_scene(point))
    img = renderer.render(eye, yaw)
    mask = img.max(axis=2) > 128
    assert 4 <= mask.sum() < 200, "the marker should cover a small blob"
    rows, cols = np.nonzero(mask)
    centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
    expected, _ = project(point[None], eye, yaw, cam)
    np.testing.assert_allclose(centroid, expected[0], atol=1.0)
    if backend == "tiny":
        renderer.close()
