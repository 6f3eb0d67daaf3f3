"""Solid obstacles: what the drone's body may not touch, and what blocks a line of sight.

The drone's body is a sphere of radius ``body_radius`` about its centre (drone_world). It
touches a solid when the solid's signed distance at the centre, d(p), is at most that radius;
a segment a -> b (a step flown, a line of sight) is blocked when d comes that close anywhere
on it. The signed distance of each primitive (geometry.py) is taken in its own frame,
q = R^T (p - anchor) with R = Rz(yaw) Ry(tilt):

- box: with e = |q| - size / 2, d = |max(e, 0)| + min(max_i e_i, 0) (exact);
- cylinder: the same in the meridian plane, (rho, z) = (|q_xy|, q_z) against the rectangle
  [0, r] x [0, h] (exact);
- cone: (rho, z) against the triangle (0, 0), (r, 0), (0, h) (exact; the axis side is inside
  the solid, so only the base and the slant are surfaces);
- ellipsoid: d = (|q / r| - 1) min(r), a lower bound outside (exact for a sphere) with the
  right sign inside.

Round solids are taken as circular with radius max(rx, ry): every one the scenes build is.
A segment is followed by sphere tracing: from a point at distance d the next d - radius of
the segment can hold no surface, so the march steps that far (at least ``_MIN_STEP``).

Which objects are solid (:data:`SOLID_KINDS`): everything a drone would strike, from trees
and buildings down to rocks and distractor chairs; flat paving (patio slabs) is not. The
target keeps its own rule (closer than its radius is a crash, eval/protocol.py).

A flight's obstacles are gathered once, at reset; a broad phase keeps only the primitives
whose bounding sphere comes within reach, so a step costs little.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flymimic.drone.world.geometry import Primitive, bounding_spheres, rotations

if TYPE_CHECKING:
    from flymimic.drone.world.scene import SceneInstance

SOLID_KINDS = frozenset(
    {"tree", "bush", "rock", "building", "metal_structure", "lamp_post", "bench", "chair"}
)
_KIND_CODE = {"box": 0, "cylinder": 1, "cone": 2, "ellipsoid": 3}
_MIN_STEP = 1e-3  # m, the least step of the sphere tracing
_MAX_MARCH = 100_000  # steps; a segment needing more is reported blocked


def _local(prims: list[Primitive]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per primitive: R^T [N, 3, 3], anchor [N, 3], size [N, 3], kind code [N]."""
    yaw = np.array([p.yaw for p in prims], float)
    tilt = np.array([p.tilt for p in prims], float)
    rot_t = rotations(yaw, tilt).transpose(0, 2, 1).reshape(-1, 3, 3)
    anchor = np.array([p.anchor for p in prims], dtype=float).reshape(-1, 3)
    size = np.array([p.size for p in prims], dtype=float).reshape(-1, 3)
    kind = np.array([_KIND_CODE[p.kind] for p in prims], dtype=np.int64)
    return rot_t, anchor, size, kind


def _box_sd(e: np.ndarray) -> np.ndarray:
    """Signed distance from the per-axis excess e [..., k] = |q| - half extents."""
    return np.linalg.norm(np.maximum(e, 0.0), axis=-1) + np.minimum(e.max(axis=-1), 0.0)


