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

Devices: ``train.device`` (:func:`training_device`) holds the model, its optimiser moments and
each batch (copied from pinned memory, asynchronously); the model is built, initialised and
fitted to its data (:meth:`adapt`) on the CPU first, so a seed starts from the same weights on
every device. ``train.precision: bf16`` runs the objective's forward pass under CUDA bfloat16
autocast; gradients flow into float32 weights. On the CPU nothing is moved or cast, and a run is
bit-identical to one made before devices existed.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from flymimic.common.files import (
    atomic_write_json,
    atomic_write_text,
    non_finite_keys,
    replace_non_finite,
)
from flymimic.common.progress import bar_disabled
from flymimic.nn import build_any
from flymimic.nn.device import module_device, resolve_device, to_device
from flymimic.train import checkpoints
from flymimic.train.config import (
    ConfigError,
    RunConfig,
    TrainSection,
    dump_yaml,
    from_dict,
    read_file,
    with_training_settings,
)
from flymimic.train.curves import read_metrics, write_curves
from flymimic.train.data import Normaliser, WindowDataset, make_loader, split_episodes
from flymimic.train.objectives import Objective, make_objective
from flymimic.train.run_folder import check_name, check_resume, holds_run, run_lock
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

    Why warm up: Adam's first updates move every weight by about lr whatever its gradient, which
    can push every unit of a ReLU layer (a CNN head's last) below zero for good; a ramp keeps
    the first steps small while the moment estimates settle."""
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
    """The model ``model.name`` with ``model.hparams`` (``flymimic.nn.build_any``), started as
    the ``train`` section says: from ``init_from``'s weights, with ``head_from``'s CNN head, or
    fitted to the training windows (:meth:`adapt`); ``freeze_head`` then fixes the head."""
    t = config.train
    if (t.head_from is not None or t.freeze_head) and "head" not in config.model.hparams:
        raise ConfigError(
            "train.head_from / train.freeze_head need a CNN head (model.hparams.head)"
        )
    output_size = prepared.objective.output_size(prepared.task.target_size)
    try:
        model = build_any(
            config.model.name, prepared.task.input_size, output_size, **config.model.hparams
        )
    except (TypeError, ValueError) as e:
        raise ConfigError(f"model.hparams: {e}") from None
    if t.init_from is not None:
        model.load_state_dict(checkpoints.load_trained(t.init_from).model.state_dict())
    if t.head_from is not None:
        donor = checkpoints.load_trained(t.head_from).model
        try:
            model.load_head_from(donor, where=f"train.head_from: {t.head_from}")
        except ValueError as e:
            raise ConfigError(str(e)) from None
    if t.init_from is None and t.head_from is None:
        model.adapt(prepared.train_set)  # statistics a fresh model keeps of its data
    if t.freeze_head:
        model.freeze_head()
    return model


def training_device(train: TrainSection) -> torch.device:
    """The device ``train.device`` names, present on this machine (else a ConfigError saying
    why); ``train.precision: bf16`` is refused unless it is a GPU (autocast to bfloat16 is
    CUDA's here: on a CPU it would be slower and change every figure)."""
    device = resolve_device(train.device, "train.device")
    if train.precision == "bf16" and device.type != "cuda":
        raise ConfigError(
            f"train.precision: bf16 needs CUDA, but this run trains on the cpu (train.device: "
            f"{train.device!r}); use train.precision=fp32, or train.device=cuda on a GPU"
        )
    return device


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """bfloat16 autocast on CUDA for ``precision`` bf16; otherwise nothing changes."""
    if precision == "bf16" and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def _fork_rng(device: torch.device) -> contextlib.AbstractContextManager:
    """Restore the CPU generator (and ``device``'s, a GPU's) on leaving."""
    return torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else [])


@torch.no_grad()
def evaluate(
    model: torch.nn.Module,
    objective: Objective,
    dataset: WindowDataset,
    batch_size: int,
    num_workers: int = 0,
    precision: str = "fp32",
) -> dict[str, float]:
    """Frame-weighted mean of every term over ``dataset``, in eval mode, without touching the
    global RNG (nor the model's GPU's); batches go to the model's device."""
    was_training = model.training
    model.eval()
    device = module_device(model)
    sums: dict[str, float] = {}
    frames = 0.0
    loader = make_loader(
        dataset, batch_size, False, num_workers=num_workers, pin_memory=device.type == "cuda"
    )
    with _fork_rng(device), autocast(device, precision):
        for batch in loader:
            batch = to_device(batch, device)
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


@dataclass
class LoopState:
    """Where training stands: what every checkpoint stores (``state.json``'s ``trainer``) and a
    resumed run starts from."""

    step: int = 0
    epoch: int = 0  # epochs completed
    batch: int = 0  # batches of the current epoch done (a resumed loader skips them)
    sums: dict[str, float] = field(default_factory=dict)  # each term summed over those batches
    batches: int = 0  # how many batches ``sums`` holds
    best: float = math.inf  # the selection figure of checkpoints/best
    best_epoch: int = -1
    best_row: dict[str, float] = field(default_factory=dict)  # its train/val/sum_loss
    stale_epochs: int = 0  # evaluations since the last improvement (early stopping)

    def to_dict(self) -> dict[str, Any]:
        """As ``state.json`` stores it: a non-finite figure (``best`` before the first
        evaluation, a diverged loss) as the string ``float()`` reads back."""
        return replace_non_finite(asdict(self), "string")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LoopState:
        """Read :meth:`to_dict` (or an older ``state.json``, which wrote bare NaN/Infinity)."""
        state = cls(**data)
        state.best = float(state.best)
        state.sums = {k: float(v) for k, v in state.sums.items()}
        state.best_row = {k: float(v) for k, v in state.best_row.items()}
        return state


@dataclass
class Training:
    """One run's fixed parts, built before the first step."""

    config: RunConfig
    run_dir: Path
    prepared: Prepared
    model: torch.nn.Module
    groups: dict[str, tuple[list[torch.nn.Parameter], str]]  # optimiser -> (params, term)
    optimisers: dict[str, torch.optim.Optimizer]
    steps_per_epoch: int
    total_steps: int
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def objective(self) -> Objective:
        return self.prepared.objective

    def save(self, folder: Path, state: LoopState) -> None:
        checkpoints.save(
            folder, self.model, self.prepared.normaliser, self.optimisers, state.to_dict()
        )


def train(
    config: RunConfig,
    run_dir: str | Path,
    resume: bool = False,
    task: TaskData | None = None,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train one model as ``config`` says, in ``run_dir``; ``resume`` continues its last
    checkpoint. ``on_epoch(epoch_number, row)`` is called after each evaluation (it may raise
    to stop the run, as an Optuna pruner does). Runs on ``train.threads`` torch threads and
    restores the caller's count afterwards.

    The folder is locked for the duration (:func:`run_folder.run_lock`); ``config.yaml`` is
    written once data and model are built (and, resuming, the checkpoint restored), so a start
    that fails before leaves no run behind. SIGINT or SIGTERM mark the run ``interrupted``."""
    check_name(config.name, nested=True)
    run_dir = Path(run_dir)
    created = not run_dir.exists()
    threads = torch.get_num_threads()
    torch.set_num_threads(config.train.threads)
    try:
        with run_lock(run_dir), terminate_as_interrupt():
            return _train(config, run_dir, resume, task, on_epoch)
    except BaseException:
        if created and run_dir.is_dir() and not any(run_dir.iterdir()):
            run_dir.rmdir()  # a start that failed leaves nothing
        raise
    finally:
        torch.set_num_threads(threads)


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt, as SIGINT does, while in this block (main thread
    only: signal handlers cannot be set elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _train(
    config: RunConfig,
    run_dir: Path,
    resume: bool,
    task: TaskData | None,
    on_epoch: Callable[[int, dict[str, float]], None] | None,
) -> TrainResult:
    config = with_training_settings(config)
    check_run_dir(config, run_dir, resume)
    run = _set_up(config, run_dir, resume, task)
    state, rows = LoopState(), []
    if resume:
        state = LoopState.from_dict(checkpoints.restore(_last(run_dir), run.model, run.optimisers))
        rows = [r for r in read_metrics(run_dir / "metrics.csv") if r["step"] <= state.step]
    else:
        for stale in ("metrics.csv", "summary.json"):  # of a start that died before a checkpoint
            (run_dir / stale).unlink(missing_ok=True)
    atomic_write_text(run_dir / "config.yaml", dump_yaml(config))
    try:
        status = _run_epochs(run, state, rows, on_epoch)
        if rows:
            write_curves(run_dir)  # before the summary says finished: a run's last output
    except KeyboardInterrupt:
        mark_status(run_dir, config, "interrupted")
        raise
    except Exception as e:
        if _caused_by_interrupt(e):  # inside C code (an import) the interrupt surfaces as a cause
            mark_status(run_dir, config, "interrupted")
            raise KeyboardInterrupt from e
        mark_status(run_dir, config, "failed")
        raise
    _write_summary(run_dir, config, state, status, len(rows))
    return TrainResult(
        run_dir, state.best_epoch, state.best_row, state.best, state.step, state.epoch, status, rows
    )


def _caused_by_interrupt(error: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among ``error``'s causes (``raise ... from``) or the
    exceptions it was raised while handling."""
    seen: set[int] = set()
    e: BaseException | None = error
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _run_epochs(
    run: Training,
    state: LoopState,
    rows: list[dict[str, Any]],
    on_epoch: Callable[[int, dict[str, float]], None] | None,
) -> str:
    """:func:`_epochs` with the progress bar and TensorBoard writer around it."""
    config = run.config
    writer = _tensorboard(run.run_dir)
    bar = tqdm(
        total=run.total_steps,
        initial=state.step,
        disable=bar_disabled(config.train.progress),
        unit="step",
        desc=config.name,
        dynamic_ncols=True,
        leave=True,
    )
    run.model.train()
    try:
        return _epochs(run, state, rows, bar, writer, on_epoch)
    finally:
        bar.close()
        if writer is not None:
            writer.close()


def _last(run_dir: Path) -> Path:
    return run_dir / "checkpoints" / "last"


def check_run_dir(
    config: RunConfig, run_dir: Path, resume: bool, own_checkpoint: bool = True
) -> None:
    """Refuse a new run where a run with checkpoints is (a folder whose run died before its
    first checkpoint may be started again), a resume without a checkpoint (``own_checkpoint``;
    a multi-seed folder keeps its seeds' checkpoints in their folders), and a resume with a
    config that differs from the stored one in what may not change."""
    if not resume:
        if holds_run(run_dir):
            raise FileExistsError(
                f"{run_dir} holds a run already; resume it (--resume) or choose another "
                "name (--name)"
            )
        return
    if own_checkpoint and not (_last(run_dir) / "config.json").is_file():
        raise FileNotFoundError(
            f"{run_dir}: no checkpoint to resume (the run never finished an epoch); "
            "start it again without --resume"
        )
    file = run_dir / "config.yaml"
    if not file.is_file():
        raise FileNotFoundError(f"{file}: missing; cannot tell what the run to resume was")
    check_resume(read_run_config(run_dir), config, file)


def _set_up(config: RunConfig, run_dir: Path, resume: bool, task: TaskData | None) -> Training:
    """Data, model and optimisers. A resumed run normalises with the statistics its checkpoint
    stored, not refitted ones; so does a fine-tuning run (``train.init_from``): its weights'
    outputs are in the units of the statistics they were trained with, and refitting on a
    narrower set (one target's slices) would rescale every output and reweight the loss's
    channels."""
    t = config.train
    device = training_device(t)  # before the data: a missing GPU is told at once
    if resume:
        stored = stored_normaliser(config, checkpoints.resolve(_last(run_dir)))
    elif t.init_from is not None:
        stored = inherited_normaliser(config, t.init_from)
    else:
        stored = None
    prepared = prepare_data(config, task, stored)
    torch.manual_seed(config.seed)
    model = build_model(config, prepared).to(device)  # built on the CPU: the same weights
    groups = optimiser_groups(prepared.objective, model)
    optimisers = {
        name: torch.optim.Adam(params, lr=t.lr, weight_decay=t.weight_decay)
        for name, (params, _) in groups.items()
    }
    steps_per_epoch = len(make_loader(prepared.train_set, config.data.batch_size, True))
    total = t.steps if t.steps is not None else t.epochs * steps_per_epoch
    return Training(
        config, run_dir, prepared, model, groups, optimisers, steps_per_epoch, total, device
    )


def _epochs(
    run: Training,
    state: LoopState,
    rows: list[dict[str, Any]],
    bar: tqdm,
    writer: Any,
    on_epoch: Callable[[int, dict[str, float]], None] | None,
) -> str:
    """Train and evaluate epoch by epoch until the budget is spent; return the run's status:
    finished | early_stopped | step_budget."""
    t = run.config.train
    epochs = t.epochs if t.steps is None else 10**12  # a step budget ends the run instead
    while state.step < run.total_steps and state.epoch < epochs:
        epoch, started = state.epoch, time.perf_counter()
        lr = _train_epoch(run, state, bar)
        row = _epoch_row(run, state, lr)
        row["seconds"] = time.perf_counter() - started
        _record(run, state, rows, row, writer)
        if on_epoch is not None:
            on_epoch(epoch + 1, row)
        if t.early_stop_patience is not None and state.stale_epochs >= t.early_stop_patience:
            return "early_stopped"
    return "step_budget" if t.steps is not None else "finished"


def _train_epoch(run: Training, state: LoopState, bar: tqdm) -> float:
    """The rest of epoch ``state.epoch`` (or as much of it as the step budget allows); returns
    the learning rate of its last step."""
    config, epoch = run.config, state.epoch
    selected = run.objective.selection_term
    lr = learning_rate(config, epoch, state.step)
    loader = make_loader(
        run.prepared.train_set,
        config.data.batch_size,
        shuffle=True,
        seed=config.seed,
        epoch=epoch,
        skip=state.batch,
        num_workers=config.data.num_workers,
        pin_memory=run.device.type == "cuda",
    )
    for batch in loader:
        lr = learning_rate(config, epoch, state.step)
        terms = _step(run, batch, lr)
        for k, v in terms.items():
            state.sums[k] = state.sums.get(k, 0.0) + float(v.detach())
        state.batches += 1
        state.batch += 1
        state.step += 1
        bar.update(1)
        if selected not in terms:
            raise _missing_term(run.objective, terms, selected, "selection_term")
        bar.set_postfix(epoch=epoch + 1, loss=f"{float(terms[selected].detach()):.4g}")
        if state.step >= run.total_steps:
            break
    return lr


def _step(run: Training, batch: dict[str, torch.Tensor], lr: float) -> dict[str, torch.Tensor]:
    """One optimiser step of every optimiser, each on the gradient of its own term."""
    for opt in run.optimisers.values():
        opt.zero_grad(set_to_none=True)
        for g in opt.param_groups:
            g["lr"] = lr
    with autocast(run.device, run.config.train.precision):
        terms = run.objective(run.model, to_device(batch, run.device))
    named = list(run.groups.values())
    for i, (params, term) in enumerate(named):
        if term not in terms:
            raise _missing_term(run.objective, terms, term, "optimised term")
        terms[term].backward(inputs=params, retain_graph=i < len(named) - 1)
    if run.config.train.grad_clip is not None:  # each optimiser's gradient (of its own term)
        for params, _ in named:
            torch.nn.utils.clip_grad_norm_(params, run.config.train.grad_clip)
    for opt in run.optimisers.values():
        opt.step()
    run.model.apply_weight_constraints()
    return terms


def _epoch_row(run: Training, state: LoopState, lr: float) -> dict[str, Any]:
    """The metrics row of the evaluation that ends an epoch (or a step budget): mean training
    terms, validation terms, and ``train/val/sum_loss``, the selection term's."""
    config, selected = run.config, run.objective.selection_term
    row: dict[str, Any] = {
        "epoch": state.epoch + 1,
        "step": state.step,
        "lr": lr,
        "complete": int(state.batch >= run.steps_per_epoch),
    }
    row.update({f"train_{k}": v / max(state.batches, 1) for k, v in state.sums.items()})
    row["train_loss"] = row[f"train_{selected}"]
    if run.prepared.val_set is not None:
        val = evaluate(
            run.model,
            run.objective,
            run.prepared.val_set,
            config.data.batch_size,
            config.data.num_workers,
            config.train.precision,
        )
        row.update({f"val_{k}": v for k, v in val.items()})
        row["val_loss"] = row[f"val_{selected}"]
    else:
        row["val_loss"] = math.nan
    row["sum_loss"] = row["train_loss"] + row["val_loss"]
    return row


def _record(
    run: Training, state: LoopState, rows: list[dict[str, Any]], row: dict[str, Any], writer: Any
) -> None:
    """Select on ``row``, close the epoch if it is complete, and write metrics, checkpoints,
    TensorBoard scalars and the summary."""
    figure = selection_figure(row, run.config.train.select_by)
    improved = figure < state.best
    if improved:
        state.best, state.best_epoch, state.stale_epochs = figure, row["epoch"], 0
        state.best_row = {k: row[k] for k in ("train_loss", "val_loss", "sum_loss")}
    else:
        state.stale_epochs += 1
    row["best"] = int(improved)
    rows.append(row)
    if row["complete"]:
        state.epoch, state.batch, state.sums, state.batches = state.epoch + 1, 0, {}, 0
    _write_metrics(run.run_dir / "metrics.csv", rows)
    if improved:
        run.save(run.run_dir / "checkpoints" / "best", state)
    run.save(_last(run.run_dir), state)
    if writer is not None:
        for k, v in row.items():
            writer.add_scalar(k, v, state.step)
    _write_summary(run.run_dir, run.config, state, "running", len(rows))


def _write_summary(
    run_dir: Path, config: RunConfig, state: LoopState, status: str, epochs: int
) -> None:
    """``summary.json``; a figure that is not finite is written as null and listed under
    ``non_finite`` with what it was (a NaN val_loss: the run has no validation set)."""
    summary = {
        "name": config.name,
        "model": config.model.name,
        "task": config.data.task,
        "seed": config.seed,
        "status": status,
        "epochs": epochs,
        "step": state.step,
        "select_by": config.train.select_by,
        "best_epoch": state.best_epoch,
        "best": state.best_row,
    }
    non_finite = non_finite_keys(summary)
    if non_finite:
        summary["non_finite"] = non_finite
    atomic_write_json(run_dir / "summary.json", summary, non_finite="null")


def mark_status(run_dir: Path, config: RunConfig, status: str) -> None:
    """Set the status of ``run_dir/summary.json`` (that of the last checkpoint) to ``status``
    (``interrupted``, ``failed``, or a caller's, e.g. ``pruned``)."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = None
    if not isinstance(summary, dict):
        _write_summary(run_dir, config, LoopState(), status, 0)
        return
    summary["status"] = status
    atomic_write_json(run_dir / "summary.json", summary, non_finite="null")


def read_run_config(run_dir: str | Path) -> RunConfig:
    path = Path(run_dir) / "config.yaml"
    try:
        return with_training_settings(from_dict(RunConfig, read_file(path)))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def with_overrides(config: RunConfig, **sections: dict[str, Any]) -> RunConfig:
    """A copy of ``config`` with fields of its sections replaced: with_overrides(c, train={...})."""
    changes = {name: replace(getattr(config, name), **fields) for name, fields in sections.items()}
    return replace(config, **changes)
