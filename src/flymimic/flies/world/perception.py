r"""Egocentric perception ζ: the 151 values x_{t,f} a fly sees (paper, sections 2.3 and 3.1).

Layout of ``x`` [B, F, 151]::

    0:72     wall slices   s^wall   (transformed distance to the dish wall)
    72:144   fly slices    s^fly    (transformed distance to the nearest other fly, 0 = none)
    144      ori           absolute heading (rad)
    145:149  wing_l_len, wing_l_ang, wing_r_len, wing_r_ang
    149:151  major, minor

Slices. The field of view is cut into 72 sectors of Δ = 5°. Slice 0 starts directly behind
the fly and the index runs clockwise (seen from above, y up), so slice k covers egocentric
angles (counter-clockwise from the heading) in (π - (k+1)Δ, π - kΔ] and its centre ray points
to ``ori + π - (k + 0.5) Δ``::

                        ahead (0°)
                  35 | 36
            ...          ...
       18 | 17               53 | 54
     left (+90°)             right (-90°)
            ...          ...
                   0 | 71
                  behind (180°)

Straight ahead is the boundary of slices 35 and 36, left (+90°) of 17/18, right of 53/54,
and behind of 71/0 (the wrap-around).

Wall slice k: the distance along the slice's centre ray from the fly's centre ``p`` to the
dish wall, closed form for a ray inside a circle of radius R:

    d_k = -p·u_k + sqrt((p·u_k)^2 - (|p|^2 - R^2)),   u_k = (cos θ_k, sin θ_k)

Fly slice k: every other fly is its body ellipse (centre, ``ori``, full axes ``major``,
``minor``). From the viewer its angular extent is the exact cone between the two tangent
rays (found in the frame where the ellipse is the unit circle, in which tangency is kept by
the affine map). Slice k sees that fly when its sector overlaps the cone; the distance is
measured along the ray in the overlap nearest the slice centre (the centre ray itself when
the fly covers it, else the cone's edge, which grazes the ellipse), so a distant fly
narrower than a slice is still seen. Each slice keeps the nearest fly: nearer flies occlude
farther ones at slice resolution. A viewer inside another fly's ellipse (touching flies in
real tracks) sees it in every slice, at the exit distance of each centre ray.

Transforms (``vision=``), applied to distances floored at ``min_distance`` pixels:

    "inverse" (paper, default):  wall 1/d,                     fly 1/d
    "eyjolfsdottir":             wall exp(-d / wall_scale),    fly 1 - min(1, .05 max(0, d-1)^0.6)

The second is the form used in the Eyjolfsdottir/Branson fly-modelling code for flies; its
wall term there is an exponential, here with length scale ``wall_scale`` (default 10 px,
our choice; pass another through ``vision_kwargs``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.state import STATE_FIELDS, FlyState

N_SLICES = 72
SLICE_WIDTH = 2 * math.pi / N_SLICES  # Δ = 5°
N_PERCEPTION = 2 * N_SLICES + 7  # 151
WALL = slice(0, N_SLICES)
FLIES = slice(N_SLICES, 2 * N_SLICES)
BODY = slice(2 * N_SLICES, N_PERCEPTION)
PERCEPTION_NAMES: tuple[str, ...] = (
    *(f"wall_{k}" for k in range(N_SLICES)),
    *(f"fly_{k}" for k in range(N_SLICES)),
    *STATE_FIELDS[2:],  # ori, wings, body axes: the state without the position
)

Transform = Callable[[torch.Tensor], torch.Tensor]


def _inverse(d: torch.Tensor) -> torch.Tensor:
    return 1.0 / d


def _eyjolfsdottir_fly(d: torch.Tensor) -> torch.Tensor:
    return 1.0 - torch.clamp(0.05 * torch.clamp(d - 1.0, min=0.0) ** 0.6, max=1.0)


def vision_transforms(name: str, wall_scale: float = 10.0) -> tuple[Transform, Transform]:
    """(wall, fly) distance transforms registered under ``name``.

    Both map a distance tensor (pixels, >= ``min_distance``) to a vision value of the same
    shape; a slice with no fly is always 0, independent of the transform.
    """
    if name == "inverse":
        return _inverse, _inverse
    if name == "eyjolfsdottir":
        return (lambda d: torch.exp(-d / wall_scale)), _eyjolfsdottir_fly
    raise ValueError(f"unknown vision transform {name!r}; expected one of {VISION_NAMES}")


VISION_NAMES: tuple[str, ...] = ("inverse", "eyjolfsdottir")


def slice_centres(ori: torch.Tensor) -> torch.Tensor:
    """World direction of each slice's centre ray; ``ori`` [B, F] -> [B, F, 72] (rad)."""
    k = torch.arange(N_SLICES, dtype=ori.dtype, device=ori.device)
    return ori[..., None] + math.pi - (k + 0.5) * SLICE_WIDTH


