"""The shared CNN head of the drone policies (thesis Table 4.3) and head + sequence model in one.

Per frame, with pixel values p in [0, 255] (channels last, as the recordings store them)::

    x  = (p / 255 - mean_c) / sqrt(var_c)            per channel c (Keras Rescaling + Normalization)
    h1 = relu(conv_5x5/2(x),  24)                     valid padding throughout
    h2 = relu(conv_5x5/2(h1), 36)
    h3 = relu(conv_5x5/2(h2), 48)
    h4 = relu(conv_3x3/1(h3), 64)
    h5 = relu(conv_3x3/2(h4), 16)                     144x256 -> 6x13x16 = 1248 values
    z  = dropout_0.1(W flatten(h5) + b)               128 features, linear

At 144x256 the five convolutions have 103,652 parameters (Table 4.2's "103.7k") and the head
263,524 with the dense layer. At another resolution only the flatten size changes. ``mean`` and
``var`` are buffers, so they travel with the checkpoint; their defaults are the statistics the
thesis code hard-coded for its recordings, and :meth:`CNNHead.set_normalisation` replaces them
with the training data's.

:class:`ConvSequenceModel` runs the head on every frame and feeds the features to any sequence
model of the zoo: ``y, state = model(frames [B, T, H, W, C], state, timespans)`` and
``model.step(frame [B, H, W, C], state, timespan)``, the same contract as the zoo's models with
images for inputs. Its checkpoint kind is ``conv_sequence_model`` (see ``nn/checkpoint.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from flymimic.nn.base import SequenceModel, State, build

# (filters, kernel, stride) of the five convolutions, Table 4.3
CONV_LAYERS: tuple[tuple[int, int, int], ...] = (
    (24, 5, 2),
    (36, 5, 2),
    (48, 5, 2),
    (64, 3, 1),
    (16, 3, 2),
)
# per-channel statistics of the thesis's recordings (its Keras Normalization layer)
THESIS_MEAN = (0.41718618, 0.48529191, 0.38133072)
THESIS_VAR = (0.057, 0.05, 0.061)


@dataclass
class CNNHeadConfig:
    height: int = 144  # thesis frames are 144x256 RGB (Table 4.3)
    width: int = 256
    channels: int = 3
    features: int = 128  # Table 4.3: flatten -> dense 128, linear
    dropout: float = 0.1  # after the dense layer, as in the thesis code


def conv_output_size(height: int, width: int) -> tuple[int, int]:
    """Spatial size after the five valid convolutions."""
    for _, k, s in CONV_LAYERS:
        height, width = (height - k) // s + 1, (width - k) // s + 1
    return height, width


class CNNHead(nn.Module):
    """Frames [N, H, W, C] with values in [0, 255] -> features [N, features]."""

    def __init__(self, config: CNNHeadConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or CNNHeadConfig()
        h, w = conv_output_size(config.height, config.width)
        if h < 1 or w < 1:
            raise ValueError(
                f"CNN head: a {config.height}x{config.width} frame is too small for the five "
                "convolutions of Table 4.3 (at least 61x61 is needed)"
            )
        convs, c_in = [], config.channels
        for filters, k, s in CONV_LAYERS:
            convs.append(nn.Conv2d(c_in, filters, k, stride=s))
            c_in = filters
        self.convs = nn.ModuleList(convs)
        self.flat_size = c_in * h * w
        self.dense = nn.Linear(self.flat_size, config.features)
        self.dropout = nn.Dropout(config.dropout)
        c = config.channels
        mean = THESIS_MEAN if c == 3 else (0.5,) * c
        var = THESIS_VAR if c == 3 else (1.0 / 12,) * c
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32))
        self.register_buffer("var", torch.tensor(var, dtype=torch.float32))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """He (Kaiming) normal weights for the ReLU convolutions, Glorot uniform for the linear
        dense layer, zero biases. PyTorch's default (uniform, gain 1/sqrt(3) of He's) shrinks
        the signal at each of the five layers: at 72x128 the 128 features then vary across
        frames by ~0.003 (He: ~0.5), the core sees a constant, and a fresh head sat at the
        predict-the-mean loss for hundreds of steps before it moved. (The thesis's Keras layers
        used Glorot uniform, ~10x below He here.)"""
        for conv in self.convs:
            nn.init.kaiming_normal_(conv.weight, nonlinearity="relu")
            nn.init.zeros_(conv.bias)
        nn.init.xavier_uniform_(self.dense.weight)
        nn.init.zeros_(self.dense.bias)

    @property
    def output_size(self) -> int:
        return self.config.features

    def set_normalisation(self, mean: Any, var: Any) -> None:
        """Per-channel mean and variance of the training frames scaled to [0, 1]: [C] each."""
        c = self.config.channels
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        var = torch.as_tensor(var, dtype=torch.float32).reshape(-1)
        if mean.numel() != c or var.numel() != c:
            raise ValueError(
                f"CNN head: expected {c} means and variances, got {mean.numel()} and {var.numel()}"
            )
        self.mean.copy_(mean)
        self.var.copy_(var)

    def normalise(self, frames: torch.Tensor) -> torch.Tensor:
        """[N, H, W, C] pixels in [0, 255] -> [N, C, H, W] normalised, in the head's dtype."""
        cfg = self.config
        if frames.dim() != 4 or tuple(frames.shape[1:]) != (cfg.height, cfg.width, cfg.channels):
            raise ValueError(
                f"CNN head: expected frames [N, {cfg.height}, {cfg.width}, {cfg.channels}] "
                f"(pixels 0-255, channels last), got {tuple(frames.shape)}"
            )
        x = frames.to(self.mean.dtype) / 255.0
        # Keras Normalization divides by sqrt(max(var, eps))
        x = (x - self.mean) / torch.sqrt(torch.clamp(self.var, min=1e-7))
        return x.permute(0, 3, 1, 2)

    def feature_maps(self, frames: torch.Tensor) -> list[torch.Tensor]:
        """The activations after each convolution: [N, filters_i, H_i, W_i] for i = 1..5."""
        x = self.normalise(frames)
        maps = []
        for conv in self.convs:
            x = torch.relu(conv(x))
            maps.append(x)
        return maps

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """frames: [N, H, W, C] pixels in [0, 255] -> [N, features]."""
        x = self.feature_maps(frames)[-1]
        return self.dropout(self.dense(x.flatten(1)))


