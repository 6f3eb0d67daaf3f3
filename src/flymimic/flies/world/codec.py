r"""Action codec: the 9 deltas y_{t,f} of the paper (section 3.1) and their inverse.

    y = (d_ori, fwd, lat, d_wing_l_len, d_wing_l_ang, d_wing_r_len, d_wing_r_ang,
         d_major, d_minor)

    d_ori      = wrap(ori' - ori)                        in [-π, π)
    fwd        =  Δx cos ori' + Δy sin ori'             (Δx, Δy: centre displacement)
    lat        = -Δx sin ori' + Δy cos ori'
    d_*        = value' - value                          (wings, body axes)

Motion is measured in the fly's *new* frame, after it turned in place by d_ori (the paper:
"with respect to the fly's new orientation"); lateral is positive to the fly's left.
:func:`apply_actions` inverts it exactly, then (given an arena) stops a fly at the wall and,
with ``contact``, flies at contact (:mod:`flymimic.flies.world.contact`), so
``encode_actions(s, apply_actions(s, y, arena))`` is the motion that actually happened.
"""

from __future__ import annotations

import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.contact import stop_at_contact
from flymimic.flies.world.state import FlyState, wrap_angle

N_ACTION = 9
ACTION_NAMES: tuple[str, ...] = (
    "d_ori",
    "fwd",
    "lat",
    "d_wing_l_len",
    "d_wing_l_ang",
    "d_wing_r_len",
    "d_wing_r_ang",
    "d_major",
    "d_minor",
)
_DELTA_FIELDS = ("wing_l_len", "wing_l_ang", "wing_r_len", "wing_r_ang", "major", "minor")


def encode_actions(state: FlyState, next_state: FlyState) -> torch.Tensor:
    """The action that takes ``state`` to ``next_state``: fields [B, F] -> y [B, F, 9]."""
    d_ori = wrap_angle(next_state.ori - state.ori)
    c, s = torch.cos(next_state.ori), torch.sin(next_state.ori)
    dx, dy = next_state.x - state.x, next_state.y - state.y
    fwd = dx * c + dy * s
    lat = -dx * s + dy * c
    deltas = [getattr(next_state, n) - getattr(state, n) for n in _DELTA_FIELDS]
    return torch.stack([d_ori, fwd, lat, *deltas], dim=-1)


def apply_actions_clipped(
    state: FlyState, actions: torch.Tensor, arena: Arena | None = None, contact: bool = False
) -> tuple[FlyState, torch.Tensor]:
    """:func:`apply_actions` that also returns where the wall (or, with ``contact``, another
    fly) stopped a fly, bool [B, F]."""
    if actions.shape[-1] != N_ACTION or actions.shape[:-1] != state.shape:
        raise ValueError(
            f"actions must be [B, F, 9] = {(*state.shape, N_ACTION)}, got {tuple(actions.shape)}"
        )
    actions = actions.to(state.dtype)
    ori = wrap_angle(state.ori + actions[..., 0])
    c, s = torch.cos(ori), torch.sin(ori)
    fwd, lat = actions[..., 1], actions[..., 2]
    x = state.x + fwd * c - lat * s
    y = state.y + fwd * s + lat * c
    if arena is None:
        clipped = torch.zeros_like(x, dtype=torch.bool)
    else:
        x, y, clipped = arena.confine(state.x, state.y, x, y)
    others = {n: getattr(state, n) + actions[..., 3 + i] for i, n in enumerate(_DELTA_FIELDS)}
    if contact:  # the bodies as they end the step
        minor = torch.maximum(state.minor, others["minor"])
        x, y, stopped = stop_at_contact(state.x, state.y, x, y, minor)
        clipped = clipped | stopped
    return FlyState(x=x, y=y, ori=ori, **others), clipped


def apply_actions(state: FlyState, actions: torch.Tensor, arena: Arena | None = None) -> FlyState:
    """Next state after ``actions`` [B, F, 9]; with ``arena`` the wall stops flies leaving it.

    Inside the dish, ``encode_actions(state, apply_actions(state, y))`` returns ``y`` (with
    ``d_ori`` wrapped into [-π, π)).
    """
    return apply_actions_clipped(state, actions, arena)[0]
