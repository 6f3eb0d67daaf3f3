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
    one of each, else here; ``fn`` and the jobs must pickle. Spawned, not forked: a forked child
    would inherit the parent's torch thread pool and any live GL context. If the map is
    interrupted (an error, Ctrl-C, SIGTERM) the workers are terminated, not left to finish.
    ``on_done(index, result)`` runs here as each job finishes, in the order they finish."""
    jobs = list(jobs)
    on_done = on_done or (lambda index, result: None)
    if workers <= 1 or len(jobs) <= 1:
        results = []
        for i, job in enumerate(jobs):
            results.append(fn(job))
            on_done(i, results[-1])
        return results
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with sigterm_raises():
        pool = ProcessPoolExecutor(
            min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")
        )
        try:
            futures = [pool.submit(fn, job) for job in jobs]
            pending = set(futures)
            while pending:  # a failure surfaces at once, not after the jobs before it
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=futures.index):
                    if f.exception() is not None:
                        raise f.exception()
                    on_done(futures.index(f), f.result())
            return [f.result() for f in futures]
        except BaseException:
            # shutdown() alone waits for the running jobs; the executor has no public kill
            # before Python 3.14
            for process in list((pool._processes or {}).values()):
                process.terminate()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
