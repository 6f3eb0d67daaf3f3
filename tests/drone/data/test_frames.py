import torch

from flymimic.drone.data.frames import resize_frames

H, W = 64, 96


def test_a_constant_frame_resizes_to_the_same_constant():
    r = resize_frames(torch.full((1, 2 * H, 2 * W, 3), 7.0), H, W)
    assert r.shape == (1, H, W, 3) and torch.allclose(r, torch.tensor(7.0))


def test_frames_at_the_head_size_are_returned_unchanged():
    frames = torch.zeros((2, H, W, 3), dtype=torch.uint8)
    assert resize_frames(frames, H, W) is frames
