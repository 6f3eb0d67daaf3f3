"""Drone world benchmark: rendered frames/s (one and two workers) and simulated flights/min.

    python bench/drone_world.py            # quick: frames/s, flights/min, 20 expert flights/env
    python bench/drone_world.py --full     # + the expert's 200 protocol flights per environment

Writes bench/drone_world.json next to itself and prints a table. The issue's target is
>= 400 frames/s at 144x256 with 2 workers. "2 workers" is the steady aggregate rate of two
processes stepping at once (timed from a barrier after both have started); the rate over
the whole wall time including process start-up is reported beside it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

import numpy as np

ENVS = ["training_woods", "alternative_woods", "urban_lawn", "urban_patio"]


def render_rate(
    env: str, frames: int, seed: int = 0, barrier=None
) -> tuple[float, str, float, float]:  # noqa: ANN001
    """Frames/s of the world's full step (dynamics + render + sensor) for a turning flight.

    Returns (rate, renderer backend, start, end) with start/end on the system-wide
    ``time.perf_counter`` clock; with ``barrier`` the timed loop starts once every worker is ready.
    """
    from flymimic.drone.eval.protocol import FlightSpec, ProtocolConfig, start_pose
    from flymimic.drone.world.drone_world import DroneWorld

    world = DroneWorld(env)
    f = FlightSpec(seed, "centre")
    world.reset(seed, start_pose(world.spec, f, ProtocolConfig(), world.config.camera.hfov_deg))
    cmd = np.array([1.0, 0.0, 0.0, 0.3])
    world.step(cmd)
    if barrier is not None:
        barrier.wait()
    t0 = time.perf_counter()
    for _ in range(frames):
        world.step(cmd)
    t1 = time.perf_counter()
    backend = world.renderer.backend
    world.close()
    return frames / (t1 - t0), backend, t0, t1


def _worker(env: str, frames: int, seed: int, barrier, queue) -> None:  # noqa: ANN001
    queue.put(render_rate(env, frames, seed, barrier)[2:])


def parallel_rate(env: str, frames: int, workers: int = 2) -> tuple[float, float]:
    """Aggregate frames/s of ``workers`` processes stepping at once: (steady, including start-up).

    Steady: all frames over the span from the common start (after each worker has spawned,
    made its EGL context and loaded its flight) to the last worker's end. Including start-up:
    over the wall time from launching the processes (what a short run of flights sees)."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(workers), ctx.Queue()
    t_launch = time.perf_counter()
    procs = [
        ctx.Process(target=_worker, args=(env, frames, seed, barrier, queue))
        for seed in range(workers)
    ]
    for p in procs:
        p.start()
    spans = [queue.get() for _ in procs]
    t_done = time.perf_counter()
    for p in procs:
        p.join()
    total = workers * frames
    return total / (max(e for _, e in spans) - min(s for s, _ in spans)), total / (
        t_done - t_launch
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--flights", type=int, default=20, help="expert flights per environment")
    ap.add_argument(
        "--full", action="store_true", help="200 expert flights per environment (the issue's bar)"
    )
    args = ap.parse_args()
    flights = 200 if args.full else args.flights

    from flymimic.drone.eval.protocol import balanced_flights, run_flights
    from flymimic.drone.policies.expert import ExpertFactory

    out: dict = {
        "machine": platform.processor() or platform.machine(),
        "cpus": mp.cpu_count(),
        "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
        "frame_size": [144, 256],
        "frames_per_worker": args.frames,
        "envs": {},
    }
    for env in ENVS:
        single, backend = render_rate(env, args.frames)[:2]
        dual, dual_startup = parallel_rate(env, args.frames, 2)
        t0 = time.perf_counter()
        results = run_flights(env, ExpertFactory(), balanced_flights(flights, seed=1000), workers=2)
        wall = time.perf_counter() - t0
        steps = sum(len(r.path) for r in results)
        out["envs"][env] = {
            "renderer": backend,
            "frames_per_s_1_worker": round(single, 1),
            "frames_per_s_2_workers": round(dual, 1),
            "frames_per_s_2_workers_incl_startup": round(dual_startup, 1),
            "expert_flights": flights,
            "expert_success_rate": sum(r.outcome == "success" for r in results) / flights,
            "expert_outcomes": {
                o: sum(r.outcome == o for r in results)
                for o in ("success", "lost_target", "timeout", "crash")
            },
            "flights_per_min_2_workers": round(60 * flights / wall, 1),
            "steps_per_s_2_workers": round(steps / wall, 1),
        }
        print(env, out["envs"][env], flush=True)
    out["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    path = Path(__file__).with_suffix(".json")
    path.write_text(json.dumps(out, indent=2))
    print()
    print(
        "| environment | renderer | frames/s (1 worker) | frames/s (2 workers) | incl. start-up "
        "| expert flights/min (2 workers) | expert success |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for env, r in out["envs"].items():
        print(
            f"| {env} | {r['renderer']} | {r['frames_per_s_1_worker']} "
            f"| {r['frames_per_s_2_workers']} | "
            f"{r['frames_per_s_2_workers_incl_startup']} | {r['flights_per_min_2_workers']} | "
            f"{100 * r['expert_success_rate']:.1f}% ({r['expert_flights']}) |"
        )
    print(
        f"\nload average {out['load_average_at_start']} -> {out['load_average_at_end']}; "
        f"wrote {path}"
    )


if __name__ == "__main__":
    main()
