"""Actors around trained models: which actor a model gets, and how VRNN-PI is seeded."""

import pytest
import torch

from flymimic.flies.policies.learned import GaussianActor, SRNNActor, VRNNActor
from flymimic.flies.policies.loading import actor_for
from flymimic.flies.reference.simulate import simulate
from flymimic.nn import build
from tests.flies.policies.models import tiny

S = 12


@pytest.fixture(scope="module")
def rec():
    return simulate(3, 60, seed=3)


def test_actor_for_picks_the_right_actor():
    assert isinstance(actor_for(tiny("vrnn")), VRNNActor)
    assert isinstance(actor_for(tiny("srnn")), SRNNActor)
    assert isinstance(actor_for(tiny("gru")), GaussianActor)
    with pytest.raises(ValueError, match="Gaussian head"):
        actor_for(build("gru", 151, 9, units=4))


def test_vrnn_seed_filters_one_particle_per_sample(rec):
    actor = actor_for(tiny("vrnn"))
    x = torch.as_tensor(rec.perception[:, :, :S]).flatten(0, 1)
    y = torch.as_tensor(rec.action[:, :, :S]).flatten(0, 1)
    state = actor.seed(
        x, y, torch.ones(x.shape[:2], dtype=torch.bool), 4, torch.Generator().manual_seed(0)
    )
    assert state.z.shape[0] == x.shape[0] * 4
    # the filtered state carries the last true action into the first sampled step
    torch.testing.assert_close(state.y[::4], y[:, -1].float())


@pytest.mark.parametrize(
    "variant",
    [{"proposal": "paper"}, {"latent_coupling": "conditional"}],
    ids=["paper-proposal", "conditional-latent"],
)
def test_vrnn_variants_seed_and_score_through_the_actor(rec, variant):
    """Seeding filters through either proposal and either latent; the likelihood is the
    model's SMC estimate plus the normalisation's Jacobian (here none: it is the identity)."""
    actor = actor_for(tiny("vrnn", **variant))
    x = torch.as_tensor(rec.perception[:, :, :S]).flatten(0, 1)
    y = torch.as_tensor(rec.action[:, :, :S]).flatten(0, 1)
    observed = torch.ones(x.shape[:2], dtype=torch.bool)
    state = actor.seed(x, y, observed, 3, torch.Generator().manual_seed(0))
    assert state.z.shape == (x.shape[0] * 3, actor.model.latent.size)
    torch.testing.assert_close(state.y[::3], y[:, -1].float())
    log_p = actor.log_prob(x, y, observed, torch.Generator().manual_seed(1))
    with torch.no_grad():
        direct = actor.model.bound(
            x.float(),
            y.float(),
            particles=actor.particles,
            resample=actor.resample,
            mask=observed,
            generator=torch.Generator().manual_seed(1),
        ).log_marginal
    torch.testing.assert_close(log_p, direct.double())
    assert torch.isfinite(log_p).all()
