"""The rollout GIF: a frame a step, the flies where the tracks put them."""

import numpy as np
from PIL import Image

from flymimic.flies.eval.video import rollout_frames, write_rollout_gif
from flymimic.flies.policies.reference import ReferenceActor
from tests.flies.eval.test_continuation import S, rec, run  # noqa: F401 - rec is a fixture


def test_the_gif_has_a_frame_a_step_and_the_frames_move(rec, tmp_path):  # noqa: F811
    c = run(ReferenceActor(), rec, samples=2, steps=8)
    gif = write_rollout_gif(c, tmp_path / "rollout.gif")
    with Image.open(gif) as im:
        assert im.n_frames == c.state.shape[3] == S + 8 + 1
    frames = rollout_frames(c)
    assert frames.dtype == np.uint8 and frames.shape[0] == S + 9
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0


def test_a_fly_is_drawn_where_its_track_is(rec):  # noqa: F811
    c = run(ReferenceActor(), rec, samples=1, steps=2)
    c.state[0, 0, :, :, :] = c.state[0, 0, :1, :1, :]  # every fly at fly 0's first state
    c.state[0, 0, :, :, 0:2] = [40.0, 0.0]  # right of the centre, on the x axis
    c.truth[:] = np.nan  # no ghosts
    frame = rollout_frames(c)[-1].astype(int)
    coloured = frame.max(axis=-1) - frame.min(axis=-1) > 60  # the flies; the dish is grey
    rows, cols = np.nonzero(coloured)
    assert len(cols) > 0
    assert cols.mean() > frame.shape[1] * 0.6  # right half of the image
    assert abs(rows.mean() - frame.shape[0] * 0.53) < frame.shape[0] * 0.1  # at mid height
