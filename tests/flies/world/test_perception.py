from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.perception import (
    N_SLICES,
    SLICE_WIDTH,
    fly_distances,
    perceive,
    wall_distances,
)
from tests.flies.fly_states import make_state, random_state

R = 65.0


def _bisect_wall(px: float, py: float, theta: float, radius: float) -> float:
    """Distance along a ray to the circle by bisection (independent of the closed form)."""
    lo, hi = 0.0, 4 * radius
    for _ in range(200):
        mid = (lo + hi) / 2
        if math.hypot(px + mid * math.cos(theta), py + mid * math.sin(theta)) < radius:
            lo = mid
        else:
            hi = mid
    return lo


def test_wall_vision_centre_is_inverse_radius():
    for ori in (0.0, 1.0, -2.5):
        x = perceive(make_state([dict(ori=ori)]), Arena(radius=R))
        assert torch.allclose(x[0, 0, :72], torch.full((72,), 1 / R, dtype=torch.float64))


def test_wall_vision_near_wall_facing_it():
    # Fly 5 px from the wall at (60, 0) facing +x: slices 35/36 are ±2.5° off the heading.
    x = perceive(make_state([dict(x=60.0, ori=0.0)]), Arena(radius=R))[0, 0]
    for k in range(N_SLICES):
        theta = math.pi - (k + 0.5) * SLICE_WIDTH
        assert x[k].item() == pytest.approx(1 / _bisect_wall(60.0, 0.0, theta, R), rel=1e-9)
    assert x[35].item() == pytest.approx(x[36].item())  # symmetric about the heading
    assert 1 / x[35].item() == pytest.approx(5.0, abs=0.02)  # ≈ the 5 px gap
    assert x[0].item() == pytest.approx(x[71].item())
    assert 1 / x[0].item() == pytest.approx(125.0, abs=0.2)  # far wall behind
    assert x[35] == x[:72].max()


def test_wall_vision_random_positions_match_bisection():
    g = torch.Generator().manual_seed(3)
    s = random_state(g, 4, 3)
    d = wall_distances(s, Arena(radius=R))
    for b in range(4):
        for f in range(3):
            for k in (0, 17, 35, 36, 54, 71):
                theta = s.ori[b, f].item() + math.pi - (k + 0.5) * SLICE_WIDTH
                ref = _bisect_wall(s.x[b, f].item(), s.y[b, f].item(), theta, R)
                assert d[b, f, k].item() == pytest.approx(ref, abs=1e-9)


def _fly_at(angle: float, dist: float, **kw: float) -> dict[str, float]:
    return dict(x=dist * math.cos(angle), y=dist * math.sin(angle), **kw)


def test_fly_vision_slice_convention_ahead_left_right_behind():
    arena = Arena(radius=R)
    cases = {0.0: (35, 36), math.pi / 2: (17, 18), -math.pi / 2: (53, 54), math.pi: (71, 0)}
    for angle, (k1, k2) in cases.items():
        # a small round fly far away subtends < 5°: it lies on a boundary, so two slices.
        other = _fly_at(angle, 40.0, major=2.0, minor=2.0)
        x = perceive(make_state([dict(ori=0.0), other]), arena)[0, 0, 72:144]
        assert set(torch.nonzero(x).flatten().tolist()) == {k1, k2}, angle
        assert x[k1].item() == pytest.approx(x[k2].item(), rel=1e-9)


def test_fly_vision_wraps_around_behind():
    arena = Arena(radius=R)
    eps = math.radians(2.0)
    # Slice 0 is just counter-clockwise of straight behind, slice 71 just clockwise of it.
    left_behind = perceive(
        make_state([{}, _fly_at(math.pi - eps, 40.0, major=1.0, minor=1.0)]), arena
    )
    right_behind = perceive(
        make_state([{}, _fly_at(math.pi + eps, 40.0, major=1.0, minor=1.0)]), arena
    )
    assert torch.nonzero(left_behind[0, 0, 72:144]).flatten().tolist() == [0]
    assert torch.nonzero(right_behind[0, 0, 72:144]).flatten().tolist() == [71]
    # A large fly behind covers slices on both sides of the wrap, contiguously.
    big = perceive(make_state([{}, _fly_at(math.pi, 12.0, ori=math.pi / 2, major=12.0)]), arena)
    seen = set(torch.nonzero(big[0, 0, 72:144]).flatten().tolist())
    assert {0, 1, 70, 71} <= seen and 35 not in seen


def test_fly_vision_distance_to_body_not_centre():
    # Other fly 20 px ahead, body across the line of sight: near edge at 20 - minor/2.
    s = make_state([dict(ori=0.0), dict(x=20.0, ori=math.pi / 2, major=10.0, minor=4.0)])
    x = perceive(s, Arena(radius=R))[0, 0]
    assert 1 / x[72 + 35].item() == pytest.approx(
        # ray at 2.5° off the x axis against the ellipse (x-20)^2/4 + y^2/25 = 1
        _ray_ellipse(0, 0, math.radians(2.5), 20, 0, math.pi / 2, 5, 2),
        rel=1e-9,
    )
    assert 1 / x[72 + 35].item() == pytest.approx(18.0, abs=0.05)


