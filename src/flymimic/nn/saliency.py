"""VisualBackProp (Bojarski et al. 2018; thesis Algorithm 4): where a CNN head looks.

With h̄_i the channel average of the i-th convolution's activations (i = 1..N, N the deepest)
and U_i the transposed convolution with an all-ones kernel of layer i's size and stride::

    s := h̄_N
    for i = N - 1 .. 1:   s := h̄_i ⊙ U_{i+1}(s)        U_{i+1}(s) has the size of h̄_i
    s := U_1(s)                                          back to the input's size
    s := (s - min s) / (max s - min s)                   per image, in [0, 1] (thesis Fig. 5-2)

A transposed convolution of a valid (unpadded) convolution's output can come up short of the
layer's input by up to stride - 1 pixels; ``output_padding`` adds those rows and columns, so
every map lands exactly on the size of the one above.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F


def upsample_ones(s: torch.Tensor, kernel: int, stride: int, size: tuple[int, int]) -> torch.Tensor:
    """s: [N, h, w] -> [N, *size]: transposed convolution with a ones kernel (kernel, stride)."""
    pad = [size[d] - ((s.shape[1 + d] - 1) * stride + kernel) for d in range(2)]
    if min(pad) < 0 or max(pad) >= stride:
        raise ValueError(
            f"a {tuple(s.shape[1:])} map with kernel {kernel}, stride {stride} "
            f"cannot grow to {size}"
        )
    ones = torch.ones(1, 1, kernel, kernel, dtype=s.dtype, device=s.device)
    return F.conv_transpose2d(s.unsqueeze(1), ones, stride=stride, output_padding=tuple(pad))[:, 0]


def visual_backprop(
    maps: Sequence[torch.Tensor],
    layers: Sequence[tuple[int, int]],
    input_size: tuple[int, int],
    normalise: bool = True,
) -> torch.Tensor:
    """Saliency [N, H, W] from the activations ``maps`` ([N, C_i, H_i, W_i], first layer first)
    of convolutions with (kernel, stride) ``layers``, for inputs of ``input_size`` (H, W)."""
    if len(maps) != len(layers) or not maps:
        raise ValueError(f"visual_backprop: {len(maps)} feature maps but {len(layers)} layers")
    means = [m.mean(dim=1) for m in maps]
    s = means[-1]
    for i in range(len(maps) - 2, -1, -1):
        kernel, stride = layers[i + 1]
        s = means[i] * upsample_ones(s, kernel, stride, tuple(means[i].shape[1:]))
    s = upsample_ones(s, *layers[0], input_size)
    if normalise:
        lo = s.flatten(1).min(dim=1).values[:, None, None]
        hi = s.flatten(1).max(dim=1).values[:, None, None]
        s = (s - lo) / (hi - lo).clamp_min(1e-12)
    return s


@torch.no_grad()
def head_saliency(head: torch.nn.Module, frames: torch.Tensor) -> torch.Tensor:
    """VisualBackProp of a :class:`flymimic.nn.cnn_head.CNNHead` on frames [N, H, W, C] (pixels
    0-255): [N, H, W] in [0, 1]."""
    from flymimic.nn.cnn_head import CONV_LAYERS

    maps = head.feature_maps(frames)
    return visual_backprop(maps, [(k, s) for _, k, s in CONV_LAYERS], tuple(frames.shape[1:3]))
