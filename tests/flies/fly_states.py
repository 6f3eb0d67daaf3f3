"""Fly states for tests: hand-placed flies and random ones inside the dish."""

from __future__ import annotations

import math

import torch

from flymimic.flies.world.state import FlyState


def make_state(rows: list[dict[str, float]], dtype: torch.dtype = torch.float64) -> FlyState:
    """One arena [1, F] from per-fly dicts (missing fields: folded wings, 10 x 4 body)."""
    defaults = dict(
        x=0.0,
        y=0.0,
        ori=0.0,
        wing_l_len=6.0,
        wing_l_ang=-0.2,
        wing_r_len=6.0,
        wing_r_ang=0.2,
        major=10.0,
        minor=4.0,
    )
    fields = {}
    for name in defaults:
        fields[name] = torch.tensor([[r.get(name, defaults[name]) for r in rows]], dtype=dtype)
    return FlyState(**fields)


def random_state(g: torch.Generator, B: int, F: int, radius: float = 60.0) -> FlyState:
    r = radius * torch.sqrt(torch.rand(B, F, generator=g, dtype=torch.float64))
    p = 2 * math.pi * torch.rand(B, F, generator=g, dtype=torch.float64)
    u = lambda lo, hi: lo + (hi - lo) * torch.rand(B, F, generator=g, dtype=torch.float64)  # noqa: E731
    return FlyState(
        x=r * torch.cos(p),
        y=r * torch.sin(p),
        ori=u(-math.pi, math.pi),
        wing_l_len=u(4, 8),
        wing_l_ang=u(-1.5, 0),
        wing_r_len=u(4, 8),
        wing_r_ang=u(0, 1.5),
        major=u(6, 12),
        minor=u(2, 5),
    )
