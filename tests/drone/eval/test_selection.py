import json
from typing import Any

import pytest

from flymimic.cli import main
from flymimic.drone.eval import cells
from flymimic.drone.eval.protocol import FlightResult
from flymimic.drone.eval.selection import rank_candidates, select_policies
from flymimic.drone.world.drone_world import WorldConfig
from tests.cli_errors import assert_one_line_error
from tests.drone.policies.test_ensemble import save_policies


def summary(name: str, outcomes: str) -> dict:
    """A summary whose flights succeed where ``outcomes`` has an 's'."""
    return {
        "candidate": name,
        "per_flight": [
            {"seed": i, "outcome": "success" if c == "s" else "crash"}
            for i, c in enumerate(outcomes)
        ],
    }


def test_ranking_is_by_successes_and_keeps_the_given_order_on_ties():
    rows = rank_candidates(
        [summary("a", "sxxx"), summary("b", "ssxs"), summary("c", "xsxx"), summary("d", "ssss")]
    )
    assert [r["policy"] for r in rows] == [
        "d",
        "b",
        "a",
        "c",
    ]  # a and c tie at 1 of 4: a was given first
    assert [r["successes"] for r in rows] == [4, 3, 1, 1] and rows[1]["success_rate"] == 0.75
    lo, hi = rows[0]["interval"]
    assert hi == pytest.approx(1.0) and lo == pytest.approx(
        0.510, abs=1e-3
    )  # Wilson at 4 of 4: [0.510, 1]


def fake_flights(wins_by_policy: dict[str, int], calls: list[str]):
    """run_flights stand-in: candidate P succeeds on its first wins_by_policy[P] flights."""

    def run(scene, factory, flights, **kwargs):
        calls.append(factory.path)
        wins = wins_by_policy[factory.path]
        return [
            FlightResult(
                seed=f.seed,
                slot=f.slot,
                distance=f.distance,
                outcome="success" if i < wins else "lost_target",
                time=1.0,
                closest_distance=1.0,
                variant=None,
            )
            for i, f in enumerate(flights)
        ]

    return run


def fake_checkpoints(wins: dict[str, int]) -> tuple[dict[str, str], Any]:
    """Candidates without files: their digests are a dict the test can change (a retraining),
    and the cell key that reads them there instead of from checkpoint folders."""
    digests = {name: "v1" for name in wins}

    def key(name: str, scene: str, renderer: str) -> dict[str, Any]:
        return {
            "candidate": name,
            "checkpoint_digest": digests[name],
            "scene": scene,
            "scene_digest": cells.scene_digest(scene),
            "renderer": renderer,
        }

    return digests, key


def test_select_keeps_the_top_k_and_writes_the_command(tmp_path):
    calls: list[str] = []
    wins = {"p0": 2, "p1": 5, "p 2": 5, "p3": 1}
    fly = fake_flights(wins, calls)
    _, key = fake_checkpoints(wins)
    out = tmp_path / "select"
    sel = select_policies(
        list(wins), "urban_lawn", out, flights=6, seed=40, top=2, fly=fly, key=key
    )
    assert sel["chosen"] == ["p1", "p 2"] and calls == list(wins)
    assert sel["command"] == "flymimic drone fly --policy p1 'p 2' --reduce median --env TEST_SCENE"
    on_disk = json.loads((out / "selection.json").read_text())
    assert on_disk["ranking"][0]["successes"] == 5 and on_disk["seed"] == 40
    flown = json.loads((out / "candidate_03" / "summary.json").read_text())
    assert [f["seed"] for f in flown["per_flight"]] == list(range(40, 46)) and flown[
        "candidate"
    ] == "p3"
    one = select_policies(
        list(wins), "urban_lawn", out, flights=6, seed=40, top=1, reduce="mean", fly=fly, key=key
    )
    assert (
        one["command"] == "flymimic drone fly --policy p1 --env TEST_SCENE"
    )  # one policy: no --reduce


def test_select_resumes_only_what_is_flown_and_unchanged(tmp_path):
    calls: list[str] = []
    wins = {"p0": 2, "p1": 5, "p2": 3}
    fly = fake_flights(wins, calls)
    digests, key = fake_checkpoints(wins)
    out = tmp_path / "select"
    first = select_policies(list(wins), "urban_lawn", out, flights=6, top=1, fly=fly, key=key)

    def again(**kwargs) -> list[str]:
        calls.clear()
        sel = select_policies(
            list(wins),
            kwargs.pop("scene", "urban_lawn"),
            out,
            flights=6,
            top=1,
            fly=fly,
            key=key,
            **kwargs,
        )
        assert sel["ranking"] == first["ranking"]
        return list(calls)

    assert again() == []  # everything was flown already
    (out / "candidate_01" / "summary.json").write_text(
        '{"candidate": "p1", "per_fl'
    )  # cut off mid-write
    assert again() == ["p1"]
    digests["p2"] = "v2"  # trained again in the same folder
    assert again() == ["p2"]
    assert again(seed=0) == []  # the default seed is the one flown
    assert again(world_cfg=WorldConfig(renderer="tiny")) == list(wins)  # another renderer
    scene = tmp_path / "lawn.yaml"
    scene.write_text("extends: urban_lawn\nname: lawn_copy\n")
    assert again(scene=str(scene)) == list(wins)
    assert again(scene=str(scene)) == []
    scene.write_text("extends: urban_lawn\nname: lawn_copy\nwind: {sigma: [0.1, 0.3]}\n")  # edited
    assert again(scene=str(scene)) == list(wins)
    calls.clear()
    select_policies(list(wins), str(scene), out, flights=6, seed=6, top=1, fly=fly, key=key)
    assert calls == list(wins)  # other starts
    kept = sorted(f.name for f in (out / "candidate_00" / "flights").iterdir())
    assert kept == [
        f"flight_{s:05d}_10m.json" for s in range(6, 12)
    ]  # none of the old starts' files


