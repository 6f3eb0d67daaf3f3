import json

import numpy as np
import pytest
from PIL import Image

from flymimic.drone.data.recording import (
    RecordingError,
    list_runs,
    load_run,
    write_run,
    write_slice,
)


def _run(tmp_path, n=5, times=True, name="run_0000"):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 144, 256, 3), dtype=np.uint8)
    actions = rng.normal(size=(n, 4)).astype(np.float32)
    t = np.arange(n) * 0.1 if times else None
    stats = {"means": np.array([0.5, 0.0, 0.0, 0.01]), "stds": np.array([0.3, 0.1, 0.1, 0.2])}
    path = write_run(
        tmp_path / name,
        frames,
        actions,
        t,
        meta={"environment": "urban_patio", "seed": 3},
        stats=stats,
    )
    return path, frames, actions, t


def test_run_round_trips_frames_labels_times_meta_and_stats(tmp_path):
    path, frames, actions, t = _run(tmp_path)
    rec = load_run(path)
    np.testing.assert_array_equal(rec.frames, frames)
    np.testing.assert_allclose(rec.actions, actions, atol=1e-6)
    np.testing.assert_allclose(rec.times, t)
    np.testing.assert_allclose(rec.timespans(), [0.1] * 5)
    assert rec.meta == {"environment": "urban_patio", "seed": 3}
    np.testing.assert_allclose(rec.stats["stds"], [0.3, 0.1, 0.1, 0.2])
    assert (path / "000004.png").exists()
    assert (path / "data_out.csv").read_text().splitlines()[0] == "t,vx,vy,vz,omega_z"


def test_thesis_layout_without_time_or_meta_loads(tmp_path):
    run = tmp_path / "real"
    run.mkdir()
    for i in range(3):
        Image.fromarray(np.zeros((144, 256, 3), np.uint8)).save(run / f"{i:06d}.png")
    (run / "data_out.csv").write_text("vx,vy,vz,omega_z\n0.1,0,0,0\n0.2,0,0,0.1\n0.3,0,0,0\n")
    rec = load_run(run)
    assert rec.times is None and rec.meta == {} and rec.stats is None
    assert rec.frames.shape == (3, 144, 256, 3)
    np.testing.assert_allclose(rec.actions[:, 0], [0.1, 0.2, 0.3])


def test_frame_count_mismatch_names_run_and_file(tmp_path):
    path, *_ = _run(tmp_path)
    (path / "000004.png").unlink()
    with pytest.raises(
        RecordingError, match=r"run .*run_0000: 4 frames .* data_out.csv has 5 rows"
    ):
        load_run(path)


def test_frame_size_mismatch_names_the_frame(tmp_path):
    path, *_ = _run(tmp_path)
    Image.fromarray(np.zeros((100, 200, 3), np.uint8)).save(path / "000002.png")
    with pytest.raises(
        RecordingError, match=r"run_0000: frame 000002.png is 200x100 but 000000.png is 256x144"
    ):
        load_run(path)


def test_wrong_header_is_refused(tmp_path):
    path, *_ = _run(tmp_path)
    lines = (path / "data_out.csv").read_text().splitlines()
    lines[0] = "t,vx,vy,yaw,vz"
    (path / "data_out.csv").write_text("\n".join(lines))
    with pytest.raises(RecordingError, match=r"run_0000: data_out.csv header"):
        load_run(path)


def test_missing_csv_and_bad_stats_are_refused(tmp_path):
    path, *_ = _run(tmp_path)
    (path / "stats" / "training_output_stds.csv").write_text("1,2\n")
    with pytest.raises(RecordingError, match=r"stats/training_output_stds.csv has 2 values"):
        load_run(path)
    (path / "data_out.csv").unlink()
    with pytest.raises(RecordingError, match="missing data_out.csv"):
        load_run(path)


def test_existing_run_is_never_overwritten(tmp_path):
    _run(tmp_path)
    with pytest.raises(FileExistsError):
        _run(tmp_path)


def test_slice_is_a_valid_run_of_the_chosen_rows(tmp_path):
    path, frames, actions, _ = _run(tmp_path, n=8)
    out = write_slice(path, tmp_path / "run_0000_red_bag", 2, 6, meta={"target": "red_bag"})
    rec = load_run(out)
    np.testing.assert_array_equal(rec.frames, frames[2:6])
    np.testing.assert_allclose(rec.actions, actions[2:6], atol=1e-6)
    assert json.loads((out / "meta.json").read_text())["target"] == "red_bag"
    assert [p.name for p in list_runs(tmp_path)] == ["run_0000", "run_0000_red_bag"]
