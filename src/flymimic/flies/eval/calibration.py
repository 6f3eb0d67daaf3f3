r"""More calibration of future positions (Figure 5 made quantitative), beside the HDR coverage
of :func:`flymimic.flies.eval.evaluate.hdr_coverage`.

For a :class:`~flymimic.flies.eval.continuation.Continuation` with M sampled positions
p^{(m)}_{a,f,t} of every fly f of seed sequence a, and its true position p_{a,f,t}, at horizon
h (t = S + h) over the N = A·F cases:

    KDE log score     (1/N) Σ log \hat p_KDE(p_{a,f,t} | p^{(1..M)}_{a,f,t})   nats, higher is better
                      (Gaussian KDE, Scott's bandwidth, the same KDE as the HDR coverage)
    best-of-K         (1/N) Σ min_{m ≤ K} ‖p^{(m)}_{a,f,t} − p_{a,f,t}‖         px, lower is better
    displacement      (minADE-style at one horizon: FlyBehaviorForecasting's "best of K")
    energy score      (1/N) Σ ES(p^{(1..M)}, p) = E‖P − p‖ − ½ E‖P − P'‖        px, lower is better
                      (the multivariate CRPS)
    CRPS of x, of y   (1/N) Σ CRPS(x^{(1..M)}, x) = E|X − x| − ½ E|X − X'|        px, lower is better
                      (each coordinate's marginal alone; the energy score of one dimension)

The energy score and the CRPS are ``scoringrules``'s ensemble estimators (``es_ensemble`` and
``crps_ensemble``), both the score of the empirical distribution of the M samples (not the
"fair" estimator), so the CRPS of a cloud spread along one axis equals its energy score. The
CRPS uses the quantile-decomposition estimator ("qd"): the same value as the energy form, in
O(M log M) instead of O(M²) (scoringrules' NumPy backend without numba builds the M × M
distances).

A case whose sampled cloud is singular (a fly that stood still in every sample) has no 2-d
KDE and is left out of the log score, as it is of the coverage. ``draw_reliability`` plots the
HDR coverage against the nominal level, one panel per horizon, one line per model;
``draw_kde_heatmaps`` is the paper's Figure 5 (the KDE of one fly's future positions per
horizon, with its true position).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flymimic.common.figures import save_figure
from flymimic.flies.eval.evaluate import HORIZONS, LEVELS


def _positions(c, h: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(samples [N, M, 2], truth [N, 2]) at horizon h, or None when the truth ends earlier."""
    t = c.seed_steps + h
    if t >= c.truth.shape[2] or t >= c.state.shape[3]:
        return None
    pos = c.state[:, :, :, t, :2].transpose(0, 2, 1, 3)  # [A, F, M, 2]
    A, F, M, _ = pos.shape
    return pos.reshape(A * F, M, 2), c.truth[:, :, t, :2].reshape(A * F, 2)


