"""Where a drone policy looks: VisualBackProp saliency (thesis Algorithm 4, Figures 5-2 to 5-5)
and how much of it falls on the target.

The thesis compared saliency maps by eye. Here the world knows where the target truly is, so a
map gets a number too: with S_t the saliency of frame t (``nn/saliency.py``, upsampled to the
camera's resolution) and B_t the target's true screen box,

    in_box   = mean_t  sum_{p in B_t} S_t(p) / sum_p S_t(p)     over frames with the target in view
    box_area = mean_t  |B_t| / |image|                           the chance level

A uniform map scores exactly ``box_area``; a map that is all on the target scores 1. Pixels the
box cuts count with the fraction of their area inside it.

Chance is not the only baseline: an untrained CNN head's VisualBackProp map is not uniform
either (it lights up bright, high-contrast regions, and the target is one), so a trained
policy's score is reported beside its untrained head's, ``untrained_in_box``: the mean of the
in-box scores of :data:`UNTRAINED_SEEDS` heads of the same construction (``CNNHead`` with the
policy's head's config and pixel statistics, which ``ConvSequenceModel.adapt`` set from the
data before training) with weights freshly drawn from each seed. What training added is the
lift over that, not over ``box_area``.

The box. The target's primitives (the same solids the renderers draw,
``drone/world/objects.py``) are turned into mesh vertices and projected with
:func:`flymimic.drone.world.camera.project`; the box is their extent, clipped to the image.
Vertices behind the near plane are replaced by the points where the mesh's vertex-to-vertex
segments cross it, so a target the camera is inside of still gets the part of its extent in
front. Occlusion is ignored: a target behind a tree keeps its box (it is where the policy
*should* look).

    frames, boxes = record_sequence("urban_patio", seed=0, steps=40)   # the expert's flight
    maps = saliency(policy, frames)                                     # [T, 144, 256] in [0, 1]
    mass_in_box(maps, boxes)          # {"in_box": 0.31, "box_area": 0.02, "frames": 40}
    mass_in_box(untrained_saliency(policy, frames), boxes)              # the untrained baseline
    saliency_report({"ncp": ncp, "lstm": lstm}, ["training_woods", "urban_patio"], "out/")
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from flymimic.common.figures import save_figure
from flymimic.common.files import atomic_write_json
from flymimic.common.progress import bar_disabled
from flymimic.drone.data.frames import resize_frames
from flymimic.drone.eval.protocol import FlightSpec, ProtocolConfig, start_pose
from flymimic.drone.policies.base import truth_of
from flymimic.drone.policies.expert import ExpertPilot
from flymimic.drone.policies.learned import LearnedPolicy
from flymimic.drone.world.camera import project
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.geometry import Primitive, primitive_triangles
from flymimic.drone.world.objects import TARGETS
from flymimic.nn.cnn_head import CNNHead
from flymimic.nn.saliency import head_saliency

# (x0, y0, x1, y1) in camera pixels, (0, 0) the top-left corner of the top-left pixel
Box = tuple[float, float, float, float]
BOX_COLOUR = (255, 0, 255)  # magenta: absent from viridis and from the scenes
UNTRAINED_SEEDS = (0, 1, 2)  # the untrained heads' weight seeds


# ---------------------------------------------------------------- the target's true screen box


def target_primitives(world: DroneWorld, name: str | None = None) -> list[Primitive]:
    """The solids of target ``name`` (default: the current one) in the world's scene.

    ``scene.instantiate`` builds the targets first, in the order of ``scene.targets``; the
    target builders draw nothing at random, so rebuilding one at its place and yaw must give
    back the same solids, which is checked.
    """
    scene = world.scene
    if scene is None:
        raise RuntimeError("target_primitives: reset() the world first")
    name = name or world.target
    start = 0
    for other in scene.targets:
        if other == name:
            break
        x, y = scene.targets[other][:2]
        start += len(TARGETS[other].builder(x, y, 0.0, np.random.default_rng(0), {}))
    x, y = scene.targets[name][:2]
    yaw = scene.primitives[start].yaw if start < len(scene.primitives) else 0.0
    rebuilt = TARGETS[name].builder(x, y, yaw, np.random.default_rng(0), {})
    placed = scene.primitives[start : start + len(rebuilt)]
    same = len(placed) == len(rebuilt) and all(
        a.kind == b.kind and np.allclose(a.size, b.size) and np.allclose(a.anchor, b.anchor)
        for a, b in zip(placed, rebuilt, strict=True)
    )
    if not same:
        raise ValueError(
            f"target {name!r}: its solids are not where scene.instantiate puts targets "
            "(first, in scene.targets order)"
        )
    return placed


def target_box(world: DroneWorld, name: str | None = None) -> Box | None:
    """The true screen box (x0, y0, x1, y1) of target ``name`` (default: the current one) in
    camera pixels, clipped to the image; None when no part of it is in view."""
    cam = world.config.camera
    prims = target_primitives(world, name)
    points = np.unique(np.concatenate([primitive_triangles(p)[0] for p in prims]), axis=0)  # [V, 3]
    eye = world.camera_eye()
    _, depth = project(points, eye, world.state.yaw, cam)
    front = depth >= cam.near
    if not front.any():
        return None
    if not front.all():
        # the part of the convex hull in front of the near plane: front vertices plus the
        # crossings of every front-behind segment
        a, b = points[front], points[~front]
        da, db = depth[front][:, None], depth[~front][None, :]
        t = (da - cam.near) / (da - db)  # [A, B] in (0, 1]
        cross = a[:, None, :] + t[..., None] * (b[None, :, :] - a[:, None, :])
        points = np.concatenate([a, cross.reshape(-1, 3)])
    pix, _ = project(points, eye, world.state.yaw, cam)
    x0, y0 = np.clip(pix.min(axis=0), 0.0, [cam.width, cam.height])
    x1, y1 = np.clip(pix.max(axis=0), 0.0, [cam.width, cam.height])
    if x1 <= x0 or y1 <= y0:
        return None
    return (float(x0), float(y0), float(x1), float(y1))


def record_sequence(
    env: str,
    seed: int,
    steps: int,
    distance: float = 10.0,
    slot: str = "centre",
    world_config: WorldConfig | None = None,
    protocol: ProtocolConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The expert pilot's first ``steps`` frames from the protocol's start (``start_pose``) in
    environment ``env``, and the target's true boxes.

    Returns frames uint8 [T, H, W, 3] (T = steps; frame t is what the drone saw before its
    t-th command) and boxes [T, 4] (x0, y0, x1, y1), NaN where the target is out of view. The
    seed fixes the start, the scene sample, the wind and the pilot, so a seed gives the same
    sequence every time.
    """
    if steps < 1:
        raise ValueError(f"record_sequence: steps must be at least 1, got {steps}")
    flight = FlightSpec(seed=seed, slot=slot, distance=distance)
    world = DroneWorld(env, world_config)
    try:
        start = start_pose(
            world.spec, flight, protocol or ProtocolConfig(), world.config.camera.hfov_deg
        )
        frame = world.reset(seed, start)
        pilot = ExpertPilot(seed)
        dt = world.nominal_dt
        frames, boxes = [], []
        for t in range(steps):
            frames.append(np.array(frame, dtype=np.uint8))
            box = target_box(world)
            boxes.append(box if box is not None else (np.nan,) * 4)
            if t == steps - 1:
                break
            pilot.observe_truth(truth_of(world))
            frame, dt = world.step(np.asarray(pilot.act(frame, dt), dtype=np.float64).reshape(4))
    finally:
        world.close()
    return np.stack(frames), np.asarray(boxes, dtype=np.float64)


