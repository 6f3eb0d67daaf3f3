import colorsys

import numpy as np
import pytest
import torch

from flymimic.drone.data.augment import (
    PhotometricConfig,
    SequenceParams,
    augment_batch,
    augment_sequence,
    photometric,
)

NO_NOISE = PhotometricConfig(noise_std=0.0)


def sequence(t: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    frame = rng.integers(20, 200, (12, 16, 3), dtype=np.uint8)
    return np.stack([frame] * t)


def test_parameters_fixed_within_a_sequence():
    x = sequence()  # four identical frames
    out, _ = augment_sequence(x, seed=1, config=NO_NOISE)
    for t in range(1, 4):
        assert torch.equal(out[t], out[0])  # same frame in, same frame out: one set of parameters


def test_parameters_differ_across_sequences_and_are_seeded():
    draws = [augment_sequence(sequence(), seed=s, config=NO_NOISE) for s in range(5)]
    params = [p for _, p in draws]
    assert len({(p.brightness, p.contrast, p.saturation) for p in params}) == 5
    again, p0 = augment_sequence(sequence(), seed=0, config=NO_NOISE)
    assert p0 == params[0] and torch.equal(again, draws[0][0])


def test_ranges_respected():
    rng = np.random.default_rng(0)
    ps = [SequenceParams.draw(rng) for _ in range(2000)]
    b, c, s = (
        np.array([getattr(p, k) for p in ps]) for k in ("brightness", "contrast", "saturation")
    )
    assert 0.0 <= b.min() and b.max() <= 0.4 and b.min() < 0.02 and b.max() > 0.38
    assert 0.6 <= c.min() and c.max() <= 1.4 and c.min() < 0.62 and c.max() > 1.38
    assert 0.6 <= s.min() and s.max() <= 1.4 and s.min() < 0.62 and s.max() > 1.38


def test_noise_is_fresh_per_frame_with_sigma_0_05():
    x = np.full((3, 64, 64, 3), 128, np.uint8)
    cfg = PhotometricConfig(brightness=(0, 0), contrast=(1, 1), saturation=(1, 1))
    out, _ = augment_sequence(x, seed=2, config=cfg)
    noise = out / 255.0 - 128 / 255.0
    assert abs(float(noise.std()) - 0.05) < 0.002 and abs(float(noise.mean())) < 0.002
    assert not torch.allclose(noise[0], noise[1])


def test_brightness_and_contrast_match_their_definitions():
    frame = torch.rand(1, 8, 8, 3) * 0.5
    out = photometric(frame, 0.2, 1.0, 1.0)
    assert torch.allclose(out, frame + 0.2)
    out = photometric(frame, 0.0, 1.3, 1.0)
    mean = frame.mean(dim=(1, 2), keepdim=True)
    assert torch.allclose(out, (mean + 1.3 * (frame - mean)).clamp(0, 1), atol=1e-6)


@pytest.mark.parametrize("factor", [0.6, 1.0, 1.4])
def test_saturation_scales_hsv_saturation(factor):
    rng = np.random.default_rng(3)
    pixels = rng.uniform(0, 1, (50, 3)).astype(np.float32)
    out = (
        photometric(torch.from_numpy(pixels).reshape(1, 50, 1, 3), 0.0, 1.0, factor)
        .reshape(50, 3)
        .numpy()
    )
    for p, q in zip(pixels, out, strict=True):
        h, s, v = colorsys.rgb_to_hsv(*p)
        want = colorsys.hsv_to_rgb(h, min(s * factor, 1.0), v)
        np.testing.assert_allclose(q, want, atol=1e-5)


def test_batch_equals_per_sequence():
    x = torch.from_numpy(np.stack([sequence(3, 0), sequence(3, 1)]))
    batch = augment_batch(x, [(7, 0), (7, 1)])
    for b in range(2):
        assert torch.equal(batch[b], augment_sequence(x[b], (7, b))[0])
