"""Flies stop at contact: known contact times, no passing through, overlapping pairs may only
part, other steps untouched, and the codec still the exact inverse of the step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flymimic.flies.reference.simulate import simulate
from flymimic.flies.world.arena import Arena
from flymimic.flies.world.codec import apply_actions, apply_actions_clipped, encode_actions
from flymimic.flies.world.contact import stop_at_contact
from tests.flies.fly_states import make_state, random_state

T = torch.tensor


def _pair(x0, x1, minor=(4.0, 4.0)):
    """Two flies on the x axis moving from ``x0`` to ``x1``."""
    z = torch.zeros(1, 2, dtype=torch.float64)
    m = T([minor], dtype=torch.float64)
    return stop_at_contact(T([x0], dtype=torch.float64), z, T([x1], dtype=torch.float64), z, m)


def test_a_head_on_pair_stops_at_the_moment_of_contact():
    x, _, stopped = _pair([-5.0, 5.0], [-1.0, 1.0])  # 10 px apart, closing 8 px: touch at s 0.75
    np.testing.assert_allclose(x.numpy(), [[-2.0, 2.0]], atol=1e-12)
    assert stopped.all()
    x, _, stopped = _pair([-5.0, 5.0], [-3.0, 5.0], minor=(4.0, 6.0))  # r = 5: never touches
    np.testing.assert_array_equal(x.numpy(), [[-3.0, 5.0]])
    assert not stopped.any()


def test_flies_do_not_pass_through_each_other():
    x, _, stopped = _pair([-5.0, 5.0], [7.0, -7.0])  # both ends 14 px apart: crossed mid-step
    np.testing.assert_allclose(x.numpy(), [[-2.0, 2.0]], atol=1e-12)  # s = 3/12
    assert stopped.all()


def test_an_overlapping_pair_may_part_but_not_close():
    x, _, stopped = _pair([-1.0, 1.0], [-2.0, 2.0])  # 2 px apart (r 4): parting is allowed
    np.testing.assert_array_equal(x.numpy(), [[-2.0, 2.0]])
    assert not stopped.any()
    x, _, stopped = _pair([-1.0, 1.0], [-0.5, 1.0])
    np.testing.assert_array_equal(x.numpy(), [[-1.0, 1.0]])
    assert stopped[0, 0]


def test_far_apart_flies_step_exactly_as_without_the_rule_and_the_codec_inverts_every_step():
    g = torch.Generator().manual_seed(3)
    state = random_state(g, 64, 3)
    y = 3 * torch.randn(64, 3, 9, generator=g, dtype=torch.float64)
    y[..., 0] *= 0.3  # turns within (-pi, pi): the codec returns d_ori wrapped
    y[..., 3:] *= 0.1
    plain, _ = apply_actions_clipped(state, y, Arena(), contact=False)
    nxt, clipped = apply_actions_clipped(state, y, Arena(), contact=True)
    free = ~clipped
    np.testing.assert_array_equal(nxt.stack()[free].numpy(), plain.stack()[free].numpy())
    assert clipped.any()  # some of 64 x 3 random flies meet
    executed = encode_actions(state, nxt)
    again = apply_actions(state, executed, Arena())  # the executed action replays the step
    np.testing.assert_allclose(again.stack().numpy(), nxt.stack().numpy(), atol=1e-9)
    np.testing.assert_allclose(executed[free].numpy(), y[free].numpy(), atol=1e-9)


@pytest.mark.slow
def test_simulated_flies_never_overlap_by_more_than_a_widening_body():
    """The reference world: 4 dishes x 600 steps. A body that widens at contact overlaps by at
    most its widening (well under 0.5 px); without the rule flies cross each other."""
    s = simulate(4, 600, seed=0).state
    d = np.hypot(s[:, 0, :, 0] - s[:, 1, :, 0], s[:, 0, :, 1] - s[:, 1, :, 1])
    r = (s[:, 0, :, 8] + s[:, 1, :, 8]) / 2
    assert (d > r - 0.5).all()


def test_a_stopped_fly_still_turns_and_moves_its_wings_as_asked():
    s = make_state([{"x": -2.5}, {"x": 2.5, "ori": 3.0}])
    y = torch.zeros(1, 2, 9, dtype=torch.float64)
    y[0, 0, :3] = T([0.3, 2.0, 0.0])  # turn, then 2 px forward: into the other fly
    y[0, 0, 4] = -0.1
    nxt, clipped = apply_actions_clipped(s, y, Arena(), contact=True)
    assert clipped[0, 0] and float(nxt.ori[0, 0]) == pytest.approx(0.3)
    assert float(nxt.wing_l_ang[0, 0]) == pytest.approx(-0.3)
    gap = torch.hypot(nxt.x[0, 1] - nxt.x[0, 0], nxt.y[0, 1] - nxt.y[0, 0])
    assert float(gap) == pytest.approx(4.0)  # touching: (4 + 4) / 2