def kde_log_scores(samples: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """log KDE density of each truth [N, 2] under its samples [N, M, 2]; NaN where singular."""
    from scipy.stats import gaussian_kde

    out = np.full(len(truth), np.nan)
    for i, (s, y) in enumerate(zip(samples, truth, strict=True)):
        try:
            out[i] = float(gaussian_kde(s.T).logpdf(y[:, None])[0])
        except (np.linalg.LinAlgError, ValueError):
            continue
    return out


def kde_log_score(c, horizons: tuple[int, ...] = HORIZONS) -> dict[str, float]:
    """Mean KDE log score per horizon (str) that the truth reaches."""
    out = {}
    for h in horizons:
        if (pair := _positions(c, h)) is None:
            continue
        scores = kde_log_scores(*pair)
        out[str(h)] = float(np.nanmean(scores)) if np.isfinite(scores).any() else math.nan
    return out


def best_of_k_displacement(c, k: int, horizons: tuple[int, ...] = HORIZONS) -> dict[str, float]:
    """Mean over cases of the smallest distance (px) of the first ``k`` samples to the truth."""
    out = {}
    for h in horizons:
        if (pair := _positions(c, h)) is None:
            continue
        samples, truth = pair
        d = np.linalg.norm(samples[:, :k] - truth[:, None], axis=-1)
        out[str(h)] = float(d.min(axis=1).mean())
    return out


def energy_score(c, horizons: tuple[int, ...] = HORIZONS) -> dict[str, float]:
    """Mean energy score (px) of the sampled positions per horizon."""
    import scoringrules

    out = {}
    for h in horizons:
        if (pair := _positions(c, h)) is None:
            continue
        samples, truth = pair
        es = scoringrules.es_ensemble(truth, samples, m_axis=-2, v_axis=-1, estimator="nrg")
        out[str(h)] = float(np.mean(es))
    return out


def crps_per_coordinate(samples: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """CRPS [N, 2] of each case's x and y: truth [N, 2] under its samples [N, M, 2]."""
    import scoringrules

    return np.asarray(scoringrules.crps_ensemble(truth, samples, m_axis=-2, estimator="qd"))


def crps(c, horizons: tuple[int, ...] = HORIZONS) -> dict[str, dict[str, float]]:
    """Mean CRPS (px) of the sampled x and of the sampled y per horizon: h -> {"x", "y"}."""
    out = {}
    for h in horizons:
        if (pair := _positions(c, h)) is None:
            continue
        mean = crps_per_coordinate(*pair).mean(axis=0)
        out[str(h)] = {"x": float(mean[0]), "y": float(mean[1])}
    return out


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


def draw_kde_heatmaps(
    c, out: str | Path, arena: int = 0, horizons: tuple[int, ...] = HORIZONS, grid: int = 120
) -> Path:
    """Figure 5: per fly of seed sequence ``arena`` (rows) and horizon (columns), the KDE of
    the sampled positions around the true position (cross), the samples (dots) and the dish
    wall (dashed), each panel zoomed to the cloud."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle
    from scipy.stats import gaussian_kde

    R = float(c.meta.get("arena_radius", 65.0))
    hs = [h for h in horizons if _positions(c, h) is not None]
    F = c.state.shape[2]
    fig, axes = plt.subplots(
        F, max(len(hs), 1), figsize=(3.0 * max(len(hs), 1), 3.0 * F), squeeze=False, dpi=90
    )
    for col, h in enumerate(hs):
        t = c.seed_steps + h
        for f in range(F):
            ax = axes[f, col]
            s, y = c.state[arena, :, f, t, :2], c.truth[arena, f, t, :2]
            # zoomed on the truth: the cloud of a few steps is a few px across in a 130 px dish
            half = max(5.0, 1.3 * float(np.linalg.norm(s - y, axis=-1).max()))
            half = min(half, R)
            u, v = (
                np.linspace(y[0] - half, y[0] + half, grid),
                np.linspace(y[1] - half, y[1] + half, grid),
            )
            gx, gy = np.meshgrid(u, v)
            try:
                dens = gaussian_kde(s.T)(np.stack([gx.ravel(), gy.ravel()])).reshape(grid, grid)
                ax.imshow(dens, origin="lower", cmap="magma", extent=(u[0], u[-1], v[0], v[-1]))
            except (np.linalg.LinAlgError, ValueError):
                pass  # a singular cloud: samples only
            ax.plot(s[:, 0], s[:, 1], ".", color="w", ms=1.5, alpha=0.6)
            ax.plot(*y, "x", color="cyan", ms=9, mew=2)
            ax.add_patch(Circle((0, 0), R, fill=False, color="w", lw=1, ls="--"))
            ax.set_xlim(u[0], u[-1])
            ax.set_ylim(v[0], v[-1])
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_xlabel(f"{2 * half:.0f} px across", fontsize=7)
            if f == 0:
                ax.set_title(f"horizon {h} steps", fontsize=9)
            if col == 0:
                ax.set_ylabel(f"fly {f}")
    fig.suptitle(
        f"{c.meta.get('policy', 'model')}: KDE of future positions, seed sequence {arena}",
        fontsize=10,
    )
    return save_figure(fig, out)
