"""Signs of life for long commands: a stage line with the seconds since the command started.

    say = stage_line(time.time())        # at the start of the command
    say("training cfc (with Algorithm 1)")
    # [     12 s] training cfc (with Algorithm 1)

Progress bars within a stage are tqdm's; these lines say which stage runs, so nothing is silent
for long. ``flymimic --quiet`` turns both off (:func:`set_quiet`). Wall-clock seconds
(``time.time``), so that worker processes started later print on the same clock as the command
that started them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

QUIET_VARIABLE = "FLYMIMIC_QUIET"
"""Set (to 1) by ``flymimic --quiet``: no progress bars and no stage lines, in this process and
the worker processes it starts (they inherit the environment); results and errors still print."""


def set_quiet() -> None:
    """Silence progress from here on: stage lines, and tqdm's bars through ``TQDM_DISABLE``
    (tqdm reads it when it is imported, so call this before anything imports tqdm)."""
    os.environ[QUIET_VARIABLE] = "1"
    os.environ["TQDM_DISABLE"] = "1"


def quiet() -> bool:
    """Whether ``flymimic --quiet`` asked for silence."""
    return os.environ.get(QUIET_VARIABLE, "") not in ("", "0")


def bar_disabled(progress: bool) -> bool:
    """``disable=`` for a tqdm bar the caller may switch off: off when asked or when quiet (an
    explicit ``disable=False`` would override ``TQDM_DISABLE``)."""
    return not progress or quiet()


def stage_text(started: float, message: str) -> str:
    """``[   12 s] message``: the seconds since ``started`` (a ``time.time()``)."""
    return f"[{time.time() - started:7.0f} s] {message}"


def stage_line(started: float | None) -> Callable[[str], None]:
    """A printer of stage lines on stdout timed from ``started``; None (or ``--quiet``): a
    printer of nothing."""
    if started is None or quiet():
        return lambda message: None
    return lambda message: print(stage_text(started, message), flush=True)


def countdown_text(done: int, total: int, started: float, what: str = "done") -> str:
    """``3 of 8 done, about 120 s left``: the time left at the mean pace so far (wall seconds
    since ``started``, a ``time.time()``, per job done; jobs running side by side count once)."""
    if done <= 0 or done >= total:
        return f"{done} of {total} {what}"
    left = (time.time() - started) / done * (total - done)
    return f"{done} of {total} {what}, about {left:.0f} s left"
