"""Closed-loop synthetic sequences (thesis Algorithm 1, chapter 4 Data Augmentation).

From one frame with the target in view, a sequence of crops makes the target appear to move
from an offset to the centre of the frame while growing (the window shrinks, each crop is
upscaled back to full size), labelled with the commands that would produce that motion, then
held still with a zero command. Over a sequence of L frames, the first T = L - S of them moving
and the last S still, with f = (T - t) / T for t = 1..T (1 -> 0, as in Algorithm 1) and f = 0
on the still frames:

    crop offset     o f                            px at 256x144 in the crop, (right, down)
    zoom            z = 1 + (k_z - 1)(1 - f)       1 -> k_z
    crop            fraction c = c_0 / z of the frame (W, H), centre p - o f (s_W, s_H)
    screen offset   d = o f z / c_0                px at 256x144, (right, down)
    command         vx (below),  vy = 0,  vz = -k_t o_y f,  omega_z = -k_y o_x f

where p is the target's pixel in the source frame and (s_W, s_H) = (W / 256, H / 144) scales
the thesis's pixel figures to the frame. This is the construction of the thesis code
(``preprocess/synthetic_aug.py`` of drone_causality): a window of c_0 of the frame is shifted
so that the target sits o f from its centre, zoomed by z about its centre, and resized to the
frame, so on screen the target sits o f z / c_0 from the centre (1 / c_0 = 1.75 times o on the
first frame); the yaw and throttle labels are its proportional controllers on the offset in the
crop, with setpoint 0 (``-0.01 x_offset``). The start crop leaves room for the offsets as the
code's does: a crop width of W - 2.2 p_f with the padding p_f = 50 px at 256 wide, c_0 = 1 -
2.2 p_f / 256 = 0.570. The padding is in thesis pixels like the offsets (p_f s_W px of a frame
W wide), so c_0 does not depend on the frame's size. Defaults (thesis ch. 4 and its code):
|o_x| ~ U(10, 70), |o_y| ~ U(5, 40) px; k_y = k_t = 0.01 per px; S = 20-35 % of L and L ~
U{120..250} as the text has them (the code appends 20-35 % of T still frames to T ~
U{120..249}). The signs: a target right of centre needs a clockwise turn (omega_z < 0,
counter-clockwise positive), one below centre a descent (vz < 0).

Pitch, and why it must reach zero. The last moving frame (f = 0) is the still frames' crop,
pixel for pixel, so its label must be theirs, zero, and the labels before it should reach zero
continuously: under a mean-squared loss, one image labelled both 1.9 m/s and 0 teaches their
mean, a policy that creeps on instead of stopping. Two laws do this, and every frame with
f = 0 is labelled zero:

- Where the target's distance is unknown (a real recording's boxes), the thesis code's law:
  vx = k_p (k_z - z) with k_p = 0.45 m/s (its ``FORWARD_P`` = 0.3 x 1.5) and k_z = 2, i.e.
  0.45 m/s on the first frame, 0 at full zoom.
- Where it is known (simulated recordings), the expert's approach law at the distance the frame
  shows. A crop of fraction c upscaled by 1 / c magnifies the target by 1 / c, as seeing it from
  D c does (a pinhole image's size goes as 1 / distance), D being its distance in the source
  frame; the first frame already shows it from D c_0, not from D. So, with the middle of the
  expert's gain, stand-off and cruise-speed ranges and its slowing when off-centre,

      vx = clip(k_d (D c - d_s), 0, v_cruise) cos^2(beta),  beta = atan(d_x / F)

  (beta the bearing the frame shows, F the focal length in pixels at 256 wide), and the zoom
  is the one at which the last moving frame shows the target at the stand-off, k_z = D c_0 / d_s,
  where the expert holds still. Frames for which that zoom falls outside ``zoom_range`` are no
  sources: nearer than d_s k_min / c_0 there is almost nothing to approach, farther than d_s
  k_max / c_0 the last crop would be upscaled more than k_max / c_0 times (the thesis's is 3.5).
  The thesis's 0.45 (k_z - z) would give these frames labels unlike the expert's on real frames
  of the same look (it cruises at ~1.9 m/s and holds at ~1.4 m).

Balance: the thesis balanced the synthetic set "such that the mean control signal across all
generated data points was zero for the throttle and yaw channels". Here each new sequence takes
the offset signs that push the running yaw and throttle sums back towards zero (when its crop
fits the frame), so the means stay within one sequence's worth of zero; :func:`balance` reports
them.

Where the target is. A simulated recording knows: its ``meta.json`` has the drone's poses and
the camera, the target positions are in the long run's meta (a slice names its run), and
:func:`flymimic.drone.world.camera.project` gives the pixel. A real recording brings a CSV of target
boxes instead (``boxes.csv`` in the run folder, or one file for many runs with a ``run``
column): ``frame,x0,y0,x1,y1`` in pixels, one row per frame with the target in view.

Synthetic sequences are written as run folders in the recording format with ``"synthetic":
true`` in their meta; they are training-only (never in validation), as in the thesis. The thesis
code's own output (numbered folders ``0/``, ``1/``, ... without ``meta.json``) is recognised as
synthetic too, and never used as a source.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from flymimic.common.figures import save_figure
from flymimic.common.files import atomic_write_json
from flymimic.drone.data.recording import (
    RecordingError,
    frame_files,
    is_numbered_run,
    list_runs,
    read_frame,
    run_meta,
    write_run,
)
from flymimic.drone.policies.expert import ExpertConfig

THESIS_W, THESIS_H = 256, 144  # the offsets and gains of the thesis are in pixels of these frames


@dataclass
class SyntheticConfig:
    offset_x: tuple[float, float] = (10.0, 70.0)  # |o_x| px at 256 wide in the crop (thesis ch. 4)
    offset_y: tuple[float, float] = (5.0, 40.0)  # |o_y| px at 144 high in the crop (thesis ch. 4)
    # p_f, px at 256 wide: c_0 = 1 - 2.2 p_f / 256 (thesis code's frame_size_padding); None: the
    # mean of the four offset bounds (the code's fallback when it is not given)
    frame_size_padding: float | None = 50.0
    yaw_gain: float = 0.01  # k_y, rad/s per px of crop offset (thesis code YAW_P)
    throttle_gain: float = 0.01  # k_t, m/s per px of crop offset (thesis code THROT_ROLL_P)
    # where the target's distance is unknown: vx = k_p (k_z - z) with k_z = max_zoom
    max_zoom: float = 2.0  # thesis code
    pitch_gain: float = 0.45  # k_p, m/s per unit of zoom left (thesis code FORWARD_P = 0.3 x 1.5)
    # where it is known: the expert's approach law at the distance shown, the middle of its ranges
    approach_gain: float = float(np.mean(ExpertConfig.approach_gain))  # k_d, 1/s (0.7)
    standoff: float = float(np.mean(ExpertConfig.standoff))  # d_s, m (1.4)
    cruise_speed: float = float(np.mean(ExpertConfig.cruise_speed))  # v_cruise, m/s (1.9)
    hfov_deg: float = ExpertConfig.hfov_deg  # the camera's, for the bearing beta a frame shows
    # the zooms k_z = D c_0 / d_s allowed: sources 3.1-7.4 m away at the defaults
    zoom_range: tuple[float, float] = (1.25, 3.0)
    length: tuple[int, int] = (120, 250)  # L, frames (thesis ch. 4)
    still_fraction: tuple[float, float] = (0.20, 0.35)  # S / L (thesis ch. 4)
    margin: float = 4.0  # px the target's pixel keeps from the frame's edge
    attempts: int = 20  # offset draws per frame before another frame is tried

    def __post_init__(self) -> None:
        if not 0.0 < self.c0 <= 1.0:
            raise ValueError(
                f"frame_size_padding {self.frame_size_padding} leaves a start crop c_0 = "
                f"{self.c0:.3f}; it must be in (0, 1] (padding under {THESIS_W / 2.2:.1f} px)"
            )
        lo, hi = self.zoom_range
        if not (1.0 <= lo <= hi and self.max_zoom >= 1.0):
            raise ValueError(
                f"zooms must be >= 1 with zoom_range low <= high, got max_zoom {self.max_zoom}, "
                f"zoom_range {self.zoom_range}"
            )

    @property
    def c0(self) -> float:
        """The start crop c_0, a fraction of the frame's width and height."""
        pad = self.frame_size_padding
        if pad is None:
            pad = float(np.mean([*self.offset_x, *self.offset_y]))
        return float(1.0 - 2.2 * pad / THESIS_W)

    @property
    def focal(self) -> float:
        """F, the camera's focal length in pixels at 256 wide."""
        return float((THESIS_W / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2))


