"""A picture of a flies dataset, like the paper's Figure 1: tracks of both flies in the dish
and one frame of each fly's 72 wall + 72 fly vision slices."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flymimic.flies.dataset import read_dataset
from flymimic.flies.perception import N_SLICES, SLICE_WIDTH

_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange")


def draw(path: str | Path, out: str | Path, seq: int = 0, frame: int | None = None, steps: int = 300) -> Path:
    """Draw sequence ``seq`` of dataset ``path`` into PNG ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Ellipse

    seqs, meta = read_dataset(path)
    if not 0 <= seq < len(seqs):
        raise ValueError(f"{path}: has {len(seqs)} sequences, asked for --seq {seq}")
    s = seqs[seq]
    F, T = s.action.shape[:2]
    t = min(T - 1, steps - 1) if frame is None else frame
    if not 0 <= t < T:
        raise ValueError(f"{path}: sequence {seq} has {T} steps, asked for --frame {frame}")
    R = float(meta.get("arena_radius") or np.nanmax(np.hypot(s.state[..., 0], s.state[..., 1])))
    fig = plt.figure(figsize=(10, 4.2), dpi=80)
    ax = fig.add_subplot(1, 1 + F, 1)
    ax.add_patch(Circle((0, 0), R, fill=False, lw=1.5, color="k"))
    lo = max(0, t - steps + 1)
    for f in range(F):
        c = _COLOURS[f % len(_COLOURS)]
        xs, ys = s.state[f, lo : t + 2, 0], s.state[f, lo : t + 2, 1]
        ax.plot(xs, ys, "-", color=c, lw=0.8, alpha=0.7)
        x, y, ori, major, minor = s.state[f, t][[0, 1, 2, 7, 8]]
        ax.add_patch(Ellipse((x, y), major, minor, angle=math.degrees(ori), color=c))
        ax.arrow(x, y, 0.8 * major * math.cos(ori), 0.8 * major * math.sin(ori), color=c, width=0.3)
    ax.set_aspect("equal")
    ax.set_xlim(-R * 1.05, R * 1.05)
    ax.set_ylim(-R * 1.05, R * 1.05)
    ax.set_title(f"tracks, steps {lo}-{t}")
    ax.axis("off")
    # Vision as rings around the fly: the slice centre angle, heading up.
    for f in range(F):
        c = _COLOURS[f % len(_COLOURS)]
        pax = fig.add_subplot(1, 1 + F, 2 + f, projection="polar")
        k = np.arange(N_SLICES)
        ego = math.pi - (k + 0.5) * SLICE_WIDTH  # counter-clockwise from the heading
        wall, fly = s.perception[f, t, :N_SLICES], s.perception[f, t, N_SLICES : 2 * N_SLICES]
        pax.set_theta_zero_location("N")
        pax.bar(ego, wall / max(wall.max(), 1e-9), width=SLICE_WIDTH, bottom=1.0, color="0.6",
                label="wall (1/d, scaled)")
        pax.bar(ego, fly / max(fly.max(), 1e-9) if fly.max() > 0 else fly, width=SLICE_WIDTH,
                bottom=2.1, color=c, label="fly (1/d, scaled)")
        pax.set_yticks([])
        pax.set_xticks(np.radians([0, 90, 180, 270]), ["ahead", "left", "behind", "right"])
        pax.set_ylim(0, 3.2)
        pax.set_title(f"fly {f + 1} vision, step {t}")
        if f == 0:
            pax.legend(loc="lower left", fontsize=7, bbox_to_anchor=(-0.2, -0.2))
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
