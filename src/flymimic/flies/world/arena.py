"""The petri dish: a circular arena whose wall is a hard boundary.

The dish is centred at the origin, x to the right and y up (tracking images have y down;
loaders flip it). Distances are in pixels of the tracking video; ``ppm`` (pixels per mm) and
``fps`` are metadata that travel with the data but never enter the dynamics.

Confinement. A fly's centre must stay within the disc of radius ``R - margin``. A step from
``p`` to ``p + d`` that would leave it is stopped where the segment meets the circle:

    |p + s d| = r,  s* = (-p.d + sqrt((p.d)^2 - |d|^2 (|p|^2 - r^2))) / |d|^2,  s* in [0, 1]

(the larger root, which lies in [0, 1] when ``p`` is inside). A centre that already lies
outside (real tracks, a badly estimated radius) is pulled back radially.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Fly-vs-Fly dish diameter in video pixels as quoted in the paper (section 4): 130 units.
DEFAULT_RADIUS = 65.0


@dataclass(frozen=True)
class Arena:
    """A circular dish centred at the origin.

    radius: dish radius in pixels (the wall).
    margin: closest approach of a fly's centre to the wall, in pixels; it also keeps the
        wall distance seen from a fly's centre away from zero.
    ppm: pixels per millimetre of the recording, ``None`` when unknown (simulated data).
    fps: frames per second of the recording (the paper's data: 30).
    """

    radius: float = DEFAULT_RADIUS
    margin: float = 1.0
    ppm: float | None = None
    fps: float = 30.0

    def __post_init__(self) -> None:
        if not self.radius > 0:
            raise ValueError(f"Arena.radius must be > 0, got {self.radius}")
        if not 0 <= self.margin < self.radius:
            raise ValueError(f"Arena.margin must be in [0, radius), got {self.margin}")

    @classmethod
    def from_meta(cls, meta: dict) -> Arena:
        """The dish a dataset's ``meta`` records (its radius and margin; defaults if absent)."""
        return cls(
            radius=float(meta.get("arena_radius", DEFAULT_RADIUS)),
            margin=float(meta.get("arena_margin", 1.0)),
        )

    @property
    def free_radius(self) -> float:
        """Radius of the disc a fly's centre may occupy: ``radius - margin``."""
        return self.radius - self.margin

    def confine(
        self, x0: torch.Tensor, y0: torch.Tensor, x1: torch.Tensor, y1: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Stop the motion ``(x0, y0) -> (x1, y1)`` at the wall.

        All inputs: [...] (any shape, broadcast). Returns ``(x, y, clipped)`` where
        ``clipped`` is a bool tensor, True where the requested end point lay outside.
        """
        r = self.free_radius
        r2_end = x1 * x1 + y1 * y1
        clipped = r2_end > r * r
        dx, dy = x1 - x0, y1 - y0
        a = (dx * dx + dy * dy).clamp_min(1e-30)
        b = x0 * dx + y0 * dy
        c = x0 * x0 + y0 * y0 - r * r
        inside = c <= 0
        s = (-b + torch.sqrt((b * b - a * c).clamp_min(0.0))) / a
        s = s.clamp(0.0, 1.0)
        xs, ys = x0 + s * dx, y0 + s * dy
        # Start already outside: radial projection of the end point instead.
        scale = r / torch.sqrt(r2_end.clamp_min(1e-30))
        xs = torch.where(inside, xs, x1 * scale)
        ys = torch.where(inside, ys, y1 * scale)
        return torch.where(clipped, xs, x1), torch.where(clipped, ys, y1), clipped
