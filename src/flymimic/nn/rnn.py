"""Discrete-time baselines: ``lstm`` and ``gru`` (PyTorch's fused kernels) with a readout.

``dropout`` is applied to the recurrent outputs before the readout (a one-layer
``torch.nn.LSTM`` ignores its own ``dropout`` argument). PyTorch keeps two bias vectors per
gate (b_ih and b_hh), Keras one, so the LSTM has 8 H more parameters than the thesis's
Table 4.2 counts. Timespans are ignored: these models have no notion of elapsed time.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from flymimic.nn.base import SequenceModel, register, split_lstm_state
from flymimic.nn.readout import make_readout


@dataclass
class LSTMConfig:
    units: int = 193  # Table 4.1 (g), RNN size
    dropout: float = 0.15  # Table 4.1 (g)
    forget_bias: float = 1.0  # added to the forget-gate bias at initialisation (Keras style)


@dataclass
class GRUConfig:
    units: int = 128
    dropout: float = 0.0


class _TorchRNN(SequenceModel):
    rnn: nn.LSTM | nn.GRU

    def _setup(self, rnn: nn.Module, units: int, dropout: float) -> None:
        self.units = units
        self.rnn = rnn
        self.dropout = nn.Dropout(dropout)
        self.readout = make_readout(units, self.output_size)


@register("lstm")
class LSTM(_TorchRNN):
    Config = LSTMConfig

    def __init__(self, input_size: int, output_size: int, config: LSTMConfig):
        super().__init__(input_size, output_size, config)
        self._setup(
            nn.LSTM(input_size, config.units, batch_first=True), config.units, config.dropout
        )
        with torch.no_grad():
            n = config.units
            self.rnn.bias_ih_l0[n : 2 * n] += config.forget_bias  # gates are i | f | g | o

    state_is_pair = True

    def _forward(self, x, state, timespans):
        h, c = split_lstm_state(state, self.name)
        out, (h, c) = self.rnn(x, (h.unsqueeze(0).contiguous(), c.unsqueeze(0).contiguous()))
        return self.readout(self.dropout(out)), (h[0], c[0])


@register("gru")
class GRU(_TorchRNN):
    Config = GRUConfig

    def __init__(self, input_size: int, output_size: int, config: GRUConfig):
        super().__init__(input_size, output_size, config)
        self._setup(
            nn.GRU(input_size, config.units, batch_first=True), config.units, config.dropout
        )

    def _forward(self, x, state, timespans):
        if not isinstance(state, torch.Tensor):
            raise ValueError("gru: the state is one [B, units] tensor")
        out, h = self.rnn(x, state.unsqueeze(0).contiguous())
        return self.readout(self.dropout(out)), h[0]
