import json

import numpy as np
import pytest

from flymimic.drone import cli
from flymimic.drone.data.recording import load_run, write_run
from flymimic.drone.learn.synthetic import (
    SyntheticConfig,
    balance,
    synthesize,
    synthetic_sequence,
    target_pixels,
)

H, W = 144, 256
TARGET = (150.0, 80.0)  # (col, row) of the red square's centre


def image_with_target(col: float = TARGET[0], row: float = TARGET[1]) -> np.ndarray:
    img = np.full((H, W, 3), 90, np.uint8)
    c, r = int(col), int(row)
    img[r - 2 : r + 3, c - 2 : c + 3] = (255, 0, 0)  # 5x5 px, centred on (c + 0.5, r + 0.5)
    return img


def red_centroid(frame: np.ndarray) -> np.ndarray:
    red = (frame[..., 0].astype(float) - frame[..., 1]).clip(0)
    rows, cols = np.indices(red.shape)
    return np.array([(red * (cols + 0.5)).sum(), (red * (rows + 0.5)).sum()]) / red.sum()


def test_crops_move_the_target_from_the_offset_to_the_centre():
    cfg = SyntheticConfig()
    seq = synthetic_sequence(
        image_with_target(), (TARGET[0] + 0.5, TARGET[1] + 0.5), np.random.default_rng(0), cfg
    )
    assert seq is not None
    L, T = len(seq.frames), len(seq.frames) - seq.still
    o = np.array(seq.offset)
    assert 10 <= abs(o[0]) <= 70 and 5 <= abs(o[1]) <= 40
    f = np.clip((T - np.arange(1, L + 1)) / T, 0, 1)
    np.testing.assert_allclose(seq.screen_offset, o[None] * f[:, None])
    for k in (0, T // 3, T // 2, T - 1, L - 1):
        # at 256x144 one thesis pixel is one pixel: the target sits d_t from the frame centre
        np.testing.assert_allclose(
            red_centroid(seq.frames[k]), np.array([W / 2, H / 2]) + seq.screen_offset[k], atol=0.75
        )
    width = seq.crops[:, 2] - seq.crops[:, 0]
    np.testing.assert_allclose(width[0] / width[-1], 2.0, rtol=0.02)  # zoom to 2x
    np.testing.assert_allclose((seq.crops[:, 3] - seq.crops[:, 1]) / width, H / W)  # aspect kept
    assert seq.crops[:, :2].min() >= 0 and seq.crops[:, 2].max() <= W and seq.crops[:, 3].max() <= H


def test_commands_follow_algorithm_1():
    cfg = SyntheticConfig(pitch_gain=2.0)
    seq = synthetic_sequence(image_with_target(), TARGET, np.random.default_rng(3), cfg)
    T = len(seq.frames) - seq.still
    d, cmd = seq.screen_offset, seq.commands
    c = (seq.crops[:, 2] - seq.crops[:, 0]) / W
    np.testing.assert_allclose(
        cmd[:T, 3], -0.01 * d[:T, 0], atol=1e-6
    )  # yaw: right of centre -> clockwise
    np.testing.assert_allclose(
        cmd[:T, 2], -0.01 * d[:T, 1], atol=1e-6
    )  # throttle: below centre -> down
    np.testing.assert_allclose(
        cmd[:T, 0], 2.0 * c[:T], rtol=1e-5
    )  # pitch proportional to the crop size
    assert (cmd[:, 1] == 0).all()  # roll = 0
    assert (cmd[T:] == 0).all()  # still frames: zero command
    assert np.all(
        np.diff(np.abs(cmd[:T, 3])) <= 1e-7
    )  # the yaw command decays as the target centres


def test_length_and_still_fraction():
    rng = np.random.default_rng(1)
    cfg = SyntheticConfig()
    img = image_with_target(128, 72)
    for _ in range(20):
        seq = synthetic_sequence(img, (128.5, 72.5), rng, cfg)
        L = len(seq.frames)
        assert 120 <= L <= 250
        assert 0.2 - 1 / L <= seq.still / L <= 0.35 + 1 / L
        assert seq.commands.shape == (L, 4) and seq.frames.shape == (L, H, W, 3)


def test_no_sequence_when_the_target_leaves_no_room():
    # a target in the corner: no crop with the required offsets fits inside the frame
    assert (
        synthetic_sequence(
            image_with_target(5, 5),
            (5.5, 5.5),
            np.random.default_rng(0),
            SyntheticConfig(attempts=5),
        )
        is None
    )


def _real_runs(root, n=3):
    """Runs without a simulator's meta, with boxes.csv (the real-recording path)."""
    rng = np.random.default_rng(0)
    for r in range(n):
        frames, rows = [], []
        for i in range(4):
            col, row = 90 + rng.uniform(0, 80), 55 + rng.uniform(0, 30)
            frames.append(image_with_target(col, row))
            rows.append(f"{i},{int(col) - 2},{int(row) - 2},{int(col) + 3},{int(row) + 3}")
        run = write_run(root / f"run_{r}", frames, np.zeros((4, 4)))
        (run / "boxes.csv").write_text("frame,x0,y0,x1,y1\n" + "\n".join(rows) + "\n")


def test_synthesize_balances_yaw_and_throttle(tmp_path):
    _real_runs(tmp_path / "data")
    cfg = SyntheticConfig(length=(40, 60))
    s = synthesize(tmp_path / "data", tmp_path / "syn", per_run=4, seed=0, config=cfg)
    assert s["sequences"] == 12
    b = s["balance"]
    assert (
        abs(b["yaw_mean"]) < 0.1 * b["yaw_mean_abs"]
        and abs(b["throttle_mean"]) < 0.1 * b["throttle_mean_abs"]
    )
    run = tmp_path / "syn" / "data" / "syn_run_0_00"
    rec = load_run(run)  # the recording format, training-only in its meta
    assert 40 <= len(rec.frames) <= 60 and rec.meta["synthetic"] and rec.meta["train_only"]
    assert (tmp_path / "syn" / "crops.png").stat().st_size > 10_000  # Figure 4-1E
    commands = [
        load_run(p, frames=False).actions for p in sorted((tmp_path / "syn" / "data").iterdir())
    ]
    assert balance(commands)["yaw_mean"] == pytest.approx(b["yaw_mean"], abs=1e-5)


def test_synthesize_skips_its_own_output_and_refuses_to_overwrite(tmp_path):
    _real_runs(tmp_path / "data", n=1)
    cfg = SyntheticConfig(length=(20, 24))
    synthesize(tmp_path / "data", tmp_path / "data" / "syn", per_run=1, config=cfg)
    again = synthesize(tmp_path / "data", tmp_path / "syn2", per_run=1, config=cfg)
    assert again["runs"] == 1  # the synthetic run under data/ is not a source
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        cli.run_synthesize(
            type(
                "A",
                (),
                {
                    "data": tmp_path / "data",
                    "out": tmp_path / "syn2",
                    "per_run": 1,
                    "seed": 0,
                    "target": None,
                    "boxes": None,
                },
            )()
        )


def test_simulated_runs_use_the_true_target_position(tmp_path):
    from flymimic.drone.world.camera import CameraConfig, project

    cam = CameraConfig()
    # drone 6 m west of the chair looking east, then turned away (target behind the camera)
    poses = [[0.1 * i, -6.0, 0.3, 1.6, 0.0] for i in range(3)] + [[0.3, -6.0, 0.3, 1.6, np.pi]]
    meta = {
        "environment": "test",
        "targets": {"red_camping_chair": [0.0, 0.0], "red_bag": [3.0, 3.0]},
        "segments": [{"target": "red_camping_chair", "start": 0, "stop": 4}],
        "poses": poses,
        "camera": {
            "width": cam.width,
            "height": cam.height,
            "hfov_deg": cam.hfov_deg,
            "tilt_deg": cam.tilt_deg,
        },
    }
    run = write_run(
        tmp_path / "run_0000", [np.zeros((H, W, 3), np.uint8)] * 4, np.zeros((4, 4)), meta=meta
    )
    pix = target_pixels(run, SyntheticConfig())
    assert sorted(pix) == [0, 1, 2]  # the last frame looks away
    want, _ = project(np.array([[0.0, 0.0, 0.55]]), np.array([-6.0, 0.3, 1.5]), 0.0, cam)
    np.testing.assert_allclose(pix[0][:2], want[0], atol=1e-6)
    assert pix[0][2] == "red_camping_chair"
    assert target_pixels(run, SyntheticConfig(), target="red_bag") == {}
    # frames nearer than min_distance (or farther than max_distance) are no sources
    assert target_pixels(run, SyntheticConfig(min_distance=6.5)) == {}
    assert target_pixels(run, SyntheticConfig(max_distance=5.5)) == {}
    # a slice finds the target positions in its long run's meta
    slice_meta = {
        "target": "red_camping_chair",
        "slice_of": "run_0000",
        "poses": poses[:2],
        "camera": meta["camera"],
    }
    sl = write_run(
        tmp_path / "run_0000_red_camping_chair",
        [np.zeros((H, W, 3), np.uint8)] * 2,
        np.zeros((2, 4)),
        meta=slice_meta,
    )
    assert sorted(target_pixels(sl, SyntheticConfig())) == [0, 1]
    assert json.loads((sl / "meta.json").read_text())["slice_of"] == "run_0000"


def test_synthesize_subcommand_is_registered(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser(prog="flymimic")
    cli.register(parser.add_subparsers(dest="command"))
    _real_runs(tmp_path / "data", n=1)
    args = parser.parse_args(
        [
            "drone",
            "synthesize",
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "syn"),
            "--per-run",
            "1",
        ]
    )
    assert args.run(args) == 0
    assert "wrote 1 synthetic sequences" in capsys.readouterr().out
    assert (tmp_path / "syn" / "crops.png").is_file()


def test_pitch_follows_the_approach_law_at_the_distance_a_crop_shows():
    from flymimic.drone.learn.synthetic import commands_for, crop_geometry

    cfg = SyntheticConfig()
    crops, d, c = crop_geometry(
        np.array([128.0, 72.0]), (256, 144), np.array([40.0, 20.0]), 100, 20, cfg
    )
    near = commands_for(d, c, 20, cfg, distance=3.0)
    far = commands_for(d, c, 20, cfg, distance=10.0)
    shown = 3.0 * c / cfg.c0  # 3 m at the first crop, 1.5 m at the last moving one
    np.testing.assert_allclose(
        near[:80, 0],
        np.clip(cfg.approach_gain * (shown[:80] - cfg.standoff), 0, cfg.cruise_speed),
        atol=1e-6,
    )
    assert near[0, 0] > 0 and near[79, 0] == pytest.approx(
        cfg.approach_gain * (1.5 - cfg.standoff), abs=1e-5
    )
    assert (far[:80, 0] >= near[:80, 0]).all() and far[0, 0] == pytest.approx(cfg.cruise_speed)
    assert (near[80:] == 0).all()  # the still frames
    # without a distance (a real recording's boxes): the thesis's proportional law
    np.testing.assert_allclose(
        commands_for(d, c, 20, cfg)[:80, 0], cfg.pitch_gain * c[:80], atol=1e-6
    )
