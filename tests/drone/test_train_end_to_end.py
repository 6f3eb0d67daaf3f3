"""The tiny end-to-end profile: collect -> synthesize -> train (Algorithm 2) -> fly."""

import argparse
import json
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml

from flymimic.cli import main
from flymimic.common.flags import read_command
from flymimic.drone.cli import register, run_train
from flymimic.drone.data.recording import write_run
from flymimic.drone.learn import training
from flymimic.drone.learn.task import DroneMSE, drone_task
from flymimic.drone.learn.training import TrainingSpec
from flymimic.drone.policies.learned import load_policy, pixel_policy_model
from flymimic.train.config import ConfigError
from flymimic.train.data import WindowDataset

TINY = training.Profile(
    height=64,
    width=96,
    epochs=1,
    finetune_epochs=1,
    seeds=2,
    batch_size=8,
    synthetic_per_run=1,
    cache=True,
)


def _runs(root, n=2, length=40):
    """Recorded-format runs: long runs, their red-chair slices, and one synthetic run."""
    rng = np.random.default_rng(0)
    for r in range(n):
        frames = rng.integers(0, 255, (length, 144, 256, 3), dtype=np.uint8)
        write_run(
            root / "data" / f"run_{r}",
            frames,
            rng.normal(size=(length, 4)),
            times=np.arange(length) * 0.1,
        )
        write_run(
            root / "data" / f"run_{r}_red_camping_chair",
            frames[:20],
            rng.normal(size=(20, 4)),
            meta={"target": "red_camping_chair", "slice_of": f"run_{r}"},
        )
    write_run(
        root / "syn" / "syn_0",
        frames[:30],
        np.zeros((30, 4)),
        meta={"synthetic": True, "target": "red_camping_chair"},
    )


def test_task_resizes_frames_and_keeps_synthetic_train_only(tmp_path):
    _runs(tmp_path)
    task = drone_task(str(tmp_path / "data"), str(tmp_path / "syn"), height=72, width=128)
    assert [len(task.sources[k]) for k in ("recorded", "synthetic")] == [4, 1]
    ep = task.sources["recorded"][0]
    assert np.asarray(ep.inputs[0:3]).shape == (3, 72, 128, 3) and ep.targets.shape == (40, 4)
    np.testing.assert_allclose(ep.timespans[1:], 0.1, atol=1e-6)
    fine = drone_task(
        str(tmp_path / "data"),
        str(tmp_path / "syn"),
        target="red_camping_chair",
        height=72,
        width=128,
    )
    assert len(fine.sources["recorded"]) == 2 and all(
        e.meta["target"] == "red_camping_chair" for e in fine.sources["recorded"]
    )


def test_augmentation_only_while_training(tmp_path):
    _runs(tmp_path)
    task = drone_task(str(tmp_path / "data"), height=64, width=96)
    batch = {
        k: v.unsqueeze(0)
        for k, v in WindowDataset(task.sources["recorded"][:1], 16, 16, 1)[0].items()
    }
    model = pixel_policy_model("lstm", 64, 96, units=8)
    seen = []
    model.head.register_forward_pre_hook(lambda m, a: seen.append(a[0].clone()))
    objective = DroneMSE()
    model.train()
    objective(model, batch)
    model.eval()
    objective(model, batch)
    frames = batch["inputs"].reshape(-1, 64, 96, 3)
    assert not torch.allclose(seen[0], frames) and torch.equal(seen[1], frames)


