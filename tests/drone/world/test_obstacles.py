"""Solid obstacles: distances to each primitive, swept bodies, and clear protocol starts.

The starts are checked against the triangles the renderers draw (geometry.mesh_vertices),
not against obstacles.py's own distances, so the check is independent of what it checks."""

import numpy as np
import pytest

from flymimic.drone.eval.protocol import SLOTS, FlightSpec, ProtocolConfig, clear_start
from flymimic.drone.world.drone_world import CAMERA_DROP, DroneWorld, Start, WorldConfig
from flymimic.drone.world.geometry import Primitive, mesh_vertices
from flymimic.drone.world.obstacles import SOLID_KINDS, Obstacles, outline_near
from flymimic.drone.world.scene import available_scenes, instantiate, scene_from_dict

GREY = (0.5, 0.5, 0.5)
RANGE_DISTANCES = (10.0, 20.0, 30.0, 45.0)  # Table 5.2


def _one(prim: Primitive) -> Obstacles:
    return Obstacles.of([prim], ["thing"])


@pytest.mark.parametrize(
    ("prim", "point", "expected"),
    [
        # a 2 m cube at (5, 0, 1): 0.5 m in front of a face, 1 m inside at its centre, and
        # off a corner by (1, 1, 0) m
        (Primitive("box", (5, 0, 1), (2, 2, 2), GREY), (3.5, 0, 1), 0.5),
        (Primitive("box", (5, 0, 1), (2, 2, 2), GREY), (5, 0, 1), -1.0),
        (Primitive("box", (5, 0, 1), (2, 2, 2), GREY), (7, 2, 1), np.sqrt(2)),
        # a box turned 90 degrees: its long side now runs along y
        (Primitive("box", (0, 0, 1), (4, 1, 2), GREY, yaw=np.pi / 2), (0, 1.8, 1), -0.2),
        (Primitive("box", (0, 0, 1), (4, 1, 2), GREY, yaw=np.pi / 2), (1.0, 0, 1), 0.5),
        # a trunk of radius 0.3 and height 6: beside it, above its top, inside
        (Primitive("cylinder", (0, 0, 0), (0.3, 0.3, 6), GREY), (1.0, 0, 3), 0.7),
        (Primitive("cylinder", (0, 0, 0), (0.3, 0.3, 6), GREY), (0, 0, 6.5), 0.5),
        (Primitive("cylinder", (0, 0, 0), (0.3, 0.3, 6), GREY), (0.1, 0, 3), -0.2),
        # a cone of radius 3 and height 4 on z = 1: under its base, at its apex, off its slant
        (Primitive("cone", (0, 0, 1), (3, 3, 4), GREY), (0, 0, 0.5), 0.5),
        (Primitive("cone", (0, 0, 1), (3, 3, 4), GREY), (0, 0, 5.25), 0.25),
        (Primitive("cone", (0, 0, 1), (3, 3, 4), GREY), (3 + 0.8 * 2, 0, 1 + 0.6 * 2), 2.0),
        # a sphere of radius 2 (exact) and a point inside it
        (Primitive("ellipsoid", (0, 0, 3), (2, 2, 2), GREY), (0, 3, 3), 1.0),
        (Primitive("ellipsoid", (0, 0, 3), (2, 2, 2), GREY), (0, 0, 3.5), -1.5),
        # a branch of length 2 slanting 90 degrees: it lies along +x from its anchor
        (Primitive("cylinder", (0, 0, 5), (0.1, 0.1, 2), GREY, tilt=np.pi / 2), (1, 0, 5.5), 0.4),
        (Primitive("cylinder", (0, 0, 5), (0.1, 0.1, 2), GREY, tilt=np.pi / 2), (2.5, 0, 5), 0.5),
    ],
)
def test_signed_distance_to_each_primitive(prim, point, expected):
    assert _one(prim).distance(np.array(point, float))[0] == pytest.approx(expected, abs=1e-9)


