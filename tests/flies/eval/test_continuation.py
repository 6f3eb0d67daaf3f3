"""Closed-loop continuation (section 3.2): seeding, divergence, determinism, batching."""

import numpy as np
import pytest
import torch

from flymimic.flies.eval.continuation import Continuation, continue_tracks
from flymimic.flies.eval.figures import draw_continuation
from flymimic.flies.policies.loading import actor_for
from flymimic.flies.policies.reference import ReferenceActor
from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.dish_world import DishWorld
from flymimic.flies.world.state import FlyState
from tests.flies.policies.models import tiny

S, T = 12, 25


@pytest.fixture(scope="module")
def rec():
    return simulate(3, 60, seed=3)


def actors():
    return [actor_for(tiny(k)) for k in ("vrnn", "srnn", "gru")] + [ReferenceActor()]


def run(actor, rec, seed=0, samples=3, steps=T):
    return continue_tracks(
        actor,
        rec.state,
        rec.perception,
        rec.action,
        rec.clipped,
        S,
        steps,
        samples=samples,
        seed=seed,
    )


@pytest.mark.parametrize("actor", actors(), ids=lambda a: a.name)
def test_seed_steps_are_the_data_then_the_rollout_diverges(actor, rec):
    c = run(actor, rec)
    A, F = rec.state.shape[:2]
    assert c.state.shape == (A, 3, F, S + T + 1, 9)
    np.testing.assert_array_equal(
        c.state[:, :, :, : S + 1],
        np.broadcast_to(rec.state[:, None, :, : S + 1], (A, 3, F, S + 1, 9)),
    )
    np.testing.assert_array_equal(
        c.action[:, :, :, :S], np.broadcast_to(rec.action[:, None, :, :S], (A, 3, F, S, 9))
    )
    # after the seed the samples differ from the data and from one another
    assert not np.allclose(c.state[:, 0, :, S + 1 :], rec.state[:, :, S + 1 : S + T + 1])
    assert not np.allclose(c.state[:, 0, :, -1], c.state[:, 1, :, -1])
    # the world kept every fly in the dish
    r = np.hypot(c.state[..., 0], c.state[..., 1])
    assert r.max() <= 65.0 - 1.0 + 1e-9


@pytest.mark.parametrize("actor", actors(), ids=lambda a: a.name)
def test_same_seed_same_rollout(actor, rec):
    a, b, other = run(actor, rec, seed=5), run(actor, rec, seed=5), run(actor, rec, seed=6)
    np.testing.assert_array_equal(a.state, b.state)
    assert not np.allclose(a.state[..., S + 1 :, :], other.state[..., S + 1 :, :])


def test_batched_world_equals_a_loop_over_arenas_and_samples(rec):
    # replaying the batched rollout's actions one dish at a time gives the same tracks: the
    # (arena, sample, fly) bookkeeping mixes no rows
    c = run(actor_for(tiny("vrnn")), rec, samples=2)
    A, M = c.state.shape[:2]
    for a in range(A):
        for m in range(M):
            world = DishWorld()
            start = torch.as_tensor(c.state[a, m, :, S][None])
            world.reset(0, state=FlyState.from_stacked(start))
            for t in range(S, S + T):
                world.step(torch.as_tensor(c.action[a, m, :, t][None]))
                np.testing.assert_allclose(
                    world.state.stack()[0].numpy(), c.state[a, m, :, t + 1], rtol=0, atol=1e-9
                )


def test_policy_rows_are_independent_batched_equals_looped(rec):
    # a deterministic-in-distribution check of the policy side: each arena alone, seeded the
    # same, gives a continuation from the same seed state and the same policy state
    actor = actor_for(tiny("gru"))
    both = run(actor, rec, samples=1, steps=0)
    for a in range(rec.state.shape[0]):
        one = continue_tracks(
            actor,
            rec.state[a : a + 1],
            rec.perception[a : a + 1],
            rec.action[a : a + 1],
            rec.clipped[a : a + 1],
            S,
            0,
        )
        np.testing.assert_array_equal(one.state[0], both.state[a])
    x = torch.as_tensor(rec.perception[:, :, :S]).flatten(0, 1)
    y = torch.as_tensor(rec.action[:, :, :S]).flatten(0, 1)
    obs = ~torch.as_tensor(rec.clipped[:, :, :S]).flatten(0, 1)
    g = torch.Generator().manual_seed(0)
    batched = actor.seed(x, y, obs, 1, g)
    for r in range(x.shape[0]):
        looped = actor.seed(x[r : r + 1], y[r : r + 1], obs[r : r + 1], 1, g)
        torch.testing.assert_close(looped, batched[r : r + 1], rtol=1e-5, atol=1e-6)


def test_save_load_and_figure(rec, tmp_path):
    c = run(ReferenceActor(), rec, samples=2)
    c2 = Continuation.load(c.save(tmp_path / "tracks.npz"))
    np.testing.assert_array_equal(c.state, c2.state)
    assert c2.seed_steps == S and c2.meta["policy"] == "reference"
    png = draw_continuation(c, tmp_path / "c.png")
    assert png.stat().st_size > 1000