@pytest.mark.slow  # ~30 s, collect to fly end to end: CI runs it after the default suite
def test_collect_synthesize_train_fly(tmp_path):
    data, out = tmp_path / "data", tmp_path / "policy"
    collect = ["drone", "collect", "--flights", "2", "--out", str(data), "--renderer", "tiny"]
    assert main([*collect, "--time-per-target", "3"]) == 0  # short flights: ~30 frames per target
    # TINY: the tiny training profile with two seeds and batches of 8
    assert replace(training.PROFILES["tiny"], seeds=2, batch_size=8) == TINY
    syn = str(tmp_path / "syn")
    assert main(["drone", "synthesize", "--data", str(data), "--out", syn, "--per-run", "1"]) == 0
    train = ["drone", "train", "--model", "ncp", "--profile", "tiny", "--seeds", "2"]
    train += ["--data", str(data), "--synthetic", syn, "--out", str(out)]
    assert main([*train, "train.progress=false", "data.batch_size=8"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["finetune"]["selected_seed"] in (0, 1) and len(s["finetune"]["seeds"]) == 2
    assert np.isfinite(s["pretrain"]["train_loss"]) and np.isfinite(
        s["finetune"]["best"]["train_loss"]
    )
    fine = yaml.safe_load(
        (out / "finetune" / "config.yaml").read_text()
    )  # phase 2 starts from phase 1
    assert (
        fine["train"]["init_from"] == str(out / "pretrain")
        and fine["data"]["options"]["target"] == "red_camping_chair"
    )
    policy = load_policy(out)
    assert policy.model.head.config.height == 64 and policy.std is not None
    # fine-tuning keeps the first phase's target statistics (its outputs are in those units)
    pre = json.loads((out / "pretrain" / "checkpoints" / "best" / "normalisation.json").read_text())
    chosen = json.loads((out / "checkpoints" / "best" / "normalisation.json").read_text())
    assert chosen["target_std"] == pre["target_std"] and chosen["target_mean"] == pre["target_mean"]
    fly = tmp_path / "fly"
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                str(out),
                "--flights",
                "2",
                "--out",
                str(fly),
                "--renderer",
                "tiny",
            ]
        )
        == 0
    )
    flown = json.loads((fly / "summary.json").read_text())
    assert flown["flights"] == 2 and len(flown["per_flight"]) == 2


def test_unknown_target_is_refused(tmp_path):
    _runs(tmp_path)
    with pytest.raises(ValueError, match="no recorded slices of target 'red_bag'"):
        drone_task(str(tmp_path / "data"), target="red_bag")


@pytest.mark.slow  # ~4 s: CI runs it after the default suite
def test_head_from_trains_the_core_on_a_frozen_shared_head(tmp_path):
    _runs(tmp_path)
    data, syn = tmp_path / "data", tmp_path / "syn"
    one_seed = replace(TINY, seeds=1)
    donor = training.train_drone_policy(
        TrainingSpec("gru", data, one_seed, synthetic=syn, synthetic_target=syn, progress=False),
        tmp_path / "donor",
    )
    assert donor["head_from"] is None
    # a fresh head normalises with the training frames' statistics (at its resolution), not the
    # thesis's
    head = load_policy(tmp_path / "donor").model.head
    task = drone_task(str(data), str(syn), height=TINY.height, width=TINY.width)
    pixels = (
        np.concatenate(
            [np.asarray(e.inputs[0 : len(e.targets)]) for eps in task.sources.values() for e in eps]
        )
        / 255.0
    )
    torch.testing.assert_close(
        head.mean, torch.tensor(pixels.mean((0, 1, 2)), dtype=torch.float32), atol=0.01, rtol=0
    )
    torch.testing.assert_close(
        head.var, torch.tensor(pixels.var((0, 1, 2)), dtype=torch.float32), atol=0.002, rtol=0
    )
    s = training.train_drone_policy(
        TrainingSpec(
            "cfc",
            data,
            one_seed,
            synthetic=syn,
            synthetic_target=syn,
            progress=False,
            head_from=tmp_path / "donor",
        ),
        tmp_path / "cfc",
    )
    assert s["head_from"] == str(tmp_path / "donor")
    mine, shared = load_policy(tmp_path / "cfc").model.head.state_dict(), head.state_dict()
    assert all(torch.equal(mine[k], shared[k]) for k in shared)
    with pytest.raises(ConfigError, match="head_from"):
        training.train_drone_policy(
            TrainingSpec(
                "cfc",
                data,
                training.Profile(
                    height=72,
                    width=128,
                    epochs=1,
                    finetune_epochs=1,
                    seeds=1,
                    batch_size=8,
                    synthetic_per_run=1,
                ),
                synthetic=syn,
                synthetic_target=syn,
                progress=False,
                head_from=tmp_path / "donor",
            ),
            tmp_path / "bad",
        )


