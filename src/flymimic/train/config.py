"""Run configuration: dataclasses with the papers' defaults, read strictly from YAML/JSON.

    config = load_config("run.yaml", overrides=["--train.lr", "3e-4", "model.name=cfc"])

Every section is a dataclass whose fields are the documentation. Reading is strict: an unknown
key or a value of the wrong type is refused with a :class:`ConfigError` that names the dotted
key and says what is allowed. ``model.hparams`` and ``data.options`` are free mappings, checked
by the model registry and the task that receive them.

The reader is :mod:`flymimic.common.config`, the one every configuration of flymimic goes
through (scenes and behaviours too).
"""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from flymimic.common.checks import at_least, more_than, within

# the reader's names stay importable from here, where the run configuration's callers look
from flymimic.common.config import (  # noqa: F401
    ConfigError,
    apply_overrides,
    convert,
    from_dict,
    parse_overrides,
    read_file,
    to_dict,
)

DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:[0-9]+)?")
"""The devices ``train.device`` names: ``flymimic.nn.device.NAMES``, repeated so that reading a
config imports no torch (whether the device is present is checked when training starts, by
:func:`flymimic.nn.device.resolve_device`)."""


@dataclass
class ModelSection:
    """The sequence model: a zoo name and its hyper-parameters."""

    name: str = "cfc"
    """a model registered in flymimic.nn (`flymimic models` lists them)"""
    hparams: dict[str, Any] = field(default_factory=dict)
    """fields of that model's Config; defaults are Table 4.1's"""


@dataclass
class DataSection:
    """The task's data, cut into training windows (Table 4.4)."""

    task: str = "oscillator"
    """a registered task name (flymimic.train.tasks) or 'package.module:function'"""
    options: dict[str, Any] = field(default_factory=dict)
    """keyword arguments of the task's loader"""
    window: int = field(default=64, metadata=at_least(1))  # Table 4.4, sequence length
    shift: int = field(default=16, metadata=at_least(1))
    """Table 4.4, data shift: frames between window starts"""
    stride: int = field(default=1, metadata=at_least(1))
    """Table 4.4, data stride: frames between samples inside a window"""
    short_episodes: Literal["pad", "drop", "error"] = "pad"
    """an episode shorter than one window: kept zero-padded with a mask, dropped, or refused"""
    validation_split: float = field(default=0.05, metadata=within(0, 1))
    """Table 4.4, fraction of episodes held out"""
    split_seed: int = 0
    """fixes which episodes validate; the same for every seed of a multi-seed run"""
    train_only_sources: list[str] = field(default_factory=list)
    """sources whose episodes never go to validation (the drone's synthetic sequences)"""
    validation_sources: list[str] = field(default_factory=list)
    """sources whose episodes all validate and never train (the flies file's val split)"""
    normalise_inputs: bool = True
    normalise_targets: bool = False
    batch_size: int = field(default=128, metadata=at_least(1))  # Table 4.4
    num_workers: int = field(default=0, metadata=at_least(0))
    """DataLoader worker processes (0 loads in the training process)"""


@dataclass
class ObjectiveSection:
    """The loss the model is trained on."""

    name: str = "mse"
    """a name in flymimic.train.objectives.OBJECTIVES: mse (behaviour cloning, the drone);
    gaussian_nll (output = [mean | log variance]); categorical_nll (output = logits, target =
    class index); and the stochastic-policy objectives of flymimic.train.rws"""
    options: dict[str, Any] = field(default_factory=dict)
    """keyword arguments of the objective, e.g. {particles: 16, ess_threshold: 0.5}"""

    def __post_init__(self) -> None:
        from flymimic.train.objectives import OBJECTIVES  # the registry decides, not a copy

        if self.name not in OBJECTIVES:
            raise ConfigError(
                f"objective.name: expected one of {', '.join(map(repr, OBJECTIVES))}, "
                f"got {self.name!r}"
            )


