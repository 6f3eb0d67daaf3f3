"""Pictures of an evaluation: continuations in the dish (Figure 3), the feature histograms of
rollouts over the data's (Figure 4), the KDE of future positions (Figure 5) and the reliability
of the HDR coverage."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flymimic.common.figures import save_figure
from flymimic.flies.eval.calibration import HORIZONS, LEVELS, positions_at
from flymimic.flies.eval.continuation import Continuation
from flymimic.flies.eval.histograms import (
    ANGLE_FEATURES,
    BIN_SIZES,
    FEATURES,
    feature_values,
    histogram_pair,
)

# (start arrow, seed track, continuation, end marker) per fly, as in Figure 3
_STYLES = (("red", "black", "purple", "red"), ("blue", "gray", "orange", "blue"))


def _square(ax, x: tuple[float, float], y: tuple[float, float]) -> None:
    """Equal aspect on the box x × y, no ticks."""
    ax.set_xlim(*x)
    ax.set_ylim(*y)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_dish_tracks(ax, tracks: np.ndarray, S: int, R: float) -> None:
    """Every fly's track [F, T+1, 9] in the dish of radius R: the seed part, then the rest."""
    from matplotlib.patches import Circle

    ax.add_patch(Circle((0, 0), R, fill=False, color="k", lw=1))
    for f in range(tracks.shape[0]):
        arrow, seed_c, cont_c, end_c = _STYLES[f % 2]
        xy = tracks[f, :, :2]
        ax.plot(xy[: S + 1, 0], xy[: S + 1, 1], ".-", color=seed_c, ms=2, lw=0.8)
        ax.plot(xy[S:, 0], xy[S:, 1], ".-", color=cont_c, ms=2, lw=0.8)
        o = tracks[f, 0, 2]
        ax.annotate(
            "",
            xy=(xy[0, 0] + 6 * math.cos(o), xy[0, 1] + 6 * math.sin(o)),
            xytext=(xy[0, 0], xy[0, 1]),
            arrowprops={"arrowstyle": "->", "color": arrow, "lw": 1.5},
        )
        ax.plot(xy[-1, 0], xy[-1, 1], "x", color=end_c, ms=8, mew=2)
    _square(ax, (-R * 1.05, R * 1.05), (-R * 1.05, R * 1.05))


def draw_continuation(c: Continuation, out: str | Path, sample: int = 0, columns: int = 4) -> Path:
    """Figure 3 of the paper: per seed sequence (column), one sampled continuation (top)
    and the data's own continuation (bottom), both flies in the dish."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    A = min(c.state.shape[0], columns)
    S = c.seed_steps
    R = float(c.meta.get("arena_radius", 65.0))
    fig, axes = plt.subplots(2, A, figsize=(3.0 * A, 6.2), squeeze=False, dpi=90)
    for a in range(A):
        for row, (tracks, label) in enumerate(
            [
                (c.state[a, sample], f"{c.meta.get('policy', 'model')} (sample {sample})"),
                (c.truth[a], "ground truth"),
            ]
        ):
            ax = axes[row, a]
            _draw_dish_tracks(ax, tracks, S, R)
            if a == 0:
                ax.set_ylabel(label)
            if row == 0:
                ax.set_title(f"seed sequence {a}", fontsize=9)
    fig.suptitle(f"{S} seed steps, {c.state.shape[3] - 1 - S} sampled steps", fontsize=10)
    return save_figure(fig, out)


def draw_histograms(
    model_state: np.ndarray,
    truth_state: np.ndarray,
    arena_radius: float,
    out: str | Path,
    label: str = "model",
) -> Path:
    """Figure 4: per feature, the rollouts' histogram over the held-out data's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fa = feature_values(model_state, arena_radius)
    fb = feature_values(truth_state, arena_radius)
    names = [n for n in FEATURES if fa[n].size and fb[n].size]
    cols = 5
    fig, axes = plt.subplots(
        math.ceil(len(names) / cols), cols, figsize=(3.2 * cols, 5.5), squeeze=False, dpi=90
    )
    for ax, n in zip(axes.ravel(), names, strict=False):
        edges, pa, pb = histogram_pair(fa[n], fb[n], BIN_SIZES[n])
        ax.stairs(pb, edges, color="k", label="held-out data")
        ax.stairs(pa, edges, color="tab:purple", fill=True, alpha=0.5, label=label)
        unit = "deg" if n in ANGLE_FEATURES else "px"
        ax.set_title(f"{n} [{unit}]  L1={np.abs(pa - pb).sum():.2f}", fontsize=9)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    return save_figure(fig, out)


