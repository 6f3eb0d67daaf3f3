"""Table 1 histogram distances and the held-out likelihood against the reference floor."""

import json

import numpy as np
import pytest
import torch

from flymimic.flies.data.dataset import read_windows, sequences_from_recording, write_dataset
from flymimic.flies.eval.evaluate import EvalSettings, evaluate
from flymimic.flies.eval.histograms import FEATURES
from flymimic.flies.eval.likelihood import floor_gap, log_likelihoods, nll_summary
from flymimic.flies.policies.learned import GaussianActor
from flymimic.flies.policies.loading import actor_from_run
from flymimic.flies.policies.reference import ReferenceActor
from flymimic.flies.reference.simulate import simulate


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    rec = simulate(10, 120, seed=7)
    path = root / "flies.h5"
    write_dataset(path, sequences_from_recording(rec), rec.meta, window=60, seed=0)
    return path


def test_the_reference_fly_on_its_own_data_is_exactly_the_floor(data, tmp_path):
    settings = EvalSettings(seed_steps=10, steps=30, samples=2, arenas=1)
    result = evaluate(ReferenceActor("default"), data, tmp_path, settings)
    m = result["models"]["reference"]
    assert m["nll_per_step"] == result["floor_nll_per_step"]
    assert m["gap_nats_per_step"] == 0.0 and not m["above_floor"]
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert set(saved["models"]["reference"]["hist_l1"]) == set(FEATURES)
    assert all(0 <= v <= 2 for v in saved["models"]["reference"]["hist_l1"].values())
    assert set(saved["models"]["reference"]["coverage"]) == {"1", "10", "25"}
    assert set(saved["models"]["reference"]["crps"]) == {"1", "10", "25"}
    assert set(saved["models"]["reference"]["energy_score"]) == {"1", "10", "25"}
    assert (tmp_path / "histograms.png").stat().st_size > 1000


def train_tiny(path, root, model, hparams, objective, steps, lr=1e-2, name=None):
    from flymimic.train.config import (
        DataSection,
        ModelSection,
        ObjectiveSection,
        RunConfig,
        TrainSection,
    )
    from flymimic.train.data import Episode
    from flymimic.train.tasks import TaskData
    from flymimic.train.trainer import train

    windows, _, _ = read_windows(path, "train")
    episodes = [Episode(w[:, :151], w[:, 151:]) for w in windows]
    config = RunConfig(
        name=name or model,
        model=ModelSection(model, hparams),
        data=DataSection(
            window=60, shift=60, validation_split=0.0, normalise_targets=True, batch_size=16
        ),
        objective=ObjectiveSection(objective["name"], objective.get("options", {})),
        train=TrainSection(epochs=1000, steps=steps, lr=lr, progress=False, threads=1),
    )
    torch.manual_seed(0)
    train(config, root / (name or model), task=TaskData({"demo": episodes}, 151, 9))
    return root / (name or model)


TINY = {
    "gru": ({"units": 16}, {"name": "gaussian_nll"}, 40),
    "vrnn": (
        {
            "hidden_size": 16,
            "head_units": 16,
            "gaussian_size": 2,
            "discrete_size": 3,
            "recurrence_hparams": {"units": 16},
        },
        {"name": "rws", "options": {"particles": 4}},
        15,
    ),
}


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {kind: train_tiny(data, root, kind, *TINY[kind]) for kind in TINY}


@pytest.mark.parametrize("kind", ["gru", "vrnn"])
def test_a_trained_policy_scores_the_held_out_flies_better_than_its_untrained_start(
    data, trained, kind, tmp_path
):
    # the same initial weights (seed 0) and one step of a vanishing learning rate: the run
    # folder, normalisation and loading are the trained one's, only the training is missing
    hparams, objective, _ = TINY[kind]
    untrained = train_tiny(data, tmp_path, kind, hparams, objective, 1, lr=1e-12)
    windows, _, clipped = read_windows(data, "test")
    nll = {}
    for name, run in (("trained", trained[kind]), ("untrained", untrained)):
        lp, n = log_likelihoods(actor_from_run(run, particles=32), windows, clipped)
        nll[name] = nll_summary(lp, n)[0]
    assert nll["trained"] < nll["untrained"], nll


