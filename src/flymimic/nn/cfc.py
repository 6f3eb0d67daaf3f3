"""Closed-form continuous-time networks (Hasani et al. 2022): ``cfc`` and ``sparse_cfc``.

A CfC step reads z = backbone([x_t, h]) and replaces the LTC's ODE solve by its closed-form
approximation, with four linear heads ff1, ff2, time_a, time_b on z and t the elapsed time:

    default:  h' = tanh(ff1) (1 - g) + g tanh(ff2),   g = sigmoid(time_a t + time_b)
    no_gate:  h' = tanh(ff1) + g tanh(ff2)
    pure:     h' = -A exp(-t (|w_tau| + |ff1|)) ff1 + A        (only ff1; A, w_tau learned)

The backbone is ``backbone_layers`` linear layers of ``backbone_units`` with an activation
(``lecun_tanh`` = 1.7159 tanh(0.666 x), ``silu``, ``relu``, ``tanh``, ``gelu``) and dropout after
each of them (ncps builds the dropout only after layers 2.., so one layer never drops out; we
apply it after every layer). With zero layers the heads read [x_t, h] directly.

``sparse_cfc`` is CfC on an NCP wiring (ncps's WiredCfCCell): one backbone-free CfC layer per
wiring layer (inter -> command -> motor), whose ff1/ff2 weights are masked by the wiring's
adjacency; each layer reads the previous layer's new state. Its state vector is laid out by
layer [inter | command | motor], as in ncps.

Speed: the input half of the first linear map is computed for all T at once (it does not
depend on h), and the four heads are one matmul. Timespans [B, T] are applied per sample (ncps
broadcasts them across units for batch > 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from flymimic.nn.base import SequenceModel, register, split_lstm_state
from flymimic.nn.cfc_fused import ACTIVATIONS, CfCSequence, activation, cfc_unroll, heads_forward
from flymimic.nn.inference_cache import InferenceCache
from flymimic.nn.mixed_memory import MemoryCell
from flymimic.nn.readout import ElementwiseAffine, check_output_scale
from flymimic.nn.wirings import NCP, Wiring

MODES = ("default", "no_gate", "pure")


def _step_timespan(timespan: torch.Tensor | float, x_t: torch.Tensor) -> torch.Tensor:
    if isinstance(timespan, torch.Tensor):
        return timespan.reshape(-1, 1).to(x_t.dtype)
    return torch.full((1, 1), float(timespan), dtype=x_t.dtype, device=x_t.device)


def _check_layer(mode: str, activation: str, backbone_layers: int, backbone_units: int) -> None:
    if mode not in MODES:
        raise ValueError(f"cfc: unknown mode {mode!r}; expected one of {MODES}")
    if activation not in ACTIVATIONS:
        raise ValueError(
            f"cfc: unknown backbone_activation {activation!r}; expected one of {tuple(ACTIVATIONS)}"
        )
    if backbone_layers < 0 or (backbone_layers > 0 and backbone_units < 1):
        raise ValueError(
            f"cfc: need backbone_layers >= 0 and backbone_units >= 1, got "
            f"{backbone_layers} layers of {backbone_units}"
        )


def _first_map_mask(mask: np.ndarray, heads: int, hidden: int, in_features: int) -> torch.Tensor:
    """The wiring's 0/1 ``mask`` [hidden, in + hidden] on the rows of the first map's heads:
    ff1 and ff2 are masked, time_a and time_b not (as ncps)."""
    rows = np.ones((heads * hidden, in_features + hidden), dtype=np.float32)
    masked = min(heads, 2)
    rows[: masked * hidden] = np.tile(np.abs(mask), (masked, 1))
    return torch.as_tensor(rows)


class CfCLayer(nn.Module):
    """One CfC cell: ``input_part`` for all steps, then ``cell_step`` per step.

    mask: optional [4 or 1 heads * hidden, in + hidden] 0/1 matrix on the first linear map
    (only used without a backbone, by the wired CfC).
    """

    def __init__(
        self,
        in_features: int,
        hidden: int,
        mode: str = "default",
        backbone_units: int = 128,
        backbone_layers: int = 1,
        activation: str = "lecun_tanh",
        dropout: float = 0.0,
        mask: np.ndarray | None = None,
    ):
        super().__init__()
        _check_layer(mode, activation, backbone_layers, backbone_units)
        self.hidden = hidden
        self.mode = mode
        heads = 1 if mode == "pure" else 4  # ff1 | ff2 | time_a | time_b
        first_width = backbone_units if backbone_layers > 0 else heads * hidden
        # first linear map on [x, h], split so the x half can run for all steps at once
        full = torch.empty(first_width, in_features + hidden)
        nn.init.xavier_uniform_(full)
        self.input_map = nn.Linear(in_features, first_width)
        self.recurrent_map = nn.Linear(hidden, first_width, bias=False)
        with torch.no_grad():
            self.input_map.weight.copy_(full[:, :in_features])
            self.recurrent_map.weight.copy_(full[:, in_features:])
        self.backbone_layers = backbone_layers
        self.activation_name = activation
        self.dropout = nn.Dropout(dropout)
        self.backbone = nn.ModuleList(
            nn.Linear(backbone_units, backbone_units) for _ in range(max(0, backbone_layers - 1))
        )
        self.heads = nn.Linear(backbone_units, heads * hidden) if backbone_layers > 0 else None
        for lin in [*self.backbone, *([self.heads] if self.heads is not None else [])]:
            nn.init.xavier_uniform_(lin.weight)
        if mode == "pure":
            self.w_tau = nn.Parameter(torch.zeros(1, hidden))
            self.A = nn.Parameter(torch.ones(1, hidden))
        if mask is not None:
            if backbone_layers > 0:
                raise ValueError("cfc: a sparsity mask needs backbone_layers=0")
            self.register_buffer("mask", _first_map_mask(mask, heads, hidden, in_features))
        else:
            self.mask = None
        self.in_features = in_features
        self._cache = InferenceCache()

    def _weights(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The first map's (input, recurrent) weights, masked for a wired layer."""
        return self._cache.get(
            self._masked_weights, self.input_map.weight, self.recurrent_map.weight, self.mask
        )

    def _masked_weights(self) -> tuple[torch.Tensor, torch.Tensor]:
        w_in, w_rec = self.input_map.weight, self.recurrent_map.weight
        if self.mask is not None:
            w_in = w_in * self.mask[:, : self.in_features]
            w_rec = w_rec * self.mask[:, self.in_features :]
        return w_in, w_rec

    def input_part(self, x: torch.Tensor, w_in: torch.Tensor | None = None) -> torch.Tensor:
        """The x half of the first linear map for all steps: [B, T, in] -> [B, T, width]."""
        w_in = self._weights()[0] if w_in is None else w_in
        return nn.functional.linear(x, w_in, self.input_map.bias)

    def step(self, x: torch.Tensor, h: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
        """One step from the raw input x: [B, in] -> h' [B, hidden]."""
        w_in, w_rec = self._weights()
        return self.cell_step(self.input_part(x, w_in), h, t, w_rec)

    def cell_step(
        self,
        pre: torch.Tensor,
        h: torch.Tensor,
        t: torch.Tensor | float,
        w_rec: torch.Tensor,
    ) -> torch.Tensor:
        """pre: [B, width] from ``input_part``; h: [B, hidden]; t: [B, 1] or a number."""
        z = torch.addmm(pre, h, w_rec.t())
        if self.backbone_layers > 0:
            # functional calls: at batch 1 the module-call overhead is a sizeable part of a step
            p, training = self.dropout.p, self.training
            z = nn.functional.dropout(activation(self.activation_name, z), p, training)
            for lin in self.backbone:
                z = nn.functional.linear(z, lin.weight, lin.bias)
                z = nn.functional.dropout(activation(self.activation_name, z), p, training)
            z = nn.functional.linear(z, self.heads.weight, self.heads.bias)
        if not isinstance(t, torch.Tensor):
            t = torch.full((1, 1), float(t), dtype=z.dtype, device=z.device)
        return heads_forward(
            self.mode, z, t, getattr(self, "A", None), getattr(self, "w_tau", None)
        )

    def run(
        self, x: torch.Tensor, h: torch.Tensor, ts: torch.Tensor | None, fused: bool = True
    ) -> torch.Tensor:
        """All steps: x [B, T, in], h [B, hidden], ts [B, T] or None -> states [B, T, hidden]."""
        w_in, w_rec = self._weights()
        pre = self.input_part(x, w_in)
        if fused:
            steps = x.shape[1]
            ts_t = pre.new_ones(steps, 1, 1) if ts is None else ts.t().unsqueeze(-1)  # [T, B, 1]
            args = (
                (self.mode, self.activation_name, self.dropout.p, self.training),
                pre.transpose(0, 1),
                h,
                ts_t.expand(steps, x.shape[0], 1),
                w_rec,
                None if self.heads is None else self.heads.weight,
                None if self.heads is None else self.heads.bias,
                getattr(self, "A", None),
                getattr(self, "w_tau", None),
            )
            hidden = [p for lin in self.backbone for p in (lin.weight, lin.bias)]
            if torch.is_grad_enabled():
                hs = CfCSequence.apply(*args, *hidden)
            else:  # no autograd node needed: the bare loop, recording nothing
                hs = cfc_unroll(*args, hidden)[0][1:]
            return hs.transpose(0, 1)
        outs = []
        for t in range(x.shape[1]):
            h = self.cell_step(pre[:, t], h, 1.0 if ts is None else ts[:, t : t + 1], w_rec)
            outs.append(h)
        return torch.stack(outs, 1)


@dataclass
class CfCConfig:
    units: int = 193  # Table 4.1 (b), RNN size
    mode: str = "default"  # default | no_gate | pure
    backbone_units: int = 147  # Table 4.1 (b)
    backbone_layers: int = 2  # Table 4.1 (b)
    backbone_activation: str = "silu"  # Table 4.1 (b), fixed
    backbone_dropout: float = 0.1  # Table 4.1 (b), fixed
    mixed_memory: bool = False  # an LSTM memory cell in front of each step
    forget_bias: float = 3.01  # Table 4.1 (b); used by the mixed-memory LSTM only
    # a linear map units -> output_size (ncps's proj_size); False needs units == output_size
    readout: bool = True
    fused: bool = True  # hand-derived backward (nn/cfc_fused.py); False = plain autograd


@register("cfc")
class CfC(SequenceModel):
    """Fully connected CfC with a backbone and a linear readout to ``output_size``."""

    Config = CfCConfig
    continuous_time = True

    def __init__(self, input_size: int, output_size: int, config: CfCConfig):
        super().__init__(input_size, output_size, config)
        c = config
        self.units = c.units
        self.cell = CfCLayer(
            input_size,
            c.units,
            c.mode,
            c.backbone_units,
            c.backbone_layers,
            c.backbone_activation,
            c.backbone_dropout,
        )
        if not c.readout and c.units != output_size:
            raise ValueError(
                f"cfc: readout=False needs units == output_size, got {c.units} and {output_size}"
            )
        self.readout = nn.Linear(c.units, output_size) if c.readout else nn.Identity()
        self.memory = MemoryCell(input_size, c.units, c.forget_bias) if c.mixed_memory else None

    def step(self, x_t, state=None, timespan=None):
        """One frame without the sequence machinery (closed-loop control at batch 1)."""
        if self.memory is not None:
            return super().step(x_t, state, timespan)
        self._check_step_input(x_t)
        h = self.initial_state(x_t.shape[0], x_t.device, x_t.dtype) if state is None else state
        t = 1.0 if timespan is None else _step_timespan(timespan, x_t)
        h = self.cell.step(x_t, h, t)
        return self.readout(h), h

    def _forward(self, x, state, timespans):
        if self.memory is None:
            hs = self.cell.run(x, state, timespans, self.config.fused)
            return self.readout(hs), hs[:, -1]
        h, c = split_lstm_state(state, self.name)
        pre = self.cell.input_part(x)
        w_rec = self.cell._weights()[1]
        outs = []
        for t in range(x.shape[1]):
            h, c = self.memory(x[:, t], (h, c))
            ts = 1.0 if timespans is None else timespans[:, t : t + 1]
            h = self.cell.cell_step(pre[:, t], h, ts, w_rec)
            outs.append(h)
        hs = torch.stack(outs, 1)
        return self.readout(hs), (h, c)


@dataclass
class SparseCfCConfig:
    inter_neurons: int = 18  # the thesis NCP wiring, shared with `ncp` (Table 4.1 (c))
    command_neurons: int = 12
    sensory_fanout: int = 6
    inter_fanout: int = 4
    recurrent_command_synapses: int = 4
    motor_fanin: int = 6
    seed: int = 22224  # Table 4.1 (a): same connection seed as the NCP
    mode: str = "default"  # default | no_gate | pure
    mixed_memory: bool = False
    forget_bias: float = 1.0
    fused: bool = True  # hand-derived backward (nn/cfc_fused.py); False = plain autograd
    wiring: dict[str, Any] | None = None  # a serialised wiring; overrides the construction
    # the motor neurons' states lie in (-1, 1); "affine" scales and shifts each one to its
    # output, as ncps's LTC does (output_w, output_b); "none" is ncps's WiredCfCCell exactly
    output_mapping: str = "affine"  # affine | linear | none
    # the affine/linear map's initial scale (1: identity, ncps's outputs): a fresh model's
    # outputs reach about +- output_scale, as the LTC's output_scale
    output_scale: float = 1.0


_OUTPUT_MAPPINGS = ("affine", "linear", "none")


def _sparse_wiring(c: SparseCfCConfig, input_size: int, output_size: int) -> Wiring:
    """``c.wiring`` if given, else the NCP of ``c``'s sizes, built for ``input_size`` inputs."""
    if c.wiring:
        wiring = Wiring.from_dict(c.wiring)
    else:
        wiring = NCP(
            c.inter_neurons,
            c.command_neurons,
            output_size,
            c.sensory_fanout,
            c.inter_fanout,
            c.recurrent_command_synapses,
            c.motor_fanin,
            seed=c.seed,
        )
    wiring.build(input_size)
    if wiring.output_dim != output_size:
        raise ValueError(
            f"sparse_cfc: the wiring has {wiring.output_dim} motor neurons but "
            f"output_size is {output_size}"
        )
    return wiring


@register("sparse_cfc")
class SparseCfC(SequenceModel):
    """CfC on an NCP wiring: masked backbone-free CfC layers, inter -> command -> motor."""

    Config = SparseCfCConfig
    continuous_time = True

    def __init__(self, input_size: int, output_size: int, config: SparseCfCConfig):
        super().__init__(input_size, output_size, config)
        c = config
        if c.output_mapping not in _OUTPUT_MAPPINGS:
            raise ValueError(
                f"sparse_cfc: output_mapping must be one of {_OUTPUT_MAPPINGS}, "
                f"got {c.output_mapping!r}"
            )
        check_output_scale("sparse_cfc", c.output_mapping, c.output_scale)
        self.wiring = wiring = _sparse_wiring(c, input_size, output_size)
        self.units = wiring.units
        layers = [wiring.neurons_of_layer(i) for i in range(wiring.num_layers)]
        if len(layers[-1]) != output_size:
            raise ValueError(
                f"sparse_cfc: the last wiring layer has {len(layers[-1])} neurons, "
                f"expected the {output_size} motor neurons"
            )
        self.layer_sizes = [len(layer) for layer in layers]
        self.layers = nn.ModuleList()
        in_features = input_size
        for i, neurons in enumerate(layers):
            if i == 0:
                fan_in = wiring.sensory_adjacency[:, neurons]
            else:
                fan_in = wiring.adjacency[np.ix_(layers[i - 1], neurons)]
            mask = np.concatenate([fan_in, np.ones((len(neurons), len(neurons)))], axis=0).T
            self.layers.append(
                CfCLayer(in_features, len(neurons), c.mode, 0, 0, "lecun_tanh", 0.0, mask)
            )
            in_features = len(neurons)
        self.memory = MemoryCell(input_size, self.units, c.forget_bias) if c.mixed_memory else None
        # identity at initialisation for output_scale 1, so a fresh model computes what
        # ncps's would
        self.readout = (
            nn.Identity()
            if c.output_mapping == "none"
            else ElementwiseAffine(
                output_size, bias=c.output_mapping == "affine", scale=c.output_scale
            )
        )

    def hparams(self) -> dict[str, Any]:
        hp = super().hparams()
        hp["wiring"] = self.wiring.to_dict()
        return hp

    def step(self, x_t, state=None, timespan=None):
        """One frame without the sequence machinery (closed-loop control at batch 1)."""
        if self.memory is not None:
            return super().step(x_t, state, timespan)
        self._check_step_input(x_t)
        if state is None:
            state = self.initial_state(x_t.shape[0], x_t.device, x_t.dtype)
        t = 1.0 if timespan is None else _step_timespan(timespan, x_t)
        inputs, new = x_t, []
        for layer, h in zip(self.layers, state.split(self.layer_sizes, dim=1), strict=True):
            inputs = layer.step(inputs, h, t)
            new.append(inputs)
        return self.readout(inputs), torch.cat(new, dim=1)

    def _forward(self, x, state, timespans):
        if self.memory is None:
            # layer by layer over the whole sequence: each layer's inputs are then known for
            # all steps, so their input half is one matmul per layer
            inputs = x
            finals = []
            for layer, h0 in zip(self.layers, state.split(self.layer_sizes, dim=1), strict=True):
                inputs = layer.run(inputs, h0, timespans, self.config.fused)
                finals.append(inputs[:, -1])
            return self.readout(inputs), torch.cat(finals, dim=1)
        h, c = split_lstm_state(state, self.name)
        w_recs = [layer._weights()[1] for layer in self.layers]
        outs = []
        for t in range(x.shape[1]):
            h, c = self.memory(x[:, t], (h, c))
            ts = 1.0 if timespans is None else timespans[:, t : t + 1]
            inputs = x[:, t]
            new = []
            for layer, h_l, w_rec in zip(
                self.layers, h.split(self.layer_sizes, dim=1), w_recs, strict=True
            ):
                inputs = layer.cell_step(layer.input_part(inputs), h_l, ts, w_rec)
                new.append(inputs)
            h = torch.cat(new, dim=1)
            outs.append(inputs)
        return self.readout(torch.stack(outs, 1)), (h, c)
