import hashlib
import json

import numpy as np
import pytest

from flymimic.drone import cli
from flymimic.drone.data.recording import load_run, write_run
from flymimic.drone.learn.synthetic import (
    SyntheticConfig,
    balance,
    commands_for,
    crop_geometry,
    final_zoom,
    synthesize,
    synthetic_sequence,
    target_pixels,
)

H, W = 144, 256
TARGET = (150.0, 80.0)  # (col, row) of the red square's centre


def image_with_target(
    col: float = TARGET[0], row: float = TARGET[1], size: tuple[int, int] = (W, H)
) -> np.ndarray:
    img = np.full((size[1], size[0], 3), 90, np.uint8)
    c, r = int(col), int(row)
    img[r - 2 : r + 3, c - 2 : c + 3] = (255, 0, 0)  # 5x5 px, centred on (c + 0.5, r + 0.5)
    return img


def red_centroid(frame: np.ndarray) -> np.ndarray:
    red = (frame[..., 0].astype(float) - frame[..., 1]).clip(0)
    rows, cols = np.indices(red.shape)
    return np.array([(red * (cols + 0.5)).sum(), (red * (rows + 0.5)).sum()]) / red.sum()


def progress(seq) -> np.ndarray:
    """f for every frame: (T - t) / T for t = 1..T, 0 on the still frames."""
    T = len(seq.frames) - seq.still
    return np.clip((T - np.arange(1, len(seq.frames) + 1)) / T, 0, 1)


def test_start_crop_is_the_thesis_codes():
    # crop width W - 2.2 frame_size_padding, the padding 50 px at 256 wide
    assert SyntheticConfig().c0 == pytest.approx(1 - 2.2 * 50 / 256)  # 0.570
    assert SyntheticConfig(frame_size_padding=None).c0 == pytest.approx(1 - 2.2 * 31.25 / 256)
    # the padding is in thesis pixels like the offsets: at 512x288 the first crop is
    # 512 - 2.2 x 100 px wide, the code's formula with the padding scaled to the frame
    cfg = SyntheticConfig()
    g = crop_geometry(
        np.array([256.0, 144.0]), (512, 288), np.array([30.0, 10.0]), 100, 20, 2.0, cfg
    )
    width = (g.crops[:, 2] - g.crops[:, 0]) * g.zoom  # the window before the zoom
    np.testing.assert_allclose(width, 512 - 2.2 * 100)
    with pytest.raises(ValueError, match="start crop"):
        SyntheticConfig(frame_size_padding=120.0)


