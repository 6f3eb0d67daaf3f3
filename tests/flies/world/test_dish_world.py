from __future__ import annotations

import math

import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.dish_world import DishWorld
from flymimic.flies.world.state import FlyState


def test_reset_is_seeded_not_global():
    w = DishWorld()
    a = w.reset(seed=5, n_arenas=8, n_flies=2)
    torch.manual_seed(123)  # global RNG must not matter
    b = DishWorld().reset(seed=5, n_arenas=8, n_flies=2)
    c = DishWorld().reset(seed=6, n_arenas=8, n_flies=2)
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_initial_flies_lie_in_the_dish_without_overlap():
    arena = Arena(radius=30.0)
    w = DishWorld(arena)
    w.reset(seed=0, n_arenas=64, n_flies=3)
    s = w.state
    assert isinstance(s, FlyState)
    assert (torch.hypot(s.x, s.y) <= arena.free_radius).all()
    d = torch.hypot(s.x[:, :, None] - s.x[:, None, :], s.y[:, :, None] - s.y[:, None, :])
    off = ~torch.eye(3, dtype=torch.bool)
    assert (d[:, off] >= w.body.major).all()
    assert ((s.ori >= -math.pi) & (s.ori < math.pi)).all()


def test_step_moves_all_flies_and_records_actual_actions():
    w = DishWorld(Arena(radius=65.0))
    x0 = w.reset(seed=1, n_arenas=16, n_flies=2)
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        y = torch.randn(16, 2, 9, generator=g, dtype=torch.float64) * 3
        y[..., 0] = y[..., 0].clamp(-3.0, 3.0)  # |d_ori| < π: no wrap in the record
        x = w.step(y)
        assert x.shape == (16, 2, 151)
        assert w.clipped is not None and w.actual_actions is not None
        free = ~w.clipped
        assert torch.allclose(w.actual_actions[free], y[free], atol=1e-10)
        assert (torch.hypot(w.state.x, w.state.y) <= w.arena.free_radius + 1e-9).all()
    assert not torch.equal(x, x0)
