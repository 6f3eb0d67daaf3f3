"""Training windows of aligned (x_t, y_t) and the HDF5 file that holds them.

A window is 200 consecutive steps of one fly, each step the 160 values ``[x_t (151), y_t (9)]``
(paper, section 4). Windows are cut from every sequence at a stride, one per fly, with the
same count of windows for every fly identity (fly-1/fly-2 balance: the excess of the more
frequent identity is dropped at random). Train/validation/test are split by *arena*, so no
dish contributes to two splits.

File layout (``write_dataset`` / ``read_dataset``)::

    /                       attrs: format="flymimic.flies", version, meta as JSON (arena
                            radius, units, ppm, fps, source, preset, seed, clipped fraction)
    /seq/NNNNNN/            one group per sequence: state [F, T+1, 9], perception [F, T, 151],
                            action [F, T, 9], clipped [F, T], mode [F, T] (simulated only);
                            attrs: arena_id; imported sequences also their own dish:
                            arena_radius, arena_margin (px), fps, ppm (absent if unknown)
                            and origin (file and chamber)
    /windows/<split>        [W, 200, 160] float32 (x then y)
    /windows/<split>_index  [W, 3] = (seq, fly, start)
    /windows/<split>_clipped  bool [W, 200]  steps to leave out of likelihoods

Reading checks the layout and the numbers: a missing group or dataset, a ``meta`` that is not
JSON, or a value that is not finite (NaN, inf) is a :class:`ConfigError` naming the file, the
dataset's path inside it and, for a number, where it sits. The file is written to a temporary
sibling and renamed, so a stopped ``flies simulate`` or ``flies import`` leaves no half file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from flymimic.common.config import ConfigError
from flymimic.common.files import atomic_write
from flymimic.flies.data.formats import GapPolicy, Tracks, split_gaps
from flymimic.flies.world.arena import Arena
from flymimic.flies.world.recording import Recording

FORMAT = "flymimic.flies"
VERSION = 1
WINDOW = 200
SPLITS = ("train", "val", "test")


@dataclass
class Sequence:
    """One contiguous stretch of F flies: arrays as in :class:`Recording` without the S axis."""

    state: np.ndarray  # [F, T+1, 9]
    perception: np.ndarray  # [F, T, 151]
    action: np.ndarray  # [F, T, 9]
    clipped: np.ndarray  # [F, T]
    arena_id: int
    mode: np.ndarray | None = None
    arena: Arena | None = None  # its own dish (imported tracks); None: the dataset's meta
    origin: str | None = None  # where it came from (file, chamber)


def sequences_from_recording(rec: Recording) -> list[Sequence]:
    return [
        Sequence(
            rec.state[i],
            rec.perception[i],
            rec.action[i],
            rec.clipped[i],
            int(rec.arena_id[i]),
            None if rec.mode is None else rec.mode[i],
        )
        for i in range(rec.state.shape[0])
    ]


def split_arenas(
    arena_ids: np.ndarray, fractions: tuple[float, float, float], seed: int
) -> dict[str, np.ndarray]:
    """Assign each distinct arena to one split; returns split -> sorted arena ids."""
    ids = np.unique(arena_ids)
    rng = np.random.default_rng(seed)
    ids = rng.permutation(ids)
    n = len(ids)
    n_val = int(round(fractions[1] * n))
    n_test = int(round(fractions[2] * n))
    if n >= 3:
        n_val, n_test = max(n_val, 1), max(n_test, 1)
    n_train = max(n - n_val - n_test, 0)
    return {
        "train": np.sort(ids[:n_train]),
        "val": np.sort(ids[n_train : n_train + n_val]),
        "test": np.sort(ids[n_train + n_val :]),
    }


def window_index(
    seqs: list[Sequence], selected: np.ndarray, window: int, stride: int, rng: np.random.Generator
) -> np.ndarray:
    """(seq, fly, start) [W, 3] of windows from sequences whose arena is in ``selected``,
    with the same number of windows for every fly identity."""
    per_fly: dict[int, list[tuple[int, int, int]]] = {}
    for i, s in enumerate(seqs):
        if s.arena_id not in selected:
            continue
        F, T = s.action.shape[:2]
        for f in range(F):
            for start in range(0, T - window + 1, stride):
                per_fly.setdefault(f, []).append((i, f, start))
    if not per_fly:
        return np.zeros((0, 3), dtype=np.int64)
    n = min(len(v) for v in per_fly.values())
    rows = []
    for f in sorted(per_fly):
        v = np.array(per_fly[f], dtype=np.int64)
        keep = np.sort(rng.choice(len(v), size=n, replace=False)) if len(v) > n else np.arange(n)
        rows.append(v[keep])
    return np.concatenate(rows)


def write_dataset(
    path: str | Path,
    seqs: list[Sequence],
    meta: dict[str, Any],
    window: int = WINDOW,
    stride: int | None = None,
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1),
    seed: int = 0,
) -> dict[str, int]:
    """Write sequences and their windows to ``path`` (HDF5). Returns windows per split.

    Refuses to overwrite an existing file (nothing a user gave is lost).
    """
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path}: exists; choose another --out or remove it first")
    stride = window if stride is None else stride
    rng = np.random.default_rng(seed)
    arena_ids = np.array([s.arena_id for s in seqs], dtype=np.int64)
    splits = split_arenas(arena_ids, fractions, seed)
    clipped_total = sum(int(s.clipped.sum()) for s in seqs)
    steps_total = sum(int(s.clipped.size) for s in seqs)
    meta = {
        **meta,
        "window": window,
        "stride": stride,
        "split_fractions": list(fractions),
        "split_seed": seed,
        "clipped_fraction": clipped_total / max(steps_total, 1),
        "splits": {k: v.tolist() for k, v in splits.items()},
    }
    for i, sq in enumerate(seqs):
        for name in ("state", "perception", "action"):
            _refuse_non_finite(getattr(sq, name), path, f"sequence {i} {name}")
    counts: dict[str, int] = {}
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as h:
            h.attrs["format"] = FORMAT
            h.attrs["version"] = VERSION
            h.attrs["meta"] = json.dumps(meta)
            _write_sequences(h.create_group("seq"), seqs)
            wg = h.create_group("windows")
            for name in SPLITS:
                idx = window_index(seqs, splits[name], window, stride, rng)
                data, clip = _cut_windows(seqs, idx, window)
                wg.create_dataset(name, data=data, compression="gzip")
                wg.create_dataset(f"{name}_index", data=idx)
                wg.create_dataset(f"{name}_clipped", data=clip)
                counts[name] = len(idx)

    atomic_write(path, write)
    return counts


def _write_sequences(g: h5py.Group, seqs: list[Sequence]) -> None:
    for i, s in enumerate(seqs):
        sg = g.create_group(f"{i:06d}")
        sg.attrs["arena_id"] = s.arena_id
        if s.arena is not None:
            sg.attrs["arena_radius"] = s.arena.radius
            sg.attrs["arena_margin"] = s.arena.margin
            sg.attrs["fps"] = s.arena.fps
            if s.arena.ppm is not None:
                sg.attrs["ppm"] = s.arena.ppm
        if s.origin is not None:
            sg.attrs["origin"] = s.origin
        sg.create_dataset("state", data=s.state, compression="gzip")
        sg.create_dataset("perception", data=s.perception.astype(np.float32), compression="gzip")
        sg.create_dataset("action", data=s.action, compression="gzip")
        sg.create_dataset("clipped", data=s.clipped)
        if s.mode is not None:
            sg.create_dataset("mode", data=s.mode)


def _cut_windows(
    seqs: list[Sequence], idx: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """(windows [W, window, 160] float32 of x then y, clipped [W, window]) at ``idx`` rows
    (seq, fly, start)."""
    data = np.empty((len(idx), window, 160), dtype=np.float32)
    clip = np.empty((len(idx), window), dtype=bool)
    for w, (i, f, t0) in enumerate(idx):
        s = seqs[i]
        data[w, :, :151] = s.perception[f, t0 : t0 + window]
        data[w, :, 151:] = s.action[f, t0 : t0 + window]
        clip[w] = s.clipped[f, t0 : t0 + window]
    return data, clip


def _open(path: str | Path) -> h5py.File:
    """The dataset file, open for reading and checked to be one of ours."""
    try:
        h = h5py.File(path, "r")
    except OSError as e:  # no such file, not HDF5, cut off
        raise ConfigError(f"{path}: not a readable HDF5 file ({e})") from None
    try:
        _check(h, path)
    except BaseException:
        h.close()
        raise
    return h


def _check(h: h5py.File, path: str | Path) -> None:
    if h.attrs.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a flymimic flies dataset (attribute 'format' missing)")
    if int(h.attrs.get("version", -1)) > VERSION:
        raise ConfigError(f"{path}: dataset version {h.attrs['version']} is newer than {VERSION}")


def _meta(h: h5py.File, path: str | Path) -> dict[str, Any]:
    try:
        meta = json.loads(h.attrs["meta"])
    except KeyError:
        raise ConfigError(f"{path}: attribute 'meta' missing") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{path}: attribute 'meta' is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: attribute 'meta': expected a JSON object, got {meta!r}")
    return meta


def _array(h: h5py.File | h5py.Group, name: str, path: str | Path, finite: bool) -> np.ndarray:
    """The dataset ``name`` (under ``h``) read whole; its numbers refused if not finite."""
    where = f"{h.name.rstrip('/')}/{name}"
    if name not in h or not isinstance(h[name], h5py.Dataset):
        raise ConfigError(f"{path}: {where}: missing (see flymimic.flies.data.dataset's layout)")
    data = h[name][()]
    if finite:
        _refuse_non_finite(data, path, where)
    return data


def _refuse_non_finite(data: np.ndarray, path: str | Path, where: str) -> None:
    bad = np.argwhere(~np.isfinite(data))
    if len(bad):
        at = tuple(int(i) for i in bad[0])
        raise ConfigError(
            f"{path}: {where}: expected finite numbers, got {data[at]} at index {list(at)} "
            f"({len(bad)} non-finite value(s))"
        )


def read_meta(path: str | Path) -> dict[str, Any]:
    with _open(path) as h:
        return _meta(h, path)


def read_dataset(path: str | Path) -> tuple[list[Sequence], dict[str, Any]]:
    """All sequences and the metadata of a file written by :func:`write_dataset`."""
    seqs = []
    with _open(path) as h:
        meta = _meta(h, path)
        if "seq" not in h or not isinstance(h["seq"], h5py.Group):
            raise ConfigError(f"{path}: /seq: missing (the dataset's sequences)")
        for name in sorted(h["seq"]):
            g = h["seq"][name]
            if "arena_id" not in g.attrs:
                raise ConfigError(f"{path}: {g.name}: attribute 'arena_id' missing")
            seqs.append(
                Sequence(
                    _array(g, "state", path, finite=True),
                    _array(g, "perception", path, finite=True).astype(np.float64),
                    _array(g, "action", path, finite=True),
                    _array(g, "clipped", path, finite=False),
                    int(g.attrs["arena_id"]),
                    _array(g, "mode", path, finite=False) if "mode" in g else None,
                    _sequence_arena(g, path),
                    str(g.attrs["origin"]) if "origin" in g.attrs else None,
                )
            )
    return seqs, meta


def _sequence_arena(g: h5py.Group, path: str | Path) -> Arena | None:
    """A sequence's own dish from its attributes (None when it has none)."""
    if "arena_radius" not in g.attrs:
        return None
    try:
        return Arena(
            radius=float(g.attrs["arena_radius"]),
            margin=float(g.attrs.get("arena_margin", 1.0)),
            ppm=float(g.attrs["ppm"]) if "ppm" in g.attrs else None,
            fps=float(g.attrs.get("fps", 30.0)),
        )
    except ValueError as e:
        raise ConfigError(f"{path}: {g.name}: attributes of its dish: {e}") from None


