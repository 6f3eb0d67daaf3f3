"""Files in FlyTracker's and JAABA's own layouts (v5 and v7.3, one and two chambers) import
with every fly in its own dish: the dish frame, the perception (walls and the flies seen) and
the actions equal those of the simulation that made the tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flymimic.flies.data.dataset import read_dataset, sequences_from_tracks
from flymimic.flies.data.formats import TrackFormatError, load_dishes, load_trx
from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.arena import Arena
from tests.flies.data import matlab_fixtures as mf

CENTRES = [(150.0, 140.0), (672.0, 140.0)]  # two chambers 522 px apart, image px
R = 65.0


@pytest.fixture(scope="module")
def rec():
    return simulate(n_arenas=2, n_steps=70, seed=5, arena=Arena(radius=R))


def image_rows(state: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
    """flymimic-frame state [F, T, 9] -> FlyTracker image-frame rows (y down)."""
    rows = state.copy()
    rows[..., 0] = state[..., 0] + centre[0]
    rows[..., 1] = centre[1] - state[..., 1]
    return rows


def _same(a: np.ndarray, b: np.ndarray, cols: tuple[int, ...] = tuple(range(9))) -> None:
    d = (a - b)[..., list(cols)]
    idx = [j for j, i in enumerate(cols) if i in (2, 4, 6)]  # angles: the short way round
    d[..., idx] = (d[..., idx] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(d, 0, atol=1e-9)


def _check_dish(t, rec, k: int) -> None:
    """Dish ``t`` is chamber ``k`` of ``rec``: same frame, and its perception and actions
    equal the simulation's (so walls are its own and it sees only its own flies)."""
    _same(t.state, rec.state[k])
    assert t.arena.radius == R
    (seq,), _ = sequences_from_tracks(t, arena_id=k)
    np.testing.assert_allclose(seq.perception, rec.perception[k], atol=1e-5)
    np.testing.assert_allclose(seq.action, rec.action[k], atol=1e-6)


@pytest.mark.parametrize("v73", [False, True], ids=["v5", "v7.3"])
def test_flytracker_two_chambers_each_fly_in_its_own_dish(tmp_path, rec, v73):
    chambers = [image_rows(rec.state[k], CENTRES[k]) for k in range(2)]
    track = tmp_path / "movie-track.mat"
    mf.write_flytracker_track(track, chambers, v73=v73)
    mf.write_flytracker_calibration(tmp_path / "movie-calibration.mat", CENTRES, R, v73=v73)
    loaded = load_dishes(track)
    assert [t.chamber for t in loaded.dishes] == [0, 1] and not loaded.skipped
    for k, t in enumerate(loaded.dishes):
        _check_dish(t, rec, k)
        assert t.report["chambers_from"] == "trk.flies_in_chamber"
        assert t.arena.ppm == 8.0 and t.arena.fps == 30.0 and t.report["beyond_wall"] == 0
    # a fly near its wall sees it near: not every slice clamped as a fly 522 px off would
    x = sequences_from_tracks(loaded.dishes[1], arena_id=1)[0][0].perception[..., :72]
    assert (x < 0.999).mean() > 0.5


@pytest.mark.parametrize("v73", [False, True], ids=["v5", "v7.3"])
def test_flytracker_one_chamber(tmp_path, rec, v73):
    track = tmp_path / "one-track.mat"
    mf.write_flytracker_track(track, [image_rows(rec.state[1], CENTRES[0])], v73=v73)
    mf.write_flytracker_calibration(tmp_path / "one-calibration.mat", CENTRES[:1], R, v73=v73)
    (t,) = load_dishes(track).dishes
    _check_dish(t, rec, 1)


