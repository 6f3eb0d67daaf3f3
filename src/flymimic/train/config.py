"""Run configuration: dataclasses with the papers' defaults, read strictly from YAML/JSON.

    config = load_config("run.yaml", overrides=["--train.lr", "3e-4", "model.name=cfc"])

Every section is a dataclass whose fields are the documentation. Reading is strict: an unknown
key or a value of the wrong type is refused with a :class:`ConfigError` that names the dotted
key and says what is allowed. ``model.hparams`` and ``data.options`` are free mappings, checked
by the model registry and the task that receive them.

We keep this ~150-line loader instead of a config library: the rules (dotted keys, Literal
choices, Optional, nested dataclasses) are all we need and its error messages are ours.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


@dataclass
class ModelSection:
    name: str = "cfc"
    """a model registered in flymimic.nn (`flymimic models` lists them)"""
    hparams: dict[str, Any] = field(default_factory=dict)
    """fields of that model's Config; defaults are Table 4.1's"""


@dataclass
class DataSection:
    task: str = "oscillator"
    """a registered task name (flymimic.train.tasks) or 'package.module:function'"""
    options: dict[str, Any] = field(default_factory=dict)
    """keyword arguments of the task's loader"""
    window: int = 64  # Table 4.4, sequence length
    shift: int = 16  # Table 4.4, data shift: frames between window starts
    stride: int = 1  # Table 4.4, data stride: frames between samples inside a window
    short_episodes: Literal["pad", "drop", "error"] = "pad"
    """an episode shorter than one window: kept zero-padded with a mask, dropped, or refused"""
    validation_split: float = 0.05  # Table 4.4, fraction of episodes held out
    split_seed: int = 0
    """fixes which episodes validate; the same for every seed of a multi-seed run"""
    train_only_sources: list[str] = field(default_factory=list)
    """sources whose episodes never go to validation (the drone's synthetic sequences)"""
    validation_sources: list[str] = field(default_factory=list)
    """sources whose episodes all validate and never train (the flies file's val split)"""
    normalise_inputs: bool = True
    normalise_targets: bool = False
    batch_size: int = 128  # Table 4.4
    num_workers: int = 0
    """DataLoader worker processes (0 loads in the training process)"""


@dataclass
class ObjectiveSection:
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
    epochs: int = 100  # Table 4.4, initial train epochs
    steps: int | None = None
    """stop after this many optimiser steps instead (None: train for `epochs`)"""
    lr: float = 1e-3
    lr_decay: float = 0.97
    """multiplicative learning-rate decay, once per epoch or once per `decay_steps` steps"""
    decay_steps: int | None = None
    """None: decay every epoch; N: staircase decay every N steps (the thesis code)"""
    warmup_steps: int = 0
    """ramp the learning rate linearly from lr / warmup_steps to lr over the first steps
    (0: none)"""
    weight_decay: float = 0.0
    grad_clip: float | None = None
    """clip the global gradient norm to this (None: no clipping)"""
    early_stop_patience: int | None = None
    """stop after this many epochs without a better selection figure (None: never)"""
    select_by: Literal["train", "val", "sum"] = "train"
    """figure that picks checkpoints/best: the thesis found lowest train loss flew best"""
    threads: int = 2
    """torch's intra-op threads while training (restored afterwards)"""
    progress: bool = True
    init_from: str | None = None
    """start from the weights of this run or checkpoint folder, and keep its normalisation (the
    fine-tuning step of Algorithm 2)"""
    head_from: str | None = None
    """start the CNN head (only) from this trained pixel policy's"""
    freeze_head: bool = False
    """train the core alone on a fixed CNN head (the drone's quick profile shares one trained
    head between architectures)"""


@dataclass
class TuneSection:
    trials: int = 40  # "over the 40 episodes" (Hyperparameter Tuning)
    startup_trials: int = 3  # no pruning in the first 3 trials
    warmup_epochs: int = 10  # pruning checked from the 10th epoch
    storage: str | None = None
    """an Optuna RDB URL; None: sqlite file study.db in the run folder"""
    sampler_seed: int | None = None
    space: dict[str, Any] = field(default_factory=dict)
    """search-space entries replacing or adding to the model's (see flymimic.train.tune)"""


