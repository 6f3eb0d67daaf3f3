import numpy as np
from PIL import Image

from flymimic.drone.learn.task import ResizedFrameReader


def test_a_cached_frame_reads_the_same_the_first_time_as_every_time_after(tmp_path):
    # The first read used to return the exact resize and later ones the cached float16, so a
    # training's numbers depended on whether its process had read the frames before.
    path = tmp_path / "frame.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)).save(
        path
    )
    exact = ResizedFrameReader(36, 64)(path)
    first = ResizedFrameReader(36, 64, cache=True)(path)
    again = ResizedFrameReader(36, 64, cache=True)(path)  # another reader, the same process's cache
    assert first.dtype == again.dtype == np.float32
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(
        first, exact
    )  # rounded: a bilinear resize leaves fractions of a level
    np.testing.assert_allclose(first, exact, atol=0.0625)  # float16 spacing is 0.125 near 255