class ConvSequenceModel(nn.Module):
    """The CNN head on every frame, then a sequence model of the zoo on the features.

    forward: frames [B, T, H, W, C] -> y [B, T, output_size]; step: frame [B, H, W, C] -> y_t [B,
    output_size]. States, timespans and ``initial_state`` are the core's.
    """

    def __init__(self, head: CNNHead, core: SequenceModel) -> None:
        super().__init__()
        if core.input_size != head.output_size:
            raise ValueError(
                f"{core.name}: input_size {core.input_size} does not match the CNN head's "
                f"{head.output_size} features"
            )
        self.head = head
        self.core = core
        self.head_frozen = False

    def freeze_head(self) -> None:
        """Train the core alone: the head's weights stop learning, and it runs in eval mode
        (no dropout) without building a graph, a third of its training cost."""
        self.head_frozen = True
        self.head.requires_grad_(False)
        self.head.eval()

    def train(self, mode: bool = True) -> ConvSequenceModel:
        super().train(mode)
        if self.head_frozen:
            self.head.eval()
        return self

    @classmethod
    def build(
        cls,
        core: str,
        output_size: int = 4,
        head: CNNHeadConfig | dict[str, Any] | None = None,
        **hparams: Any,
    ) -> ConvSequenceModel:
        """``ConvSequenceModel.build("ncp", 4, head={"height": 72, "width": 128}, **hparams)``
        (``hparams``: the core's)."""
        head_cfg = head if isinstance(head, CNNHeadConfig) else _head_config(head or {})
        h = CNNHead(head_cfg)
        return cls(h, build(core, h.output_size, output_size, **hparams))

    # the names a checkpoint and a trainer look for
    @property
    def name(self) -> str:
        return self.core.name

    @property
    def output_size(self) -> int:
        return self.core.output_size

    @property
    def continuous_time(self) -> bool:
        return self.core.continuous_time

    def hparams(self) -> dict[str, Any]:
        return self.core.hparams()

    def head_config(self) -> dict[str, Any]:
        return dataclasses.asdict(self.head.config)

    def initial_state(self, batch_size: int, device: Any = None, dtype: Any = None) -> State:
        return self.core.initial_state(batch_size, device=device, dtype=dtype)

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """frames [B, T, H, W, C] -> features [B, T, features]."""
        if frames.dim() != 5:
            raise ValueError(f"expected frames [B, T, H, W, C], got {tuple(frames.shape)}")
        b, t = frames.shape[:2]
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.head_frozen):
            return self.head(frames.reshape(b * t, *frames.shape[2:])).reshape(b, t, -1)

    def apply_weight_constraints(self) -> None:
        """The core's constraints (LTC/NCP conductances >= 0 without the softplus), if any."""
        self.core.apply_weight_constraints()

    def adapt(self, windows: Any) -> None:
        """Normalise pixels with the statistics of ``windows`` (see :func:`pixel_statistics`)."""
        self.head.set_normalisation(*pixel_statistics(windows))

    def load_head_from(self, donor: torch.nn.Module, where: str) -> None:
        """Copy ``donor``'s CNN head weights into this one's; ``where`` names the donor in the
        error raised when it has no head of this config."""
        if not isinstance(donor, ConvSequenceModel) or donor.head.config != self.head.config:
            raise ValueError(f"{where} has no CNN head of this config ({self.head.config})")
        self.head.load_state_dict(donor.head.state_dict())

    def forward(
        self,
        frames: torch.Tensor,
        state: State | None = None,
        timespans: torch.Tensor | float | None = None,
    ) -> tuple[torch.Tensor, State]:
        return self.core(self.encode(frames), state, timespans)

    def step(
        self,
        frame: torch.Tensor,
        state: State | None = None,
        timespan: torch.Tensor | float | None = None,
    ) -> tuple[torch.Tensor, State]:
        if frame.dim() != 4:
            raise ValueError(
                f"expected one frame per flight [B, H, W, C], got {tuple(frame.shape)}"
            )
        return self.core.step(self.head(frame), state, timespan)


