"""Bad flies data is refused when read, by file and dataset path (and where a bad number sits);
bad simulation parameters by name; non-finite tracks are gaps or refused, never NaN results."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from flymimic.common.config import ConfigError
from flymimic.flies.data.dataset import (
    read_dataset,
    read_meta,
    read_windows,
    sequences_from_recording,
    sequences_from_tracks,
    window_shapes,
    write_dataset,
)
from flymimic.flies.data.formats import TrackFormatError, Tracks, load_tracks, write_flytracker
from flymimic.flies.eval.evaluate import finite_json
from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.arena import Arena


@pytest.fixture(scope="module")
def recording():
    return simulate(3, 40, seed=1)


@pytest.fixture(scope="module")
def good(tmp_path_factory, recording):
    path = tmp_path_factory.mktemp("flies") / "good.h5"
    write_dataset(path, sequences_from_recording(recording), recording.meta, window=20)
    return path


def _set(name, value, index=(0, 1, 2)):
    def edit(h):
        a = h[name][()]
        a[index] = value
        h[name][...] = a

    return edit


BAD_FILES = [
    ("no /seq", lambda h: h.__delitem__("seq"), read_dataset, r"/seq: missing"),
    (
        "no perception",
        lambda h: h["seq/000001"].__delitem__("perception"),
        read_dataset,
        r"/seq/000001/perception: missing",
    ),
    (
        "no windows/test",
        lambda h: h["windows"].__delitem__("test"),
        lambda p: read_windows(p, "test"),
        r"/windows/test: missing",
    ),
    (
        "no windows",
        lambda h: h.__delitem__("windows"),
        lambda p: read_windows(p, "train"),
        r"/windows: missing",
    ),
    (
        "no windows/val, shapes",
        lambda h: h["windows"].__delitem__("val"),
        window_shapes,
        r"/windows/val: missing",
    ),
    (
        "bad meta",
        lambda h: h.attrs.__setitem__("meta", "{oops"),
        read_meta,
        r"attribute 'meta' is not valid JSON",
    ),
    ("not ours", lambda h: h.attrs.__delitem__("format"), read_meta, r"not a flymimic flies"),
    (
        "NaN label",
        _set("seq/000000/action", np.nan),
        read_dataset,
        r"/seq/000000/action: expected finite numbers, got nan at index \[0, 1, 2\]",
    ),
    (
        "inf perception",
        _set("seq/000002/perception", -np.inf, (1, 3, 4)),
        read_dataset,
        r"/seq/000002/perception: expected finite numbers, got -inf at index \[1, 3, 4\]",
    ),
    (
        "NaN state",
        _set("seq/000000/state", np.nan),
        read_dataset,
        r"/seq/000000/state: expected finite numbers, got nan",
    ),
    (
        "inf window label",
        _set("windows/train", np.inf, (0, 5, 155)),
        lambda p: read_windows(p, "train"),
        r"/windows/train: expected finite numbers, got inf at index \[0, 5, 155\]",
    ),
]


@pytest.mark.parametrize(
    ("edit", "read", "message"), [b[1:] for b in BAD_FILES], ids=[b[0] for b in BAD_FILES]
)
def test_a_bad_dataset_is_refused_by_file_and_path(tmp_path, good, edit, read, message):
    path = tmp_path / "bad.h5"
    shutil.copy(good, path)
    with h5py.File(path, "r+") as h:
        edit(h)
    with pytest.raises(ConfigError, match=rf"^{path}: {message}"):
        read(path)


def test_a_file_that_is_not_hdf5_is_refused_by_name(tmp_path):
    path = tmp_path / "cut.h5"
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 10)  # a write cut off
    with pytest.raises(ConfigError, match=rf"^{path}: not a readable HDF5 file"):
        read_meta(path)


def test_sequences_with_non_finite_values_are_not_written(tmp_path, recording):
    seqs = sequences_from_recording(recording)
    seqs[1].action[0, 4, 3] = np.nan
    path = tmp_path / "out.h5"
    with pytest.raises(ConfigError, match=r"sequence 1 action: .*nan at index \[0, 4, 3\]"):
        write_dataset(path, seqs, recording.meta, window=20)
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary one


BAD_SIMULATIONS = [
    ({"n_arenas": 0}, r"n_arenas: expected an integer >= 1, got 0"),
    ({"n_steps": -5}, r"n_steps: expected an integer >= 1, got -5"),
    ({"n_flies": 0}, r"n_flies: expected an integer >= 1, got 0"),
    ({"n_steps": 2.5}, r"n_steps: expected an integer >= 1, got 2.5"),
    ({"seed": -1}, r"seed: expected an integer >= 0, got -1"),
    ({"behaviour": "sleepy"}, r"behaviour 'sleepy' is neither a preset"),
]


@pytest.mark.parametrize(
    ("change", "message"), BAD_SIMULATIONS, ids=[str(b[0]) for b in BAD_SIMULATIONS]
)
def test_bad_simulation_parameters_are_refused_by_name(change, message):
    with pytest.raises(ValueError, match=message):
        simulate(**{"n_arenas": 1, "n_steps": 3, **change})


def test_a_negative_arena_radius_is_refused_by_name():
    with pytest.raises(ValueError, match=r"Arena.radius must be > 0, got -3"):
        simulate(1, 3, arena=Arena(radius=-3))


def _flytracker(tmp_path, recording, edit):
    state = recording.state[0].copy()
    edit(state)
    path = tmp_path / "dish-track.mat"
    write_flytracker(path, Tracks(state, Arena(), "sim"), cx=100.0, cy=100.0)
    return path


def test_an_infinite_flytracker_value_is_a_gap_not_a_nan_dish(tmp_path, recording):
    def one_inf(state):
        state[0, 7, 0] = np.inf

    tracks = load_tracks(_flytracker(tmp_path, recording, one_inf))
    assert np.isfinite(tracks.arena.radius) and tracks.report["infinite_values"] == 1
    seqs, report = sequences_from_tracks(tracks, arena_id=0)
    assert report["interpolated_frames"] == 1 and len(seqs) == 1
    assert all(np.isfinite(s.perception).all() and np.isfinite(s.action).all() for s in seqs)


def test_a_track_file_with_no_finite_position_is_refused_by_name(tmp_path, recording):
    def untracked(state):
        state[..., :2] = np.nan

    path = _flytracker(tmp_path, recording, untracked)
    with pytest.raises(TrackFormatError, match=rf"^{path}: no fly has a finite position"):
        load_tracks(path)


def test_metrics_with_non_finite_numbers_are_valid_json_and_say_which():
    result = finite_json({"models": {"m": {"nll": float("nan"), "l1": [1.0, np.float64(np.inf)]}}})
    assert result["models"]["m"] == {"nll": None, "l1": [1.0, None]}
    assert result["non_finite"] == ["models.m.nll", "models.m.l1[1]"]
    json.dumps(result, allow_nan=False)
