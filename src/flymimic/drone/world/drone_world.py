"""The fly-to-target world: a sampled scene, a renderer, the quadrotor and its camera.

``reset`` builds one flight's world from a seed and a start pose; ``step`` applies a command
for one control period and returns the next frame and the true elapsed time (continuous-time
policies take it as their timespan). The control rate defaults to 10 Hz; with ``dt_jitter``
the period varies as on a real companion computer.

The drone's body is a sphere of ``body_radius`` about its centre; each step the sphere is
swept along the path flown against the flight's solid obstacles (obstacles.py), and
``collided`` names the kind of the first one touched (None: none).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flymimic.common.checks import at_least
from flymimic.drone.world.camera import CameraConfig, SensorModel, project
from flymimic.drone.world.dynamics import DroneState, DynamicsConfig, Gusts, clip_command, step
from flymimic.drone.world.obstacles import Obstacles
from flymimic.drone.world.renderer import Renderer, make_renderer
from flymimic.drone.world.scene import SceneInstance, SceneSpec, instantiate, load_scene

CAMERA_DROP = 0.1  # m, the gimbal camera hangs this far below the drone's centre


@dataclass
class WorldConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    control_hz: float = 10.0
    dt_jitter: float = 0.0  # the true period is (1 +- dt_jitter) / control_hz, uniform
    wind_scale: float = 1.0  # multiplies the scene's gust strength (0: still air)
    renderer: str = "auto"  # "auto" | "gl" | "tiny"
    # m, the drone's body as a sphere about its centre: half the DJI M300 RTK's 895 mm
    # diagonal wheelbase (the thesis's quadrotor; DJI's specification), so it holds the motors
    body_radius: float = field(default=0.45, metadata=at_least(0))


@dataclass
class TargetView:
    """Where a target is in the camera image."""

    pixel: np.ndarray  # [2] (col, row)
    offset: np.ndarray  # [2] (right, down) in half-image units: 0 centre, +-1 the edges
    in_view: bool  # in front of the camera and inside the image
    distance: float  # m, camera centre to the target's visual centre


@dataclass
class Start:
    position: np.ndarray  # [3] world, m
    yaw: float  # rad


class DroneWorld:
    """One drone in one environment. Not thread-safe; one per process with the GL renderer."""

    def __init__(
        self,
        scene: str | SceneSpec,
        config: WorldConfig | None = None,
        renderer: Renderer | None = None,
    ) -> None:
        self.spec = load_scene(scene) if isinstance(scene, str) else scene
        self.config = config or WorldConfig()
        self.renderer = renderer or make_renderer(self.config.camera, self.config.renderer)
        self.scene: SceneInstance | None = None
        self.state = DroneState()
        self.time = 0.0
        self.wind = np.zeros(3)
        self.target = self.spec.target
        self.obstacles = Obstacles.of([], [])
        self.collided: str | None = None
        self._sampled: tuple[tuple, SceneInstance, Obstacles] | None = None

    # ------------------------------------------------------------------ lifecycle

    def sample_scene(
        self,
        seed: int,
        start: Start,
        targets: dict[str, tuple[float, float]] | None = None,
        variant: str | None = "random",
        corridors: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> SceneInstance:
        """The scene :meth:`reset` builds for these arguments (the last one is kept, with its
        solids, so a start checked with :meth:`start_blocker` is not sampled twice)."""
        tg = targets if targets is not None else {self.spec.target: (0.0, 0.0)}
        if corridors is None:
            corridors = [
                (np.asarray(start.position[:2], float), np.asarray(p, float)) for p in tg.values()
            ]
        key = (
            seed,
            repr(sorted(tg.items())),
            variant,
            repr([(np.asarray(a).tolist(), np.asarray(b).tolist()) for a, b in corridors]),
        )
        if self._sampled is None or self._sampled[0] != key:
            scene = instantiate(self.spec, seed, corridors=corridors, targets=tg, variant=variant)
            self._sampled = (key, scene, Obstacles.from_scene(scene))
        return self._sampled[1]

    def start_blocker(
        self, seed: int, start: Start, targets: dict[str, tuple[float, float]] | None = None
    ) -> str | None:
        """What would make ``start`` unflyable in the flight of ``seed`` (the scene sampled as
        :meth:`reset` samples it): ``"inside KIND"`` when the body touches a solid, ``"view
        KIND"`` when one stands between the camera and the target's centre; None: clear."""
        scene = self.sample_scene(seed, start, targets)
        obstacles = self._sampled[2]
        position = np.asarray(start.position, float)
        inside = obstacles.touching(position, self.config.body_radius)
        if inside is not None:
            return f"inside {inside}"
        name = self.spec.target if self.spec.target in scene.targets else next(iter(scene.targets))
        eye = position + np.array([0.0, 0.0, -CAMERA_DROP])
        view = obstacles.blocking(eye, scene.targets[name])
        return None if view is None else f"view {view}"

    def reset(
        self,
        seed: int,
        start: Start,
        targets: dict[str, tuple[float, float]] | None = None,
        variant: str | None = "random",
        corridors: list[tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> np.ndarray:
        """New flight: sample the scene (keeping the corridors, by default start-to-target,
        clear of objects), place the drone at rest at ``start``; returns the first frame
        uint8 [H, W, 3]. ``targets``: name -> ground (x, y); default the scene's target at 0."""
        tg = targets if targets is not None else {self.spec.target: (0.0, 0.0)}
        self.scene = self.sample_scene(seed, start, tg, variant, corridors)
        self.target = self.spec.target if self.spec.target in tg else next(iter(tg))
        self.obstacles = self._sampled[2]  # the solids of the scene just sampled
        self.collided = None
        self.renderer.load(self.scene)
        rng = np.random.default_rng([seed, 1])
        self.rng = rng
        self.gusts = Gusts(
            self.scene.wind_sigma * self.config.wind_scale,
            self.spec.wind.tau,
            self.spec.wind.mean,
            rng,
        )
        self.wind = self.gusts.value.copy() if self.config.wind_scale > 0 else np.zeros(3)
        self.sensor = SensorModel(self.config.camera, np.random.default_rng([seed, 2]))
        self.state = DroneState(
            position=np.array(start.position, dtype=float), yaw=float(start.yaw)
        )
        self.time = 0.0
        self.frame = self.observe()
        return self.frame

    def close(self) -> None:
        self.renderer.close()

    # ------------------------------------------------------------------ stepping

    @property
    def nominal_dt(self) -> float:
        return 1.0 / self.config.control_hz

    def step(self, command: np.ndarray) -> tuple[np.ndarray, float]:
        """Fly ``command`` [4] = (vx, vy, vz, omega_z) for one control period.

        Returns (frame uint8 [H, W, 3], dt: the true elapsed seconds); ``collided`` then names
        the solid the body touched on the way (None: none)."""
        dt = self.nominal_dt
        if self.config.dt_jitter > 0:
            dt *= 1.0 + self.rng.uniform(-self.config.dt_jitter, self.config.dt_jitter)
        blur = max(1, self.config.camera.motion_blur_samples)
        previous = self.state
        self.wind = self.gusts.step(dt) if self.config.wind_scale > 0 else np.zeros(3)
        self.state = step(self.state, command, dt, self.config.dynamics, self.wind)
        self.collided = self.obstacles.blocking(
            previous.position, self.state.position, self.config.body_radius
        )
        self.time += dt
        if blur > 1:
            # average sub-frames along the path flown during the exposure (the control period)
            acc = np.zeros(self.frame.shape, dtype=np.float32)
            sub = previous
            for _ in range(blur):
                sub = step(sub, command, dt / blur, self.config.dynamics, self.wind)
                acc += self.renderer.render(self.camera_eye(sub), sub.yaw)
            self.frame = self.sensor.apply((acc / blur + 0.5).astype(np.uint8))
        else:
            self.frame = self.observe()
        return self.frame, dt

    # ------------------------------------------------------------------ queries

    def camera_eye(self, state: DroneState | None = None) -> np.ndarray:
        """Camera centre [3]: the gimbal hangs just below the drone's centre."""
        s = state or self.state
        return s.position + np.array([0.0, 0.0, -CAMERA_DROP])

    def observe(self) -> np.ndarray:
        return self.sensor.apply(self.renderer.render(self.camera_eye(), self.state.yaw))

    def target_position(self, name: str | None = None) -> np.ndarray:
        assert self.scene is not None, "reset() first"
        return self.scene.targets[name or self.target]

    def in_view(self, points: np.ndarray) -> np.ndarray:
        """bool [N]: which world points [N, 3] project into the image from the current pose."""
        pix, depth = project(
            np.asarray(points, float).reshape(-1, 3),
            self.camera_eye(),
            self.state.yaw,
            self.config.camera,
        )
        return self._in_image(pix, depth)

    def _in_image(self, pix: np.ndarray, depth: np.ndarray) -> np.ndarray:
        cam = self.config.camera
        return (
            (depth > 0)
            & (pix[:, 0] >= 0)
            & (pix[:, 0] < cam.width)
            & (pix[:, 1] >= 0)
            & (pix[:, 1] < cam.height)
        )

    def target_view(self, name: str | None = None) -> TargetView:
        cam = self.config.camera
        eye = self.camera_eye()
        p = self.target_position(name)
        pix, depth = project(p[None], eye, self.state.yaw, cam)
        col, row = pix[0]
        offset = np.array(
            [(col - cam.width / 2) / (cam.width / 2), (row - cam.height / 2) / (cam.height / 2)]
        )
        in_view = bool(self._in_image(pix, depth)[0])
        return TargetView(
            pixel=pix[0], offset=offset, in_view=in_view, distance=float(np.linalg.norm(p - eye))
        )


LABEL_SOURCES = ("imu", "command")
"""what a recorded frame can be labelled with"""


def frame_label(world: DroneWorld, command: np.ndarray, labels: str = "imu") -> np.ndarray:
    """What a recording labels the current frame with [4]: the IMU-like measured body-frame
    motion while flying it ("imu"), or the expert's command clipped to the flight controller's
    limits ("command")."""
    return (
        world.state.measured(world.wind)
        if labels == "imu"
        else clip_command(command, world.config.dynamics)
    )
