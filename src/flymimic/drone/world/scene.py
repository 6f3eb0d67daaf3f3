"""Scenes as data: a declarative spec per environment, sampled into concrete geometry per flight.

A :class:`SceneSpec` says what a place looks like (ground, sky and sun, fog, object
groups, targets, wind) and how much of it varies (every ``Range`` field is either a number
or ``[low, high]``, drawn uniformly per flight). The four test environments of the thesis
(Table 5.1) are YAML presets in ``presets/``; a new environment is a new YAML file, no code.

Placement. The closed-loop target sits at the world origin. Object groups are laid on
rings around it (``ring: [r_min, r_max]`` metres, ``sector_deg`` to restrict the bearing);
a group with ``fixed_layout: true`` is laid out from the scene's ``layout_seed`` — the same
trees every flight, like a real place — and otherwise from the flight's seed. Objects that
would stand in the flight corridor (the segment from the start to the target, widened by
the object's footprint) are left out for that flight, so the target starts in view. A solid
object is also left out when its outline seen from above comes within ``OUTLINE_CLEARANCE``
m of a corridor (more on a long one: ``OUTLINE_CLEARANCE_PER_M`` of its length) — a tree's
canopy can reach past its footprint, over a drone that climbs to keep a far target centred,
and a pilot wanders off the straight line — and a building, too big for a footprint circle,
when its outline comes within ``TARGET_CLEARANCE`` m of a target.

Variants (``variants: {winter: {...}}``) are partial specs merged over the base, e.g. the
thesis's summer / fall / winter-snow woods (Figure 4-2C); one is drawn per flight with
``variant_weights``.
"""

from __future__ import annotations

import copy
import dataclasses
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np

from flymimic.common.checks import (
    UNIT,
    at_least,
    check_allowed,
    finite,
    more_than,
    one_of,
    within,
)
from flymimic.common.config import ConfigError, from_dict, read_file
from flymimic.drone.world.geometry import MATERIALS, Primitive
from flymimic.drone.world.object_params import check_params
from flymimic.drone.world.objects import BUILDERS, CLEARED_BY_OUTLINE, FOOTPRINT, TARGETS
from flymimic.drone.world.obstacles import SOLID_KINDS, outline_near

Range = Union[float, tuple[float, float]]  # noqa: UP007 - the alias is inspected at run time
Colour = tuple[float, float, float]

PRESET_DIR = Path(__file__).parent / "presets"
THESIS_TARGETS = [
    "red_bag",
    "red_camping_chair",
    "orange_storage_box",
    "black_case",
    "burgundy_rc_car",
]


def sample_range(value: Range, rng: np.random.Generator) -> float:
    """A number stays itself; ``[lo, hi]`` is drawn uniformly."""
    if isinstance(value, int | float):
        return float(value)
    lo, hi = value
    return float(rng.uniform(lo, hi))


CORRIDOR_CLEARANCE = 1.0  # m, beyond an object's footprint, kept free either side of a corridor
TARGET_CLEARANCE = 2.0  # m, beyond an object's footprint, kept free around a target
# m between a solid's outline seen from above and a corridor of length L: at least
# OUTLINE_CLEARANCE, and OUTLINE_CLEARANCE_PER_M x L on a long one. It holds the drone's body
# (0.45 m) and the sideways wander of a pilot flying the corridor, which grows with its length
# (the expert strays up to 0.09 L from the straight line, docs/experiments/drone-obstacles.md)
OUTLINE_CLEARANCE = 2.0
OUTLINE_CLEARANCE_PER_M = 0.11

ANGLE_RANGE = finite(interval=True)  # degrees, any turn; [lo, hi] drawn uniformly
MAX_COUNT = 1000  # objects per group: more would take minutes to place and render


@dataclass
class GroundSpec:
    material: str = field(default="grass", metadata=one_of(MATERIALS))
    colour: Colour = field(default=(0.25, 0.42, 0.15), metadata=UNIT)
    # per flight, each channel moves by up to this much (uniform, clipped to [0, 1]): the
    # ground's colour varies with soil, season and light, and a policy that never saw it vary
    # reads the ground's colour as a cue (the patio's red brick as the chair,
    # docs/experiments/drone-benchmark.md)
    colour_jitter: float = field(default=0.0, metadata=UNIT)