@dataclass
class SyntheticSequence:
    frames: np.ndarray  # uint8 [L, H, W, 3]
    commands: np.ndarray  # float32 [L, 4] (vx, vy, vz, omega_z)
    crops: np.ndarray  # [L, 4] (x0, y0, x1, y1) source pixels
    screen_offset: np.ndarray  # [L, 2] d = o f z / c_0, px at 256x144 (right, down)
    still: int  # frames at the end with the zero command
    offset: tuple[float, float]  # o, px at 256x144 in the crop
    zoom: float  # k_z, the last crop's zoom
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class CropGeometry:
    """The crops of one sequence and what they show; arrays over its L frames."""

    progress: np.ndarray  # f [L], 1 -> 0, 0 on the still frames
    zoom: np.ndarray  # z [L], 1 -> k_z
    crop_offset: np.ndarray  # o f [L, 2], px at 256x144 in the crop (right, down)
    screen_offset: np.ndarray  # d = o f z / c_0 [L, 2], px at 256x144 (right, down)
    crop_fraction: np.ndarray  # c = c_0 / z [L]
    crops: np.ndarray  # [L, 4] (x0, y0, x1, y1) source pixels


def final_zoom(config: SyntheticConfig, distance: float | None = None) -> float | None:
    """k_z: ``max_zoom`` where the target's distance is unknown; for one D m away, the zoom at
    which the crop shows it at the stand-off, D c_0 / d_s, or None outside ``zoom_range``."""
    if distance is None:
        return config.max_zoom
    k = distance * config.c0 / config.standoff
    lo, hi = config.zoom_range
    return float(k) if lo <= k <= hi else None


