"""The GL renderer's speed-ups must not change what is drawn: every primitive appears,
view culling drops nothing visible, and baked shadows fall where the sun projects."""

import numpy as np
import pytest

from flymimic.drone.eval.protocol import FlightSpec, ProtocolConfig, start_pose
from flymimic.drone.world.camera import CameraConfig, project
from flymimic.drone.world.drone_world import DroneWorld
from flymimic.drone.world.geometry import MATERIALS, Primitive, mesh_vertices, primitive_triangles
from flymimic.drone.world.scene import GroundSpec, SceneInstance, SceneSpec


def _lighting(**over) -> dict:
    lit = {
        "sun_dir": np.array([0.0, 0.0, 1.0]),
        "sun_intensity": 0.0,
        "sun_colour": np.ones(3),
        "ambient": 1.0,
        "sky_zenith": np.zeros(3),
        "sky_horizon": np.zeros(3),
        "fog_colour": np.zeros(3),
        "fog_density": 0.0,
        "glare": 0.0,
        "shadow_strength": 0.0,
    }
    lit.update(over)
    return lit


def _scene(prims, ground=(0.0, 0.0, 0.0), **lighting) -> SceneInstance:
    return SceneInstance(
        SceneSpec(name="test"),
        None,
        prims,
        GroundSpec("matte", ground),
        {},
        {},
        _lighting(**lighting),
        [],
        0.0,
    )


def test_mesh_vertices_matches_per_primitive_triangles():
    prims = [
        Primitive("box", (1.0, 2.0, 0.5), (1.0, 2.0, 1.0), (0.1, 0.2, 0.3), "glass", 0.3),
        Primitive("cylinder", (0.0, -1.0, 0.0), (0.2, 0.3, 2.0), (0.4, 0.5, 0.6), "metal", 1.1),
        Primitive("ellipsoid", (3.0, 0.0, 4.0), (2.0, 1.5, 1.0), (0.7, 0.8, 0.9), "leaves", -0.4),
        Primitive("cone", (-2.0, 1.0, 1.0), (1.5, 1.5, 5.0), (0.2, 0.4, 0.1), "matte", 2.0),
        Primitive("box", (0.0, 0.0, 0.2), (0.3, 0.3, 0.4), (1.0, 0.0, 0.0), "emissive", 0.0),
        Primitive("cylinder", (1.0, 1.0, 3.0), (0.1, 0.1, 2.0), (0.3, 0.2, 0.1), "matte", 0.5, 0.9),
        Primitive("box", (2.0, 1.0, 3.0), (0.5, 0.2, 1.0), (0.3, 0.2, 0.1), "matte", -0.5, 0.4),
    ]
    for lod in (0, 1):
        v = mesh_vertices(prims, lod)
        rows = []
        for p in prims:
            pos, nrm = primitive_triangles(p, lod)
            rows.append(
                np.hstack(
                    [
                        pos,
                        nrm,
                        np.tile(p.colour, (len(pos), 1)),
                        np.full((len(pos), 1), MATERIALS[p.material]),
                    ]
                )
            )
        np.testing.assert_allclose(v, np.vstack(rows).astype(np.float32), atol=1e-6)


def _check_every_cube_drawn(renderer) -> None:
    # a wall of small white cubes in two materials, near and far levels of detail, each
    # followed in the scene's list by a cube behind the camera (so the visible ones are not
    # one contiguous run of primitives): all must show
    cam = CameraConfig()
    eye, yaw = np.array([0.0, 0.0, 1.5]), 0.0
    points = [
        np.array([x, y, z])
        for x in (8.0, 13.0)
        for y in np.linspace(-4.5, 4.5, 8)
        for z in (0.6, 1.6, 2.6)
    ]
    shown = [
        Primitive(
            "box", tuple(p), (0.3, 0.3, 0.3), (1.0, 1.0, 1.0), "emissive" if i % 2 else "matte"
        )
        for i, p in enumerate(points)
    ]
    hidden = [
        Primitive("box", (-p[0], p[1], p[2]), (0.3, 0.3, 0.3), (1.0, 0.0, 0.0), "matte")
        for p in points
    ]
    renderer.load(_scene([q for pair in zip(shown, hidden, strict=True) for q in pair]))
    img = renderer.render(eye, yaw)
    pix, _ = project(np.array([p.anchor for p in shown]), eye, yaw, cam)
    values = [img[int(r), int(c)].min() for c, r in pix]
    assert min(values) > 200, f"{sum(v <= 200 for v in values)} of {len(values)} cubes missing"


