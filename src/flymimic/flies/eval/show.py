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
from dataclasses import dataclass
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


@dataclass
class _View:
    """What every panel of one figure shares: the frame, the units and the wall colour scale."""

    s: Sequence
    t: int
    vision: str
    units: str
    radius: float
    wall: np.ndarray  # [F, 72] wall slices at step t
    fly: np.ndarray  # [F, 72] fly slices at step t
    width: float  # figure width, inches

    @property
    def flies(self) -> int:
        return self.wall.shape[0]

    def box(self, left: float, bottom: float, w: float, h: float) -> tuple[float, ...]:
        """Axes rectangle in figure fractions from inches."""
        return left / self.width, bottom / _HEIGHT, w / self.width, h / _HEIGHT


def _view(s: Sequence, meta: dict[str, Any], t: int) -> _View:
    dish = s.arena.radius if s.arena is not None else meta.get("arena_radius")  # its own first
    R = float(dish or np.nanmax(np.hypot(s.state[..., 0], s.state[..., 1])))
    F = s.perception.shape[0]
    return _View(
        s,
        t,
        str(meta.get("vision", "inverse")),
        str(meta.get("units") or "px"),
        R,
        s.perception[:, t, :N_SLICES],
        s.perception[:, t, N_SLICES : 2 * N_SLICES],
        _PANEL * (1 + F) + _BAR,
    )


def _draw_tracks(fig, v: _View, steps: int) -> None:
    """The dish with each fly's last ``steps`` positions, its body and its nearest wall."""
    from matplotlib.patches import Circle, Ellipse

    s, t, R = v.s, v.t, v.radius
    ax = fig.add_axes(v.box(0.05, 1.25, _PANEL - 0.2, 3.05))
    ax.add_patch(Circle((0, 0), R, fill=False, lw=1.5, color="k"))
    lo = max(0, t - steps + 1)
    for f in range(v.flies):
        c = _COLOURS[f % len(_COLOURS)]
        xs, ys = s.state[f, lo : t + 2, 0], s.state[f, lo : t + 2, 1]
        ax.plot(xs, ys, "-", color=c, lw=0.8, alpha=0.7)
        x, y, ori, major, minor = s.state[f, t][[0, 1, 2, 7, 8]]
        ax.add_patch(Ellipse((x, y), major, minor, angle=math.degrees(ori), color=c))
        ax.arrow(x, y, 0.8 * major * math.cos(ori), 0.8 * major * math.sin(ori), color=c, width=0.3)
        # the slice that sees the wall nearest, as in the vision panel's black spoke
        k = int(np.argmax(v.wall[f]))
        d = _distance(v.wall[f, k], v.vision)
        if d is not None:
            a = ori + slice_angles()[k]
            ax.plot([x, x + d * math.cos(a)], [y, y + d * math.sin(a)], ":", color=c, lw=1)
    ax.set_aspect("equal")
    ax.set_xlim(-R * 1.05, R * 1.05)
    ax.set_ylim(-R * 1.05, R * 1.05)
    ax.set_title(f"tracks, steps {lo}-{t}\n(dotted: to the nearest wall)", fontsize=10)
    ax.axis("off")


def _wall_disc(pax, v: _View, wall: np.ndarray, colour) -> None:
    """Wall slices as bars from the fly, the nearest wall's spoke, and the distance rings."""
    ego = slice_angles()
    wmax = max(float(wall.max()), 1e-12)
    bars = pax.bar(
        ego, wall / wmax, width=SLICE_WIDTH, bottom=0.0, color=colour, edgecolor="none", zorder=0.8
    )
    for b in bars:
        b.set_gid(_WALL_GID)
    k = int(np.argmax(wall))
    pax.plot([ego[k], ego[k]], [0, 1.0], "-", color="k", lw=1.4, zorder=3)
    # radial scale of the wall disc: circle r stands for value r * wmax
    radii = (0.25, 0.5, 1.0)
    dist = _distance(wmax * np.asarray(radii), v.vision)
    if dist is not None:
        labels = [f"{d:.0f} {v.units}" for d in dist]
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