@dataclass
class SkySpec:
    zenith: Colour = field(default=(0.32, 0.52, 0.85), metadata=UNIT)
    horizon: Colour = field(default=(0.75, 0.82, 0.9), metadata=UNIT)
    sun_elevation_deg: Range = field(default=(25.0, 60.0), metadata=within(-90, 90, interval=True))
    sun_azimuth_deg: Range = field(default=(0.0, 360.0), metadata=ANGLE_RANGE)
    sun_intensity: Range = field(default=(0.8, 1.1), metadata=at_least(0, interval=True))
    sun_colour: Colour = field(default=(1.0, 0.96, 0.88), metadata=UNIT)
    ambient: Range = field(default=(0.35, 0.5), metadata=at_least(0, interval=True))
    # strength of the veiling glare when the camera looks towards the sun
    glare: Range = field(default=0.0, metadata=at_least(0, interval=True))
    # how much a cast shadow darkens the ground
    shadow_strength: Range = field(default=(0.3, 0.5), metadata=within(0, 1, interval=True))


@dataclass
class FogSpec:
    # 1/m; transmittance exp(-density * distance)
    density: Range = field(default=(0.004, 0.012), metadata=at_least(0, interval=True))
    colour: Colour | None = field(default=None, metadata=UNIT)  # None: the sky's horizon colour


@dataclass
class WindSpec:
    """Gusts as an Ornstein-Uhlenbeck velocity disturbance per horizontal axis (see dynamics)."""

    mean: tuple[float, float] = (
        0.0,
        0.0,
    )  # m/s, steady drift the flight controller does not reject
    # m/s, stationary standard deviation of the gusts
    sigma: Range = field(default=(0.05, 0.25), metadata=at_least(0, interval=True))
    tau: float = field(default=2.0, metadata=more_than(0))  # s, gust correlation time


@dataclass
class GroupSpec:
    kind: str = field(metadata=one_of(BUILDERS))  # a builder in objects.BUILDERS
    count: Range = field(default=10, metadata=within(0, MAX_COUNT, interval=True))
    ring: tuple[float, float] = field(default=(5.0, 40.0), metadata=at_least(0, interval=True))
    sector_deg: tuple[float, float] = field(default=(0.0, 360.0), metadata=ANGLE_RANGE)
    # explicit (x, y); overrides ring/count
    positions: list[tuple[float, float]] | None = None
    yaw_deg: Range = field(default=(0.0, 360.0), metadata=ANGLE_RANGE)
    fixed_layout: bool = True
    min_spacing: float = field(default=0.0, metadata=at_least(0))  # m between objects of this group
    # what the builder reads (object_params.PARAMS[kind]): checked when the scene is read
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class SceneSpec:
    name: str
    description: str = ""
    # the fixed groups' layout; a seed of numpy's generators, so not negative
    layout_seed: int = field(default=0, metadata=at_least(0))
    ground: GroundSpec = field(default_factory=GroundSpec)
    sky: SkySpec = field(default_factory=SkySpec)
    fog: FogSpec = field(default_factory=FogSpec)
    wind: WindSpec = field(default_factory=WindSpec)
    groups: list[GroupSpec] = field(default_factory=list)
    # the closed-loop test target (thesis: the red camping chair)
    target: str = field(default="red_camping_chair", metadata=one_of(TARGETS))
    target_yaw_deg: Range = field(default=(0.0, 360.0), metadata=ANGLE_RANGE)
    # bearing of the start position seen from the target
    approach_heading_deg: Range = field(default=(0.0, 360.0), metadata=ANGLE_RANGE)
    collect_targets: list[str] = field(
        default_factory=lambda: list(THESIS_TARGETS), metadata=one_of(TARGETS, min_items=1)
    )
    # collection runs spread the targets on this ring (m)
    collect_ring: tuple[float, float] = field(
        default=(6.0, 11.0), metadata=more_than(0, interval=True)
    )
    # name -> a partial spec merged over this one; every variant is checked when read
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    # name -> relative weight (default 1 each); names must be variants', weights not all 0
    variant_weights: dict[str, float] | None = field(default=None, metadata=at_least(0))

    def variant(self, name: str | None, source: str | None = None) -> SceneSpec:
        """This spec with variant ``name`` merged over it (``None``: unchanged); ``source``
        (the file) goes before a refusal's key, ``variants.NAME``."""
        if name is None:
            return self
        if name not in self.variants:
            raise ConfigError(
                f"variant: expected one of {', '.join(sorted(self.variants))} "
                f"(the variants of scene {self.name!r}), got {name!r}"
            )
        where = f"{source or self.name}: variants.{name}"
        base = _to_plain(self)
        base.pop("variants")
        merged = _merge(base, self.variants[name], where)
        merged["variants"] = {}
        merged["variant_weights"] = None
        return _checked(merged, f"{where} (merged over the scene)")


