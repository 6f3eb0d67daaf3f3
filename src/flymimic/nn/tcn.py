"""Temporal convolutional network (Bai et al. 2018, the keras-tcn layout the thesis used).

Residual blocks, one per dilation d in ``dilations``, each

    y = relu(x' + dropout(relu(conv_d(dropout(relu(conv_d(x)))))))

with causal convolutions of ``kernel_size`` (left padding (k - 1) d, so y_t sees x_{<=t}) and
x' = x or a 1x1 convolution where the channel count changes; a linear readout per step.

Closed loop: the state is, per convolution, a ring buffer of its last (k - 1) d inputs, so
``step`` costs O(1) per frame, and a forward that starts from a state continues exactly where
the previous one stopped (``initial_state`` is all zeros, which is the zero padding).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from flymimic.nn.base import SequenceModel, State, register


@dataclass
class TCNConfig:
    filters: int = 236  # Table 4.1 (h), number of filters
    kernel_size: int = 2  # Table 4.1 (h) ("kernel dilations" and "kernel size" are swapped there)
    dilations: list[int] = field(default_factory=lambda: [1, 2, 4, 8, 16])  # Table 4.1 (h)
    dropout: float = 0.15  # Table 4.1 (h)


class _CausalConv(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel_size: int, dilation: int):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel_size, dilation=dilation)
        self.history = (kernel_size - 1) * dilation

    def step(self, x: torch.Tensor, buffer: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One frame x: [B, C] -> y [B, C_out]: the k taps (k - 1) d apart as one matmul."""
        kernel, dilation = self.conv.kernel_size[0], self.conv.dilation[0]
        taps = [buffer[:, :, self.history - (kernel - 1 - j) * dilation] for j in range(kernel - 1)]
        taps = torch.stack([*taps, x], dim=2)  # [B, C, k], matching the weight's layout
        w = self.conv.weight.reshape(self.conv.out_channels, -1)
        y = torch.addmm(self.conv.bias, taps.reshape(x.shape[0], -1), w.t())
        if self.history:
            buffer = torch.cat([buffer[:, :, 1:], x.unsqueeze(2)], dim=2)
        return y, buffer

    def forward(self, x: torch.Tensor, buffer: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: [B, C, T]; buffer: [B, C, history] (the inputs before x) -> y [B, C_out, T] and
        the new buffer."""
        full = torch.cat([buffer, x], dim=2)
        new_buffer = full[:, :, full.shape[2] - self.history :] if self.history else buffer
        return self.conv(full), new_buffer


@register("tcn")
class TCN(SequenceModel):
    Config = TCNConfig

    def __init__(self, input_size: int, output_size: int, config: TCNConfig):
        super().__init__(input_size, output_size, config)
        c = config
        if c.kernel_size < 1 or not c.dilations or min(c.dilations) < 1:
            raise ValueError(
                f"tcn: need kernel_size >= 1 and dilations >= 1, got {c.kernel_size}, {c.dilations}"
            )
        self.convs = nn.ModuleList()
        self.shortcuts = nn.ModuleList()
        channels = input_size
        for d in c.dilations:
            self.convs.append(_CausalConv(channels, c.filters, c.kernel_size, d))
            self.convs.append(_CausalConv(c.filters, c.filters, c.kernel_size, d))
            self.shortcuts.append(
                nn.Conv1d(channels, c.filters, 1) if channels != c.filters else nn.Identity()
            )
            channels = c.filters
        self.dropout = nn.Dropout(c.dropout)
        self.readout = nn.Linear(c.filters, output_size)

    def initial_state(self, batch_size, device=None, dtype=None) -> State:
        return tuple(
            self.zeros(batch_size, conv.conv.in_channels, conv.history, device=device, dtype=dtype)
            for conv in self.convs
        )

    def _forward(self, x, state, timespans):
        if not isinstance(state, tuple) or len(state) != len(self.convs):
            raise ValueError(f"tcn: the state is a tuple of {len(self.convs)} ring buffers")
        h = x.transpose(1, 2)  # [B, C, T]
        buffers = []
        for b, shortcut in enumerate(self.shortcuts):
            y, buf1 = self.convs[2 * b](h, state[2 * b])
            y = self.dropout(torch.relu(y))
            y, buf2 = self.convs[2 * b + 1](y, state[2 * b + 1])
            y = self.dropout(torch.relu(y))
            h = torch.relu(y + shortcut(h))
            buffers += [buf1, buf2]
        return self.readout(h.transpose(1, 2)), tuple(buffers)

    def step(self, x_t, state=None, timespan=None):
        """One frame in O(1): each convolution reads its taps from its ring buffer."""
        self._check_step_input(x_t)
        if state is None:
            state = self.initial_state(x_t.shape[0], device=x_t.device, dtype=x_t.dtype)
        h = x_t
        buffers = []
        for b, shortcut in enumerate(self.shortcuts):
            y, buf1 = self.convs[2 * b].step(h, state[2 * b])
            y = self.dropout(torch.relu(y))
            y, buf2 = self.convs[2 * b + 1].step(y, state[2 * b + 1])
            y = self.dropout(torch.relu(y))
            skip = h if isinstance(shortcut, nn.Identity) else shortcut(h.unsqueeze(2))[:, :, 0]
            h = torch.relu(y + skip)
            buffers += [buf1, buf2]
        return self.readout(h), tuple(buffers)
