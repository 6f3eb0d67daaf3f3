"""DataLoader workers: the same batches, and so the same training, with 0 and 2 workers, and
lazily loaded image episodes read window by window inside the workers."""

import os

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import load_file

from flymimic.train.data import Episode, LazyFrames, WindowDataset, make_loader
from flymimic.train.tasks import TaskData
from flymimic.train.trainer import prepare_data, read_metrics, train


def batches(dataset, workers, **kwargs):
    return list(make_loader(dataset, 8, num_workers=workers, **kwargs))


def assert_same_batches(a, b):
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k].dtype == y[k].dtype and torch.equal(x[k], y[k]), k


@pytest.mark.parametrize(
    "kwargs", [dict(shuffle=True, seed=3, epoch=1, skip=1), dict(shuffle=False)]
)
def test_batches_are_the_same_with_0_and_2_workers(tiny_config, kwargs):
    train_set = prepare_data(tiny_config()).train_set
    assert len(train_set) > 16  # several batches, so both workers serve some
    assert_same_batches(batches(train_set, 0, **kwargs), batches(train_set, 2, **kwargs))


def test_training_is_the_same_with_0_and_2_workers(tiny_config, tmp_path):
    # dropout is on (tiny config): workers must not draw from the model's RNG either
    runs = {
        w: train(tiny_config("train.epochs=2", f"data.num_workers={w}"), tmp_path / f"w{w}")
        for w in (0, 2)
    }
    weights = {
        w: load_file(str(tmp_path / f"w{w}" / "checkpoints" / "last" / "model.safetensors"))
        for w in runs
    }
    assert weights[0].keys() == weights[2].keys()
    for k in weights[0]:
        assert torch.equal(weights[0][k], weights[2][k]), k
    metrics = {w: read_metrics(tmp_path / f"w{w}" / "metrics.csv") for w in runs}
    for column in ("train_loss", "val_loss"):
        assert [r[column] for r in metrics[0]] == [r[column] for r in metrics[2]]


class LoggedRead:
    """Reads a frame file and appends "pid path" to a log (a plain class: picklable, so it
    works under any multiprocessing start method)."""

    def __init__(self, log):
        self.log = str(log)

    def __call__(self, path):
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()} {path}\n")
        if str(path).endswith(".png"):
            return np.asarray(Image.open(path))
        return np.load(path)

    def reads(self):
        if not os.path.exists(self.log):
            return []
        with open(self.log) as f:
            return [line.split(" ", 1) for line in f.read().splitlines()]


def image_episodes(folder, read, lengths=(13, 9, 6)):
    """Episodes of 2x3 RGB PNG frames whose pixels all hold (episode * 50 + frame)."""
    episodes = []
    for e, n in enumerate(lengths):
        paths = []
        for t in range(n):
            path = folder / f"ep{e}_{t:03d}.png"
            Image.fromarray(np.full((2, 3, 3), e * 50 + t, np.uint8)).save(path)
            paths.append(path)
        targets = np.arange(n, dtype=np.float32)[:, None] + 100 * e
        episodes.append(Episode(LazyFrames(paths, read), targets, meta={"id": f"ep{e}"}))
    return episodes


def test_lazy_image_episodes_are_read_window_by_window_in_the_workers(tmp_path):
    read = LoggedRead(tmp_path / "reads.log")
    episodes = image_episodes(tmp_path, read)
    dataset = WindowDataset(episodes, window=4, shift=3, stride=1)  # ep2 (6 frames): one window
    assert read.reads() == []  # nothing is read up front

    two = batches(dataset, 2, shuffle=True, seed=1)
    reads = read.reads()
    assert reads and all(int(pid) != os.getpid() for pid, _ in reads)  # only in the workers
    # each window read exactly its own frames: no episode was loaded whole
    expected = sorted(
        f"{dataset.episodes[w.episode].inputs.paths[w.start + j]}"
        for w in dataset.windows
        for j in range(4)
    )
    assert sorted(path for _, path in reads) == expected

    assert_same_batches(batches(dataset, 0, shuffle=True, seed=1), two)
    seen = 0
    for batch in two:
        assert batch["inputs"].shape[1:] == (4, 2, 3, 3)
        for x, y in zip(batch["inputs"], batch["targets"], strict=True):
            episode, first = divmod(int(y[0, 0]), 100)
            assert torch.equal(x[:, 0, 0, 0], torch.arange(first, first + 4) + 50.0 * episode)
            seen += 1
    assert seen == len(dataset)


def vector_task(folder, read, episodes=10, length=24):
    """A task whose inputs are lazily read 3-feature frames (one .npy file each)."""
    rng = np.random.default_rng(0)
    out = []
    for e in range(episodes):
        x = rng.normal(size=(length, 3)).astype(np.float32)
        paths = []
        for t in range(length):
            paths.append(folder / f"v{e}_{t:03d}.npy")
            np.save(paths[-1], x[t])
        out.append(Episode(LazyFrames(paths, read), x[:, :1].cumsum(0) * 0.1, meta={"id": f"v{e}"}))
    return TaskData(sources={"demonstrations": out}, input_size=3, target_size=1)


def test_training_on_lazy_episodes_through_workers(tiny_config, tmp_path):
    (tmp_path / "frames").mkdir()
    read = LoggedRead(tmp_path / "reads.log")
    task = vector_task(tmp_path / "frames", read)
    overrides = ("train.epochs=1", "data.normalise_inputs=false")
    two = train(tiny_config(*overrides, "data.num_workers=2"), tmp_path / "w2", task=task)
    assert read.reads() and all(int(pid) != os.getpid() for pid, _ in read.reads())
    zero = train(tiny_config(*overrides), tmp_path / "w0", task=task)
    assert two.history[-1]["train_loss"] == zero.history[-1]["train_loss"]
    assert two.history[-1]["val_loss"] == zero.history[-1]["val_loss"]
    a, b = (
        load_file(str(tmp_path / r / "checkpoints" / "last" / "model.safetensors"))
        for r in ("w2", "w0")
    )
    assert all(torch.equal(a[k], b[k]) for k in a)
