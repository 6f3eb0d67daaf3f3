import dataclasses
import math
import os

import pytest
import torch
from safetensors.torch import load_file

from flymimic.nn import checkpoint as model_checkpoint
from flymimic.train import checkpoints, load_trained
from flymimic.train.trainer import build_model, learning_rate, prepare_data, read_metrics, train


def weights(folder):
    return load_file(str(folder / "model.safetensors"))


def assert_same_tensors(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_resume_is_bit_for_bit(tiny_config, tmp_path):
    # 12 episodes -> several windows; batch 8 -> a few steps per epoch, so step 5 is mid-epoch
    straight = train(tiny_config("train.steps=10"), tmp_path / "straight")
    half = train(tiny_config("train.steps=5"), tmp_path / "split")
    assert half.status == "step_budget" and half.step == 5
    resumed = train(tiny_config("train.steps=10"), tmp_path / "split", resume=True)
    assert straight.step == resumed.step == 10
    last = lambda run: run / "checkpoints" / "last"  # noqa: E731
    assert_same_tensors(weights(last(tmp_path / "straight")), weights(last(tmp_path / "split")))
    s_state = load_file(str(last(tmp_path / "straight") / "training_state" / "tensors.safetensors"))
    r_state = load_file(str(last(tmp_path / "split") / "training_state" / "tensors.safetensors"))
    assert_same_tensors(s_state, r_state)  # Adam moments and RNG too
    # the completed epochs' figures agree as well
    full = [r for r in read_metrics(tmp_path / "straight" / "metrics.csv") if r["complete"]]
    split = [r for r in read_metrics(tmp_path / "split" / "metrics.csv") if r["complete"]]
    assert [r["train_loss"] for r in full] == [r["train_loss"] for r in split]


def test_a_crash_mid_save_leaves_the_previous_checkpoint_loadable(
    tiny_config, tmp_path, monkeypatch
):
    run = tmp_path / "run"
    train(tiny_config("train.epochs=1"), run)
    before = weights(run / "checkpoints" / "last")

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing weights")

    monkeypatch.setattr(model_checkpoint, "save_file", crash)
    with pytest.raises(KeyboardInterrupt):
        train(tiny_config("train.epochs=2"), run, resume=True)
    monkeypatch.undo()
    assert_same_tensors(weights(run / "checkpoints" / "last"), before)
    assert not list((run / "checkpoints").glob(".*"))  # the half-written folder is gone
    assert load_trained(run / "checkpoints" / "last") is not None


def test_a_crash_between_the_renames_leaves_the_previous_checkpoint_aside(
    tiny_config, tmp_path, monkeypatch
):
    run = tmp_path / "run"
    train(tiny_config("train.epochs=1"), run)
    before = weights(run / "checkpoints" / "last")
    real_replace, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        if str(dst).endswith("checkpoints/last"):
            raise SystemExit("killed between renames")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(SystemExit):
        train(tiny_config("train.epochs=2"), run, resume=True)
    monkeypatch.undo()
    found = checkpoints.resolve(run / "checkpoints" / "last")
    assert found.name.startswith(".last.old")
    assert_same_tensors(weights(found), before)
    resumed = train(tiny_config("train.epochs=2"), run, resume=True)  # and resuming works
    assert resumed.epochs == 2


def test_normalisation_is_stored_with_the_checkpoint_and_reapplied_on_load(tiny_config, tmp_path):
    config = tiny_config("data.normalise_targets=true")
    train(config, tmp_path / "run")
    prepared = prepare_data(config)
    trained = load_trained(tmp_path / "run")
    assert trained.normaliser == prepared.normaliser  # fitted on the training episodes
    assert trained.normaliser.input_std != pytest.approx([1.0, 1.0, 1.0])
    episode = prepared.train_set.episodes[0]
    x = torch.as_tensor(episode.inputs).unsqueeze(0)
    with torch.no_grad():
        y_raw, _ = trained(x)
        z = (x - torch.tensor(trained.normaliser.input_mean)) / torch.tensor(
            trained.normaliser.input_std
        )
        y_model, _ = trained.model(z)
    std, mean = trained.normaliser.target_std[0], trained.normaliser.target_mean[0]
    assert torch.allclose(y_raw, y_model * std + mean)


def test_best_checkpoint_is_the_epoch_with_the_lowest_selection_figure(tiny_config, tmp_path):
    for select_by, column in (("train", "train_loss"), ("sum", "sum_loss")):
        run = tmp_path / select_by
        result = train(tiny_config("train.epochs=4", f"train.select_by={select_by}"), run)
        rows = read_metrics(run / "metrics.csv")
        best = min(range(len(rows)), key=lambda i: rows[i][column])
        assert result.best_epoch == rows[best]["epoch"]
        assert result.selection == pytest.approx(rows[best][column])


def test_early_stop_after_patience_epochs_without_improvement(tiny_config, tmp_path):
    # lr 0 (which a config file may not ask for): the validation loss never improves after the
    # first epoch
    config = tiny_config("train.epochs=10", "train.select_by=val", "train.early_stop_patience=2")
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, lr=0.0))
    result = train(config, tmp_path / "run")
    assert result.status == "early_stopped" and result.epochs == 3


