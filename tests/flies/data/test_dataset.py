from __future__ import annotations

import numpy as np
import pytest

from flymimic.flies.data.dataset import (
    read_dataset,
    read_meta,
    read_windows,
    sequences_from_recording,
    window_shapes,
    write_dataset,
)
from flymimic.flies.reference.simulate import simulate


@pytest.fixture(scope="module")
def rec():
    return simulate(n_arenas=10, n_steps=420, seed=1)


def test_windows_align_perception_and_action_and_split_by_arena(rec, tmp_path):
    p = tmp_path / "d.h5"
    counts = write_dataset(p, sequences_from_recording(rec), rec.meta, seed=0)
    assert sum(counts.values()) == 10 * 2 * 2  # 2 windows of 200 per fly per arena
    seen_arenas = {}
    shapes = window_shapes(p)
    for split in ("train", "val", "test"):
        w, idx, clip = read_windows(p, split)
        assert w.shape[1:] == (200, 160) and clip.shape == w.shape[:2]
        assert shapes[split] == w.shape and counts[split] == w.shape[0]
        for row, (i, f, t0) in zip(w, idx, strict=True):
            np.testing.assert_allclose(row[:, :151], rec.perception[i, f, t0 : t0 + 200], rtol=1e-6)
            np.testing.assert_allclose(row[:, 151:], rec.action[i, f, t0 : t0 + 200], rtol=1e-6)
        # fly 1 / fly 2 balance
        assert (idx[:, 1] == 0).sum() == (idx[:, 1] == 1).sum()
        seen_arenas[split] = set(rec.arena_id[idx[:, 0]].tolist())
    assert not seen_arenas["train"] & seen_arenas["val"]
    assert not seen_arenas["train"] & seen_arenas["test"]
    assert not seen_arenas["val"] & seen_arenas["test"]
    meta = read_meta(p)
    assert meta["preset"] == "default" and meta["seed"] == 1 and meta["fps"] == 30.0
    assert meta["units"] == "px" and meta["arena_radius"] == 65.0
    seqs, _ = read_dataset(p)
    np.testing.assert_array_equal(seqs[3].state, rec.state[3])
    np.testing.assert_array_equal(seqs[3].mode, rec.mode[3])


def test_existing_output_is_not_overwritten(rec, tmp_path):
    p = tmp_path / "d.h5"
    p.write_text("precious")
    with pytest.raises(FileExistsError, match="d.h5"):
        write_dataset(p, sequences_from_recording(rec), rec.meta)
    assert p.read_text() == "precious"


def test_a_foreign_hdf5_is_rejected_by_name(tmp_path):
    import h5py

    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as h:
        h["x"] = 1
    with pytest.raises(ValueError, match="other.h5.*format"):
        read_dataset(p)
