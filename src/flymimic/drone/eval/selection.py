"""Choosing among trained policies by flying them in a validation scene.

    selection = select_policies(["runs/s0/dagger/cfc", "runs/s100/dagger/cfc", ...],
                                "docs/scenes/heldout_plaza.yaml", flights=100, top=3, out="runs/select")
    selection["chosen"]       # the top three, to fly as one ensemble in the test scene

Seeds of one recipe spread from 25 to 72 % on the patio, and nothing a training reports ranks
them: DAgger's last-round successes, the cloning loss and flights in the training scene itself
were flat across seeds (docs/drone.md). Flying them in a scene that is neither the training
scene nor the test is the measure left; the held-out plaza's ranking of eight seeds matched the
patio's (Spearman 0.80 and 0.87 on two sets of starts). Every candidate flies the same starts;
they are ranked by successes, ties kept in the order given, so a rule fixed before the flights
stays fixed. A candidate whose flights are already in ``out`` (the same checkpoint files, scene
spec, renderer and starts) is not flown again, so a stopped selection resumes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flymimic.common.stats import wilson_interval
from flymimic.drone.eval.protocol import (
    balanced_flights,
    flight_starts,
    run_flights,
    summarise,
    write_results,
)
from flymimic.drone.policies.ensemble import REDUCTIONS
from flymimic.drone.policies.learned import PolicyFactory
from flymimic.drone.world.drone_world import WorldConfig
from flymimic.drone.world.scene import load_scene
from flymimic.train.checkpoints import trained_checkpoint


def rank_candidates(summaries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of (policy, successes, flights, success_rate, interval), most successes first; the
    sort is stable, so equal candidates keep the order they were given in."""
    rows = []
    for s in summaries:
        wins = sum(f["outcome"] == "success" for f in s["per_flight"])
        n = len(s["per_flight"])
        lo, hi = wilson_interval(wins, n)
        rows.append(
            {
                "policy": s["candidate"],
                "successes": wins,
                "flights": n,
                "success_rate": wins / n if n else 0.0,
                "interval": [lo, hi],
            }
        )
    return sorted(rows, key=lambda r: -r["successes"])


def _checkpoint_digest(policy: str) -> str:
    """Of the files a policy loads from, so a folder trained again is flown again."""
    h = hashlib.sha256()
    for f in sorted(p for p in trained_checkpoint(policy).iterdir() if p.is_file()):
        h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()[:16]


def _scene_digest(scene: str) -> str:
    """Of the parsed spec, so an edited scene file is flown again."""
    spec = json.dumps(dataclasses.asdict(load_scene(scene)), sort_keys=True, default=str)
    return hashlib.sha256(spec.encode()).hexdigest()[:16]


def _flown_before(
    folder: Path, key: dict[str, Any], starts: list[tuple[int, str, float]]
) -> dict[str, Any] | None:
    path = folder / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):  # none yet, or cut off by a stopped run
        return None
    same = (
        all(summary.get(k) == v for k, v in key.items())
        and flight_starts(summary["per_flight"]) == starts
    )
    return summary if same else None


def select_policies(
    candidates: Sequence[str | Path],
    scene: str,
    out: str | Path,
    flights: int = 100,
    seed: int = 0,
    top: int = 3,
    reduce: str = "median",
    workers: int = 1,
    world_cfg: WorldConfig | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Fly each candidate ``flights`` times in ``scene`` (starts ``seed`` … ``seed + flights - 1``),
    rank them and keep the ``top``; writes OUT/candidate_NN/ per candidate and OUT/selection.json."""
    names = [str(c) for c in candidates]
    if len(set(names)) != len(names):
        raise ValueError(f"a candidate is given twice: {names}")
    if not 1 <= top <= len(names):
        raise ValueError(
            f"top must be between 1 and the number of candidates ({len(names)}), got {top}"
        )
    if reduce not in REDUCTIONS:
        raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
    if flights < 1:
        raise ValueError(f"flights must be at least 1, got {flights}")
    out = Path(out)
    world_cfg = world_cfg or WorldConfig()
    scene_digest = _scene_digest(scene)
    plan = balanced_flights(flights, seed)
    starts = flight_starts([dataclasses.asdict(f) for f in plan])
    summaries = []
    for i, name in enumerate(names):
        folder = out / f"candidate_{i:02d}"
        key = {
            "candidate": name,
            "checkpoint_digest": _checkpoint_digest(name),
            "scene": scene,
            "scene_digest": scene_digest,
            "renderer": world_cfg.renderer,
        }
        summary = _flown_before(folder, key, starts)
        if summary is None:
            shutil.rmtree(
                folder / "flights", ignore_errors=True
            )  # as a benchmark cell: no files of old starts
            results = run_flights(
                scene,
                PolicyFactory(name),
                plan,
                world_cfg=world_cfg,
                workers=workers,
                progress=progress,
            )
            summary = {**summarise(results, Path(scene).stem, Path(name).name), **key}
            write_results(folder, results, summary)
        summaries.append(summary)
    ranking = rank_candidates(summaries)
    chosen = [r["policy"] for r in ranking[:top]]
    # the test scene is the user's to name: flying the chosen in the validation scene again
    # would only repeat the selection
    command = shlex.join(
        [
            "flymimic",
            "drone",
            "fly",
            "--policy",
            *chosen,
            *(["--reduce", reduce] if top > 1 else []),
        ]
    )
    command += " --env TEST_SCENE"
    selection = {
        "scene": scene,
        "flights": flights,
        "seed": seed,
        "top": top,
        "reduce": reduce,
        "ranking": ranking,
        "chosen": chosen,
        "command": command,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "selection.json").write_text(json.dumps(selection, indent=2))
    return selection


def selection_table(selection: dict[str, Any]) -> str:
    """The ranking as Markdown, the chosen rows marked."""
    chosen = set(selection["chosen"])
    lines = [
        f"# {len(selection['ranking'])} candidates in {Path(selection['scene']).stem}, "
        f"{selection['flights']} flights each (starts {selection['seed']}…{selection['seed'] + selection['flights'] - 1})",
        "",
        "| rank | policy | successes | success rate | 95 % interval | chosen |",
        "|---:|---|---:|---:|---:|:---:|",
    ]
    for k, r in enumerate(selection["ranking"], 1):
        lo, hi = r["interval"]
        lines.append(
            f"| {k} | {r['policy']} | {r['successes']}/{r['flights']} | {100 * r['success_rate']:.0f}% "
            f"| {100 * lo:.0f}–{100 * hi:.0f}% | {'yes' if r['policy'] in chosen else ''} |"
        )
    return "\n".join(
        lines
        + [
            "",
            "fly the chosen (TEST_SCENE: the scene to test them in): " + selection["command"],
            "",
        ]
    )
