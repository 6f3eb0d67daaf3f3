"""DAgger: the policy flies, the expert labels; the labels-kind check; one round end to end."""

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from flymimic.cli import main
from flymimic.drone.data.recording import load_run, write_run
from flymimic.drone.eval.protocol import ProtocolConfig
from flymimic.drone.learn import training
from flymimic.drone.learn.dagger import dagger, label_flights
from flymimic.drone.learn.task import drone_task
from flymimic.drone.policies.base import HoverPolicy
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from tests.cli_errors import assert_one_line_error

SHORT = ProtocolConfig(reach_timeout_s=2.0, hold_s=1.0)  # flights of at most 4 s
TINY = training.PROFILES["tiny"]


def test_the_policy_flies_and_the_expert_labels(tmp_path):
    # a hovering policy stays near its start 10 m out, where the expert would fly at the chair:
    # the frames are the policy's states, the labels the expert's approach commands there
    world = DroneWorld("training_woods", WorldConfig(renderer="tiny"))
    try:
        (result,) = label_flights(
            world,
            HoverPolicy(),
            tmp_path,
            flights=1,
            seed=5,
            target="red_camping_chair",
            protocol=SHORT,
        )
    finally:
        world.close()
    run = load_run(tmp_path / "training_woods" / "flight_5")
    assert (
        run.meta["onpolicy"]
        and run.meta["labels"] == "command"
        and run.meta["outcome"] == result.outcome == "timeout"
    )
    assert len(run.frames) == len(run.actions) == len(result.path)
    path = np.array(result.path)[:, 1:3]
    assert np.linalg.norm(path[-1] - path[0]) < 1.0 and result.closest_distance > 8.0
    assert run.actions[:, 0].mean() > 1.0  # the expert cruises towards the chair
    np.testing.assert_allclose(np.diff(run.times), 0.1, atol=1e-6)


def test_onpolicy_runs_are_their_own_train_only_source(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (12, 144, 256, 3), dtype=np.uint8)
    write_run(
        tmp_path / "data" / "run_0_red_camping_chair",
        frames,
        rng.normal(size=(12, 4)),
        meta={"target": "red_camping_chair"},
    )
    write_run(
        tmp_path / "data" / "flight_1",
        frames,
        rng.normal(size=(12, 4)),
        meta={"target": "red_camping_chair", "onpolicy": True},
    )
    task = drone_task(
        str(tmp_path / "data"),
        onpolicy=str(tmp_path / "data"),
        target="red_camping_chair",
        height=64,
        width=96,
    )
    assert {k: [e.meta["id"].rsplit("/", 1)[1] for e in v] for k, v in task.sources.items()} == {
        "recorded": ["run_0_red_camping_chair"],
        "onpolicy": ["flight_1"],
    }
    assert training.phase_config(
        "lstm", TINY, "x", 0, {"data": "d", "onpolicy": "o"}, 1, 1, [], False
    ).data.train_only_sources == ["onpolicy"]


def test_imu_labelled_recordings_are_refused(tmp_path, capsys):
    rng = np.random.default_rng(0)
    write_run(
        tmp_path / "data" / "run_0_red_camping_chair",
        rng.integers(0, 255, (4, 144, 256, 3), dtype=np.uint8),
        rng.normal(size=(4, 4)),
        meta={"target": "red_camping_chair", "labels": "imu"},
    )
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "summary.json").write_text(
        json.dumps(
            {"target": "red_camping_chair", "profile": asdict(TINY), "model": "gru", "seed": 0}
        )
    )
    assert (
        main(
            [
                "drone",
                "dagger",
                "--policy",
                str(tmp_path / "policy"),
                "--data",
                str(tmp_path / "data"),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "flymimic drone dagger", "--labels command")
    assert (
        main(
            [
                "drone",
                "dagger",
                "--policy",
                str(tmp_path / "policy"),
                "--data",
                str(tmp_path / "data"),
                "--out",
                str(tmp_path / "out"),
                "--rounds",
                "0",
            ]
        )
        == 2
    )
    expected = "--rounds: expected a finite number >= 1, got 0"
    assert_one_line_error(capsys, "flymimic drone dagger", expected)


@pytest.mark.slow  # ~15 s: CI runs it after the default suite
def test_one_round_end_to_end(tmp_path):
    data, policy = tmp_path / "data", tmp_path / "policy"
    assert (
        main(
            [
                "drone",
                "collect",
                "--flights",
                "2",
                "--time-per-target",
                "3",
                "--labels",
                "command",
                "--out",
                str(data),
                "--renderer",
                "tiny",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "drone",
                "train",
                "--model",
                "gru",
                "--profile",
                "tiny",
                "--data",
                str(data),
                "--out",
                str(policy),
                "--no-pretrain",
                "train.progress=false",
                "train.steps=2",
                "data.window=8",
            ]
        )
        == 0
    )
    s = dagger(
        policy,
        data,
        tmp_path / "dagger",
        rounds=2,
        flights=1,
        steps=2,
        world_config=WorldConfig(renderer="tiny"),
        protocol=SHORT,
        progress=False,
    )
    # two rounds of training, then the last policy's own flights to judge it
    assert [(r["flights"], Path(r["flown_by"]).name) for r in s["rounds"]] == [
        (1, "policy"),
        (1, "round0"),
        (1, "round1"),
    ]
    assert "train" in s["rounds"][1] and "train" not in s["rounds"][2]
    assert sorted(
        p.name for p in (tmp_path / "dagger" / "onpolicy" / "training_woods").iterdir()
    ) == ["round0_20000", "round1_21000", "round2_22000"]
    # fine-tuning keeps the first policy's target statistics
    norm = [
        json.loads((f / "checkpoints" / "best" / "normalisation.json").read_text())
        for f in (policy, tmp_path / "dagger" / "round1")
    ]
    assert norm[0] == norm[1]
    # no flight can succeed (10 m to go before a 2 s deadline), so the tie goes to the latest policy
    assert s["selected_round"] == 2 and Path(s["selected"]).name == "round1"
    published = tmp_path / "dagger" / "checkpoints" / "best" / "model.safetensors"
    assert (
        published.read_bytes()
        == (
            tmp_path / "dagger" / "round1" / "checkpoints" / "best" / "model.safetensors"
        ).read_bytes()
    )
