"""Figures 3 and 4: what each panel shows and on which range, asserted on matplotlib objects."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from flymimic.flies.eval.continuation import Continuation
from flymimic.flies.eval.figures import continuation_figure, draw_histograms, histogram_figure
from flymimic.flies.eval.histograms import (
    DISPLAY_BINS,
    FEATURES,
    display_edges,
    display_range,
    feature_values,
)

R = 65.0


def _tracks(rng, shape, spread):
    """Random-walk tracks [..., F, T+1, 9] inside the dish with plausible body sizes."""
    s = np.zeros((*shape, 9))
    s[..., :2] = np.clip(np.cumsum(rng.normal(0, spread, (*shape, 2)), axis=-2), -40, 40)
    s[..., 2] = np.cumsum(rng.normal(0, 0.1, shape), axis=-1)
    s[..., 3], s[..., 5] = rng.normal(6, 0.2, shape), rng.normal(6, 0.2, shape)  # wing lengths
    s[..., 4], s[..., 6] = rng.normal(-0.2, 0.1, shape), rng.normal(0.2, 0.1, shape)
    s[..., 7], s[..., 8] = rng.normal(10, 0.3, shape), rng.normal(4, 0.1, shape)
    return s


def test_display_range_spans_the_truths_quantiles_not_its_outliers():
    rng = np.random.default_rng(0)
    truth = np.concatenate([rng.exponential(1.0, 10_000), [500.0, 800.0]])  # two wild steps
    lo, hi = display_range(truth, nonnegative=True)
    q_lo, q_hi = np.percentile(truth, [0.5, 99.5])
    assert lo == pytest.approx(q_lo) and hi == pytest.approx(q_hi) and hi < 10
    # a length can't be negative even where the truth's lower quantile is (noise around 0)
    assert display_range(rng.normal(0.0, 1.0, 1000), nonnegative=True)[0] == 0.0
    assert display_range(rng.normal(0.0, 1.0, 1000))[0] < -2  # an angle can
    edges = display_edges(truth, lo, hi)
    assert DISPLAY_BINS[0] + 1 <= len(edges) <= DISPLAY_BINS[1] + 1
    assert edges[0] == lo and edges[-1] == hi


@pytest.mark.slow
def test_histogram_panels_share_the_truths_range_whatever_the_model_does(tmp_path):
    rng = np.random.default_rng(1)
    truth = _tracks(rng, (3, 2, 60), 0.5)
    model = _tracks(rng, (3, 4, 2, 40), 0.5)
    model[0, 0, 0, 10:, 0] += 300.0  # a model fly that jumps: huge speed and wall distance
    model[..., 3] -= 8.0  # and negative wing lengths
    fig = histogram_figure(model, truth, R, "model")
    panels = [ax for ax in fig.axes if ax.axison]
    assert len(panels) == len(FEATURES)
    values = feature_values(truth, R)
    for ax, name in zip(panels, FEATURES, strict=True):
        q_lo, q_hi = np.percentile(values[name], [0.5, 99.5])
        lo, hi = ax.get_xlim()
        assert q_lo - 1e-9 <= lo < hi <= q_hi + 1e-9, name
        assert ax.get_ylabel().startswith("density (per ")
        assert "(" in ax.get_xlabel() and ax.get_xlabel().endswith(")")
    wing = panels[FEATURES.index("wing_l_len")]
    assert wing.get_xlim()[0] >= 0
    assert [t.get_text() for t in panels[0].get_legend().get_texts()] == ["model", "held-out data"]
    plt.close(fig)
    assert draw_histograms(model, truth, R, tmp_path / "h.png").stat().st_size > 1000


def test_continuation_figure_overlays_every_sample_with_a_legend():
    rng = np.random.default_rng(2)
    A, M, F, S, T = 2, 7, 2, 5, 20
    state = _tracks(rng, (A, M, F, S + T + 1), 1.0)
    truth = _tracks(rng, (A, F, S + T + 1), 1.0)
    state[:, :, :, : S + 1] = truth[:, None, :, : S + 1]
    c = Continuation(state, np.zeros((A, M, F, S + T, 9)), np.zeros((A, M, F, S + T), bool),
                     truth, S, {"policy": "vrnn", "arena_radius": R})  # fmt: skip
    fig = continuation_figure(c)
    panels = [ax for ax in fig.axes if ax.get_title().startswith("seed sequence")]
    assert len(panels) == A
    for ax in panels:
        thin = [line for line in ax.get_lines() if line.get_linewidth() < 1.0]
        assert len(thin) == F * M  # every sample of every fly
        assert all(0 < line.get_alpha() < 1 for line in thin)
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert "fly 1: vrnn, 7 samples" in labels and any(
        lab.startswith("fly 2: data") for lab in labels
    )
    plt.close(fig)
    few = continuation_figure(c, columns=1, samples=3)
    (ax,) = [a for a in few.axes if a.get_title().startswith("seed sequence")]
    assert len([line for line in ax.get_lines() if line.get_linewidth() < 1.0]) == F * 3
    plt.close(few)
