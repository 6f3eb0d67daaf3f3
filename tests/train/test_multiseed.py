import json

import torch
from safetensors.torch import load_file

from flymimic.train.multiseed import pick_best, train_seeds


def test_pick_best_takes_the_lowest_figure_of_the_criterion():
    figures = [
        {"train_loss": 0.3, "val_loss": 0.1, "sum_loss": 0.4},
        {"train_loss": 0.2, "val_loss": 0.5, "sum_loss": 0.7},
        {"train_loss": float("nan"), "val_loss": 0.0, "sum_loss": float("nan")},
    ]
    assert pick_best(figures, "train") == 1
    assert pick_best(figures, "val") == 2
    assert pick_best(figures, "sum") == 0


def test_train_seeds_keeps_the_seed_with_the_lowest_train_loss(tiny_config, tmp_path):
    summary = train_seeds(tiny_config("seeds=3", "seed=10"), tmp_path / "run")
    assert [s["seed"] for s in summary["seeds"]] == [10, 11, 12]
    best = min(summary["seeds"], key=lambda s: s["train_loss"])
    assert summary["selected_seed"] == best["seed"]
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["selected_seed"] == best["seed"] and len(on_disk["seeds"]) == 3
    chosen = load_file(
        str(tmp_path / "run" / best["folder"] / "checkpoints/best/model.safetensors")
    )
    top = load_file(str(tmp_path / "run" / "checkpoints/best/model.safetensors"))
    assert all(torch.equal(chosen[k], top[k]) for k in chosen)
