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
    BIN_SIZES,
    FEATURES,
    LABELS,
    NONNEGATIVE,
    Radius,
    display_edges,
    display_range,
    feature_values,
    histogram_l1,
)

# per fly: the samples' colour and the truth's (darker), as in Figure 3's two flies
_FLY_COLOURS = (("tab:red", "darkred"), ("tab:blue", "navy"))


def _square(ax, x: tuple[float, float], y: tuple[float, float]) -> None:
    """Equal aspect on the box x × y, no ticks."""
    ax.set_xlim(*x)
    ax.set_ylim(*y)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _sample_alpha(samples: int) -> float:
    """Opacity of one sampled track: where about five overlap the colour is nearly solid."""
    return float(np.clip(1.0 / max(samples, 1) ** 0.5, 0.08, 0.6))


def _draw_dish_samples(ax, c: Continuation, a: int, samples: int) -> None:
    """Seed sequence ``a`` in the dish: the data's seed steps, ``samples`` sampled
    continuations per fly (thin, transparent), the data's own continuation over them."""
    from matplotlib import patheffects
    from matplotlib.patches import Circle

    S, R = c.seed_steps, c.radius(a)
    ax.add_patch(Circle((0, 0), R, fill=False, color="0.3", lw=1))
    halo = [patheffects.withStroke(linewidth=3.2, foreground="white")]
    alpha = _sample_alpha(samples)
    for f in range(c.state.shape[2]):
        light, dark = _FLY_COLOURS[f % len(_FLY_COLOURS)]
        for m in range(samples):
            xy = c.state[a, m, f, S:, :2]
            ax.plot(xy[:, 0], xy[:, 1], "-", color=light, lw=0.6, alpha=alpha)
        ends = c.state[a, :samples, f, -1, :2]
        ax.plot(ends[:, 0], ends[:, 1], ".", color=light, ms=2.5, alpha=min(1.0, 2 * alpha))
        truth = c.truth[a, f, :, :2]
        ax.plot(truth[: S + 1, 0], truth[: S + 1, 1], "-", color="k", lw=1.6, path_effects=halo)
        ax.plot(truth[S:, 0], truth[S:, 1], "-", color=dark, lw=1.6, path_effects=halo)
        ax.plot(*truth[-1], "X", color=dark, ms=7, mec="white", mew=0.8)
        ax.plot(*truth[S], "o", color="k", ms=4, mec="white", mew=0.6)
    _square(ax, (-R * 1.03, R * 1.03), (-R * 1.03, R * 1.03))


def _continuation_legend(fig, c: Continuation, samples: int) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="k", lw=1.6), Line2D([], [], ls="", marker="o", color="k")]
    labels = [f"data, seed steps ({c.seed_steps})", "start of the continuation"]
    policy = c.meta.get("policy", "model")
    for f in range(c.state.shape[2]):
        light, dark = _FLY_COLOURS[f % len(_FLY_COLOURS)]
        handles += [
            Line2D([], [], color=light, lw=1.0, alpha=0.7),
            Line2D([], [], color=dark, lw=1.6, marker="X", ms=6),
        ]
        labels += [f"fly {f + 1}: {policy}, {samples} samples", f"fly {f + 1}: data (end ✕)"]
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)


