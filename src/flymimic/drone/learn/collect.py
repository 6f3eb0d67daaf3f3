"""Demonstration collection: long runs that visit the five targets in turn, and their slices.

As in the thesis (Data Collection, Data Preparation), each run starts in a clearing among
the five targets (red bag, red camping chair, orange storage box, black case, burgundy RC
car), and the expert flies to each in a random order: searches for it, approaches to about
1-2 m, centres it and holds a few seconds. The long run is written as one run folder, and
the approach to each target as its own run folder (the per-target slices), with frames
hard-linked rather than copied. A slice starts where the search ends (after the last frame in
which the expert turned to find the target rather than flew towards it), because the thesis
spliced out "the approach to each of the five targets" to rid the task of the searching's
ambiguity: while the target is out of view, which way the pilot turns cannot be seen in the
frame, and such turning was about a quarter of each segment. Labels are the IMU-like
measured body-frame velocities and yaw rate (Data Collection: "obtained from the onboard
IMU"); ``labels="command"`` stores the expert's commands instead, which lead the measured
motion by the flight controller's lag.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.files import atomic_write_json
from flymimic.common.progress import bar_disabled
from flymimic.drone.data.recording import RunWriter, write_slice
from flymimic.drone.policies.base import Truth
from flymimic.drone.policies.expert import ExpertConfig, ExpertPilot
from flymimic.drone.world.drone_world import LABEL_SOURCES, DroneWorld, Start, frame_label

MAX_TIME_PER_TARGET = 45.0  # s; a target not held by then is given up and the run moves on


def target_layout(world: DroneWorld, seed: int) -> dict[str, tuple[float, float]]:
    """Five targets spread around the clearing, on the scene's collection ring."""
    spec = world.spec
    rng = np.random.default_rng([seed, 5])
    names = list(spec.collect_targets)
    n = len(names)
    base = rng.uniform(0, 2 * np.pi)
    out = {}
    for k, name in enumerate(names):
        a = base + 2 * np.pi * k / n + rng.uniform(-0.25, 0.25) * 2 * np.pi / n
        r = rng.uniform(*spec.collect_ring)
        out[name] = (float(r * np.cos(a)), float(r * np.sin(a)))
    return out


def _fly_to_targets(
    world: DroneWorld,
    pilot: ExpertPilot,
    writer: RunWriter,
    order: list[str],
    frame: np.ndarray,
    labels: str,
    time_per_target: float,
) -> tuple[list[list[float]], list[dict[str, Any]]]:
    """The expert flies to each target of ``order`` in turn from ``frame``, every frame written
    with its ``labels``; returns the poses and the segments (each target's rows)."""
    poses: list[list[float]] = []
    segments: list[dict[str, Any]] = []
    dt = world.nominal_dt
    for name in order:
        pilot.new_target()
        first, t0 = len(writer), world.time
        approach = first  # the row after the last searching one: where the approach begins
        while not pilot.done and world.time - t0 < time_per_target:
            s = world.state
            pilot.observe_truth(
                Truth(world.time, s.position.copy(), s.yaw, world.target_position(name))
            )
            cmd = pilot.act(frame, dt)
            if pilot.phase == "search":
                approach = len(writer) + 1
            writer.add(frame, frame_label(world, cmd, labels), world.time)
            poses.append(
                [round(world.time, 4), *(round(float(v), 4) for v in s.position), round(s.yaw, 4)]
            )
            frame, dt = world.step(cmd)
        stop = len(writer)
        approach = min(approach, stop)
        segments.append(
            {
                "target": name,
                "start": first,
                "approach": approach,
                "stop": stop,
                "held": bool(pilot.done),
            }
        )
    return poses, segments


def _run_meta(world: DroneWorld, seed: int, labels: str) -> dict[str, Any]:
    """What a run's meta says of its world and labels."""
    camera = world.config.camera
    return {
        "environment": world.spec.name,
        "variant": world.scene.variant,
        "seed": seed,
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "hfov_deg": camera.hfov_deg,
            "tilt_deg": camera.tilt_deg,
        },
        "control_hz": world.config.control_hz,
        "labels": labels,
    }


def _write_slices(out: Path, meta: dict[str, Any]) -> None:
    """Each target's approach (from the search's end) as its own run folder ``out_<target>``."""
    shared = {k: meta[k] for k in ("environment", "variant", "seed", "camera", "control_hz")}
    for seg in meta["segments"]:
        a, b = seg["approach"], seg["stop"]
        if b - a < 2:
            continue  # never got out of the search: no approach to slice
        write_slice(
            out,
            out.parent / f"{out.name}_{seg['target']}",
            a,
            b,
            meta={
                **shared,
                "labels": meta["labels"],
                "target": seg["target"],
                "slice_of": out.name,
                "rows": [a, b],
                "poses": meta["poses"][a:b],
            },
        )