@dataclass
class RunConfig:
    name: str = "run"
    """the run folder is runs/<name>/"""
    seed: int = 0
    seeds: int = 1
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
            else _convert(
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


# ----------------------------------------------------------------------------- reading
def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping with keys " + ", ".join(f.name for f in dataclasses.fields(tp))
    if origin is list:
        return f"a list of {_describe(typing.get_args(tp)[0])}"
    if origin is dict:
        return "a mapping"
    return {
        int: "an integer",
        float: "a number",
        str: "a string",
        bool: "true or false",
        Any: "any value",
    }.get(tp, str(tp))


def _convert(tp: Any, value: Any, key: str) -> Any:
    """``value`` checked (and where lossless converted) to the field type ``tp``."""
    wrong = ConfigError(f"{key}: expected {_describe(tp)}, got {value!r}")
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, key)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise wrong
        return value
    if origin in (typing.Union, types.UnionType):
        return _convert_union(typing.get_args(tp), value, key, wrong)
    if origin is list:
        if not isinstance(value, list | tuple):
            raise wrong
        (item,) = typing.get_args(tp)
        return [_convert(item, v, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise wrong
        return dict(value)
    if tp in _SCALARS:
        return _SCALARS[tp](value, wrong)
    raise ConfigError(f"{key}: unsupported field type {tp}")  # a bug in a section, not in input


def _convert_union(args: tuple, value: Any, key: str, wrong: ConfigError) -> Any:
    """The first member of ``args`` that accepts ``value`` (None only where NoneType is one)."""
    if value is None:
        if type(None) in args:
            return None
        raise wrong
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _convert(arg, value, key)
        except ConfigError:
            pass
    raise wrong


def _exactly(kind: type) -> Callable[[Any, ConfigError], Any]:
    """A checker accepting instances of ``kind`` only (bool is not an int here)."""

    def check(value: Any, wrong: ConfigError) -> Any:
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise wrong
        return value

    return check


def _number(value: Any, wrong: ConfigError) -> float:
    if isinstance(value, str):  # YAML 1.1 reads 3e-4 (no dot) as a string
        try:
            return float(value)
        except ValueError:
            raise wrong from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise wrong
    return float(value)


_SCALARS: dict[type, Callable[[Any, ConfigError], Any]] = {
    bool: _exactly(bool),
    int: _exactly(int),
    float: _number,
    str: _exactly(str),
}


def from_dict(cls: type, data: Any, prefix: str = "") -> Any:
    """Build the dataclass ``cls`` from ``data``, refusing unknown keys and wrong types."""
    where = prefix or "config"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected {_describe(cls)}, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(f"{key}: unknown key; allowed: {', '.join(fields)}")
    kwargs = {}
    for name in fields:
        if name in data:
            key = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _convert(hints[name], data[name], key)
    return cls(**kwargs)


def to_dict(config: Any) -> dict[str, Any]:
    return dataclasses.asdict(config)


def _parse_value(text: str) -> Any:
    """A command-line value: numbers as numbers (also '3e-4', which YAML 1.1 reads as a string),
    otherwise YAML (true, null, [1, 2], {a: 1})."""
    for parse in (int, float):
        try:
            return parse(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def parse_overrides(args: list[str]) -> list[tuple[str, Any]]:
    """``['--train.lr', '3e-4', 'model.name=cfc', '--a.b=1']`` -> [(key, value), ...]."""
    pairs, i = [], 0
    while i < len(args):
        arg = args[i]
        body = arg[2:] if arg.startswith("--") else arg
        if "=" in body:
            key, text = body.split("=", 1)
            i += 1
        elif arg.startswith("--") and i + 1 < len(args):
            key, text = body, args[i + 1]
            i += 2
        else:
            raise ConfigError(f"override {arg!r}: write --key value or key=value")
        pairs.append((key, _parse_value(text)))
    return pairs


def apply_overrides(data: dict[str, Any], overrides: list[tuple[str, Any]]) -> dict[str, Any]:
    """Set dotted keys in a nested dict (a copy); the result is validated by :func:`from_dict`."""
    data = json.loads(json.dumps(data))
    for key, value in overrides:
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{key}: {part} is not a section")
            node = child
        node[parts[-1]] = value
    return data


def read_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as e:
        raise ConfigError(
            f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'}: {e}"
        ) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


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
