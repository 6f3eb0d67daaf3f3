"""A cloned policy's forward command on the expert's own flights, by distance to the target.

The expert flies ``--flights`` protocol starts in training_woods for ``--seconds`` (flight i has
seed 5000 + i, as the benchmark's open-loop stage); each policy then runs over those frames
(reset, then frame by frame) and its vx is binned by the drone's horizontal distance to the
target, beside the expert's command in the same bins. A policy that brakes on the expert's
frames but crashes in its own flights fails by compounding error (states it never saw); one
that does not brake even here has not learnt to stop.

    python bench/cloning_openloop.py runs/bc_base/policies/cfc runs/bc_base/policies/ncp
"""

from __future__ import annotations

import argparse

import numpy as np

from flymimic.drone.eval.protocol import ProtocolConfig, balanced_flights, start_pose
from flymimic.drone.policies.base import truth_of
from flymimic.drone.policies.expert import ExpertPilot
from flymimic.drone.policies.learned import load_policy
from flymimic.drone.world.drone_world import DroneWorld

BINS = (0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)


def expert_flights(flights: int, seconds: float) -> list[tuple[np.ndarray, np.ndarray, list]]:
    """(frames, distances, expert vx per step) of each expert flight."""
    world = DroneWorld("training_woods")
    cfg = ProtocolConfig()
    out = []
    try:
        steps = int(round(seconds * world.config.control_hz))
        for flight in balanced_flights(flights, seed=5000, distance=cfg.distance):
            frame = world.reset(
                flight.seed, start_pose(world.spec, flight, cfg, world.config.camera.hfov_deg)
            )
            pilot, dt = ExpertPilot(flight.seed), world.nominal_dt
            frames, dist, vx, dts = [], [], [], []
            for _ in range(steps):
                truth = truth_of(world)
                pilot.observe_truth(truth)
                command = pilot.act(frame, dt)
                frames.append(np.array(frame, dtype=np.uint8))
                dist.append(float(np.hypot(*(truth.target[:2] - truth.position[:2]))))
                vx.append(float(command[0]))
                dts.append(dt)
                frame, dt = world.step(command)
            out.append((np.stack(frames), np.asarray(dist), np.asarray(vx), dts))
    finally:
        world.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--flights", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=16.0)
    args = ap.parse_args()
    seqs = expert_flights(args.flights, args.seconds)
    dist = np.concatenate([s[1] for s in seqs])
    rows = {"expert": np.concatenate([s[2] for s in seqs])}
    for path in args.policies:
        policy = load_policy(path)
        outs = []
        for frames, _, _, dts in seqs:
            policy.reset()
            outs += [
                float(np.asarray(policy.act(f, d)).reshape(-1)[0])
                for f, d in zip(frames, dts, strict=True)
            ]
        rows[path] = np.asarray(outs)
    edges = list(zip(BINS[:-1], BINS[1:], strict=True))
    print("mean vx (m/s) by distance bin (m): " + " | ".join(f"{a:g}-{b:g}" for a, b in edges))
    counts = [int(((dist >= a) & (dist < b)).sum()) for a, b in edges]
    print("steps: " + " | ".join(str(c) for c in counts))
    for name, vx in rows.items():
        cells = [
            f"{vx[(dist >= a) & (dist < b)].mean():.2f}" if c else "-"
            for (a, b), c in zip(edges, counts, strict=True)
        ]
        print(f"{name}: " + " | ".join(cells))


if __name__ == "__main__":
    main()
