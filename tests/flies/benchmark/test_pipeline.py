"""``flymimic flies benchmark``: the tiny profile end to end, its metrics, report and figures."""

import argparse
import contextlib
import io
import json
from importlib.util import find_spec

import numpy as np
import pytest

from flymimic.common.cli import UsageError
from flymimic.common.flags import read_command
from flymimic.flies.benchmark.profiles import MODELS, PROFILES, model_spec
from flymimic.flies.eval.histograms import FEATURES


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    from flymimic.flies.cli import register

    out = tmp_path_factory.mktemp("bench") / "tiny"
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(
        ["flies", "benchmark", "--profile", "tiny", "--workers", "2", "--out", str(out)]
    )
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert args.run(args) == 0
    (out.parent / "stdout.txt").write_text(printed.getvalue())
    return out


@pytest.mark.slow  # the tiny benchmark: CI runs it after the default suite
def test_each_model_s_end_is_a_stage_line_counting_down_the_rest(bench):
    lines = (bench.parent / "stdout.txt").read_text().splitlines()
    ends = [line for line in lines if " done: " in line]
    assert len(ends) == len(MODELS)
    assert {line.split("] ")[1].split(" done")[0] for line in ends} == set(MODELS)
    assert [line.split("done: ")[1].split(" of")[0] for line in ends] == [
        str(k) for k in range(1, len(MODELS) + 1)
    ]
    assert "s left" in ends[0] and ends[-1].endswith(f"{len(MODELS)} of {len(MODELS)} models")


@pytest.mark.slow  # the tiny benchmark, ~15 s: CI runs it after the default suite
def test_tiny_benchmark_scores_every_model_on_every_feature_and_reached_horizon(bench):
    m = json.loads((bench / "metrics.json").read_text())
    # the reference fly scores its own data at exactly the floor
    assert m["reference"]["nll_per_step"] == m["floor_nll_per_step"]
    assert m["reference"]["gap_nats_per_step"] == 0.0
    assert set(m["models"]) == set(MODELS)
    assert np.isfinite(m["floor_nll_per_step"]) and "profile" in m["config"]
    horizons = {str(h) for h in (1, 10)}  # tiny: 12 sampled steps reach horizons 1 and 10
    for name, row in m["models"].items():
        assert set(row["hist_l1"]) == set(FEATURES), name
        assert all(0 <= v <= 2 for v in row["hist_l1"].values())
        assert np.isfinite(row["nll_per_step"]) and row["nll_stderr"] > 0
        assert set(row["coverage"]) == horizons
        assert all(set(c) == {"0.5", "0.8", "0.95"} for c in row["coverage"].values())
        assert all(0 <= v <= 1 for c in row["coverage"].values() for v in c.values() if v == v)
        assert row["train_seconds"] > 0
        assert not row["above_floor"], (name, row["gap_nats_per_step"], row["gap_stderr"])
        assert row["selected_by"] == "val" and row["best_epoch"] >= 1, name
    assert m["models"]["vrnn_mixed"]["objective"]["name"] == "rws_smc"
    assert m["models"]["srnn"]["likelihood"] == "exact" and "convergence" not in m["models"]["srnn"]
    paper = {"major", "minor", "wing_l_ang", "wing_r_ang", "wing_l_len", "wing_r_len"}
    for name, row in {**m["models"], "reference": m["reference"]}.items():
        assert row["table1"] == "ours" and set(row["hist_l1_paper"]) == paper, name
        assert set(row["collapsed_forecasts"]) == horizons, name
        assert all(0 <= c["collapsed"] <= c["cases"] for c in row["collapsed_forecasts"].values())
    for name in ("vrnn_mixed", "vrnn_discrete", "vrnn_gaussian"):
        check = m["models"][name]["convergence"]  # tiny: K = 4, checked at 16 on all 4 windows
        assert (check["particles"], check["particles_check"], check["windows"]) == (4, 16, 4)
        assert check["looseness"] == pytest.approx(check["nll_at_k"] - check["nll_at_check"])
    assert all(set(row["best_of_k_displacement"]) == horizons for row in m["models"].values())
    for name, row in m["models"].items():
        assert set(row["crps"]) == horizons, name
        assert all(set(v) == {"x", "y"} and min(v.values()) >= 0 for v in row["crps"].values())


