"""The expert pilot: flies like the thesis's human demonstrators, from the true target position.

Per flight it draws a temperament (reaction delay, gains, cruise speed, stand-off distance,
overshoot habit, hand jitter). Each step it reacts to the target as it was ``delay``
seconds ago, in the drone's body frame (bearing beta, horizontal range d, height error):

    omega_z = clip(k_yaw beta)                                  turn to centre the target
    vx      = clip(k_d (d - d_standoff), -0.8, v_cruise) cos(beta)^2
                                                    approach, slower when off-centre
    vz      = clip(k_z (z_t + d tan(-tilt) + dz - z))            keep it centred vertically
    vy      = a slow random drift (humans do not fly straight lines); when holding at the
              target, -0.8 x the sideways drift the wind gives the drone (and vx gets -0.5 x
              the forward drift)

When the target is far off-centre (|beta| > hfov/2) it stops and turns towards it: the
searching of the long collection runs. While it turns it also climbs or descends to a transit
altitude drawn per target, so that approaches start above the glide slope as often as below
it, and the target sinks in the frame as it does from the closed-loop protocol's starts. With
the overshoot habit it first closes to 0.6 d_standoff, then backs off to d_standoff. It holds
at the target for ``hold_s`` (collection) or indefinitely (closed-loop protocol).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from flymimic.drone.policies.base import Truth
from flymimic.drone.world.drone_world import CAMERA_DROP


@dataclass
class ExpertConfig:
    reaction_delay_s: tuple[float, float] = (0.1, 0.3)
    yaw_gain: tuple[float, float] = (0.9, 1.6)  # rad/s per rad of bearing
    approach_gain: tuple[float, float] = (0.5, 0.9)  # 1/s
    climb_gain: tuple[float, float] = (0.6, 1.0)  # 1/s
    cruise_speed: tuple[float, float] = (1.2, 2.6)  # m/s
    standoff: tuple[float, float] = (1.2, 1.6)  # m, "around one to two meters" (Data Collection)
    height_offset: tuple[float, float] = (0.0, 0.15)  # m above the centring height
    overshoot_probability: float = 0.25
    drift_speed: float = 0.12  # m/s, std of the lateral wander
    jitter: float = 0.03  # std of per-step hand noise on every channel
    hold_s: tuple[float, float] = (2.5, 5.0)  # "for a few seconds" at each target
    # m, where the pilot takes the drone while searching for the next target ("vagueness in
    # execution ... to diversify the observations", Data Collection); the protocol starts at 1.4-2.2
    transit_altitude: tuple[float, float] = (0.4, 2.6)
    camera_tilt_deg: float = -6.0
    hfov_deg: float = 70.0
    max_yaw_rate: float = 1.0
    search_yaw_rate: float = 0.7


class ExpertPilot:
    """A privileged policy: give it the truth with :meth:`observe_truth`, then :meth:`act`."""

    def __init__(
        self, seed: int, config: ExpertConfig | None = None, hold_forever: bool = True
    ) -> None:
        self.config = config or ExpertConfig()
        self.seed = seed
        self.hold_forever = hold_forever
        self.reset()

    def reset(self) -> None:
        c = self.config
        rng = np.random.default_rng([self.seed, 77])
        self.rng = rng
        u = rng.uniform
        self.delay = u(*c.reaction_delay_s)
        self.k_yaw = u(*c.yaw_gain)
        self.k_d = u(*c.approach_gain)
        self.k_z = u(*c.climb_gain)
        self.cruise = u(*c.cruise_speed)
        self.standoff = u(*c.standoff)
        self.dz = u(*c.height_offset)
        self.history: deque[Truth] = deque()
        self.drift = 0.0
        self.new_target()

    def new_target(self) -> None:
        """Start the approach to a (new) target: fresh overshoot decision and hold clock."""
        self.overshooting = bool(self.rng.uniform() < self.config.overshoot_probability)
        self.hold_for = float(self.rng.uniform(*self.config.hold_s))
        self.held = 0.0
        self.transit_z = float(self.rng.uniform(*self.config.transit_altitude))
        self.done = False  # True once held long enough (collection runs move on)
        self.phase = "approach"

    def observe_truth(self, truth: Truth) -> None:
        self.history.append(truth)
        # keep just enough history to look `delay` seconds back
        while len(self.history) > 2 and self.history[2].time <= truth.time - self.delay:
            self.history.popleft()

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        c = self.config
        if not self.history:
            return np.zeros(4)
        # what the pilot has reacted to by now, and the moment before (to judge drift)
        seen = self.history[1] if len(self.history) > 1 else self.history[0]
        before = self.history[0]
        rel = seen.target - seen.position
        cy, sy = np.cos(seen.yaw), np.sin(seen.yaw)
        fwd, left = cy * rel[0] + sy * rel[1], -sy * rel[0] + cy * rel[1]
        d = float(np.hypot(fwd, left))
        beta = float(np.arctan2(left, fwd))
        half_fov = np.deg2rad(c.hfov_deg) / 2
        self.drift += (
            dt * (-self.drift / 3.0)
            + c.drift_speed * np.sqrt(2 * dt / 3.0) * self.rng.standard_normal()
        )
        if abs(beta) > 0.8 * half_fov:
            # target off to the side or behind: stop and turn towards it (searching)
            self.phase = "search"
            vz = np.clip(self.k_z * (self.transit_z - seen.position[2]), -0.8, 0.8)
            cmd = np.array([0.0, 0.0, vz, np.sign(beta) * c.search_yaw_rate])
        else:
            cmd = self._approach(seen, before, d, beta)
            self._update_phase(d, beta, dt)
        cmd = cmd + c.jitter * self.rng.standard_normal(4) * np.array([1.0, 1.0, 0.5, 0.5])
        return cmd

    def _approach(self, seen: Truth, before: Truth, d: float, beta: float) -> np.ndarray:
        """The command [4] towards the stand-off with the target in view (range ``d``, bearing
        ``beta``), station keeping against the wind once near."""
        c = self.config
        goal = self.standoff * (0.6 if self.overshooting else 1.0)
        if self.overshooting and d < goal + 0.15:
            self.overshooting = False  # the correction: back off to the usual stand-off
        vx = np.clip(self.k_d * (d - goal), -0.8, self.cruise) * np.cos(beta) ** 2
        # the camera hangs CAMERA_DROP below the drone: fly that much higher to centre it
        z_goal = seen.target[2] + d * np.tan(-np.deg2rad(c.camera_tilt_deg)) + self.dz + CAMERA_DROP
        vz = np.clip(self.k_z * (z_goal - seen.position[2]), -0.8, 0.8)
        wz = np.clip(self.k_yaw * beta, -c.max_yaw_rate, c.max_yaw_rate)
        if d >= self.standoff + 0.6:
            return np.array([vx, self.drift, vz, wz])
        # station keeping is stiffer than the approach (pilots fight gusts up close)
        vx = np.clip(max(self.k_d, 1.0) * (d - goal), -0.8, self.cruise) * np.cos(beta) ** 2
        wz = np.clip(max(self.k_yaw, 1.5) * beta, -c.max_yaw_rate, c.max_yaw_rate)
        # holding station: cancel the drift the wind gives the drone
        cy, sy = np.cos(seen.yaw), np.sin(seen.yaw)
        span = max(seen.time - before.time, 1e-3)
        vw = (seen.position - before.position) / span
        vy = -0.8 * (-sy * vw[0] + cy * vw[1])
        vx -= 0.5 * (cy * vw[0] + sy * vw[1])
        return np.array([vx, vy, vz, wz])

    def _update_phase(self, d: float, beta: float, dt: float) -> None:
        """Holding once at the stand-off and centred; a collection run moves on after
        ``hold_for`` seconds of it."""
        if d < self.standoff + 0.35 and abs(beta) < 0.15 and not self.overshooting:
            self.phase = "hold"
            self.held += dt
            if not self.hold_forever and self.held >= self.hold_for:
                self.done = True
        else:
            self.phase = "approach"


class ExpertFactory:
    """Picklable maker of one expert per flight (worker processes build their own)."""

    def __init__(self, config: ExpertConfig | None = None) -> None:
        self.config = config

    def __call__(self, seed: int) -> ExpertPilot:
        return ExpertPilot(seed, self.config)
