"""``flymimic train``, ``flymimic tune`` and ``flymimic runs``: the run config on the command line.

flymimic train run.yaml --model.name cfc --train.lr 3e-4
flymimic train run.yaml train.lr=3e-4 --resume   # continue runs/<name>/ bit-for-bit
flymimic train defaults --train.epochs 5         # no file: the defaults (oscillator task)
flymimic tune run.yaml --storage postgresql://host/db
flymimic runs

Every field of the run config (:class:`flymimic.train.config.RunConfig`) is a flag
(``--train.lr``, ``--data.batch-size``) and a positional override (``train.lr=3e-4``); the values
given replace the file's. Nothing here imports torch until a command runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flymimic.common.checks import at_least
from flymimic.common.flags import POSITIONAL, add_command
from flymimic.train.config import (
    ConfigError,
    RunConfig,
    apply_overrides,
    from_dict,
    load_config,
    read_file,
    to_dict,
    with_training_settings,
)
from flymimic.train.run_folder import run_folder

Overrides = list[tuple[str, Any]]


@dataclass
class TrainCommand:
    """train a sequence model from a YAML/JSON config with dotted overrides

    Every run-config field is a flag (--train.lr 3e-4) or a positional override (train.lr=3e-4);
    the values given replace the file's."""

    config: str = field(metadata=POSITIONAL)
    """YAML or JSON file, or 'defaults' for the built-in defaults"""
    resume: bool = False
    """continue RUNS/<name>/ from its last checkpoint, with its own config.yaml"""
    runs: Path = Path("runs")
    """folder of run folders"""
    print_config: bool = False
    """print the resolved config and stop"""


@dataclass
class TuneCommand:
    """tune hyperparameters with Optuna TPE (many workers may share a study)

    Each worker started on the same study (--storage) takes the next trials; the search space
    is the model's (flymimic.train.tune.SPACES) with tune.space's entries."""

    config: str = field(metadata=POSITIONAL)
    """YAML or JSON file, or 'defaults'"""
    storage: str | None = None
    """Optuna storage: an RDB URL (sqlite:///study.db, postgresql://user@host/db) or
    journal:///PATH (a journal file on a shared filesystem); null: sqlite study.db in the run
    folder"""
    report: bool = False
    """print the best trials and write report/*.png instead of tuning"""
    runs: Path = Path("runs")
    """folder of run folders"""
    executor: Literal["local", "ray"] = "local"
    """local: this process is one worker of the study (start more on the same --storage); ray:
    this process holds the study and its trials run as Ray tasks (needs flymimic[cluster])"""
    ray_address: str | None = None
    """with --executor ray: auto, ray://HOST:PORT or HOST:PORT; default: a Ray started here"""
    workers: int = field(default=2, metadata=at_least(1))
    """with --executor ray: trials at once"""

    def __post_init__(self) -> None:
        from flymimic.common.executors import check_executor

        check_executor(self.executor, self.ray_address)


@dataclass
class RunsCommand:
    """list training runs with their best figures"""

    runs: Path = Path("runs")
    """folder of run folders"""


def _file(config: str) -> str | None:
    return None if config == "defaults" else config


def resolve_config(args: TrainCommand, overrides: Overrides) -> tuple[RunConfig, Path]:
    """The config of a new run, or, with --resume, the run's own config.yaml + overrides."""
    path = _file(args.config)
    if args.resume:
        name = load_config(path, overrides).name if path else dict(overrides).get("name")
        if not name:
            raise ConfigError("--resume needs CONFIG or --name to find the run")
        run_dir = run_folder(args.runs, name, nested=True)
        if not (run_dir / "config.yaml").is_file():
            raise ConfigError(f"--resume: {run_dir / 'config.yaml'} not found")
        data = apply_overrides(read_file(run_dir / "config.yaml"), overrides)
        return with_training_settings(from_dict(RunConfig, data)), run_dir
    config = load_config(path, overrides)
    return config, run_folder(args.runs, config.name, nested=True)


def run_train(args: TrainCommand, overrides: Overrides) -> int:
    config, run_dir = resolve_config(args, overrides)  # a ConfigError goes to run_command
    if args.print_config:
        print(json.dumps(to_dict(config), indent=2))
        return 0
    if config.seeds > 1:
        from flymimic.train.multiseed import train_seeds

        summary = train_seeds(config, run_dir, resume=args.resume)
        print(f"selected seed {summary['selected_seed']} by {summary['select_by']} loss")
        for s in summary["seeds"]:
            print(
                f"  seed {s['seed']}: train {s['train_loss']:.4g}  val {s['val_loss']:.4g}  "
                f"sum {s['sum_loss']:.4g}  (best epoch {s['best_epoch']})"
            )
    else:
        from flymimic.train.trainer import train

        r = train(config, run_dir, resume=args.resume)
        b = r.best
        print(
            f"{r.status} after {r.epochs} epochs ({r.step} steps); best epoch "
            f"{r.best_epoch} by {config.train.select_by}: train {b['train_loss']:.4g}  "
            f"val {b['val_loss']:.4g}  sum {b['sum_loss']:.4g}"
        )
    print(f"run folder: {run_dir}")
    return 0


def run_tune(args: TuneCommand, overrides: Overrides) -> int:
    from flymimic.train.tune import report, tune, tune_on_ray

    config = load_config(_file(args.config), overrides)  # a ConfigError goes to run_command
    run_dir = run_folder(args.runs, config.name, nested=True)
    if args.report:
        print(report(config, run_dir, args.storage))
        return 0
    if args.executor == "ray":
        ran = tune_on_ray(config, run_dir, args.storage, args.workers, args.ray_address)
        print(f"Ray ran {ran} trial(s); `flymimic tune {args.config} --report` summarises")
        return 0
    ran = tune(config, run_dir, args.storage)
    print(f"this worker ran {ran} trial(s); `flymimic tune {args.config} --report` summarises")
    return 0


def run_runs(args: RunsCommand) -> int:
    from flymimic.train.runs import format_table, list_runs

    rows = list_runs(args.runs)
    if not rows:
        print(f"no runs under {args.runs}/")
        return 0
    print(format_table(rows))
    return 0


def register(subparsers: Any) -> None:
    add_command(subparsers, "train", run_train, TrainCommand, RunConfig)


def register_tune(subparsers: Any) -> None:
    add_command(subparsers, "tune", run_tune, TuneCommand, RunConfig)


def register_runs(subparsers: Any) -> None:
    add_command(subparsers, "runs", run_runs, RunsCommand)
