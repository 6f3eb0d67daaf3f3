r"""Closed-loop continuation: the factored multi-agent rollout of the paper's section 3.2.

Seed with the true first S steps, then let every fly act from its own samples:

    seed:      condition each fly's policy on (x_{0:S-1}, y_{0:S-1}) of the data
               (VRNN-PI: filter the latent state through q with an SMC particle cloud of M
               particles and resample it by the final weights, so each of the M continuations
               starts from one posterior draw; srnn and Gaussian zoo models: run the recurrence
               on the true inputs, their state is deterministic given the data)
    for t = S .. S+T-1, for every fly f of every arena at once:
               x_{t,f} = ζ(state_t)                 the world perceives (DishWorld)
               y_{t,f} ~ π(· | x_{≤t,f}, own past)   the fly's own sample
               state_{t+1} = confine(apply(state_t, y_t))
               ŷ_{t,f} = encode(state_t, state_{t+1})  what was executed (the wall may clip)
               the policy's recurrence reads ŷ_{t,f} as its last action (``Actor.executed``),
               as it read the recorded, executed actions in training

Batched over A arenas × M samples × F flies: the world holds A·M dishes, the policy A·F·M
rows (row (a·F + f)·M + m), so one ``step`` call moves everyone. All draws come from one
``torch.Generator`` seeded by ``seed``: the same seed gives the same rollout.

A policy enters through an :class:`~flymimic.flies.policies.actor.Actor` (``seed``, ``act``,
``log_prob``; :mod:`flymimic.flies.policies`); the runner never reaches into a model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.flies.policies.actor import Actor
from flymimic.flies.world.arena import Arena
from flymimic.flies.world.dish_world import DishWorld
from flymimic.flies.world.state import FlyState


# ----------------------------------------------------------------------------- rollout
@dataclass
class Continuation:
    """Tracks of A seed sequences × M samples × F flies (numpy, float64).

    state [A, M, F, S+T+1, 9] (steps 0..S are the data's, then the samples');
    action [A, M, F, S+T, 9] (actual, after the wall); clipped [A, M, F, S+T];
    truth [A, F, L+1, 9] the data's own states for comparison (L <= S+T);
    """

    state: np.ndarray
    action: np.ndarray
    clipped: np.ndarray
    truth: np.ndarray
    seed_steps: int
    meta: dict[str, Any] = field(default_factory=dict)

    def radius(self, a: int) -> float:
        """The dish radius of seed sequence ``a`` (each sequence continues in its own dish)."""
        radii = self.meta.get("arena_radii")
        return float(radii[a]) if radii else float(self.meta.get("arena_radius", 65.0))

    @property
    def radii(self) -> list[float]:
        """Every seed sequence's dish radius, in order."""
        return [self.radius(a) for a in range(self.state.shape[0])]

    def save(self, path: str | Path) -> Path:
        import json

        path = Path(path)
        np.savez_compressed(
            path,
            state=self.state,
            action=self.action,
            clipped=self.clipped,
            truth=self.truth,
            seed_steps=self.seed_steps,
            meta=json.dumps(self.meta),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> Continuation:
        import json

        with np.load(path) as z:
            return cls(
                z["state"],
                z["action"],
                z["clipped"],
                z["truth"],
                int(z["seed_steps"]),
                json.loads(str(z["meta"])),
            )


def continue_tracks(
    actor: Actor,
    state: np.ndarray,
    perception: np.ndarray,
    action: np.ndarray,
    clipped: np.ndarray,
    seed_steps: int,
    steps: int,
    samples: int = 1,
    seed: int = 0,
    arena: Arena | None = None,
    vision: str = "inverse",
) -> Continuation:
    """Seed with the first ``seed_steps`` of each sequence and roll ``steps`` further.

    state [A, F, T0+1, 9], perception [A, F, T0, 151], action [A, F, T0, 9], clipped
    [A, F, T0] of A sequences (T0 >= seed_steps). Returns a :class:`Continuation`.
    """
    A, F, T0 = action.shape[:3]
    S, M = int(seed_steps), int(samples)
    if not 0 <= S <= T0:
        raise ValueError(f"seed_steps must be in [0, {T0}] (the data's length), got {S}")
    if M < 1 or steps < 0:
        raise ValueError(f"samples must be >= 1 and steps >= 0, got {M}, {steps}")
    arena = Arena() if arena is None else arena
    g = torch.Generator().manual_seed(int(seed))
    rows = lambda a: torch.as_tensor(np.ascontiguousarray(a[:, :, :S])).flatten(0, 1)  # noqa: E731
    policy_state = actor.seed(
        rows(perception).to(torch.float64), rows(action).to(torch.float64), ~rows(clipped), M, g
    )
    states, actions, clips = _seeded_tracks(state, action, clipped, M, S, steps)
    world = DishWorld(arena, vision)
    start = np.repeat(state[:, None, :, S], M, axis=1).reshape(A * M, F, 9)
    x = world.reset(seed, state=FlyState.from_stacked(torch.as_tensor(start, dtype=torch.float64)))
    _roll(actor, world, x, policy_state, g, (states, actions, clips), S)
    L = min(T0, S + steps)
    meta = {
        "policy": actor.name,
        "seed": int(seed),
        "samples": M,
        "steps": int(steps),
        "seed_steps": S,
        "arena_radius": arena.radius,
        "arena_margin": arena.margin,
        "vision": vision,
    }
    return Continuation(states, actions, clips, np.array(state[:, :, : L + 1]), S, meta)


def _seeded_tracks(
    state: np.ndarray, action: np.ndarray, clipped: np.ndarray, M: int, S: int, steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states, actions, clipped) [A, M, F, S+steps(+1), ...] holding the data's first S steps
    in every sample; the rest is filled by :func:`_roll`."""
    A, F = action.shape[:2]
    states = np.empty((A, M, F, S + steps + 1, 9))
    actions = np.empty((A, M, F, S + steps, 9))
    clips = np.zeros((A, M, F, S + steps), dtype=bool)
    states[:, :, :, : S + 1] = state[:, None, :, : S + 1]
    actions[:, :, :, :S] = action[:, None, :, :S]
    clips[:, :, :, :S] = clipped[:, None, :, :S]
    return states, actions, clips


def _roll(
    actor: Actor,
    world: DishWorld,
    x: torch.Tensor,
    policy_state: Any,
    g: torch.Generator,
    tracks: tuple[np.ndarray, np.ndarray, np.ndarray],
    S: int,
) -> None:
    """Fill ``tracks`` = (states, actions, clipped) [A, M, F, ...] after step S: every fly acts
    on what the world shows it, the world applies all actions at once."""
    states, actions, clips = tracks
    A, M, F = states.shape[:3]
    for t in range(actions.shape[3] - S):
        # world order (a, m, f) <-> policy order (a, f, m)
        x_rows = x.view(A, M, F, -1).transpose(1, 2).reshape(A * F * M, -1)
        y, policy_state = actor.act(x_rows, policy_state, g)
        y_world = y.to(torch.float64).view(A, F, M, 9).transpose(1, 2).reshape(A * M, F, 9)
        x = world.step(y_world)
        assert world.state is not None and world.actual_actions is not None
        executed = world.actual_actions.view(A, M, F, 9).transpose(1, 2).reshape(A * F * M, 9)
        policy_state = actor.executed(policy_state, executed)
        states[:, :, :, S + t + 1] = world.state.stack().numpy().reshape(A, M, F, 9)
        actions[:, :, :, S + t] = world.actual_actions.numpy().reshape(A, M, F, 9)
        clips[:, :, :, S + t] = world.clipped.numpy().reshape(A, M, F)


def continue_sequences(
    actor: Actor,
    seqs: list,
    seed_steps: int,
    steps: int,
    samples: int = 1,
    seed: int = 0,
    arena: Arena | None = None,
    vision: str = "inverse",
) -> Continuation:
    """:func:`continue_tracks` on dataset sequences (``flies.dataset.Sequence``), all cut to
    the length of the shortest, from their first frame, each in its own dish
    (``Sequence.arena``; ``arena`` for a sequence without one).

    Sequences that share a dish are continued together; the k-th distinct dish draws from
    seed ``seed + k`` (so data of one dish continue exactly as :func:`continue_tracks` with
    ``seed``). The result lists the sequences in their given order, with each one's dish
    radius in ``meta["arena_radii"]``.
    """
    T0 = min(s.action.shape[1] for s in seqs)
    default = Arena() if arena is None else arena
    groups: dict[Arena, list[int]] = {}
    for k, s in enumerate(seqs):
        groups.setdefault(s.arena or default, []).append(k)
    parts = []
    for g, (dish, idx) in enumerate(groups.items()):
        parts.append(
            continue_tracks(
                actor,
                *_stacked([seqs[k] for k in idx], T0),
                seed_steps,
                steps,
                samples,
                seed + g,
                dish,
                vision,
            )
        )
    order = [k for idx in groups.values() for k in idx]
    return _joined(parts, np.argsort(order), seed)


def _stacked(seqs: list, T0: int) -> tuple[np.ndarray, ...]:
    """(state, perception, action, clipped) of ``seqs`` stacked [A, F, ...], cut to T0 steps."""
    stack = lambda name, n: np.stack([getattr(s, name)[:, :n] for s in seqs])  # noqa: E731
    return (
        stack("state", T0 + 1),
        stack("perception", T0),
        stack("action", T0),
        stack("clipped", T0),
    )


def _joined(parts: list[Continuation], inverse: np.ndarray, seed: int) -> Continuation:
    """The continuations ``parts`` of the dish groups as one, sequences put back in the given
    order by ``inverse`` (position of each sequence in the groups' concatenation)."""
    if len(parts) == 1:
        c = parts[0]
        c.meta["arena_radii"] = [c.meta["arena_radius"]] * c.state.shape[0]
        return c
    join = lambda name: np.concatenate([getattr(c, name) for c in parts])[inverse]  # noqa: E731
    radii = np.concatenate([[c.meta["arena_radius"]] * c.state.shape[0] for c in parts])
    meta = {**parts[0].meta, "seed": int(seed), "arena_radii": radii[inverse].tolist()}
    meta["arena_radius"] = float(np.median(radii))
    return Continuation(
        join("state"), join("action"), join("clipped"), join("truth"), parts[0].seed_steps, meta
    )
