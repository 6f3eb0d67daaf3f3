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


class InferenceCache:
    """``cache.get(compute, *tensors)``: ``compute()``, reused while ``tensors`` are unchanged."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._value: Any = None

    def get(self, compute: Callable[[], Any], *tensors: torch.Tensor | None) -> Any:
        if torch.is_grad_enabled():
            return compute()
        # identity, storage (moves and dtype casts change it) and in-place version
        key = tuple((id(t), t.data_ptr(), t._version) if t is not None else None for t in tensors)
        if key != self._key:
            self._value = compute()
            self._key = key
        return self._value
