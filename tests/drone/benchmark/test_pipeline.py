"""flymimic drone benchmark: the tiny profile end to end (every stage, every table)."""

import argparse
import json
from dataclasses import replace

import pytest
import yaml

from flymimic.common.cli import UsageError
from flymimic.common.flags import read_command
from flymimic.common.stats import wilson_interval
from flymimic.drone.benchmark import pipeline as benchmark
from flymimic.drone.benchmark import stages
from flymimic.drone.cli import register, run_benchmark
from flymimic.drone.eval.cells import policy_factory


def _args(argv):
    parser = argparse.ArgumentParser(prog="flymimic")
    register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def _run(argv):
    args = _args(argv)
    return args.run(args)


@pytest.mark.slow  # about a minute: CI runs it after the default suite
def test_tiny_benchmark_writes_every_table_and_resumes(tmp_path):
    out = tmp_path / "bench"
    flown = []
    options = dict(
        factory=lambda policy: flown.append(policy) or policy_factory(policy),
        time_per_target=8.0,  # short demonstrations (with an approach after the search)
    )
    argv = ["drone", "benchmark", "--profile", "tiny", "--out", str(out), "--dagger-lr", "1e-3"]
    assert run_benchmark(*read_command(_args(argv)), **options) == 0
    m = json.loads((out / "metrics.json").read_text())
    p = benchmark.PROFILES["tiny"]
    envs = list(p.envs)
    baselines = {"expert", "threshold"}  # beside the learned rows of Tables 5.1 and 5.2
    assert set(m["closed_loop"]) == baselines | {"cfc", "gru_head"}
    assert set(m["range"]) == baselines | {"cfc", "gru_head"}
    assert set(m["no_synthetic"]) == {"cfc", "gru_head"}
    assert "threshold" in flown
    for table in (m["closed_loop"], m["no_synthetic"]):
        for row in table.values():
            assert list(row) == envs
            for cell in row.values():
                assert cell["flights"] == p.flights and 0 <= cell["success_rate"] <= 1
                assert cell["ci95"][0] <= cell["success_rate"] <= cell["ci95"][1]
                assert sum(cell["outcomes"].values()) == p.flights
                assert (
                    cell["outcomes"]["success"] <= cell["reached_radius"] <= p.flights
                )  # success needs the radius
    assert list(m["range"]["cfc"]) == ["10", "20"] and m["range"]["expert"]["10"]["flights"] == 1
    # DAgger: the tables fly its kept policy; round 0 (the cloned policy) and round 1 each flew once
    for kind, folder in (("closed_loop", "dagger"), ("no_synthetic", "dagger_no_synthetic")):
        d = m["dagger"][kind]["cfc"]
        assert len(d["successes"]) == p.dagger_rounds + 1 and d["flights"] == p.dagger_flights
        summary = json.loads((out / folder / "cfc" / "summary.json").read_text())
        assert summary["policy"] == str(
            out / ("policies" if kind == "closed_loop" else "policies_no_synthetic") / "cfc"
        )
        assert (out / folder / "cfc" / "checkpoints" / "best").is_dir()
        assert out / folder / "cfc" in flown and out / "policies" / "cfc" not in flown
    assert json.loads((out / "data" / "collected.json").read_text())["labels"] == "command"
    assert "DAgger rounds (ours)" in report_text(
        out
    ) and "fine-tuning steps at lr 0.001" in report_text(out)
    assert (
        json.loads((out / "dagger" / "cfc" / "summary.json").read_text())["overrides"][-1]
        == "train.lr=0.001"
    )
    assert m["training"]["closed_loop"]["cfc"]["closed_loop"] is True
    assert m["training"]["no_synthetic"]["cfc"]["closed_loop"] is False
    no_syn = json.loads((out / "policies_no_synthetic" / "cfc" / "summary.json").read_text())
    assert no_syn["synthetic"] is None and no_syn["synthetic_target"] is None
    assert set(m["stress"]["cfc"]) == {"noise", "brightness", "contrast", "saturation"}
    assert set(m["saliency_in_target"]["cfc"]) == set(envs)
    assert (out / m["figures"]["stress"]).is_file() and (out / m["figures"]["saliency"]).is_file()
    assert set(m["openloop"]) == {"cfc", "gru_head"}
    assert 0 <= m["openloop"]["cfc"]["yaw_lag_steps"] <= 15 and set(m["openloop"]["cfc"]["vx"]) == {
        "corr",
        "r2",
    }
    report = (out / "report.md").read_text()
    assert "Open-loop agreement" in report and "Against the colour-threshold baseline" in report
    assert (
        "Table 5.1" in report
        and "Table 5.2" in report
        and "Without closed-loop augmentation" in report
    )
    assert all(c["reached_radius"] == p.flights for c in m["closed_loop"]["expert"].values())
    # a second run finds every stage's output and only rewrites the report
    mtime = (out / "policies" / "cfc" / "summary.json").stat().st_mtime_ns
    assert run_benchmark(*read_command(_args(argv)), **options) == 0
    assert (out / "policies" / "cfc" / "summary.json").stat().st_mtime_ns == mtime
    again = json.loads((out / "metrics.json").read_text())
    assert (
        again["closed_loop"] == m["closed_loop"]
        and again["stress"] == m["stress"]
        and again["openloop"] == m["openloop"]
    )
    assert again["config"]["invocations"] == 2


