"""Frames at the resolution a policy sees: one resize for training and flight alike.

The world renders at the camera's resolution (256x144 in the thesis); a policy trained at a
lower one (the quick profile) sees every frame resized by :func:`resize_frames`, both when the
training task reads a recording and when :class:`flymimic.drone.policies.learned.LearnedPolicy`
flies, so the two never see different pixels:

    x' = bilinear_antialiased(x, (height, width))       x: [N, H, W, C] -> [N, height, width, C]
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def resize_frames(frames: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """[N, H, W, C] pixels -> [N, height, width, C] float (area-averaging / antialiased bilinear);
    frames already at that size are returned as they are."""
    if tuple(frames.shape[1:3]) == (height, width):
        return frames
    x = frames.permute(0, 3, 1, 2).to(torch.float32)
    x = F.interpolate(x, size=(height, width), mode="bilinear", antialias=True, align_corners=False)
    return x.permute(0, 2, 3, 1)
