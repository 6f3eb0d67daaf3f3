"""Stochastic policies by name: a sibling of the sequence-model registry.

    policy = flymimic.nn.build_policy("vrnn", input_size=151, output_size=9, latent="mixed")
    y_t, state = policy.step(x_t, state, generator=g)     # a sampled action
    estimate = policy.bound(x, y, particles=8)            # vrnn: IWAE / SMC bound
    log_p = policy.log_prob(x, y)                         # srnn: exact, per step

Stochastic policies (``vrnn``, ``srnn``) keep the step interface of every sequence model
(``initial_state``, ``step``, ``forward``), but ``forward`` *samples* actions and they add
``sample`` and ``bound`` / ``log_prob``. They are registered in a
:class:`~flymimic.common.registry.Registry` of their own, not in ``flymimic.nn.build``'s,
because that one's contract is a deterministic x -> y map that the zoo's tests,
``flymimic models`` and the demo iterate over; ``available()`` stays the thesis's models.
Checkpoints of policies have ``kind: "stochastic_policy"`` (``flymimic.nn.checkpoint``).
``build_any`` builds either.

The random-draw helpers take an optional ``torch.Generator`` so that a fixed seed fixes
every sample (step-by-step sampling equals batched sampling).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from flymimic.common.registry import Registry
from flymimic.nn.base import SequenceModel, build, model_class
from flymimic.nn.cnn_head import ConvSequenceModel

POLICIES: Registry[type[SequenceModel]] = Registry("stochastic policy")
CHECKPOINT_KIND = "stochastic_policy"


def register_policy(name: str) -> Callable[[type[SequenceModel]], type[SequenceModel]]:
    """Class decorator: make a stochastic policy buildable as ``build_policy(name, ...)``."""

    def add(cls: type[SequenceModel]) -> type[SequenceModel]:
        POLICIES.add(name, cls)
        cls.name = name
        cls.checkpoint_kind = CHECKPOINT_KIND
        return cls

    return add


def available_policies() -> list[str]:
    """Names accepted by :func:`build_policy`, in registration order."""
    return POLICIES.names()


def policy_class(name: str) -> type[SequenceModel]:
    return POLICIES.get(name)


def build_policy(name: str, input_size: int, output_size: int, **hparams: Any) -> SequenceModel:
    """Build the policy registered as ``name``; ``hparams`` are its ``Config`` fields."""
    cls = policy_class(name)
    return cls(int(input_size), int(output_size), cls.make_config(**hparams))


def build_any(name: str, input_size: int, output_size: int, **hparams: Any) -> torch.nn.Module:
    """A stochastic policy if ``name`` is one, else ``flymimic.nn.build``'s sequence model; with
    ``hparams["head"]`` (a :class:`~flymimic.nn.cnn_head.CNNHeadConfig` mapping) that model on
    the features of a CNN head, for pixel inputs ([B, T, H, W, C]; ``input_size`` is unused)."""
    if "head" in hparams:
        head = hparams.pop("head")
        return ConvSequenceModel.build(name, output_size, head=head, **hparams)
    if name in POLICIES:
        return build_policy(name, input_size, output_size, **hparams)
    model_class(name)  # the sequence-model registry's error message for an unknown name
    return build(name, input_size, output_size, **hparams)


# ----------------------------------------------------------------------------- random draws
def uniform(shape: Any, like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """U(0, 1) kept off 0 and 1 (so logs stay finite), on ``like``'s device and dtype."""
    u = torch.rand(shape, generator=generator, device=like.device, dtype=like.dtype)
    return u.clamp(torch.finfo(like.dtype).tiny, 1.0 - torch.finfo(like.dtype).eps)


def gumbel(shape: Any, like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Standard Gumbel noise: argmax(logits + g) is a categorical sample."""
    return -torch.log(-torch.log(uniform(shape, like, generator)))


def normal(shape: Any, like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(shape, generator=generator, device=like.device, dtype=like.dtype)


def map_state(fn: Callable[[torch.Tensor], torch.Tensor], state: Any) -> Any:
    """Apply ``fn`` to every tensor of a (nested tuple / NamedTuple) state, keeping its type."""
    if isinstance(state, torch.Tensor):
        return fn(state)
    if isinstance(state, tuple) and hasattr(state, "_fields"):
        return type(state)(*(map_state(fn, s) for s in state))
    if isinstance(state, tuple):
        return tuple(map_state(fn, s) for s in state)
    raise TypeError(f"cannot map over a state part of type {type(state).__name__}")