def crop_geometry(
    target: np.ndarray,
    size: tuple[int, int],
    offset: np.ndarray,
    length: int,
    still: int,
    zoom: float,
    config: SyntheticConfig,
) -> CropGeometry:
    """Algorithm 1's crops, the thesis code's way: the window c_0 (W, H) shifted by the crop
    offset o f, then zoomed by z about its own centre.

    target: p = (col, row) source pixel; size: (W, H); offset: o = (o_x, o_y) px at 256x144;
    zoom: k_z.
    """
    w, h = size
    scale = np.array([w / THESIS_W, h / THESIS_H])
    moving = length - still
    t = np.arange(1, length + 1, dtype=np.float64)
    f = np.clip((moving - t) / moving, 0.0, 1.0)  # still frames keep f = 0
    z = 1.0 + (zoom - 1.0) * (1.0 - f)
    o_f = np.asarray(offset, dtype=np.float64)[None, :] * f[:, None]
    c = config.c0 / z
    centre = np.asarray(target, dtype=np.float64)[None, :] - o_f * scale[None, :]
    half = np.stack([c * w / 2, c * h / 2], axis=1)
    return CropGeometry(
        progress=f,
        zoom=z,
        crop_offset=o_f,
        screen_offset=o_f * z[:, None] / config.c0,
        crop_fraction=c,
        crops=np.concatenate([centre - half, centre + half], axis=1),
    )


def fits(crops: np.ndarray, size: tuple[int, int]) -> bool:
    w, h = size
    return bool(
        (crops[:, 0] >= 0).all()
        and (crops[:, 1] >= 0).all()
        and (crops[:, 2] <= w).all()
        and (crops[:, 3] <= h).all()
    )


def pitch_for(
    geometry: CropGeometry, config: SyntheticConfig, distance: float | None = None
) -> np.ndarray:
    """vx [L]: k_p (k_z - z) without a distance; with the source's target ``distance`` D, the
    expert's approach law at the distance shown, clip(k_d (D c - d_s), 0, v_cruise) cos^2(beta)."""
    if distance is None:
        return config.pitch_gain * (geometry.zoom[-1] - geometry.zoom)
    shown = distance * geometry.crop_fraction
    beta = np.arctan(geometry.screen_offset[:, 0] / config.focal)
    approach = np.clip(config.approach_gain * (shown - config.standoff), 0.0, config.cruise_speed)
    return approach * np.cos(beta) ** 2


