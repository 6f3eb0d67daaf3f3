"""A picture of a flies dataset, like the paper's Figure 1: tracks of both flies in the dish
and one frame of each fly's 72 wall + 72 fly vision slices.

Each vision panel is egocentric, heading up, left on the left: slice ``k`` is a bar centred
on ``pi - (k + 0.5) * 5deg`` counter-clockwise from the heading (see
:mod:`flymimic.flies.world.perception`).

* Wall vision fills the inner disc: every bar starts at the fly (the centre) and its length
  is proportional to the slice's value (1/d), with the panel's largest value (the nearest
  wall) at radius 1. The labelled circles give the wall distance a bar tip stands for, the
  black spoke marks the nearest wall, and the colour (one scale for all panels, colour bar
  on the right, ticked in distance) repeats the value so panels can be compared.
* Fly vision is the outer ring: bars grow outwards from the dashed baseline, proportional
  to the slice's value, longest = nearest seen fly, in the colour of the fly seen (grey
  with more than two flies).

Why the wall bars start at the centre: the tips of bars ~ 1/d of a circular wall seen from
inside lie on a circle around the fly (inversion about the fly maps the wall circle to a
circle). Drawn on an offset baseline (from r=1 to r=1+v) the inner edge is a circle centred
on the fly and the outer edge a near-circle shifted towards the near wall: the eye reads one
ring of even width, a little off-centre, and the factor ~4 between near and far wall is lost.
Drawn from the centre, the same bars read as long towards the near wall, short away from it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.figures import save_figure
from flymimic.flies.data.dataset import Sequence, read_dataset
from flymimic.flies.world.perception import N_SLICES, SLICE_WIDTH

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange")
_FLY_BOTTOM = 1.1  # baseline of the fly-vision ring (the wall disc has radius 1)
_FLY_HEIGHT = 0.5
_PANEL, _HEIGHT, _BAR = 3.8, 5.0, 0.9  # inches: panel width, figure height, colour bar
_WALL_GID = "wall"
_FLY_GID = "fly"


def slice_angles() -> np.ndarray:
    """Egocentric centre angle of each slice, counter-clockwise from the heading (rad)."""
    return math.pi - (np.arange(N_SLICES) + 0.5) * SLICE_WIDTH


def _distance(value: np.ndarray | float, vision: str) -> np.ndarray | None:
    """Distance (px) a wall value stands for, where the transform is known to invert."""
    if vision == "inverse":
        return 1.0 / np.maximum(value, 1e-12)
    return None


def figure(s: Sequence, meta: dict[str, Any], t: int, steps: int = 300):
    """The matplotlib figure of sequence ``s`` at step ``t`` (tracks of the last ``steps``)."""
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Ellipse, Patch

    F = s.perception.shape[0]
    vision = str(meta.get("vision", "inverse"))
    units = str(meta.get("units") or "px")
    R = float(meta.get("arena_radius") or np.nanmax(np.hypot(s.state[..., 0], s.state[..., 1])))
    wall_all = s.perception[:, t, :N_SLICES]
    fly_all = s.perception[:, t, N_SLICES : 2 * N_SLICES]

    width = _PANEL * (1 + F) + _BAR

    def box(left: float, bottom: float, w: float, h: float) -> tuple[float, float, float, float]:
        return left / width, bottom / _HEIGHT, w / width, h / _HEIGHT

    fig = plt.figure(figsize=(width, _HEIGHT), dpi=80)
    ax = fig.add_axes(box(0.05, 1.25, _PANEL - 0.2, 3.05))
    ax.add_patch(Circle((0, 0), R, fill=False, lw=1.5, color="k"))
    lo = max(0, t - steps + 1)
    for f in range(F):
        c = _COLOURS[f % len(_COLOURS)]
        xs, ys = s.state[f, lo : t + 2, 0], s.state[f, lo : t + 2, 1]
        ax.plot(xs, ys, "-", color=c, lw=0.8, alpha=0.7)
        x, y, ori, major, minor = s.state[f, t][[0, 1, 2, 7, 8]]
        ax.add_patch(Ellipse((x, y), major, minor, angle=math.degrees(ori), color=c))
        ax.arrow(x, y, 0.8 * major * math.cos(ori), 0.8 * major * math.sin(ori), color=c, width=0.3)
        # the slice that sees the wall nearest, as in the vision panel's black spoke
        k = int(np.argmax(wall_all[f]))
        d = _distance(wall_all[f, k], vision)
        if d is not None:
            a = ori + slice_angles()[k]
            ax.plot([x, x + d * math.cos(a)], [y, y + d * math.sin(a)], ":", color=c, lw=1)
    ax.set_aspect("equal")
    ax.set_xlim(-R * 1.05, R * 1.05)
    ax.set_ylim(-R * 1.05, R * 1.05)
    ax.set_title(f"tracks, steps {lo}-{t}\n(dotted: to the nearest wall)", fontsize=10)
    ax.axis("off")

    # Wall colour: one scale for every panel (value, darker = nearer).
    vmax = max(float(np.nanmax(wall_all)), 1e-12)
    norm = colors.Normalize(0.0, vmax)
    cmap = colors.LinearSegmentedColormap.from_list("wall", ["0.88", "0.2"])
    ego = slice_angles()
    for f in range(F):
        c = _COLOURS[f % len(_COLOURS)]
        wall, fly = wall_all[f], fly_all[f]
        pax = fig.add_axes(box(_PANEL * (1 + f) + 0.45, 0.8, 3.0, 3.3), projection="polar")
        pax.set_theta_zero_location("N")  # heading up; counter-clockwise = the fly's left
        wmax = max(float(wall.max()), 1e-12)
        bars = pax.bar(
            ego,
            wall / wmax,
            width=SLICE_WIDTH,
            bottom=0.0,
            color=cmap(norm(wall)),
            edgecolor="none",
            zorder=0.8,
        )
        for b in bars:
            b.set_gid(_WALL_GID)
        k = int(np.argmax(wall))
        pax.plot([ego[k], ego[k]], [0, 1.0], "-", color="k", lw=1.4, zorder=3)
        # radial scale of the wall disc: circle r stands for value r * wmax
        radii = (0.25, 0.5, 1.0)
        dist = _distance(wmax * np.asarray(radii), vision)
        if dist is not None:
            labels = [f"{v:.0f} {units}" for v in dist]
        else:
            labels = [f"{wmax * r:.2g}" for r in radii]
        labels[0] = ""  # too close to the centre to read
        pax.set_rgrids(
            radii,
            labels,
            angle=-112.5,
            fontsize=7,
            color="0.15",
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8),
        )
        pax.yaxis.grid(True, color="tab:olive", lw=0.7, ls="-")
        # fly ring
        th = np.linspace(0, 2 * math.pi, 200)
        pax.plot(th, np.full_like(th, _FLY_BOTTOM), "--", color="0.5", lw=0.6)
        fmax = float(fly.max())
        seen = "no fly seen"
        if fmax > 0:
            other = _COLOURS[(1 - f) % len(_COLOURS)] if F == 2 else "0.3"
            fb = pax.bar(
                ego,
                _FLY_HEIGHT * fly / fmax,
                width=SLICE_WIDTH,
                bottom=_FLY_BOTTOM,
                color=other,
                edgecolor="none",
                zorder=0.8,
            )
            for b in fb:
                b.set_gid(_FLY_GID)
            dfly = _distance(fmax, vision)
            seen = f"nearest fly {dfly:.0f} {units}" if dfly is not None else f"fly {fmax:.2g}"
        pax.set_xticks(np.radians([0, 90, 180, 270]), ["ahead", "left", "behind", "right"])
        pax.xaxis.grid(True, color="0.8", lw=0.5)
        pax.set_ylim(0, _FLY_BOTTOM + _FLY_HEIGHT + 0.05)
        pax.plot([0], [0], marker="^", ms=7, color=c, zorder=4)
        dmin, dmax = _distance(wall.max(), vision), _distance(wall.min(), vision)
        walls = (
            f"wall {dmin:.0f}-{dmax:.0f} {units}"
            if dmin is not None
            else f"wall {wall.min():.2g}-{wall.max():.2g}"
        )
        pax.set_title(f"fly {f + 1} vision, step {t}\n{walls}, {seen}", fontsize=10, pad=14)
    v = "1/d" if vision == "inverse" else "value"
    fig.legend(
        [
            Line2D([], [], ls="", marker="^", color="0.3"),
            Line2D([], [], color="k", lw=1.4),
            Patch(color=cmap(0.6)),
            Patch(fc="none", ec="0.3"),
        ],
        [
            "the fly, heading up (vision panels)",
            "nearest wall",
            f"wall slices: bar from the fly, length and colour ~ {v}",
            f"fly slices: bar out from the dashed circle, length ~ {v}\n(colour of the fly seen)",
        ],
        loc="lower left",
        bbox_to_anchor=(0.005, 0.005),
        fontsize=8,
        frameon=False,
    )
    # colour bar of the wall value, ticks at round distances where the value is 1/d
    cax = fig.add_axes(box(_PANEL * (1 + F) + 0.1, 1.0, 0.15, 3.0))
    cb = fig.colorbar(cm.ScalarMappable(norm, cmap), cax=cax, orientation="vertical")
    if vision == "inverse":
        nice = (1, 2, 5, 10, 15, 20, 30, 50, 100, 200, 500)
        ticks = [float(d) for d in nice if 0.08 * vmax <= 1.0 / d <= 0.85 * vmax]
        ticks.insert(0, 1.0 / vmax)  # the nearest wall of all panels
        cb.set_ticks([1.0 / d for d in ticks], labels=[f"{d:.0f}" for d in ticks])
        cb.set_label(f"wall value 1/d; ticks: d ({units}); darker = nearer", fontsize=8)
    else:
        cb.set_label(f"wall slice value ({vision})", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return fig


def draw(
    path: str | Path, out: str | Path, seq: int = 0, frame: int | None = None, steps: int = 300
) -> Path:
    """Draw sequence ``seq`` of dataset ``path`` into PNG ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")

    seqs, meta = read_dataset(path)
    if not 0 <= seq < len(seqs):
        raise ValueError(f"{path}: has {len(seqs)} sequences, asked for --seq {seq}")
    s = seqs[seq]
    T = s.action.shape[1]
    t = min(T - 1, steps - 1) if frame is None else frame
    if not 0 <= t < T:
        raise ValueError(f"{path}: sequence {seq} has {T} steps, asked for --frame {frame}")
    fig = figure(s, meta, t, steps)
    return save_figure(fig, out, tight=False)
