"""Multi-seed selection (Algorithm 2): train one configuration with S seeds, keep the best.

``runs/<name>/seed-<k>/`` is a full run folder per seed; ``runs/<name>/summary.json`` records
every seed's figures and which seed was selected by ``train.select_by`` (the thesis: lowest
training loss of 5 runs). ``runs/<name>/checkpoints/best`` is a copy of the chosen seed's best
checkpoint, so a multi-seed run loads like a single one. Finished seeds are skipped on resume.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from flymimic.common.files import atomic_write_text, copy_folder
from flymimic.train.config import RunConfig
from flymimic.train.tasks import TaskData
from flymimic.train.trainer import claim_run_dir, train


def pick_best(figures: list[dict[str, Any]], select_by: str) -> int:
    """Index of the lowest ``<select_by>_loss`` (NaN never wins)."""
    key = f"{select_by}_loss"
    values = [f.get(key, math.nan) for f in figures]
    finite = [i for i, v in enumerate(values) if not math.isnan(v)]
    if not finite:
        raise ValueError(f"no seed has a finite {key}")
    return min(finite, key=lambda i: values[i])


def train_seeds(
    config: RunConfig, run_dir: str | Path, resume: bool = False, task: TaskData | None = None
) -> dict[str, Any]:
    """Train seeds ``config.seed .. config.seed + config.seeds - 1`` in ``run_dir/seed-<k>``,
    copy the selected one's best checkpoint to ``run_dir/checkpoints/best`` and return the
    summary (also written to ``run_dir/summary.json``)."""
    run_dir = Path(run_dir)
    if config.seeds < 1:
        raise ValueError(f"seeds: expected at least 1, got {config.seeds}")
    claim_run_dir(config, run_dir, resume)
    seeds = [
        _train_seed(config, run_dir, config.seed + k, resume, task) for k in range(config.seeds)
    ]
    chosen = pick_best(seeds, config.train.select_by)
    best_src = run_dir / seeds[chosen]["folder"] / "checkpoints" / "best"
    copy_folder(best_src, run_dir / "checkpoints" / "best")
    summary = {
        "name": config.name,
        "model": config.model.name,
        "task": config.data.task,
        "status": "finished",
        "select_by": config.train.select_by,
        "selected_seed": seeds[chosen]["seed"],
        "best": {k: seeds[chosen][k] for k in ("train_loss", "val_loss", "sum_loss")},
        "best_epoch": seeds[chosen]["best_epoch"],
        "seeds": seeds,
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2))
    return summary


def _train_seed(
    config: RunConfig, run_dir: Path, seed: int, resume: bool, task: TaskData | None
) -> dict[str, Any]:
    """Train (or, if it finished before, skip) one seed's run; return its figures."""
    seed_dir = run_dir / f"seed-{seed}"
    seed_config = replace(config, seed=seed, seeds=1, name=f"{config.name}/seed-{seed}")
    summary_file = seed_dir / "summary.json"
    done = summary_file.is_file() and json.loads(summary_file.read_text())["status"] != "running"
    if not done:
        resumable = resume and (seed_dir / "checkpoints").is_dir()
        train(seed_config, seed_dir, resume=resumable, task=task)
    s = json.loads(summary_file.read_text())
    return {
        "seed": seed,
        "folder": seed_dir.name,
        "best_epoch": s["best_epoch"],
        "status": s["status"],
        **s["best"],
    }