def test_an_ellipsoid_distance_is_a_lower_bound_outside_and_negative_inside():
    prim = Primitive("ellipsoid", (0, 0, 0), (3.0, 1.0, 2.0), GREY)
    surface = mesh_vertices([prim])[:, :3].astype(float)
    rng = np.random.default_rng(0)
    for p in rng.uniform(-6, 6, (200, 3)):
        true = np.linalg.norm(surface - p, axis=1).min()  # to the mesh's vertices: >= true
        inside = np.sum((p / prim.size) ** 2) < 1
        d = _one(prim).distance(p)[0]
        assert (d < 0) == inside
        if not inside:
            assert d <= true + 1e-9


def test_a_swept_body_is_stopped_by_what_stands_in_its_way_and_not_by_what_it_passes():
    post = Primitive("cylinder", (5, 0, 0), (0.07, 0.07, 4), GREY)  # a lamp post
    obstacles = Obstacles.of([post], ["lamp_post"])
    a, b = np.array([0.0, 0.0, 1.5]), np.array([10.0, 0.0, 1.5])
    assert obstacles.blocking(a, b, 0.45) == "lamp_post"
    assert obstacles.blocking(a, b) == "lamp_post"  # a line of sight, too
    beside = np.array([0.0, 0.6, 1.5]), np.array([10.0, 0.6, 1.5])
    assert obstacles.blocking(*beside, 0.45) is None  # 0.6 m off: 0.08 m of air
    assert obstacles.blocking(*beside, 0.6) == "lamp_post"
    over = np.array([0.0, 0.0, 4.5]), np.array([10.0, 0.0, 4.5])
    assert obstacles.blocking(*over, 0.45) is None
    assert obstacles.touching(np.array([5.3, 0.0, 2.0]), 0.45) == "lamp_post"


def test_a_building_is_kept_out_of_a_corridor_by_its_outline():
    block = [Primitive("box", (0, 10, 5), (30, 8, 10), GREY)]  # y from 6 to 14, x -15..15
    assert outline_near(block, np.array([-20.0, 5.5]), np.array([20.0, 5.5]), 1.0)
    assert not outline_near(block, np.array([-20.0, 4.5]), np.array([20.0, 4.5]), 1.0)
    assert outline_near(block, np.array([0.0, 10.0]), np.array([0.0, 10.0]), 1.0)  # a point


