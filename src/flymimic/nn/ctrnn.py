"""CT-RNN (ODE-RNN): a tanh RNN whose state follows an ODE, integrated with a fixed-step solver.

    dh/dt = scale * tanh(W x + U h + b) - tau * h

as in the ODE-LSTM baselines (Lechner & Hasani 2020) the thesis compared against: ``W`` the
input kernel, ``U`` the recurrent kernel, ``scale`` a learned per-unit gain and ``tau`` a fixed
leak rate (0 disables the leak). The input is held constant over a step of length dt (the
timespan), integrated with ``unfolds`` explicit Euler or RK4 sub-steps of dt / unfolds. The
input part W x + b is computed for all steps at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from flymimic.nn.base import SequenceModel, register
from flymimic.nn.readout import make_readout

SOLVERS = ("euler", "rk4")


@dataclass
class CTRNNConfig:
    units: int = 252  # Table 4.1 (d), RNN size
    solver: str = "euler"  # euler | rk4
    unfolds: int = 6  # sub-steps per time step
    tau: float = 1.0  # fixed leak rate


@register("ctrnn")
class CTRNN(SequenceModel):
    Config = CTRNNConfig
    continuous_time = True

    def __init__(self, input_size: int, output_size: int, config: CTRNNConfig):
        super().__init__(input_size, output_size, config)
        if config.solver not in SOLVERS:
            raise ValueError(f"ctrnn: unknown solver {config.solver!r}; expected one of {SOLVERS}")
        if config.unfolds < 1:
            raise ValueError(f"ctrnn: unfolds must be >= 1, got {config.unfolds}")
        n = config.units
        self.units = n
        self.kernel = nn.Linear(input_size, n)
        self.recurrent_kernel = nn.Linear(n, n, bias=False)
        self.scale = nn.Parameter(torch.ones(n))
        nn.init.xavier_uniform_(self.kernel.weight)
        nn.init.zeros_(self.kernel.bias)
        nn.init.orthogonal_(self.recurrent_kernel.weight)
        self.readout = make_readout(n, output_size)

    def _dhdt(self, h: torch.Tensor, drive: torch.Tensor) -> torch.Tensor:
        f = self.scale * torch.tanh(drive + self.recurrent_kernel(h))
        return f - self.config.tau * h if self.config.tau != 0 else f

    def _forward(self, x, state, timespans):
        c = self.config
        drive = self.kernel(x)  # [B, T, units]
        h = state
        outs = []
        for t in range(x.shape[1]):
            d = drive[:, t]
            dt = (1.0 if timespans is None else timespans[:, t : t + 1]) / c.unfolds
            for _ in range(c.unfolds):
                if c.solver == "euler":
                    h = h + dt * self._dhdt(h, d)
                else:
                    k1 = self._dhdt(h, d)
                    k2 = self._dhdt(h + 0.5 * dt * k1, d)
                    k3 = self._dhdt(h + 0.5 * dt * k2, d)
                    k4 = self._dhdt(h + dt * k3, d)
                    h = h + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            outs.append(h)
        hs = torch.stack(outs, 1)
        return self.readout(hs), h