def test_older_files_without_flies_in_chamber_go_to_the_nearest_chamber(tmp_path, rec):
    chambers = [image_rows(rec.state[k], CENTRES[k]) for k in range(2)]
    track = tmp_path / "old-track.mat"
    mf.write_flytracker_track(track, chambers, v73=False, flies_in_chamber=False)
    mf.write_flytracker_calibration(tmp_path / "old-calibration.mat", CENTRES, R)
    dishes = load_dishes(track).dishes
    assert dishes[0].report["chambers_from"].startswith("nearest chamber centre")
    for k, t in enumerate(dishes):
        _same(t.state, rec.state[k])


@pytest.mark.parametrize("v73", [False, True], ids=["v5", "v7.3"])
def test_jaaba_trx_with_arena_struct_and_char_fields(tmp_path, rec, v73):
    rows = image_rows(rec.state[0], CENTRES[1])
    # FlyTracker2WingTracking_helper.m: arena in px, wing tips
    p = tmp_path / "wingtrx.mat"
    arena_px = {"x": CENTRES[1][0], "y": CENTRES[1][1], "r": R}
    mf.write_trx(p, mf.trx_flies(rows, 8.0, 30.0, "wingtracking", arena_px), v73)
    (t,) = load_dishes(p).dishes
    _check_dish(t, rec, 0)
    assert t.report["arena"] == "trx.arena" and t.report["wings"] == ["wing tips"]
    # ConvertJCtrax2JAABA.m: arena in mm, only the left wing angle negated, no wing tips
    q = tmp_path / "jctrax.mat"
    ppm = 8.0
    arena_mm = {
        "arena_radius_mm": R / ppm,
        "arena_center_mm_x": CENTRES[1][0] / ppm,
        "arena_center_mm_y": CENTRES[1][1] / ppm,
    }
    mf.write_trx(q, mf.trx_flies(rows, ppm, 30.0, "jctrax", arena_mm), v73)
    (u,) = load_dishes(q).dishes
    _same(u.state, rec.state[0], cols=(0, 1, 2, 4, 6, 7, 8))  # lengths: not in the file
    assert u.arena.radius == pytest.approx(R) and u.report["wings"][0].startswith(
        "wing angles (left negated)"
    )
    (w,) = load_trx(q, wing_angles="both").dishes  # the override reads the right one negated
    np.testing.assert_allclose(w.state[..., 6], -u.state[..., 6], atol=1e-9)


def test_trx_flies_of_different_arenas_are_different_dishes(tmp_path, rec):
    flies = []
    for k in range(2):
        arena = {"x": CENTRES[k][0], "y": CENTRES[k][1], "r": R}
        flies += mf.trx_flies(
            image_rows(rec.state[k], CENTRES[k]), 8.0, 30.0, "wingtracking", arena
        )
    p = tmp_path / "two-arenas.mat"
    mf.write_trx(p, flies, v73=True)
    dishes = load_dishes(p).dishes
    assert len(dishes) == 2
    for k, t in enumerate(dishes):
        _check_dish(t, rec, k)


# -- bad inputs ----------------------------------------------------------------------------


def test_a_chamber_with_the_wrong_fly_count_or_an_untracked_fly_is_skipped(tmp_path, rec):
    three = np.concatenate([rec.state[1], rec.state[1][:1]], axis=0)
    chambers = [image_rows(rec.state[0], CENTRES[0]), image_rows(three, CENTRES[1])]
    track = tmp_path / "m-track.mat"
    mf.write_flytracker_track(track, chambers, v73=True)
    mf.write_flytracker_calibration(tmp_path / "m-calibration.mat", CENTRES, R)
    loaded = load_dishes(track, flies=2)
    assert len(loaded.dishes) == 1 and loaded.dishes[0].chamber == 0
    assert loaded.skipped == [
        {"file": str(track), "chamber": 1, "flies": 3, "reason": "3 flies, expected 2 (--flies)"}
    ]
    assert len(load_dishes(track, flies=3).dishes) == 1  # now chamber 0 is the odd one
    lost = chambers[1][:2].copy()
    lost[1, :, :2] = np.nan
    mf.write_flytracker_track(track, [chambers[0], lost], v73=True)
    (skip,) = load_dishes(track).skipped
    assert skip["reason"] == "fly 4 has no finite position in any frame"


