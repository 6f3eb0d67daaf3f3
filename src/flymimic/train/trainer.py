"""The training loop (Algorithm 3): Adam, decayed learning rate, evaluation every epoch,
checkpoint selection, exact resume. It reads top to bottom; there are no callbacks except
``on_epoch`` (tuning reports to Optuna through it).

Run folder ``runs/<name>/``::

    config.yaml         the full resolved configuration
    metrics.csv         one row per evaluated epoch
    summary.json        status and the best figures so far (what `flymimic runs` shows)
    checkpoints/best/   lowest selection figure (train loss by default, the thesis's choice)
    checkpoints/last/   the latest epoch (and the last step when a step budget ends mid-epoch)

Exact resume: the batch order is a function of (seed, epoch) and the learning rate a function
of (epoch, step), so the saved step, epoch, batch position, optimiser moments and RNG states
are all that a resumed run needs to take bit-for-bit the steps an uninterrupted one takes.
Evaluation runs under a forked RNG, so evaluating (or not) never changes training. A resumed
run normalises with the statistics stored in its checkpoint (``normalisation.json``), never
refitted ones, even if the data have changed since: the checkpoint is the record of what the
weights were trained on (see :func:`stored_normaliser`).

Optimisers: one Adam per entry of ``objective.optimisers(model)``, each on its own parameters
(no parameter in two), stepped on the gradient of its own term; gradient clipping applies to
each optimiser's gradient separately. ``train_loss``/``val_loss``/``sum_loss`` (selection,
early stop, tuning) are the objective's ``selection_term``; every term is logged.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from flymimic.common.files import atomic_write_text
from flymimic.nn import build_any
from flymimic.nn.cnn_head import ConvSequenceModel
from flymimic.train import checkpoints
from flymimic.train.config import ConfigError, RunConfig, dump_yaml, from_dict, read_file
from flymimic.train.data import Normaliser, WindowDataset, make_loader, split_episodes
from flymimic.train.objectives import Objective, make_objective
from flymimic.train.tasks import TaskData, load_task


@dataclass
class TrainResult:
    run_dir: Path
    best_epoch: int
    best: dict[str, float]  # train_loss, val_loss, sum_loss of the selected epoch
    selection: float  # the select_by figure of checkpoints/best
    step: int
    epochs: int
    status: str  # finished | early_stopped | step_budget
    history: list[dict[str, Any]] = field(default_factory=list)


def learning_rate(config: RunConfig, epoch: int, step: int) -> float:
    """lr * decay^epoch, or the staircase lr * decay^floor(step / decay_steps); times
    (step + 1) / warmup_steps during the warmup.

    Why warm up: Adam's first updates move every weight by about lr whatever its gradient; at
    lr 2e-3 they turned off every unit of the CNN head's last ReLU layer within ten steps of a
    drone run, which then predicted the mean for good; with 50 warmup steps the same run did
    not (docs/drone.md)."""
    t = config.train
    exponent = epoch if t.decay_steps is None else step // t.decay_steps
    ramp = min(1.0, (step + 1) / t.warmup_steps) if t.warmup_steps > 0 else 1.0
    return t.lr * t.lr_decay**exponent * ramp


def selection_figure(row: dict[str, float], select_by: str) -> float:
    return {"train": row["train_loss"], "val": row["val_loss"], "sum": row["sum_loss"]}[select_by]


@dataclass
class Prepared:
    """Everything built from a config before the first step."""

    task: TaskData
    train_set: WindowDataset
    val_set: WindowDataset | None
    normaliser: Normaliser
    objective: Objective


def prepare_data(
    config: RunConfig, task: TaskData | None = None, normaliser: Normaliser | None = None
) -> Prepared:
    """Load, split and slice the task's data. ``normaliser``: use these statistics (a resumed
    run's, read from its checkpoint) instead of fitting them on the training episodes."""
    d = config.data
    task = task if task is not None else load_task(d.task, d.options)
    try:
        objective = make_objective(config.objective.name, **config.objective.options)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if config.objective.name == "categorical_nll":
        objective.classes = task.classes
        if d.normalise_targets:
            raise ConfigError("data.normalise_targets: class-index targets cannot be normalised")
    train_eps, val_eps = split_episodes(
        task.sources, d.validation_split, d.train_only_sources, d.split_seed, d.validation_sources
    )
    if normaliser is None:
        normaliser = Normaliser.fit(train_eps, d.normalise_inputs, d.normalise_targets)
    train_set = WindowDataset(train_eps, d.window, d.shift, d.stride, d.short_episodes, normaliser)
    val_set = (
        WindowDataset(val_eps, d.window, d.shift, d.stride, d.short_episodes, normaliser)
        if val_eps
        else None
    )
    if len(train_set) == 0:
        raise ValueError(
            f"no training windows: {train_set.report}; shorten data.window or set "
            "data.short_episodes to pad"
        )
    if val_set is not None and len(val_set) == 0:
        val_set = None
    if val_set is None and config.train.select_by != "train":
        raise ConfigError(
            f"train.select_by: {config.train.select_by!r} needs a validation set, "
            "but data.validation_split left none; allowed here: 'train'"
        )
    return Prepared(task, train_set, val_set, normaliser, objective)


