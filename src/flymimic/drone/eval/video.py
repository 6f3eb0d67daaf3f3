"""Flight videos: the camera view beside a top-down map of the scene, the path and the target.

Written as MP4 (imageio + ffmpeg) when available, else as an animated GIF (Pillow).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from flymimic.drone.eval.protocol import FlightResult
from flymimic.drone.world.scene import SceneInstance

_MAP_COLOURS = {
    "tree": (40, 110, 40),
    "bush": (70, 140, 60),
    "rock": (120, 120, 120),
    "building": (150, 140, 130),
    "metal_structure": (190, 195, 205),
    "lamp_post": (60, 60, 60),
    "bench": (130, 90, 50),
    "chair": (90, 90, 200),
}


def top_down_map(
    scene: SceneInstance, result: FlightResult, upto: int, size: int, half_extent: float
) -> Image.Image:
    """Map [size, size] centred on the target: objects, path so far, drone heading, target."""
    img = Image.new("RGB", (size, size), (235, 235, 225))
    d = ImageDraw.Draw(img)
    tx, ty = result.target[0], result.target[1]
    k = size / (2 * half_extent)

    def px(x: float, y: float) -> tuple[float, float]:
        return (size / 2 + (x - tx) * k, size / 2 - (y - ty) * k)

    for kind, x, y, r in scene.footprints:
        cx, cy = px(x, y)
        rr = max(1.5, r * k * 0.6)
        d.ellipse([cx - rr, cy - rr, cx + rr, cy + rr], fill=_MAP_COLOURS.get(kind, (200, 40, 40)))
    # the success radius around the target
    r2 = 2.0 * k
    d.ellipse([size / 2 - r2, size / 2 - r2, size / 2 + r2, size / 2 + r2], outline=(200, 40, 40))
    pts = [px(p[1], p[2]) for p in result.path[: upto + 1]]
    if len(pts) > 1:
        d.line(pts, fill=(20, 20, 200), width=2)
    if result.path:
        t, x, y, _, yaw = result.path[min(upto, len(result.path) - 1)]
        cx, cy = px(x, y)
        for a in (-0.61, 0.61):  # field-of-view wedge, hfov 70 deg
            d.line([cx, cy, cx + 14 * np.cos(yaw + a), cy - 14 * np.sin(yaw + a)], fill=(0, 0, 0))
        d.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=(0, 0, 0))
        d.text((4, 4), f"t={t:5.1f}s", fill=(0, 0, 0))
    d.text((4, size - 14), result.outcome if upto >= len(result.path) - 1 else "", fill=(0, 0, 0))
    return img


def write_flight_video(
    stem: str | Path,
    frames: list[np.ndarray],
    result: FlightResult,
    scene: SceneInstance,
    fps: int = 10,
) -> Path:
    """Write ``stem.mp4`` (or ``stem.gif`` without ffmpeg); returns the path written."""
    if not frames:
        raise ValueError("no frames to write")
    h = frames[0].shape[0]
    extent = max(6.0, result.distance * 0.75)
    composed = []
    for i, f in enumerate(frames):
        m = top_down_map(scene, result, max(0, i - 1), h, extent)
        composed.append(np.concatenate([f, np.asarray(m)], axis=1))
    stem = Path(stem)
    try:
        import imageio.v2 as imageio

        path = stem.with_suffix(".mp4")
        # macro_block_size=1: our 144-row frames are not multiples of 16
        imageio.mimwrite(path, composed, fps=fps, macro_block_size=1, quality=7)
        return path
    except Exception:  # noqa: BLE001 - no imageio/ffmpeg: fall back to a GIF
        path = stem.with_suffix(".gif")
        ims = [Image.fromarray(c) for c in composed]
        ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)
        return path