def draw_reliability(coverage: dict[str, dict[str, dict[str, float]]], out: str | Path) -> Path:
    """Reliability diagram: per horizon, observed HDR coverage vs nominal level per model.

    coverage: model -> horizon -> level -> fraction (the ``coverage`` of metrics.json)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    horizons = sorted({h for cov in coverage.values() for h in cov}, key=int)
    fig, axes = plt.subplots(
        1, max(len(horizons), 1), figsize=(3.2 * max(len(horizons), 1), 3.3), squeeze=False, dpi=90
    )
    for ax, h in zip(axes[0], horizons, strict=False):
        ax.plot([0, 1], [0, 1], color="k", lw=0.8, ls="--")
        for name, cov in coverage.items():
            if h not in cov:
                continue
            levels = [float(a) for a in cov[h]]
            ax.plot(levels, [cov[h][a] for a in cov[h]], "o-", ms=4, label=name)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xticks(LEVELS)
        ax.set_title(f"horizon {h} steps", fontsize=9)
        ax.set_xlabel("nominal HDR level")
    axes[0, 0].set_ylabel("observed coverage")
    axes[0, 0].legend(fontsize=6)
    return save_figure(fig, out)


def _draw_kde_panel(ax, s: np.ndarray, y: np.ndarray, R: float, grid: int) -> None:
    """The KDE of samples ``s`` [M, 2] on a ``grid`` x ``grid`` box around the truth ``y``."""
    from matplotlib.patches import Circle
    from scipy.stats import gaussian_kde

    # zoomed on the truth: the cloud of a few steps is a few px across in a 130 px dish
    half = max(5.0, 1.3 * float(np.linalg.norm(s - y, axis=-1).max()))
    half = min(half, R)
    u = np.linspace(y[0] - half, y[0] + half, grid)
    v = np.linspace(y[1] - half, y[1] + half, grid)
    gx, gy = np.meshgrid(u, v)
    try:
        dens = gaussian_kde(s.T)(np.stack([gx.ravel(), gy.ravel()])).reshape(grid, grid)
        ax.imshow(dens, origin="lower", cmap="magma", extent=(u[0], u[-1], v[0], v[-1]))
    except (np.linalg.LinAlgError, ValueError):
        pass  # a singular cloud: samples only
    ax.plot(s[:, 0], s[:, 1], ".", color="w", ms=1.5, alpha=0.6)
    ax.plot(*y, "x", color="cyan", ms=9, mew=2)
    ax.add_patch(Circle((0, 0), R, fill=False, color="w", lw=1, ls="--"))
    _square(ax, (u[0], u[-1]), (v[0], v[-1]))
    ax.set_xlabel(f"{2 * half:.0f} px across", fontsize=7)


def draw_kde_heatmaps(
    c, out: str | Path, arena: int = 0, horizons: tuple[int, ...] = HORIZONS, grid: int = 120
) -> Path:
    """Figure 5: per fly of seed sequence ``arena`` (rows) and horizon (columns), the KDE of
    the sampled positions around the true position (cross), the samples (dots) and the dish
    wall (dashed), each panel zoomed to the cloud."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R = float(c.meta.get("arena_radius", 65.0))
    hs = [h for h in horizons if positions_at(c, h) is not None]
    F = c.state.shape[2]
    fig, axes = plt.subplots(
        F, max(len(hs), 1), figsize=(3.0 * max(len(hs), 1), 3.0 * F), squeeze=False, dpi=90
    )
    for col, h in enumerate(hs):
        t = c.seed_steps + h
        for f in range(F):
            ax = axes[f, col]
            _draw_kde_panel(ax, c.state[arena, :, f, t, :2], c.truth[arena, f, t, :2], R, grid)
            if f == 0:
                ax.set_title(f"horizon {h} steps", fontsize=9)
            if col == 0:
                ax.set_ylabel(f"fly {f}")
    fig.suptitle(
        f"{c.meta.get('policy', 'model')}: KDE of future positions, seed sequence {arena}",
        fontsize=10,
    )
    return save_figure(fig, out)
