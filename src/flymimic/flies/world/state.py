"""The full state of every fly in a batch of independent arenas (the world ζ keeps it).

Per fly, nine numbers, each a tensor [B, F] (B arenas, F flies per arena):

    x, y          centre in pixels, dish centred at the origin, y up
    ori           heading in radians, counter-clockwise from +x, kept in [-pi, pi)
    wing_l_len    left wing length (pixels)
    wing_l_ang    left wing angle (radians) from the tail axis, counter-clockwise positive,
                  so an extended left wing is negative and an extended right wing positive
                  (FlyTracker's own convention; JAABA's wing_anglel is its negative)
    wing_r_len, wing_r_ang   the same for the right wing
    major, minor  full body axis lengths (pixels) of the body ellipse
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch

STATE_FIELDS: tuple[str, ...] = (
    "x",
    "y",
    "ori",
    "wing_l_len",
    "wing_l_ang",
    "wing_r_len",
    "wing_r_ang",
    "major",
    "minor",
)


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap radians into [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


@dataclass
class FlyState:
    """State of B arenas x F flies; every field is a tensor [B, F] of one float dtype."""

    x: torch.Tensor
    y: torch.Tensor
    ori: torch.Tensor
    wing_l_len: torch.Tensor
    wing_l_ang: torch.Tensor
    wing_r_len: torch.Tensor
    wing_r_ang: torch.Tensor
    major: torch.Tensor
    minor: torch.Tensor

    def __post_init__(self) -> None:
        shape = None
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, torch.Tensor):
                v = torch.as_tensor(v, dtype=torch.float64)
                setattr(self, f.name, v)
            if v.dim() != 2:
                raise ValueError(f"FlyState.{f.name} must be [B, F], got shape {tuple(v.shape)}")
            if shape is None:
                shape = v.shape
            elif v.shape != shape:
                raise ValueError(
                    f"FlyState.{f.name} has shape {tuple(v.shape)}, expected {tuple(shape)}"
                )

    @property
    def shape(self) -> torch.Size:
        """(B, F)."""
        return self.x.shape

    @property
    def dtype(self) -> torch.dtype:
        return self.x.dtype

    def stack(self) -> torch.Tensor:
        """All fields as one tensor [B, F, 9] in ``STATE_FIELDS`` order."""
        return torch.stack([getattr(self, n) for n in STATE_FIELDS], dim=-1)

    @classmethod
    def from_stacked(cls, s: torch.Tensor) -> FlyState:
        """Inverse of :meth:`stack`; ``s``: [B, F, 9]."""
        if s.shape[-1] != len(STATE_FIELDS) or s.dim() != 3:
            raise ValueError(f"stacked state must be [B, F, 9], got {tuple(s.shape)}")
        return cls(**{n: s[..., i] for i, n in enumerate(STATE_FIELDS)})

    def replace(self, **changes: torch.Tensor) -> FlyState:
        """A copy with some fields replaced."""
        values = {n: getattr(self, n) for n in STATE_FIELDS}
        values.update(changes)
        return FlyState(**values)

    def to(self, dtype: torch.dtype) -> FlyState:
        return FlyState(**{n: getattr(self, n).to(dtype) for n in STATE_FIELDS})
