"""The benchmark's data and training: simulate the profile's dishes, and train one benchmark
model on the file's training windows (task ``flies``) with the profile's budget."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.flies.benchmark.profiles import Profile, model_spec


def make_data(p: Profile, out: Path, seed: int) -> Path:
    """Simulate the profile's dishes with the default reference fly -> ``out`` (HDF5)."""
    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset
    from flymimic.flies.reference.simulate import simulate

    rec = simulate(p.arenas, p.sim_steps, seed=seed)
    write_dataset(
        out,
        sequences_from_recording(rec),
        rec.meta,
        window=p.window,
        fractions=p.split_fractions,
        seed=seed,
    )
    return out


def _srnn_edges(data: Path, p: Profile) -> list[list[float]]:
    """Percentile bin edges of the *normalised* training targets (the trainer normalises with
    the same statistics: all training episodes, validation_split 0)."""
    from flymimic.flies.data.task import flies_task
    from flymimic.nn.stochastic_rnn import percentile_edges
    from flymimic.train.data import Normaliser

    episodes = flies_task(str(data), "train", p.max_episodes).sources["demonstrations"]
    norm = Normaliser.fit(episodes, inputs=False, targets=True)
    y = np.concatenate(
        [norm.normalise_targets(np.asarray(e.targets, np.float64)) for e in episodes]
    )
    return percentile_edges(y, p.srnn_bins)


def _data_section(options: dict[str, Any], p: Profile, validate: bool) -> Any:
    """Whole windows of the file's train split, targets normalised; the val split as the
    ``validation`` source when the file has one."""
    from flymimic.train.config import DataSection

    return DataSection(
        task="flies",
        options=options,
        window=p.window,
        shift=p.window,
        validation_split=0.0,
        validation_sources=["validation"] if validate else [],
        normalise_targets=True,
        batch_size=p.batch_size,
    )


def run_config(
    name: str, data: Path, p: Profile, seed: int, device: str = "cpu"
) -> tuple[Any, dict[str, Any]]:
    """(the trainer's RunConfig of benchmark model ``name`` on ``device``, the record's first
    fields)."""
    from flymimic.train.config import ModelSection, ObjectiveSection, RunConfig, TrainSection

    model, hparams, objective = model_spec(name, p)
    if model == "srnn":
        hparams["bin_edges"] = _srnn_edges(data, p)
    kind = "vrnn" if model == "vrnn" else model
    options: dict[str, Any] = {"path": str(data), "split": "train"}
    if p.max_episodes is not None:
        options["max_episodes"] = p.max_episodes
    # checkpoints/best is the lowest loss on the file's val arenas (never trained on): a long
    # run on a few dozen training windows overfits, and the evaluation is on the test arenas
    validate = window_counts(data)["val"] > 0
    if validate:
        options["validation_split"] = "val"
    config = RunConfig(
        name=name,
        seed=seed,
        model=ModelSection(model, hparams),
        data=_data_section(options, p, validate),
        objective=ObjectiveSection(objective["name"], objective.get("options", {})),
        train=TrainSection(
            epochs=10**6,
            steps=p.train_steps[kind],
            lr=p.lr,
            lr_decay=p.lr_decay,
            grad_clip=10.0,
            select_by="val" if validate else "train",
            progress=False,
            threads=1,
            device=device,
        ),
    )
    record = {
        "model": model,
        "hparams": {k: v for k, v in hparams.items() if k != "bin_edges"},
        "objective": objective,
    }
    return config, record


def train_model(
    name: str, data: Path, p: Profile, run_dir: Path, seed: int, device: str = "cpu"
) -> tuple[Path, dict[str, Any]]:
    """Train benchmark model ``name`` on ``data``'s training windows on ``device``; (run dir,
    its record)."""
    from flymimic.train.trainer import train

    config, record = run_config(name, data, p, seed, device)
    selected_by = config.train.select_by
    torch.manual_seed(seed)
    start = time.perf_counter()
    result = train(config, run_dir)
    seconds = time.perf_counter() - start
    sequences = result.step * p.batch_size
    record |= {
        "train_steps": result.step,
        "train_seconds": seconds,
        "train_sequences_per_second": sequences / seconds if seconds > 0 else math.nan,
        "final_train_loss": result.best.get("train_loss"),
        "selected_by": selected_by,
        "best_epoch": result.best_epoch,
        "best_val_loss": result.best.get("val_loss"),
    }
    ess = result.history[-1].get("train_ess") if result.history else None
    if ess is not None:
        record["train_ess"] = ess
    return run_dir, record


def window_counts(path: Path) -> dict[str, int]:
    """Windows of each split of a dataset file."""
    from flymimic.flies.data.dataset import window_shapes

    return {split: shape[0] for split, shape in window_shapes(path).items()}
