"""The ``flymimic`` command.

Each task contributes its own subcommands: a module listed in ``SUBCOMMAND_MODULES`` exposes
``register(subparsers)`` and is imported only when the command line asks for it, so a broken
optional dependency of one task never breaks the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name on the command line -> module with `register(subparsers)` adding that name's parser
SUBCOMMAND_MODULES: dict[str, str] = {
    "demo": "flymimic.demo",
    "models": "flymimic.nn.summary",
    "flies": "flymimic.flies.cli",
    "drone": "flymimic.drone.cli",
    "train": "flymimic.train.cli",
    "tune": "flymimic.train.tune",
    "runs": "flymimic.train.runs",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flymimic",
        description="Imitation learning of recurrent policies that act on what they perceive.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in SUBCOMMAND_MODULES.items():
        if only is None or name == only:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(name, help=f"(see `flymimic {name} --help`)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in SUBCOMMAND_MODULES else None)
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0 if args.command is None else 2
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
