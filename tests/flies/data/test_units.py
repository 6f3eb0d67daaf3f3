"""Dishes of different scales and frame rates share one dataset after conversion to common
units: lengths scaled, frames resampled (exact for an integer ratio, linear otherwise), gaps
kept, and what cannot be converted refused by name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flymimic.flies.data.dataset import read_dataset
from flymimic.flies.data.formats import TrackFormatError, Tracks
from flymimic.flies.data.units import Units, convert_dishes, resample
from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.arena import Arena
from tests.flies.data import matlab_fixtures as mf
from tests.flies.data.test_real_layouts import CENTRES, R, _run, image_rows

LENGTHS = [0, 1, 3, 5, 7, 8]  # x, y, wing lengths, body axes


@pytest.fixture(scope="module")
def rec():
    return simulate(n_arenas=2, n_steps=70, seed=5, arena=Arena(radius=R))


def _tracks(state, radius=65.0, ppm=8.0, fps=30.0, source="a.mat") -> Tracks:
    return Tracks(state, Arena(radius=radius, ppm=ppm, fps=fps), source)


def _turning_fly(T: int) -> np.ndarray:
    """One fly moving 0.5 px/frame along x, turning 0.1 rad/frame through +-pi."""
    s = np.zeros((1, T, 9))
    s[0, :, 0] = 0.5 * np.arange(T)
    s[0, :, 2] = (3.0 + 0.1 * np.arange(T) + math.pi) % (2 * math.pi) - math.pi
    s[0, :, [3, 5, 7, 8]] = np.array([[4.0], [4.0], [10.0], [4.0]])
    return s


def test_an_integer_ratio_keeps_every_other_frame_exactly_and_gaps_stay_gaps():
    s = np.random.default_rng(0).normal(size=(2, 41, 9))
    s[:, 7] = np.nan  # a dropped frame: not smeared onto the kept ones beside it
    s[:, 10] = np.nan  # a kept frame: stays the gap it is
    out = resample(s, 60.0, 30.0)
    assert out.shape == (2, 21, 9)
    assert np.isnan(out[:, 5]).all()
    kept = [k for k in range(21) if k != 5]
    np.testing.assert_array_equal(out[:, kept], s[:, ::2][:, kept])


def test_a_fractional_ratio_interpolates_motion_and_heading_the_short_way():
    s = _turning_fly(51)
    out = resample(s, 50.0, 30.0)  # a frame every 5/3 source frames
    u = np.arange(out.shape[1]) * 5 / 3
    np.testing.assert_allclose(out[0, :, 0], 0.5 * u, atol=1e-12)
    heading = 3.0 + 0.1 * u
    d = (out[0, :, 2] - heading + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(d, 0, atol=1e-12)  # the long way round would be off by ~pi
    assert (out[0, :, 2] >= -math.pi).all() and (out[0, :, 2] < math.pi).all()
    s[0, 11] = np.nan
    gapped = resample(s, 50.0, 30.0)
    assert np.isnan(gapped[0, 7]).all()  # u = 11.67 lies between frame 11 (a gap) and 12
    assert np.isfinite(gapped[0, [5, 6, 8]]).all()  # u = 8.33, 10, 13.33


def test_paper_scale_puts_the_median_dish_at_65_px_and_keeps_physical_sizes():
    s = _turning_fly(31)
    big = s.copy()
    big[..., LENGTHS] *= 2  # the same fly filmed at twice the px/mm
    a = _tracks(s, radius=65.0, ppm=8.0)
    b = _tracks(big, radius=130.0, ppm=16.0, source="b.mat")
    c = _tracks(s.copy(), radius=80.0, ppm=8.0, source="c.mat")
    out = convert_dishes([a, b, c], Units())
    assert [t.arena.radius for t in out] == pytest.approx([65.0, 65.0, 80.0])
    assert {t.arena.ppm for t in out} == {8.0}
    np.testing.assert_allclose(out[1].state, s, atol=1e-12)
    assert out[1].report["scale"] == 0.5 and out[1].report["fps_from"] == 30.0
    half = convert_dishes([a, b], Units(scale=4.0))
    assert [t.arena.radius for t in half] == pytest.approx([32.5, 32.5])
    np.testing.assert_allclose(half[0].state[..., LENGTHS], s[..., LENGTHS] / 2)
    np.testing.assert_array_equal(half[0].state[..., [2, 4, 6]], s[..., [2, 4, 6]])


def test_what_cannot_be_converted_is_refused_naming_the_files():
    s = _turning_fly(31)
    a, slow = _tracks(s), _tracks(s, fps=15.0, source="slow.mat")
    with pytest.raises(
        TrackFormatError, match=r"slow.mat: recorded at 15 fps, slower than --fps 30"
    ):
        convert_dishes([a, slow], Units())
    unknown = _tracks(s, ppm=None, source="nocal.mat")
    with pytest.raises(TrackFormatError, match=r"a.mat: 8 px/mm, nocal.mat: unknown px/mm"):
        convert_dishes([a, unknown], Units())
    with pytest.raises(TrackFormatError, match=r"nocal.mat give no px/mm"):
        convert_dishes([unknown], Units(scale=10.0))
    with pytest.raises(TrackFormatError, match=r"a.mat: 30 fps, slow.mat: 15 fps\); give --fps"):
        convert_dishes([a, slow], Units(fps="keep"))
    # without any px/mm the dishes share one unknown scale: one factor for all
    out = convert_dishes([unknown, _tracks(s, radius=85.0, ppm=None)], Units())
    assert [t.report["scale"] for t in out] == pytest.approx([65 / 75] * 2)


def _sixty_fps(rows: np.ndarray) -> np.ndarray:
    """Image rows [F, T, 9] at twice the rate: the frames, and the midpoints between them."""
    F, T, _ = rows.shape
    out = np.empty((F, 2 * T - 1, 9))
    out[:, ::2] = rows
    mid = (rows[:, 1:] + rows[:, :-1]) / 2
    for k in (2, 4, 6):
        d = (rows[:, 1:, k] - rows[:, :-1, k] + math.pi) % (2 * math.pi) - math.pi
        mid[..., k] = rows[:, :-1, k] + d / 2
    out[:, 1::2] = mid
    return out


def test_two_files_of_different_dish_size_and_rate_import_into_one_dataset(tmp_path, rec, capsys):
    """File a: 30 fps, 8 px/mm. File b: the same flies at 60 fps and 16 px/mm (its dish 130 px
    across in its own pixels). After import b's dishes equal a's: same radius, same states,
    perceptions and actions, so walls and speeds mean the same in both."""
    chambers = [image_rows(rec.state[k], CENTRES[k]) for k in range(2)]
    a = tmp_path / "a-track.mat"
    mf.write_flytracker_track(a, chambers, v73=True)
    mf.write_flytracker_calibration(tmp_path / "a-calibration.mat", CENTRES, R)
    big = [
        _sixty_fps(image_rows(rec.state[k] * _scale(2.0), (2 * x, 2 * y)))
        for k, (x, y) in enumerate(CENTRES)
    ]
    b = tmp_path / "b-track.mat"
    mf.write_flytracker_track(b, big, v73=False)
    centres_b = [(2 * x, 2 * y) for x, y in CENTRES]
    mf.write_flytracker_calibration(
        tmp_path / "b-calibration.mat", centres_b, 2 * R, ppm=16.0, fps=60.0
    )
    out = tmp_path / "mixed.h5"
    assert (
        _run("import", str(a), str(b), "--out", str(out), "--min-length", "60", "--window", "60")
        == 0
    )
    table = capsys.readouterr().out
    assert "units: 8 px/mm, 30 fps" in table
    assert "b-track.mat: lengths x0.5, resampled 60 -> 30 fps" in table
    seqs, meta = read_dataset(out)
    assert len(seqs) == 4 and {s.arena.radius for s in seqs} == {R} and meta["fps"] == 30.0
    for k in range(2):
        np.testing.assert_allclose(seqs[2 + k].state, seqs[k].state, atol=1e-9)
        np.testing.assert_allclose(seqs[2 + k].perception, rec.perception[k], atol=1e-5)
        np.testing.assert_allclose(seqs[2 + k].action, rec.action[k], atol=1e-6)
    for bad, msg in (("--fps", "fast"), ("--px-per-mm", "0")):
        assert _run("import", str(a), "--out", str(tmp_path / "x.h5"), bad, msg) == 2
        err = capsys.readouterr().err
        assert f"error: {bad}: expected a number > 0 or" in err and "Traceback" not in err


def _scale(s: float) -> np.ndarray:
    return np.array([s, s, 1, s, 1, s, 1, s, s])
