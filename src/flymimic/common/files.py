"""Atomic writes: a reader (or a crash) sees the old version or the new one, never half of one.

Each writer fills a temporary sibling named after the target and the writing process
(``.NAME.tmp-PID``) and swaps it in with ``os.replace``, which is atomic on one file system. A
folder cannot be replaced atomically while it exists, so ``replace_folder`` moves the old one
aside first (``.NAME.old-PID``) and removes it after; ``train.checkpoints.resolve`` reads the
aside copy if a crash fell between the two renames.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _sibling(path: Path, kind: str) -> Path:
    return path.with_name(f".{path.name}.{kind}-{os.getpid()}")


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` to fill a temporary file, then put it at ``path`` in one rename."""
    path = Path(path)
    tmp = _sibling(path, "tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | Path, data: Any, indent: int | None = 2) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=indent) + "\n")


def replace_folder(folder: str | Path, fill: Callable[[Path], None]) -> Path:
    """Call ``fill(tmp)`` on a new empty folder, then swap it in for ``folder``."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp, aside = _sibling(folder, "tmp"), _sibling(folder, "old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        fill(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if folder.exists():
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(folder, aside)
    os.replace(tmp, folder)
    shutil.rmtree(aside, ignore_errors=True)
    return folder


def copy_folder(source: str | Path, folder: str | Path) -> Path:
    """Copy ``source`` to ``folder`` through ``replace_folder``."""
    return replace_folder(folder, lambda tmp: shutil.copytree(source, tmp, dirs_exist_ok=True))
