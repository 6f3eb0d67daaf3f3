"""The linear map from a recurrent model's hidden units to its outputs."""

from __future__ import annotations

import torch
from torch import nn


def make_readout(units: int, output_size: int) -> nn.Module:
    """Linear(units, output_size), or the identity when the hidden state already is the output."""
    return nn.Identity() if units == output_size else nn.Linear(units, output_size)


class ElementwiseAffine(nn.Module):
    """``y * weight + bias``, one scale and shift per output (``weight`` starts at ``scale``,
    ``bias`` at 0; identity for scale 1): the readout of a model whose outputs are its motor
    neurons' own bounded states."""

    def __init__(self, size: int, bias: bool = True, scale: float = 1.0) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.full((size,), float(scale)))
        self.bias = nn.Parameter(torch.zeros(size)) if bias else None

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        y = y * self.weight
        return y if self.bias is None else y + self.bias


def check_output_scale(name: str, output_mapping: str, output_scale: float) -> None:
    """An output scale needs an output map to hold it, and must be a positive number."""
    if not output_scale > 0:
        raise ValueError(f"{name}: output_scale must be > 0, got {output_scale}")
    if output_mapping == "none" and output_scale != 1.0:
        raise ValueError(
            f"{name}: output_scale {output_scale} needs output_mapping 'affine' or 'linear' "
            "(with 'none' the outputs are the motor states themselves)"
        )
