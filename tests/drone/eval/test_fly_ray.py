"""Flights as Ray tasks (the session's local Ray of two CPUs): the same flights as the local
pool, their files back in the output folder, a stopped run resumed; bad addresses refused."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest

from flymimic.cli import main
from flymimic.common.executors import read_files
from flymimic.drone.eval.cells import Hover, policy_factory
from flymimic.drone.eval.protocol import (
    ProtocolConfig,
    Shipped,
    balanced_flights,
    flight_file,
    run_flights,
)
from flymimic.drone.eval.shipping import policy_files, shipped_policy
from flymimic.drone.world.drone_world import WorldConfig
from tests.cli_errors import assert_one_line_error

PREMOVE = Path(__file__).parents[2] / "fixtures" / "runs" / "drone_premove"  # untrained
SHORT = ProtocolConfig(reach_timeout_s=1.0, hold_s=0.5)  # a flight is decided in ~1 s
TINY = WorldConfig(renderer="tiny")


def _fly(out, factory, flights, executor, workers=2, video_dir=None):
    key = {"candidate": str(PREMOVE), "scene": "urban_lawn", "renderer": "tiny"}
    return run_flights(
        "urban_lawn",
        factory,
        flights,
        SHORT,
        TINY,
        workers=workers,
        out_dir=out,
        key=key,
        executor=executor,
        video_dir=video_dir,
    )


def test_ray_tasks_fly_the_same_flights_as_the_local_pool(tmp_path, ray_cluster):
    flights = balanced_flights(3, seed=11)
    policy = shipped_policy([PREMOVE])
    here = _fly(tmp_path / "local", policy, flights, "local", workers=1)  # as the pool's
    there = _fly(tmp_path / "ray", policy, flights, "ray")
    assert [asdict(r) for r in there] == [asdict(r) for r in here]  # paths, commands, outcomes
    assert read_files(tmp_path / "ray") == read_files(tmp_path / "local")  # the kept files
    assert len(here[0].commands) > 1 and any(c != [0.0] * 4 for c in here[0].commands)


def _refuses_seed_12(copies, device):
    """A policy maker whose policy cannot fly seed 12 (a flight that fails part-way)."""
    factory = policy_factory(copies[0], device)

    def make(seed):
        if seed == 12:
            raise RuntimeError("stopped at seed 12")
        return factory(seed)

    return make


def test_a_stopped_ray_run_keeps_its_finished_flights_and_the_rerun_flies_only_the_rest(
    tmp_path, ray_cluster
):
    flights = balanced_flights(3, seed=10)  # seeds 10, 11, 12
    stopping = Shipped(_refuses_seed_12, (policy_files(PREMOVE),), ("cpu",))
    with pytest.raises(RuntimeError, match="stopped at seed 12"):
        _fly(tmp_path, stopping, flights, "ray")
    kept = sorted(p.name for p in (tmp_path / "flights").glob("*.json"))
    assert "flight_00012_10m.json" not in kept and kept  # the flights that ended are kept
    # a kept flight read back, not flown again: a mark put in it survives the rerun
    mark = flight_file(tmp_path, flights[int(kept[0][7:12]) - 10])
    marked = {**json.loads(mark.read_text()), "closest_distance": -1.0}
    mark.write_text(json.dumps(marked))
    results = _fly(tmp_path, shipped_policy([PREMOVE]), flights, "ray")
    assert [r.seed for r in results] == [10, 11, 12]
    assert [r.closest_distance for r in results].count(-1.0) == 1
    assert flight_file(tmp_path, flights[2]).is_file()


@pytest.mark.slow  # writes a video (imageio): CI runs it after the default suite
def test_a_ray_task_s_video_lands_in_the_video_folder(tmp_path, ray_cluster):
    videos = tmp_path / "videos"
    run_flights(
        "urban_lawn",
        Hover(),
        balanced_flights(1),
        SHORT,
        TINY,
        executor="ray",
        video_dir=videos,
    )
    assert [p.stem for p in videos.iterdir()] == ["flight_00000_10m"]


def _fly_cli(out: Path, *flags: str) -> list[str]:
    return [
        "drone",
        "fly",
        "--policy",
        str(PREMOVE),
        "--env",
        "urban_lawn",
        "--renderer",
        "tiny",
        "--flights",
        "2",
        "--out",
        str(out),
        *flags,
    ]


@pytest.mark.slow  # two full-length flights each way, ~20 s: CI runs it after the default suite
def test_drone_fly_on_ray_writes_the_local_pool_s_results_into_out(tmp_path, ray_cluster):
    assert main(_fly_cli(tmp_path / "local", "--workers", "2")) == 0
    assert main(_fly_cli(tmp_path / "ray", "--executor", "ray")) == 0
    local, ray = (json.loads((tmp_path / k / "summary.json").read_text()) for k in ("local", "ray"))
    assert ray["per_flight"] == local["per_flight"] and ray["flights"] == 2
    flights = sorted(p.name for p in (tmp_path / "ray" / "flights").iterdir())
    assert flights == ["flight_00000_10m.json", "flight_00001_10m.json"]
    assert all(
        (tmp_path / "ray" / "flights" / f).read_bytes()
        == (tmp_path / "local" / "flights" / f).read_bytes()
        for f in flights
    )


@pytest.mark.parametrize(
    "flags, match",
    [
        (
            ["--executor", "ray", "--ray-address", "127.0.0.1:1"],
            "cannot reach Ray at '127.0.0.1:1'",
        ),
        (["--executor", "ray", "--ray-address", "nowhere"], "expected auto, ray://HOST:PORT"),
        (["--ray-address", "auto"], "--ray-address needs --executor ray"),
    ],
)
def test_a_bad_executor_or_ray_address_is_one_line(tmp_path, capsys, flags, match):
    assert main(_fly_cli(tmp_path, *flags)) == 2
    assert_one_line_error(capsys, "flymimic drone fly", match)
    assert not tmp_path.exists() or not any(tmp_path.iterdir())  # refused before flying


def test_select_and_benchmark_take_the_executor_flags(tmp_path, capsys):
    for command in (["select", "--policy", str(PREMOVE), "--env", "urban_lawn"], ["benchmark"]):
        argv = ["drone", *command, "--out", str(tmp_path), "--ray-address", "127.0.0.1:1"]
        assert main(argv) == 2
        assert_one_line_error(capsys, f"flymimic drone {command[0]}", "needs --executor ray")