def collect_run(
    world: DroneWorld,
    seed: int,
    out: str | Path,
    expert_config: ExpertConfig | None = None,
    labels: str = "imu",
    time_per_target: float = MAX_TIME_PER_TARGET,
) -> dict[str, Any]:
    """Fly and write one long run to ``out`` plus ``out_<target>`` slices; returns its meta.
    ``labels``: "imu" (the thesis's: measured body-frame velocities and yaw rate) or "command"
    (the expert's commands, clipped to the flight controller's limits); ``time_per_target``: s
    the expert has to hold a target before it gives it up."""
    if labels not in LABEL_SOURCES:
        raise ValueError(f"labels: expected one of {LABEL_SOURCES}, got {labels!r}")
    if time_per_target <= 0:
        raise ValueError(f"time_per_target: must be more than 0 s, got {time_per_target}")
    out = Path(out)
    layout = target_layout(world, seed)
    rng = np.random.default_rng([seed, 6])
    order = [list(layout)[i] for i in rng.permutation(len(layout))]
    pts = [np.zeros(2)] + [np.array(layout[n]) for n in order]
    corridors = [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]
    start = Start(
        position=np.array([0.0, 0.0, rng.uniform(1.4, 2.2)]), yaw=float(rng.uniform(-np.pi, np.pi))
    )
    frame = world.reset(seed, start, targets=layout, corridors=corridors)
    pilot = ExpertPilot(seed, expert_config, hold_forever=False)
    writer = RunWriter(out)
    poses, segments = _fly_to_targets(world, pilot, writer, order, frame, labels, time_per_target)
    base = _run_meta(world, seed, labels)
    meta = {
        **{k: base[k] for k in ("environment", "variant", "seed")},
        "targets": {k: list(v) for k, v in layout.items()},
        "order": order,
        "segments": segments,
        "poses": poses,
        "pose_columns": ["t", "x", "y", "z", "yaw"],
        **{k: base[k] for k in ("camera", "control_hz", "labels")},
        "time_per_target": time_per_target,
    }
    writer.close()
    _write_slices(out, meta)
    atomic_write_json(out / "meta.json", meta, indent=None)  # last: the run is finished
    return meta


def collect_runs(
    world: DroneWorld,
    root: Path,
    flights: int,
    seed: int,
    labels: str = "imu",
    time_per_target: float = MAX_TIME_PER_TARGET,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """``flights`` long runs (run i: seed ``seed + i``) into ``root/run_NNNN`` and their slices;
    returns their metas.

    Collecting again into the same ``root`` resumes: a finished run (its ``meta.json``, written
    last) is kept and not flown again, and a run cut off before it finished is removed with its
    slices and flown again. A finished run collected otherwise (another scene, labels or
    ``time_per_target``) is refused by name rather than mixed with these."""
    from tqdm import tqdm

    root.mkdir(parents=True, exist_ok=True)
    seeds = range(seed, seed + flights)
    settings = {
        "environment": world.spec.name,
        "labels": labels,
        "time_per_target": time_per_target,
    }
    bar = tqdm(
        seeds, desc=f"collecting {world.spec.name}", unit="run", disable=bar_disabled(progress)
    )
    metas = []
    for s in bar:
        out = root / f"run_{s:04d}"
        meta = finished_run(out, {**settings, "seed": s})
        if meta is None:
            _remove_unfinished(out, world.spec.collect_targets)
            meta = collect_run(world, s, out, labels=labels, time_per_target=time_per_target)
        metas.append(meta)
    return metas


def finished_run(out: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The meta of the finished run ``out``, None if it is not finished; a ValueError if it was
    collected with other ``settings`` (a key absent from an older run's meta is not compared)."""
    try:
        meta = json.loads((out / "meta.json").read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise ValueError(f"{out / 'meta.json'}: not readable ({err}); remove the run") from None
    for k, v in settings.items():
        if k in meta and meta[k] != v:
            raise ValueError(
                f"{out}: collected with {k} {meta[k]!r}, this collection asks for {v!r}; "
                "collect into another --out or remove the run"
            )
    return meta


def _remove_unfinished(out: Path, targets: list[str]) -> None:
    """An unfinished run's folder and its slices' (``out_<target>``), our own partial output."""
    for folder in [out, *(out.parent / f"{out.name}_{t}" for t in targets)]:
        shutil.rmtree(folder, ignore_errors=True)
