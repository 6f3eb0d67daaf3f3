"""Run independent jobs in spawned worker processes (the benchmarks train models side by side)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises SystemExit in the main thread, so the ``with`` blocks
    that own worker processes end them. By default SIGTERM ends the parent at once and leaves
    its workers running their jobs, still writing into folders that a resumed run starts again."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def map_in_processes(
    fn: Callable[[Any], Any],
    jobs: Iterable[Any],
    workers: int,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``[fn(job) for job in jobs]``, in ``workers`` spawned processes when there are more than
    one of each, else here; ``fn`` and the jobs must pickle. If the map is interrupted (an
    error, Ctrl-C, SIGTERM) the workers are terminated, not left to finish. ``on_done(index,
    result)`` runs here as each job finishes, in the order they finish. The local
    :class:`~flymimic.common.executors.Executor`'s map."""
    from flymimic.common.executors import Executor

    return Executor("local", workers).map(fn, list(jobs), on_done)
