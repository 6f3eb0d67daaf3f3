"""The flies training task: demonstrations of a flies HDF5 file as trainer episodes.

    data:
      task: flies
      options: {path: data/flies.h5, split: train}
      window: 200
      shift: 200

Each episode is one of the file's training windows (``/windows/<split>``, one fly, 200 steps,
fly identities balanced, arenas never shared between splits): inputs x_t = the 151 perception
values, targets y_t = the 9 actions. The previous action y_{t-1} is *not* appended to the
inputs: vrnn and srnn feed their own y_{t-1} inside (teacher-forced from the targets), and a
deterministic zoo policy (``gaussian_nll``) is the paper's π(y_t | x_{≤t}) on perception
alone, exactly as :mod:`flymimic.flies.eval.continuation` drives them in closed loop.

Steps the wall clipped stay in the episodes (the trainer has no per-step mask for real
frames); the evaluation leaves them out of likelihoods. ``max_episodes`` keeps the first N
windows (a small smoke run). ``validation_split="val"`` adds the file's val windows as a
source ``validation`` (for ``data.validation_sources``): its arenas are never trained on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flymimic.flies.data.dataset import read_meta, read_windows
from flymimic.train.data import Episode
from flymimic.train.tasks import TaskData, register_task

PERCEPTION = 151
ACTIONS = 9


@register_task("flies", aliases=("flymimic.flies.task:flies_task",))
def flies_task(
    path: str,
    split: str = "train",
    max_episodes: int | None = None,
    validation_split: str | None = None,
) -> TaskData:
    """Episodes of split ``split`` of the flies dataset at ``path``: one per window,
    inputs [T, 151] (perception), targets [T, 9] (actions); with ``validation_split`` also
    that split's windows as source ``validation``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"data.options.path: {path} is not a file (make one with "
            "`flymimic flies simulate` or `flymimic flies import`)"
        )
    sources = {"demonstrations": _episodes(path, split, max_episodes)}
    if validation_split is not None:
        if validation_split == split:
            raise ValueError(f"data.options.validation_split: {split!r} is the training split")
        sources["validation"] = _episodes(path, validation_split, None)
    return TaskData(sources, PERCEPTION, ACTIONS)


def _episodes(path: Path, split: str, max_episodes: int | None) -> list[Episode]:
    meta = read_meta(path)
    windows, index, _ = read_windows(path, split)
    if len(windows) == 0:
        raise ValueError(
            f"data.options.split: {path} has no {split!r} windows "
            f"(arenas per split: {meta.get('splits')})"
        )
    if windows.shape[-1] != PERCEPTION + ACTIONS:
        raise ValueError(
            f"{path}: windows have {windows.shape[-1]} values per step, expected "
            f"{PERCEPTION + ACTIONS} (151 perception + 9 actions)"
        )
    if max_episodes is not None:
        windows, index = windows[:max_episodes], index[:max_episodes]
    return [
        Episode(
            np.ascontiguousarray(w[:, :PERCEPTION]),
            np.ascontiguousarray(w[:, PERCEPTION:]),
            meta={"id": f"{split}-seq{int(i)}-fly{int(f)}-t{int(t0)}"},
        )
        for w, (i, f, t0) in zip(windows, index, strict=True)
    ]
