"""The gimbal-stabilised forward camera: pinhole geometry and sensor effects.

Pose. The gimbal keeps the camera level (no roll, fixed tilt) and turns it with the
drone's yaw (Platform Setup: "the gimbal follows the drone's current yaw"). With yaw
psi (counter-clockwise from world +x) and tilt theta (negative looks down), the camera axes
in world coordinates are

    forward f = (cos psi cos theta, sin psi cos theta, sin theta)
    right   r = (sin psi, -cos psi, 0)
    up      u = r x f

Projection. A world point p seen from the camera centre c has camera coordinates
(X, Y, Z) = ((p-c).r, (p-c).u, (p-c).f) and lands at pixel

    col = W/2 + fx X / Z,   row = H/2 - fy Y / Z,   fx = fy = (W/2) / tan(hfov/2)

with (0, 0) the top-left corner of the top-left pixel (so pixel (i, j) is centred at
(j + 0.5, i + 0.5)). The OpenGL matrices below implement exactly this mapping, which is
what lets tests check that rendered pixels and :func:`project` agree.

Sensor effects (exposure changes, noise, motion blur) belong to the camera, not the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CameraConfig:
    width: int = 256  # thesis frames are 256x144 RGB
    height: int = 144
    hfov_deg: float = 70.0
    tilt_deg: float = -6.0  # slight downward tilt so a target on the ground stays in frame up close
    near: float = 0.05
    far: float = 400.0
    # sensor effects, all off by default
    noise_std: float = 0.0  # Gaussian pixel noise, fraction of full scale
    exposure_range: tuple[float, float] = (1.0, 1.0)  # per-flight gain drawn from this range
    exposure_drift: float = 0.0  # std of the per-frame log-gain random walk
    motion_blur_samples: int = 1  # >1: average this many sub-frames across the control interval

    @property
    def focal(self) -> float:
        """fx = fy in pixels."""
        return (self.width / 2.0) / np.tan(np.deg2rad(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        return float(np.rad2deg(2.0 * np.arctan((self.height / 2.0) / self.focal)))


def camera_axes(yaw: float, tilt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, right, up unit vectors [3] each, world frame."""
    cy, sy, ct, st = np.cos(yaw), np.sin(yaw), np.cos(tilt), np.sin(tilt)
    f = np.array([cy * ct, sy * ct, st])
    r = np.array([sy, -cy, 0.0])
    u = np.array([-cy * st, -sy * st, ct])  # r x f, written out (called once per rendered frame)
    return f, r, u


def project(
    points: np.ndarray, eye: np.ndarray, yaw: float, cam: CameraConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates of world points.

    points: [N, 3] world; eye: [3] camera centre; yaw: rad.
    Returns (pix [N, 2] as (col, row) floats, depth [N] along the optical axis; <= 0 is behind).
    """
    f, r, u = camera_axes(yaw, np.deg2rad(cam.tilt_deg))
    d = np.atleast_2d(points) - eye
    x, y, z = d @ r, d @ u, d @ f
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    col = cam.width / 2.0 + cam.focal * x / zs
    row = cam.height / 2.0 - cam.focal * y / zs
    return np.stack([col, row], axis=1), z


def view_matrix(
    eye: np.ndarray,
    yaw: float,
    cam: CameraConfig,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """World -> OpenGL eye coordinates (x right, y up, looking down -z): [4, 4].

    ``axes``: :func:`camera_axes` for this yaw and the camera's tilt, when already computed."""
    f, r, u = axes if axes is not None else camera_axes(yaw, np.deg2rad(cam.tilt_deg))
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def projection_matrix(cam: CameraConfig) -> np.ndarray:
    """OpenGL perspective matrix [4, 4] with the focal length of :func:`project`."""
    n, fa = cam.near, cam.far
    m = np.zeros((4, 4))
    m[0, 0] = cam.focal / (cam.width / 2.0)
    m[1, 1] = cam.focal / (cam.height / 2.0)
    m[2, 2] = -(fa + n) / (fa - n)
    m[2, 3] = -2.0 * fa * n / (fa - n)
    m[3, 2] = -1.0
    return m


class SensorModel:
    """Per-flight exposure gain with drift, plus pixel noise, applied to rendered frames."""

    def __init__(self, cam: CameraConfig, rng: np.random.Generator) -> None:
        self.cam = cam
        self.rng = rng
        self.log_gain = float(np.log(rng.uniform(*cam.exposure_range)))

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """frame: uint8 [H, W, 3] -> uint8 [H, W, 3]."""
        cam = self.cam
        if cam.exposure_drift > 0:
            self.log_gain += float(self.rng.normal(0.0, cam.exposure_drift))
        if self.log_gain == 0.0 and cam.noise_std <= 0:
            return frame
        img = frame.astype(np.float32) * np.float32(np.exp(self.log_gain))
        if cam.noise_std > 0:
            img += self.rng.normal(0.0, cam.noise_std * 255.0, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)
