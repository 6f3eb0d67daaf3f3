"""``flymimic flies benchmark``: the paper's comparison (section 4) on one dataset, end to end.

    data      the reference fly simulates ``arenas`` dishes × ``steps`` frames (or ``--data``)
    train     on the same training windows (task ``flies``), each model for ``train_steps``
              optimiser steps:
                vrnn_mixed / vrnn_discrete / vrnn_gaussian   VRNN-PI, reweighted wake-sleep
                                                             with SMC (``rws_smc``)
                srnn                                         stochastic RNN, ``exact_nll``
                cfc                                          liquid deterministic policy with
                                                             a Gaussian head, ``gaussian_nll``
    evaluate  on the held-out (test) arenas, every model with the same seeds: Table 1
              histogram L1 of closed-loop continuations by both protocols (flymimic's,
              ``hist_l1``, and the paper's, ``hist_l1_paper``: six features against the
              training split), held-out NLL per step against the reference fly's exact floor
              (a particle estimate with its K and the check at 4K), HDR coverage per horizon
              and level (:mod:`flymimic.flies.eval.evaluate`), plus the KDE log score,
              best-of-K displacement, energy score and CRPS of x and of y and the count of
              collapsed forecasts (:mod:`flymimic.flies.eval.calibration`)
    report    ``DIR/metrics.json`` (per model its metrics from
              :func:`flymimic.flies.eval.evaluate.score` and its training record; the floor;
              the reference fly's row; the config), ``DIR/report.md`` with the tables and
              figures, ``DIR/figures/<model>_{continuation,histograms,kde}.png``,
              ``DIR/figures/reliability.png``; runs under ``DIR/runs/<model>``

Profiles: ``tiny`` (the test suite's end-to-end run, seconds), ``demo`` (``flymimic demo``'s:
about a minute on two cores, every horizon reached, enough training for the models to move
towards the floor and no further), ``quick`` (minutes on two cores; far too little training
to approach the paper's numbers) and ``paper`` (the paper's latent sizes, 200-step windows,
100 continuations per seed; hours), in :mod:`~flymimic.flies.benchmark.profiles`.
:func:`~flymimic.flies.benchmark.report.headline` is the short table the demo prints. The
reference fly also gets a row of its own under ``reference``: its histogram L1 is the
Monte-Carlo floor of the L1 at this amount of data, and its coverage is what a perfect
model's would be.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.common.executors import Executor, Kind, map_with_files
from flymimic.common.files import atomic_write_json
from flymimic.common.progress import countdown_text, stage_line
from flymimic.flies.benchmark.profiles import MODELS, PROFILES, Profile
from flymimic.flies.benchmark.report import headline, write_report
from flymimic.flies.benchmark.training import make_data, train_model, window_counts
from flymimic.flies.eval.calibration import HORIZONS, LEVELS
from flymimic.flies.eval.evaluate import (
    EvalSettings,
    HeldOut,
    evaluate_actor,
    floor,
    load_held_out,
    table1,
)
from flymimic.flies.eval.figures import draw_reliability
from flymimic.flies.eval.histograms import BIN_SIZES
from flymimic.flies.policies.loading import actor_from_run
from flymimic.flies.policies.reference import reference_actor

# the demo imports these from here
__all__ = ["MODELS", "PROFILES", "Profile", "benchmark", "headline"]


def _train_and_evaluate(job: tuple, out: Path, inputs: dict[str, Path]) -> dict[str, Any]:
    """One model of the benchmark: train it, then evaluate it (a worker's task), writing its run
    folder and figures under ``out`` (they land under the benchmark's folder)."""
    name, p, seed, floor_lp, started, device = job
    data = inputs["data"]
    say = stage_line(started)
    torch.set_num_threads(1)
    say(f"training {name}")
    run_dir, record = train_model(name, data, p, out / "runs" / name, seed, device)
    say(f"evaluating {name} (trained in {record['train_seconds']:.0f} s)")
    actor = actor_from_run(run_dir, particles=p.eval_particles, device=device)
    held = load_held_out(data, "test", p.max_windows)
    settings = p.eval_settings()
    m = _evaluate(actor, held, settings, seed, out / "figures", name, floor_lp, f"{name}_")
    m.update(record)
    return m


def _evaluate(
    actor,
    held: HeldOut,
    settings: EvalSettings,
    seed: int,
    folder: Path,
    label: str,
    floor_lp,
    prefix: str,
) -> dict[str, Any]:
    """:func:`evaluate_actor`'s metrics with Table 1 by the other protocol too
    (``hist_l1_<protocol>``): the report shows both."""
    m, c = evaluate_actor(actor, held, settings, seed, folder, label, floor_lp, prefix)
    other = "paper" if settings.table1 == "ours" else "ours"
    m[f"hist_l1_{other}"] = table1(c.state[:, :, :, settings.seed_steps :], held, other, c.radii)
    return m


def _data(p: Profile, out: Path, data: str | Path | None, seed: int) -> tuple[Path, float]:
    """(the dataset file, seconds spent simulating it: 0 for a given ``data``)."""
    if data is not None:
        return Path(data), 0.0
    start = time.perf_counter()
    path = make_data(p, out / "flies.h5", seed)
    return path, time.perf_counter() - start


def benchmark(
    profile: str | Profile,
    out: str | Path,
    data: str | Path | None = None,
    seed: int = 0,
    models: tuple[str, ...] = MODELS,
    workers: int = 1,
    progress: bool = False,
    device: str = "cpu",
    executor: Kind = "local",
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark into ``out`` (which should be new or empty); returns metrics.json.
    ``workers`` > 1 trains and evaluates that many models at once, one process (or Ray task)
    each; ``progress``: a line as each stage and each model starts and ends; ``device``: where
    the models train and run (cpu, cuda, cuda:N, auto); the reference fly runs on the CPU.
    ``executor``: ``local`` (processes on this machine) or ``ray`` (tasks on the Ray at
    ``ray_address``, each asking for one CPU, and one GPU on CUDA; the dataset is sent to
    them and their run folders and figures come back here)."""
    p = PROFILES[profile] if isinstance(profile, str) else profile
    out = Path(out)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    wall = time.perf_counter()
    started = time.time() if progress else None
    say = stage_line(started)
    say(f"{p.name}: the dataset" + (f" {data}" if data else ", simulated"))
    data, data_seconds = _data(p, out, data, seed)
    held = load_held_out(data, "test", p.max_windows)
    say("the reference fly's likelihood floor")
    floor_lp, floor_metrics = floor(held)
    result: dict[str, Any] = {"models": {}, **floor_metrics}
    say(f"{len(models)} models, {min(workers, len(models))} at a time: {', '.join(models)}")
    jobs = [(name, p, seed, floor_lp, started, device) for name in models]
    # one model per process, each on one thread; every model seeds its own draws, so the
    # numbers are those of a sequential run
    models_started = time.time()
    finished: list[str] = []

    def count(index: int, row: dict[str, Any]) -> None:
        finished.append(models[index])
        say(
            f"{models[index]} done: "
            + countdown_text(len(finished), len(models), models_started, "models")
        )

    gpus = 1.0 if device.startswith("cuda") else 0.0
    where = Executor(executor, workers, ray_address, gpus=gpus)
    rows = map_with_files(where, _train_and_evaluate, jobs, out, {"data": data}, on_done=count)
    result["models"] = dict(zip(models, rows, strict=True))
    if (reference := reference_actor(held.meta)) is not None:
        say("evaluating the reference fly")
        settings = p.eval_settings()
        result["reference"] = _evaluate(
            reference, held, settings, seed, figures, "reference", floor_lp, "reference_"
        )
    coverages = {name: m["coverage"] for name, m in result["models"].items()}
    if "reference" in result:
        coverages["reference"] = result["reference"]["coverage"]
    draw_reliability(coverages, figures / "reliability.png")
    result["config"] = _config(p, data, data_seconds, held, seed, workers, wall)
    result["config"]["device"] = device
    result["config"]["executor"] = executor
    plain = json.loads(json.dumps(result, default=_json_default))  # numpy scalars as numbers
    atomic_write_json(out / "metrics.json", plain)  # a figure that is not finite: null
    write_report(result, out)
    return result


def _config(
    p: Profile, data: Path, data_seconds: float, held: HeldOut, seed: int, workers: int, wall: float
) -> dict[str, Any]:
    """metrics.json's ``config``: the profile, the data, the evaluation's grid and the machine."""
    return {
        "profile": asdict(p),
        "data": str(data),
        "generated_data": data_seconds > 0,
        "data_seconds": data_seconds,
        "data_windows": window_counts(data),
        "evaluated_split": held.meta["evaluated_split"],
        "eval_windows": int(len(held.windows)),
        "horizons": list(HORIZONS),
        "levels": list(LEVELS),
        "bin_sizes": BIN_SIZES,
        "table1": p.eval_settings().table1,
        "convergence_windows": p.eval_settings().convergence_windows,
        "training_sequences": len(held.training_tracks),
        "seed": seed,
        "torch_threads": 1,
        "workers": workers,
        "torch": torch.__version__,
        "machine": platform.machine(),
        "wall_seconds": time.perf_counter() - wall,
    }


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