def commands_for(
    geometry: CropGeometry, config: SyntheticConfig, distance: float | None = None
) -> np.ndarray:
    """Algorithm 1's labels [L, 4]: vx from :func:`pitch_for`, vy = 0, vz = -k_t o_y f,
    omega_z = -k_y o_x f; zero where f = 0 (the last moving frame and the still frames, one
    crop)."""
    o_f = geometry.crop_offset
    vx = pitch_for(geometry, config, distance)
    cmd = np.stack(
        [vx, np.zeros_like(vx), -config.throttle_gain * o_f[:, 1], -config.yaw_gain * o_f[:, 0]],
        axis=1,
    )
    cmd[geometry.progress == 0.0] = 0.0
    return cmd.astype(np.float32)


def render_crops(image: np.ndarray, crops: np.ndarray) -> np.ndarray:
    """Each crop (sub-pixel box) of ``image`` [H, W, 3] upscaled to [H, W]: uint8 [L, H, W, 3]."""
    src = Image.fromarray(np.asarray(image, dtype=np.uint8))
    size = src.size
    return np.stack(
        [
            np.asarray(src.resize(size, Image.BILINEAR, box=tuple(float(v) for v in box)))
            for box in crops
        ]
    )


def synthetic_sequence(
    image: np.ndarray,
    target: tuple[float, float] | np.ndarray,
    rng: np.random.Generator,
    config: SyntheticConfig | None = None,
    signs: tuple[int, int] | None = None,
    distance: float | None = None,
) -> SyntheticSequence | None:
    """One sequence of Algorithm 1 from ``image`` [H, W, 3] with the target at pixel (col, row).

    ``signs``: the signs of (o_x, o_y) to use (balancing); None draws them. ``distance``: the
    target's distance in the source frame, m, where known (pitch then follows the approach law).
    Returns None when no offset drawn lets every crop fit inside the frame, or when the distance
    asks for a zoom outside ``zoom_range``.
    """
    config = config or SyntheticConfig()
    zoom = final_zoom(config, distance)
    if zoom is None:
        return None
    h, w = image.shape[:2]
    length = int(rng.integers(config.length[0], config.length[1] + 1))
    still = int(round(rng.uniform(*config.still_fraction) * length))
    target = np.asarray(target, dtype=np.float64)
    for _ in range(config.attempts):
        mag = np.array([rng.uniform(*config.offset_x), rng.uniform(*config.offset_y)])
        offset = mag * (
            np.array(signs, dtype=np.float64)
            if signs is not None
            else rng.choice([-1.0, 1.0], size=2)
        )
        geometry = crop_geometry(target, (w, h), offset, length, still, zoom, config)
        if fits(geometry.crops, (w, h)):
            return SyntheticSequence(
                frames=render_crops(image, geometry.crops),
                commands=commands_for(geometry, config, distance),
                crops=geometry.crops,
                screen_offset=geometry.screen_offset,
                still=still,
                offset=(float(offset[0]), float(offset[1])),
                zoom=zoom,
            )
    return None


def balance(commands: list[np.ndarray]) -> dict[str, float]:
    """Mean and mean magnitude of yaw rate and throttle over every frame of ``commands``."""
    all_cmd = np.concatenate(commands) if commands else np.zeros((0, 4))
    out = {}
    for name, j in (("throttle", 2), ("yaw", 3)):
        out[f"{name}_mean"] = float(all_cmd[:, j].mean()) if len(all_cmd) else 0.0
        out[f"{name}_mean_abs"] = float(np.abs(all_cmd[:, j]).mean()) if len(all_cmd) else 0.0
    return out