@dataclass
class SceneInstance:
    """One flight's concrete world: geometry, lights and the target positions."""

    spec: SceneSpec
    variant: str | None
    primitives: list[Primitive]
    ground: GroundSpec
    targets: dict[str, np.ndarray]  # name -> [3] world position of the visual centre
    target_radius: dict[str, float]
    lighting: dict[str, Any]  # sun_dir [3] (towards the sun), sun_intensity, sun_colour, ambient,
    # sky_zenith, sky_horizon, fog_colour, fog_density, glare, shadow_strength
    footprints: list[tuple[str, float, float, float]]  # (kind, x, y, radius) for the top-down map
    wind_sigma: float
    # per footprint, the [start, stop) of its primitives in ``primitives`` (what it looks like)
    spans: list[tuple[int, int]] = field(default_factory=list)


# ---------------------------------------------------------------- parsing


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [_to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    return obj


def _merge(base: dict[str, Any], over: dict[str, Any], where: str = "") -> dict[str, Any]:
    """Deep merge for dicts; a list in ``over`` replaces the base list, except ``groups``,
    which is merged element-wise by ``kind`` so a variant can restyle one group. ``where``
    names ``over`` in the refusal of a group that is not a mapping."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if k == "groups" and isinstance(v, list) and isinstance(out.get("groups", []), list):
            groups = out.get("groups", [])
            for i, g in enumerate(v):
                if not isinstance(g, dict) or not all(isinstance(b, dict) for b in groups):
                    at = f"{where}: " if where else ""
                    raise ConfigError(f"{at}groups[{i}]: expected a mapping with a kind, got {g!r}")
                hit = [j for j, b in enumerate(groups) if b.get("kind") == g.get("kind")]
                if hit:
                    for j in hit:
                        groups[j] = _merge(groups[j], g, where)
                else:
                    groups.append(g)
            out["groups"] = groups
        elif isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, where)
        else:
            out[k] = copy.deepcopy(v)
    return out


def scene_from_dict(data: dict[str, Any], source: str = "<dict>") -> SceneSpec:
    """Parse and check a scene spec and every one of its variants: types, unknown keys, the
    allowed values each field declares (kinds, targets, materials, bounds, ordered ranges),
    each group's ``params`` and the variant weights. Every refusal is a ConfigError
    ``SOURCE: dotted.key: expected ..., got ...``."""
    spec = _checked(data, source)
    for name in spec.variants:
        spec.variant(name, source)
    return spec


def _checked(data: Any, source: str) -> SceneSpec:
    """The spec of ``data`` with its own fields checked (its variants are not)."""
    spec = from_dict(SceneSpec, data, where=source)
    try:
        for name, over in spec.variants.items():  # the reader checks only that it is a mapping
            if not isinstance(over, dict):
                raise ConfigError(
                    f"variants.{name}: expected a mapping (what differs from the scene), "
                    f"got {over!r}"
                )
        check_allowed(spec)
        for i, g in enumerate(spec.groups):
            check_params(g.kind, g.params, f"groups[{i}].params")
        _check_weights(spec)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    return spec


def _check_weights(spec: SceneSpec) -> None:
    weights = spec.variant_weights
    if weights is None:
        return
    for name, w in weights.items():
        if isinstance(w, bool) or not isinstance(w, int | float):
            raise ConfigError(f"variant_weights.{name}: expected a number, got {w!r}")
        if name not in spec.variants:
            raise ConfigError(
                f"variant_weights.{name}: expected a variant's name "
                f"({', '.join(sorted(spec.variants)) or 'the scene has none'}), got {name!r}"
            )
    if spec.variants and not sum(weights.get(n, 1.0) for n in spec.variants) > 0:
        raise ConfigError(
            f"variant_weights: expected at least one weight more than 0, got {weights}"
        )


def available_scenes() -> list[str]:
    """Names of the bundled presets."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_scene(name_or_path: str | Path) -> SceneSpec:
    """A bundled preset by name (``urban_patio``) or a YAML file by path. A file may start from
    another scene, ``extends: <preset or file>`` (a file relative to this one), and state only
    what differs: the two are merged as a variant merges into its scene."""
    path = _scene_path(name_or_path)
    return scene_from_dict(_read_scene(path, ()), str(path))


def _scene_path(name_or_path: str | Path, folder: Path | None = None) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        return folder / path if folder is not None and not path.is_absolute() else path
    path = PRESET_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        raise ConfigError(
            f"unknown environment {str(name_or_path)!r}; presets: {available_scenes()} "
            "(or give a .yaml path)"
        )
    return path


def _read_scene(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The mapping of the scene file ``path`` merged over the scene it ``extends``."""
    data = read_file(path)  # a ConfigError for a missing file, bad YAML or a non-mapping
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise ConfigError(
            f"{path}: extends: expected a preset's name or a .yaml path, got {base!r}"
        )
    try:
        base_path = _scene_path(base, path.parent)
    except ConfigError as e:
        raise ConfigError(f"{path}: extends: {e}") from None
    if base_path.resolve() in {c.resolve() for c in (*chain, path)}:
        cycle = " -> ".join(str(p) for p in (*chain, path, base_path))
        raise ConfigError(
            f"{path}: extends: expected a scene that does not extend it, got a cycle {cycle}"
        )
    return _merge(_read_scene(base_path, (*chain, path)), data, str(path))


# ---------------------------------------------------------------- sampling


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _place_group(g: GroupSpec, rng: np.random.Generator) -> list[tuple[float, float]]:
    if g.positions is not None:
        return [tuple(p) for p in g.positions]
    n = int(round(sample_range(g.count, rng)))
    pts: list[tuple[float, float]] = []
    tries = 0
    while len(pts) < n and tries < 50 * max(n, 1):
        tries += 1
        # uniform in area over the annulus: r^2 uniform
        r = np.sqrt(rng.uniform(g.ring[0] ** 2, g.ring[1] ** 2))
        a = np.deg2rad(rng.uniform(*g.sector_deg))
        p = (float(r * np.cos(a)), float(r * np.sin(a)))
        if g.min_spacing > 0 and any(
            np.hypot(p[0] - q[0], p[1] - q[1]) < g.min_spacing for q in pts
        ):
            continue
        pts.append(p)
    return pts


def choose_variant(spec: SceneSpec, rng: np.random.Generator) -> str | None:
    if not spec.variants:
        return None
    names = sorted(spec.variants)
    w = np.array([(spec.variant_weights or {}).get(n, 1.0) for n in names], dtype=float)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def instantiate(
    spec: SceneSpec,
    seed: int,
    corridors: list[tuple[np.ndarray, np.ndarray]] = (),
    targets: dict[str, tuple[float, float]] | None = None,
    variant: str | None = "random",
) -> SceneInstance:
    """Sample one flight's world from a spec.

    seed: the flight's seed (lighting, variant, wind strength, non-fixed groups, target yaw).
    corridors: segments (a [2], b [2]) in the ground plane to keep free of objects.
    targets: name -> ground (x, y); default: only ``spec.target`` at the origin.
    variant: a variant name, ``None`` for the base spec, or ``"random"`` to draw one.

    The flight's generator is drawn from in a fixed order: variant, target yaws, the groups
    that are not fixed, lighting, wind, the ground's colour jitter.
    """
    rng = np.random.default_rng(seed)
    chosen = choose_variant(spec, rng) if variant == "random" else variant
    s = spec.variant(chosen)
    targets = targets if targets is not None else {s.target: (0.0, 0.0)}
    parts = _Parts()
    target_pos: dict[str, np.ndarray] = {}
    target_radius: dict[str, float] = {}
    for name, (x, y) in targets.items():
        info = TARGETS[name]
        yaw = np.deg2rad(sample_range(s.target_yaw_deg, rng))
        parts.add(info.builder(x, y, yaw, rng, {}), (name, x, y, info.radius))
        target_pos[name] = np.array([x, y, info.centre_height])
        target_radius[name] = info.radius
    keep_clear = [np.array(t) for t in targets.values()]
    for gi, g in enumerate(s.groups):
        _place_objects(parts, s, gi, g, rng, keep_clear, corridors)
    lighting = _lighting(s, rng)
    wind_sigma = sample_range(s.wind.sigma, rng)
    return SceneInstance(
        spec=s,
        variant=chosen,
        primitives=parts.primitives,
        ground=_jittered_ground(s.ground, rng),
        targets=target_pos,
        target_radius=target_radius,
        lighting=lighting,
        footprints=parts.footprints,
        wind_sigma=wind_sigma,
        spans=parts.spans,
    )


@dataclass
class _Parts:
    """The primitives of a scene as they are built, with each object's footprint and span."""

    primitives: list[Primitive] = field(default_factory=list)
    footprints: list[tuple[str, float, float, float]] = field(default_factory=list)
    spans: list[tuple[int, int]] = field(default_factory=list)

    def add(self, built: list[Primitive], footprint: tuple[str, float, float, float]) -> None:
        self.spans.append((len(self.primitives), len(self.primitives) + len(built)))
        self.primitives += built
        self.footprints.append(footprint)


def _place_objects(
    parts: _Parts,
    s: SceneSpec,
    gi: int,
    g: GroupSpec,
    rng: np.random.Generator,
    keep_clear: list[np.ndarray],
    corridors: list[tuple[np.ndarray, np.ndarray]],
) -> None:
    """Build group ``g`` (the ``gi``-th of ``s``) into ``parts``, leaving out the objects that
    would stand near a target or in a corridor."""
    # each fixed group draws from its own stream (stable across processes, unlike hash()),
    # so restyling one group in a variant does not move the others' objects
    grng = (
        np.random.default_rng([s.layout_seed, gi, zlib.crc32(g.kind.encode())])
        if g.fixed_layout
        else rng
    )
    pts = _place_group(g, grng)
    radius = FOOTPRINT.get(g.kind, 1.0)
    for x, y in pts:
        yaw = np.deg2rad(sample_range(g.yaw_deg, grng))
        obj_rng = np.random.default_rng(grng.integers(2**31)) if g.fixed_layout else rng
        p = np.array([x, y])
        if radius > 0 and _footprint_in_the_way(p, radius, keep_clear, corridors):
            continue
        built = BUILDERS[g.kind](x, y, yaw, obj_rng, g.params)
        if g.kind in SOLID_KINDS and _outline_in_the_way(
            built, keep_clear if g.kind in CLEARED_BY_OUTLINE else [], corridors
        ):
            continue
        parts.add(built, (g.kind, x, y, max(radius, 0.5)))


def _footprint_in_the_way(
    p: np.ndarray,
    radius: float,
    keep_clear: list[np.ndarray],
    corridors: list[tuple[np.ndarray, np.ndarray]],
) -> bool:
    """Whether a footprint circle (centre p [2], radius m) stands near a target or a corridor."""
    near_target = any(np.linalg.norm(p - t) < radius + TARGET_CLEARANCE for t in keep_clear)
    return near_target or any(
        _segment_distance(p, np.asarray(a), np.asarray(b)) < radius + CORRIDOR_CLEARANCE
        for a, b in corridors
    )


def _outline_in_the_way(
    built: list[Primitive],
    keep_clear: list[np.ndarray],
    corridors: list[tuple[np.ndarray, np.ndarray]],
) -> bool:
    """Whether an object's outline seen from above stands near a target or a corridor."""
    near_target = any(outline_near(built, t, t, TARGET_CLEARANCE) for t in keep_clear)
    return near_target or any(
        outline_near(built, a, b, _outline_clearance(a, b)) for a, b in corridors
    )


def _outline_clearance(a: np.ndarray, b: np.ndarray) -> float:
    """m kept between a solid's outline and the corridor a -> b (see OUTLINE_CLEARANCE)."""
    length = float(np.linalg.norm(np.asarray(b, float) - np.asarray(a, float)))
    return max(OUTLINE_CLEARANCE, OUTLINE_CLEARANCE_PER_M * length)


def _lighting(s: SceneSpec, rng: np.random.Generator) -> dict[str, Any]:
    """One flight's sun, sky and fog (:attr:`SceneInstance.lighting`)."""
    sky = s.sky
    el = np.deg2rad(sample_range(sky.sun_elevation_deg, rng))
    az = np.deg2rad(sample_range(sky.sun_azimuth_deg, rng))
    return {
        "sun_dir": np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]),
        "sun_intensity": sample_range(sky.sun_intensity, rng),
        "sun_colour": np.array(sky.sun_colour),
        "ambient": sample_range(sky.ambient, rng),
        "sky_zenith": np.array(sky.zenith),
        "sky_horizon": np.array(sky.horizon),
        "fog_colour": np.array(s.fog.colour if s.fog.colour is not None else sky.horizon),
        "fog_density": sample_range(s.fog.density, rng),
        "glare": sample_range(sky.glare, rng),
        "shadow_strength": sample_range(sky.shadow_strength, rng),
    }


def _jittered_ground(ground: GroundSpec, rng: np.random.Generator) -> GroundSpec:
    """The ground with its colour moved by up to ``colour_jitter`` per channel. Drawn last, so a
    jittered scene keeps the same objects and light as the scene without jitter."""
    if ground.colour_jitter <= 0:
        return ground
    colour = np.clip(
        np.add(ground.colour, rng.uniform(-ground.colour_jitter, ground.colour_jitter, 3)),
        0.0,
        1.0,
    )
    return dataclasses.replace(ground, colour=tuple(float(c) for c in colour))
