"""Primitive solids and their triangle meshes: the vocabulary scenes are written in.

Every object in the drone world (a tree, a chair, a building) is a handful of
:class:`Primitive` solids. Both renderers draw the same triangles, built here.

World frame: x east, y north, z up, metres. A primitive's ``tilt`` leans its +z axis
towards its own +x (a turn about its y axis), then ``yaw`` turns it counter-clockwise about
+z, both through its anchor point: R = Rz(yaw) Ry(tilt) (:func:`rotation`).

- ``box``: ``anchor`` is the centre, ``size`` the full extents (sx, sy, sz).
- ``cylinder`` / ``cone``: ``anchor`` is the centre of the base disc, ``size`` = (rx, ry, height).
- ``ellipsoid``: ``anchor`` is the centre, ``size`` the three radii.

``material`` selects the surface model in the shaders (:data:`MATERIALS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# surface models understood by the renderers; the number is what the shaders see
MATERIALS: dict[str, int] = {
    "matte": 0,
    "grass": 1,
    "brick": 2,
    "snow": 3,
    "leaves": 4,
    "glass": 5,  # windows: dark, mirror-like, sky reflected
    "metal": 6,  # reflective panels and structures: bright specular highlight
    "emissive": 7,  # unlit (lamp globes, debugging markers)
}

# facets of round solids per level of detail (0: near, 1: far). The software rasteriser
# is bound by vertex work, so distant trees get a coarse mesh.
_ROUND_SEGMENTS = (10, 6)
_ELLIPSOID_RINGS = (5, 3)
LOD_LEVELS = 2


@dataclass(frozen=True)
class Primitive:
    kind: str  # "box" | "cylinder" | "cone" | "ellipsoid"
    anchor: tuple[float, float, float]
    size: tuple[float, float, float]
    colour: tuple[float, float, float]  # linear RGB in [0, 1]
    material: str = "matte"
    yaw: float = 0.0  # rad
    tilt: float = 0.0  # rad from vertical (a slanted branch); 0: upright

    def __post_init__(self) -> None:
        if self.kind not in ("box", "cylinder", "cone", "ellipsoid"):
            raise ValueError(f"unknown primitive kind {self.kind!r}")
        if self.material not in MATERIALS:
            raise ValueError(
                f"unknown material {self.material!r}; expected one of {sorted(MATERIALS)}"
            )


def rotations(yaw: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(tilt) [N, 3, 3] for yaws and tilts [N]: each primitive's frame in the
    world's (columns: its axes)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    ct, st = np.cos(tilt), np.sin(tilt)
    zero = np.zeros_like(cy)
    return np.stack(
        [
            np.stack([cy * ct, -sy, cy * st], -1),
            np.stack([sy * ct, cy, sy * st], -1),
            np.stack([-st, zero, ct], -1),
        ],
        -2,
    )


def rotation(yaw: float, tilt: float = 0.0) -> np.ndarray:
    """:func:`rotations` of one primitive: [3, 3]."""
    return rotations(np.array([yaw], float), np.array([tilt], float))[0]


def _box_triangles() -> tuple[np.ndarray, np.ndarray]:
    """Unit cube [-0.5, 0.5]^3: positions [36, 3], normals [36, 3]."""
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            c = n * 0.5
            corners = [c + (a * u + b * v) * 0.5 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            for tri in ((0, 1, 2), (0, 2, 3)):
                faces.append(([corners[i] for i in tri], n))
    pos = np.array([p for tri, _ in faces for p in tri])
    nrm = np.array([n for _, n in faces for _ in range(3)])
    return pos, nrm


def _round_triangles(top_radius: float, lod: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder (top_radius 1) or cone (0), base disc at z=0, top at z=1."""
    k = _ROUND_SEGMENTS[lod]
    ang = np.linspace(0.0, 2.0 * np.pi, k + 1)
    pos, nrm = [], []
    slope = 1.0 - top_radius  # radial drop per unit height: tilts the side normals of a cone
    for i in range(k):
        a0, a1 = ang[i], ang[i + 1]
        b0 = np.array([np.cos(a0), np.sin(a0), 0.0])
        b1 = np.array([np.cos(a1), np.sin(a1), 0.0])
        t0 = b0 * top_radius + [0, 0, 1]
        t1 = b1 * top_radius + [0, 0, 1]
        n0 = np.array([np.cos(a0), np.sin(a0), slope])
        n1 = np.array([np.cos(a1), np.sin(a1), slope])
        n0 /= np.linalg.norm(n0)
        n1 /= np.linalg.norm(n1)
        pos += [b0, b1, t1, b0, t1, t0]
        nrm += [n0, n1, n1, n0, n1, n0]
        # no bottom disc: round solids stand on the ground or are seen from above
        if top_radius > 0:
            pos += [np.array([0, 0, 1.0]), t0, t1]
            nrm += [np.array([0, 0, 1.0])] * 3
    return np.array(pos), np.array(nrm)


