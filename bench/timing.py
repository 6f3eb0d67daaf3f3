"""Timing shared by the bench scripts: every step timed in turn once per round, so all of them
see the same machine load (the VM's speed drifts by up to 2x between minutes)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def interleaved_medians(
    steps: dict[str, Callable[[], None]], repeats: int, warmup: int = 2
) -> dict[str, float]:
    """Median seconds per call of each step; the order is reversed on odd rounds."""
    for _ in range(warmup):
        for fn in steps.values():
            fn()
    times: dict[str, list[float]] = {k: [] for k in steps}
    for i in range(repeats):
        order = list(steps) if i % 2 == 0 else list(steps)[::-1]
        for k in order:
            start = time.perf_counter()
            steps[k]()
            times[k].append(time.perf_counter() - start)
    return {k: statistics.median(v) for k, v in times.items()}
