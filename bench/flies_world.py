"""Fly-steps per second of the dish world: perception + step, batched over arenas.

    python bench/flies_world.py [--arenas 256] [--flies 2] [--steps 200] [--threads 1]

Prints a table and writes bench/flies_world.json next to this file.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from flymimic.flies.world.dish_world import DishWorld


def measure(arenas: int, flies: int, steps: int, dtype: torch.dtype) -> float:
    world = DishWorld(dtype=dtype)
    world.reset(seed=0, n_arenas=arenas, n_flies=flies)
    g = torch.Generator().manual_seed(0)
    actions = torch.randn(steps, arenas, flies, 9, generator=g, dtype=dtype) * 0.5
    for t in range(5):  # warm-up
        world.step(actions[t])
    t0 = time.perf_counter()
    for t in range(steps):
        world.step(actions[t])  # apply + confine + encode + perceive
    return arenas * flies * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arenas", type=int, default=256)
    ap.add_argument("--flies", type=int, default=2)
    ap.add_argument("--steps", type=int, default=200)
    # One intra-op thread: the tensors are small ([256, 2, 72]) and thread hand-off costs
    # more than it gives, worst of all on a shared 2-core machine.
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for dtype in (torch.float32, torch.float64):
        rate = measure(args.arenas, args.flies, args.steps, dtype)
        rows.append(
            {
                "dtype": str(dtype).replace("torch.", ""),
                "arenas": args.arenas,
                "flies": args.flies,
                "steps": args.steps,
                "fly_steps_per_s": round(rate),
            }
        )
    print(f"{'dtype':<8} {'arenas':>6} {'flies':>5} {'fly-steps/s':>12}")
    for r in rows:
        print(f"{r['dtype']:<8} {r['arenas']:>6} {r['flies']:>5} {r['fly_steps_per_s']:>12,}")
    out = Path(__file__).with_suffix(".json")
    out.write_text(
        json.dumps(
            {
                "results": rows,
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "machine": platform.machine(),
                "target": 200_000,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