@pytest.mark.slow
def test_no_closed_loop_augmentation_trains_on_recordings_only(tmp_path):
    _runs(tmp_path)
    spec = TrainingSpec(
        "gru", tmp_path / "data", replace(TINY, seeds=1), progress=False, closed_loop=False
    )
    s = training.train_drone_policy(spec, tmp_path / "p")
    assert s["closed_loop"] is False and s["synthetic"] is None and s["synthetic_target"] is None
    assert not (tmp_path / "p" / "synthetic").exists()


def test_without_pretraining_the_target_phase_starts_from_fresh_weights(tmp_path):
    _runs(tmp_path)
    spec = TrainingSpec(
        "gru",
        tmp_path / "data",
        replace(TINY, seeds=1),
        synthetic_target=tmp_path / "syn",
        progress=False,
        pretrain=False,
    )
    s = training.train_drone_policy(spec, tmp_path / "p")
    assert (
        s["pretrain"] is None
        and s["synthetic"] is None
        and s["synthetic_target"] == str(tmp_path / "syn")
    )
    assert (
        not (tmp_path / "p" / "pretrain").exists() and not (tmp_path / "p" / "synthetic").exists()
    )
    fine = yaml.safe_load((tmp_path / "p" / "finetune" / "config.yaml").read_text())
    assert (
        fine["train"]["init_from"] is None
        and fine["data"]["options"]["target"] == "red_camping_chair"
    )
    # a fresh head, normalising with the target phase's frames
    task = drone_task(
        str(tmp_path / "data"),
        str(tmp_path / "syn"),
        target="red_camping_chair",
        height=TINY.height,
        width=TINY.width,
    )
    pixels = (
        np.concatenate(
            [np.asarray(e.inputs[0 : len(e.targets)]) for eps in task.sources.values() for e in eps]
        )
        / 255.0
    )
    torch.testing.assert_close(
        load_policy(tmp_path / "p").model.head.mean,
        torch.tensor(pixels.mean((0, 1, 2)), dtype=torch.float32),
        atol=0.01,
        rtol=0,
    )


def test_train_subcommand_passes_no_pretrain(tmp_path, capsys):
    seen = {}

    def fake(spec, out):
        seen.update(pretrain=spec.pretrain)
        return {
            "seconds": 1.0,
            "pretrain": None,
            "finetune": {"selected_seed": 0, "best": {"train_loss": 0.5}},
        }

    argv = ["drone", "train", "--model", "cfc", "--data", str(tmp_path)]
    argv += ["--out", str(tmp_path / "p"), "--no-pretrain"]
    parser = argparse.ArgumentParser(prog="flymimic")
    register(parser.add_subparsers(dest="command"))
    assert run_train(*read_command(parser.parse_args(argv)), train=fake) == 0
    assert seen["pretrain"] is False and "no pretraining" in capsys.readouterr().out


@pytest.mark.slow  # a tiny training, 2-10 s as the VM is loaded: CI runs it after the default suite
def test_the_run_config_records_table_4_1s_decay_and_the_rate_the_user_chose(tmp_path):
    _runs(tmp_path)
    spec = TrainingSpec(
        "cfc",
        tmp_path / "data",
        replace(TINY, seeds=1),
        progress=False,
        closed_loop=False,
        pretrain=False,
        overrides=("train.lr=2e-3",),
    )
    training.train_drone_policy(spec, tmp_path / "p")
    t = yaml.safe_load((tmp_path / "p" / "finetune" / "config.yaml").read_text())["train"]
    assert (t["lr"], t["lr_decay"], t["weight_decay"]) == (2e-3, 0.91, 4.23e-8)