def _solid_triangles(scene) -> np.ndarray:
    """[T, 3, 3] of the solid objects of a sampled scene, as the renderers draw them."""
    prims = [
        p
        for (kind, *_), (a, b) in zip(scene.footprints, scene.spans, strict=True)
        if kind in SOLID_KINDS
        for p in scene.primitives[a:b]
    ]
    return mesh_vertices(prims)[:, :3].astype(float).reshape(-1, 3, 3)


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance [T] from a point [3] to each triangle [T, 3, 3]."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    plane = np.sum((p - a) * n, axis=1)
    q = p - plane[:, None] * n
    inside = np.ones(len(tri), bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.sum(np.cross(v - u, q - u) * n, axis=1) >= 0

    def edge(u, v):
        t = np.clip(np.sum((p - u) * (v - u), 1) / np.maximum(np.sum((v - u) ** 2, 1), 1e-12), 0, 1)
        return np.linalg.norm(p - (u + t[:, None] * (v - u)), axis=1)

    return np.where(
        inside, np.abs(plane), np.minimum(np.minimum(edge(a, b), edge(b, c)), edge(c, a))
    )


def _segment_hits(a: np.ndarray, b: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """bool [T]: which triangles the segment a -> b crosses (Moller-Trumbore)."""
    d = b - a
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    det = np.sum(e1 * h, axis=1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a - tri[:, 0]
    u = inv * np.sum(s * h, axis=1)
    q = np.cross(s, e1)
    v = inv * (q @ d)
    t = inv * np.sum(e2 * q, axis=1)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _check_clear(world: DroneWorld, start: Start) -> None:
    """The body at ``start`` is outside every solid by the body radius, and the camera sees the
    target's centre past all of them (checked on the drawn triangles)."""
    tri = _solid_triangles(world.scene)
    p = np.asarray(start.position, float)
    up = p + np.array([0.0, 0.0, 1e3])  # round solids have no bottom: one crossing is inside
    assert _segment_hits(p, up, tri).sum() % 2 == 0, "the body's centre is inside a solid"
    assert _point_triangle_distance(p, tri).min() >= world.config.body_radius
    eye = p + np.array([0.0, 0.0, -CAMERA_DROP])
    assert not _segment_hits(eye, world.target_position(), tri).any(), "line of sight blocked"


def _check_starts(env: str, seeds: range) -> None:
    world = DroneWorld(env, WorldConfig(renderer="none"))
    cfg = ProtocolConfig()
    for distance in RANGE_DISTANCES:
        for seed in seeds:
            flight = FlightSpec(seed, SLOTS[seed % 3], distance)
            start, _ = clear_start(world, flight, cfg)
            world.reset(seed, start)
            _check_clear(world, start)
            ground = np.linalg.norm(start.position[:2])  # still at the range distance
            assert abs(ground - distance) <= distance * cfg.distance_jitter + 1e-9


@pytest.mark.parametrize("env", ["urban_lawn", "urban_patio", "heldout_plaza"])
def test_starts_in_the_scenes_with_buildings_are_clear_at_every_range_distance(env):
    _check_starts(env, range(6))


# every preset, 30 flights (10 per slot) per distance: minutes (7.8 on a loaded 2-core
# machine); CI runs it after the default suite
@pytest.mark.slow
@pytest.mark.parametrize("env", available_scenes())
def test_every_start_of_every_preset_is_clear_at_every_range_distance(env):
    _check_starts(env, range(30))


def test_a_blocked_start_is_drawn_again_from_the_flight_seed():
    # the scene clears what it can; a start still blocked (here: the first two draws, as the
    # world reports them) is drawn again, the same way each time
    world = DroneWorld("urban_lawn", WorldConfig(renderer="none"))
    seen = []

    def blocker(seed, start):
        seen.append(start.position.copy())
        return "inside building" if len(seen) % 3 else None

    world.start_blocker = blocker
    flight = FlightSpec(3, "centre", 30.0)
    start, redraws = clear_start(world, flight, ProtocolConfig())
    assert redraws == 2 and np.array_equal(start.position, seen[2])
    assert len({tuple(p) for p in seen}) == 3  # three different starts
    again, _ = clear_start(world, flight, ProtocolConfig())
    assert np.array_equal(again.position, start.position)


def test_flying_into_a_tree_sets_collided_to_tree():
    # a broadleaf's canopy starts above 2.2 m: at 1.2 m the body meets the trunk
    tree = {"kind": "tree", "positions": [[6, 0]], "params": {"kinds": ["broadleaf"]}}
    spec = scene_from_dict({"name": "one tree", "groups": [tree]})
    world = DroneWorld(spec, WorldConfig(renderer="none", wind_scale=0.0))
    world.reset(0, Start(np.array([0.0, 0.0, 1.2]), 0.0), corridors=[])
    hits = []
    for _ in range(60):
        world.step(np.array([2.0, 0.0, 0.0, 0.0]))
        hits.append(world.collided)
        if world.collided:
            break
    assert hits[-1] == "tree" and hits[:-1] == [None] * (len(hits) - 1)
    trunk = world.scene.primitives[world.scene.spans[-1][0]]
    gap = 6.0 - world.state.position[0]  # the body touches the trunk about when gap = r + R
    assert gap <= trunk.size[0] + world.config.body_radius + 1e-9


def test_the_scene_leaves_out_a_building_across_the_corridor_and_keeps_one_beside_it():
    block = {"kind": "building", "yaw_deg": 0, "params": {"width": [12, 12], "depth": [8, 8]}}
    spec = scene_from_dict(
        {
            "name": "blocks",
            "groups": [
                {**block, "positions": [[-20.0, 3.0]]},  # y from -1 to 7: across the x axis
                {**block, "positions": [[-20.0, 10.0]]},  # y from 6 to 14
            ],
        }
    )
    corridor = [(np.array([-40.0, 0.0]), np.zeros(2))]
    kept = [(x, y) for k, x, y, _ in instantiate(spec, 0, corridors=corridor).footprints]
    assert (-20.0, 10.0) in kept and (-20.0, 3.0) not in kept
    everything = [(x, y) for k, x, y, _ in instantiate(spec, 0).footprints]
    assert (-20.0, 3.0) in everything  # without the corridor it stands
