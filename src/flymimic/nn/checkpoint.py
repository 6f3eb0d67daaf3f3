"""Model folders: ``config.json`` (everything to rebuild the model) + ``model.safetensors``, the
model alone; a training checkpoint (:mod:`flymimic.train.checkpoints`) is one of these plus the
normalisation, optimiser and RNG state a resumed run needs.

No pickle is read anywhere: the config is JSON and the weights are safetensors. Files are
written under temporary names and renamed into place, so an interrupted save never leaves a
half-written checkpoint behind a valid name.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from flymimic.common.files import atomic_write

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def model_config(model: Any) -> dict[str, Any]:
    """The JSON description of a sequence model: name, sizes and hyperparameters."""
    if hasattr(model, "head_config"):  # CNN head + sequence model, nn/cnn_head.py
        return conv_sequence_config(model)
    return {
        "format_version": FORMAT_VERSION,
        "kind": getattr(
            model, "checkpoint_kind", "sequence_model"
        ),  # stochastic_policy: nn/policies.py
        "name": model.name,
        "input_size": model.input_size,
        "output_size": model.output_size,
        "hparams": model.hparams(),
    }


def save(model: Any, path: str | Path) -> Path:
    """Write ``model`` to the folder ``path`` (created if needed) and return the path."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    config = model_config(model)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    atomic_write(path / WEIGHTS_FILE, lambda p: save_file(tensors, str(p)))
    atomic_write(
        path / CONFIG_FILE, lambda p: p.write_text(json.dumps(config, indent=2, sort_keys=True))
    )
    return path


def read_config(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    file = path / CONFIG_FILE
    if not file.is_file():
        raise FileNotFoundError(f"{path} is not a flymimic checkpoint: {CONFIG_FILE} is missing")
    try:
        config = json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{file}: not valid JSON ({e})") from None
    version = config.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(
            f"{file}: format_version {version!r} is not supported (expected {FORMAT_VERSION})"
        )
    for key in ("kind", "name", "input_size", "output_size", "hparams"):
        if key not in config:
            raise ValueError(f"{file}: missing field {key!r}")
    return config


def load(path: str | Path, map_location: str | torch.device = "cpu") -> Any:
    """Rebuild the model saved in ``path`` with its exact weights."""
    from flymimic.nn import build

    path = Path(path)
    config = read_config(path)
    if config["kind"] == "conv_sequence_model":
        model = build_conv_sequence(config, path)
    elif config["kind"] == "stochastic_policy":  # vrnn, srnn (nn/policies.py)
        from flymimic.nn import build_policy

        model = build_policy(
            config["name"], config["input_size"], config["output_size"], **config["hparams"]
        )
    elif config["kind"] != "sequence_model":
        raise ValueError(f"{path / CONFIG_FILE}: unknown checkpoint kind {config['kind']!r}")
    else:
        model = build(
            config["name"], config["input_size"], config["output_size"], **config["hparams"]
        )
    weights_file = path / WEIGHTS_FILE
    if not weights_file.is_file():
        raise FileNotFoundError(f"{path}: {WEIGHTS_FILE} is missing")
    model.load_state_dict(load_file(str(weights_file), device=str(map_location)), strict=True)
    return model.to(map_location)


# ------------------------------------------------ kind "conv_sequence_model": CNN head + core
def conv_sequence_config(model: Any) -> dict[str, Any]:
    """A :class:`flymimic.nn.cnn_head.ConvSequenceModel`: the core's fields plus ``head``
    (the CNN head's config; its pixel mean and variance are buffers in the weights)."""
    return {
        "format_version": FORMAT_VERSION,
        "kind": "conv_sequence_model",
        "name": model.core.name,
        "input_size": model.core.input_size,
        "output_size": model.core.output_size,
        "hparams": model.core.hparams(),
        "head": model.head_config(),
    }


def build_conv_sequence(config: dict[str, Any], path: Path) -> Any:
    from flymimic.nn.cnn_head import ConvSequenceModel

    if "head" not in config:
        raise ValueError(f"{path / CONFIG_FILE}: missing field 'head' (kind conv_sequence_model)")
    try:
        return ConvSequenceModel.build(
            config["name"], config["output_size"], head=config["head"], **config["hparams"]
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path / CONFIG_FILE}: {e}") from None