@pytest.mark.parametrize("size", [(W, H), (2 * W, 2 * H)])
def test_on_screen_offset_is_the_crop_offset_times_zoom_over_c0(size):
    cfg = SyntheticConfig()
    s = size[0] / W
    target = (TARGET[0] * s, TARGET[1] * s)
    img = image_with_target(*target, size=size)
    seq = synthetic_sequence(
        img, (int(target[0]) + 0.5, int(target[1]) + 0.5), np.random.default_rng(2), cfg
    )
    assert seq is not None and seq.zoom == 2.0
    L, T = len(seq.frames), len(seq.frames) - seq.still
    o, f = np.array(seq.offset), progress(seq)
    assert 10 <= abs(o[0]) <= 70 and 5 <= abs(o[1]) <= 40
    z = 1 + (2.0 - 1) * (1 - f)
    np.testing.assert_allclose(seq.screen_offset, o[None] * (f * z / cfg.c0)[:, None])
    for k in (0, T // 3, T // 2, T - 1, L - 1):
        # the target sits o f z / c_0 thesis pixels from the frame centre, within a pixel
        np.testing.assert_allclose(
            red_centroid(seq.frames[k]) / s,
            np.array([W / 2, H / 2]) + o * f[k] * z[k] / cfg.c0,
            atol=1.0,
        )
    width = seq.crops[:, 2] - seq.crops[:, 0]
    np.testing.assert_allclose(width[0] / width[-1], z[-1] / z[0])  # zoom to 2x
    np.testing.assert_allclose(width[-1], cfg.c0 * size[0] / 2)
    np.testing.assert_allclose((seq.crops[:, 3] - seq.crops[:, 1]) / width, H / W)  # aspect kept
    assert seq.crops[:, :2].min() >= 0 and seq.crops[:, 2].max() <= size[0]
    assert seq.crops[:, 3].max() <= size[1]


def test_commands_follow_the_thesis_code():
    seq = synthetic_sequence(image_with_target(), TARGET, np.random.default_rng(3))
    T = len(seq.frames) - seq.still
    o, f, cmd = np.array(seq.offset), progress(seq), seq.commands
    z = 1 + (2.0 - 1) * (1 - f)
    # yaw: right of centre -> clockwise; throttle: below centre -> down; both on the crop offset
    np.testing.assert_allclose(cmd[:, 3], -0.01 * o[0] * f, atol=1e-6)
    np.testing.assert_allclose(cmd[:, 2], -0.01 * o[1] * f, atol=1e-6)
    np.testing.assert_allclose(cmd[:, 0], 0.45 * (2.0 - z), atol=1e-6)  # FORWARD_P (k_z - z)
    assert cmd[0, 0] == pytest.approx(0.45, abs=0.01)
    assert (cmd[:, 1] == 0).all()  # roll = 0
    assert (cmd[T - 1 :] == 0).all()  # the last moving frame and the still frames: zero
    assert np.all(np.diff(np.abs(cmd[:T, 3])) <= 1e-7)  # the yaw command decays


@pytest.mark.parametrize("distance", [None, 3.5, 5.0, 7.0])
def test_pitch_goes_continuously_to_zero_at_the_last_moving_frame(distance):
    cfg = SyntheticConfig()
    seq = synthetic_sequence(
        image_with_target(128, 72), (128.5, 72.5), np.random.default_rng(4), cfg, distance=distance
    )
    T, vx = len(seq.frames) - seq.still, seq.commands[:, 0]
    assert vx[0] > 0.2 and vx[T - 1] == 0 and (vx[T:] == 0).all()
    assert np.abs(np.diff(vx)).max() < 0.06  # no step anywhere, at the still frames neither
    if distance is not None:
        # the last crop shows the target at the stand-off: the expert holds still there
        c = (seq.crops[:, 2] - seq.crops[:, 0]) / W
        assert distance * c[T - 1] == pytest.approx(cfg.standoff)
        assert seq.zoom == pytest.approx(distance * cfg.c0 / cfg.standoff)


def test_pitch_is_the_approach_law_at_the_distance_a_crop_shows():
    cfg = SyntheticConfig()
    for distance in (3.5, 7.0):
        zoom = final_zoom(cfg, distance)
        g = crop_geometry(
            np.array([128.0, 72.0]), (W, H), np.array([60.0, 20.0]), 100, 20, zoom, cfg
        )
        vx = commands_for(g, cfg, distance)[:, 0]
        shown = distance * cfg.c0 / g.zoom  # a crop c upscaled 1 / c looks as from D c
        beta = np.arctan(g.screen_offset[:, 0] / cfg.focal)
        want = np.clip(cfg.approach_gain * (shown - cfg.standoff), 0, cfg.cruise_speed)
        np.testing.assert_allclose(vx, want * np.cos(beta) ** 2, atol=1e-6)
        assert shown[0] == pytest.approx(distance * cfg.c0, rel=0.03)  # D c_0 at the start, not D
    # too near to approach, or so far the last crop would be upscaled more than 3 / c_0 times
    assert final_zoom(cfg, 2.5) is None and final_zoom(cfg, 8.0) is None
    img = image_with_target(128, 72)
    assert synthetic_sequence(img, (128.5, 72.5), np.random.default_rng(0), distance=8.0) is None


@pytest.mark.parametrize("distance", [None, 4.0])
def test_identical_frames_carry_identical_labels(distance):
    # a textured source: two different crops never render the same bytes
    img = np.random.default_rng(5).integers(0, 256, (H, W, 3), dtype=np.uint8)
    rng = np.random.default_rng(6)
    cfg = SyntheticConfig(length=(60, 90))
    label, seen_in, frames = {}, {}, 0
    for k in range(4):
        seq = synthetic_sequence(img, (131.0, 70.0), rng, cfg, distance=distance)
        frames += len(seq.frames)
        for frame, cmd in zip(seq.frames, seq.commands, strict=True):
            key = hashlib.sha1(frame.tobytes()).hexdigest()
            if key in label:
                np.testing.assert_array_equal(cmd, label[key])
            label[key] = cmd
            seen_in.setdefault(key, set()).add(k)
    # the test has teeth: the still crop repeats within and across the sequences
    assert max(len(v) for v in seen_in.values()) == 4
    assert frames - len(label) >= 4 * 10  # the still frames of four sequences, 20-35 % of 60+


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
    # boxes give no distance: the thesis code's zoom and start crop
    assert rec.meta["zoom"] == 2.0 and rec.meta["start_crop"] == pytest.approx(cfg.c0)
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
    # ~6 m away: a zoom of 6 c_0 / d_s = 2.4 to the stand-off; frames whose zoom would fall
    # outside zoom_range are no sources
    assert target_pixels(run, SyntheticConfig(standoff=3.0)) == {}  # zoom ~1.1
    assert target_pixels(run, SyntheticConfig(zoom_range=(1.25, 2.0))) == {}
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
