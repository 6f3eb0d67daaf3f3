"""Choosing among trained policies by flying them in a validation scene.

    selection = select_policies(["runs/s0/dagger/cfc", "runs/s100/dagger/cfc", ...],
                                "heldout_plaza", flights=100, top=3,
                                out="runs/select")
    selection["chosen"]       # the top three, to fly as one ensemble in the test scene

Seeds of one recipe can differ widely in closed loop while what their training reports (the
cloning loss, DAgger's successes in the training scene) does not tell them apart. Flying them
in a scene that is neither the training scene nor the test measures what the test will,
without looking at the test (docs/experiments/drone-benchmark.md). Every candidate flies the
same starts;
they are ranked by successes, ties kept in the order given, so a rule fixed before the flights
stays fixed. A candidate whose flights are already in ``out`` (the same checkpoint files, scene
spec, renderer and starts: a flight cell, :mod:`.cells`) is not flown again, so a stopped
selection resumes.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from flymimic.common.executors import Kind, executor_session
from flymimic.common.files import atomic_write_json
from flymimic.common.stats import wilson_interval
from flymimic.drone.eval.cells import cell_key, fly_cell, policy_factory
from flymimic.drone.eval.protocol import FlightResult, balanced_flights, run_flights
from flymimic.drone.eval.shipping import shipped_policy
from flymimic.drone.policies.ensemble import REDUCTIONS
from flymimic.drone.world.drone_world import WorldConfig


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


def _check(names: list[str], top: int, reduce: str, flights: int) -> None:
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


def fly_command(chosen: list[str], reduce: str) -> str:
    """The command that flies the chosen as one ensemble. The test scene is the user's to name:
    flying the chosen in the validation scene again would only repeat the selection."""
    reducing = ["--reduce", reduce] if len(chosen) > 1 else []
    return shlex.join(["flymimic", "drone", "fly", "--policy", *chosen, *reducing])


def select_policies(
    candidates: Sequence[str | Path],
    scene: str,
    out: str | Path,
    flights: int = 100,
    seed: int = 0,
    top: int = 3,
    reduce: str = "median",
    workers: int | None = 1,
    world_cfg: WorldConfig | None = None,
    progress: bool = False,
    fly: Callable[..., list[FlightResult]] = run_flights,
    key: Callable[[str, str, str], dict[str, Any]] = cell_key,
    executor: Kind = "local",
    ray_address: str | None = None,
    device: str = "cpu",
) -> dict[str, Any]:
    """Fly each candidate ``flights`` times in ``scene`` (starts ``seed`` … ``seed + flights - 1``),
    rank them and keep the ``top``; writes OUT/candidate_NN/ per candidate (a flight cell,
    :mod:`.cells`) and OUT/selection.json. ``fly``: the flights' runner; ``key``: what a
    candidate's cell on disk must match to be read back (candidate, scene, renderer -> key).
    ``workers`` flights at once (None: one per CPU); ``executor`` ray flies them as Ray tasks
    (one Ray for every candidate), each candidate's checkpoint sent to them; the candidates
    run on ``device``."""
    names = [str(c) for c in candidates]
    _check(names, top, reduce, flights)
    out = Path(out)
    renderer = (world_cfg or WorldConfig()).renderer
    plan = balanced_flights(flights, seed)
    if executor == "ray":
        maker = partial(shipped_policy, device=device)
    else:
        maker = lambda names: policy_factory(names[0], device)  # noqa: E731
    fly = partial(fly, executor=executor, ray_address=ray_address)
    with executor_session(executor, ray_address):
        summaries = [
            fly_cell(
                out / f"candidate_{i:02d}",
                key(name, scene, renderer),
                maker([name]),
                plan,
                Path(name).name,
                world_cfg=world_cfg or WorldConfig(),
                workers=workers,
                progress=progress,
                fly=fly,
            )
            for i, name in enumerate(names)
        ]
    ranking = rank_candidates(summaries)
    chosen = [r["policy"] for r in ranking[:top]]
    selection = {
        "scene": scene,
        "flights": flights,
        "seed": seed,
        "top": top,
        "reduce": reduce,
        "ranking": ranking,
        "chosen": chosen,
        "command": fly_command(chosen, reduce) + " --env TEST_SCENE",
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "selection.json", selection)
    return selection


def selection_table(selection: dict[str, Any]) -> str:
    """The ranking as Markdown, the chosen rows marked."""
    chosen, first = set(selection["chosen"]), selection["seed"]
    lines = [
        f"# {len(selection['ranking'])} candidates in {Path(selection['scene']).stem}, "
        f"{selection['flights']} flights each (starts {first}…{first + selection['flights'] - 1})",
        "",
        "| rank | policy | successes | success rate | 95 % interval | chosen |",
        "|---:|---|---:|---:|---:|:---:|",
    ]
    for k, r in enumerate(selection["ranking"], 1):
        lo, hi = r["interval"]
        lines.append(
            f"| {k} | {r['policy']} | {r['successes']}/{r['flights']} | "
            f"{100 * r['success_rate']:.0f}% | {100 * lo:.0f}–{100 * hi:.0f}% | "
            f"{'yes' if r['policy'] in chosen else ''} |"
        )
    return "\n".join(
        lines
        + [
            "",
            "fly the chosen (TEST_SCENE: the scene to test them in): " + selection["command"],
            "",
        ]
    )
