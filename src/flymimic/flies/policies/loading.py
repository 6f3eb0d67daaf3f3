"""Which actor a command evaluates: a trained run folder or checkpoint, or the dataset's own
reference fly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from flymimic.flies.policies.actor import Actor
from flymimic.flies.policies.learned import GaussianActor, SRNNActor, VRNNActor
from flymimic.flies.policies.reference import reference_actor


def actor_for(model: torch.nn.Module, normaliser: Any = None, particles: int = 256) -> Actor:
    """The actor of a trained model: vrnn, srnn, or a zoo model with a Gaussian head."""
    name = getattr(model, "name", "")
    if name == "vrnn":
        return VRNNActor(model, normaliser, particles=particles)
    if name == "srnn":
        return SRNNActor(model, normaliser)
    if getattr(model, "output_size", None) == 18:
        return GaussianActor(model, normaliser)
    raise ValueError(
        f"model {name!r} has {getattr(model, 'output_size', '?')} outputs; a "
        "deterministic model needs a Gaussian head (18 = [mean | log variance] "
        "of the 9 actions, objective gaussian_nll) to be sampled and scored"
    )


def actor_from_run(run: str | Path, particles: int = 256) -> Actor:
    """Load a run folder (or checkpoint) with ``flymimic.train.load_trained``; wrap it."""
    from flymimic.train import load_trained

    trained = load_trained(run)
    return actor_for(trained.model, trained.normaliser, particles=particles)


def load_actor(model: str, meta: dict[str, Any], particles: int = 256) -> Actor:
    """``model`` is a run folder or checkpoint, or ``reference`` for the reference fly of the
    dataset whose ``meta`` is given."""
    if model == "reference":
        actor = reference_actor(meta)
        if actor is None:
            raise ValueError("--model reference needs a simulated dataset (meta has no behaviour)")
        return actor
    return actor_from_run(model, particles=particles)