def test_files_that_are_not_tracks_are_refused_by_name(tmp_path):
    p = tmp_path / "weights.mat"
    mf.savemat_v73(p, {"w": np.eye(3)})
    with pytest.raises(TrackFormatError, match=r"weights.mat: neither 'trk'.*\['w'\]"):
        load_dishes(p)
    cal = tmp_path / "rect-calibration.mat"
    mf.write_flytracker_calibration(cal, CENTRES[:1], R)
    import scipy.io

    m = scipy.io.loadmat(str(cal))
    m["calib"][0, 0]["roi_type"][...] = 1
    scipy.io.savemat(str(cal), {"calib": m["calib"]})
    track = tmp_path / "rect-track.mat"
    mf.write_flytracker_track(track, [np.zeros((2, 3, 9))], v73=True)
    with pytest.raises(TrackFormatError, match=r"'calib.roi_type' is 1 \(rectangular"):
        load_dishes(track)


def _run(*argv: str) -> int:
    from flymimic.cli import main

    return main(["flies", *argv])


def test_cli_imports_chambers_as_dishes_refuses_mixed_rates_kept_and_trains(tmp_path, rec, capsys):
    chambers = [image_rows(rec.state[k], CENTRES[k]) for k in range(2)]
    a = tmp_path / "a" / "movie-track.mat"
    a.parent.mkdir()
    mf.write_flytracker_track(a, chambers, v73=True)
    mf.write_flytracker_calibration(a.parent / "movie-calibration.mat", CENTRES, R)
    b = tmp_path / "b-track.mat"
    mf.write_flytracker_track(b, [chambers[0], chambers[1][:1]], v73=False)
    mf.write_flytracker_calibration(tmp_path / "b-calibration.mat", CENTRES, 70.0)
    out = tmp_path / "real.h5"
    flags = ("--min-length", "60", "--window", "60")
    assert _run("import", str(a), str(b), "--out", str(out), *flags) == 0
    table = capsys.readouterr().out
    assert "movie-track.mat #2" in table and "skipped b-track.mat chamber 2: 1 flies" in table
    seqs, meta = read_dataset(out)
    assert [s.arena.radius for s in seqs] == [R, R, 70.0] and meta["arena_radii"] == [R, 70.0]
    assert meta["import_summary"]["totals"]["dishes"] == 3
    assert seqs[1].origin == f"{a} chamber 2"
    np.testing.assert_allclose(seqs[1].perception, rec.perception[1], atol=1e-5)
    # a file of another frame rate is refused under --fps keep, naming both
    c = tmp_path / "c" / "fast-track.mat"
    c.parent.mkdir()
    mf.write_flytracker_track(c, chambers, v73=True)
    mf.write_flytracker_calibration(c.parent / "fast-calibration.mat", CENTRES, R, fps=60.0)
    x = tmp_path / "x.h5"
    assert _run("import", str(a), str(c), "--out", str(x), *flags, "--fps", "keep") == 2
    line = capsys.readouterr().err.rpartition("\r")[2]  # after the cleared progress bar
    assert line.count("\n") == 1 and "Traceback" not in line
    assert line.startswith(
        "flymimic flies import: error: files of different frame rates cannot share one dataset "
        "(movie-track.mat: 30 fps, fast-track.mat: 60 fps); give --fps"
    )
    assert not x.exists()
    _train_a_few_steps(out, tmp_path / "gru")


def _train_a_few_steps(data, run):
    """The documented way to train on an imported file: ``flies train`` with a recipe."""
    argv = ("--model", "srnn", "--profile", "tiny", "--train.steps", "2", "--train.threads", "1")
    assert _run("train", "--data", str(data), "--out", str(run), *argv) == 0
    assert (run / "checkpoints").is_dir()
