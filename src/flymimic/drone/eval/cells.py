"""A flight cell: one policy flown from one set of starts in one scene, kept on disk.

    key = cell_key("runs/b/dagger/cfc", "urban_patio", renderer="auto")
    summary = fly_cell(folder, key, policy_factory(key["candidate"]), balanced_flights(20, 0),
                       "cfc", workers=2)

A cell's ``summary.json`` (written atomically) carries its key: the policy's name, a digest of
its checkpoint files, the scene, a digest of the parsed scene spec and the renderer. A cell on
disk is read back only if its key and its starts (seed, slot, distance of every flight) are
these, so a policy trained again, an edited scene, another renderer or other starts are flown
again, and a re-flown cell keeps no flight files of its old starts. The benchmark's table cells
and ``drone select``'s candidates are such cells.

:func:`policy_factory` makes the picklable policy maker the flight workers need from a policy's
name: ``expert`` (or None), ``hover``, ``threshold`` (the colour-threshold baseline), or a
trained run or checkpoint folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flymimic.common.files import atomic_write_json, atomic_write_text
from flymimic.drone.eval.protocol import (
    FlightResult,
    FlightSpec,
    ProtocolConfig,
    flight_file,
    flight_starts,
    run_flights,
    summarise,
    summary_table,
)
from flymimic.drone.world.drone_world import WorldConfig
from flymimic.drone.world.scene import load_scene
from flymimic.train.checkpoints import trained_checkpoint

EXPERT = "expert"
HOVER = "hover"
THRESHOLD = "threshold"
SCRIPTED = (EXPERT, HOVER, THRESHOLD)  # policies by name, no files


class Hover:
    """Picklable factory of hover policies (a do-nothing baseline: scores timeout)."""

    def __call__(self, seed: int):  # noqa: ANN204
        from flymimic.drone.policies.base import HoverPolicy

        return HoverPolicy()


def policy_factory(policy: str | Path | None, device: str = "cpu", serve_rate: float = 10.0) -> Any:
    """The picklable policy maker for the flight workers: None or "expert" the expert pilot,
    "hover" the hover baseline, "threshold" the colour-threshold baseline, a ``.onnx`` file an
    exported policy flown through the real-time runner at ``serve_rate`` Hz, else the trained
    policy in that folder (not loaded here), run on ``device``."""
    if policy is None or str(policy) == EXPERT:
        from flymimic.drone.policies.expert import ExpertFactory

        return ExpertFactory()
    if str(policy) == HOVER:
        return Hover()
    if str(policy) == THRESHOLD:
        from flymimic.drone.policies.threshold import ThresholdFactory

        return ThresholdFactory()
    if str(policy).endswith(".onnx"):
        from flymimic.drone.policies.onnx import OnnxPolicyFactory

        return OnnxPolicyFactory(policy, rate_hz=serve_rate)
    from flymimic.drone.policies.learned import PolicyFactory

    return PolicyFactory(policy, device=device)


def checkpoint_digest(policy: str | Path) -> str:
    """Of the files a policy loads from, so a folder trained again is flown again."""
    if str(policy) in SCRIPTED:  # no files: the pilot is its code, so an edited pilot flies again
        return _pilot_digest(str(policy))
    h = hashlib.sha256()
    if Path(policy).is_file():  # an exported .onnx policy: the file is all it loads
        h.update(Path(policy).read_bytes())
        return h.hexdigest()[:16]
    for f in sorted(p for p in trained_checkpoint(policy).iterdir() if p.is_file()):
        h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()[:16]


def _pilot_digest(name: str) -> str:
    """Of the source of a policy flown by name (hover is defined here)."""
    import importlib

    module = {EXPERT: "expert", THRESHOLD: "threshold"}.get(name)
    if module is None:
        return name
    source = importlib.import_module(f"flymimic.drone.policies.{module}").__file__
    return f"{name}-{hashlib.sha256(Path(source).read_bytes()).hexdigest()[:12]}"


def rules_digest() -> str:
    """Of the protocol's rules and the drone's body (what counts as a crash, a success, a start),
    so cells flown under other rules are flown again."""
    rules = {
        "protocol": dataclasses.asdict(ProtocolConfig()),
        "world": dataclasses.asdict(WorldConfig()),
    }
    return hashlib.sha256(json.dumps(rules, sort_keys=True, default=str).encode()).hexdigest()[:16]


def scene_digest(scene: str) -> str:
    """Of the parsed spec, so an edited scene file is flown again."""
    spec = json.dumps(dataclasses.asdict(load_scene(scene)), sort_keys=True, default=str)
    return hashlib.sha256(spec.encode()).hexdigest()[:16]


def cell_key(policy: str | Path | None, scene: str, renderer: str) -> dict[str, Any]:
    """What a cell on disk must have been flown with to be read back."""
    name = EXPERT if policy is None else str(policy)
    return {
        "candidate": name,
        "checkpoint_digest": checkpoint_digest(name),
        "scene": scene,
        "scene_digest": scene_digest(scene),
        "renderer": renderer,
        "rules_digest": rules_digest(),
    }


def fly_key(
    policies: list[str | Path],
    scene: str,
    renderer: str,
    reduce: str | None = None,
    serve_rate: float = 10.0,
) -> dict[str, Any]:
    """:func:`cell_key` of ``drone fly``'s policy; of an ensemble (two or more policies), every
    member's name and digest and how they are combined. An exported (``.onnx``) policy flies
    through the real-time runner, so its ``serve_rate`` is part of what it was flown with."""
    if len(policies) == 1:
        key = cell_key(policies[0], scene, renderer)
        if str(policies[0]).endswith(".onnx"):
            key["serve_rate"] = float(serve_rate)
        return key
    names = [str(p) for p in policies]
    return {
        "candidate": names,
        "checkpoint_digest": [checkpoint_digest(n) for n in names],
        "reduce": reduce or "mean",
        "scene": scene,
        "scene_digest": scene_digest(scene),
        "renderer": renderer,
        "rules_digest": rules_digest(),
    }


def flown_before(
    folder: Path, key: dict[str, Any], flights: list[FlightSpec]
) -> dict[str, Any] | None:
    """The cell's summary if it was flown with ``key`` from exactly ``flights``' starts."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):  # none yet, or cut off by a stopped run
        return None
    starts = flight_starts([dataclasses.asdict(f) for f in flights])
    same = (
        all(summary.get(k) == v for k, v in key.items())
        and flight_starts(summary["per_flight"]) == starts
    )
    return summary if same else None


