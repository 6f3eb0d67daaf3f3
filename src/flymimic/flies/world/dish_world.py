"""The world ζ: full state of B independent arenas x F flies, stepped by everyone's actions.

    x_t = perceive(state_t)                          [B, F, 151]
    state_{t+1} = confine(apply(state_t, y_t))       the wall stops a fly leaving the dish,
                                                     and flies stop at contact
    y_t^actual = encode(state_t, state_{t+1})        what the codec records

``reset`` draws the initial state c_f from a uniform prior over the permitted values
(paper, section 3.2): centres uniform over the free disc with no two bodies overlapping,
headings uniform, wings folded, body axes from ``body``. Randomness comes only from the
``torch.Generator`` the caller seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.codec import apply_actions_clipped, encode_actions
from flymimic.flies.world.perception import perceive
from flymimic.flies.world.state import FlyState


@dataclass(frozen=True)
class BodyPrior:
    """Initial wing and body values (pixels, radians); axes jittered uniformly by ±``jitter``."""

    major: float = 10.0
    minor: float = 4.0
    wing_len: float = 6.0
    wing_ang: float = 0.2
    jitter: float = 0.05


def _place_centres(
    B: int,
    F: int,
    arena: Arena,
    body: BodyPrior,
    generator: torch.Generator,
    dtype: torch.dtype,
    max_tries: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Centres (x, y) [B, F] uniform on the free disc, no two closer than a body length."""
    r_max = arena.free_radius - body.major / 2

    def draw(shape: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        r = r_max * torch.sqrt(torch.rand(shape, generator=generator, dtype=dtype))
        phi = 2 * math.pi * torch.rand(shape, generator=generator, dtype=dtype)
        return r * torch.cos(phi), r * torch.sin(phi)

    x, y = draw((B, F))
    not_self = ~torch.eye(F, dtype=torch.bool)
    for _ in range(max_tries):
        d = torch.hypot(x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :])
        # Arenas with any two centres closer than a body length are drawn again, whole.
        bad = ((d < body.major) & not_self).any(dim=2).any(dim=1, keepdim=True)
        if not bad.any():
            return x, y
        nx, ny = draw((B, F))
        x, y = torch.where(bad, nx, x), torch.where(bad, ny, y)
    raise ValueError(
        f"could not place {F} flies of length {body.major} without overlap in a dish "
        f"of radius {arena.radius} after {max_tries} tries"
    )


def sample_initial_state(
    n_arenas: int,
    n_flies: int,
    arena: Arena,
    generator: torch.Generator,
    body: BodyPrior | None = None,
    dtype: torch.dtype = torch.float64,
    max_tries: int = 100,
) -> FlyState:
    """Uniform initial state [B, F]; rejection-samples positions until bodies do not overlap."""
    body = BodyPrior() if body is None else body
    B, F = n_arenas, n_flies
    x, y = _place_centres(B, F, arena, body, generator, dtype, max_tries)
    ori = 2 * math.pi * torch.rand((B, F), generator=generator, dtype=dtype) - math.pi

    def jittered(v: float) -> torch.Tensor:
        u = 2 * torch.rand((B, F), generator=generator, dtype=dtype) - 1
        return v * (1 + body.jitter * u)

    wl = torch.full((B, F), body.wing_len, dtype=dtype)
    wa = torch.full((B, F), body.wing_ang, dtype=dtype)
    return FlyState(
        x=x,
        y=y,
        ori=ori,
        wing_l_len=wl,
        wing_l_ang=-wa,
        wing_r_len=wl.clone(),
        wing_r_ang=wa.clone(),
        major=jittered(body.major),
        minor=jittered(body.minor),
    )


class DishWorld:
    """Batched dish world. ``reset(seed, ...) -> x``; ``step(actions) -> x``.

    After each step ``actual_actions`` [B, F, 9] holds what the codec recorded and
    ``clipped`` [B, F] (bool) where the wall (or, with ``contact``, another fly) stopped a fly,
    so the requested action's density does not describe that step. ``contact``: flies do not
    pass through one another (:mod:`flymimic.flies.world.contact`).
    """

    def __init__(
        self,
        arena: Arena | None = None,
        vision: str = "inverse",
        body: BodyPrior | None = None,
        dtype: torch.dtype = torch.float64,
        contact: bool = True,
    ) -> None:
        self.arena = Arena() if arena is None else arena
        self.vision = vision
        self.body = BodyPrior() if body is None else body
        self.dtype = dtype
        self.contact = contact
        self.state: FlyState | None = None
        self.actual_actions: torch.Tensor | None = None
        self.clipped: torch.Tensor | None = None
        self.generator = torch.Generator()

    def reset(
        self,
        seed: int,
        n_arenas: int = 1,
        n_flies: int = 2,
        state: FlyState | None = None,
    ) -> torch.Tensor:
        """Start ``n_arenas`` dishes of ``n_flies`` (or from ``state``); returns x [B, F, 151]."""
        self.generator = torch.Generator().manual_seed(int(seed))
        if state is None:
            state = sample_initial_state(
                n_arenas, n_flies, self.arena, self.generator, self.body, self.dtype
            )
        self.state = state.to(self.dtype)
        self.actual_actions = None
        self.clipped = torch.zeros(self.state.shape, dtype=torch.bool)
        return self.perceive()

    def perceive(self) -> torch.Tensor:
        """x [B, F, 151] of the current state."""
        if self.state is None:
            raise RuntimeError("call reset() before perceive()/step()")
        return perceive(self.state, self.arena, self.vision)

    def step(self, actions: torch.Tensor) -> torch.Tensor:
        """Apply ``actions`` [B, F, 9] to every fly at once; returns the new x [B, F, 151]."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        nxt, clipped = apply_actions_clipped(self.state, actions, self.arena, self.contact)
        self.actual_actions = encode_actions(self.state, nxt)
        self.clipped = clipped
        self.state = nxt
        return self.perceive()
