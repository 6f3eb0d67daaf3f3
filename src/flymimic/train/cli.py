"""``flymimic train CONFIG [overrides]``: one run (or ``seeds`` runs, Algorithm 2) of a config.

flymimic train run.yaml --model.name cfc --train.lr 3e-4
flymimic train run.yaml --resume              # continue runs/<name>/ bit-for-bit
flymimic train defaults --train.epochs 5      # no file: the defaults (oscillator task)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flymimic.train.config import (
    ConfigError,
    RunConfig,
    apply_overrides,
    from_dict,
    load_config,
    parse_overrides,
    read_file,
    to_dict,
    with_training_settings,
)
from flymimic.train.multiseed import train_seeds
from flymimic.train.trainer import train


def own_options(args: argparse.Namespace, flags: tuple[str, ...], options: tuple[str, ...]) -> None:
    """Move this command's own options that came after CONFIG (and so landed among the
    dotted overrides) back onto ``args``: ``flymimic train run.yaml --resume`` works."""
    rest, i = [], 0
    while i < len(args.overrides):
        arg = args.overrides[i]
        name = arg[2:].replace("-", "_") if arg.startswith("--") else None
        if name in flags:
            setattr(args, name, True)
            i += 1
        elif name in options and i + 1 < len(args.overrides):
            setattr(args, name, args.overrides[i + 1])
            i += 2
        else:
            rest.append(arg)
            i += 1
    args.overrides = rest


def resolve_config(args: argparse.Namespace) -> tuple[RunConfig, Path]:
    """The config of a new run, or, with --resume, the run's own config.yaml + overrides."""
    if args.config == "defaults":
        args.config = None
    overrides = parse_overrides(args.overrides)
    if args.name:
        overrides.append(("name", args.name))
    if args.resume:
        base = load_config(args.config, overrides) if args.config else None
        name = base.name if base else args.name
        if not name:
            raise ConfigError("--resume needs CONFIG or --name to find the run")
        run_dir = Path(args.runs) / name
        if not (run_dir / "config.yaml").is_file():
            raise ConfigError(f"--resume: {run_dir / 'config.yaml'} not found")
        data = apply_overrides(read_file(run_dir / "config.yaml"), overrides)
        return with_training_settings(from_dict(RunConfig, data)), run_dir
    config = load_config(args.config, overrides)
    return config, Path(args.runs) / config.name


def _run(args: argparse.Namespace) -> int:
    own_options(args, ("resume", "print_config"), ("name", "runs"))
    config, run_dir = resolve_config(args)  # a ConfigError (a ValueError) goes to run_command
    if args.print_config:
        print(json.dumps(to_dict(config), indent=2))
        return 0
    # a ConfigError or ValueError, FileExistsError or FileNotFoundError goes to run_command
    if config.seeds > 1:
        summary = train_seeds(config, run_dir, resume=args.resume)
        print(f"selected seed {summary['selected_seed']} by {summary['select_by']} loss")
        for s in summary["seeds"]:
            print(
                f"  seed {s['seed']}: train {s['train_loss']:.4g}  val {s['val_loss']:.4g}  "
                f"sum {s['sum_loss']:.4g}  (best epoch {s['best_epoch']})"
            )
    else:
        r = train(config, run_dir, resume=args.resume)
        b = r.best
        print(
            f"{r.status} after {r.epochs} epochs ({r.step} steps); best epoch "
            f"{r.best_epoch} by {config.train.select_by}: train {b['train_loss']:.4g}  "
            f"val {b['val_loss']:.4g}  sum {b['sum_loss']:.4g}"
        )
    print(f"run folder: {run_dir}")
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train a sequence model from a YAML/JSON config with dotted overrides",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", help="YAML or JSON file, or 'defaults' for the built-in defaults")
    parser.add_argument(
        "overrides",
        nargs=argparse.REMAINDER,
        help="dotted overrides: --train.lr 3e-4 or train.lr=3e-4",
    )
    parser.add_argument("--resume", action="store_true", help="continue runs/<name>/")
    parser.add_argument("--name", help="run name (overrides the config's)")
    parser.add_argument("--runs", default="runs", help="folder of run folders")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config")
    parser.set_defaults(run=_run)
