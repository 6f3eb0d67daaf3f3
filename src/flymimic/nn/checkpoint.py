"""Checkpoints are folders: ``config.json`` (everything to rebuild the model) + ``model.safetensors``.

No pickle is read anywhere: the config is JSON and the weights are safetensors. Files are
written under temporary names and renamed into place, so an interrupted save never leaves a
half-written checkpoint behind a valid name.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def model_config(model: Any) -> dict[str, Any]:
    """The JSON description of a sequence model: name, sizes and hyperparameters."""
    return {
        "format_version": FORMAT_VERSION,
        "kind": "sequence_model",
        "name": model.name,
        "input_size": model.input_size,
        "output_size": model.output_size,
        "hparams": model.hparams(),
    }


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def save(model: Any, path: str | Path) -> Path:
    """Write ``model`` to the folder ``path`` (created if needed) and return the path."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    config = model_config(model)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    _atomic_write(path / WEIGHTS_FILE, lambda p: save_file(tensors, str(p)))
    _atomic_write(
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
    if config["kind"] != "sequence_model":
        raise ValueError(f"{path / CONFIG_FILE}: unknown checkpoint kind {config['kind']!r}")
    model = build(config["name"], config["input_size"], config["output_size"], **config["hparams"])
    weights_file = path / WEIGHTS_FILE
    if not weights_file.is_file():
        raise FileNotFoundError(f"{path}: {WEIGHTS_FILE} is missing")
    model.load_state_dict(load_file(str(weights_file), device=str(map_location)), strict=True)
    return model.to(map_location)