# ----------------------------------------------------------------- where the target is in a run
def read_boxes(
    file: str | Path, run: str | None = None
) -> dict[int, tuple[float, float, float, float]]:
    """frame -> (x0, y0, x1, y1) from a boxes CSV; with a ``run`` column, only that run's rows."""
    file = Path(file)
    with open(file, newline="") as fh:
        rows = list(csv.DictReader(fh))
    need = {"frame", "x0", "y0", "x1", "y1"}
    if not rows or not need <= set(rows[0]):
        raise RecordingError(
            f"{file}: expected a header with {','.join(sorted(need))} (and optionally run)"
        )
    out = {}
    for i, r in enumerate(rows, start=2):
        if "run" in r and run is not None and r["run"] != run:
            continue
        try:
            out[int(r["frame"])] = (float(r["x0"]), float(r["y0"]), float(r["x1"]), float(r["y1"]))
        except ValueError:
            raise RecordingError(f"{file}: line {i} is not numeric ({r})") from None
    return out


def _parent_meta(run: Path, meta: dict[str, Any]) -> dict[str, Any]:
    parent = run.parent / meta["slice_of"]
    try:
        return json.loads((parent / "meta.json").read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise RecordingError(
            f"run {run}: its meta names slice_of {meta['slice_of']!r}, "
            f"but {parent / 'meta.json'} cannot be read ({err})"
        ) from None


def simulated_targets(
    run: Path, meta: dict[str, Any], target: str | None = None
) -> dict[int, tuple[float, float, float, float, str]]:
    """frame -> (col, row, depth, distance, target name) for a simulated run, from its poses and
    camera: the run's current target (a slice's target, or the long run's segment), or only
    the frames where that is ``target``."""
    from flymimic.drone.world.camera import CameraConfig, project
    from flymimic.drone.world.drone_world import CAMERA_DROP
    from flymimic.drone.world.objects import TARGETS

    for key in ("poses", "camera"):
        if key not in meta:
            raise RecordingError(
                f"run {run}: meta.json has no {key!r}; "
                "a real recording needs a boxes CSV (boxes.csv or --boxes)"
            )
    cam = CameraConfig(
        **{k: meta["camera"][k] for k in ("width", "height", "hfov_deg", "tilt_deg")}
    )
    places = (_parent_meta(run, meta) if "slice_of" in meta else meta).get("targets", {})
    poses = np.asarray(meta["poses"], dtype=np.float64)  # [T, 5] t, x, y, z, yaw
    current: list[str | None] = [meta.get("target")] * len(poses)
    for seg in meta.get("segments", []):
        for i in range(seg["start"], min(seg["stop"], len(poses))):
            current[i] = seg["target"]
    out = {}
    for i, name in enumerate(current):
        if name is None or name not in places or (target is not None and name != target):
            continue
        xy = places[name]
        p = np.array([xy[0], xy[1], TARGETS[name].centre_height])
        eye = poses[i, 1:4] - np.array([0.0, 0.0, CAMERA_DROP])
        pix, depth = project(p[None], eye, float(poses[i, 4]), cam)
        out[i] = (
            float(pix[0, 0]),
            float(pix[0, 1]),
            float(depth[0]),
            float(np.linalg.norm(p - eye)),
            name,
        )
    return out


def target_pixels(
    run: Path, config: SyntheticConfig, target: str | None = None, boxes: str | Path | None = None
) -> dict[int, tuple[float, float, str | None, float | None]]:
    """frame -> (col, row, target name or None, distance in m or None) for the usable frames of
    ``run``: the target in front, inside the frame by ``margin`` px and (simulated) at a distance
    whose zoom to the stand-off is in ``zoom_range`` (:func:`final_zoom`; a boxes CSV gives no
    distance: its frames are all used)."""
    meta = run_meta(run)
    files = frame_files(run)
    if not files:
        return {}
    with Image.open(files[0]) as im:
        w, h = im.size
    pix: dict[int, tuple[float, float, str | None, float | None]] = {}
    if boxes is not None or (run / "boxes.csv").is_file():
        found = read_boxes(
            boxes if boxes is not None else run / "boxes.csv",
            run.name if boxes is not None else None,
        )
        pix = {
            i: ((b[0] + b[2]) / 2, (b[1] + b[3]) / 2, target, None)
            for i, b in found.items()
            if 0 <= i < len(files)
        }
    else:
        for i, (col, row, depth, dist, name) in simulated_targets(run, meta, target).items():
            if depth > 0.3 and final_zoom(config, dist) is not None:
                pix[i] = (col, row, name, dist)
    m = config.margin
    return {i: p for i, p in pix.items() if m <= p[0] <= w - m and m <= p[1] <= h - m}


# ----------------------------------------------------------------- the command
def synthesize(
    data: str | Path,
    out: str | Path,
    per_run: int = 2,
    seed: int = 0,
    config: SyntheticConfig | None = None,
    target: str | None = None,
    boxes: str | Path | None = None,
    control_hz: float = 10.0,
    progress: bool = False,
) -> dict[str, Any]:
    """Write ``per_run`` synthetic sequences per run under ``data`` to ``out`` (run folders
    ``out/<env>/syn_<run>_<k>``), plus ``out/summary.json`` and ``out/crops.png`` (Figure 4-1E).

    A slice whose long run is also under ``data`` is skipped (same frames). ``target`` keeps only
    frames of that target (the fine-tuning set of Algorithm 2).
    """
    config = config or SyntheticConfig()
    data, out = Path(data), Path(out)
    runs = [r for r in list_runs(data) if not _is_synthetic(r)]
    if not runs:
        raise RecordingError(f"{data}: no run folders (folders with data_out.csv) found")
    names = {r.parent / r.name for r in runs}
    rng = np.random.default_rng(seed)
    written: list[dict[str, Any]] = []
    commands: list[np.ndarray] = []
    sums = np.zeros(2)  # running sums of yaw and throttle, for the balance
    for run in _with_progress(runs, progress):
        meta = run_meta(run)
        if "slice_of" in meta and (run.parent / meta["slice_of"]) in names:
            continue
        pixels = target_pixels(run, config, target, boxes)
        if not pixels:
            continue
        env = meta.get("environment", run.parent.name)
        for k, i, image, seq in _balanced_sequences(run, pixels, per_run, rng, config, sums):
            folder = out / env / f"syn_{run.name}_{k:02d}"
            _write_sequence(folder, seq, run, i, pixels[i], env, config, control_hz)
            commands.append(seq.commands)
            written.append(
                {
                    "folder": str(folder),
                    "source_run": str(run),
                    "frame": i,
                    "length": len(seq.frames),
                    "still": seq.still,
                    "zoom": seq.zoom,
                }
            )
            if len(written) == 1:
                out.mkdir(parents=True, exist_ok=True)
                crops_figure(image, seq, out / "crops.png")
    summary = _summary(written, commands, len(runs), seed, target, config)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "summary.json", summary, indent=1)
    return summary