def test_fly_vision_angular_extent_of_circle():
    # A round fly of radius r at distance D subtends ±asin(r/D) about its centre direction.
    r, D, angle = 3.0, 25.0, math.radians(31.0)
    s = make_state([dict(ori=0.0), _fly_at(angle, D, major=2 * r, minor=2 * r)])
    seen = set(torch.nonzero(perceive(s, Arena(radius=R))[0, 0, 72:144]).flatten().tolist())
    half = math.asin(r / D)
    lo, hi = angle - half, angle + half  # egocentric, counter-clockwise
    expected = set()
    for k in range(N_SLICES):
        top = math.pi - k * SLICE_WIDTH
        bottom = top - SLICE_WIDTH
        if bottom < hi and top > lo:
            expected.add(k)
    assert seen == expected and len(expected) >= 3


def test_nearer_fly_occludes_farther():
    arena = Arena(radius=R)
    near = dict(x=15.0, ori=math.pi / 2, major=10.0, minor=4.0)
    far = dict(x=35.0, ori=math.pi / 2, major=8.0, minor=3.0)
    both = perceive(make_state([{}, near, far]), arena)[0, 0, 72:144]
    only_near = perceive(make_state([{}, near]), arena)[0, 0, 72:144]
    only_far = perceive(make_state([{}, far]), arena)[0, 0, 72:144]
    assert torch.allclose(both, only_near)
    assert (only_far > 0).sum() > 0 and not torch.allclose(both, only_far)
    # the far fly shows where it pokes out from behind a small near fly
    small_near = dict(x=15.0, ori=0.0, major=2.0, minor=1.0)
    mix = perceive(make_state([{}, small_near, far]), arena)[0, 0, 72:144]
    assert ((mix > 0) & torch.isclose(mix, only_far)).any()
    assert (mix >= only_far).all()


def _ray_ellipse(px, py, theta, cx, cy, ori, a, b) -> float:
    ux, uy = math.cos(theta), math.sin(theta)
    c, s = math.cos(ori), math.sin(ori)
    pu, pv = ((px - cx) * c + (py - cy) * s) / a, (-(px - cx) * s + (py - cy) * c) / b
    Uu, Uv = (ux * c + uy * s) / a, (-ux * s + uy * c) / b
    A, Bh, C = Uu * Uu + Uv * Uv, pu * Uu + pv * Uv, pu * pu + pv * pv - 1
    disc = Bh * Bh - A * C
    if disc < 0:
        return math.inf
    t = (-Bh - math.sqrt(disc)) / A if C > 0 else (-Bh + math.sqrt(disc)) / A
    return t if t >= 0 else math.inf


@pytest.mark.slow
def test_fly_vision_matches_dense_ray_casting():
    # Independent check: cast 99 rays per slice against every ellipse.
    g = torch.Generator().manual_seed(11)
    s = random_state(g, 2, 3, radius=40.0)
    d = fly_distances(s)
    for b in range(2):
        for i in range(3):
            for k in range(N_SLICES):
                top = s.ori[b, i].item() + math.pi - k * SLICE_WIDTH
                rays = np.linspace(top - SLICE_WIDTH, top, 101)[1:-1]
                hits = [
                    min(
                        _ray_ellipse(
                            s.x[b, i].item(),
                            s.y[b, i].item(),
                            th,
                            s.x[b, j].item(),
                            s.y[b, j].item(),
                            s.ori[b, j].item(),
                            s.major[b, j].item() / 2,
                            s.minor[b, j].item() / 2,
                        )
                        for j in range(3)
                        if j != i
                    )
                    for th in rays
                ]
                dk = d[b, i, k].item()
                finite = [h for h in hits if math.isfinite(h)]
                if finite:
                    assert math.isfinite(dk)
                    # the measured ray lies in the slice, so it is no nearer than the nearest
                    # sampled hit; a grazing ray at the cone's edge may lie a little beyond
                    # the farthest sampled hit (the hit point moves like sqrt near tangency)
                    assert min(finite) - 1e-6 <= dk <= max(finite) + 1.0
                    centre = hits[len(rays) // 2]
                    if math.isfinite(centre) and len(finite) == len(hits):
                        assert dk == pytest.approx(centre, rel=1e-3, abs=1e-3)
                else:
                    # the sampled rays can miss only a sliver at the sector edge
                    assert not math.isfinite(dk) or dk > 0


def test_no_other_fly_is_zero_and_transforms_are_selectable():
    s = make_state([dict(x=10.0)])
    x = perceive(s, Arena(radius=R))
    assert (x[0, 0, 72:144] == 0).all()
    s2 = make_state([{}, dict(x=20.0)])
    e = perceive(s2, Arena(radius=R), vision="eyjolfsdottir")
    inv = perceive(s2, Arena(radius=R))
    d = 1 / inv[0, 0, 72 + 35]
    assert e[0, 0, 72 + 35].item() == pytest.approx(1 - min(1, 0.05 * max(0, d - 1) ** 0.6))
    assert e[0, 0, 0].item() == pytest.approx(math.exp(-(1 / inv[0, 0, 0].item()) / 10.0))
    assert (e[0, 0, 72:144][inv[0, 0, 72:144] == 0] == 0).all()
    with pytest.raises(ValueError, match="unknown vision transform"):
        perceive(s2, Arena(radius=R), vision="nope")


def test_body_values_are_absolute_and_float32_works():
    s = make_state(
        [dict(ori=1.0, wing_l_len=5.0, wing_l_ang=-0.7, major=9.0, minor=3.5)], dtype=torch.float32
    )
    x = perceive(s, Arena(radius=R))
    assert x.dtype == torch.float32 and x.shape == (1, 1, 151)
    assert x[0, 0, 144:].tolist() == pytest.approx([1.0, 5.0, -0.7, 6.0, 0.2, 9.0, 3.5], rel=1e-6)