def _sphere_triangles(lod: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere as a UV mesh: positions = normals."""
    k, r = _ROUND_SEGMENTS[lod], _ELLIPSOID_RINGS[lod]
    th = np.linspace(0.0, np.pi, r + 1)
    ph = np.linspace(0.0, 2.0 * np.pi, k + 1)

    def p(i: int, j: int) -> np.ndarray:
        return np.array(
            [np.sin(th[i]) * np.cos(ph[j]), np.sin(th[i]) * np.sin(ph[j]), np.cos(th[i])]
        )

    pos = []
    for i in range(r):
        for j in range(k):
            a, b, c, d = p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)
            pos += [a, b, c, a, c, d]
    pos = np.array(pos)
    return pos, pos.copy()


def _drop_degenerate(mesh: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Remove zero-area triangles (cone tips, sphere poles): the rasteriser pays per vertex."""
    pos, nrm = mesh
    tri = pos.reshape(-1, 3, 3)
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = np.repeat(area > 1e-9, 3)
    return pos[keep], nrm[keep]


# every triangle is counter-clockwise seen from outside, so back faces can be culled
_UNIT = [
    {
        "box": _box_triangles(),
        "cylinder": _round_triangles(1.0, lod),
        "cone": _drop_degenerate(_round_triangles(0.0, lod)),
        "ellipsoid": _drop_degenerate(_sphere_triangles(lod)),
    }
    for lod in range(LOD_LEVELS)
]


def primitive_triangles(prim: Primitive, lod: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of one primitive in world coordinates.

    Returns positions [3N, 3] and unit normals [3N, 3], counter-clockwise seen from outside.
    A scale S = diag(size) and rotation R = Rz(yaw) Ry(tilt) map the unit solid:
    p = R S p0 + anchor, and normals transform by the inverse transpose, n = R S^-1 n0 (then
    renormalised).
    """
    pos0, nrm0 = _UNIT[lod][prim.kind]
    size = np.asarray(prim.size, dtype=np.float64)
    rot = rotation(prim.yaw, prim.tilt)
    pos = (pos0 * size) @ rot.T + np.asarray(prim.anchor)
    nrm = (nrm0 / np.maximum(size, 1e-9)) @ rot.T
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return pos, nrm


def bounding_spheres(prims: list[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    """Centres [N, 3] and radii [N] of spheres enclosing each primitive (for view culling)."""
    centres = np.zeros((len(prims), 3))
    radii = np.zeros(len(prims))
    for i, p in enumerate(prims):
        sx, sy, sz = p.size
        if p.kind == "box":
            centres[i] = p.anchor
            radii[i] = 0.5 * np.sqrt(sx * sx + sy * sy + sz * sz)
        elif p.kind == "ellipsoid":
            centres[i] = p.anchor
            radii[i] = max(sx, sy, sz)
        else:  # the base disc's centre is the anchor: the middle is half the height up the axis
            centres[i] = np.asarray(p.anchor) + rotation(p.yaw, p.tilt)[:, 2] * (sz / 2)
            radii[i] = np.sqrt(max(sx, sy) ** 2 + (sz / 2) ** 2)
    return centres, radii


def vertex_counts(prims: list[Primitive], lod: int = 0) -> np.ndarray:
    """Number of vertices each primitive contributes to :func:`mesh_vertices`: int [N]."""
    return np.array([len(_UNIT[lod][p.kind][0]) for p in prims], dtype=np.int64)


def mesh_vertices(prims: list[Primitive], lod: int = 0) -> np.ndarray:
    """Interleaved vertex array for a list of primitives, in list order.

    Returns float32 [V, 10]: position (3), normal (3), colour (3), material id (1);
    every three rows are one triangle. Same triangles as :func:`primitive_triangles`,
    transformed a whole kind at a time (a flight's scene has hundreds of primitives).
    """
    if not prims:
        return np.zeros((0, 10), dtype=np.float32)
    counts = vertex_counts(prims, lod)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.empty((int(counts.sum()), 10), dtype=np.float64)
    kinds = np.array([p.kind for p in prims])
    for kind in np.unique(kinds):
        ids = np.flatnonzero(kinds == kind)
        pos0, nrm0 = _UNIT[lod][str(kind)]
        size = np.array([prims[i].size for i in ids], dtype=np.float64)[:, None, :]  # [M, 1, 3]
        anchor = np.array([prims[i].anchor for i in ids], dtype=np.float64)[:, None, :]
        rot = rotations(  # [M, 3, 3]
            np.array([prims[i].yaw for i in ids], float),
            np.array([prims[i].tilt for i in ids], float),
        )

        def turn(v: np.ndarray, rot: np.ndarray = rot) -> np.ndarray:
            # R = Rz(yaw) Ry(tilt) of each primitive applied to its vertices [M, V, 3]
            return np.einsum("mij,mvj->mvi", rot, v)

        pos = turn(pos0[None] * size) + anchor
        nrm = turn(nrm0[None] / np.maximum(size, 1e-9))
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
        colour = np.array([prims[i].colour for i in ids], dtype=np.float64)[:, None, :]
        material = np.array([MATERIALS[prims[i].material] for i in ids], dtype=np.float64)[
            :, None, None
        ]
        m, v = len(ids), len(pos0)
        block = np.concatenate(
            [pos, nrm, np.broadcast_to(colour, (m, v, 3)), np.broadcast_to(material, (m, v, 1))],
            axis=-1,
        )
        rows = (first[ids][:, None] + np.arange(v)[None]).ravel()
        out[rows] = block.reshape(-1, 10)
    return out.astype(np.float32)
