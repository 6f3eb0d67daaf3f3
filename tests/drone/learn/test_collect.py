import numpy as np
import pytest

from flymimic.drone.data.recording import load_run
from flymimic.drone.eval.openloop import best_lag
from flymimic.drone.learn import collect
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One long run (seed 3, 5 s per target) collected twice: IMU labels and command labels."""
    out = tmp_path_factory.mktemp("collect")
    world = DroneWorld("training_woods", WorldConfig(renderer="tiny"))
    try:
        metas = {
            k: collect.collect_run(world, 3, out / k / "run_0003", labels=k, time_per_target=5.0)
            for k in ("imu", "command")
        }
    finally:
        world.close()
    return out, metas


@pytest.mark.slow  # collects two runs, ~14 s: CI runs it after the default suite
def test_command_labels_are_the_expert_commands_the_imu_labels_follow(runs):
    out, metas = runs
    assert metas["imu"]["labels"] == "imu" and metas["command"]["labels"] == "command"
    assert metas["imu"]["poses"] == metas["command"]["poses"]  # the same flight, labelled two ways
    a = load_run(out / "imu" / "run_0003", frames=False).actions
    b = load_run(out / "command" / "run_0003", frames=False).actions
    assert (
        not np.allclose(a, b) and np.abs(b[:, 3]).max() <= 1.2
    )  # within the flight controller's limit
    # the measured yaw rate is the command through the flight controller's lag
    assert best_lag([a], [b], channel=3)[0] >= 1


def test_unknown_labels_are_refused(tmp_path):
    with pytest.raises(ValueError, match="labels"):
        collect.collect_run(None, 3, tmp_path / "run_0003", labels="stick")


@pytest.mark.slow  # shares those runs: CI runs it after the default suite
def test_slices_start_where_the_search_ends(runs):
    out, metas = runs
    meta = metas["imu"]
    assert any(g["approach"] > g["start"] for g in meta["segments"])  # some target needed a search
    for seg in meta["segments"]:
        sl = out / "imu" / f"run_0003_{seg['target']}"
        if seg["stop"] - seg["approach"] < 2:
            assert not sl.exists()  # never left the search: nothing to slice
            continue
        m = load_run(sl, frames=False).meta
        assert (
            m["rows"] == [seg["approach"], seg["stop"]]
            and m["poses"] == meta["poses"][seg["approach"] : seg["stop"]]
        )
        # the approach begins with the target near the view's centre line (the pilot reacts to
        # what it saw up to 0.3 s before, so allow for that much turning past the search's band)
        _, x, y, _, yaw = m["poses"][0]
        tx, ty = meta["targets"][seg["target"]]
        bearing = np.angle(np.exp(1j * (np.arctan2(ty - y, tx - x) - yaw)))
        assert abs(bearing) < np.deg2rad(0.8 * 35 + 15), np.rad2deg(bearing)


@pytest.mark.slow
def test_collecting_again_keeps_finished_runs_and_redoes_a_cut_off_one(tmp_path):
    world = DroneWorld("training_woods", WorldConfig(renderer="tiny"))
    try:
        first = collect.collect_runs(world, tmp_path, 2, seed=3, time_per_target=0.15)
        kept = (tmp_path / "run_0003" / "data_out.csv").stat().st_mtime_ns
        (tmp_path / "run_0004" / "meta.json").unlink()  # as if cut off before it finished
        (tmp_path / "run_0004" / "000000.png").write_bytes(b"half a frame")
        again = collect.collect_runs(world, tmp_path, 2, seed=3, time_per_target=0.15)
        with pytest.raises(ValueError, match=r"run_0003: collected with labels 'imu', .*'command'"):
            collect.collect_runs(world, tmp_path, 1, seed=3, labels="command", time_per_target=0.15)
    finally:
        world.close()
    assert (tmp_path / "run_0003" / "data_out.csv").stat().st_mtime_ns == kept
    assert again == first  # the cut-off run flown again is the same run
    assert load_run(tmp_path / "run_0004").frames.shape[0] == len(first[1]["poses"])
