"""The ``flymimic`` command.

Each task contributes its own subcommands: a module listed in ``SUBCOMMANDS`` exposes
``register(subparsers)`` (or the function named after a colon) and is imported only when the
command line names it, so a broken
optional dependency of one task never breaks the others, and ``flymimic --help`` answers
without importing torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flymimic.common.cli import Parser, run_command
from flymimic.common.flags import normalise_flags, parse_command_line, route_extras
from flymimic.common.progress import set_quiet

# name on the command line -> (module with `register(subparsers)` adding that name's parser
# ("module:function" for another function than `register`),
# the one-line help `flymimic --help` shows without importing the module: so it needs no torch)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "flymimic.demo",
        "train every sequence model briefly on a small continuous-time task, then run a small "
        "fly-policy benchmark",
    ),
    "models": (
        "flymimic.nn.summary",
        "list the sequence models and their parameter counts at thesis settings",
    ),
    "flies": ("flymimic.flies.cli", "the fly world: simulate, import, show"),
    "drone": (
        "flymimic.drone.cli",
        "the simulated drone world: collect demonstrations, fly the closed-loop protocol",
    ),
    "train": (
        "flymimic.train.cli",
        "train a sequence model from a YAML/JSON config with dotted overrides",
    ),
    "tune": (
        "flymimic.train.cli:register_tune",
        "tune hyperparameters with Optuna TPE (many workers may share a study)",
    ),
    "runs": ("flymimic.train.cli:register_runs", "list training runs with their best figures"),
    "export": (
        "flymimic.export.cli",
        "export a trained policy to ONNX (or torch.export) as one closed-loop step",
    ),
}
SUBCOMMAND_MODULES: dict[str, str] = {name: module for name, (module, _) in SUBCOMMANDS.items()}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with the full subcommand ``only`` (imported) and a stub for every other.

    Every (sub)parser is a :class:`Parser` (``add_subparsers`` makes its parsers of the class of
    the parser it is called on, down to ``flymimic drone fly``), so argparse's own complaints are
    one line on stderr naming the full command, and ``args.prog`` is that command."""
    parser = Parser(
        prog="flymimic",
        description="Imitation learning of recurrent policies that act on what they perceive.",
    )
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bars or stage lines (results and errors still print); "
        "give it before the command: flymimic --quiet drone fly ...",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, summary) in SUBCOMMANDS.items():
        if name == only:
            module_name, _, function = module.partition(":")
            getattr(importlib.import_module(module_name), function or "register")(sub)
        else:
            sub.add_parser(name, help=summary)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = normalise_flags(sys.argv[1:] if argv is None else list(argv))
    command = next((a for a in argv if not a.startswith("-")), None)
    if "--quiet" in argv[: argv.index(command) if command in argv else len(argv)]:
        set_quiet()  # before the command's module (and so tqdm) is imported
    parser = build_parser(command if command in SUBCOMMAND_MODULES else None)
    args, extras = parse_command_line(parser, argv)
    if not getattr(args, "run", None):
        if extras:
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        parser.print_help()
        return 0 if args.command is None else 2

    def run() -> int:
        route_extras(args, extras)  # key=value and free-mapping flags; anything else refused
        return args.run(args)

    return run_command(args.prog, run)


if __name__ == "__main__":
    sys.exit(main())
