"""Things selected by a registered name: tasks, objectives, sequence models, stochastic policies.

A registry maps names to objects. A package outside the layer that owns a registry (a task
package for ``train``'s tasks) plugs in without that layer importing it: it registers under an
entry-point group in ``pyproject.toml``, and the registry imports the entry point the first time
its name is asked for. ``aliases`` keep old names working (a run folder written before a module
moved names the task by its old ``module:function`` path).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Names -> objects of one ``kind`` ("task", "sequence model"), extended by the entry points of
    ``group``. ``get`` raises ``ValueError`` naming what was asked for and what is available."""

    def __init__(self, kind: str, group: str | None = None) -> None:
        self.kind = kind
        self.group = group
        self._items: dict[str, T] = {}
        self._aliases: dict[str, str] = {}

    def add(self, name: str, item: T, aliases: tuple[str, ...] = ()) -> T:
        if self._items.get(name, item) is not item:
            raise ValueError(f"{self.kind} {name!r} is registered twice")
        self._items[name] = item
        self._aliases.update(dict.fromkeys(aliases, name))
        return item

    def remove(self, name: str) -> None:
        """Forget ``name`` and its aliases (a test's temporary entry)."""
        del self._items[name]
        self._aliases = {a: n for a, n in self._aliases.items() if n != name}

    def register(self, name: str, aliases: tuple[str, ...] = ()) -> Callable[[T], T]:
        """Decorator form of ``add``."""
        return lambda item: self.add(name, item, aliases)

    def get(self, name: str) -> T:
        if name not in self._items and name not in self._aliases:
            self._load_plugins(name)
        name = self._aliases.get(name, name)
        if name not in self._items:
            raise ValueError(f"unknown {self.kind} {name!r}; available: {', '.join(self.names())}")
        return self._items[name]

    def names(self) -> list[str]:
        plugins = [ep.name for ep in self._entry_points()]
        return list(dict.fromkeys([*self._items, *plugins]))

    def __contains__(self, name: str) -> bool:
        try:
            self.get(name)
        except ValueError:
            return False
        return True

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def _entry_points(self):
        return entry_points(group=self.group) if self.group else ()

    def _load_plugins(self, name: str) -> None:
        """Import the entry point called ``name``; for an unknown name (maybe an alias), all."""
        eps = list(self._entry_points())
        for ep in [e for e in eps if e.name == name] or eps:
            item = ep.load()
            if ep.name not in self._items:
                self.add(ep.name, item)