@pytest.mark.slow  # the tiny benchmark: CI runs it after the default suite
def test_tiny_benchmark_writes_the_report_and_its_figures(bench):
    report = (bench / "report.md").read_text()
    assert "## Table 1" in report and "vrnn_mixed" in report and "floor" in report
    assert "| model | h | coverage 50/80/95 | collapsed | log score |" in report
    assert "## Table 1, the paper's protocol" in report and "| K → 4K |" in report
    assert "| pair | gap | margin | verdict |" in report
    for name in (*MODELS, "reference"):
        for kind in ("continuation", "histograms", "kde"):
            png = bench / "figures" / f"{name}_{kind}.png"
            assert png.stat().st_size > 1000 and f"figures/{name}_{kind}.png" in report
    assert (bench / "figures" / "reliability.png").stat().st_size > 1000


@pytest.mark.slow  # the tiny benchmark twice: CI runs it after the default suite
def test_models_trained_in_parallel_score_as_one_at_a_time(bench, tmp_path):
    from flymimic.flies.benchmark.pipeline import benchmark

    parallel = json.loads((bench / "metrics.json").read_text())
    assert parallel["config"]["workers"] == 2
    serial = benchmark(
        "tiny", tmp_path / "serial", seed=0, models=("srnn", "vrnn_discrete"), workers=1
    )
    for name in ("srnn", "vrnn_discrete"):
        a, b = parallel["models"][name], serial["models"][name]
        assert a["nll_per_step"] == b["nll_per_step"] and a["hist_l1"] == b["hist_l1"], name


TIMINGS = ("train_seconds", "train_sequences_per_second")


@pytest.mark.slow  # the tiny benchmark on Ray too: CI runs it after the default suite
def test_the_models_trained_as_ray_tasks_score_as_local_ones(bench, tmp_path, ray_cluster):
    """Each model's run folder and figures come back from its Ray task to the same files, and
    every metric but the timings is the same as on the local executor."""
    from flymimic.flies.benchmark.pipeline import benchmark

    local = json.loads((bench / "metrics.json").read_text())
    models = ("srnn", "vrnn_discrete")
    benchmark("tiny", tmp_path / "ray", seed=0, models=models, workers=2, executor="ray")
    on_ray = json.loads((tmp_path / "ray" / "metrics.json").read_text())
    assert on_ray["config"]["executor"] == "ray"
    for name in models:
        a = {k: v for k, v in local["models"][name].items() if k not in TIMINGS}
        b = {k: v for k, v in on_ray["models"][name].items() if k not in TIMINGS}
        assert a == b, name
        for figure in ("continuation", "histograms", "kde"):
            png = f"figures/{name}_{figure}.png"
            assert (tmp_path / "ray" / png).read_bytes() == (bench / png).read_bytes()
        ray_run, local_run = tmp_path / "ray" / "runs" / name, bench / "runs" / name
        weights = "checkpoints/best/model.safetensors"
        assert (ray_run / weights).read_bytes() == (local_run / weights).read_bytes()
        # the run names the driver's dataset, not the worker's copy of it
        assert str(tmp_path / "ray" / "flies.h5") in (ray_run / "config.yaml").read_text()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--executor", "ray", "--ray-address", "http://x"], "--ray-address: expected auto"),
        (["--ray-address", "auto"], "--ray-address needs --executor ray"),
        pytest.param(
            ["--executor", "ray", "--ray-address", "127.0.0.1:1"],
            "cannot reach Ray at",
            marks=pytest.mark.skipif(find_spec("ray") is None, reason="needs flymimic[cluster]"),
        ),
    ],
)
def test_a_bad_executor_flag_is_one_line_before_anything_is_written(tmp_path, flags, message):
    from flymimic.flies.cli import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["flies", "benchmark", "--out", str(tmp_path / "b"), *flags])
    with pytest.raises(UsageError, match=message):
        args.run(args)
    assert not (tmp_path / "b").exists()


