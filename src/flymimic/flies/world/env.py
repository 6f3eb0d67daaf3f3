"""The dish world as a PettingZoo ``ParallelEnv``: one agent per fly, all acting at once.

observation: that fly's 151 perceptual values; action: its 9 deltas (see
:mod:`flymimic.flies.world.codec`); reward: 0 (this is a world for imitation, not a task);
truncation after ``max_steps``. ``infos[agent]`` carries ``clipped`` (the wall stopped the
fly) and ``actual_action`` (what the codec recorded).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from flymimic.flies.world.arena import Arena
from flymimic.flies.world.codec import N_ACTION
from flymimic.flies.world.dish_world import DishWorld
from flymimic.flies.world.perception import N_PERCEPTION


class FlyParallelEnv(ParallelEnv):
    metadata = {"name": "flymimic_flies_v0", "render_modes": []}

    def __init__(
        self,
        n_flies: int = 2,
        arena: Arena | None = None,
        vision: str = "inverse",
        max_steps: int = 1000,
    ) -> None:
        self.n_flies = n_flies
        self.world = DishWorld(arena, vision=vision)
        self.max_steps = max_steps
        self.possible_agents = [f"fly_{i}" for i in range(n_flies)]
        self.agents: list[str] = []
        self._t = 0
        self._obs_space = spaces.Box(-np.inf, np.inf, (N_PERCEPTION,), np.float32)
        self._act_space = spaces.Box(-np.inf, np.inf, (N_ACTION,), np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _split(self, x: torch.Tensor) -> dict[str, np.ndarray]:
        arr = x[0].numpy().astype(np.float32)
        return {a: arr[i] for i, a in enumerate(self.possible_agents)}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is None:
            # no global RNG: an unseeded reset draws its seed from fresh OS entropy
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self.agents = list(self.possible_agents)
        self._t = 0
        x = self.world.reset(seed, n_arenas=1, n_flies=self.n_flies)
        return self._split(x), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step() needs an action for every live agent; missing {missing}")
        y = torch.zeros(1, self.n_flies, N_ACTION, dtype=torch.float64)
        for i, a in enumerate(self.possible_agents):
            if a in actions:
                y[0, i] = torch.as_tensor(np.asarray(actions[a], dtype=np.float64))
        x = self.world.step(y)
        self._t += 1
        obs = self._split(x)
        done = self._t >= self.max_steps
        assert self.world.clipped is not None and self.world.actual_actions is not None
        infos = {
            a: {
                "clipped": bool(self.world.clipped[0, i]),
                "actual_action": self.world.actual_actions[0, i].numpy().astype(np.float32),
            }
            for i, a in enumerate(self.possible_agents)
        }
        rewards = {a: 0.0 for a in self.agents}
        terms = {a: False for a in self.agents}
        truncs = {a: done for a in self.agents}
        out = (
            {a: obs[a] for a in self.agents},
            rewards,
            terms,
            truncs,
            {a: infos[a] for a in self.agents},
        )
        if done:
            self.agents = []
        return out
