"""Training on recordings in the thesis's layout: which runs fine-tune, synthetic folders that
never validate, the root label statistics, the channel order; and the tiny profile end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from flymimic.cli import main
from flymimic.drone.learn import training
from flymimic.drone.learn.task import ResizedFrameReader, drone_task
from flymimic.drone.learn.training import TrainingSpec
from flymimic.drone.policies.learned import load_policy
from flymimic.train.trainer import prepare_data, read_run_config
from tests.cli_errors import assert_one_line_error
from tests.drone.data.thesis_layout import MEANS, RECORDED, STDS, thesis_dataset

STATS = {"means": MEANS, "stds": STDS}
PROG = "flymimic drone train"


def _names(episodes):
    return sorted(e.meta["id"].rsplit("/", 1)[-1] for e in episodes)


def test_numbered_folders_are_synthetic_and_globs_choose_the_finetuning_runs(tmp_path):
    thesis_dataset(tmp_path)
    task = drone_task(str(tmp_path), synthetic_from_data=True, height=36, width=64)
    assert _names(task.sources["recorded"]) == sorted(RECORDED)
    assert _names(task.sources["synthetic"]) == ["0", "1"]
    assert all(e.meta["synthetic"] for e in task.sources["synthetic"])
    fine = drone_task(
        str(tmp_path), synthetic_from_data=True, finetune_runs=["*_0", "1"], height=36, width=64
    )
    assert _names(fine.sources["recorded"]) == [RECORDED[0]]
    assert _names(fine.sources["synthetic"]) == ["1"]
    # without the option, the numbered folders are in neither source
    assert set(drone_task(str(tmp_path), height=36, width=64).sources) == {"recorded"}


def test_a_synthetic_folder_given_explicitly_needs_no_meta(tmp_path):
    thesis_dataset(tmp_path / "syn", synthetic=0, stats=False)  # any names, no meta.json
    thesis_dataset(tmp_path / "data", synthetic=0)
    task = drone_task(str(tmp_path / "data"), str(tmp_path / "syn"), height=36, width=64)
    assert _names(task.sources["synthetic"]) == sorted(RECORDED)


def test_root_stats_normalise_every_source(tmp_path):
    labels = thesis_dataset(tmp_path)
    task = drone_task(
        str(tmp_path), synthetic_from_data=True, label_stats=STATS, height=36, width=64
    )
    for ep in task.sources["recorded"] + task.sources["synthetic"]:
        raw = labels[ep.meta["id"].rsplit("/", 1)[-1]]
        np.testing.assert_allclose(ep.targets, (raw - MEANS) / np.array(STDS), atol=1e-5)
    with pytest.raises(ValueError, match=r"data.options.label_stats: expected \{means"):
        drone_task(str(tmp_path), label_stats={"means": MEANS, "stds": [1, 1, 0, 1]})


def test_reverse_channels_reverses_what_the_model_sees(tmp_path):
    thesis_dataset(tmp_path, synthetic=0, stats=False)
    frame = tmp_path / RECORDED[0] / "000000.png"
    plain, reversed_ = (ResizedFrameReader(36, 64, True, r)(frame) for r in (False, True))
    np.testing.assert_allclose(reversed_, plain[..., ::-1])  # the cache keeps them apart
    task = drone_task(str(tmp_path), reverse_channels=True, height=36, width=64)
    assert np.asarray(task.sources["recorded"][0].inputs[0:1])[..., 2].mean() > 150


@pytest.mark.slow
def test_thesis_layout_trains_with_its_stats_and_synthetic_folders_never_validate(tmp_path):
    data, out = tmp_path / "data", tmp_path / "policy"
    thesis_dataset(data)
    spec = TrainingSpec(
        "gru",
        data,
        training.PROFILES["tiny"],
        overrides=("data.validation_split=0.5", "model.hparams.units=8"),
        finetune_runs=("*_0", "*_1", "0"),
        progress=False,
    )
    s = training.train_drone_policy(spec, out)
    assert s["label_stats"] == STATS and s["synthetic_in_data"] == 2 and s["synthetic"] is None
    assert not (out / "synthetic").exists()  # the thesis's sequences, none generated
    for phase, recorded in (("pretrain", 3), ("finetune/seed-0", 2)):
        config = read_run_config(out / phase)
        assert config.data.train_only_sources == ["synthetic"]
        assert config.data.normalise_targets is False  # the stats normalise in the task
        prepared = prepare_data(config)
        val = [w.episode for w in prepared.val_set.windows] if prepared.val_set else []
        assert val and not any(prepared.val_set.episodes[i].meta["synthetic"] for i in val)
        train_eps = prepared.train_set.episodes
        assert sum(not e.meta["synthetic"] for e in train_eps) + len(val) == recorded
    fine = yaml.safe_load((out / "finetune" / "config.yaml").read_text())["data"]["options"]
    assert fine["finetune_runs"] == ["*_0", "*_1", "0"] and "target" not in fine
    # the published policy flies in m/s and rad/s: its statistics are the data set's
    norm = json.loads((out / "checkpoints" / "best" / "normalisation.json").read_text())
    np.testing.assert_allclose(norm["target_mean"], MEANS)
    np.testing.assert_allclose(norm["target_std"], STDS)
    assert load_policy(out).std is not None


def test_composed_statistics_undo_both_normalisations():
    from flymimic.train.data import Normaliser

    fitted = Normaliser(target_mean=[0.1, -0.2, 0.0, 0.5], target_std=[2.0, 0.5, 1.0, 1.5])
    both = training.with_label_stats(fitted, STATS)
    y = np.array([[0.3, 0.1, -0.2, 0.7]])
    z = fitted.normalise_targets((y - MEANS) / np.array(STDS))
    np.testing.assert_allclose(both.denormalise_targets(z), y)


def test_our_own_recordings_keep_their_phase_options(tmp_path):
    spec = TrainingSpec("gru", tmp_path, training.PROFILES["tiny"], progress=False)
    options = training._phase(spec, tmp_path / "o", "finetune", tmp_path / "s", 1, 1).data.options
    assert options == {
        "data": str(tmp_path),
        "target": "red_camping_chair",
        "height": 64,
        "width": 96,
        "cache": True,
        "synthetic": str(tmp_path / "s"),
    }


def _train(tmp_path, *flags):
    argv = ["drone", "train", "--model", "gru", "--profile", "tiny", "--data", str(tmp_path)]
    return main([*argv, "--out", str(tmp_path / "p"), *flags, "train.progress=false"])


def test_real_runs_without_a_finetuning_choice_are_one_clear_error(tmp_path, capsys):
    thesis_dataset(tmp_path, length=2)
    assert _train(tmp_path) == 2
    assert_one_line_error(capsys, PROG, r"no recorded run's meta.json names target .*--fin")
    file = tmp_path / "chair.json"
    file.write_text(json.dumps({"finetune": ["chair_*"]}))
    assert _train(tmp_path, "--dataset", str(file)) == 2
    assert_one_line_error(capsys, PROG, r"chair.json: finetune: 'chair_\*' .* matches no run")
    assert _train(tmp_path, "--dataset", str(file), "--finetune-runs", "*_0") == 2
    assert_one_line_error(capsys, PROG, r"--finetune-runs and --dataset both")


def test_train_subcommand_on_a_thesis_folder_with_a_dataset_file(tmp_path):
    thesis_dataset(tmp_path)
    file = tmp_path / "chair.json"
    file.write_text(json.dumps({"finetune": ["*_0", "1"], "reverse_channels": True}))
    assert _train(tmp_path, "--dataset", str(file), "--model.hparams.units", "8") == 0
    fine = yaml.safe_load((tmp_path / "p" / "finetune" / "config.yaml").read_text())
    assert fine["data"]["options"]["reverse_channels"] is True
    assert fine["data"]["options"]["synthetic_from_data"] is True