# ---------------------------------------------------------------- saliency and its score


def saliency(policy: LearnedPolicy, frames: np.ndarray, batch: int = 32) -> np.ndarray:
    """VisualBackProp of the policy's CNN head: frames uint8 [T, H, W, 3] -> float32 [T, H, W]
    in [0, 1], at the frames' size (:func:`head_maps`)."""
    return head_maps(policy.model.head, frames, batch)


def head_maps(head: CNNHead, frames: np.ndarray, batch: int = 32) -> np.ndarray:
    """VisualBackProp of a CNN head: frames uint8 [T, H, W, 3] -> float32 [T, H, W] in [0, 1].

    The frames are resized to the head's resolution as :meth:`LearnedPolicy.act` does, and each
    map is upsampled (bilinear) back to the frame's size, so it lines up with the frame.
    """
    frames = np.asarray(frames)
    if frames.ndim != 4:
        raise ValueError(f"saliency: expected frames [T, H, W, 3], got {frames.shape}")
    cfg = head.config
    device = next(head.parameters()).device
    size = tuple(frames.shape[1:3])
    out = []
    for i in range(0, len(frames), batch):
        x = resize_frames(torch.as_tensor(frames[i : i + batch]), cfg.height, cfg.width)
        s = head_saliency(head, x.to(device=device, dtype=torch.float32))
        if tuple(s.shape[1:]) != size:
            s = F.interpolate(s[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]
        out.append(s.clamp(0.0, 1.0).cpu().numpy().astype(np.float32))
    return np.concatenate(out) if out else np.zeros((0, *size), dtype=np.float32)


def untrained_head(head: CNNHead, seed: int) -> CNNHead:
    """A head of ``head``'s construction before training: its config and pixel statistics, its
    weights drawn afresh (``CNNHead.reset_parameters``) from ``seed``; in eval mode, on
    ``head``'s device. The global torch generator is left as it was."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        fresh = CNNHead(head.config)
    fresh.set_normalisation(head.mean, head.var)
    return fresh.to(next(head.parameters()).device).eval()


def untrained_saliency(
    policy: LearnedPolicy, frames: np.ndarray, seed: int = UNTRAINED_SEEDS[0]
) -> np.ndarray:
    """:func:`saliency` of the policy's head untrained (:func:`untrained_head` from ``seed``)."""
    return head_maps(untrained_head(policy.model.head, seed), frames)


def scored_against_untrained(
    policy: LearnedPolicy,
    frames: np.ndarray,
    boxes: np.ndarray,
    seeds: Sequence[int] = UNTRAINED_SEEDS,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The policy's saliency maps [T, H, W] and their :func:`mass_in_box` score with the
    untrained baseline beside it: ``untrained_in_box`` (the mean over ``seeds`` of the untrained
    heads' in-box scores; None with no frame scored) and ``untrained_in_box_each`` (per seed)."""
    maps = saliency(policy, frames)
    score = mass_in_box(maps, boxes)
    each = [mass_in_box(untrained_saliency(policy, frames, s), boxes)["in_box"] for s in seeds]
    scored = [v for v in each if v is not None]
    score["untrained_in_box"] = float(np.mean(scored)) if scored else None
    score["untrained_in_box_each"] = each
    score["untrained_seeds"] = list(seeds)
    return maps, score


def _coverage(lo: float, hi: float, n: int) -> np.ndarray:
    """Fraction of each of the n unit pixels [j, j + 1) inside [lo, hi]: [n]."""
    j = np.arange(n, dtype=np.float64)
    return np.clip(np.minimum(j + 1.0, hi) - np.maximum(j, lo), 0.0, 1.0)


def mass_in_box(saliency_maps: np.ndarray, boxes: np.ndarray) -> dict[str, Any]:
    """Fraction of saliency mass inside the target's box, and its chance level.

    saliency_maps: [T, H, W], non-negative; boxes: [T, 4] (x0, y0, x1, y1) pixels, NaN rows for
    frames without the target (skipped). Returns ``{"in_box": mean fraction of each map's sum
    inside its box, "box_area": mean fraction of the image the box covers, "frames": frames
    scored}``; a uniform map scores in_box = box_area, so in_box / box_area is the map's gain
    over chance. A map that sums to zero (a constant map, once normalised) counts as uniform.
    With no frame scored, in_box and box_area are None.
    """
    maps = np.asarray(saliency_maps, dtype=np.float64)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if maps.ndim != 3 or len(maps) != len(boxes):
        raise ValueError(
            "mass_in_box: expected maps [T, H, W] and boxes [T, 4], "
            f"got {maps.shape} and {boxes.shape}"
        )
    _, h, w = maps.shape
    in_box, area = [], []
    for s, (x0, y0, x1, y1) in zip(maps, boxes, strict=True):
        if not np.isfinite([x0, y0, x1, y1]).all():
            continue
        wy, wx = _coverage(y0, y1, h), _coverage(x0, x1, w)
        frac = wy.sum() * wx.sum() / (h * w)
        total = s.sum()
        in_box.append(float(wy @ s @ wx / total) if total > 0 else frac)
        area.append(frac)
    n = len(in_box)
    return {
        "in_box": float(np.mean(in_box)) if n else None,
        "box_area": float(np.mean(area)) if n else None,
        "frames": n,
    }


# ---------------------------------------------------------------- pictures


def overlay(
    frame: np.ndarray,
    saliency_map: np.ndarray | None,
    box: Sequence[float] | None = None,
    alpha: float = 0.6,
) -> np.ndarray:
    """The frame [H, W, 3] with the saliency map [H, W] in [0, 1] blended over it as a viridis
    heat map (dark: least contribution, yellow: most, as in Figures 5-3 to 5-5) and ``box``
    (x0, y0, x1, y1) outlined; ``saliency_map`` None draws the box on the frame alone. uint8."""
    from matplotlib import colormaps
    from PIL import Image, ImageDraw

    frame = np.asarray(frame, dtype=np.uint8)
    if saliency_map is None:
        img = frame.astype(np.float32)
    else:
        s = np.asarray(saliency_map, dtype=np.float32)
        if s.shape != frame.shape[:2]:
            raise ValueError(
                f"overlay: saliency map {s.shape} does not match frame {frame.shape[:2]}"
            )
        heat = colormaps["viridis"](np.clip(s, 0.0, 1.0))[..., :3] * 255.0
        img = (1.0 - alpha) * frame.astype(np.float32) + alpha * heat
    out = Image.fromarray(np.clip(img + 0.5, 0, 255).astype(np.uint8))
    if box is not None and np.isfinite(box).all():
        x0, y0, x1, y1 = (float(v) for v in box)
        ImageDraw.Draw(out).rectangle(
            (round(x0), round(y0), max(round(x1) - 1, round(x0)), max(round(y1) - 1, round(y0))),
            outline=BOX_COLOUR,
        )
    return np.asarray(out)


def _picks(boxes: np.ndarray, k: int) -> list[int]:
    """k frame indices spread over the sequence, among frames with the target when there are any."""
    seen = np.flatnonzero(np.isfinite(boxes).all(axis=1))
    pool = seen if len(seen) else np.arange(len(boxes))
    return sorted(
        {int(pool[i]) for i in np.linspace(0, len(pool) - 1, min(k, len(pool))).round().astype(int)}
    )


def saliency_grid(
    rows: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]],
    path: str | Path,
    frames_per_cell: int = 3,
    untrained: Mapping[str, Mapping[str, float | None]] | None = None,
) -> Path:
    """A PNG like Figures 5-2 to 5-5: the top row the input frames (target box outlined), then
    one row per architecture with its saliency overlays; a group of ``frames_per_cell`` columns
    per environment, with each row's in-box score and the chance level in the group's corner.

    rows: arch -> env -> (frames [T, H, W, 3], maps [T, H, W], boxes [T, 4]); every arch has the
    same environments, and the frames of one environment are the same for all archs.
    untrained: arch -> env -> the untrained head's in-box score, shown beside the arch's.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    archs, envs = _grid_axes(rows)
    picks = {e: _picks(np.asarray(rows[archs[0]][e][2]), frames_per_cell) for e in envs}
    cols = [(e, t) for e in envs for t in picks[e]]
    h, w = np.asarray(rows[archs[0]][envs[0]][0]).shape[1:3]
    cell = 1.9
    fig, axes = plt.subplots(
        1 + len(archs),
        len(cols),
        figsize=(cell * len(cols), cell * h / w * (1 + len(archs)) + 0.6),
        squeeze=False,
    )
    for j, (e, t) in enumerate(cols):
        first = t == picks[e][0]  # the group's first column carries its labels
        frames, _, boxes = rows[archs[0]][e]
        axes[0, j].imshow(overlay(frames[t], None, boxes[t]))
        axes[0, j].set_title(f"{e}\nframe {t}" if first else f"\nframe {t}", fontsize=7, loc="left")
        for i, a in enumerate(archs, start=1):
            frames, maps, boxes = rows[a][e]
            axes[i, j].imshow(overlay(frames[t], maps[t], boxes[t]))
            if first:
                base = (untrained or {}).get(a, {}).get(e)
                _label_score(axes[i, j], maps, boxes, base)
    for i, label in enumerate(["input", *archs]):
        axes[i, 0].set_ylabel(label, fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        "VisualBackProp saliency (dark: least contribution, yellow: most); "
        "magenta: the target's true box",
        fontsize=8,
    )
    return save_figure(fig, path, dpi=150)


def _grid_axes(
    rows: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]],
) -> tuple[list[str], list[str]]:
    """The grid's architectures (rows) and environments (column groups), checked to agree."""
    archs = list(rows)
    if not archs:
        raise ValueError("saliency_grid: no architectures given")
    envs = list(rows[archs[0]])
    for a in archs:
        if list(rows[a]) != envs:
            raise ValueError(
                f"saliency_grid: {a!r} has environments {list(rows[a])}, expected {envs}"
            )
    return archs, envs


def _label_score(
    ax: Any, maps: np.ndarray, boxes: np.ndarray, untrained: float | None = None
) -> None:
    """The in-box score of one arch on one environment, its untrained head's (when given) and
    the chance level, in the corner."""
    score = mass_in_box(maps, boxes)
    if score["frames"]:
        base = f"untrained {untrained:.2f}, " if untrained is not None else ""
        label = f"in box {score['in_box']:.2f} ({base}chance {score['box_area']:.2f})"
        ax.text(
            2,
            2,
            label,
            fontsize=5,
            color="white",
            va="top",
            bbox={"facecolor": "black", "alpha": 0.6, "pad": 1, "lw": 0},
        )


# ---------------------------------------------------------------- the report


def saliency_report(
    policies: Mapping[str, LearnedPolicy],
    envs: Sequence[str],
    out_dir: str | Path,
    steps: int = 40,
    seed: int = 0,
    distance: float = 10.0,
    frames_per_cell: int = 3,
    world_config: WorldConfig | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Saliency of every policy on one expert sequence per environment, scored and drawn.

    Each environment's sequence (:func:`record_sequence` from ``seed``, centre slot, ``distance``
    m) is flown once and shown to every policy. Writes ``out_dir/saliency.png`` (the grid) and
    ``out_dir/saliency.json`` (what this returns): ``{name: {env: {"in_box", "box_area",
    "frames", "untrained_in_box", "untrained_in_box_each", "untrained_seeds"}}, "figure": path of
    the PNG}`` (:func:`scored_against_untrained`).
    """
    if "figure" in policies:
        raise ValueError(
            "saliency_report: 'figure' is a key of the report; name that policy otherwise"
        )
    if not policies or not envs:
        raise ValueError(
            "saliency_report: need at least one policy and one environment, "
            f"got {list(policies)} and {list(envs)}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {
        name: {} for name in policies
    }
    report: dict[str, Any] = {name: {} for name in policies}
    bar = tqdm(
        total=len(envs) * len(policies),
        desc="saliency",
        unit="map set",
        disable=bar_disabled(progress),
    )
    for env in envs:
        frames, boxes = record_sequence(
            env, seed, steps, distance=distance, world_config=world_config
        )
        for name, policy in policies.items():
            maps, report[name][env] = scored_against_untrained(policy, frames, boxes)
            rows[name][env] = (frames, maps, boxes)
            bar.update()
    bar.close()
    untrained = {
        name: {env: score["untrained_in_box"] for env, score in report[name].items()}
        for name in policies
    }
    report["figure"] = str(saliency_grid(rows, out / "saliency.png", frames_per_cell, untrained))
    atomic_write_json(out / "saliency.json", report)
    return report
