"""DAgger for a drone policy (Ross, Gordon and Bagnell 2011; ours, beyond the thesis).

    flymimic drone collect --flights 20 --labels command --out data/drone_cmd
    flymimic drone train --model gru --data data/drone_cmd --out runs/drone/gru --no-pretrain
    flymimic drone dagger --policy runs/drone/gru --data data/drone_cmd --rounds 4 \
        --out runs/drone/gru_dagger
    flymimic drone fly --policy runs/drone/gru_dagger

The thesis trains by behaviour cloning alone ("without any additional on-policy corrections")
and leaves the recovery from the policy's own mistakes to Algorithm 1's synthetic sequences.
In the simulated world the expert can say what it would have done in any state, so the
policy's own flights can be labelled instead: the states a cloned policy reaches by its own
mistakes (arriving too fast, overshooting the stand-off) are those the demonstrations never
visit.

Each round i (beta = 0: the policy alone flies, the expert only labels):

    1. fly ``flights`` protocol flights in ``env`` (balanced starts from ~10 m, seeds 20000 +
       1000 i, never the benchmark's 0-19) with the current policy in control; each frame it
       saw is labelled with the command the expert, given the truth, would have sent there
       (clipped to the flight controller's limits)            OUT/onpolicy/ENV/round<i>_<seed>/
    2. fine-tune the current policy, keeping its target statistics, on the target's slices,
       Algorithm 1's sequences of the policy's training and every round's flights so far
       (both train-only), ``steps`` optimiser steps            OUT/round<i>/

After the last round its policy flies one more set of flights (seeds 20000 + 1000 rounds), so
every policy of the sequence, the starting one included, has been judged on flights of its
own; OUT/checkpoints/best is the one whose flights went best (the latest on a tie), and
OUT/summary.json has each round's outcomes, training figures and the selection. DAgger's
guarantee (Ross et al. 2011) is for the best policy of the sequence, not the last, so the last
is not kept by default.

Labels: the expert's commands, so the recordings must hold commands too (``drone collect
--labels command``). IMU-labelled recordings (the thesis's) are the commands through the
flight controller's 0.4 s lag; mixing the two would teach two delays, and is refused.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.files import atomic_write_json
from flymimic.drone.data.recording import write_run
from flymimic.drone.eval.protocol import FlightResult, ProtocolConfig, balanced_flights, fly_one
from flymimic.drone.learn.task import recorded_runs
from flymimic.drone.learn.training import Profile, frame_options, phase_config, publish_best
from flymimic.drone.policies.base import Policy, Truth
from flymimic.drone.policies.expert import ExpertPilot
from flymimic.drone.policies.learned import load_policy
from flymimic.drone.world.drone_world import DroneWorld, WorldConfig
from flymimic.drone.world.dynamics import DynamicsConfig, clip_command
from flymimic.train.checkpoints import trained_checkpoint
from flymimic.train.config import parse_overrides
from flymimic.train.trainer import train

FLIGHT_SEED = 20000  # round i flies seeds FLIGHT_SEED + 1000 i + (0 .. flights-1)


class ExpertLabelled:
    """A policy that flies with ``policy`` and records, for every frame, the command the expert
    would have sent (the expert sees the truth through :meth:`observe_truth`, as in the
    protocol's runner; its reaction delay and temperament are the flight seed's)."""

    def __init__(self, policy: Policy, expert: ExpertPilot, limits: DynamicsConfig) -> None:
        self.policy, self.expert, self.limits = policy, expert, limits

    def reset(self) -> None:
        self.policy.reset()
        self.expert.reset()
        self.frames: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.times: list[float] = []
        self._time = 0.0

    def observe_truth(self, truth: Truth) -> None:
        self.expert.observe_truth(truth)
        self._time = truth.time

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        label = self.expert.act(frame, dt)
        self.frames.append(np.array(frame, dtype=np.uint8))
        self.labels.append(clip_command(label, self.limits))
        self.times.append(self._time)
        return self.policy.act(frame, dt)


def label_flights(
    world: DroneWorld,
    policy: Policy,
    out: Path,
    flights: int,
    seed: int,
    target: str,
    prefix: str = "flight",
    protocol: ProtocolConfig | None = None,
) -> list[FlightResult]:
    """Fly ``flights`` balanced protocol flights (seeds ``seed`` + k) with ``policy`` in control
    and write each as an expert-labelled run folder ``out/<env>/<prefix>_<seed>``; returns the
    results."""
    protocol = protocol or ProtocolConfig()
    results = []
    for flight in balanced_flights(flights, seed=seed, distance=protocol.distance):
        rec = ExpertLabelled(policy, ExpertPilot(flight.seed), world.config.dynamics)
        result, _ = fly_one(world, rec, flight, protocol)
        results.append(result)
        meta = {
            "environment": world.spec.name,
            "variant": world.scene.variant,
            "seed": flight.seed,
            "onpolicy": True,
            "target": target,
            "labels": "command",
            "outcome": result.outcome,
            "control_hz": world.config.control_hz,
        }
        write_run(
            out / world.spec.name / f"{prefix}_{flight.seed}",
            rec.frames,
            np.stack(rec.labels),
            np.asarray(rec.times),
            meta=meta,
        )
    return results


def _check_labels(data: Path, target: str) -> None:
    kinds = {m.get("labels", "imu") for _, m in recorded_runs(data, target)}
    if kinds != {"command"}:
        raise ValueError(
            f"{data}: the recordings of {target!r} are labelled {sorted(kinds)}; DAgger labels the "
            "policy's flights with the expert's commands, so collect with "
            "`flymimic drone collect --labels command`"
        )


def _round_row(
    i: int, current: Path, results: list[FlightResult], radius: float, seconds: float
) -> dict[str, Any]:
    """Round ``i``'s figures: who flew, the outcomes, how many came within the success radius."""
    outcomes = Counter(r.outcome for r in results)
    return {
        "round": i,
        "flown_by": str(current),
        "flights": len(results),
        "outcomes": dict(outcomes),
        "success_rate": outcomes["success"] / len(results),
        "within_2m": sum(r.closest_distance <= radius for r in results),
        "fly_seconds": round(seconds, 1),
    }


