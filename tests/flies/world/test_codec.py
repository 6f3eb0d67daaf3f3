from __future__ import annotations

import math

import pytest
import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.codec import apply_actions, apply_actions_clipped, encode_actions
from flymimic.flies.world.state import STATE_FIELDS, FlyState, wrap_angle
from tests.flies.fly_states import make_state, random_state


def _random_track(g: torch.Generator, B: int, F: int, T: int) -> list[FlyState]:
    """A random walk whose heading often crosses ±π; no arena (the codec alone)."""
    s = random_state(g, B, F)
    track = [s]
    for _ in range(T):
        step = torch.randn(B, F, 9, generator=g, dtype=torch.float64)
        step[..., 0] *= 1.5  # big turns: many wrap-arounds
        nxt = FlyState.from_stacked(s.stack() + step)
        nxt = nxt.replace(ori=wrap_angle(nxt.ori))
        track.append(nxt)
        s = nxt
    return track


def test_encode_then_apply_reproduces_random_tracks_across_wraparound():
    g = torch.Generator().manual_seed(0)
    track = _random_track(g, 8, 3, 50)
    crossings = 0
    for s, nxt in zip(track[:-1], track[1:], strict=True):
        y = encode_actions(s, nxt)
        rebuilt = apply_actions(s, y)
        for name in STATE_FIELDS:
            assert torch.allclose(getattr(rebuilt, name), getattr(nxt, name), atol=1e-12), name
        crossings += int(
            ((s.ori > 2.5) & (nxt.ori < -2.5) | (s.ori < -2.5) & (nxt.ori > 2.5)).sum()
        )
    assert crossings > 10


def test_apply_then_encode_returns_the_action():
    g = torch.Generator().manual_seed(1)
    s = random_state(g, 16, 2)
    y = torch.randn(16, 2, 9, generator=g, dtype=torch.float64)
    y[..., 0] = (torch.rand(16, 2, generator=g, dtype=torch.float64) * 2 - 1) * (math.pi - 1e-6)
    s.ori[0, 0] = math.pi - 1e-3  # turning across the ±π seam
    y[0, 0, 0] = 0.5
    assert torch.allclose(encode_actions(s, apply_actions(s, y)), y, atol=1e-12)


def test_unwrapped_input_angles_give_wrapped_turns():
    s = make_state([dict(ori=3.1)])
    nxt = make_state([dict(ori=3.1 + 0.2 - 2 * math.pi)])
    assert encode_actions(s, nxt)[0, 0, 0].item() == pytest.approx(0.2)


def test_motion_is_measured_in_the_new_frame():
    # Turn 90° left, then move 1 px "forward" in the new frame: the fly ends up at +y.
    s = make_state([dict(ori=0.0)])
    y = torch.zeros(1, 1, 9, dtype=torch.float64)
    y[0, 0, 0], y[0, 0, 1] = math.pi / 2, 1.0
    nxt = apply_actions(s, y)
    assert (nxt.x.item(), nxt.y.item()) == pytest.approx((0.0, 1.0), abs=1e-12)
    # lateral is positive to the fly's left
    y = torch.zeros(1, 1, 9, dtype=torch.float64)
    y[0, 0, 2] = 1.0
    nxt = apply_actions(s, y)
    assert (nxt.x.item(), nxt.y.item()) == pytest.approx((0.0, 1.0), abs=1e-12)


def test_wall_stops_a_fly_and_codec_records_actual_motion():
    arena = Arena(radius=65.0, margin=1.0)
    s = make_state([dict(x=60.0, ori=0.0), dict(x=-10.0, ori=0.0)])
    y = torch.zeros(1, 2, 9, dtype=torch.float64)
    y[0, :, 1] = 10.0
    nxt, clipped = apply_actions_clipped(s, y, arena)
    assert clipped.tolist() == [[True, False]]
    assert nxt.x[0, 0].item() == pytest.approx(64.0)  # stopped at R - margin
    assert nxt.x[0, 1].item() == pytest.approx(0.0)
    actual = encode_actions(s, nxt)
    assert actual[0, 0, 1].item() == pytest.approx(4.0)
    assert torch.equal(actual[0, 1], y[0, 1])


def test_wall_stop_keeps_the_direction_of_travel():
    arena = Arena(radius=65.0, margin=0.0)
    s = make_state([dict(x=50.0, y=20.0, ori=0.3)])
    y = torch.zeros(1, 1, 9, dtype=torch.float64)
    y[0, 0, 1] = 30.0
    nxt, clipped = apply_actions_clipped(s, y, arena)
    assert clipped.item()
    assert math.hypot(nxt.x.item(), nxt.y.item()) == pytest.approx(65.0)
    heading = math.atan2(nxt.y.item() - 20.0, nxt.x.item() - 50.0)
    assert heading == pytest.approx(0.3)


def test_fly_outside_the_dish_is_pulled_back_radially():
    arena = Arena(radius=65.0, margin=1.0)
    s = make_state([dict(x=0.0, y=70.0)])
    nxt, clipped = apply_actions_clipped(s, torch.zeros(1, 1, 9, dtype=torch.float64), arena)
    assert clipped.item() and (nxt.x.item(), nxt.y.item()) == pytest.approx((0.0, 64.0))


def test_actions_of_wrong_shape_are_refused():
    s = make_state([{}])
    with pytest.raises(ValueError, match=r"\[B, F, 9\]"):
        apply_actions(s, torch.zeros(1, 1, 8))
