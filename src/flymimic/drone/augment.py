"""Per-sequence photometric augmentation (thesis chapter 4, Data Augmentation).

"A random brightness shift with brightness offsets selected uniformly at random ranging from
0-0.4x of the max pixel brightness, a random contrast shift with a contrast factor between
0.6-1.4, and a random saturation multiplication between 0.6-1.4. Parameters ... were fixed
within a sequence but randomized between sequences ... Finally, each image had Gaussian random
noise with mean 0 and standard deviation 0.05 added."

On pixels x in [0, 1] (the thesis trained in TensorFlow; these are its ``tf.image`` ops):

    brightness   x <- clip(x + b)                            b ~ U(0, 0.4), per sequence
    contrast     x <- clip(m_c + k (x - m_c))                m_c: frame mean of channel c; k ~ U(0.6, 1.4)
    saturation   x <- V - s' (V - x),  V = max_c x           s ~ U(0.6, 1.4); s' = min(s, V / (V - min_c x))
    noise        x <- x + n,  n ~ N(0, 0.05^2)               fresh for every pixel of every frame

The saturation line is HSV saturation scaled by s with hue and value kept, written without the
colour-space round trip (each channel is V (1 - S g(hue)), linear in S), and s' clips S at 1
as ``tf.image.adjust_saturation`` does. Each step clips to [0, 1] so the next sees valid pixels
(HSV is undefined for negative ones). Noise is not clipped, so it stays zero-mean. Frames go in
and come out on the 0-255 scale the CNN head takes, as float32.

Seeded: the parameters of a sequence come from ``np.random.default_rng(seed)``, so a training
loop passing (run seed, epoch, window) gets different but reproducible draws.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass
class PhotometricConfig:
    brightness: tuple[float, float] = (0.0, 0.4)  # offset, fraction of full scale (thesis ch. 4)
    contrast: tuple[float, float] = (0.6, 1.4)  # factor (thesis ch. 4)
    saturation: tuple[float, float] = (0.6, 1.4)  # factor (thesis ch. 4)
    noise_std: float = 0.05  # per pixel and frame, fraction of full scale (thesis ch. 4)


@dataclass(frozen=True)
class SequenceParams:
    """The photometric parameters drawn for one sequence."""

    brightness: float
    contrast: float
    saturation: float

    @classmethod
    def draw(cls, rng: np.random.Generator, config: PhotometricConfig | None = None) -> SequenceParams:
        c = config or PhotometricConfig()
        return cls(float(rng.uniform(*c.brightness)), float(rng.uniform(*c.contrast)), float(rng.uniform(*c.saturation)))


def photometric(frames: torch.Tensor, brightness: Any, contrast: Any, saturation: Any) -> torch.Tensor:
    """The deterministic part: frames [..., T, H, W, 3] in [0, 1] -> same shape, clipped to [0, 1].

    brightness, contrast, saturation: numbers or tensors of the leading shape [...] (one value
    per sequence, broadcast over its T frames).
    """
    lead = frames.shape[:-4]

    def per_sequence(v: Any) -> torch.Tensor:
        v = torch.as_tensor(v, dtype=frames.dtype, device=frames.device)
        return v.reshape(*v.shape, 1, 1, 1, 1).expand(*lead, 1, 1, 1, 1) if v.dim() else v

    x = (frames + per_sequence(brightness)).clamp(0.0, 1.0)
    mean = x.mean(dim=(-3, -2), keepdim=True)  # per frame and channel, like tf.image.adjust_contrast
    x = (mean + per_sequence(contrast) * (x - mean)).clamp(0.0, 1.0)
    v = x.max(dim=-1, keepdim=True).values
    spread = v - x.min(dim=-1, keepdim=True).values
    # HSV saturation S = spread / V, scaled by s but not past 1 (the minimum channel reaches 0)
    limit = torch.where(spread > 0, v / spread.clamp_min(1e-12), torch.full_like(v, torch.inf))
    s = torch.minimum(per_sequence(saturation).expand_as(v), limit.clamp_min(0))
    x = torch.where(v > 0, v - s * (v - x), x)
    return x.clamp(0.0, 1.0)


def augment_sequence(
    frames: Any,
    seed: int | tuple[int, ...] | np.random.Generator,
    config: PhotometricConfig | None = None,
) -> tuple[torch.Tensor, SequenceParams]:
    """Augment one sequence: frames [T, H, W, 3] pixels 0-255 (uint8 or float) -> float32 [T, H,
    W, 3] on the 0-255 scale, and the parameters drawn for it."""
    config = config or PhotometricConfig()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    params = SequenceParams.draw(rng, config)
    x = torch.as_tensor(np.asarray(frames)).to(torch.float32) / 255.0
    x = photometric(x, params.brightness, params.contrast, params.saturation)
    if config.noise_std > 0:
        noise = rng.standard_normal(tuple(x.shape), dtype=np.float32) * np.float32(config.noise_std)
        x = x + torch.from_numpy(noise)
    return x * 255.0, params


def augment_batch(
    frames: torch.Tensor,
    seeds: list[int | tuple[int, ...]],
    config: PhotometricConfig | None = None,
) -> torch.Tensor:
    """A training batch [B, T, H, W, 3] pixels 0-255 -> float32, sequence b augmented with its
    own parameters drawn from ``seeds[b]`` (the same result as :func:`augment_sequence` on it)."""
    if frames.dim() != 5 or len(seeds) != frames.shape[0]:
        raise ValueError(f"augment_batch: expected frames [B, T, H, W, 3] and B seeds, got {tuple(frames.shape)} and {len(seeds)}")
    return torch.stack([augment_sequence(f, s, config)[0] for f, s in zip(frames, seeds, strict=True)])
