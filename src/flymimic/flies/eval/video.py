"""A rollout as an animated GIF: the flies of one seed sequence, step by step, in the dish.

Each fly is drawn as the tracker sees it: its body ellipse (full axes ``major`` x ``minor``,
heading ``ori``) and its two wings as segments from the body centre, at ``wing_*_ang`` from the
tail axis (counter-clockwise positive) with length ``wing_*_len``, with a trail of its last
positions. The data's own flies are drawn as dark outlines over the sampled ones, so a reader
sees where the continuation leaves the recording. Drawn and written with Pillow (no ffmpeg, no
matplotlib: a few milliseconds a frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from flymimic.flies.eval.continuation import Continuation

_COLOURS = ((214, 39, 40), (31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189))
_GHOST = (40, 40, 40)
_TRAIL = 15  # steps of trail behind each fly


def _ellipse(s: np.ndarray, to_px, points: int = 24) -> list[tuple[float, float]]:
    """The body ellipse of state ``s`` as a polygon in image pixels."""
    x, y, ori, major, minor = s[0], s[1], s[2], s[7], s[8]
    a = np.linspace(0, 2 * np.pi, points, endpoint=False)
    u, v = major / 2 * np.cos(a), minor / 2 * np.sin(a)
    xs = x + u * np.cos(ori) - v * np.sin(ori)
    ys = y + u * np.sin(ori) + v * np.cos(ori)
    return [to_px(px, py) for px, py in zip(xs, ys, strict=True)]


def _draw_fly(draw: ImageDraw.ImageDraw, s: np.ndarray, to_px, colour, ghost: bool) -> None:
    """One fly's body and wings from its nine state values (see flies.world.state)."""
    if not np.isfinite(s).all():
        return
    body = _ellipse(s, to_px)
    if ghost:
        draw.polygon(body, outline=colour, width=1)
    else:
        draw.polygon(body, fill=colour)
    tail = s[2] + np.pi
    for length, angle in ((s[3], s[4]), (s[5], s[6])):
        end = (s[0] + length * np.cos(tail + angle), s[1] + length * np.sin(tail + angle))
        draw.line([to_px(s[0], s[1]), to_px(*end)], fill=colour, width=1 if ghost else 2)


def _frame(c: Continuation, seq: int, sample: int, t: int, size: int) -> np.ndarray:
    """Step ``t`` of sample ``sample`` of seed sequence ``seq``: uint8 [size + 16, size, 3]."""
    R = c.radius(seq)
    scale, top = size / (2.1 * R), 16

    def to_px(x: float, y: float) -> tuple[float, float]:
        return size / 2 + x * scale, top + size / 2 - y * scale  # y up in the dish

    image = Image.new("RGB", (size, size + top), "white")
    draw = ImageDraw.Draw(image)
    draw.ellipse([to_px(-R, R), to_px(R, -R)], outline=(80, 80, 80), width=1)
    states, truth = c.state[seq, sample], c.truth[seq]  # [F, T, 9], [F, L, 9]
    for f in range(states.shape[0]):
        colour = _COLOURS[f % len(_COLOURS)]
        trail = [to_px(*p) for p in states[f, max(0, t - _TRAIL) : t + 1, :2]]
        if len(trail) > 1:
            draw.line(trail, fill=tuple(int(v + (255 - v) * 0.6) for v in colour), width=1)
        _draw_fly(draw, states[f, t], to_px, colour, ghost=False)
        if t < truth.shape[1]:
            _draw_fly(draw, truth[f, t], to_px, _GHOST, ghost=True)
    phase = "data (seed)" if t <= c.seed_steps else c.meta.get("policy", "model")
    draw.text((4, 2), f"step {t}: {phase}; outlines: the data", fill=(0, 0, 0))
    return np.asarray(image)


def rollout_frames(c: Continuation, seq: int = 0, sample: int = 0, size: int = 320) -> np.ndarray:
    """uint8 [steps, size + 16, size, 3]: sample ``sample`` of seed sequence ``seq``, a step an
    image (the seed steps are the data's, then the sample's)."""
    return np.stack([_frame(c, seq, sample, t, size) for t in range(c.state.shape[3])])


def write_rollout_gif(
    c: Continuation, out: str | Path, seq: int = 0, sample: int = 0, fps: float = 10.0
) -> Path:
    """The rollout of :func:`rollout_frames` as an animated GIF at ``fps`` frames a second."""
    out = Path(out)
    frames = [Image.fromarray(f) for f in rollout_frames(c, seq, sample)]
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return out
