"""TensorBoard is optional: used when importable, skipped cleanly when not."""

import math
import sys
import types

import pytest

from flymimic.train import trainer as trainer_module
from flymimic.train.trainer import read_metrics, train


def test_training_without_tensorboard_skips_it_cleanly(tiny_config, tmp_path, monkeypatch):
    # None in sys.modules makes `from torch.utils.tensorboard import ...` raise ImportError,
    # as it does where the tensorboard package is not installed
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    assert trainer_module._tensorboard(tmp_path) is None
    result = train(tiny_config("train.epochs=2"), tmp_path / "run")
    assert result.status == "finished" and result.epochs == 2
    assert not (tmp_path / "run" / "tensorboard").exists()
    assert len(read_metrics(tmp_path / "run" / "metrics.csv")) == 2


class FakeWriter:
    instances: list["FakeWriter"] = []

    def __init__(self, log_dir):
        self.log_dir, self.scalars, self.closed = log_dir, [], False
        FakeWriter.instances.append(self)

    def add_scalar(self, tag, value, step):
        self.scalars.append((tag, value, step))

    def close(self):
        self.closed = True


def test_training_with_tensorboard_logs_every_epoch_row(tiny_config, tmp_path, monkeypatch):
    fake = types.ModuleType("torch.utils.tensorboard")
    fake.SummaryWriter = FakeWriter
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", fake)
    monkeypatch.setattr(FakeWriter, "instances", [])
    train(tiny_config("train.epochs=2"), tmp_path / "run")
    (writer,) = FakeWriter.instances
    assert writer.log_dir == str(tmp_path / "run" / "tensorboard") and writer.closed
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    logged = {(tag, step): value for tag, value, step in writer.scalars}
    for row in rows:
        for column in ("train_loss", "val_loss", "lr"):
            value = logged[(column, int(row["step"]))]
            assert math.isclose(value, row[column], rel_tol=1e-9)


class BrokenInstall:
    """A meta-path finder for which importing torch.utils.tensorboard fails as a mismatched
    tensorboard/protobuf installation does (not with ImportError)."""

    def find_spec(self, name, path=None, target=None):
        if name == "torch.utils.tensorboard":
            raise AttributeError("module 'google.protobuf' has no attribute 'internal'")
        return None


def test_a_broken_tensorboard_install_warns_and_training_goes_on(
    tiny_config, tmp_path, monkeypatch
):
    monkeypatch.delitem(sys.modules, "torch.utils.tensorboard", raising=False)
    monkeypatch.setattr(sys, "meta_path", [BrokenInstall(), *sys.meta_path])
    with pytest.warns(UserWarning, match="TensorBoard logging is off.*protobuf"):
        result = train(tiny_config("train.epochs=1"), tmp_path / "run")
    assert result.status == "finished" and not (tmp_path / "run" / "tensorboard").exists()