def report_text(out):
    return (out / "report.md").read_text()


def test_unknown_architecture_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown architectures"):
        benchmark.benchmark("tiny", tmp_path, archs=["transformer"])


@pytest.mark.slow  # ~15 s: CI runs it after the default suite
def test_architectures_train_and_dagger_in_parallel_workers(tmp_path):
    # two architectures at once in spawned processes, one torch thread each, each followed by
    # its DAgger round; the parent only reads what the workers wrote. Collected, and DAgger-ed,
    # in the jittered training woods (train_env), not the default scene, and DAgger fine-tunes
    # at its own learning rate (dagger_lr), not the training's
    p = replace(
        benchmark.PROFILES["tiny"],
        archs=("cfc", "lstm"),
        train_workers=2,
        shared_head=None,
        train_env="training_woods_jittered",
        dagger_lr=5e-4,
    )
    data = stages.collect_data(
        tmp_path / "data", p.collect_flights, 0, p.labels, p.train_env, time_per_target=8.0
    )
    assert [d.name for d in data.iterdir() if d.is_dir()] == ["training_woods_jittered"]
    spec = stages.training_spec(p, data, 0, True, None, None)
    figures = stages.train_policies(
        p, spec, tmp_path / "policies", p.archs, dagger_out=tmp_path / "dagger"
    )
    assert set(figures) == {"cfc", "lstm"}
    for arch in p.archs:
        trained = json.loads((tmp_path / "policies" / arch / "summary.json").read_text())
        assert trained["model"] == arch and "train.threads=1" in trained["overrides"]
        assert figures[arch]["dagger"]["successes"] == [
            r["outcomes"].get("success", 0)
            for r in json.loads((tmp_path / "dagger" / arch / "summary.json").read_text())["rounds"]
        ]
        assert (tmp_path / "dagger" / arch / "checkpoints" / "best").is_dir()
        summary = json.loads((tmp_path / "dagger" / arch / "summary.json").read_text())
        assert (
            summary["env"] == "training_woods_jittered"
            and summary["overrides"][-1] == "train.lr=0.0005"
        )
        assert (
            yaml.safe_load((tmp_path / "dagger" / arch / "round0" / "config.yaml").read_text())[
                "train"
            ]["lr"]
            == 5e-4
        )
        assert (
            yaml.safe_load((tmp_path / "policies" / arch / "finetune" / "config.yaml").read_text())[
                "train"
            ]["lr"]
            != 5e-4
        )
    with pytest.raises(
        ValueError, match="command-labelled"
    ):  # a collection is not reused with other labels
        stages.collect_data(tmp_path / "data", p.collect_flights, 0, "imu", p.train_env)
    with pytest.raises(
        ValueError, match="from training_woods_jittered, .* from training_woods;"
    ):  # nor scene
        stages.collect_data(tmp_path / "data", p.collect_flights, 0, p.labels)