def _summary(
    written: list[dict[str, Any]],
    commands: list[np.ndarray],
    runs: int,
    seed: int,
    target: str | None,
    config: SyntheticConfig,
) -> dict[str, Any]:
    """``summary.json``: what was written, from how many runs, and the balance it reached."""
    return {
        "sequences": len(written),
        "frames": int(sum(s["length"] for s in written)),
        "runs": runs,
        "seed": seed,
        "target": target,
        "balance": balance(commands),
        "start_crop": config.c0,
        "config": asdict(config),
        "written": written,
    }


def _balanced_sequences(
    run: Path,
    pixels: dict[int, tuple[float, float, str | None, float | None]],
    per_run: int,
    rng: np.random.Generator,
    config: SyntheticConfig,
    sums: np.ndarray,
) -> Iterator[tuple[int, int, np.ndarray, SyntheticSequence]]:
    """Up to ``per_run`` sequences (k, source frame, its image, sequence) from random usable
    frames of ``run``, within ``20 per_run`` draws; ``sums`` (yaw, throttle) is updated in place
    with every sequence given out.

    yaw = -k_y d_x and throttle = -k_t d_y, so offsets of the sign of the running sums pull them
    back to zero; after 10 draws per sequence that fit no such offset, any signs will do.
    """
    files = frame_files(run)
    usable = sorted(pixels)
    made = 0
    for attempt in range(per_run * 20):
        if made == per_run:
            break
        i = usable[int(rng.integers(len(usable)))]
        image = read_frame(files[i])
        signs = (
            (1 if sums[0] >= 0 else -1, 1 if sums[1] >= 0 else -1)
            if attempt < (made + 1) * 10
            else None
        )
        seq = synthetic_sequence(
            image, pixels[i][:2], rng, config, signs=signs, distance=pixels[i][3]
        )
        if seq is None:
            continue
        yield made, i, image, seq
        sums += [seq.commands[:, 3].sum(), seq.commands[:, 2].sum()]
        made += 1


