"""The reference fly as an actor: the ground-truth policy gets a row of its own in every
comparison, and its exact likelihood of held-out windows is the floor no learned model beats
in expectation.
"""

from __future__ import annotations

from typing import Any

import torch

from flymimic.flies.policies.actor import Actor
from flymimic.flies.reference.behaviour import BehaviourConfig, ReferenceFly


class ReferenceActor(Actor):
    """The reference fly as a policy: its mode posterior after the seed is filtered exactly
    (forward algorithm) and sampled; ``log_prob`` is its exact likelihood (the floor)."""

    def __init__(self, behaviour: BehaviourConfig | str = "default"):
        self.fly = ReferenceFly(behaviour)
        self.name = "reference"

    @torch.no_grad()
    def seed(self, x, y, observed, samples, generator):
        x, y = torch.as_tensor(x, dtype=torch.float64), torch.as_tensor(y, dtype=torch.float64)
        if x.shape[1] == 0:
            return None
        log_init, log_trans = self.fly.log_transitions(x)
        emit = self.fly.log_emission(x, y) * observed[..., None].to(torch.float64)
        alpha = log_init[:, 0] + emit[:, 0]
        for t in range(1, x.shape[1]):
            alpha = torch.logsumexp(alpha[..., :, None] + log_trans[:, t], dim=-2) + emit[:, t]
        logits = alpha.log_softmax(-1).repeat_interleave(samples, 0)
        u = torch.rand(logits.shape, generator=generator, dtype=torch.float64)
        return torch.argmax(logits - torch.log(-torch.log(u.clamp_min(1e-300))), dim=-1)

    @torch.no_grad()
    def act(self, x_t, state, generator):
        return self.fly.act(torch.as_tensor(x_t, dtype=torch.float64), state, generator)

    @torch.no_grad()
    def log_prob(self, x, y, observed, generator=None):
        return self.fly.log_likelihood(
            torch.as_tensor(x, dtype=torch.float64),
            torch.as_tensor(y, dtype=torch.float64),
            observed,
        )


def reference_actor(meta: dict[str, Any]) -> ReferenceActor | None:
    """The reference fly that simulated a dataset, from its ``meta``; None for real data."""
    if "behaviour" not in meta:
        return None
    return ReferenceActor(BehaviourConfig.from_dict(meta["behaviour"]))