@pytest.mark.parametrize(
    "flag, value, message",
    [
        ("--train-env", "nowhere", "unknown environment 'nowhere'"),
        ("--train-env", "missing.yaml", "missing.yaml"),
        ("--dagger-rounds", "-1", "--dagger-rounds: expected a finite number >= 0, got -1"),
        ("--dagger-lr", "0", "--dagger-lr: expected a finite number > 0, got 0.0"),
        ("--flights", "0", "--flights: expected a finite number >= 1, got 0"),
        ("--envs", "nowhere", "unknown environment 'nowhere'"),
    ],
)
def test_benchmark_refuses_a_bad_training_scene_round_count_or_lr_before_collecting(
    tmp_path, flag, value, message
):
    with pytest.raises(UsageError, match=message):
        _run(["drone", "benchmark", "--profile", "tiny", "--out", str(tmp_path / "b"), flag, value])
    assert not (tmp_path / "b").exists()


def test_a_cell_is_reused_only_for_the_same_starts(tmp_path):
    """A benchmark resumed with another --flights or --seed flies its cells again (and leaves no
    flight files of the old starts), while an unchanged cell is read back, not flown."""
    from flymimic.drone.eval.protocol import FlightResult, balanced_flights

    flown = []

    def fake_run_flights(env, factory, flights, **kwargs):
        flown.append([f.seed for f in flights])
        return [
            FlightResult(
                f.seed, f.slot, f.distance, "success" if f.seed % 2 else "timeout", 1.0, 0.5, None
            )
            for f in flights
        ]

    cell = tmp_path / "cell"

    def fly_cell(policy, env, flights, out, workers):
        return stages.table_cell(policy, env, flights, out, workers, fly=fake_run_flights)

    assert fly_cell(None, "urban_patio", balanced_flights(4, 0), cell, 1)["flights"] == 4
    assert fly_cell(None, "urban_patio", balanced_flights(4, 0), cell, 1)["success_rate"] == 0.5
    assert flown == [[0, 1, 2, 3]]  # the second call read the cell back
    wider = fly_cell(None, "urban_patio", balanced_flights(6, 0), cell, 1)
    assert wider["flights"] == 6 and wider["ci95"] == list(wilson_interval(3, 6))
    moved = fly_cell(None, "urban_patio", balanced_flights(2, 10), cell, 1)
    assert moved["outcomes"]["success"] == 1 and flown[1:] == [[0, 1, 2, 3, 4, 5], [10, 11]]
    assert sorted(f.name for f in (cell / "flights").iterdir()) == [
        "flight_00010_10m.json",
        "flight_00011_10m.json",
    ]


def test_benchmark_flags_reach_the_profile(tmp_path):
    seen = {}

    def fake_benchmark(p, out, data=None, seed=0, archs=None, executor="local", ray_address=None):
        seen.update(profile=p, seed=seed, executor=executor)
        return {"config": {"profile": {"envs": list(p.envs)}}, "closed_loop": {}}

    argv = ["drone", "benchmark", "--profile", "quick", "--out", str(tmp_path)]
    argv += ["--flights", "100", "--seed", "7"]
    assert run_benchmark(*read_command(_args(argv)), benchmark=fake_benchmark) == 0
    assert (
        seen["profile"] == replace(benchmark.PROFILES["quick"], flights=100) and seen["seed"] == 7
    )
    assert seen["executor"] == "local"  # the local pool stays the default
    assert (
        seen["profile"].range_flights == benchmark.PROFILES["quick"].range_flights
    )  # Table 5.2 keeps its own n