def test_bad_selections_are_refused(tmp_path):
    with pytest.raises(ValueError, match="given twice"):
        select_policies(["a", "a"], "urban_lawn", tmp_path)
    with pytest.raises(ValueError, match="top must be between 1 and the number of candidates"):
        select_policies(["a", "b"], "urban_lawn", tmp_path, top=3)
    with pytest.raises(ValueError, match="flights must be at least 1"):
        select_policies(["a", "b"], "urban_lawn", tmp_path, flights=0, top=1)
    with pytest.raises(ValueError, match="reduce must be one of"):
        select_policies(["a", "b"], "urban_lawn", tmp_path, top=1, reduce="vote")


@pytest.mark.slow  # flies every candidate, ~3 s: CI runs it after the default suite
def test_select_cli_flies_saved_policies_and_prints_the_ranking(tmp_path, capsys):
    paths = save_policies(tmp_path)
    out = tmp_path / "select"
    argv = [
        "drone",
        "select",
        "--policy",
        *paths,
        "--env",
        "urban_lawn",
        "--flights",
        "1",
        "--top",
        "1",
        "--renderer",
        "tiny",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    sel = json.loads((out / "selection.json").read_text())
    assert len(sel["chosen"]) == 1 and {r["policy"] for r in sel["ranking"]} == set(paths)
    assert "| 1 |" in capsys.readouterr().out
    assert (
        main(
            [
                "drone",
                "select",
                "--policy",
                paths[0],
                "expert",
                "--env",
                "urban_lawn",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert_one_line_error(
        capsys, "flymimic drone select", "candidates are trained policies, not 'expert'"
    )
    assert (
        main(
            [
                "drone",
                "select",
                "--policy",
                paths[0],
                "nowhere",
                "--env",
                "urban_lawn",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "flymimic drone select", "--policy 'nowhere' is neither")
    assert main(["drone", "select", "--policy", *paths, "--env", "beech", "--out", str(out)]) == 2
    assert_one_line_error(capsys, "flymimic drone select", "--env beech")
    assert (
        main(
            [
                "drone",
                "select",
                "--policy",
                *paths,
                "--env",
                "urban_lawn",
                "--top",
                "5",
                "--renderer",
                "tiny",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "flymimic drone select", "top must be between")


@pytest.mark.slow  # two candidates on both executors, ~30 s: CI runs it after the default suite
def test_select_on_ray_ranks_as_the_local_pool_and_lands_each_candidate_in_out(
    tmp_path, ray_cluster
):
    paths = save_policies(tmp_path)
    common = ["--policy", *paths, "--env", "urban_lawn", "--flights", "2", "--top", "1"]
    common += ["--renderer", "tiny"]
    local, ray = tmp_path / "local", tmp_path / "ray"
    assert main(["drone", "select", *common, "--out", str(local), "--workers", "2"]) == 0
    assert main(["drone", "select", *common, "--out", str(ray), "--executor", "ray"]) == 0
    chosen = [json.loads((out / "selection.json").read_text()) for out in (local, ray)]
    assert chosen[1] == chosen[0]
    for i in range(2):
        flights = [
            sorted((out / f"candidate_{i:02d}" / "flights").iterdir()) for out in (local, ray)
        ]
        assert [f.read_bytes() for f in flights[1]] == [f.read_bytes() for f in flights[0]]
        assert len(flights[1]) == 2


@pytest.mark.slow  # flies an ensemble on Ray, ~5 s: CI runs it after the default suite
def test_an_ensemble_flies_on_ray_from_its_members_shipped_checkpoints(tmp_path, ray_cluster):
    paths = save_policies(tmp_path)
    fly = ["drone", "fly", "--policy", *paths, "--reduce", "median", "--env", "urban_lawn"]
    fly += ["--renderer", "tiny", "--flights", "1"]
    assert main([*fly, "--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    assert main([*fly, "--out", str(tmp_path / "ray"), "--executor", "ray"]) == 0
    local, ray = (
        json.loads((tmp_path / k / "flights" / "flight_00000_10m.json").read_text())
        for k in ("local", "ray")
    )
    assert ray == local and len(ray["commands"]) > 1
