"""A colour-threshold pilot: the trivial baseline every learned policy is judged against.

No learning and no truth (it has no ``observe_truth``): it sees only the RGB frame. Each step

1. mask the pixels of the target's red: R >= ``min_red`` and R >= ``red_ratio`` max(G, B).
   The camping chair is (0.78, 0.05, 0.06) (world/objects.py), R/max(G, B) about 3 even in
   shade and haze; the patio's red brick (0.55, 0.25, 0.18) stays near 2, foliage below 1;
2. close vertical gaps of up to ``gap_px`` pixels in the mask (up close the chair's black
   armrests cut its red into backrest and seat) and keep its largest connected blob (a red
   look-alike further off is smaller);
3. read off its centroid (u, v) in pixels from the image centre (right, down) and its height
   h in pixels; with focal length f (pixels), the chair's red parts (seat and backrest)
   ``target_height`` m tall as seen from near the stand-off, and a pinhole camera

       bearing  beta = atan(-u / f)           (counter-clockwise positive, like omega_z)
       range    d    = f target_height / h
       height   e    = -d v / f               (m the target sits above the optical axis)

4. fly the expert's control law on these estimates, with the middle of its gain ranges
   (policies/expert.py):

       omega_z = clip(k_yaw beta, +-max_yaw_rate)
       vx      = clip(k_d (d - standoff), -0.8, cruise) cos(beta)^2
       vz      = clip(k_z e, +-0.8)

A blob that touches the top or bottom of the frame is cut off: its height is too small and
the range too long, so the pilot does not fly forward on it (vx <= 0).

When no blob is seen it creeps or searches. Before the first sighting it creeps straight
ahead at ``creep_speed``: the protocol starts with the target in view, and beyond ~25 m the
haze pales its red below the threshold. After it, it turns at ``search_yaw_rate`` towards the
side the target was last seen on and backs off at ``search_speed`` (a target lost up close,
under the camera, comes back into view as the drone retreats).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from flymimic.drone.world.camera import CameraConfig


@dataclass
class ThresholdConfig:
    min_red: int = 40  # R of a target pixel, 0-255 (darker pixels have no reliable hue)
    red_ratio: float = 2.5  # R / max(G, B) of a target pixel
    min_pixels: int = 4  # a smaller blob is noise: nothing seen
    gap_px: int = 12  # vertical gaps in the mask up to this many pixels are closed
    # m, the red's apparent height at the stand-off: backrest and seat span 0.65 m seen level,
    # and from a little above, as the drone holds, the seat's depth adds to it
    target_height: float = 0.78
    yaw_gain: float = 1.25  # rad/s per rad; the expert draws 0.9-1.6
    approach_gain: float = 0.7  # 1/s; the expert: 0.5-0.9
    climb_gain: float = 0.8  # 1/s; the expert: 0.6-1.0
    cruise_speed: float = 1.9  # m/s; the expert: 1.2-2.6
    standoff: float = 1.4  # m; the expert: 1.2-1.6
    max_yaw_rate: float = 1.0  # rad/s, the expert's
    search_yaw_rate: float = 0.7  # rad/s, the expert's
    creep_speed: float = 1.0  # m/s forward until the target is first seen
    search_speed: float = -0.3  # m/s forward while searching (negative: backing off)


@dataclass
class Blob:
    """The target as the mask shows it: centroid (right, down) from the image centre and
    height, in pixels."""

    u: float
    v: float
    height: float
    cut_off: bool  # touches the top or bottom row of the frame


def red_mask(frame: np.ndarray, c: ThresholdConfig) -> np.ndarray:
    """frame: uint8 [H, W, 3] -> bool [H, W], the pixels of the target's red."""
    rgb = frame.astype(np.int32)
    r, gb = rgb[..., 0], rgb[..., 1:].max(axis=-1)
    return (r >= c.min_red) & (r >= c.red_ratio * gb)


def largest_blob(mask: np.ndarray, min_pixels: int, gap_px: int = 0) -> Blob | None:
    """The largest 8-connected component of ``mask`` once its vertical gaps of up to ``gap_px``
    pixels are closed (None if under ``min_pixels``)."""
    if gap_px > 0:
        column = np.ones((gap_px + 1, 1), bool)
        # closing with the border padded as mask: a blob at the frame's edge keeps its rows
        mask = ndimage.binary_closing(np.pad(mask, ((gap_px, gap_px), (0, 0)), "edge"), column)
        mask = mask[gap_px:-gap_px]
    labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return None
    sizes = np.bincount(labels.ravel())[1:]
    k = int(np.argmax(sizes)) + 1
    if sizes[k - 1] < min_pixels:
        return None
    rows, cols = np.nonzero(labels == k)
    h, w = mask.shape
    # pixel (i, j) is centred at (j + 0.5, i + 0.5) (world/camera.py)
    top, bottom = rows.min(), rows.max()
    centre = (cols.mean() + 0.5 - w / 2, rows.mean() + 0.5 - h / 2)
    return Blob(*centre, bottom - top + 1.0, bool(top == 0 or bottom == h - 1))


class ThresholdPilot:
    """The colour-threshold baseline: a Policy (``reset``, ``act``) that never reads the truth."""

    def __init__(self, config: ThresholdConfig | None = None, camera: CameraConfig | None = None):
        self.config = config or ThresholdConfig()
        self.camera = camera or CameraConfig()
        self.reset()

    def reset(self) -> None:
        self.seen = False  # the target has been seen this flight
        self.last_side = 1.0  # +1: last seen left of centre (turn counter-clockwise)

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        c = self.config
        blob = largest_blob(red_mask(frame, c), c.min_pixels, c.gap_px)
        if blob is None and not self.seen:
            return np.array([c.creep_speed, 0.0, 0.0, 0.0])
        if blob is None:
            return np.array([c.search_speed, 0.0, 0.0, self.last_side * c.search_yaw_rate])
        self.seen = True
        f = self.camera.focal * frame.shape[1] / self.camera.width  # any frame size
        beta = float(np.arctan2(-blob.u, f))
        self.last_side = 1.0 if beta >= 0 else -1.0
        d = f * c.target_height / blob.height
        vx = np.clip(c.approach_gain * (d - c.standoff), -0.8, c.cruise_speed) * np.cos(beta) ** 2
        if blob.cut_off:
            vx = min(vx, 0.0)
        vz = np.clip(c.climb_gain * (-d * blob.v / f), -0.8, 0.8)
        wz = np.clip(c.yaw_gain * beta, -c.max_yaw_rate, c.max_yaw_rate)
        return np.array([vx, 0.0, vz, wz])


class ThresholdFactory:
    """Picklable maker of one threshold pilot per flight (the same pilot for every seed)."""

    def __call__(self, seed: int) -> ThresholdPilot:
        return ThresholdPilot()
