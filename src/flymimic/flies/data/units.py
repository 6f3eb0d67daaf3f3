"""One scale and one frame rate for every dish of a dataset.

A fly policy's actions are per-frame displacements in pixels, so dishes recorded at different
px/mm or frame rates cannot share a dataset as they are: a step of 2 px is a different motion at
8 px/mm and 60 fps than at 16 px/mm and 30 fps. Every dish is converted to one common scale and
rate before its sequences are made (:func:`convert_dishes`).

Scale. Lengths (centre, body axes, wing lengths, the dish radius) are multiplied by
``s = ppm_target / ppm``; angles are unchanged. The default target (``"paper"``) is the scale
at which the dataset's median dish has the paper's radius, 65 px (its Fly-vs-Fly dish is 130 px
across): ``ppm_target = 65 / median(radius_mm)``; the benchmark's recipes and the reference
fly are set at that scale. When no file knows its px/mm, the dishes are taken to share one
unknown scale (one camera) and every one is multiplied by ``65 / median(radius_px)``; a mix of
known and unknown px/mm cannot be converted and is refused.

Rate. A dish recorded at ``f0`` fps is resampled to ``f1 <= f0`` at times ``n / f1``: frame
``n`` lies at ``u = n f0 / f1`` source frames, between frames ``i = floor(u)`` and ``i + 1``,
and is ``(1 - w) s_i + w s_{i+1}`` with ``w = u - i`` (angles along the short way round, then
wrapped). ``w = 0`` takes frame ``i`` as it is, so an integer ratio (60 -> 30) keeps every
other frame exactly. A frame next to an untracked one is untracked (NaN), so gaps stay gaps.
A dish slower than the target is refused: raising its rate would invent the motion between
its frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from flymimic.flies.data.formats import TrackFormatError, Tracks
from flymimic.flies.world.arena import DEFAULT_RADIUS, Arena

_LENGTHS = (0, 1, 3, 5, 7, 8)  # x, y, wing lengths, body axes: the columns a scale multiplies
_ANGLES = (2, 4, 6)  # ori and the wing angles: interpolated the short way round
_CONVERT = (
    "give {} (a common value, default the paper's) instead of keep, or import them separately"
)
_UNKNOWN_SCALE = "a file without px/mm cannot be put on the others' scale: import it separately"


@dataclass(frozen=True)
class Units:
    """The dataset's common units: ``scale`` a target px/mm, ``"paper"`` (the median dish at
    65 px radius) or ``"keep"`` (the files' own pixels, which must then agree); ``fps`` a
    target rate or ``"keep"`` (the files' own, which must then agree)."""

    scale: float | Literal["paper", "keep"] = "paper"
    fps: float | Literal["keep"] = 30.0


def convert_dishes(dishes: list[Tracks], units: Units) -> list[Tracks]:
    """Every dish at ``units``' scale and frame rate (each dish's report records what was
    done: ``scale`` the factor, ``fps_from`` and ``frames_from`` the source's)."""
    factors = scale_factors(dishes, units.scale)
    fps = target_fps(dishes, units.fps)
    return [_convert(t, s, fps) for t, s in zip(dishes, factors, strict=True)]


def scale_factors(dishes: list[Tracks], scale: float | str) -> list[float]:
    """The factor that takes each dish's pixels to the common scale."""
    ppms = [t.arena.ppm for t in dishes]
    known = [p is not None for p in ppms]
    if scale == "keep":
        _refuse_different(dishes, ppms, "scales", "px/mm", _CONVERT.format("--px-per-mm"))
        return [1.0] * len(dishes)
    if any(known) and not all(known):
        _refuse_different(dishes, ppms, "scales", "px/mm", _UNKNOWN_SCALE)
    if not all(known):
        if scale != "paper":
            raise TrackFormatError(
                f"--px-per-mm {scale:g}: {_names(dishes)} give no px/mm, so no dish can be "
                "converted to a physical scale; use --px-per-mm paper or keep"
            )
        return [DEFAULT_RADIUS / float(np.median([t.arena.radius for t in dishes]))] * len(dishes)
    if scale == "paper":
        scale = DEFAULT_RADIUS / float(np.median([t.arena.radius / t.arena.ppm for t in dishes]))
    return [float(scale) / float(p) for p in ppms]


def target_fps(dishes: list[Tracks], fps: float | str) -> float:
    """The common frame rate; a dish slower than it is refused."""
    rates = [t.arena.fps for t in dishes]
    if fps == "keep":
        _refuse_different(dishes, rates, "frame rates", "fps", _CONVERT.format("--fps"))
        return float(rates[0])
    slow = [(t, r) for t, r in zip(dishes, rates, strict=True) if r < float(fps) * (1 - 1e-9)]
    if slow:
        t, r = slow[0]
        raise TrackFormatError(
            f"{Path(t.source).name}: recorded at {r:g} fps, slower than --fps {fps:g}; frames "
            "are only ever dropped or interpolated between, never invented: give --fps at or "
            f"below the slowest file's rate ({min(rates):g})"
        )
    return float(fps)


def resample(state: np.ndarray, fps_from: float, fps_to: float) -> np.ndarray:
    """Tracks [F, T, 9] at ``fps_from`` resampled to ``fps_to <= fps_from`` (module doc)."""
    if math.isclose(fps_from, fps_to, rel_tol=1e-9):
        return state.copy()
    T = state.shape[1]
    ratio = fps_from / fps_to
    u = np.arange(int(math.floor((T - 1) / ratio + 1e-9)) + 1) * ratio
    i = np.minimum(np.floor(u + 1e-9).astype(int), T - 1)
    w = np.where(np.abs(u - i) < 1e-9, 0.0, u - i)
    mid = w > 0  # frames between two source frames; the others are taken as they are
    out = state[:, i]
    lo, hi = state[:, i[mid]], state[:, np.minimum(i[mid] + 1, T - 1)]
    step = hi - lo
    step[..., _ANGLES] = _wrap(step[..., _ANGLES])
    out[:, mid] = lo + w[mid][None, :, None] * step
    out[:, mid, 2] = _wrap(out[:, mid, 2])
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _convert(t: Tracks, scale: float, fps: float) -> Tracks:
    state = resample(t.state, t.arena.fps, fps)
    state[..., _LENGTHS] *= scale
    arena = Arena(
        radius=t.arena.radius * scale,
        margin=t.arena.margin,
        ppm=None if t.arena.ppm is None else t.arena.ppm * scale,
        fps=fps,
    )
    report = {
        **t.report,
        "scale": scale,
        "fps_from": t.arena.fps,
        "frames_from": int(t.state.shape[1]),
    }
    return replace(t, state=state, arena=arena, report=report)


def _names(dishes: list[Tracks]) -> str:
    return ", ".join(dict.fromkeys(Path(t.source).name for t in dishes if t.arena.ppm is None))


def _refuse_different(
    dishes: list[Tracks], values: list[float | None], what: str, unit: str, advice: str
) -> None:
    """A TrackFormatError naming every file's value when ``values`` differ (or only some are
    known), ending with ``advice``."""
    known = [v for v in values if v is not None]
    if not known:
        return
    differ = len(known) != len(values) or max(known) - min(known) > 1e-6 * max(map(abs, known))
    if not differ:
        return
    seen: dict[str, str] = {}
    for t, v in zip(dishes, values, strict=True):
        seen.setdefault(Path(t.source).name, "unknown" if v is None else f"{v:g}")
    listed = ", ".join(f"{k}: {v} {unit}" for k, v in seen.items())
    raise TrackFormatError(
        f"files of different {what} cannot share one dataset ({listed}); {advice}"
    )