@dataclass
class TrainSection:
    """The optimiser, its schedule, and what picks the best checkpoint (Table 4.4)."""

    epochs: int = field(default=100, metadata=at_least(1))  # Table 4.4, initial train epochs
    steps: int | None = field(default=None, metadata=at_least(1))
    """stop after this many optimiser steps instead (None: train for `epochs`)"""
    lr: float = field(default=1e-3, metadata=more_than(0))
    lr_decay: float = field(default=0.97, metadata=more_than(0))
    """multiplicative learning-rate decay, once per epoch or once per `decay_steps` steps"""
    decay_steps: int | None = field(default=None, metadata=at_least(1))
    """None: decay every epoch; N: staircase decay every N steps (the thesis code)"""
    warmup_steps: int = field(default=0, metadata=at_least(0))
    """ramp the learning rate linearly from lr / warmup_steps to lr over the first steps
    (0: none)"""
    weight_decay: float = field(default=0.0, metadata=at_least(0))
    grad_clip: float | None = field(default=None, metadata=more_than(0))
    """clip the global gradient norm to this (None: no clipping)"""
    early_stop_patience: int | None = field(default=None, metadata=at_least(1))
    """stop after this many epochs without a better selection figure (None: never)"""
    select_by: Literal["train", "val", "sum"] = "train"
    """figure that picks checkpoints/best: the thesis found lowest train loss flew best"""
    threads: int = field(default=1, metadata=at_least(1))
    """torch's intra-op threads while training (restored afterwards); one was faster for every
    model measured on 2 cores, most of all while other jobs ran (bench/threads.py)"""
    progress: bool = True
    init_from: str | None = None
    """start from the weights of this run or checkpoint folder, and keep its normalisation (the
    fine-tuning step of Algorithm 2)"""
    head_from: str | None = None
    """start the CNN head (only) from this trained pixel policy's"""
    freeze_head: bool = False
    """train the core alone on a fixed CNN head (the drone's quick profile shares one trained
    head between architectures)"""
    device: str = "cpu"
    """where the model and batches live: cpu, cuda (GPU 0), cuda:N, or auto (cuda when
    torch.cuda.is_available(), else cpu); cpu keeps every run bit-identical across machines"""
    precision: Literal["fp32", "bf16"] = "fp32"
    """fp32, or bf16: the forward pass under CUDA bfloat16 autocast (CUDA only; weights,
    optimiser moments and losses stay float32)"""

    def __post_init__(self) -> None:
        if DEVICE_PATTERN.fullmatch(str(self.device)) is None:
            raise ConfigError(
                f"train.device: expected 'auto', 'cpu', 'cuda' or 'cuda:N' (N a GPU index), "
                f"got {self.device!r}"
            )


@dataclass
class TuneSection:
    """Optuna TPE search over the run config (Hyperparameter Tuning)."""

    trials: int = field(
        default=40, metadata=at_least(1)
    )  # "over the 40 episodes" (Hyperparameter Tuning)
    startup_trials: int = field(default=3, metadata=at_least(0))  # no pruning in the first 3 trials
    warmup_epochs: int = field(
        default=10, metadata=at_least(0)
    )  # pruning checked from the 10th epoch
    storage: str | None = None
    """an Optuna RDB URL (sqlite:///..., postgresql://user@host/db) or journal:///PATH (a journal
    file on a shared filesystem); None: sqlite file study.db in the run folder"""
    sampler_seed: int | None = None
    space: dict[str, Any] = field(default_factory=dict)
    """search-space entries replacing or adding to the model's (see flymimic.train.tune)"""


@dataclass
class RunConfig:
    """One training run: the run folder's config.yaml."""

    name: str = "run"
    """the run folder is runs/<name>/"""
    seed: int = 0
    seeds: int = field(default=1, metadata=at_least(1))
    """train this many seeds (seed, seed+1, ...) and keep the best (Algorithm 2; 5 in the thesis)"""
    model: ModelSection = field(default_factory=ModelSection)
    data: DataSection = field(default_factory=DataSection)
    objective: ObjectiveSection = field(default_factory=ObjectiveSection)
    train: TrainSection = field(default_factory=TrainSection)
    tune: TuneSection = field(default_factory=TuneSection)


TRAINING_SETTINGS = ("init_from", "head_from", "freeze_head")
"""``train`` fields that run folders written before they existed kept in ``model.hparams``."""


def with_training_settings(config: RunConfig) -> RunConfig:
    """``config`` with :data:`TRAINING_SETTINGS` found in ``model.hparams`` moved to ``train``.

    Older run folders (and callers not yet switched) put them among the model's hyperparameters;
    this runs after dotted overrides are applied, so ``model.hparams.init_from=...`` still works.
    A setting given in both places with different values is refused.
    """
    hparams = dict(config.model.hparams)
    moved: dict[str, Any] = {}
    hints = typing.get_type_hints(TrainSection)
    for name in TRAINING_SETTINGS:
        if name not in hparams:
            continue
        value = hparams.pop(name)
        value = (
            bool(value)
            if name == "freeze_head"
            else convert(
                hints[name], None if value is None else str(value), f"model.hparams.{name}"
            )
        )
        current = getattr(config.train, name)
        if current != getattr(TrainSection(), name) and current != value:
            raise ConfigError(
                f"model.hparams.{name}: {value!r} contradicts train.{name}: {current!r}; "
                f"set train.{name} only"
            )
        moved[name] = value
    if not moved:
        return config
    return dataclasses.replace(
        config,
        model=dataclasses.replace(config.model, hparams=hparams),
        train=dataclasses.replace(config.train, **moved),
    )


def load_config(
    path: str | Path | None = None, overrides: list[str] | list[tuple[str, Any]] | None = None
) -> RunConfig:
    """Read a RunConfig from a YAML/JSON file (or the defaults) and dotted overrides."""
    data = read_file(path) if path is not None else {}
    pairs = overrides or []
    if pairs and isinstance(pairs[0], str):
        pairs = parse_overrides(list(pairs))  # type: ignore[arg-type]
    data = apply_overrides(data, pairs)  # type: ignore[arg-type]
    try:
        return with_training_settings(from_dict(RunConfig, data))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}" if path is not None else str(e)) from None


def dump_yaml(config: Any) -> str:
    return yaml.safe_dump(to_dict(config), sort_keys=False)
