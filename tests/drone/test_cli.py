import json

import pytest

from flymimic.cli import main
from flymimic.drone.data.recording import list_runs, load_run
from tests.cli_errors import assert_one_line_error


def test_fly_expert_writes_summary_with_success_rate(tmp_path):
    out = tmp_path / "fly"
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                "expert",
                "--env",
                "urban_lawn",
                "--flights",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["flights"] == 2 and s["success_rate"] == 1.0
    assert [f["outcome"] for f in s["per_flight"]] == ["success", "success"]
    flight = json.loads(next((out / "flights").glob("*.json")).read_text())
    assert flight["path"] and flight["outcome"] == "success"


def test_fly_accepts_a_scene_file_nobody_shipped(tmp_path, capsys):
    """A held-out environment written by someone else: a YAML spec by path, here a beach with
    rocks and the red chair."""
    scene = tmp_path / "beach.yaml"
    scene.write_text(
        "name: beach\nground: {material: matte, colour: [0.9, 0.85, 0.6]}\n"
        "groups:\n  - {kind: rock, count: 6, ring: [4, 12]}\n"
    )
    out = tmp_path / "fly"
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                "expert",
                "--env",
                str(scene),
                "--flights",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["environment"] == "beach"
        and s["flights"] == 1
        and s["per_flight"][0]["outcome"] == "success"
    )
    capsys.readouterr()  # the flights' progress bars
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                "expert",
                "--env",
                "beech",
                "--flights",
                "1",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "flymimic drone fly", "unknown environment 'beech'")


def test_fly_learned_policy_path_gives_a_clear_error(tmp_path, capsys):
    assert (
        main(
            [
                "drone",
                "fly",
                "--policy",
                str(tmp_path),
                "--flights",
                "1",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "flymimic drone fly", "config.json is missing")


@pytest.mark.slow
def test_collect_writes_long_run_and_five_slices(tmp_path):
    assert (
        main(
            [
                "drone",
                "collect",
                "--env",
                "training_woods",
                "--flights",
                "1",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    runs = list_runs(tmp_path)
    assert len(runs) == 6
    long = load_run(runs[0], frames=False)
    assert long.meta["order"] and len(long.meta["segments"]) == 5
    segs = long.meta["segments"]
    # each slice is its segment's approach: from the end of the search to the segment's end
    assert all(g["start"] <= g["approach"] < g["stop"] for g in segs)
    assert sum(g["approach"] > g["start"] for g in segs) >= 1  # the first target needs a search
    for r in runs[1:]:
        meta = load_run(r, frames=False).meta
        seg = next(g for g in segs if g["target"] == meta["target"])
        assert meta["rows"] == [seg["approach"], seg["stop"]]
        assert len(load_run(r, frames=False).actions) == seg["stop"] - seg["approach"]


@pytest.mark.parametrize("seconds", ["0", "-1"])
def test_collect_refuses_a_time_per_target_that_is_not_positive(tmp_path, capsys, seconds):
    argv = ["drone", "collect", "--flights", "1", "--time-per-target", seconds]
    assert main([*argv, "--out", str(tmp_path / "c")]) == 2
    expected = "--time-per-target: expected a finite number > 0"
    assert_one_line_error(capsys, "flymimic drone collect", expected)
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").rglob("meta.json"))


@pytest.mark.slow  # a flight, 2-20 s as the machine is loaded: CI runs it after the default suite
def test_fly_threshold_baseline_flies_by_name(tmp_path):
    out = tmp_path / "fly"
    argv = ["drone", "fly", "--policy", "threshold", "--flights", "1", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["policy"] == "threshold" and s["per_flight"][0]["outcome"] == "success"


def test_fly_names_the_scripted_policies_when_a_name_is_misspelt(tmp_path, capsys):
    argv = ["drone", "fly", "--policy", "thresold", "--flights", "1", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert_one_line_error(capsys, "flymimic drone fly", "'expert', 'hover', 'threshold'")
