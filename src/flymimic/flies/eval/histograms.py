r"""Feature histograms of tracks and their distances (the paper's Table 1, section 4).

**Histogram distance.** For a feature with values a (rollouts) and b (held-out data), both
binned on one grid of width ``bin_size`` aligned to multiples of it,

    L1 = Σ_k | n_a(k)/N_a − n_b(k)/N_b |   ∈ [0, 2]   (0: same histogram, 2: disjoint)

Bin size 1 as in Table 1: pixels for lengths (body axes, wing lengths, distances), degrees
for angles (wing angles); speed in px/frame and angular speed in deg/frame get 1 too. The
features are the paper's six (major, minor, both wing angles, both wing lengths) plus the
FlyBehaviorForecasting locomotion set: speed |Δp|, angular speed |wrap(Δori)|, distance of
the centre to the wall R − |p| and centre-to-centre distance between flies (every pair).
Rollout features come from the sampled part of the continuations only (steps after S). Speeds
are differences of consecutive frames of one track: held-out data given as several sequences
(:func:`feature_values` of a list) are differenced within each, never across the boundary
between two sequences (where the next dish's first frame follows the last dish's last one).

**Two protocols** (``EvalSettings.table1``). ``ours`` (above): the ten features against the
held-out (test) split, angles in degrees. ``paper`` (:func:`paper_table1`, section 4 of the
paper: "equal bin sizes of 1 were used across all features", the ground truth "averaged over
the training dataset"): the six features of Table 1 against the *training* split, each in the
data's own unit (px for lengths, radians for the wing angles), bin size 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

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
# the paper's Table 1: its six columns, each binned at 1 in the data's own unit
PAPER_FEATURES: tuple[str, ...] = FEATURES[:6]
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


Radius = float | Sequence[float]
"""One dish radius, or one per sequence of tracks (see :func:`feature_values`)."""


def feature_values(
    state: np.ndarray | Sequence[np.ndarray], arena_radius: Radius
) -> dict[str, np.ndarray]:
    """Flat values of every feature of tracks ``state`` [..., F, T+1, 9] (F flies on axis -3),
    or of a list of such tracks (sequences of their own lengths), each taken alone so that no
    speed is differenced across the boundary of two sequences.

    ``arena_radius``: the dish of every track, or a radius per sequence: per entry of the list,
    or per entry of the first axis of an array (each sequence's distance to its own wall).
    Lengths in pixels, angles in degrees; speeds per frame.
    """
    if isinstance(state, np.ndarray) and np.ndim(arena_radius) == 0:
        return _track_feature_values(state, float(arena_radius))
    tracks = list(state)
    radii = [float(arena_radius)] * len(tracks) if np.ndim(arena_radius) == 0 else arena_radius
    if len(radii) != len(tracks):
        raise ValueError(f"feature_values: {len(radii)} dish radii for {len(tracks)} sequences")
    parts = [_track_feature_values(s, r) for s, r in zip(tracks, radii, strict=True)]
    return {n: np.concatenate([p[n] for p in parts]) for n in FEATURES}


def _track_feature_values(state: np.ndarray, arena_radius: float) -> dict[str, np.ndarray]:
    """:func:`feature_values` of one array of tracks [..., F, T+1, 9]."""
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


def paper_feature_values(state: np.ndarray | Sequence[np.ndarray]) -> dict[str, np.ndarray]:
    """Flat values of the paper's six Table 1 features in the data's own units (px; radians for
    the wing angles) of tracks [..., F, T+1, 9] or of a list of them."""
    tracks = state if isinstance(state, list | tuple) else [state]
    columns = [np.asarray(s, dtype=np.float64) for s in tracks]
    return {
        n: np.concatenate([s[..., _COLUMN[n]].ravel() for s in columns]) for n in PAPER_FEATURES
    }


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
    model_state: np.ndarray | Sequence[np.ndarray],
    truth_state: np.ndarray | Sequence[np.ndarray],
    arena_radius: Radius,
    bin_sizes: dict[str, float] | None = None,
    truth_radius: Radius | None = None,
) -> dict[str, float]:
    """Table 1 (and the locomotion features) for tracks [..., F, T+1, 9] (or lists of them, see
    :func:`feature_values`) of each side; the model's dishes ``arena_radius``, the truth's
    ``truth_radius`` (default: the same)."""
    bins = {**BIN_SIZES, **(bin_sizes or {})}
    fa = feature_values(model_state, arena_radius)
    fb = feature_values(truth_state, arena_radius if truth_radius is None else truth_radius)
    return {n: histogram_l1(fa[n], fb[n], bins[n]) for n in FEATURES if fa[n].size and fb[n].size}


def paper_table1(
    model_state: np.ndarray | Sequence[np.ndarray], train_state: np.ndarray | Sequence[np.ndarray]
) -> dict[str, float]:
    """The paper's Table 1: L1 of the six features' histograms at bin size 1 in the data's own
    units, the model's tracks against the training split's ``train_state``."""
    fa, fb = paper_feature_values(model_state), paper_feature_values(train_state)
    return {n: histogram_l1(fa[n], fb[n], 1.0) for n in PAPER_FEATURES if fa[n].size and fb[n].size}


# ----------------------------------------------------------------------------- display
# what each feature is and its unit, for axis labels
LABELS: dict[str, tuple[str, str]] = {
    "major": ("body major axis", "px"),
    "minor": ("body minor axis", "px"),
    "wing_l_ang": ("left wing angle", "deg"),
    "wing_r_ang": ("right wing angle", "deg"),
    "wing_l_len": ("left wing length", "px"),
    "wing_r_len": ("right wing length", "px"),
    "speed": ("speed", "px/frame"),
    "ang_speed": ("angular speed", "deg/frame"),
    "dist_wall": ("distance to the wall", "px"),
    "dist_flies": ("distance between flies", "px"),
}
# features that cannot be negative: a drawn range never starts below 0
NONNEGATIVE = frozenset(FEATURES) - {"wing_l_ang", "wing_r_ang"}
DISPLAY_QUANTILES = (0.5, 99.5)  # percent of the held-out data a picture's axis spans
DISPLAY_BINS = (12, 50)  # fewest and most bars a picture's histogram draws


def display_range(
    truth: np.ndarray, nonnegative: bool = False, quantiles: tuple[float, float] = DISPLAY_QUANTILES
) -> tuple[float, float]:
    """The axis range of a histogram picture: the ``quantiles`` (percent) of the held-out data
    ``truth``, so that a few outliers (of either side) do not squeeze the bulk into one bar;
    never below 0 for a ``nonnegative`` feature. Pictures only: the L1 distances bin the
    whole samples."""
    v = np.asarray(truth, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("display_range: the held-out data have no finite value")
    lo, hi = (float(q) for q in np.percentile(v, quantiles))
    if hi <= lo:  # a constant feature: one unit around it
        lo, hi = lo - 0.5, hi + 0.5
    if nonnegative:
        lo = max(lo, 0.0)
    return lo, hi


def display_edges(truth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Bin edges over [lo, hi]: the Freedman-Diaconis width of ``truth``'s values inside the
    range, as many bars as that makes within :data:`DISPLAY_BINS`."""
    v = np.asarray(truth, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v >= lo) & (v <= hi)]
    fewest, most = DISPLAY_BINS
    bins = fewest
    if v.size > 1:
        q25, q75 = np.percentile(v, [25, 75])
        width = 2.0 * (q75 - q25) / v.size ** (1 / 3)
        if width > 0:
            bins = int(np.clip(math.ceil((hi - lo) / width), fewest, most))
    return np.linspace(lo, hi, bins + 1)