def continuation_figure(c: Continuation, columns: int = 4, samples: int | None = None):
    """Figure 3 as a matplotlib figure: per seed sequence (a panel each, at most ``columns``),
    ``samples`` of the sampled continuations (all by default) drawn thin and transparent, so
    their spread shows, under the data's own continuation; both flies in the dish."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    A = min(c.state.shape[0], columns)
    M = c.state.shape[1] if samples is None else min(samples, c.state.shape[1])
    fig, axes = plt.subplots(1, A, figsize=(3.4 * A, 4.3), squeeze=False, dpi=90)
    for a in range(A):
        _draw_dish_samples(axes[0, a], c, a, M)
        axes[0, a].set_title(f"seed sequence {a}", fontsize=9)
    steps = c.state.shape[3] - 1 - c.seed_steps
    fig.suptitle(
        f"{c.meta.get('policy', 'model')}: {M} sampled continuations of {steps} steps "
        f"after {c.seed_steps} seed steps, over the data's",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.11, 1, 1))
    _continuation_legend(fig, c, M)
    return fig


def draw_continuation(
    c: Continuation, out: str | Path, columns: int = 4, samples: int | None = None
) -> Path:
    """Figure 3 (:func:`continuation_figure`) into PNG ``out``."""
    return save_figure(continuation_figure(c, columns, samples), out, tight=False)


def histogram_figure(
    model_state: np.ndarray,
    truth_state: np.ndarray,
    arena_radius: Radius,
    label: str = "model",
    truth_radius: Radius | None = None,
):
    """Figure 4 as a matplotlib figure: per feature (one panel each), the density of the
    rollouts over the held-out data's, on an axis spanning the data's 0.5-99.5 % quantiles
    (:func:`~flymimic.flies.eval.histograms.display_range`) shared by both; the share of the
    rollouts' values outside it is printed in the panel. Titles carry Table 1's L1 (1-unit
    bins over all values, as the benchmark computes it). The dishes: as
    :func:`~flymimic.flies.eval.histograms.histogram_distances` takes them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fa = feature_values(model_state, arena_radius)
    fb = feature_values(truth_state, arena_radius if truth_radius is None else truth_radius)
    names = [n for n in FEATURES if fa[n].size and fb[n].size]
    cols = 5
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.9 * rows), squeeze=False, dpi=90)
    for ax, n in zip(axes.ravel(), names, strict=False):
        _draw_histogram_panel(ax, n, fa[n], fb[n], label)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{label}: feature densities of the sampled steps over the held-out data's")
    return fig


def _draw_histogram_panel(ax, name: str, model: np.ndarray, truth: np.ndarray, label: str) -> None:
    """One feature's densities on the truth's display range."""
    lo, hi = display_range(truth, nonnegative=name in NONNEGATIVE)
    edges = display_edges(truth, lo, hi)
    model, truth = model[np.isfinite(model)], truth[np.isfinite(truth)]
    pb = np.histogram(truth, edges, density=False)[0] / truth.size / np.diff(edges)
    pa = np.histogram(model, edges, density=False)[0] / model.size / np.diff(edges)
    ax.stairs(pa, edges, color="tab:purple", fill=True, alpha=0.45, label=label)
    ax.stairs(pb, edges, color="k", lw=1.2, label="held-out data")
    ax.set_xlim(lo, hi)
    ax.set_ylim(bottom=0)
    what, unit = LABELS[name]
    ax.set_xlabel(f"{what} ({unit})", fontsize=8)
    ax.set_ylabel(f"density (per {unit})", fontsize=8)
    ax.tick_params(labelsize=7)
    l1 = histogram_l1(model, truth, BIN_SIZES[name])
    ax.set_title(f"{what}: L1 = {l1:.2f}", fontsize=9)
    outside = float(np.mean((model < lo) | (model > hi)))
    if outside >= 0.005:
        ax.text(
            0.98, 0.95, f"{outside:.0%} of {label}\noutside", transform=ax.transAxes,
            ha="right", va="top", fontsize=7, color="tab:purple",
        )  # fmt: skip


def draw_histograms(
    model_state: np.ndarray,
    truth_state: np.ndarray,
    arena_radius: Radius,
    out: str | Path,
    label: str = "model",
    truth_radius: Radius | None = None,
) -> Path:
    """Figure 4 (:func:`histogram_figure`) into PNG ``out``."""
    figure = histogram_figure(model_state, truth_state, arena_radius, label, truth_radius)
    return save_figure(figure, out)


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

    R = c.radius(arena)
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
