"""``from_ncps``: the flymimic model equivalent to an ``ncps.torch`` LTC or CfC, same weights.

This is how the tests know our cells are the published ones: outputs and final states must
match ncps to 1e-5 (at batch 1, where ncps handles timespans correctly).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from flymimic.nn.base import SequenceModel, build
from flymimic.nn.wirings import Wiring

_ACTIVATION_NAMES = {
    "LeCun": "lecun_tanh",
    "SiLU": "silu",
    "ReLU": "relu",
    "Tanh": "tanh",
    "GELU": "gelu",
}


def from_ncps(module: nn.Module) -> SequenceModel:
    """Convert an ``ncps.torch.LTC`` or ``ncps.torch.CfC`` (fully connected or wired)."""
    kind = type(module).__name__
    if kind not in ("LTC", "CfC"):
        raise TypeError(f"from_ncps: expected ncps.torch.LTC or ncps.torch.CfC, got {kind}")
    if not module.batch_first:
        raise ValueError("from_ncps: only batch_first=True ncps modules are supported")
    if kind == "LTC":
        model, weights = _from_ltc(module)
    elif kind == "CfC":
        model, weights = _from_cfc(module)
    if getattr(module, "use_mixed", False):
        for name in ("input_map.weight", "input_map.bias", "recurrent_map.weight"):
            weights[f"memory.{name}"] = module.lstm.state_dict()[name]
    model.load_state_dict({k: v.detach().clone() for k, v in weights.items()}, strict=True)
    return model


def _from_ltc(module: nn.Module) -> tuple[SequenceModel, dict[str, torch.Tensor]]:
    cell = module.rnn_cell
    wiring = Wiring.from_ncps(cell._wiring)
    model = build(
        "ncp" if wiring.kind in ("NCP", "AutoNCP") else "ltc",
        wiring.input_dim,
        wiring.output_dim,
        ode_unfolds=cell._ode_unfolds,
        input_mapping=cell._input_mapping,
        output_mapping=cell._output_mapping,
        epsilon=cell._epsilon,
        implicit_param_constraints=cell._implicit_param_constraints,
        mixed_memory=bool(module.use_mixed),
        forget_bias=1.0,
        wiring=wiring.to_dict(),
    )
    return model, dict(cell.state_dict())


def _heads(cell: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
    names = ["ff1"] if cell.mode == "pure" else ["ff1", "ff2", "time_a", "time_b"]
    weight = torch.cat([getattr(cell, n).weight for n in names], 0)
    bias = torch.cat([getattr(cell, n).bias for n in names], 0)
    return weight, bias


def _cell_weights(cell: nn.Module, prefix: str, n_in: int) -> dict[str, torch.Tensor]:
    """One ncps CfCCell -> the state dict of one flymimic CfCLayer."""
    out: dict[str, torch.Tensor] = {}
    head_w, head_b = _heads(cell)
    if cell.backbone_layers > 0:
        linears = [m for m in cell.backbone if isinstance(m, nn.Linear)]
        first_w, first_b = linears[0].weight, linears[0].bias
        for i, lin in enumerate(linears[1:]):
            out[f"{prefix}backbone.{i}.weight"] = lin.weight
            out[f"{prefix}backbone.{i}.bias"] = lin.bias
        out[f"{prefix}heads.weight"] = head_w
        out[f"{prefix}heads.bias"] = head_b
    else:
        first_w, first_b = head_w, head_b
    out[f"{prefix}input_map.weight"] = first_w[:, :n_in]
    out[f"{prefix}input_map.bias"] = first_b
    out[f"{prefix}recurrent_map.weight"] = first_w[:, n_in:]
    if cell.mode == "pure":
        out[f"{prefix}w_tau"] = cell.w_tau
        out[f"{prefix}A"] = cell.A
    return out


def _from_cfc(module: nn.Module) -> tuple[SequenceModel, dict[str, torch.Tensor]]:
    mixed = bool(module.use_mixed)
    if hasattr(module, "wired_mode"):
        wiring = Wiring.from_ncps(module.wiring)
        layers = module.rnn_cell._layers
        model = build(
            "sparse_cfc",
            wiring.input_dim,
            wiring.output_dim,
            mode=layers[0].mode,
            mixed_memory=mixed,
            forget_bias=1.0,
            wiring=wiring.to_dict(),
            output_mapping="none",  # ncps's wired CfC outputs its motor neurons' states
        )
        if not isinstance(module.fc, nn.Identity):
            raise ValueError("from_ncps: a wired CfC with proj_size is not supported")
        weights: dict[str, Any] = {}
        for i, cell in enumerate(layers):
            weights.update(_cell_weights(cell, f"layers.{i}.", cell.input_size))
            weights[f"layers.{i}.mask"] = model.layers[i].mask
        return model, weights

    cell = module.rnn_cell
    linears = [m for m in (cell.backbone or []) if isinstance(m, nn.Linear)]
    activation = type(cell.backbone[1]).__name__ if cell.backbone_layers > 0 else "LeCun"
    dropouts = [m.p for m in (cell.backbone or []) if isinstance(m, nn.Dropout)]
    has_proj = not isinstance(module.fc, nn.Identity)
    model = build(
        "cfc",
        cell.input_size,
        module.fc.out_features if has_proj else cell.hidden_size,
        units=cell.hidden_size,
        mode=cell.mode,
        backbone_units=linears[0].out_features if linears else 128,
        backbone_layers=cell.backbone_layers,
        backbone_activation=_ACTIVATION_NAMES[activation],
        backbone_dropout=dropouts[0] if dropouts else 0.0,
        mixed_memory=mixed,
        forget_bias=1.0,
        readout=has_proj,
    )
    weights = _cell_weights(cell, "cell.", cell.input_size)
    if has_proj:
        weights["readout.weight"] = module.fc.weight
        weights["readout.bias"] = module.fc.bias
    return model, weights
