"""Figure 5-1's layout: a panel per perturbation, every policy in it, asserted on matplotlib."""

import matplotlib.pyplot as plt
import numpy as np

from flymimic.drone.eval.stress import KINDS, stress_figure, stress_plot


def _result(names, severities):
    rng = np.random.default_rng(0)
    result = {"config": {"severities": severities, "fraction": 0.4, "runs": ["a", "b"]}}
    for name in names:
        result[name] = {}
        for kind, sevs in severities.items():
            result[name][kind] = {}
            for s in sevs:
                mean = float(rng.uniform(0.01, 0.1))
                result[name][kind][f"{s:g}"] = {
                    "mean": mean, "std": 2 * mean, "q25": 0.5 * mean, "q75": 1.5 * mean,
                    "runs": 2, "samples": 2,
                }  # fmt: skip
    return result


def test_one_panel_per_perturbation_with_every_policy_at_every_severity(tmp_path):
    names = ["ncp", "cfc", "sparse_cfc", "ltc", "gruode", "ctrnn", "lstm", "tcn"]
    severities = {"noise": [15.0, 60.0], "brightness": [0.1, 0.2, 0.4], "saturation": [0.5]}
    result = _result(names, severities)
    fig = stress_plot(result)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    kinds = [k for k in KINDS if k in severities]
    assert [ax.get_title()[3:] for ax in panels] == kinds
    for ax, kind in zip(panels, kinds, strict=True):
        sevs = severities[kind]
        assert [t.get_text() for t in ax.get_xticklabels()] == [f"{s:g}" for s in sevs]
        means = {
            line.get_label(): line.get_ydata()
            for line in ax.get_lines()
            if line.get_label() in names
        }
        assert list(means) == names
        for name in names:  # the marker is the mean; no bar reaches below 0
            expected = [result[name][kind][f"{s:g}"]["mean"] for s in sevs]
            np.testing.assert_allclose(means[name], expected)
        assert ax.get_ylim()[0] == 0
        xs = np.concatenate(
            [line.get_xdata() for line in ax.get_lines() if line.get_label() in names]
        )
        assert len(np.unique(np.round(xs, 9))) == len(names) * len(sevs)  # side by side
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == names
    plt.close(fig)
    assert stress_figure(result, tmp_path / "s.png").stat().st_size > 5000


def test_the_title_counts_shared_sequences_once_and_own_ones_per_policy():
    from flymimic.drone.eval.stress import run_count

    shared = ["woods/40000 (a)", "patio/40000 (b)"]
    assert run_count({"runs": shared}) == "2"
    assert run_count({"runs": {"a": shared, "b": list(shared)}}) == "2 shared"
    assert run_count({"runs": {"a": shared, "b": shared[:1]}}) == "1-2 own each"