def wall_distances(state: FlyState, arena: Arena) -> torch.Tensor:
    """Distance along each slice's centre ray to the dish wall, [B, F, 72] (pixels, >= 0)."""
    theta = slice_centres(state.ori)
    ux, uy = torch.cos(theta), torch.sin(theta)
    px, py = state.x[..., None], state.y[..., None]
    pu = px * ux + py * uy
    c = px * px + py * py - arena.radius**2
    return (-pu + torch.sqrt((pu * pu - c).clamp_min(0.0))).clamp_min(0.0)


class _Others(NamedTuple):
    """Viewer i and each other fly j != i, as pairs [B, F, F-1]: the other fly's centre,
    orientation (cos, sin) and semi-axes, and the viewer in that fly's ellipse frame, scaled
    so the ellipse is the unit circle (pu, pv; rho2 = pu² + pv²)."""

    vx: torch.Tensor
    vy: torch.Tensor
    cx: torch.Tensor
    cy: torch.Tensor
    co: torch.Tensor
    so: torch.Tensor
    a: torch.Tensor
    b: torch.Tensor
    pu: torch.Tensor
    pv: torch.Tensor
    rho2: torch.Tensor


def _others(state: FlyState) -> _Others:
    F = state.shape[1]
    # Pairs [B, F, F-1]: viewer i looks at each other fly j != i (no self pairs to mask).
    others = torch.tensor(
        [[j for j in range(F) if j != i] for i in range(F)], device=state.x.device
    )
    vx, vy = state.x[:, :, None], state.y[:, :, None]
    cx, cy = state.x[:, others], state.y[:, others]
    ori_o = state.ori[:, others]
    co, so = torch.cos(ori_o), torch.sin(ori_o)
    a = (state.major / 2).clamp_min(1e-6)[:, others]
    b = (state.minor / 2).clamp_min(1e-6)[:, others]
    dx, dy = vx - cx, vy - cy
    pu = (dx * co + dy * so) / a
    pv = (-dx * so + dy * co) / b
    return _Others(vx, vy, cx, cy, co, so, a, b, pu, pv, pu * pu + pv * pv)