def write_cell(folder: Path, results: list[FlightResult], summary: dict[str, Any]) -> None:
    """FOLDER/flights/flight_SEED_Dm.json, FOLDER/summary.md, and FOLDER/summary.json last and
    atomically: a cell cut off while written has no summary, so it is flown again."""
    (folder / "flights").mkdir(parents=True, exist_ok=True)
    for r in results:
        atomic_write_json(flight_file(folder, r), dataclasses.asdict(r), indent=None)
    atomic_write_text(folder / "summary.md", summary_table(summary))
    atomic_write_json(folder / "summary.json", summary)


def fly_cell(
    folder: Path,
    key: dict[str, Any],
    factory: Any,
    flights: list[FlightSpec],
    name: str,
    world_cfg: WorldConfig | None = None,
    workers: int = 1,
    video: bool = False,
    progress: bool = False,
    fly: Callable[..., list[FlightResult]] = run_flights,
) -> dict[str, Any]:
    """The summary of the policy ``factory`` makes (``key``'s candidate) flown from ``flights``
    in ``key["scene"]``: read back from ``folder``, or flown by ``fly`` (:func:`run_flights`'s
    signature) and written there; ``name``: the policy's name in the summary."""
    summary = flown_before(folder, key, flights)
    if summary is not None:
        return summary
    shutil.rmtree(folder / "flights", ignore_errors=True)  # no files of old starts
    scene = key["scene"]
    video_dir = folder / "videos" if video else None
    results = fly(
        scene,
        factory,
        flights,
        world_cfg=world_cfg,
        workers=workers,
        video_dir=video_dir,
        progress=progress,
    )
    summary = {**summarise(results, Path(scene).stem, name), **key}
    summary["written"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    write_cell(folder, results, summary)
    return json.loads((folder / "summary.json").read_text())  # as a later reader finds it