def _fly_ring(pax, v: _View, f: int) -> str:
    """Fly slices as bars out from the dashed baseline; returns the panel's 'seen' caption."""
    th = np.linspace(0, 2 * math.pi, 200)
    pax.plot(th, np.full_like(th, _FLY_BOTTOM), "--", color="0.5", lw=0.6)
    fly = v.fly[f]
    fmax = float(fly.max())
    if fmax <= 0:
        return "no fly seen"
    other = _COLOURS[(1 - f) % len(_COLOURS)] if v.flies == 2 else "0.3"
    fb = pax.bar(
        slice_angles(),
        _FLY_HEIGHT * fly / fmax,
        width=SLICE_WIDTH,
        bottom=_FLY_BOTTOM,
        color=other,
        edgecolor="none",
        zorder=0.8,
    )
    for b in fb:
        b.set_gid(_FLY_GID)
    dfly = _distance(fmax, v.vision)
    return f"nearest fly {dfly:.0f} {v.units}" if dfly is not None else f"fly {fmax:.2g}"


def _draw_vision(fig, v: _View, f: int, wall_colour) -> None:
    """Fly ``f``'s egocentric panel: the wall disc inside, the fly ring outside."""
    wall = v.wall[f]
    pax = fig.add_axes(v.box(_PANEL * (1 + f) + 0.45, 0.8, 3.0, 3.3), projection="polar")
    pax.set_theta_zero_location("N")  # heading up; counter-clockwise = the fly's left
    _wall_disc(pax, v, wall, wall_colour)
    seen = _fly_ring(pax, v, f)
    pax.set_xticks(np.radians([0, 90, 180, 270]), ["ahead", "left", "behind", "right"])
    pax.xaxis.grid(True, color="0.8", lw=0.5)
    pax.set_ylim(0, _FLY_BOTTOM + _FLY_HEIGHT + 0.05)
    pax.plot([0], [0], marker="^", ms=7, color=_COLOURS[f % len(_COLOURS)], zorder=4)
    dmin, dmax = _distance(wall.max(), v.vision), _distance(wall.min(), v.vision)
    walls = (
        f"wall {dmin:.0f}-{dmax:.0f} {v.units}"
        if dmin is not None
        else f"wall {wall.min():.2g}-{wall.max():.2g}"
    )
    pax.set_title(f"fly {f + 1} vision, step {v.t}\n{walls}, {seen}", fontsize=10, pad=14)


def _legend(fig, v: _View, cmap) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    value = "1/d" if v.vision == "inverse" else "value"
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
            f"wall slices: bar from the fly, length and colour ~ {value}",
            f"fly slices: bar out from the dashed circle, length ~ {value}\n"
            "(colour of the fly seen)",
        ],
        loc="lower left",
        bbox_to_anchor=(0.005, 0.005),
        fontsize=8,
        frameon=False,
    )


def _colour_bar(fig, v: _View, norm, cmap, vmax: float) -> None:
    """Colour bar of the wall value, ticked at round distances where the value is 1/d."""
    from matplotlib import cm

    cax = fig.add_axes(v.box(_PANEL * (1 + v.flies) + 0.1, 1.0, 0.15, 3.0))
    cb = fig.colorbar(cm.ScalarMappable(norm, cmap), cax=cax, orientation="vertical")
    if v.vision == "inverse":
        nice = (1, 2, 5, 10, 15, 20, 30, 50, 100, 200, 500)
        ticks = [float(d) for d in nice if 0.08 * vmax <= 1.0 / d <= 0.85 * vmax]
        ticks.insert(0, 1.0 / vmax)  # the nearest wall of all panels
        cb.set_ticks([1.0 / d for d in ticks], labels=[f"{d:.0f}" for d in ticks])
        cb.set_label(f"wall value 1/d; ticks: d ({v.units}); darker = nearer", fontsize=8)
    else:
        cb.set_label(f"wall slice value ({v.vision})", fontsize=8)
    cb.ax.tick_params(labelsize=7)


def figure(s: Sequence, meta: dict[str, Any], t: int, steps: int = 300):
    """The matplotlib figure of sequence ``s`` at step ``t`` (tracks of the last ``steps``)."""
    import matplotlib.pyplot as plt
    from matplotlib import colors

    v = _view(s, meta, t)
    fig = plt.figure(figsize=(v.width, _HEIGHT), dpi=80)
    _draw_tracks(fig, v, steps)
    # Wall colour: one scale for every panel (value, darker = nearer).
    vmax = max(float(np.nanmax(v.wall)), 1e-12)
    norm = colors.Normalize(0.0, vmax)
    cmap = colors.LinearSegmentedColormap.from_list("wall", ["0.88", "0.2"])
    for f in range(v.flies):
        _draw_vision(fig, v, f, cmap(norm(v.wall[f])))
    _legend(fig, v, cmap)
    _colour_bar(fig, v, norm, cmap, vmax)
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
