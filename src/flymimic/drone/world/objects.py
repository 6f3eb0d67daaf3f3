"""Builders that turn one placed object (a tree, a chair, a target...) into primitives.

Each builder takes the object's ground position (x, y), its yaw, a random generator for
the object's own variation, and the group's parameters from the scene spec; it returns
the :class:`~flymimic.drone.world.geometry.Primitive` list. Sizes follow the real things in
Figure 4-2 (a camping chair is about 0.9 m tall, an RC car 0.45 m long).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from flymimic.drone.world.geometry import Primitive

Colour = tuple[float, float, float]


def _jitter(colour: Colour, rng: np.random.Generator, amount: float) -> Colour:
    c = np.clip(np.asarray(colour) * (1.0 + rng.uniform(-amount, amount, 3)), 0.0, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _local(
    x: float, y: float, yaw: float, dx: float, dy: float, z: float
) -> tuple[float, float, float]:
    """Point (dx, dy) in the object's frame, turned by yaw and moved to (x, y)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return (x + c * dx - s * dy, y + s * dx + c * dy, z)


def _pick(rng: np.random.Generator, options: list[Any]) -> Any:
    return options[int(rng.integers(len(options)))]


BRANCH_TILT = np.deg2rad(50.0)  # a bare tree's branches, from vertical


