"""What the object builders make: targets in their own colours, bare trees with branches."""

import numpy as np

from flymimic.drone.world.camera import CameraConfig, project
from flymimic.drone.world.geometry import Primitive, primitive_triangles
from flymimic.drone.world.objects import BRANCH_TILT, black_case, burgundy_rc_car, tree
from tests.drone.world.test_render_gl import _scene

# a bright afternoon sky (urban_patio's): what a mirror-like surface would reflect
SKY = {
    "sun_dir": np.array([np.cos(0.6) * np.cos(2.0), np.cos(0.6) * np.sin(2.0), np.sin(0.6)]),
    "sun_intensity": 1.2,
    "ambient": 0.4,
    "sky_zenith": np.array([0.3, 0.5, 0.88]),
    "sky_horizon": np.array([0.8, 0.84, 0.9]),
    "shadow_strength": 0.5,
}


def _centre_colour(renderer, prims, centre) -> np.ndarray:
    """Mean RGB [3] of the 3 x 3 pixels at ``centre`` seen from 1.5 m in front of it."""
    renderer.load(_scene(prims, ground=(0.3, 0.3, 0.3), **SKY))
    eye = np.array([-1.5, 0.0, 0.6])
    img = renderer.render(eye, 0.0).astype(float)
    (col, row), *_ = project(np.array([centre]), eye, 0.0, CameraConfig())[0]
    return img[int(row) - 1 : int(row) + 2, int(col) - 1 : int(col) + 2].reshape(-1, 3).mean(0)


def test_the_black_case_renders_black_and_the_rc_car_burgundy(gl_renderer):
    # under the sky's reflection ("metal") they read slate grey (about 93, 97, 105) and mauve
    # (about 129, 91, 114)
    rng = np.random.default_rng(0)
    case = _centre_colour(gl_renderer, black_case(0, 0, 0.3, rng, {}), (0.0, 0.0, 0.25))
    assert case.max() < 30
    car = _centre_colour(gl_renderer, burgundy_rc_car(0, 0, 0.3, rng, {}), (0.0, 0.0, 0.15))
    assert car[0] > 40 and car[0] > 4 * car[1] and car[0] > 2.5 * car[2]


def test_a_bare_trees_branches_slant_out_of_its_trunk():
    for seed in range(5):
        prims = tree(3.0, -2.0, 0.7, np.random.default_rng(seed), {"kinds": ["bare"]})
        trunk, branches = prims[0], prims[1:]
        assert len(branches) == 3
        r = trunk.size[0]
        for b in branches:
            assert b.tilt == BRANCH_TILT
            base = np.asarray(b.anchor[:2])
            assert np.linalg.norm(base - trunk.anchor[:2]) < r  # it starts inside the trunk
            pos, _ = primitive_triangles(b)
            tip = pos[np.argmax(pos[:, 2])]  # the top of the branch, up and out from the trunk
            out = np.linalg.norm(tip[:2] - np.asarray(trunk.anchor[:2]))
            assert out > r + 0.5 * b.size[2] * np.sin(BRANCH_TILT)
            assert tip[2] > b.anchor[2] + 0.5 * b.size[2] * np.cos(BRANCH_TILT)


def test_a_tilted_primitive_leans_towards_its_own_x_then_turns_with_its_yaw():
    post = Primitive("cylinder", (1.0, 2.0, 3.0), (0.1, 0.1, 2.0), (1, 1, 1), tilt=np.pi / 2)
    pos, _ = primitive_triangles(post)
    assert np.allclose(pos[:, 0].max(), 3.0) and np.allclose(pos[:, 2].max(), 3.1)
    turned = Primitive(
        "cylinder", (1.0, 2.0, 3.0), (0.1, 0.1, 2.0), (1, 1, 1), yaw=np.pi / 2, tilt=np.pi / 2
    )
    pos, _ = primitive_triangles(turned)
    assert np.allclose(pos[:, 1].max(), 4.0)  # now along +y