def _fine_tune_options(source: dict[str, Any], data: Path, onpolicy: Path) -> dict[str, Any]:
    """Every round fine-tunes on the same sources; the onpolicy folder grows by a round's
    flights."""
    prof = Profile(**source["profile"])
    synthetic = source.get("synthetic_target")
    return {
        "data": str(data),
        "target": source["target"],
        **frame_options(prof),
        "onpolicy": str(onpolicy),
        **({"synthetic": synthetic} if synthetic else {}),
    }


def _summary(
    source: dict[str, Any], history: list[dict[str, Any]], settings: dict[str, Any]
) -> dict[str, Any]:
    """summary.json; the policy kept is the one whose flights went best (the latest on a tie)."""
    selected = max(reversed(history), key=lambda r: r["success_rate"])
    return {
        "policy": settings["policy"],
        "data": settings["data"],
        "env": settings["env"],
        "rounds": history,
        "target": source["target"],
        "model": source["model"],
        "seed": source["seed"],
        "synthetic_target": source.get("synthetic_target"),
        "profile": asdict(Profile(**source["profile"])),
        "steps_per_round": settings["steps"],
        "flights_per_round": settings["flights"],
        "selected": selected["flown_by"],
        "selected_round": selected["round"],
        "selected_success_rate": selected["success_rate"],
        "overrides": settings["overrides"],
    }


def _rounds(
    world: DroneWorld,
    policy: Path,
    out: Path,
    source: dict[str, Any],
    options: dict[str, Any],
    rounds: int,
    flights: int,
    pairs: list[tuple[str, Any]],
    protocol: ProtocolConfig,
    progress: bool,
) -> list[dict[str, Any]]:
    """Steps 1-2 of every round, then the last policy's own flights; returns each round's row."""
    history: list[dict[str, Any]] = []
    current = policy
    for i in range(rounds + 1):
        t0 = time.perf_counter()
        seed = FLIGHT_SEED + 1000 * i
        policy_i = load_policy(current)
        results = label_flights(
            world,
            policy_i,
            out / "onpolicy",
            flights,
            seed,
            source["target"],
            f"round{i}",
            protocol,
        )
        row = _round_row(i, current, results, protocol.success_radius, time.perf_counter() - t0)
        history.append(row)
        if progress:
            print(f"round {i}: {current.name} flew {row['outcomes']}", flush=True)
        if i == rounds:
            break  # the last policy's flights: only to judge it
        prof = Profile(**source["profile"])
        name, seed = f"{out.name}/round{i}", source["seed"] + i
        cfg = phase_config(
            source["model"], prof, name, seed, options, 10**6, 1, pairs, progress, init_from=current
        )
        t0 = time.perf_counter()
        run = train(cfg, out / f"round{i}")
        row.update(train=run.best, steps=run.step, train_seconds=round(time.perf_counter() - t0, 1))
        current = out / f"round{i}"
    return history


def dagger(
    policy: str | Path,
    data: str | Path,
    out: str | Path,
    rounds: int = 4,
    flights: int = 30,
    steps: int = 200,
    env: str = "training_woods",
    overrides: list[str] | None = None,
    world_config: WorldConfig | None = None,
    protocol: ProtocolConfig | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run ``rounds`` of DAgger from the trained policy folder ``policy`` (a ``drone train``
    output, whose summary.json names the core, profile, target, Algorithm 1 set and overrides)
    into ``out``; returns ``out/summary.json``'s dict. ``overrides``: more dotted keys for the
    fine-tuning (after the policy's own); ``protocol``: the flights' (default the thesis's)."""
    policy, data, out = Path(policy), Path(data), Path(out)
    if rounds < 1 or flights < 1 or steps < 1:
        raise ValueError(
            f"rounds, flights and steps must be at least 1, got {rounds}, {flights}, {steps}"
        )
    protocol = protocol or ProtocolConfig()
    if (out / "summary.json").is_file():
        raise FileExistsError(f"{out}: holds a DAgger run already; choose another --out")
    source = json.loads((policy / "summary.json").read_text())
    _check_labels(data, source["target"])
    own = [*source.get("overrides", []), *(overrides or [])]
    pairs = parse_overrides([*own, f"train.steps={steps}"])
    options = _fine_tune_options(source, data, out / "onpolicy")
    world = DroneWorld(env, world_config)
    started = time.perf_counter()
    try:
        history = _rounds(
            world, policy, out, source, options, rounds, flights, pairs, protocol, progress
        )
    finally:
        world.close()
    settings = {"policy": str(policy), "data": str(data), "env": env, "steps": steps}
    summary = _summary(source, history, {**settings, "flights": flights, "overrides": own})
    publish_best(trained_checkpoint(summary["selected"]), out)
    summary["seconds"] = round(time.perf_counter() - started, 1)
    atomic_write_json(out / "summary.json", summary)
    return summary
