"""The linear map from a recurrent model's hidden units to its outputs."""

from __future__ import annotations

from torch import nn


def make_readout(units: int, output_size: int) -> nn.Module:
    """Linear(units, output_size), or the identity when the hidden state already is the output."""
    return nn.Identity() if units == output_size else nn.Linear(units, output_size)
