"""Reuse tensors derived from a module's parameters while nothing can change them.

Closed-loop control calls ``step`` once per frame; recomputing softplus-ed, masked and
gathered parameter tensors each time costs more than the step itself at batch 1. With
autograd off, the derived tensors are cached and recomputed only when a parameter or buffer
is replaced or modified in place (PyTorch bumps a tensor's version on every in-place write,
so ``optimizer.step()`` and ``load_state_dict`` both invalidate the cache).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn


class InferenceCache:
    def __init__(self) -> None:
        self._key: tuple | None = None
        self._value: Any = None

    def get(self, module: nn.Module, compute: Callable[[], Any]) -> Any:
        if torch.is_grad_enabled():
            return compute()
        key = tuple(
            (id(t), t._version, t.dtype, t.device)
            for t in (*module.parameters(), *module.buffers())
        )
        if key != self._key:
            self._value = compute()
            self._key = key
        return self._value
