"""A run folder written before the drone package was split into subpackages (its config.yaml
names the task ``flymimic.drone.task:drone_task``) still flies, resumes and fine-tunes.

The fixture ``tests/fixtures/runs/drone_premove`` was trained by flymimic at e134926 (the last
flat layout): ``flymimic drone train --model cfc --profile quick --seeds 1 --no-pretrain
--epochs 1 --finetune-epochs 1 model.hparams.head.features=4 model.hparams.units=8
train.steps=2``; it is its fine-tuning run ``finetune/seed-0``, the ``best`` checkpoint without its
optimiser state.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from flymimic.cli import main
from flymimic.drone.data.recording import write_run
from flymimic.drone.policies.learned import load_policy

FIXTURE = Path(__file__).parents[1] / "fixtures" / "runs" / "drone_premove"


def _recorded(root: Path) -> None:
    """A long run, its red-chair slice and one synthetic run, in the recorded layout."""
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (40, 144, 256, 3), dtype=np.uint8)
    write_run(root / "data" / "run_0", frames, rng.normal(size=(40, 4)), times=np.arange(40) * 0.1)
    write_run(
        root / "data" / "run_0_red_camping_chair",
        frames[:20],
        rng.normal(size=(20, 4)),
        times=np.arange(20) * 0.1,
        meta={"target": "red_camping_chair", "slice_of": "run_0"},
    )
    write_run(
        root / "syn" / "syn_0",
        frames[:30],
        np.zeros((30, 4)),
        meta={"synthetic": True, "target": "red_camping_chair"},
    )


def test_the_fixture_names_the_old_task_path():
    config = yaml.safe_load((FIXTURE / "config.yaml").read_text())
    assert config["data"]["task"] == "flymimic.drone.task:drone_task"


def test_a_premove_policy_loads_and_flies(tmp_path):
    policy = load_policy(FIXTURE)
    frame = np.zeros((144, 256, 3), dtype=np.uint8)
    policy.reset()
    assert np.isfinite(policy.act(frame, 0.1)).all()
    out = tmp_path / "fly"
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                str(FIXTURE),
                "--env",
                "training_woods",
                "--flights",
                "1",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads((out / "summary.json").read_text())["flights"] == 1


@pytest.mark.slow  # a drone training resumed, ~2 s: CI runs it after the default suite
def test_a_premove_run_resumes_and_fine_tunes(tmp_path):
    _recorded(tmp_path)
    shutil.copytree(FIXTURE, tmp_path / "runs" / "old")
    data = [f"data.options.data={tmp_path / 'data'}", f"data.options.synthetic={tmp_path / 'syn'}"]
    assert (
        main(
            [
                "train",
                "defaults",
                "--resume",
                "--runs",
                str(tmp_path / "runs"),
                "--name",
                "old",
                "train.steps=4",
                *data,
            ]
        )
        == 0
    )
    resumed = json.loads((tmp_path / "runs" / "old" / "summary.json").read_text())
    assert resumed["step"] == 4
    assert (
        main(
            [
                "train",
                str(FIXTURE / "config.yaml"),
                "--runs",
                str(tmp_path / "runs"),
                "--name",
                "tuned",
                f"model.hparams.init_from={FIXTURE}",
                "train.steps=2",
                *data,
            ]
        )
        == 0
    )
    assert (tmp_path / "runs" / "tuned" / "checkpoints" / "last" / "model.safetensors").is_file()
