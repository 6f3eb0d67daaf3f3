r"""The paper's evaluation (section 4): feature histograms (Table 1, Figure 4) and held-out
log-likelihood against the reference fly's exact floor.

**Histogram distance.** For a feature with values a (rollouts) and b (held-out data), both
binned on one grid of width ``bin_size`` aligned to multiples of it,

    L1 = Σ_k | n_a(k)/N_a − n_b(k)/N_b |   ∈ [0, 2]   (0: same histogram, 2: disjoint)

Bin size 1 as in Table 1: pixels for lengths (body axes, wing lengths, distances), degrees
for angles (wing angles); speed in px/frame and angular speed in deg/frame get 1 too. The
features are the paper's six (major, minor, both wing angles, both wing lengths) plus the
FlyBehaviorForecasting locomotion set: speed |Δp|, angular speed |wrap(Δori)|, distance of
the centre to the wall R − |p| and centre-to-centre distance between flies (every pair).
Rollout features come from the sampled part of the continuations only (steps after S).

**Held-out log-likelihood.** Per window of held-out data, log p(y_obs | x) of the actions
(steps the wall clipped left out, as the floor does); per step = −Σ log p / Σ observed steps.
VRNN-PI: the IWAE/SMC estimate with many particles (a lower bound in expectation); srnn and
Gaussian models: exact. The floor is the reference fly's exact log-likelihood of the same
windows (its own generating model, so no learned model beats it in expectation: by Gibbs'
inequality E[log q] ≤ E[log p]). ``gap`` = model − floor in nats/step, with the paired
standard error over windows; ``above_floor`` flags a model whose log-likelihood exceeds the
floor by more than 3 standard errors — a bug (a missing Jacobian, a leak of the future).

**Calibration** (Figure 5 made quantitative): at horizons 1, 10, 25, 50 steps after the seed,
the fraction of (seed sequence, fly) cases whose true position lies inside the 50/80/95 %
highest-density region of a KDE over the sampled positions (:func:`hdr_coverage`), and the
energy score of the positions and the CRPS of each coordinate
(:mod:`flymimic.flies.eval.calibration`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.common.figures import save_figure
from flymimic.flies.eval.continuation import Actor

ANGLE_FEATURES = ("wing_l_ang", "wing_r_ang", "ang_speed")
FEATURES: tuple[str, ...] = (
    "major",
    "minor",
    "wing_l_ang",
    "wing_r_ang",
    "wing_l_len",
    "wing_r_len",
    "speed",
    "ang_speed",
    "dist_wall",
    "dist_flies",
)
# Table 1: "equal bin sizes of 1": pixels for lengths, degrees for angles
BIN_SIZES: dict[str, float] = {name: 1.0 for name in FEATURES}
_COLUMN = {
    "x": 0,
    "y": 1,
    "ori": 2,
    "wing_l_len": 3,
    "wing_l_ang": 4,
    "wing_r_len": 5,
    "wing_r_ang": 6,
    "major": 7,
    "minor": 8,
}


def feature_values(state: np.ndarray, arena_radius: float) -> dict[str, np.ndarray]:
    """Flat values of every feature of tracks ``state`` [..., F, T+1, 9] (F flies on axis -3).

    Lengths in pixels, angles in degrees; speeds per frame.
    """
    s = np.asarray(state, dtype=np.float64)
    out = {n: s[..., _COLUMN[n]].ravel() for n in ("major", "minor", "wing_l_len", "wing_r_len")}
    for n in ("wing_l_ang", "wing_r_ang"):
        out[n] = np.degrees(s[..., _COLUMN[n]]).ravel()
    d = np.diff(s[..., :3], axis=-2)
    out["speed"] = np.hypot(d[..., 0], d[..., 1]).ravel()
    out["ang_speed"] = np.degrees(np.abs((d[..., 2] + math.pi) % (2 * math.pi) - math.pi)).ravel()
    out["dist_wall"] = (arena_radius - np.hypot(s[..., 0], s[..., 1])).ravel()
    F = s.shape[-3]
    pairs = [
        np.hypot(s[..., i, :, 0] - s[..., j, :, 0], s[..., i, :, 1] - s[..., j, :, 1]).ravel()
        for i in range(F)
        for j in range(i + 1, F)
    ]
    out["dist_flies"] = np.concatenate(pairs) if pairs else np.zeros(0)
    return out


def histogram_pair(
    a: np.ndarray, b: np.ndarray, bin_size: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edges, p_a, p_b): normalised histograms of a and b on one grid of width ``bin_size``
    aligned to multiples of it."""
    a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0 or b.size == 0:
        raise ValueError("histogram_pair: both samples need at least one finite value")
    lo = math.floor(min(a.min(), b.min()) / bin_size)
    hi = math.floor(max(a.max(), b.max()) / bin_size) + 1
    edges = np.arange(lo, hi + 1) * bin_size
    pa = np.histogram(a, edges)[0] / a.size
    pb = np.histogram(b, edges)[0] / b.size
    return edges, pa, pb