def test_learning_rate_decays_per_epoch_or_in_steps(tiny_config):
    per_epoch = tiny_config("train.lr=0.1", "train.lr_decay=0.5")
    assert learning_rate(per_epoch, epoch=2, step=999) == pytest.approx(0.025)
    staircase = tiny_config("train.lr=0.1", "train.lr_decay=0.5", "train.decay_steps=10")
    assert [learning_rate(staircase, 0, s) for s in (0, 9, 10, 25)] == pytest.approx(
        [0.1, 0.1, 0.05, 0.025]
    )


def test_learning_rate_warms_up_linearly_then_follows_its_schedule(tiny_config):
    config = tiny_config("train.lr=0.1", "train.lr_decay=0.5", "train.warmup_steps=4")
    assert [learning_rate(config, 0, s) for s in range(6)] == pytest.approx(
        [0.025, 0.05, 0.075, 0.1, 0.1, 0.1]
    )
    assert learning_rate(config, epoch=1, step=1) == pytest.approx(
        0.025
    )  # the ramp counts steps, not epochs


def test_a_run_folder_is_never_overwritten(tiny_config, tmp_path):
    train(tiny_config("train.epochs=1"), tmp_path / "run")
    with pytest.raises(FileExistsError, match="resume"):
        train(tiny_config("train.epochs=1"), tmp_path / "run")


@pytest.mark.parametrize("objective", ["gaussian_nll", "mse"])
def test_objectives_train_and_reduce_the_loss(tiny_config, tmp_path, objective):
    result = train(
        tiny_config("train.epochs=6", f"objective.name={objective}", "data.validation_split=0"),
        tmp_path / objective,
    )
    first, last = result.history[0]["train_loss"], result.history[-1]["train_loss"]
    assert math.isfinite(last) and last < first


def test_training_restores_the_callers_thread_count(tiny_config, tmp_path):
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        train(tiny_config("train.steps=1", "train.threads=1"), tmp_path / "r")
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_a_model_without_weight_constraints_has_a_no_op_hook(tiny_config):
    config = tiny_config()
    model = build_model(config, prepare_data(config))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    model.apply_weight_constraints()
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_training_decays_the_learning_rate_by_the_factor_once_per_epoch(tiny_config, tmp_path):
    train(tiny_config("train.epochs=2", "train.lr=0.01", "train.lr_decay=0.9"), tmp_path / "run")
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    assert [r["lr"] for r in rows] == pytest.approx([0.01, 0.009])  # each epoch's last step


@pytest.mark.parametrize("inside_c", [False, True], ids=["python", "an-import-in-c"])
def test_an_interrupt_marks_the_run_interrupted_also_where_it_surfaces_as_a_cause(
    tiny_config, tmp_path, inside_c
):
    """A SIGINT inside C code (a module's initialisation) reaches Python as an ImportError
    caused by the KeyboardInterrupt: the run is still interrupted, not failed."""
    import json

    from flymimic.train.trainer import train

    def stop(epoch, row):
        if inside_c:
            raise ImportError("initialization failed") from KeyboardInterrupt()
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny_config(), tmp_path / "run", on_epoch=stop)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "interrupted"
