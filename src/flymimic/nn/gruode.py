"""GRU-ODE (De Brouwer et al. 2019): the GRU update read as a continuous-time ODE.

    z = sigmoid(W_z x + U_z h + b_z),   r = sigmoid(W_r x + U_r h + b_r)
    g = tanh(W_g x + U_g (r * h) + b_g)
    dh/dt = (1 - z) * (g - h)

The input is held constant over a step of length dt (the timespan) and the ODE integrated
with ``unfolds`` explicit Euler sub-steps. One bias per gate, so the parameter count is
3 (I H + H H + H), the thesis's Table 4.2 figure. The input part is computed for all steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from flymimic.nn.base import SequenceModel, register
from flymimic.nn.readout import make_readout


@dataclass
class GRUODEConfig:
    units: int = 198  # Table 4.1 (e), RNN size
    unfolds: int = 4  # Euler sub-steps per time step


@register("gruode")
class GRUODE(SequenceModel):
    Config = GRUODEConfig
    continuous_time = True

    def __init__(self, input_size: int, output_size: int, config: GRUODEConfig):
        super().__init__(input_size, output_size, config)
        if config.unfolds < 1:
            raise ValueError(f"gruode: unfolds must be >= 1, got {config.unfolds}")
        n = config.units
        self.units = n
        self.input_map = nn.Linear(input_size, 3 * n)  # z | r | g
        self.recurrent_gates = nn.Linear(n, 2 * n, bias=False)  # z | r
        self.recurrent_candidate = nn.Linear(n, n, bias=False)
        nn.init.xavier_uniform_(self.input_map.weight)
        nn.init.zeros_(self.input_map.bias)
        nn.init.orthogonal_(self.recurrent_gates.weight)
        nn.init.orthogonal_(self.recurrent_candidate.weight)
        self.readout = make_readout(n, output_size)

    def _forward(self, x, state, timespans):
        n, unfolds = self.units, self.config.unfolds
        drive = self.input_map(x)  # [B, T, 3H]
        h = state
        outs = []
        for t in range(x.shape[1]):
            d = drive[:, t]
            dt = (1.0 if timespans is None else timespans[:, t : t + 1]) / unfolds
            for _ in range(unfolds):
                zr = torch.sigmoid(d[:, : 2 * n] + self.recurrent_gates(h))
                z, r = zr[:, :n], zr[:, n:]
                g = torch.tanh(d[:, 2 * n :] + self.recurrent_candidate(r * h))
                h = h + dt * (1 - z) * (g - h)
            outs.append(h)
        hs = torch.stack(outs, 1)
        return self.readout(hs), h