def _write_sequence(
    folder: Path,
    seq: SyntheticSequence,
    run: Path,
    frame: int,
    pixel: tuple[float, float, str | None, float | None],
    env: str,
    config: SyntheticConfig,
    control_hz: float,
) -> None:
    """One sequence as a train-only run folder whose meta names its source frame and crops."""
    write_run(
        folder,
        seq.frames,
        seq.commands,
        times=np.arange(len(seq.frames)) / control_hz,
        meta={
            "synthetic": True,
            "train_only": True,
            "environment": env,
            "source_run": str(run),
            "source_frame": frame,
            "target_pixel": list(pixel[:2]),
            "target_distance": pixel[3],
            "target": pixel[2],
            "offset_px": list(seq.offset),
            "start_crop": config.c0,
            "zoom": seq.zoom,
            "length": len(seq.frames),
            "still": seq.still,
            "crops": np.round(seq.crops, 3).tolist(),
            "config": asdict(config),
        },
    )


def _with_progress(runs: list[Path], progress: bool) -> Iterable[Path]:
    if not progress:
        return runs
    from tqdm import tqdm

    return tqdm(runs, desc="synthesizing", unit="run")


def _is_synthetic(run: Path) -> bool:
    """Marked synthetic in its meta, or the thesis code's numbered Algorithm 1 folder."""
    if is_numbered_run(run):
        return True
    try:
        return bool(json.loads((run / "meta.json").read_text()).get("synthetic"))
    except (OSError, json.JSONDecodeError):
        return False


def crops_figure(
    image: np.ndarray, seq: SyntheticSequence, path: str | Path, shown: int = 6
) -> Path:
    """Figure 4-1E: the source frame with successive crop windows, and the frames they make,
    each framed in its window's colour and labelled (dark text on a light box) with its frame
    index and command: forward and vertical speed (m/s) and yaw rate (rad/s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patheffects
    from matplotlib.patches import Rectangle

    moving = len(seq.frames) - seq.still
    picks = np.linspace(0, max(moving - 1, 0), shown - 1).round().astype(int).tolist() + [
        len(seq.frames) - 1
    ]
    fig = plt.figure(figsize=(2.2 * shown, 5.4))
    grid = fig.add_gridspec(2, shown, height_ratios=[2.2, 1])
    ax = fig.add_subplot(grid[0, :])
    ax.imshow(image)
    # no pale end of the colour map: every window must show on sky and on grass
    colours = plt.cm.plasma(np.linspace(0.0, 0.8, len(picks)))
    halo = [patheffects.withStroke(linewidth=3.0, foreground="white")]
    for k, colour in zip(picks, colours, strict=True):
        x0, y0, x1, y1 = seq.crops[k]
        box = Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.6, ec=colour)
        box.set_path_effects(halo)
        ax.add_patch(box)
    h, w = image.shape[:2]
    ax.set_title(
        f"crop windows of one synthetic sequence in its {w}x{h} px source frame: "
        f"{len(seq.frames)} frames, the last {seq.still} still; crop offset o = "
        f"({seq.offset[0]:.0f}, {seq.offset[1]:.0f}) px at {THESIS_W}x{THESIS_H}, "
        f"zoom to {seq.zoom:.2f}x",
        fontsize=10,
    )
    ax.axis("off")
    for j, (k, colour) in enumerate(zip(picks, colours, strict=True)):
        a = fig.add_subplot(grid[1, j])
        a.imshow(seq.frames[k])
        c = seq.commands[k]
        a.set_title(
            f"frame {k}\nvx {c[0]:.2f} m/s, vz {c[2]:+.2f} m/s\nyaw rate {c[3]:+.2f} rad/s",
            fontsize=7.5,
            color="0.1",
            bbox={"boxstyle": "round,pad=0.25", "fc": "0.95", "ec": colour, "lw": 1.5},
        )
        a.set_xticks([])
        a.set_yticks([])
        for spine in a.spines.values():
            spine.set_edgecolor(colour)
            spine.set_linewidth(2.5)
    return save_figure(fig, path, dpi=110)
