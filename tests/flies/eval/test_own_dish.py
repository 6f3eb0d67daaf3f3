"""Held-out sequences of different dishes are each continued and scored in their own dish:
the world's wall is the sequence's, the order is kept, and one dish's sequences continue as
they would alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flymimic.flies.data.dataset import sequences_from_recording
from flymimic.flies.eval.continuation import continue_sequences, continue_tracks
from flymimic.flies.eval.histograms import feature_values
from flymimic.flies.policies.reference import ReferenceActor
from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.arena import Arena

S, T = 10, 30


@pytest.fixture(scope="module")
def seqs():
    small, big = Arena(radius=65.0), Arena(radius=100.0)
    a = [replace(s, arena=small) for s in sequences_from_recording(simulate(2, 50, seed=3))]
    b = sequences_from_recording(simulate(1, 50, seed=4, arena=big))
    return [a[0], replace(b[0], arena=big), a[1]]


def test_each_sequence_continues_in_its_own_dish_in_its_given_order(seqs):
    c = continue_sequences(ReferenceActor(), seqs, S, T, samples=4, seed=7)
    assert c.radii == [65.0, 100.0, 65.0]
    for k, s in enumerate(seqs):
        np.testing.assert_array_equal(c.truth[k], s.state[:, : c.truth.shape[2]])
    r = np.hypot(c.state[..., S + 1 :, 0], c.state[..., S + 1 :, 1])  # [A, M, F, T]
    assert r[[0, 2]].max() <= 64.0 + 1e-9 and r[1].max() <= 99.0 + 1e-9
    assert r[1].max() > 64.0  # in the 100 px dish: where a 65 px wall would have stopped it
    alone = continue_sequences(ReferenceActor(), [seqs[0], seqs[2]], S, T, samples=4, seed=7)
    np.testing.assert_array_equal(c.state[[0, 2]], alone.state)
    one_dish = (seqs[0], seqs[2])
    stack = lambda name, n: np.stack([getattr(s, name)[:, :n] for s in one_dish])  # noqa: E731
    arrays = (stack("state", 51), stack("perception", 50), stack("action", 50))
    tracks = continue_tracks(
        ReferenceActor(), *arrays, stack("clipped", 50), S, T, 4, 7, Arena(radius=65.0)
    )
    np.testing.assert_array_equal(alone.state, tracks.state)  # one dish: as before


def test_wall_distances_are_to_each_sequences_own_wall(seqs):
    c = continue_sequences(ReferenceActor(), seqs, S, T, samples=2, seed=1)
    own = feature_values(c.state, c.radii)["dist_wall"]
    assert own.min() >= 1.0 - 1e-9  # every fly at least the margin inside its own wall
    assert feature_values(c.state, 65.0)["dist_wall"].min() < 0  # one dish for all: wrong
    with pytest.raises(ValueError, match="2 dish radii for 3 sequences"):
        feature_values(c.state, [65.0, 100.0])
