"""Training objectives: small named classes that turn (model, batch) into named loss terms.

    terms = objective(model, batch)          # {"loss": tensor, ...}

Every objective returns a dict of scalar terms. ``optimisers(model)`` says which parameters each
optimiser owns and which term it minimises; the trainer builds one Adam per entry. The plain
objectives have one optimiser on all parameters minimising ``loss``; the VRNN's wake-sleep
objective returns several terms and two optimisers. ``selection_term``
is the figure logged, early-stopped on and selected by.

All losses are averaged over real frames only: ``mask`` [B, T] is 0 on the padding of a
short episode.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn

from flymimic.common.registry import Registry


def run_model(model: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """y [B, T, out] = model(inputs); continuous-time models get the batch's timespans."""
    if getattr(model, "continuous_time", False):
        return model(batch["inputs"], timespans=batch["timespans"])[0]
    return model(batch["inputs"])[0]


def masked_mean(per_frame: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """per_frame [B, T] or [B, T, D] -> mean over real frames (and features)."""
    if per_frame.dim() == 3:
        per_frame = per_frame.mean(-1)
    return (per_frame * mask).sum() / mask.sum().clamp_min(1.0)


class Objective:
    name = ""
    selection_term = "loss"

    def output_size(self, target_size: int) -> int:
        """Model outputs needed for targets of ``target_size`` features (or classes)."""
        return target_size

    def optimisers(self, model: nn.Module) -> dict[str, tuple[Iterable[nn.Parameter], str]]:
        """optimiser name -> (its parameters, the term it minimises)."""
        return {"main": (list(model.parameters()), "loss")}

    def __call__(self, model: nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        raise NotImplementedError


class MSE(Objective):
    """Behaviour cloning: mean squared error between the output and the expert's action."""

    name = "mse"

    def __call__(self, model, batch):
        y = run_model(model, batch)
        return {"loss": masked_mean((y - batch["targets"]) ** 2, batch["mask"])}


class GaussianNLL(Objective):
    """-log N(target; mean, exp(log_var)) with the output split as [mean | log variance]."""

    name = "gaussian_nll"

    def output_size(self, target_size: int) -> int:
        return 2 * target_size

    def __call__(self, model, batch):
        y = run_model(model, batch)
        mean, log_var = y.chunk(2, dim=-1)
        log_var = log_var.clamp(-12.0, 12.0)  # keeps exp finite early in training
        nll = 0.5 * (
            log_var + (batch["targets"] - mean) ** 2 / log_var.exp() + math.log(2 * math.pi)
        )
        return {
            "loss": masked_mean(nll.sum(-1), batch["mask"]),
            "mse": masked_mean((mean - batch["targets"]) ** 2, batch["mask"]).detach(),
        }


class CategoricalNLL(Objective):
    """Cross-entropy of class-index targets [B, T] (or [B, T, 1]) under output logits."""

    name = "categorical_nll"
    classes: int | None = None

    def output_size(self, target_size: int) -> int:
        if self.classes is None:
            raise ValueError(
                "categorical_nll: the number of classes is not known; the task must "
                "give `classes` in its TaskData"
            )
        return self.classes

    def __call__(self, model, batch):
        logits = run_model(model, batch)
        target = batch["targets"]
        if target.dim() == 3:
            target = target[..., 0]
        nll = nn.functional.cross_entropy(
            logits.reshape(-1, logits.shape[-1]), target.reshape(-1).long(), reduction="none"
        ).reshape(target.shape)
        accuracy = (logits.argmax(-1) == target).float()
        return {
            "loss": masked_mean(nll, batch["mask"]),
            "accuracy": masked_mean(accuracy, batch["mask"]).detach(),
        }


OBJECTIVES: Registry[type[Objective]] = Registry("objective", group="flymimic.objectives")
"""objectives by name; a task package adds its own under the ``flymimic.objectives`` entry points"""
for _cls in (MSE, GaussianNLL, CategoricalNLL):
    OBJECTIVES.add(_cls.name, _cls)


def make_objective(name: str, **options: Any) -> Objective:
    """The objective registered as ``name``, built with ``options`` (e.g. particles=16)."""
    try:
        cls = OBJECTIVES.get(name)
    except ValueError as e:
        raise ValueError(f"objective.name: {e}") from None
    try:
        return cls(**options)
    except TypeError as e:
        raise ValueError(f"objective.options: {e}") from None


# stochastic policies: reweighted wake-sleep (IWAE, SMC), relaxed bounds, exact NLL. rws.py
# builds on Objective above and registers its objectives itself, so this import, at the end,
# works whichever of the two modules is imported first
import flymimic.train.rws  # noqa: E402, F401