def _cone(o: _Others, theta_c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(lo, hi) [B, F, F-1]: the slices each other fly's ellipse covers, in slice units
    relative to the direction of its centre; the whole ring for a viewer inside it."""
    # Tangent points at polar angles phi ± alpha of the unit circle, mapped back to world.
    phi = torch.atan2(o.pv, o.pu)
    alpha = torch.acos(torch.rsqrt(o.rho2.clamp_min(1.0 + 1e-12)))
    halves = []
    for sign in (1.0, -1.0):
        ang = phi + sign * alpha
        tu, tv = o.a * torch.cos(ang), o.b * torch.sin(ang)
        tx = o.cx + tu * o.co - tv * o.so
        ty = o.cy + tu * o.so + tv * o.co
        rel = torch.atan2(ty - o.vy, tx - o.vx) - theta_c
        halves.append(torch.remainder(rel + math.pi, 2 * math.pi) - math.pi)
    # Slice index grows clockwise, i.e. with decreasing world angle, hence the sign flip.
    lo = -torch.maximum(halves[0], halves[1]) / SLICE_WIDTH
    hi = -torch.minimum(halves[0], halves[1]) / SLICE_WIDTH
    outside = o.rho2 > 1.0
    lo = torch.where(outside, lo, torch.full_like(lo, -N_SLICES))
    hi = torch.where(outside, hi, torch.full_like(hi, N_SLICES))
    return lo, hi


def _ray_distance(o: _Others, theta: torch.Tensor, covered: torch.Tensor) -> torch.Tensor:
    """Distance along the rays ``theta`` [B, F, F-1, 72] to each other fly's ellipse; +inf
    where the slice does not cover it."""
    ux, uy = torch.cos(theta), torch.sin(theta)
    co, so, a, b = o.co[..., None], o.so[..., None], o.a[..., None], o.b[..., None]
    # Ray p + t u against the unit circle in the scaled ellipse frame.
    Uu = (ux * co + uy * so) / a
    Uv = (-ux * so + uy * co) / b
    A = Uu * Uu + Uv * Uv
    Bh = o.pu[..., None] * Uu + o.pv[..., None] * Uv
    C = (o.rho2 - 1.0)[..., None]
    root = torch.sqrt((Bh * Bh - A * C).clamp_min(0.0))
    t = torch.where((o.rho2 > 1.0)[..., None], -Bh - root, -Bh + root) / A
    return torch.where(covered, t.clamp_min(0.0), torch.full_like(t, math.inf))


def fly_distances(state: FlyState) -> torch.Tensor:
    """Distance per slice to the nearest other fly's body ellipse, [B, F, 72]; +inf = none.

    A slice that overlaps another fly's cone looks along the ray of the cone nearest to the
    slice's centre, so a fly narrower than a slice is still seen by the slice it falls in."""
    B, F = state.shape
    if F < 2:
        return torch.full((B, F, N_SLICES), math.inf, dtype=state.dtype, device=state.x.device)
    o = _others(state)
    theta_c = torch.atan2(o.cy - o.vy, o.cx - o.vx)
    lo, hi = _cone(o, theta_c)
    ori_v = state.ori[:, :, None]
    s_c = torch.remainder(ori_v + math.pi - theta_c, 2 * math.pi) / SLICE_WIDTH  # [B, F, F-1]
    k = torch.arange(N_SLICES, dtype=state.dtype, device=state.x.device) + 0.5
    offset = torch.remainder(k - s_c[..., None] + N_SLICES / 2, N_SLICES) - N_SLICES / 2
    lo4, hi4 = lo[..., None], hi[..., None]
    covered = (offset + 0.5 > lo4) & (offset - 0.5 < hi4)
    rel_star = torch.minimum(torch.maximum(offset, lo4), hi4)
    theta = theta_c[..., None] - rel_star * SLICE_WIDTH  # [B, F, F-1, 72]
    return _ray_distance(o, theta, covered).amin(dim=2)


def body_features(state: FlyState) -> torch.Tensor:
    """The 7 absolute body values [B, F, 7]: ori, wings (l len, l ang, r len, r ang), axes."""
    return torch.stack(
        [
            state.ori,
            state.wing_l_len,
            state.wing_l_ang,
            state.wing_r_len,
            state.wing_r_ang,
            state.major,
            state.minor,
        ],
        dim=-1,
    )


def perceive(
    state: FlyState,
    arena: Arena,
    vision: str = "inverse",
    min_distance: float = 1.0,
    **vision_kwargs: float,
) -> torch.Tensor:
    """Perception of every fly: ``state`` [B, F] fields -> x [B, F, 151] (layout above)."""
    wall_t, fly_t = vision_transforms(vision, **vision_kwargs)
    wall = wall_t(wall_distances(state, arena).clamp_min(min_distance))
    d_fly = fly_distances(state)
    seen = torch.isfinite(d_fly)
    fly = torch.where(seen, fly_t(d_fly.clamp_min(min_distance)), torch.zeros_like(d_fly))
    return torch.cat([wall, fly, body_features(state)], dim=-1)