def tree(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    """Trunk cylinder plus a canopy (cone for conifers, ellipsoid for broadleaf, none when bare)."""
    h = rng.uniform(*p.get("height", (6.0, 12.0)))
    r = rng.uniform(*p.get("trunk_radius", (0.12, 0.3)))
    trunk = p.get("trunk_colour", (0.28, 0.2, 0.13))
    out = [Primitive("cylinder", (x, y, 0.0), (r, r, h), _jitter(trunk, rng, 0.15), "matte", yaw)]
    kind = _pick(rng, p.get("kinds", ["broadleaf", "conifer"]))
    if rng.uniform() < p.get("canopy_probability", 1.0) and kind != "bare":
        canopy = _jitter(_pick(rng, p.get("canopy_colours", [(0.16, 0.38, 0.12)])), rng, 0.2)
        material = p.get("canopy_material", "matte")
        if kind == "conifer":
            cr = rng.uniform(1.2, 2.2)
            out.append(
                Primitive("cone", (x, y, h * 0.25), (cr, cr, h * 0.85), canopy, material, yaw)
            )
        else:
            cr = rng.uniform(1.6, 3.0)
            out.append(
                Primitive(
                    "ellipsoid",
                    (x, y, h * 0.72),
                    (cr, cr * rng.uniform(0.8, 1.1), h * 0.35),
                    canopy,
                    material,
                    yaw,
                )
            )
    else:
        # a leafless tree: a few branches slanting out of the trunk so it reads as a tree
        # against snow, not a pole; each starts inside the trunk and leans away from it
        for k in range(3):
            a = yaw + k * 2.1
            z0 = h * (0.45 + 0.15 * k)
            out.append(
                Primitive(
                    "cylinder",
                    _local(x, y, a, 0.5 * r, 0.0, z0),
                    (r * 0.35, r * 0.35, h * 0.3),
                    _jitter(trunk, rng, 0.1),
                    "matte",
                    a,
                    BRANCH_TILT,
                )
            )
    return out


def bush(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    s = rng.uniform(*p.get("radius", (0.4, 1.0)))
    colour = _jitter(_pick(rng, p.get("colours", [(0.2, 0.35, 0.12)])), rng, 0.2)
    return [
        Primitive(
            "ellipsoid",
            (x, y, s * 0.6),
            (s, s * rng.uniform(0.7, 1.2), s * 0.75),
            colour,
            p.get("material", "matte"),
            yaw,
        )
    ]


def rock(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    s = rng.uniform(*p.get("radius", (0.2, 0.6)))
    colour = _jitter(p.get("colour", (0.45, 0.44, 0.42)), rng, 0.15)
    return [Primitive("ellipsoid", (x, y, s * 0.3), (s, s * 0.8, s * 0.55), colour, "matte", yaw)]


def building(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    """A block with rows of windows on its two long faces and an optional metal panel."""
    w = rng.uniform(*p.get("width", (12.0, 30.0)))
    d = rng.uniform(*p.get("depth", (8.0, 15.0)))
    floors = int(rng.integers(*p.get("floors", (2, 6))))
    fh = 3.2
    h = floors * fh
    wall = _jitter(_pick(rng, p.get("wall_colours", [(0.62, 0.58, 0.52)])), rng, 0.08)
    out = [Primitive("box", (x, y, h / 2), (w, d, h), wall, "matte", yaw)]
    glass = tuple(p.get("window_colour", (0.12, 0.16, 0.22)))
    n_win = max(1, int(w / 3.0))
    for f in range(floors):
        for k in range(n_win):
            dx = -w / 2 + (k + 0.5) * w / n_win
            for side in (-1, 1):
                c = _local(x, y, yaw, dx, side * (d / 2 + 0.03), f * fh + 1.7)
                out.append(Primitive("box", c, (w / n_win * 0.6, 0.06, 1.6), glass, "glass", yaw))
    if rng.uniform() < p.get("metal_panel_probability", 0.5):
        c = _local(x, y, yaw, 0.0, -(d / 2 + 0.08), h * 0.5)
        out.append(Primitive("box", c, (w * 0.3, 0.1, h * 0.9), (0.75, 0.77, 0.8), "metal", yaw))
    return out


def metal_structure(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    """A large reflective sculpture / canopy frame: slanted steel slabs on posts."""
    h = rng.uniform(*p.get("height", (3.0, 7.0)))
    w = rng.uniform(2.0, 5.0)
    steel = (0.78, 0.8, 0.84)
    out = [
        Primitive(
            "cylinder",
            _local(x, y, yaw, sx * w / 2, 0.0, 0.0),
            (0.12, 0.12, h),
            steel,
            "metal",
            yaw,
        )
        for sx in (-1, 1)
    ]
    out.append(Primitive("box", (x, y, h), (w + 0.6, 1.6, 0.15), steel, "metal", yaw))
    out.append(
        Primitive(
            "box",
            _local(x, y, yaw, 0.0, 0.4, h * 0.55),
            (w * 0.8, 0.08, h * 0.6),
            steel,
            "metal",
            yaw,
        )
    )
    return out


def lamp_post(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    h = rng.uniform(*p.get("height", (3.5, 4.5)))
    pole = (0.12, 0.12, 0.13)
    return [
        Primitive("cylinder", (x, y, 0.0), (0.07, 0.07, h), pole, "metal", yaw),
        Primitive(
            "ellipsoid", (x, y, h + 0.2), (0.22, 0.22, 0.28), (0.95, 0.93, 0.82), "emissive", yaw
        ),
    ]


def patio(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    """A raised slab of brick paving (the ground material can be brick too; this is a terrace)."""
    w = rng.uniform(*p.get("width", (8.0, 16.0)))
    d = rng.uniform(*p.get("depth", (8.0, 16.0)))
    return [
        Primitive(
            "box",
            (x, y, 0.01),
            (w, d, 0.02),
            tuple(p.get("colour", (0.55, 0.25, 0.18))),
            "brick",
            yaw,
        )
    ]


def bench(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    wood = _jitter(p.get("colour", (0.45, 0.3, 0.18)), rng, 0.1)
    out = [Primitive("box", (x, y, 0.45), (1.8, 0.45, 0.06), wood, "matte", yaw)]
    out.append(
        Primitive("box", _local(x, y, yaw, 0.0, -0.2, 0.75), (1.8, 0.05, 0.4), wood, "matte", yaw)
    )
    for sx in (-0.8, 0.8):
        out.append(
            Primitive(
                "box",
                _local(x, y, yaw, sx, 0.0, 0.22),
                (0.06, 0.4, 0.44),
                (0.15, 0.15, 0.15),
                "metal",
                yaw,
            )
        )
    return out


def chair(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    """A chair of one of three styles: camping (fabric, armrests), plastic patio, or stool-like.

    ``p["colour"]`` fixes the colour (the target chair); otherwise one of ``p["colours"]``.
    ``p["style"]`` fixes the style; ``p["scale"]`` its size.
    """
    colour = (
        tuple(p["colour"])
        if "colour" in p
        else _jitter(_pick(rng, p.get("colours", [(0.2, 0.3, 0.7)])), rng, 0.1)
    )
    style = p.get("style") or _pick(rng, p.get("styles", ["camping", "patio", "stool"]))
    k = float(p["scale"]) if "scale" in p else rng.uniform(*p.get("scale_range", (0.8, 1.15)))
    if style == "camping":
        return _camping_chair(x, y, yaw, k, colour)
    if style == "patio":
        return _patio_chair(x, y, yaw, k, colour)
    return [
        Primitive("cylinder", (x, y, 0.0), (0.25 * k, 0.25 * k, 0.55 * k), colour, "matte", yaw),
        _chair_back(x, y, yaw, colour, -0.2 * k, 0.8 * k, (0.4 * k, 0.05 * k, 0.5 * k)),
    ]


def _chair_back(
    x: float,
    y: float,
    yaw: float,
    colour: Colour,
    back_y: float,
    back_z: float,
    size: tuple[float, float, float],
) -> Primitive:
    """A chair's backrest: a box centred ``back_y`` behind the chair's centre, ``back_z`` up."""
    return Primitive("box", _local(x, y, yaw, 0.0, back_y, back_z), size, colour, "matte", yaw)


def _chair_leg(
    x: float,
    y: float,
    yaw: float,
    dx: float,
    dy: float,
    size: tuple[float, float, float],
    colour: Colour,
    material: str,
) -> Primitive:
    """A leg standing on the ground at (dx, dy) in the chair's frame."""
    return Primitive("cylinder", _local(x, y, yaw, dx, dy, 0.0), size, colour, material, yaw)


def _camping_chair(x: float, y: float, yaw: float, k: float, colour: Colour) -> list[Primitive]:
    frame = (0.1, 0.1, 0.1)
    out = [
        Primitive("box", (x, y, 0.45 * k), (0.55 * k, 0.5 * k, 0.08 * k), colour, "matte", yaw),
        _chair_back(x, y, yaw, colour, -0.27 * k, 0.72 * k, (0.55 * k, 0.06 * k, 0.55 * k)),
    ]
    for sx in (-1, 1):
        out.append(
            Primitive(
                "box",
                _local(x, y, yaw, sx * 0.3 * k, 0.0, 0.62 * k),
                (0.06 * k, 0.5 * k, 0.05 * k),
                frame,
                "matte",
                yaw,
            )
        )
        leg = (0.02 * k, 0.02 * k, 0.45 * k)
        out += [
            _chair_leg(x, y, yaw, sx * 0.26 * k, sy * 0.22 * k, leg, frame, "metal")
            for sy in (-1, 1)
        ]
    return out


def _patio_chair(x: float, y: float, yaw: float, k: float, colour: Colour) -> list[Primitive]:
    out = [
        Primitive("box", (x, y, 0.42 * k), (0.45 * k, 0.45 * k, 0.05 * k), colour, "matte", yaw),
        _chair_back(x, y, yaw, colour, -0.22 * k, 0.68 * k, (0.45 * k, 0.04 * k, 0.5 * k)),
    ]
    leg = (0.025 * k, 0.025 * k, 0.42 * k)
    return out + [
        _chair_leg(x, y, yaw, sx * 0.19 * k, sy * 0.19 * k, leg, colour, "matte")
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]


# ---------------------------------------------------------------- the five thesis targets


def red_bag(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    red = (0.75, 0.06, 0.05)
    return [
        Primitive("box", (x, y, 0.2), (0.55, 0.3, 0.4), red, "matte", yaw),
        Primitive("box", (x, y, 0.45), (0.3, 0.04, 0.1), (0.1, 0.1, 0.1), "matte", yaw),
    ]


def red_camping_chair(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    return chair(x, y, yaw, rng, {"colour": (0.78, 0.05, 0.06), "style": "camping", "scale": 1.1})


def orange_storage_box(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    orange = (0.95, 0.42, 0.05)
    return [
        Primitive("box", (x, y, 0.22), (0.7, 0.45, 0.44), orange, "matte", yaw),
        Primitive("box", (x, y, 0.46), (0.74, 0.49, 0.05), (0.85, 0.36, 0.04), "matte", yaw),
    ]


def black_case(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    # matte: a mirror-like "metal" case reflects the sky and reads slate grey, not black
    return [
        Primitive("box", (x, y, 0.25), (0.6, 0.22, 0.5), (0.04, 0.04, 0.045), "matte", yaw),
        Primitive("box", (x, y, 0.53), (0.2, 0.05, 0.06), (0.02, 0.02, 0.02), "matte", yaw),
    ]


def burgundy_rc_car(
    x: float, y: float, yaw: float, rng: np.random.Generator, p: dict[str, Any]
) -> list[Primitive]:
    body = (0.45, 0.04, 0.12)  # matte: under the "metal" sky reflection it read mauve
    out = [
        Primitive("box", (x, y, 0.14), (0.45, 0.24, 0.1), body, "matte", yaw),
        Primitive(
            "box", _local(x, y, yaw, -0.03, 0.0, 0.22), (0.22, 0.18, 0.07), body, "matte", yaw
        ),
    ]
    for sx in (-0.16, 0.16):
        for sy in (-0.14, 0.14):
            out.append(
                Primitive(
                    "cylinder",
                    _local(x, y, yaw, sx, sy - 0.03 * np.sign(sy), 0.07),
                    (0.07, 0.07, 0.06),
                    (0.05, 0.05, 0.05),
                    "matte",
                    yaw + np.pi / 2,
                )
            )
    return out


@dataclass(frozen=True)
class TargetInfo:
    """What the protocol needs to know of a target: where its visual centre sits and how big it
    is."""

    builder: Callable[..., list[Primitive]]
    centre_height: float  # m above ground: the point a pilot centres in the frame
    radius: float  # m, rough half-size; closer than this is a collision


TARGETS: dict[str, TargetInfo] = {
    "red_bag": TargetInfo(red_bag, 0.25, 0.35),
    "red_camping_chair": TargetInfo(red_camping_chair, 0.55, 0.45),
    "orange_storage_box": TargetInfo(orange_storage_box, 0.25, 0.45),
    "black_case": TargetInfo(black_case, 0.28, 0.35),
    "burgundy_rc_car": TargetInfo(burgundy_rc_car, 0.15, 0.3),
}

BUILDERS: dict[str, Callable[..., list[Primitive]]] = {
    "tree": tree,
    "bush": bush,
    "rock": rock,
    "building": building,
    "metal_structure": metal_structure,
    "lamp_post": lamp_post,
    "patio": patio,
    "bench": bench,
    "chair": chair,
    **{name: info.builder for name, info in TARGETS.items()},
}

# footprint radius (m) used to keep objects out of the flight corridor; 0 = not by a circle
FOOTPRINT: dict[str, float] = {
    "tree": 2.0,
    "bush": 1.0,
    "rock": 0.6,
    "building": 0.0,  # by its outline (CLEARED_BY_OUTLINE)
    "metal_structure": 3.0,
    "lamp_post": 0.4,
    "patio": 0.0,
    "bench": 1.0,
    "chair": 0.5,
}

# kinds too large and too far from round for a footprint circle (a 30 m x 8 m block): such an
# object is kept out of a corridor by its own outline seen from above
CLEARED_BY_OUTLINE = frozenset({"building"})
