"""Run independent jobs in spawned worker processes (the benchmarks train models side by side)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any


def map_in_processes(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int) -> list[Any]:
    """``[fn(job) for job in jobs]``, in ``workers`` spawned processes when there are more than
    one of each, else here; ``fn`` and the jobs must pickle. Spawned, not forked: a forked child
    would inherit the parent's torch thread pool and any live GL context."""
    jobs = list(jobs)
    if workers <= 1 or len(jobs) <= 1:
        return [fn(job) for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(fn, jobs))
