import numpy as np
import pytest
import torch

from flymimic.train.data import (
    Episode,
    EpochBatchSampler,
    LazyFrames,
    Normaliser,
    WindowDataset,
    slice_episodes,
    split_episodes,
    window_starts,
)
from flymimic.train.objectives import MSE


def ramp(n, features=1):
    x = np.arange(n, dtype=np.float32)[:, None].repeat(features, 1)
    return Episode(x, x * 10, meta={"id": f"ramp{n}"})


def test_window_starts_match_table_4_4_defaults_by_hand():
    # length 64, shift 16, stride 1 over 100 frames: windows at 0, 16, 32 (48 + 64 > 100)
    assert window_starts(100, 64, 16, 1) == [0, 16, 32]
    assert window_starts(64, 64, 16, 1) == [0]
    assert window_starts(63, 64, 16, 1) == []


def test_strided_windows_hold_the_hand_computed_frames():
    # window 4, shift 3, stride 2 spans 7 frames: starts 0, 3, 6, 9, 12 in 20 frames
    ds = WindowDataset([ramp(20)], window=4, shift=3, stride=2)
    assert [w.start for w in ds.windows] == [0, 3, 6, 9, 12]
    item = ds[1]
    assert item["inputs"][:, 0].tolist() == [3, 5, 7, 9]
    assert item["targets"][:, 0].tolist() == [30, 50, 70, 90]
    assert item["mask"].tolist() == [1, 1, 1, 1]


def test_short_episode_is_padded_with_a_mask_or_dropped_or_refused():
    episodes = [ramp(5), ramp(10)]
    ds = WindowDataset(episodes, window=8, shift=8, stride=1, short_episodes="pad")
    assert ds.report.padded == 1 and len(ds) == 2
    item = ds[0]
    assert item["mask"].tolist() == [1] * 5 + [0] * 3
    assert item["inputs"][:, 0].tolist() == [0, 1, 2, 3, 4, 0, 0, 0]
    _, report = slice_episodes(episodes, 8, 8, 1, "drop")
    assert (report.windows, report.dropped) == (1, 1)
    with pytest.raises(ValueError, match="ramp5.*5 frames"):
        slice_episodes(episodes, 8, 8, 1, "error")


def test_masked_loss_ignores_padding():
    ds = WindowDataset([ramp(5)], window=8, shift=8, stride=1)
    batch = {k: v.unsqueeze(0) for k, v in ds[0].items()}

    class Echo(torch.nn.Module):
        def forward(self, x, state=None, timespans=None):
            return x * 10 + 1.0, None  # off by one on every frame

    assert float(MSE()(Echo(), batch)["loss"]) == pytest.approx(1.0)
    batch["targets"][0, 5:] = 1e6  # garbage on padded frames changes nothing
    assert float(MSE()(Echo(), batch)["loss"]) == pytest.approx(1.0)


def test_split_is_by_episode_and_train_only_sources_never_validate():
    sources = {
        "demos": [ramp(30 + i) for i in range(40)],
        "synthetic": [ramp(100 + i) for i in range(10)],
    }
    train, val = split_episodes(sources, 0.05, train_only=["synthetic"], seed=3)
    assert len(val) == 2 and len(train) == 48  # 5 % of the 40 splittable episodes
    assert not {id(e) for e in train} & {id(e) for e in val}
    assert all(e.meta["source"] == "demos" for e in val)
    with pytest.raises(ValueError, match="unknown source.*nope"):
        split_episodes(sources, 0.05, train_only=["nope"])


def test_validation_only_sources_all_validate_and_never_train():
    sources = {"train": [ramp(30 + i) for i in range(8)], "val": [ramp(50 + i) for i in range(3)]}
    train, val = split_episodes(sources, 0.0, validation_only=["val"])
    assert [len(e) for e in val] == [50, 51, 52] and len(train) == 8
    train, val = split_episodes(sources, 0.25, validation_only=["val"], seed=1)
    assert len(train) == 6 and sum(e.meta["source"] == "val" for e in val) == 3 and len(val) == 5
    with pytest.raises(ValueError, match="validation_sources: unknown source.*nope"):
        split_episodes(sources, 0.0, validation_only=["nope"])
    with pytest.raises(ValueError, match="both train-only and validation-only"):
        split_episodes(sources, 0.0, train_only=["val"], validation_only=["val"])


def test_normaliser_statistics_come_from_the_given_episodes():
    n = Normaliser.fit([ramp(4, 2), ramp(2, 2)], inputs=True, targets=True)
    frames = np.array([0, 1, 2, 3, 0, 1], dtype=np.float64)
    assert n.input_mean == pytest.approx([frames.mean()] * 2)
    assert n.input_std == pytest.approx([frames.std()] * 2)
    assert n.target_mean == pytest.approx([10 * frames.mean()] * 2)
    x = np.array([[frames.mean(), frames.mean() + frames.std()]], dtype=np.float32)
    assert n.normalise_inputs(x) == pytest.approx(np.array([[0.0, 1.0]]), abs=1e-6)


def test_lazy_frames_are_read_only_for_the_requested_window():
    reads = []

    def read(path):
        reads.append(path)
        return np.full((2, 2, 3), int(path), dtype=np.uint8)

    frames = LazyFrames([str(i) for i in range(30)], read)
    ds = WindowDataset([Episode(frames, np.zeros((30, 4), np.float32))], 4, 4, 1)
    item = ds[2]
    assert reads == ["8", "9", "10", "11"]
    assert item["inputs"].shape == (4, 2, 2, 3) and float(item["inputs"][0, 0, 0, 0]) == 8


def test_batch_order_is_a_function_of_seed_and_epoch_and_skip_resumes_it():
    full = list(EpochBatchSampler(10, 3, True, seed=1, epoch=2))
    assert sorted(sum(full, [])) == list(range(10))
    assert list(EpochBatchSampler(10, 3, True, seed=1, epoch=2, skip=2)) == full[2:]
    assert list(EpochBatchSampler(10, 3, True, seed=1, epoch=3)) != full
