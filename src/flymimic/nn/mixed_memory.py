"""The LSTM memory cell that ncps calls ``mixed_memory`` (Lechner & Hasani 2020, ODE-LSTM).

With mixed memory the cell's state is a pair (h, c): at each step an LSTM cell first updates
(h, c) from the input, then the continuous-time cell advances h. Gate order and initialisation
follow ``ncps.torch.LSTMCell`` so weights copy over one to one.
"""

from __future__ import annotations

import torch
from torch import nn


class MemoryCell(nn.Module):
    """h, c = cell(x, (h, c)) with gates (input, input gate, forget gate, output gate)."""

    def __init__(self, input_size: int, hidden_size: int, forget_bias: float = 1.0):
        super().__init__()
        self.forget_bias = forget_bias
        self.input_map = nn.Linear(input_size, 4 * hidden_size, bias=True)
        self.recurrent_map = nn.Linear(hidden_size, 4 * hidden_size, bias=False)
        nn.init.xavier_uniform_(self.input_map.weight)
        nn.init.uniform_(self.input_map.bias, -0.1, 0.1)
        nn.init.orthogonal_(self.recurrent_map.weight)

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        z = self.input_map(x) + self.recurrent_map(h)
        i, ig, fg, og = z.chunk(4, 1)
        c = c * torch.sigmoid(fg + self.forget_bias) + torch.tanh(i) * torch.sigmoid(ig)
        return torch.tanh(c) * torch.sigmoid(og), c