def histogram_l1(a: np.ndarray, b: np.ndarray, bin_size: float = 1.0) -> float:
    """L1 distance of the normalised histograms of a and b (bin width ``bin_size``), in [0, 2]."""
    _, pa, pb = histogram_pair(a, b, bin_size)
    return float(np.abs(pa - pb).sum())


def histogram_distances(
    model_state: np.ndarray,
    truth_state: np.ndarray,
    arena_radius: float,
    bin_sizes: dict[str, float] | None = None,
) -> dict[str, float]:
    """Table 1 (and the locomotion features) for tracks [..., F, T+1, 9] of each side."""
    bins = {**BIN_SIZES, **(bin_sizes or {})}
    fa = feature_values(model_state, arena_radius)
    fb = feature_values(truth_state, arena_radius)
    return {n: histogram_l1(fa[n], fb[n], bins[n]) for n in FEATURES if fa[n].size and fb[n].size}


# ----------------------------------------------------------------------------- likelihood
def log_likelihoods(
    actor: Actor, windows: np.ndarray, clipped: np.ndarray, batch: int = 64, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(log p [W], observed steps [W]) of held-out ``windows`` [W, T, 160] (x then y) whose
    ``clipped`` [W, T] steps are left out."""
    g = torch.Generator().manual_seed(int(seed))
    lp, n = [], []
    for i in range(0, len(windows), batch):
        w = torch.as_tensor(np.asarray(windows[i : i + batch], dtype=np.float64))
        observed = ~torch.as_tensor(np.asarray(clipped[i : i + batch], dtype=bool))
        lp.append(actor.log_prob(w[..., :151], w[..., 151:], observed, g).numpy())
        n.append(observed.sum(-1).numpy())
    return np.concatenate(lp).astype(np.float64), np.concatenate(n).astype(np.float64)


def nll_summary(log_p: np.ndarray, steps: np.ndarray) -> tuple[float, float]:
    """(NLL per step, its standard error over windows)."""
    per_window = -log_p / np.maximum(steps, 1)
    mean = float(-log_p.sum() / max(steps.sum(), 1))
    se = (
        float(per_window.std(ddof=1) / math.sqrt(len(per_window)))
        if len(per_window) > 1
        else math.nan
    )
    return mean, se


def floor_gap(
    log_p: np.ndarray, floor_log_p: np.ndarray, steps: np.ndarray, sigmas: float = 3.0
) -> dict[str, Any]:
    """Gap of a model's NLL/step to the floor's on the same windows, paired standard error,
    and whether the model sits *above* the floor (higher log-likelihood) beyond ``sigmas``."""
    d = (floor_log_p - log_p) / np.maximum(steps, 1)  # > 0: the model is worse than the floor
    gap = float((floor_log_p - log_p).sum() / max(steps.sum(), 1))
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else 0.0
    return {"gap_nats_per_step": gap, "gap_stderr": se, "above_floor": bool(gap < -sigmas * se)}


# ----------------------------------------------------------------------------- figure 4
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


# ----------------------------------------------------------------------------- evaluate
def held_out(path: str | Path, split: str = "test") -> tuple[list, np.ndarray, np.ndarray, dict]:
    """(sequences of the split's arenas, windows, clipped, meta) of a dataset file; an empty
    split falls back to val, then train (small files)."""
    from flymimic.flies.data.dataset import read_dataset, read_windows

    seqs, meta = read_dataset(path)
    order = [split] + [s for s in ("test", "val", "train") if s != split]
    for name in order:
        windows, _, clipped = read_windows(path, name)
        arenas = set(meta.get("splits", {}).get(name, []))
        chosen = [s for s in seqs if s.arena_id in arenas]
        if len(windows) and chosen:
            meta = {**meta, "evaluated_split": name}
            return chosen, windows, clipped, meta
    raise ValueError(f"{path}: no split with windows")


def evaluate(
    actor: Actor,
    data: str | Path,
    out: str | Path,
    seed_steps: int = 50,
    steps: int = 200,
    samples: int = 8,
    arenas: int = 8,
    seed: int = 0,
    split: str = "test",
    max_windows: int | None = None,
) -> dict[str, Any]:
    """Table 1, held-out NLL, HDR coverage, energy score and CRPS (from the ``samples``
    continuations of each of ``arenas`` seed sequences) for one model on a dataset file; writes ``metrics.json`` and
    ``histograms.png`` (Figure 4) under ``out``; returns the metrics."""
    from flymimic.flies.eval.calibration import crps, energy_score
    from flymimic.flies.eval.continuation import ReferenceActor, continue_sequences
    from flymimic.flies.reference.behaviour import BehaviourConfig
    from flymimic.flies.world.arena import Arena

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seqs, windows, clipped, meta = held_out(data, split)
    if max_windows is not None:
        windows, clipped = windows[:max_windows], clipped[:max_windows]
    arena = Arena(
        radius=float(meta.get("arena_radius", 65.0)), margin=float(meta.get("arena_margin", 1.0))
    )
    chosen = seqs[:arenas]
    c = continue_sequences(
        actor, chosen, seed_steps, steps, samples, seed, arena, str(meta.get("vision", "inverse"))
    )
    truth = np.concatenate([s.state for s in seqs], axis=1)  # all held-out frames [F, ΣT, 9]
    rollouts = c.state[:, :, :, seed_steps:]  # sampled part, from the last seed state
    hist = histogram_distances(rollouts, truth[None], arena.radius)
    draw_histograms(rollouts, truth[None], arena.radius, out / "histograms.png", actor.name)

    log_p, n = log_likelihoods(actor, windows, clipped, seed=seed)
    nll, se = nll_summary(log_p, n)
    model: dict[str, Any] = {
        "hist_l1": hist,
        "nll_per_step": nll,
        "nll_stderr": se,
        "likelihood": "exact" if actor.exact else "particle estimate",
    }
    model["coverage"] = calibration(c)
    model["energy_score"] = energy_score(c)
    model["crps"] = crps(c)
    if not actor.exact:
        model["particles"] = getattr(actor, "particles", None)
        model["ess"] = getattr(actor, "last_ess", None)
    result: dict[str, Any] = {"models": {actor.name: model}, "floor_nll_per_step": None}
    if "behaviour" in meta:
        ref = ReferenceActor(BehaviourConfig.from_dict(meta["behaviour"]))
        floor_lp, _ = log_likelihoods(ref, windows, clipped)
        result["floor_nll_per_step"], result["floor_stderr"] = nll_summary(floor_lp, n)
        model.update(floor_gap(log_p, floor_lp, n))
    result["config"] = {
        "data": str(data),
        "split": meta["evaluated_split"],
        "windows": int(len(windows)),
        "seed_steps": seed_steps,
        "steps": steps,
        "samples": samples,
        "arenas": len(chosen),
        "seed": seed,
        "bin_sizes": BIN_SIZES,
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result


# ----------------------------------------------------------------------------- calibration
HORIZONS = (1, 10, 25, 50)
LEVELS = (0.5, 0.8, 0.95)


def hdr_coverage(
    samples: np.ndarray, truth: np.ndarray, levels: tuple[float, ...] = LEVELS
) -> dict[str, float]:
    """Coverage of the highest-density regions of a Gaussian KDE (scipy, Scott's bandwidth).

    samples [N, M, 2] (M sampled positions for each of N cases), truth [N, 2]. The α-HDR is
    {p : KDE(p) ≥ the (1 − α) quantile of the density of the samples}, each sample's density
    taken under the KDE of the *other* M − 1 (with its own kernel, a sample sits on a bump no
    new point sees: the threshold rose and a calibrated forecast covered 0.42 / 0.70 / 0.86 of
    the truths at M = 50 instead of 0.50 / 0.80 / 0.95). With k of the M samples below the
    truth's density, k is uniform on 0..M for a calibrated forecast, so a case counts
    clip(k + 1 − (1 − α)(M + 1), 0, 1): the finite-M quantile made exact in expectation
    (whole cases except the one straddling the cut). Returns level -> mean count (NaN when no
    case had a usable cloud); cases whose samples are singular are left out.
    """
    from scipy.stats import gaussian_kde

    inside: dict[float, list[float]] = {a: [] for a in levels}
    for s, y in zip(samples, truth, strict=True):
        try:
            kde = gaussian_kde(s.T)
        except (np.linalg.LinAlgError, ValueError):
            continue  # a cloud too small or flat (a fly that stood still) has no 2-d density
        cov = kde.covariance
        if not np.isfinite(cov).all() or np.linalg.cond(cov) > 1e10:
            continue  # scipy accepted it, but the samples lie on a line: no 2-d density either
        m = len(s)
        d = np.concatenate([s, y[None]])[:, None, :] - s[None, :, :]  # [M + 1, M, 2]
        kernel = np.exp(-0.5 * np.einsum("ijk,kl,ijl->ij", d, np.linalg.inv(cov), d))
        norm = 2 * np.pi * np.sqrt(np.linalg.det(cov))
        others = (kernel[:m].sum(1) - 1.0) / ((m - 1) * norm)  # each sample's own kernel is 1
        below = int((others < kernel[m].sum() / (m * norm)).sum())  # the truth: KDE(y)
        for a in levels:
            inside[a].append(float(np.clip(below + 1 - (1 - a) * (m + 1), 0.0, 1.0)))
    return {str(a): float(np.mean(v)) if v else math.nan for a, v in inside.items()}


def calibration(c, horizons: tuple[int, ...] = HORIZONS) -> dict[str, dict[str, float]]:
    """HDR coverage of a :class:`~flymimic.flies.eval.continuation.Continuation`'s future positions
    against its truth, per horizon h (steps after the seed) that the truth reaches."""
    S = c.seed_steps
    out = {}
    for h in horizons:
        t = S + h
        if t >= c.truth.shape[2] or t >= c.state.shape[3]:
            continue
        pos = c.state[:, :, :, t, :2].transpose(0, 2, 1, 3)  # [A, F, M, 2]
        A, F, M, _ = pos.shape
        out[str(h)] = hdr_coverage(pos.reshape(A * F, M, 2), c.truth[:, :, t, :2].reshape(A * F, 2))
    return out