@pytest.mark.parametrize("kind", ["gru", "vrnn"])
def test_a_tiny_trained_models_likelihood_is_not_above_the_floor(data, trained, kind):
    windows, _, clipped = read_windows(data, "test")
    floor_lp, n = log_likelihoods(ReferenceActor("default"), windows, clipped)
    actor = actor_from_run(trained[kind], particles=32)
    lp, n2 = log_likelihoods(actor, windows, clipped)
    np.testing.assert_array_equal(n, n2)
    gap = floor_gap(lp, floor_lp, n)
    assert not gap["above_floor"], gap
    assert gap["gap_nats_per_step"] > 0
    nll, se = nll_summary(lp, n)
    assert np.isfinite(nll) and se > 0


def test_a_model_scored_without_its_jacobian_shows_up_above_the_floor(data, trained):
    # the check can fire: count the −log σ Jacobian of the normalised targets twice (the
    # actions' σ are far below 1) and a poor model looks better than the generating one
    windows, _, clipped = read_windows(data, "test")
    floor_lp, n = log_likelihoods(ReferenceActor("default"), windows, clipped)
    actor = actor_from_run(trained["gru"])
    assert isinstance(actor, GaussianActor)
    honest, _ = log_likelihoods(actor, windows, clipped)
    actor._log_jacobian = lambda observed, f=actor._log_jacobian: 2 * f(observed)
    buggy, _ = log_likelihoods(actor, windows, clipped)
    assert buggy.sum() > honest.sum()
    assert floor_gap(buggy, floor_lp, n)["above_floor"]


def _flies(*argv) -> int:
    """Run ``flymimic flies ARGV`` in-process; its return code."""
    import argparse

    from flymimic.flies.cli import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["flies", *map(str, argv)])
    return args.run(args)


@pytest.mark.slow  # continue and evaluate through the CLI, ~4 s: CI runs it after the default suite
def test_cli_continue_and_evaluate(data, trained, tmp_path, capsys):
    common = ("--data", data, "--seed-steps", 10, "--steps", 20)
    assert (
        _flies(
            "continue", "--model", trained["vrnn"], *common, "--samples", 3, "--out", tmp_path / "c"
        )
        == 0
    )
    z = np.load(tmp_path / "c" / "tracks.npz")
    assert z["state"].shape[1:] == (3, 2, 31, 9)
    assert (tmp_path / "c" / "continuation.png").exists()
    assert (tmp_path / "c" / "rollout.gif").exists()
    assert (
        _flies(
            "evaluate", "--model", trained["gru"], *common, "--samples", 2, "--out", tmp_path / "e"
        )
        == 0
    )
    m = json.loads((tmp_path / "e" / "metrics.json").read_text())
    row = m["models"]["gru"]
    assert {"hist_l1", "nll_per_step", "nll_stderr", "gap_nats_per_step"} <= set(row)
    assert row["nll_per_step"] > m["floor_nll_per_step"] - 3 * row["gap_stderr"]
    # the command is the pipeline: the same actor and settings give the same numbers
    settings = EvalSettings(seed_steps=10, steps=20, samples=2, arenas=4)
    direct = evaluate(actor_from_run(trained["gru"]), data, tmp_path / "direct", settings)
    assert json.loads(json.dumps(direct["models"]["gru"])) == row


def test_evaluate_refuses_a_best_of_k_below_one(data, trained, tmp_path, capsys):
    from flymimic.cli import main

    argv = ["evaluate", "--model", trained["gru"], "--data", data, "--best-of-k", 0]
    assert main(["flies", *map(str, argv), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    expected = "--best-of-k: expected a finite number >= 1, got 0"
    assert err.startswith(f"flymimic flies evaluate: error: {expected}")
    assert err.count("\n") == 1 and not (tmp_path / "e").exists()