@pytest.mark.slow  # the tiny benchmark: CI runs it after the default suite
def test_benchmark_refuses_an_existing_out_folder(bench):
    from flymimic.flies.cli import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["flies", "benchmark", "--profile", "tiny", "--out", str(bench)])
    with pytest.raises(UsageError, match="exists"):
        args.run(args)


def test_paper_profile_uses_the_papers_latent_sizes():
    p = PROFILES["paper"]
    sizes = {n: model_spec(n, p)[1] for n in MODELS if n.startswith("vrnn_")}
    assert (sizes["vrnn_gaussian"]["gaussian_size"], sizes["vrnn_discrete"]["discrete_size"]) == (
        120,
        60,
    )
    assert (sizes["vrnn_mixed"]["gaussian_size"], sizes["vrnn_mixed"]["discrete_size"]) == (60, 30)
    assert p.window == 200 and p.samples == 100
    assert model_spec("srnn", p)[2]["name"] == "exact_nll"


def test_demo_profile_reaches_every_horizon_within_its_dishes():
    from flymimic.flies.eval.calibration import HORIZONS

    p = PROFILES["demo"]
    assert p.steps > max(HORIZONS) and p.seed_steps + p.steps < p.sim_steps
    assert 2 * p.window < p.sim_steps  # two training windows per fly and dish


def test_long_is_quick_s_data_and_evaluation_with_no_model_trained_less():
    from dataclasses import asdict

    quick, long = asdict(PROFILES["quick"]), asdict(PROFILES["long"])
    steps_quick, steps_long = quick.pop("train_steps"), long.pop("train_steps")
    assert {k: v for k, v in long.items() if k != "name"} == {
        k: v for k, v in quick.items() if k != "name"
    }
    assert steps_long.keys() == steps_quick.keys()
    assert all(steps_long[m] >= steps_quick[m] for m in steps_quick)
    assert steps_long["vrnn"] > steps_quick["vrnn"]  # the VRNN-PIs are what long trains on


@pytest.mark.slow  # the tiny benchmark: CI runs it after the default suite
def test_headline_has_a_row_per_model_and_the_floor(bench):
    from flymimic.flies.benchmark.report import headline

    text = headline(json.loads((bench / "metrics.json").read_text()))
    assert all(name in text for name in (*MODELS, "reference", "floor"))
    assert "CRPS@10" in text  # tiny reaches horizon 10


def test_the_cli_offers_every_profile():
    from flymimic.flies.cli import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    for name in PROFILES:
        args = parser.parse_args(["flies", "benchmark", "--profile", name, "--out", "x"])
        assert read_command(args)[0].profile == name
    with pytest.raises(SystemExit):
        parser.parse_args(["flies", "benchmark", "--profile", "huge", "--out", "x"])


def test_the_papers_proposal_and_trainer_are_flags_of_the_benchmark(tmp_path):
    from flymimic.flies.benchmark.profiles import PROFILES, model_spec
    from flymimic.flies.cli import BenchmarkOptions

    ours = BenchmarkOptions(out=tmp_path, profile="tiny").recipe()
    assert ours == PROFILES["tiny"]  # the defaults: the profile as it is
    paper = BenchmarkOptions(
        out=tmp_path, profile="tiny", vrnn_objective="rws", proposal="paper"
    ).recipe()
    _, hparams, objective = model_spec("vrnn_mixed", paper)
    assert hparams["proposal"] == "paper" and objective["name"] == "rws"
    assert model_spec("srnn", paper) == model_spec("srnn", PROFILES["tiny"])  # VRNNs only
