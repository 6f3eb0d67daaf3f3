"""The flies training task: a dataset file's windows as trainer episodes."""

import numpy as np
import pytest
import torch

from flymimic.flies.data.dataset import read_windows, sequences_from_recording, write_dataset
from flymimic.flies.data.task import flies_task
from flymimic.flies.reference.simulate import simulate
from flymimic.train.tasks import load_task, resolve_task


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    rec = simulate(6, 130, seed=3)
    path = tmp_path_factory.mktemp("task") / "flies.h5"
    write_dataset(path, sequences_from_recording(rec), rec.meta, window=60, seed=0)
    return path


def test_flies_is_a_registered_task_name():
    assert resolve_task("flies") is flies_task


def test_episodes_are_the_windows_perception_then_actions(data):
    task = load_task("flies", {"path": str(data), "split": "train"})
    windows, index, _ = read_windows(data, "train")
    episodes = task.sources["demonstrations"]
    assert (task.input_size, task.target_size, task.classes) == (151, 9, None)
    assert len(episodes) == len(windows) == len(index)
    np.testing.assert_array_equal(episodes[0].inputs, windows[0, :, :151])
    np.testing.assert_array_equal(episodes[-1].targets, windows[-1, :, 151:])
    assert (
        len(load_task("flies", {"path": str(data), "max_episodes": 2}).sources["demonstrations"])
        == 2
    )


def test_the_val_split_validates_a_run_and_never_trains_it(data, tmp_path):
    from flymimic.train.config import RunConfig, from_dict
    from flymimic.train.trainer import prepare_data

    task = flies_task(str(data), validation_split="val")
    val, _, _ = read_windows(data, "val")
    assert len(task.sources["validation"]) == len(val) > 0
    np.testing.assert_array_equal(task.sources["validation"][0].inputs, val[0, :, :151])
    config = from_dict(
        RunConfig,
        {
            "model": {"name": "gru"},
            "data": {
                "task": "flies",
                "options": {"path": str(data), "validation_split": "val"},
                "window": 60,
                "shift": 60,
                "validation_split": 0.0,
                "validation_sources": ["validation"],
            },
            "train": {"select_by": "val"},
        },
    )
    prepared = prepare_data(config)
    assert len(prepared.val_set) == len(val)
    assert len(prepared.train_set) == len(read_windows(data, "train")[0])
    with pytest.raises(ValueError, match="'train' is the training split"):
        flies_task(str(data), validation_split="train")


def test_bad_options_are_refused_with_the_key(data, tmp_path):
    with pytest.raises(ValueError, match="data.options.path"):
        flies_task(str(tmp_path / "missing.h5"))
    with pytest.raises(ValueError, match="data.options.frames"):
        load_task("flies", {"path": str(data), "frames": 3})
    with pytest.raises(ValueError, match="split"):
        flies_task(str(data), split="everything")


def test_flymimic_train_trains_a_fly_policy_from_a_dataset_file(data, tmp_path):
    from flymimic.flies.policies.learned import GaussianActor
    from flymimic.flies.policies.loading import actor_from_run
    from flymimic.train.config import RunConfig, from_dict
    from flymimic.train.trainer import train

    config = from_dict(
        RunConfig,
        {
            "name": "gru",
            "model": {"name": "gru", "hparams": {"units": 8}},
            "data": {
                "task": "flies",
                "options": {"path": str(data), "split": "train"},
                "window": 60,
                "shift": 60,
                "validation_split": 0.0,
                "normalise_targets": True,
                "batch_size": 8,
            },
            "objective": {"name": "gaussian_nll"},
            "train": {"epochs": 2, "lr": 1e-2, "progress": False, "threads": 1},
        },
    )
    torch.manual_seed(0)
    result = train(config, tmp_path / "gru")
    assert result.status == "finished"
    actor = actor_from_run(tmp_path / "gru")
    assert isinstance(actor, GaussianActor)
    assert actor.normaliser.target_std is not None and len(actor.normaliser.target_std) == 9