def build_model(config: RunConfig, prepared: Prepared) -> torch.nn.Module:
    """The zoo model ``model.name``; with ``hparams.head`` the CNN head of Table 4.3 before it
    (pixel inputs, the drone); ``hparams.init_from``: start from a checkpoint's weights (the
    fine-tuning step of Algorithm 2); ``hparams.head_from``: only the CNN head's, from a trained
    pixel model; ``hparams.freeze_head``: train the core alone (the drone's quick profile, which
    shares one trained head between architectures)."""
    hparams = dict(config.model.hparams)
    init_from = hparams.pop("init_from", None)
    head_from = hparams.pop("head_from", None)
    freeze_head = bool(hparams.pop("freeze_head", False))
    if (head_from is not None or freeze_head) and "head" not in hparams:
        raise ConfigError("model.hparams: head_from / freeze_head need a CNN head (hparams.head)")
    output_size = prepared.objective.output_size(prepared.task.target_size)
    try:
        if "head" in hparams:
            model = ConvSequenceModel.build(
                config.model.name, output_size, head=hparams.pop("head"), **hparams
            )
        else:
            model = build_any(config.model.name, prepared.task.input_size, output_size, **hparams)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"model.hparams: {e}") from None
    if init_from is not None:
        model.load_state_dict(checkpoints.load_trained(init_from).model.state_dict())
    if head_from is not None:
        donor = checkpoints.load_trained(head_from).model
        if not isinstance(donor, ConvSequenceModel) or donor.head.config != model.head.config:
            raise ConfigError(
                f"model.hparams.head_from: {head_from} has no CNN head of this config "
                f"({model.head.config})"
            )
        model.head.load_state_dict(donor.head.state_dict())
    if isinstance(model, ConvSequenceModel) and init_from is None and head_from is None:
        model.head.set_normalisation(*pixel_statistics(prepared.train_set))
    if freeze_head:
        model.freeze_head()
    return model


