"""The drone world as a Gymnasium environment, registered as ``flymimic/FlyToTarget-v0``.

One episode is one protocol flight (see :mod:`flymimic.drone.eval.protocol`): it terminates on
success, loss of the target, timeout or crash. Observation: uint8 [H, W, 3] camera frame.
Action: float32 [4] = (vx, vy, vz m/s, yaw rate rad/s), body frame, clipped to the flight
controller's limits. Reward: 1 on success, -1 on failure, and a small shaping term, the
decrease in distance to the target per step (users with their own reward use ``info``).
``info``: distance, target_in_view, target_offset, success, outcome, hit (what a crash hit),
dt, time, position, yaw.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from flymimic.drone.eval.protocol import SLOTS, FlightSpec, Judge, ProtocolConfig, clear_start
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig


class FlyToTargetEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        env: str = "training_woods",
        distance: float = 10.0,
        render_mode: str | None = None,
        world_config: WorldConfig | None = None,
        protocol: ProtocolConfig | None = None,
    ) -> None:
        self.world = DroneWorld(env, world_config)
        self.protocol = protocol or ProtocolConfig()
        self.distance = distance
        self.render_mode = render_mode
        cam = self.world.config.camera
        dyn = self.world.config.dynamics
        self.observation_space = spaces.Box(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
        lim = np.array(
            [dyn.max_speed, dyn.max_speed, dyn.max_climb, dyn.max_yaw_rate], dtype=np.float32
        )
        self.action_space = spaces.Box(-lim, lim, dtype=np.float32)
        self._frame = np.zeros(self.observation_space.shape, np.uint8)
        self._episode = 0

    def _info(self, outcome: str | None, dt: float) -> dict[str, Any]:
        v = self.world.target_view()
        return {
            "distance": v.distance,
            "target_in_view": v.in_view,
            "target_offset": v.offset.copy(),
            "success": outcome == "success",
            "outcome": outcome,
            "hit": self._judge.hit,
            "dt": dt,
            "time": self.world.time,
            "position": self.world.state.position.copy(),
            "yaw": self.world.state.yaw,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """options: ``slot`` ("left" | "centre" | "right"), ``distance`` (m)."""
        super().reset(seed=seed)
        options = options or {}
        flight_seed = int(self.np_random.integers(2**31))
        slot = options.get("slot", SLOTS[int(self.np_random.integers(3))])
        flight = FlightSpec(
            seed=flight_seed, slot=slot, distance=float(options.get("distance", self.distance))
        )
        start, _ = clear_start(self.world, flight, self.protocol)
        self._frame = self.world.reset(flight.seed, start)
        self._judge = Judge(
            self.protocol, self.world.scene.target_radius[self.world.target], flight.distance
        )
        self._max_t = self._judge.deadline + self.protocol.hold_s + 1.0
        self._last_distance = self.world.target_view().distance
        return self._frame, self._info(None, 0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._frame, dt = self.world.step(np.asarray(action, dtype=np.float64))
        v = self.world.target_view()
        outcome = self._judge.update(
            self.world.time,
            v.distance,
            v.in_view,
            v.offset,
            float(self.world.state.position[2]),
            self.world.collided,
        )
        if outcome is None and self.world.time >= self._max_t:
            outcome = "timeout"
        reward = float(self._last_distance - v.distance) * 0.1
        self._last_distance = v.distance
        if outcome is not None:
            reward += 1.0 if outcome == "success" else -1.0
        return self._frame, reward, outcome is not None, False, self._info(outcome, dt)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self._frame.copy()
        return None

    def close(self) -> None:
        self.world.close()


def register() -> None:
    if "flymimic/FlyToTarget-v0" not in gym.registry:
        gym.register(
            id="flymimic/FlyToTarget-v0", entry_point="flymimic.drone.eval.gym_env:FlyToTargetEnv"
        )


register()