def _head_config(values: dict[str, Any]) -> CNNHeadConfig:
    fields = {f.name for f in dataclasses.fields(CNNHeadConfig)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise TypeError(
            f"CNN head: unknown field(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}"
        )
    return CNNHeadConfig(**values)


def pixel_statistics(
    windows: Sequence[dict[str, torch.Tensor]], count: int = 32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean and variance of pixels scaled to [0, 1] over ``count`` windows spread
    evenly through ``windows`` (each ``{"inputs": [T, H, W, C], "mask": [T]}``; padding left
    out): what a fresh CNN head normalises with (Table 4.3; the thesis's Keras Normalization
    layer was adapted to its recordings the same way)."""
    picks = np.unique(
        np.linspace(0, len(windows) - 1, min(count, len(windows))).round().astype(int)
    )
    total = square = 0.0
    frames = 0
    for i in picks:
        w = windows[int(i)]
        x = w["inputs"][w["mask"] > 0].to(torch.float64) / 255.0  # [frames, H, W, C]
        x = x.reshape(-1, x.shape[-1])
        total = total + x.sum(0)
        square = square + x.square().sum(0)
        frames += x.shape[0]
    if frames == 0:
        raise ValueError("pixel_statistics: the training windows hold no frames")
    mean = total / frames
    return mean.float(), (square / frames - mean.square()).clamp_min(0).float()
