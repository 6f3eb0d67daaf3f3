"""``flymimic flies benchmark``: the tiny profile end to end, metrics.json in the issue's shape."""

import argparse
import json

import numpy as np
import pytest

from flymimic.flies.benchmark import MODELS, PROFILES, model_spec
from flymimic.flies.calibration import best_of_k_displacement, kde_log_scores
from flymimic.flies.continuation import Continuation
from flymimic.flies.evaluate import FEATURES


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    from flymimic.flies.cli import register

    out = tmp_path_factory.mktemp("bench") / "tiny"
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["flies", "benchmark", "--profile", "tiny", "--out", str(out)])
    assert args.run(args) == 0
    return out


def test_tiny_benchmark_writes_metrics_in_the_issues_shape(bench):
    m = json.loads((bench / "metrics.json").read_text())
    assert set(m["models"]) == set(MODELS)
    assert np.isfinite(m["floor_nll_per_step"]) and "profile" in m["config"]
    horizons = {str(h) for h in (1, 10)}  # tiny: 12 sampled steps reach horizons 1 and 10
    for name, row in m["models"].items():
        assert set(row["hist_l1"]) == set(FEATURES), name
        assert all(0 <= v <= 2 for v in row["hist_l1"].values())
        assert np.isfinite(row["nll_per_step"]) and row["nll_stderr"] > 0
        assert set(row["coverage"]) == horizons
        assert all(set(c) == {"0.5", "0.8", "0.95"} for c in row["coverage"].values())
        assert row["train_seconds"] > 0
        assert not row["above_floor"], (name, row["gap_nats_per_step"], row["gap_stderr"])
    assert m["models"]["vrnn_mixed"]["objective"]["name"] == "rws_smc"
    assert m["models"]["srnn"]["likelihood"] == "exact"
    assert all(set(row["best_of_k_displacement"]) == horizons for row in m["models"].values())


def test_tiny_benchmark_writes_the_report_and_its_figures(bench):
    report = (bench / "report.md").read_text()
    assert "## Table 1" in report and "vrnn_mixed" in report and "floor" in report
    for name in (*MODELS, "reference"):
        for kind in ("continuation", "histograms", "kde"):
            png = bench / "figures" / f"{name}_{kind}.png"
            assert png.stat().st_size > 1000 and f"figures/{name}_{kind}.png" in report
    assert (bench / "figures" / "reliability.png").stat().st_size > 1000


def test_benchmark_refuses_an_existing_out_folder(bench, capsys):
    from flymimic.flies.cli import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["flies", "benchmark", "--profile", "tiny", "--out", str(bench)])
    assert args.run(args) == 2
    assert "exists" in capsys.readouterr().out


def test_paper_profile_uses_the_papers_latent_sizes():
    p = PROFILES["paper"]
    sizes = {n: model_spec(n, p)[1] for n in MODELS if n.startswith("vrnn_")}
    assert (sizes["vrnn_gaussian"]["gaussian_size"], sizes["vrnn_discrete"]["discrete_size"]) == (120, 60)
    assert (sizes["vrnn_mixed"]["gaussian_size"], sizes["vrnn_mixed"]["discrete_size"]) == (60, 30)
    assert p.window == 200 and p.samples == 100
    assert model_spec("srnn", p)[2]["name"] == "exact_nll"


def _continuation(samples, truth):
    # samples [N, M, 2] as one seed sequence of N flies; horizon 1 only
    n, m, _ = samples.shape
    state = np.zeros((1, m, n, 3, 9))
    state[0, :, :, 2, :2] = samples.transpose(1, 0, 2)
    t = np.zeros((1, n, 3, 9))
    t[0, :, 2, :2] = truth
    return Continuation(state, np.zeros((1, m, n, 2, 9)), np.zeros((1, m, n, 2), bool), t, 1)


def test_best_of_k_is_the_nearest_of_the_first_k_samples():
    samples = np.array([[[3.0, 4.0], [0.0, 1.0], [0.0, 0.5]]])
    c = _continuation(samples, np.zeros((1, 2)))
    assert best_of_k_displacement(c, 1, (1,)) == {"1": 5.0}
    assert best_of_k_displacement(c, 2, (1,)) == {"1": 1.0}
    assert best_of_k_displacement(c, 3, (1,)) == {"1": 0.5}


def test_kde_log_score_prefers_a_truth_at_the_centre_of_the_cloud():
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(2, 400, 2))
    scores = kde_log_scores(samples, np.array([[0.0, 0.0], [4.0, 4.0]]))
    # the standard normal's log density at 0 is −log 2π; the KDE widens it slightly
    assert scores[0] == pytest.approx(-np.log(2 * np.pi), abs=0.3)
    assert scores[1] < scores[0] - 10
    flat = np.zeros((1, 10, 2))
    assert np.isnan(kde_log_scores(flat, np.zeros((1, 2)))[0])


def test_energy_score_of_a_point_ensemble_is_its_distance_to_the_truth():
    pytest.importorskip("scoringrules")
    from flymimic.flies.calibration import energy_score

    samples = np.broadcast_to([3.0, 4.0], (2, 5, 2)).copy()
    c = _continuation(samples, np.zeros((2, 2)))
    assert energy_score(c, (1,))["1"] == pytest.approx(5.0)
    rng = np.random.default_rng(0)
    spread = _continuation(rng.normal(size=(2, 200, 2)), np.zeros((2, 2)))
    wide = _continuation(10 * rng.normal(size=(2, 200, 2)), np.zeros((2, 2)))
    assert energy_score(spread, (1,))["1"] < energy_score(wide, (1,))["1"]