def test_every_primitive_in_view_is_drawn(gl_renderer):
    _check_every_cube_drawn(gl_renderer)


@pytest.mark.parametrize("env", ["alternative_woods", "urban_patio"])
def test_view_culling_drops_nothing_visible(env, gl_renderer):
    world = DroneWorld(env, renderer=gl_renderer)
    world.reset(
        4,
        start_pose(
            world.spec, FlightSpec(4, "left"), ProtocolConfig(), world.config.camera.hfov_deg
        ),
    )
    eye = world.camera_eye()
    culled = gl_renderer._visible
    try:
        for yaw in np.linspace(0.0, 2 * np.pi, 6, endpoint=False):
            a = gl_renderer.render(eye, yaw)
            gl_renderer._visible = lambda centre, *args: np.ones(len(centre), dtype=bool)
            b = gl_renderer.render(eye, yaw)
            gl_renderer._visible = culled
            np.testing.assert_array_equal(a, b)
    finally:
        gl_renderer._visible = culled


@pytest.mark.parametrize("back", [10.0, 5.0])  # the coarse and the fine shadow map
def test_baked_shadow_falls_where_the_sun_projects(back, gl_renderer):
    # a 4 m post at the origin, sun 45 deg up in the east: its shadow runs west to x = -4.5
    cam = CameraConfig()
    sun = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4)])
    post = Primitive("box", (0.0, 0.0, 2.0), (1.0, 1.0, 4.0), (0.5, 0.5, 0.5))
    strength = 0.5
    gl_renderer.load(
        _scene(
            [post],
            ground=(0.5, 0.5, 0.5),
            sun_dir=sun,
            sun_intensity=1.0,
            ambient=0.3,
            shadow_strength=strength,
        )
    )
    eye, yaw = np.array([-2.5, -back, 0.2 * back]), np.pi / 2  # south of the shadow, looking north
    img = gl_renderer.render(eye, yaw).astype(float)
    pts = np.array(
        [[-2.5, 0.0, 0.0], [-5.5, 0.0, 0.0], [-2.5, -2.0, 0.0]]
    )  # in shadow, past its end, beside it
    pix, _ = project(pts, eye, yaw, cam)
    assert ((pix >= 1) & (pix < [cam.width - 1, cam.height - 1])).all()
    shade, past, beside = (
        img[int(r) - 1 : int(r) + 2, int(c) - 1 : int(c) + 2].mean() for c, r in pix
    )
    lit = 255 * 0.5 * (0.3 + sun[2])
    assert past == pytest.approx(lit, abs=4) and beside == pytest.approx(lit, abs=4)
    assert shade == pytest.approx(lit * (1 - strength), abs=4)


def test_renderer_keeps_drawing_while_other_worlds_come_and_go(gl_renderer):
    # each world's renderer has its own EGL context and GL calls go to the current one, so a
    # renderer must make its own context current before drawing (several worlds in one
    # process, a test session)
    world = DroneWorld("urban_lawn")
    world.reset(
        0,
        start_pose(
            world.spec, FlightSpec(0, "centre"), ProtocolConfig(), world.config.camera.hfov_deg
        ),
    )
    world.step(np.zeros(4))
    _check_every_cube_drawn(gl_renderer)
    world.step(np.zeros(4))
    world.close()
    _check_every_cube_drawn(gl_renderer)


def test_per_vertex_lighting_of_matte_objects_matches_per_fragment(gl_renderer):
    from flymimic.drone.world.render_gl import GLRenderer

    world = DroneWorld("training_woods", renderer=gl_renderer)
    world.reset(
        2,
        start_pose(
            world.spec, FlightSpec(2, "centre"), ProtocolConfig(), world.config.camera.hfov_deg
        ),
        variant="summer",
    )
    eye, yaw = world.camera_eye(), world.state.yaw
    fast = gl_renderer.render(eye, yaw).astype(float)
    gl_renderer._program = lambda m, shadowed, per_vertex=False: GLRenderer._program(
        gl_renderer, m, shadowed, False
    )
    try:
        gl_renderer.load(world.scene)
        exact = gl_renderer.render(eye, yaw).astype(float)
    finally:
        del gl_renderer._program
    assert np.abs(fast - exact).mean() < 1.0  # grey levels, over the whole frame
    assert np.percentile(np.abs(fast - exact), 99) < 12