def read_windows(path: str | Path, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(windows [W, 200, 160] float32, index [W, 3], clipped [W, 200]) of one split."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    with _open(path) as h:
        if "windows" not in h:
            raise ConfigError(f"{path}: /windows: missing (the dataset's training windows)")
        w = h["windows"]
        return (
            _array(w, split, path, finite=True),
            _array(w, f"{split}_index", path, finite=False),
            _array(w, f"{split}_clipped", path, finite=False),
        )


def window_shapes(path: str | Path) -> dict[str, tuple[int, ...]]:
    """The shape of each split's windows ([W, T, 160]), read from the file without its data."""
    with _open(path) as h:
        if "windows" not in h:
            raise ConfigError(f"{path}: /windows: missing (the dataset's training windows)")
        w = h["windows"]
        missing = [s for s in SPLITS if s not in w or not isinstance(w[s], h5py.Dataset)]
        if missing:
            raise ConfigError(f"{path}: /windows/{missing[0]}: missing (a split's windows)")
        return {s: tuple(int(n) for n in w[s].shape) for s in SPLITS}


def sequences_from_tracks(
    tracks: Tracks, arena_id: int, gaps: GapPolicy | None = None, vision: str = "inverse"
) -> tuple[list[Sequence], dict[str, Any]]:
    """Perceptions and actions of real tracks: gaps handled by ``gaps``, one Sequence per
    gap-free stretch. Steps touching an interpolated frame are marked (like clipped steps)
    so likelihoods leave them out."""
    import torch

    from flymimic.flies.world.codec import encode_actions
    from flymimic.flies.world.perception import perceive
    from flymimic.flies.world.state import FlyState

    stretches, report = split_gaps(tracks.state, gaps or GapPolicy())
    seqs = []
    for st, interp in stretches:
        s = torch.as_tensor(st.transpose(1, 0, 2))  # [T, F, 9]: frames as the batch
        state = FlyState.from_stacked(s)
        x = perceive(state, tracks.arena, vision)[:-1]
        prev = FlyState.from_stacked(s[:-1])
        nxt = FlyState.from_stacked(s[1:])
        y = encode_actions(prev, nxt)
        marked = interp[:-1] | interp[1:]
        F = st.shape[0]
        seqs.append(
            Sequence(
                st,
                x.numpy().transpose(1, 0, 2),
                y.numpy().transpose(1, 0, 2),
                np.broadcast_to(marked, (F, len(marked))).copy(),
                arena_id,
                arena=tracks.arena,
                origin=f"{tracks.source} chamber {tracks.chamber + 1}",
            )
        )
    return seqs, report
