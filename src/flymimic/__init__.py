"""flymimic: imitation learning of recurrent policies that act on what they perceive."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__version__ = "0.1.0"


def save(model: Any, path: str | Path) -> Path:
    """Write ``model`` as a checkpoint folder (``config.json`` + ``model.safetensors``)."""
    from flymimic.nn.checkpoint import save as _save

    return _save(model, path)


def load(path: str | Path) -> Any:
    """Rebuild a model from a checkpoint folder written by :func:`save`. No pickle is read."""
    from flymimic.nn.checkpoint import load as _load

    return _load(path)


__all__ = ["load", "save", "__version__"]
