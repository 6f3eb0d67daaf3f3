"""Tasks by name: a task turns ``data.options`` into the episodes to train on.

    @register_task("oscillator")
    def oscillator_task(**options) -> TaskData: ...

``data.task`` is a registered name or ``"package.module:function"``. A task package (flies,
drone) registers under the ``flymimic.tasks`` entry points in ``pyproject.toml``, so train/
finds it by name without importing it or naming it.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass

from flymimic.common.registry import Registry
from flymimic.train.data import Episode
from flymimic.train.synthetic import oscillator_task

TaskLoader = Callable[..., "TaskData"]


@dataclass
class TaskData:
    sources: dict[str, list[Episode]]
    """named groups of episodes (e.g. demonstrations, synthetic)"""
    input_size: int
    target_size: int
    """target features (for class-index targets: 1)"""
    classes: int | None = None
    """number of classes for categorical targets"""


TASKS: Registry[TaskLoader] = Registry("task", group="flymimic.tasks")
TASKS.add("oscillator", oscillator_task)


def register_task(name: str, aliases: tuple[str, ...] = ()) -> Callable[[TaskLoader], TaskLoader]:
    """Register a task loader as ``name``; ``aliases`` are older names it answers to."""
    return TASKS.register(name, aliases)


def resolve_task(name: str) -> TaskLoader:
    try:
        return TASKS.get(name)  # a registered name, an entry point or an alias
    except ValueError:
        pass
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"data.task: cannot load {name!r} ({e})") from None
    raise ValueError(
        f"data.task: unknown task {name!r}; available: {', '.join(TASKS)} "
        f"or 'package.module:function'"
    )


def load_task(name: str, options: dict) -> TaskData:
    loader = resolve_task(name)
    params = inspect.signature(loader).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(options) - set(params))
        if unknown:
            raise ValueError(
                f"data.options.{unknown[0]}: unknown option of task {name!r}; "
                f"allowed: {', '.join(params)}"
            )
    return loader(**options)
