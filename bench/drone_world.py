"""Drone world benchmark: rendered frames/s (one and two workers) and simulated flights/min.

    python bench/drone_world.py            # quick: frames/s, flights/min, 20 expert flights/env
    python bench/drone_world.py --full     # + the expert's 200 protocol flights per environment

Writes bench/drone_world.json next to itself and prints a table. The issue's target is
>= 400 frames/s at 144x256 with 2 workers.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time
from pathlib import Path

import numpy as np

ENVS = ["training_woods", "alternative_woods", "urban_lawn", "urban_patio"]


def render_rate(env: str, frames: int, seed: int = 0) -> tuple[float, str]:
    """Frames/s of the world's full step (dynamics + render + sensor) for a turning flight."""
    from flymimic.drone.protocol import FlightSpec, ProtocolConfig, start_pose
    from flymimic.drone.world import FlyWorld

    world = FlyWorld(env)
    f = FlightSpec(seed, "centre")
    world.reset(seed, start_pose(world.spec, f, ProtocolConfig(), world.config.camera.hfov_deg))
    cmd = np.array([1.0, 0.0, 0.0, 0.3])
    world.step(cmd)
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step(cmd)
    rate = frames / (time.perf_counter() - t0)
    backend = world.renderer.backend
    world.close()
    return rate, backend


def _worker(args: tuple[str, int, int]) -> float:
    env, frames, seed = args
    return render_rate(env, frames, seed)[0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--flights", type=int, default=20, help="expert flights per environment")
    ap.add_argument("--full", action="store_true", help="200 expert flights per environment (the issue's bar)")
    args = ap.parse_args()
    flights = 200 if args.full else args.flights

    from flymimic.drone.expert import ExpertFactory
    from flymimic.drone.protocol import balanced_flights, run_flights

    out: dict = {"machine": platform.processor() or platform.machine(), "cpus": mp.cpu_count(), "frame_size": [144, 256], "envs": {}}
    ctx = mp.get_context("spawn")
    for env in ENVS:
        single, backend = render_rate(env, args.frames)
        t0 = time.perf_counter()
        with ctx.Pool(2) as pool:
            pool.map(_worker, [(env, args.frames, 0), (env, args.frames, 1)])
        dual = 2 * args.frames / (time.perf_counter() - t0)  # includes worker start-up
        t0 = time.perf_counter()
        results = run_flights(env, ExpertFactory(), balanced_flights(flights, seed=1000), workers=2)
        wall = time.perf_counter() - t0
        steps = sum(len(r.path) for r in results)
        out["envs"][env] = {
            "renderer": backend,
            "frames_per_s_1_worker": round(single, 1),
            "frames_per_s_2_workers": round(dual, 1),
            "expert_flights": flights,
            "expert_success_rate": sum(r.outcome == "success" for r in results) / flights,
            "expert_outcomes": {o: sum(r.outcome == o for r in results) for o in ("success", "lost_target", "timeout", "crash")},
            "flights_per_min_2_workers": round(60 * flights / wall, 1),
            "steps_per_s_2_workers": round(steps / wall, 1),
        }
        print(env, out["envs"][env], flush=True)
    path = Path(__file__).with_suffix(".json")
    path.write_text(json.dumps(out, indent=2))
    print()
    print("| environment | renderer | frames/s (1 worker) | frames/s (2 workers) | expert flights/min (2 workers) | expert success |")
    print("|---|---|---:|---:|---:|---:|")
    for env, r in out["envs"].items():
        print(f"| {env} | {r['renderer']} | {r['frames_per_s_1_worker']} | {r['frames_per_s_2_workers']} | {r['flights_per_min_2_workers']} | {100 * r['expert_success_rate']:.1f}% ({r['expert_flights']}) |")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
