"""Real track files -> the sequences of one dataset, with a summary of what was kept.

Every dish of every file (:func:`flymimic.flies.data.formats.load_dishes`) becomes its own
arena of the dataset, so the train/val/test split never shares a dish, and every sequence
keeps its own dish (radius, fps, px/mm). The dishes of one dataset share one frame rate and one
scale: a policy's actions are per-frame displacements in pixels, so every dish is converted to
the dataset's common units first (:mod:`flymimic.flies.data.units`).

The summary has a row per dish (file, chamber, flies, frames, frames kept, gaps interpolated,
gaps that split the track, frames cut as gaps, frames dropped as stretches shorter than
``min_length``) and a row per skipped chamber with the reason; :func:`summary_table` prints
it and the importer keeps it as JSON in the dataset's meta (``import_summary``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.flies.data.dataset import Sequence, sequences_from_tracks
from flymimic.flies.data.formats import (
    GapPolicy,
    Tracks,
    WingAngles,
    load_dishes,
)
from flymimic.flies.data.units import Units, convert_dishes


@dataclass(frozen=True)
class ImportSettings:
    """How track files are read (see :func:`load_dishes`) and their gaps handled."""

    gaps: GapPolicy = field(default_factory=GapPolicy)
    flies: int | None = 2
    arena: tuple[float, float, float] | None = None
    wing_angles: WingAngles = "auto"
    calibration: Path | None = None
    units: Units = field(default_factory=Units)


@dataclass
class Imported:
    sequences: list[Sequence]
    summary: dict[str, Any]  # dishes: [row], skipped: [row], totals
    dishes: list[Tracks]


def dish_label(t: Tracks, chambers: int) -> str:
    return t.source if chambers == 1 else f"{t.source} chamber {t.chamber + 1}"


def load_all(
    paths: list[Path], settings: ImportSettings, progress: Callable[[], None] | None = None
) -> tuple[list[Tracks], list[dict[str, Any]]]:
    """Every dish of every file at the common units (a TrackFormatError for an unreadable file
    or units that cannot be converted) and the chambers skipped."""
    dishes: list[Tracks] = []
    skipped: list[dict[str, Any]] = []
    kwargs: dict[str, Any] = {
        "flies": settings.flies,
        "arena": settings.arena,
        "wing_angles": settings.wing_angles,
    }
    if settings.calibration is not None:
        kwargs["calibration"] = settings.calibration
    for p in paths:
        loaded = load_dishes(p, **kwargs)
        dishes += loaded.dishes
        skipped += loaded.skipped
        if progress is not None:
            progress()
    return convert_dishes(dishes, settings.units), skipped


def _dish_row(label: str, t: Tracks, rep: dict[str, Any]) -> dict[str, Any]:
    cut = rep["bad_frames"] - rep["interpolated_frames"]
    return {
        "dish": label,
        "chamber": t.chamber + 1,
        "flies": int(t.state.shape[0]),
        "frames": rep["frames"],
        "bad_frames": rep["bad_frames"],
        "kept": rep["frames"] - cut - rep["dropped_frames"],
        "interpolated_gaps": rep["interpolated_gaps"],
        "interpolated_frames": rep["interpolated_frames"],
        "splits": rep["splits"],
        "cut_as_gaps": cut,
        "dropped_short": rep["dropped_frames"],
        "infinite_values": t.report.get("infinite_values", 0),
        "beyond_wall": t.report.get("beyond_wall", 0),
        "radius_px": t.arena.radius,
        "scale": t.report.get("scale", 1.0),
        "fps_from": t.report.get("fps_from", t.arena.fps),
        "centre_px": t.report.get("centre_px"),
        "fps": t.arena.fps,
        "ppm": t.arena.ppm,
        "arena": t.report.get("arena"),
        "wings": t.report.get("wings"),
    }


def import_tracks(
    paths: list[Path], settings: ImportSettings, progress: Callable[[], None] | None = None
) -> Imported:
    """Every dish of ``paths`` as sequences (arena id = dish number) and the summary."""
    dishes, skipped = load_all(paths, settings, progress)
    per_file: dict[str, int] = {}
    for t in dishes:
        per_file[t.source] = per_file.get(t.source, 0) + 1
    chambers = {s: n + sum(1 for k in skipped if k["file"] == s) for s, n in per_file.items()}
    seqs: list[Sequence] = []
    rows = []
    for k, t in enumerate(dishes):
        s, rep = sequences_from_tracks(t, arena_id=k, gaps=settings.gaps)
        seqs += s
        rows.append(_dish_row(dish_label(t, chambers[t.source]), t, rep))
    totals = {
        "dishes": len(rows),
        "skipped_chambers": len(skipped),
        "flies": sum(r["flies"] for r in rows),
        "frames": sum(r["frames"] for r in rows),
        "kept": sum(r["kept"] for r in rows),
        "sequences": len(seqs),
    }
    return Imported(seqs, {"dishes": rows, "skipped": skipped, "totals": totals}, dishes)


def summary_table(summary: dict[str, Any]) -> str:
    """The summary as a short text table: a line per dish, then per skipped chamber."""
    head = ("dish", "flies", "frames", "kept", "interp", "splits", "cut", "short", "radius")
    lines = []
    for r in summary["dishes"]:
        name = Path(r["dish"].split(" chamber ")[0]).name + (
            f" #{r['chamber']}" if " chamber " in r["dish"] else ""
        )
        lines.append(
            (name, r["flies"], r["frames"], r["kept"], r["interpolated_gaps"], r["splits"])
            + (r["cut_as_gaps"], r["dropped_short"], f"{r['radius_px']:.1f}")
        )
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    out = [fmt.format(*head)] + [fmt.format(*map(str, row)) for row in lines]
    for s in summary["skipped"]:
        out.append(f"skipped {Path(s['file']).name} chamber {s['chamber'] + 1}: {s['reason']}")
    out += _units_lines(summary["dishes"])
    t = summary["totals"]
    out.append(
        f"{t['dishes']} dishes, {t['flies']} flies, {t['kept']} of {t['frames']} frames kept "
        "(interp: gaps interpolated; splits: gaps that split a track; cut: frames removed as "
        "gaps; short: frames in stretches < --min-length)"
    )
    return "\n".join(out)


def _units_lines(rows: list[dict[str, Any]]) -> list[str]:
    """What the conversion to common units did: the common scale and rate, and each dish that
    was rescaled or resampled."""
    if not rows:
        return []
    r0 = rows[0]
    scale = f"{r0['ppm']:.4g} px/mm" if r0["ppm"] is not None else "image px (px/mm unknown)"
    lines = [f"units: {scale}, {r0['fps']:g} fps"]
    files: dict[str, str] = {}
    for r in rows:
        changed = []
        if abs(r["scale"] - 1.0) > 1e-9:
            changed.append(f"lengths x{r['scale']:.4g}")
        if abs(r["fps_from"] - r["fps"]) > 1e-9:
            changed.append(f"resampled {r['fps_from']:g} -> {r['fps']:g} fps")
        if changed:
            files.setdefault(Path(r["dish"].split(" chamber ")[0]).name, ", ".join(changed))
    return lines + [f"  {name}: {what}" for name, what in files.items()]


def radii(dishes: list[Tracks]) -> list[float]:
    return sorted({float(t.arena.radius) for t in dishes})


def median_radius(dishes: list[Tracks]) -> float:
    return float(np.median([t.arena.radius for t in dishes]))
