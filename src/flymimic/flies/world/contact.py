r"""Flies do not pass through one another: the contact rule of the world step.

Each fly's body counts as a disc whose diameter is its minor axis (the body's width), so flies
``i`` and ``j`` touch when their centres are closer than ``r_ij = (minor_i + minor_j) / 2``.
Flies may come that close side by side or head to tail, as real ones do, but not cross.

A step moves every centre from ``p`` to ``p + d`` (after the wall, :meth:`Arena.confine`). A pair
that would come closer than ``r`` during the step (at its end, or passing through each other)
has both its steps shortened to the moment of contact ``s* in [0, 1)``, the first root of

    |Δp + s Δd|² = r²,   a s² + 2 b s + c = 0,   a = |Δd|², b = Δp·Δd, c = |Δp|² - r²,
    s* = (-b - sqrt(b² - a c)) / a

(``Δp = p_i - p_j``, ``Δd = d_i - d_j``). A pair that already overlaps (real tracks, a seed taken
from them) may move apart but not closer: a step that shrinks its distance is cancelled
(``s = 0``). A fly in several contacts takes the smallest of its pairs' ``s``; with more than two
flies a shortened step can, rarely, meet a third fly, and the rule is applied again, up to F
passes. Only the centres' motion is shortened: heading, wings and body axes change as asked.

Shortened steps are reported like the wall's, so the executed action
(:func:`~flymimic.flies.world.codec.encode_actions` of the resulting state) differs from the
asked one exactly there, and the codec stays the exact inverse of the world step.
"""

from __future__ import annotations

import torch


def stop_at_contact(
    x0: torch.Tensor,
    y0: torch.Tensor,
    x1: torch.Tensor,
    y1: torch.Tensor,
    minor: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Centres ``(x, y)`` [B, F] after the steps ``(x0, y0) -> (x1, y1)`` shortened at contact,
    and ``stopped`` (bool [B, F], True where a fly's step was shortened). ``minor``: each fly's
    minor axis [B, F], the diameter of its disc."""
    F = x0.shape[-1]
    dx, dy = x1 - x0, y1 - y0
    s = torch.ones_like(x0)
    for _ in range(max(F - 1, 1)):
        s_next = s.clone()
        for i in range(F):
            for j in range(i + 1, F):
                pair = _pair_fraction(x0, y0, dx * s, dy * s, minor, i, j)
                s_next[..., i] = torch.minimum(s_next[..., i], s[..., i] * pair)
                s_next[..., j] = torch.minimum(s_next[..., j], s[..., j] * pair)
        if torch.equal(s_next, s):
            break
        s = s_next
    stopped = s < 1
    # a step not shortened is kept bit for bit (x0 + 1 * dx can differ from x1 in the last bit)
    return torch.where(stopped, x0 + s * dx, x1), torch.where(stopped, y0 + s * dy, y1), stopped


def _pair_fraction(
    x0: torch.Tensor,
    y0: torch.Tensor,
    dx: torch.Tensor,
    dy: torch.Tensor,
    minor: torch.Tensor,
    i: int,
    j: int,
) -> torch.Tensor:
    """The share ``s in [0, 1]`` of the steps of flies ``i`` and ``j`` [B] that they may take
    before touching (1 where they never touch)."""
    px, py = x0[..., i] - x0[..., j], y0[..., i] - y0[..., j]
    vx, vy = dx[..., i] - dx[..., j], dy[..., i] - dy[..., j]
    r = (minor[..., i] + minor[..., j]) / 2
    a = vx * vx + vy * vy
    b = px * vx + py * vy
    c = px * px + py * py - r * r
    disc = b * b - a * c
    root = (-b - torch.sqrt(disc.clamp_min(0.0))) / a.clamp_min(1e-30)
    meets = (disc > 0) & (b < 0) & (root < 1)  # apart, closing, touching within this step
    ones = torch.ones_like(root)
    apart = torch.where(meets, root.clamp(0.0, 1.0), ones)
    return torch.where(c >= 0, apart, torch.where(b < 0, 0.0 * ones, ones))