def _segment_2d(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [M] from points p [M, 2] to segments a -> b (each [M, 2])."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=-1)


def _cone_sd(rho: np.ndarray, z: np.ndarray, r: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Signed distance [M] in the meridian plane to the triangle (0, 0), (r, 0), (0, h)."""
    p = np.stack([rho, z], -1)
    zero = np.zeros_like(r)
    base = _segment_2d(p, np.stack([zero, zero], -1), np.stack([r, zero], -1))
    slant = _segment_2d(p, np.stack([r, zero], -1), np.stack([zero, h], -1))
    inside = (z >= 0) & (z <= h) & (rho * h <= r * (h - z))
    d = np.minimum(base, slant)
    return np.where(inside, -d, d)


def signed_distance(
    point: np.ndarray, rot_t: np.ndarray, anchor: np.ndarray, size: np.ndarray, kind: np.ndarray
) -> np.ndarray:
    """Signed distance [M] from one world point [3] to each of M primitives (as :func:`_local`
    gives them): negative inside."""
    q = np.einsum("mij,mj->mi", rot_t, np.asarray(point, float)[None] - anchor)
    out = np.empty(len(q))
    box = kind == 0
    out[box] = _box_sd(np.abs(q[box]) - size[box] / 2)
    rho = np.hypot(q[:, 0], q[:, 1])
    radius = np.maximum(size[:, 0], size[:, 1])
    cyl = kind == 1
    h = size[cyl, 2]
    out[cyl] = _box_sd(np.stack([rho[cyl] - radius[cyl], np.abs(q[cyl, 2] - h / 2) - h / 2], -1))
    cone = kind == 2
    out[cone] = _cone_sd(rho[cone], q[cone, 2], radius[cone], size[cone, 2])
    ell = kind == 3
    r = size[ell]
    out[ell] = (np.linalg.norm(q[ell] / r, axis=-1) - 1.0) * r.min(axis=-1)
    return out


def footprint_distance(prim: Primitive, points: np.ndarray) -> np.ndarray:
    """Distance [N] from ground points [N, 2] to the primitive seen from above (0 under it).

    Upright boxes are their rectangle, upright round solids their disc (an ellipsoid its
    ellipse, by the lower bound of the module docstring); a slanted primitive its bounding
    sphere's disc, which holds it."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if prim.tilt != 0.0:
        centre, radius = bounding_spheres([prim])
        return np.maximum(np.linalg.norm(pts - centre[0, :2], axis=1) - radius[0], 0.0)
    c, s = np.cos(prim.yaw), np.sin(prim.yaw)
    d = pts - np.asarray(prim.anchor[:2])
    q = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)  # Rz(-yaw) d
    half = np.asarray(prim.size[:2], float) / (2.0 if prim.kind == "box" else 1.0)
    if prim.kind == "box":
        return np.linalg.norm(np.maximum(np.abs(q) - half, 0.0), axis=1)
    if prim.kind == "ellipsoid":
        return np.maximum(np.linalg.norm(q / half, axis=1) - 1.0, 0.0) * half.min()
    return np.maximum(np.linalg.norm(q, axis=1) - half.max(), 0.0)


def outline_near(
    prims: list[Primitive], a: np.ndarray, b: np.ndarray, clearance: float, step: float = 0.1
) -> bool:
    """Whether any of ``prims`` seen from above comes within ``clearance`` of the ground
    segment a -> b ([2] each; a point when a = b), which is sampled every ``step`` m (so an
    outline up to step / 2 nearer than that may pass). Primitives whose bounding sphere's
    disc stays beyond ``clearance`` are not looked at."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    centre, radius = bounding_spheres(prims)
    ab = b - a
    t = np.clip((centre[:, :2] - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    gap = np.linalg.norm(centre[:, :2] - (a + t[:, None] * ab), axis=1) - radius
    near = [p for p, g in zip(prims, gap, strict=True) if g < clearance]
    if not near:
        return False
    n = max(2, int(np.ceil(np.linalg.norm(ab) / step)) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * ab
    return any(float(footprint_distance(p, pts).min()) < clearance for p in near)


@dataclass
class Obstacles:
    """A flight's solid primitives, each with the kind of object it belongs to."""

    kinds: list[str]  # per primitive, its object's kind ("tree", "building", ...)
    rot_t: np.ndarray  # [N, 3, 3] world -> primitive frame
    anchor: np.ndarray  # [N, 3]
    size: np.ndarray  # [N, 3]
    kind_code: np.ndarray  # [N] box, cylinder, cone, ellipsoid
    centre: np.ndarray  # [N, 3] bounding spheres: the broad phase
    radius: np.ndarray  # [N]

    @classmethod
    def of(cls, prims: list[Primitive], kinds: list[str]) -> Obstacles:
        centre, radius = bounding_spheres(prims)
        return cls(list(kinds), *_local(prims), centre.reshape(-1, 3), radius)

    @classmethod
    def from_scene(cls, scene: SceneInstance) -> Obstacles:
        """The solid objects of a sampled scene (its footprints name each object's kind)."""
        prims, kinds = [], []
        for (kind, *_), (a, b) in zip(scene.footprints, scene.spans, strict=True):
            if kind in SOLID_KINDS:
                prims += scene.primitives[a:b]
                kinds += [kind] * (b - a)
        return cls.of(prims, kinds)

    def _near_segment(self, a: np.ndarray, b: np.ndarray, reach: float) -> np.ndarray:
        """Indices of the primitives whose bounding sphere comes within ``reach`` of a -> b."""
        ab = b - a
        t = np.clip((self.centre - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        gap = np.linalg.norm(self.centre - (a + t[:, None] * ab), axis=1)
        return np.flatnonzero(gap <= self.radius + reach)

    def distance(self, point: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Signed distance [M] from ``point`` [3] to the primitives ``ids`` (default: all)."""
        ids = np.arange(len(self.kinds)) if ids is None else ids
        return signed_distance(
            point, self.rot_t[ids], self.anchor[ids], self.size[ids], self.kind_code[ids]
        )

    def blocking(self, a: np.ndarray, b: np.ndarray, radius: float = 0.0) -> str | None:
        """The kind of the first solid that a sphere of ``radius`` moved from a to b ([3]
        each) touches, or None: a step flown (radius: the body's) or a line of sight (0)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        ids = self._near_segment(a, b, radius)
        if len(ids) == 0:
            return None
        length = float(np.linalg.norm(b - a))
        u = (b - a) / max(length, 1e-12)
        t = 0.0
        for _ in range(_MAX_MARCH):
            d = self.distance(a + min(t, length) * u, ids)
            i = int(np.argmin(d))
            if d[i] <= radius:
                return self.kinds[ids[i]]
            if t >= length:
                return None
            t = min(t + max(float(d[i]) - radius, _MIN_STEP), length)
        return self.kinds[ids[0]]

    def touching(self, point: np.ndarray, radius: float) -> str | None:
        """The kind of a solid within ``radius`` of ``point`` [3], or None."""
        return self.blocking(point, point, radius)
