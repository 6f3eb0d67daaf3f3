"""A velocity-controlled quadrotor, as the thesis's DJI M300 is flown through its SDK.

Commands are body-frame setpoints u = (vx forward, vy left, vz up, omega_z yaw rate,
counter-clockwise, rad/s), clipped to the limits. The black-box flight controller (Platform
Setup) is modelled as a first-order lag per channel,

    dv/dt = (u - v) / tau_v,       d(omega)/dt = (u_omega - omega) / tau_yaw,

integrated exactly over each sub-step h: v(t+h) = u + (v(t) - u) exp(-h / tau), whose mean
over the sub-step is u + (v(t) - u) tau/h (1 - exp(-h/tau)). Yaw integrates that mean
exactly; position moves with R(psi_mid) v_mean + w, where R(psi) turns body into world
axes and w is the wind disturbance (exact when the yaw rate is zero).

Wind gusts are an Ornstein-Uhlenbeck velocity disturbance per horizontal axis,
dw = -(w - w_mean) / tau_w dt + sigma sqrt(2 / tau_w) dW, sampled exactly:
w(t+dt) = w_mean + (w(t) - w_mean) a + sigma sqrt(1 - a^2) N(0, 1), a = exp(-dt / tau_w).

The gimbal keeps the camera level and follows yaw, so the camera pose is (position, yaw).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class DynamicsConfig:
    tau_v: float = 0.4  # s, velocity tracking lag of the flight controller
    tau_yaw: float = 0.25  # s, yaw-rate tracking lag
    max_speed: float = 3.0  # m/s, horizontal (vx, vy each clipped)
    max_climb: float = 1.5  # m/s, |vz|
    max_yaw_rate: float = 1.2  # rad/s
    substeps: int = 5  # integration sub-steps per control step
    min_altitude: float = 0.0  # m; the ground


@dataclass
class DroneState:
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))  # world (x, y, z), m
    yaw: float = 0.0  # rad, counter-clockwise from world +x
    velocity: np.ndarray = field(
        default_factory=lambda: np.zeros(3)
    )  # body (forward, left, up), m/s
    yaw_rate: float = 0.0  # rad/s

    def copy(self) -> DroneState:
        return DroneState(self.position.copy(), self.yaw, self.velocity.copy(), self.yaw_rate)

    def measured(self, wind: np.ndarray) -> np.ndarray:
        """What the IMU would report, as in the thesis labels: body-frame velocity over the
        ground (commanded motion plus wind) and yaw rate: [4] (vx, vy, vz, omega_z)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        wb = np.array([c * wind[0] + s * wind[1], -s * wind[0] + c * wind[1], wind[2]])
        return np.array([*(self.velocity + wb), self.yaw_rate])


def clip_command(u: np.ndarray, cfg: DynamicsConfig) -> np.ndarray:
    """u: [4] -> [4] within the flight controller's limits (NaN commands become 0)."""
    u = np.nan_to_num(np.asarray(u, dtype=np.float64).reshape(4))
    lim = np.array([cfg.max_speed, cfg.max_speed, cfg.max_climb, cfg.max_yaw_rate])
    return np.clip(u, -lim, lim)


def step(
    state: DroneState,
    command: np.ndarray,
    dt: float,
    cfg: DynamicsConfig,
    wind: np.ndarray | None = None,
) -> DroneState:
    """Advance ``state`` by ``dt`` seconds under a constant (clipped) command [4]; returns a new
    state."""
    u = clip_command(command, cfg)
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=np.float64)
    s = state.copy()
    h = dt / cfg.substeps
    av = np.exp(-h / cfg.tau_v)
    ay = np.exp(-h / cfg.tau_yaw)
    mv = cfg.tau_v / h * (1.0 - av)  # weight of the initial error in the sub-step mean
    my = cfg.tau_yaw / h * (1.0 - ay)
    for _ in range(cfg.substeps):
        v_mean = u[:3] + (s.velocity - u[:3]) * mv
        r_mean = u[3] + (s.yaw_rate - u[3]) * my
        yaw_mid = s.yaw + 0.5 * r_mean * h
        c, sn = np.cos(yaw_mid), np.sin(yaw_mid)
        world = np.array(
            [c * v_mean[0] - sn * v_mean[1], sn * v_mean[0] + c * v_mean[1], v_mean[2]]
        )
        s.position = s.position + (world + w) * h
        s.yaw = s.yaw + r_mean * h
        s.velocity = u[:3] + (s.velocity - u[:3]) * av
        s.yaw_rate = u[3] + (s.yaw_rate - u[3]) * ay
        if s.position[2] < cfg.min_altitude:
            s.position[2] = cfg.min_altitude
            s.velocity[2] = max(s.velocity[2], 0.0)
    s.yaw = float(np.arctan2(np.sin(s.yaw), np.cos(s.yaw)))
    return s


class Gusts:
    """Ornstein-Uhlenbeck wind disturbance [3] (vertical gusts at a tenth of the horizontal
    sigma)."""

    def __init__(
        self, sigma: float, tau: float, mean: tuple[float, float], rng: np.random.Generator
    ) -> None:
        self.sigma = np.array([sigma, sigma, 0.1 * sigma])
        self.tau = tau
        self.mean = np.array([mean[0], mean[1], 0.0])
        self.rng = rng
        self.value = self.mean + self.sigma * rng.standard_normal(3)  # start in the stationary law

    def step(self, dt: float) -> np.ndarray:
        a = np.exp(-dt / self.tau)
        self.value = (
            self.mean
            + (self.value - self.mean) * a
            + self.sigma * np.sqrt(1 - a * a) * self.rng.standard_normal(3)
        )
        return self.value