def pixel_statistics(
    dataset: WindowDataset, windows: int = 32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean and variance of pixels scaled to [0, 1] over ``windows`` training
    windows spread evenly through ``dataset`` (padding left out): what a fresh CNN head
    normalises with (Table 4.3; the thesis's Keras Normalization layer was adapted to its
    recordings the same way)."""
    picks = np.unique(
        np.linspace(0, len(dataset) - 1, min(windows, len(dataset))).round().astype(int)
    )
    total = square = 0.0
    count = 0
    for i in picks:
        w = dataset[int(i)]
        x = w["inputs"][w["mask"] > 0].to(torch.float64) / 255.0  # [frames, H, W, C]
        x = x.reshape(-1, x.shape[-1])
        total = total + x.sum(0)
        square = square + x.square().sum(0)
        count += x.shape[0]
    if count == 0:
        raise ValueError("pixel_statistics: the training windows hold no frames")
    mean = total / count
    return mean.float(), (square / count - mean.square()).clamp_min(0).float()


@torch.no_grad()
def evaluate(
    model: torch.nn.Module,
    objective: Objective,
    dataset: WindowDataset,
    batch_size: int,
    num_workers: int = 0,
) -> dict[str, float]:
    """Frame-weighted mean of every term over ``dataset``, in eval mode, without touching the
    global RNG."""
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    frames = 0.0
    with torch.random.fork_rng(devices=[]):
        for batch in make_loader(dataset, batch_size, shuffle=False, num_workers=num_workers):
            n = float(batch["mask"].sum())
            for k, v in objective(model, batch).items():
                sums[k] = sums.get(k, 0.0) + float(v) * n
            frames += n
    model.train(was_training)
    return {k: v / max(frames, 1.0) for k, v in sums.items()}


def _write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    buffer = io.StringIO()
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    writer = csv.DictWriter(buffer, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())


def read_metrics(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [
            {k: (float(v) if v not in ("", None) else math.nan) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


def optimiser_groups(
    objective: Objective, model: torch.nn.Module
) -> dict[str, tuple[list[torch.nn.Parameter], str]]:
    """``objective.optimisers(model)`` with each parameter iterable made a list (it is used
    for the optimiser and again for every backward pass, so a generator would be spent), and
    checked: at least one optimiser, none empty, no parameter in two of them. Frozen parameters
    (``requires_grad`` off, e.g. a shared CNN head) are left out."""
    groups = {
        name: ([p for p in params if p.requires_grad], term)
        for name, (params, term) in objective.optimisers(model).items()
    }
    if not groups:
        raise ValueError(f"objective {objective.name!r}: optimisers() returned no optimiser")
    owner: dict[int, str] = {}
    for name, (params, _) in groups.items():
        if not params:
            raise ValueError(f"objective {objective.name!r}: optimiser {name!r} has no parameters")
        for p in params:
            if id(p) in owner and owner[id(p)] != name:
                raise ValueError(
                    f"objective {objective.name!r}: a parameter is in optimisers "
                    f"{owner[id(p)]!r} and {name!r}; each may belong to one only"
                )
            owner[id(p)] = name
    return groups


def _missing_term(objective: Objective, terms: dict, term: str, what: str) -> KeyError:
    return KeyError(
        f"objective {objective.name!r}: {what} {term!r} is not among the terms it "
        f"returned ({', '.join(terms)})"
    )


def inherited_normaliser(config: RunConfig, init_from: str | Path) -> Normaliser:
    """The normalisation of the run ``init_from`` names (a run folder or checkpoint folder),
    checked against this run's data config like a resumed run's."""
    return stored_normaliser(config, checkpoints.trained_checkpoint(init_from))


def stored_normaliser(config: RunConfig, checkpoint: Path) -> Normaliser:
    """The normalisation a run was trained with, read from its checkpoint (the record).

    A resumed run keeps these statistics even if the data have changed since (refitting
    would shift every input the trained weights see); it refuses a checkpoint without them,
    or whose statistics contradict ``data.normalise_inputs`` / ``data.normalise_targets``.
    """
    file = checkpoint / Normaliser.FILE
    if not file.is_file():
        raise FileNotFoundError(
            f"{file}: missing; cannot resume without the normalisation "
            "statistics the run was trained with"
        )
    stored = Normaliser.read(checkpoint)
    for key, wanted, have in (
        ("data.normalise_inputs", config.data.normalise_inputs, stored.input_mean is not None),
        ("data.normalise_targets", config.data.normalise_targets, stored.target_mean is not None),
    ):
        if wanted != have:
            raise ConfigError(
                f"{key}: is {str(wanted).lower()}, but the run was trained "
                f"{'with' if have else 'without'} it ({file}); resume with "
                f"{key}={str(have).lower()} or start a new run"
            )
    return stored


def _tensorboard(run_dir: Path):
    """A SummaryWriter, or None where TensorBoard is not installed (it is optional) or its
    installation does not import (then with a warning: training goes on without it)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    except Exception as e:  # a broken optional extra must not stop training
        warnings.warn(f"TensorBoard logging is off: importing it failed ({e!r})", stacklevel=2)
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


def train(
    config: RunConfig,
    run_dir: str | Path,
    resume: bool = False,
    task: TaskData | None = None,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train one model as ``config`` says, in ``run_dir``; ``resume`` continues its last
    checkpoint. ``on_epoch(epoch_number, row)`` is called after each evaluation (it may raise
    to stop the run, as an Optuna pruner does)."""
    run_dir = Path(run_dir)
    t = config.train
    torch.set_num_threads(t.threads)
    last_dir, best_dir = run_dir / "checkpoints" / "last", run_dir / "checkpoints" / "best"
    if resume:
        checkpoints.resolve(last_dir)  # fail early, with the path, if there is nothing to resume
    elif (run_dir / "config.yaml").exists():
        raise FileExistsError(
            f"{run_dir} holds a run already; resume it (--resume) or choose another name (--name)"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", dump_yaml(config))

    # a resumed run normalises with the statistics its checkpoint stored, not refitted ones;
    # so does a fine-tuning run (hparams.init_from): its weights' outputs are in the units of
    # the statistics they were trained with, and refitting on a narrower set (one target's
    # slices) would rescale every output and reweight the loss's channels
    if resume:
        stored = stored_normaliser(config, checkpoints.resolve(last_dir))
    elif config.model.hparams.get("init_from") is not None:
        stored = inherited_normaliser(config, config.model.hparams["init_from"])
    else:
        stored = None
    prepared = prepare_data(config, task, stored)
    torch.manual_seed(config.seed)
    model = build_model(config, prepared)
    objective = prepared.objective
    groups = optimiser_groups(objective, model)
    selected = objective.selection_term
    optimisers = {
        name: torch.optim.Adam(params, lr=t.lr, weight_decay=t.weight_decay)
        for name, (params, _) in groups.items()
    }
    state = {
        "step": 0,
        "epoch": 0,
        "batch": 0,
        "sums": {},
        "batches": 0,
        "best": math.inf,
        "best_epoch": -1,
        "best_row": {},
        "stale_epochs": 0,
    }
    rows = read_metrics(run_dir / "metrics.csv") if resume else []
    if resume:
        state = checkpoints.restore(last_dir, model, optimisers)
        rows = [r for r in rows if r["step"] <= state["step"]]  # drop rows a crash left ahead

    steps_per_epoch = len(make_loader(prepared.train_set, config.data.batch_size, True))
    total = t.steps if t.steps is not None else t.epochs * steps_per_epoch
    writer = _tensorboard(run_dir)
    bar = tqdm(
        total=total,
        initial=state["step"],
        disable=not t.progress,
        unit="step",
        desc=config.name,
        dynamic_ncols=True,
        leave=True,
    )
    status = "finished"
    model.train()
    try:
        while state["step"] < total and state["epoch"] < (t.epochs if t.steps is None else 10**12):
            epoch, started = state["epoch"], time.perf_counter()
            loader = make_loader(
                prepared.train_set,
                config.data.batch_size,
                shuffle=True,
                seed=config.seed,
                epoch=epoch,
                skip=state["batch"],
                num_workers=config.data.num_workers,
            )
            for batch in loader:
                lr = learning_rate(config, epoch, state["step"])
                for opt in optimisers.values():
                    opt.zero_grad(set_to_none=True)
                    for g in opt.param_groups:
                        g["lr"] = lr
                terms = objective(model, batch)
                named = list(groups.values())
                for i, (params, term) in enumerate(named):
                    if term not in terms:
                        raise _missing_term(objective, terms, term, "optimised term")
                    terms[term].backward(inputs=params, retain_graph=i < len(named) - 1)
                if t.grad_clip is not None:  # each optimiser's gradient (of its own term) apart
                    for params, _ in named:
                        torch.nn.utils.clip_grad_norm_(params, t.grad_clip)
                for opt in optimisers.values():
                    opt.step()
                if hasattr(model, "apply_weight_constraints"):
                    model.apply_weight_constraints()
                for k, v in terms.items():
                    state["sums"][k] = state["sums"].get(k, 0.0) + float(v.detach())
                state["batches"] += 1
                state["batch"] += 1
                state["step"] += 1
                bar.update(1)
                if selected not in terms:
                    raise _missing_term(objective, terms, selected, "selection_term")
                bar.set_postfix(epoch=epoch + 1, loss=f"{float(terms[selected].detach()):.4g}")
                if state["step"] >= total:
                    break
            finished_epoch = state["batch"] >= steps_per_epoch
            row: dict[str, Any] = {
                "epoch": epoch + 1,
                "step": state["step"],
                "lr": lr,
                "complete": int(finished_epoch),
            }
            row.update(
                {f"train_{k}": v / max(state["batches"], 1) for k, v in state["sums"].items()}
            )
            row["train_loss"] = row[f"train_{selected}"]  # train/val/sum_loss: the selection term
            if prepared.val_set is not None:
                val = evaluate(
                    model,
                    objective,
                    prepared.val_set,
                    config.data.batch_size,
                    config.data.num_workers,
                )
                row.update({f"val_{k}": v for k, v in val.items()})
                row["val_loss"] = row[f"val_{selected}"]
            else:
                row["val_loss"] = math.nan
            row["sum_loss"] = row["train_loss"] + row["val_loss"]
            row["seconds"] = time.perf_counter() - started
            figure = selection_figure(row, t.select_by)
            improved = figure < state["best"]
            if improved:
                state.update(
                    best=figure,
                    best_epoch=epoch + 1,
                    stale_epochs=0,
                    best_row={k: row[k] for k in ("train_loss", "val_loss", "sum_loss")},
                )
            else:
                state["stale_epochs"] += 1
            row["best"] = int(improved)
            rows.append(row)
            if finished_epoch:
                state.update(epoch=epoch + 1, batch=0, sums={}, batches=0)
            _write_metrics(run_dir / "metrics.csv", rows)
            if improved:
                checkpoints.save(best_dir, model, prepared.normaliser, optimisers, state)
            checkpoints.save(last_dir, model, prepared.normaliser, optimisers, state)
            if writer is not None:
                for k, v in row.items():
                    writer.add_scalar(k, v, state["step"])
            _write_summary(run_dir, config, state, "running", len(rows))
            if on_epoch is not None:
                on_epoch(epoch + 1, row)
            if t.early_stop_patience is not None and state["stale_epochs"] >= t.early_stop_patience:
                status = "early_stopped"
                break
        else:
            status = "step_budget" if t.steps is not None else "finished"
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    _write_summary(run_dir, config, state, status, len(rows))
    return TrainResult(
        run_dir,
        state["best_epoch"],
        state["best_row"],
        state["best"],
        state["step"],
        state["epoch"],
        status,
        rows,
    )


def _write_summary(run_dir: Path, config: RunConfig, state: dict, status: str, epochs: int) -> None:
    summary = {
        "name": config.name,
        "model": config.model.name,
        "task": config.data.task,
        "seed": config.seed,
        "status": status,
        "epochs": epochs,
        "step": state["step"],
        "select_by": config.train.select_by,
        "best_epoch": state["best_epoch"],
        "best": state["best_row"],
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2))


def read_run_config(run_dir: str | Path) -> RunConfig:
    path = Path(run_dir) / "config.yaml"
    try:
        return from_dict(RunConfig, read_file(path))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def with_overrides(config: RunConfig, **sections: dict[str, Any]) -> RunConfig:
    """A copy of ``config`` with fields of its sections replaced: with_overrides(c, train={...})."""
    changes = {name: replace(getattr(config, name), **fields) for name, fields in sections.items()}
    return replace(config, **changes)
