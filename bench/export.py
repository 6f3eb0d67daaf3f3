"""Step latency of exported policies: eager torch against onnxruntime, batch 1, one thread.

Per architecture (the zoo's defaults, the thesis sizes, input 128 as the drone's CNN features,
4 outputs): the median over ``--steps`` closed-loop steps of ``model.step`` under
``torch.inference_mode`` and of the exported graph in onnxruntime (``OnnxPolicy.step``, the
state carried), timed in alternating blocks so both see the same machine load. The drone
policy end to end (uint8 frame 144x256 in, command out, CNN head of Table 4.3 + CfC):
``LearnedPolicy.act`` against ``OnnxDronePolicy.act`` of the graph as the eager model computes
it ("as eager") and of the graph with the pixel normalisation folded into the first
convolution ("folded", what ``flymimic export`` writes), all three timed in the same blocks;
``--drone-policy FOLDER`` adds a trained policy (its head's resolution, 144x256 frames resized
inside). Each step is timed in wall-clock and in the thread's CPU time (``time.thread_time``):
on a machine shared with other jobs the wall time includes the waits for a core, the CPU
time is the work. ``torch.set_num_threads(1)`` and one onnxruntime intra-op thread. Writes
bench/export.json and prints a markdown table.

With ``--flights N`` it also flies the test-suite policy (tests/fixtures/runs/drone_premove)
N flights directly (LearnedPolicy), through onnxruntime, and through the served ZeroMQ path
(``drone.policies.onnx.serve`` in a thread, ``ServedPolicy`` as the client), and compares the
outcomes.

    python bench/export.py [--steps 300] [--models cfc ltc] [--flights 20]
                           [--drone-policy runs/bench26_bc/policies/cfc]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch

from flymimic.deploy.runtime import OnnxPolicy
from flymimic.drone.policies.learned import LearnedPolicy, load_policy, pixel_policy_model
from flymimic.drone.policies.onnx import OnnxDronePolicy, ServedPolicy, serve
from flymimic.export.drone_graph import drone_policy_graph
from flymimic.export.exporter import export_policy, write_graph
from flymimic.export.graphs import zoo_step_graph
from flymimic.nn import available, build

INPUT, OUTPUT, BLOCKS = 128, 4, 5
PREMOVE = Path(__file__).parents[1] / "tests" / "fixtures" / "runs" / "drone_premove"


def alternating_timings(fns: dict, steps: int) -> dict[str, dict[str, float]]:
    """Median wall-clock and CPU milliseconds per call of each step function, run in BLOCKS
    alternating blocks so that all see the same machine load."""
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    for fn in fns.values():  # warm-up
        for _ in range(10):
            fn()
    for _ in range(BLOCKS):
        for name, fn in fns.items():
            for _ in range(steps // BLOCKS):
                t0, c0 = time.perf_counter(), time.thread_time()
                fn()
                cpu[name].append(time.thread_time() - c0)
                wall[name].append(time.perf_counter() - t0)
    return {
        name: {
            "wall_ms": 1e3 * statistics.median(wall[name]),
            "cpu_ms": 1e3 * statistics.median(cpu[name]),
        }
        for name in fns
    }


def zoo_latency(name: str, steps: int, folder: Path) -> dict:
    torch.manual_seed(0)
    model = build(name, INPUT, OUTPUT).eval()
    policy = OnnxPolicy(write_graph(zoo_step_graph(model), "onnx", folder / f"{name}.onnx"))
    x, ts = torch.randn(1, INPUT), torch.ones(1)
    feed = {"x": x.numpy()}
    if model.continuous_time:
        feed["timespan"] = ts.numpy()
    state = [model.initial_state(1)]

    @torch.inference_mode()
    def eager():
        _, state[0] = model.step(x, state[0], ts)

    t = alternating_timings({"torch": eager, "onnx": lambda: policy.step(feed)}, steps)
    return {
        "model": name,
        "torch_ms": t["torch"]["wall_ms"],
        "onnx_ms": t["onnx"]["wall_ms"],
        "torch_cpu_ms": t["torch"]["cpu_ms"],
        "onnx_cpu_ms": t["onnx"]["cpu_ms"],
    }


def drone_latency(steps: int, folder: Path, policy_folder: Path | None = None) -> list[dict]:
    """Frame 144x256 -> command: eager torch, the graph as eager, the folded graph. The policy:
    the thesis-size head (144x256) with a CfC core, or the trained one in ``policy_folder``."""
    torch.manual_seed(0)
    if policy_folder is None:
        direct = LearnedPolicy(pixel_policy_model("cfc"), [1.0, 0, 0, 0], [0.5, 0.1, 0.1, 0.1])
        label = "drone cfc, head 144x256"
    else:
        direct = load_policy(policy_folder)
        head = direct.model.head.config
        label = f"drone {policy_folder.name} (trained), head {head.height}x{head.width}"
    graphs = {
        fold: OnnxDronePolicy(
            write_graph(drone_policy_graph(direct, fold=fold), "onnx", folder / f"d{fold}.onnx")
        )
        for fold in (False, True)
    }
    frame = np.random.default_rng(0).integers(0, 256, (144, 256, 3), dtype=np.uint8)
    for p in (direct, *graphs.values()):
        p.reset()
    t = alternating_timings(
        {
            "torch": lambda: direct.act(frame, 0.1),
            "as_eager": lambda: graphs[False].act(frame, 0.1),
            "folded": lambda: graphs[True].act(frame, 0.1),
        },
        steps,
    )
    rows = []
    for name, graph in (("as eager", "as_eager"), ("folded", "folded")):
        rows.append(
            {
                "model": f"{label}, graph {name}",
                "torch_ms": t["torch"]["wall_ms"],
                "onnx_ms": t[graph]["wall_ms"],
                "torch_cpu_ms": t["torch"]["cpu_ms"],
                "onnx_cpu_ms": t[graph]["cpu_ms"],
            }
        )
    return rows


def fly_three_ways(flights: int, folder: Path) -> dict:
    """Outcomes of the fixture policy flown directly, through onnxruntime and served."""
    from flymimic.drone.eval.protocol import balanced_flights, run_flights, summarise
    from flymimic.drone.world.drone_world import WorldConfig

    onnx_file = export_policy(PREMOVE, "onnx", folder / "premove.onnx")
    specs, config = balanced_flights(flights, 0, 10.0), WorldConfig(renderer="tiny")
    direct = load_policy(PREMOVE)
    exported = OnnxDronePolicy(onnx_file)
    frames, commands = f"ipc://{folder}/frames", f"ipc://{folder}/commands"
    server = threading.Thread(target=serve, args=(onnx_file, 1000.0, frames, commands))
    server.start()
    served = ServedPolicy(frames, commands)
    results = {}
    for name, policy in (("direct", direct), ("onnx", exported), ("served", served)):
        t0 = time.perf_counter()
        flown = run_flights("training_woods", lambda seed, p=policy: p, specs, world_cfg=config)
        results[name] = {
            "outcomes": [r.outcome for r in flown],
            "success_rate": summarise(flown, "training_woods", name)["success_rate"],
            "closest": [r.closest_distance for r in flown],
            "seconds": time.perf_counter() - t0,
        }
    served.close()
    server.join(10)
    return results


def table(rows: list[dict]) -> str:
    lines = [
        "| policy | eager torch (ms) | onnxruntime (ms) | torch / onnx | CPU ms: torch, onnx |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        ratio = r["torch_ms"] / r["onnx_ms"]
        cpu = f"{r['torch_cpu_ms']:.3f}, {r['onnx_cpu_ms']:.3f}" if "onnx_cpu_ms" in r else "-"
        lines.append(
            f"| {r['model']} | {r['torch_ms']:.3f} | {r['onnx_ms']:.3f} | {ratio:.1f}x | {cpu} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="timed steps per side")
    parser.add_argument("--models", nargs="+", default=available())
    parser.add_argument("--flights", type=int, default=0, help="also fly N flights three ways")
    parser.add_argument(
        "--drone-policy", type=Path, default=None, help="also time this trained drone policy"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows = [zoo_latency(name, args.steps, folder) for name in args.models]
        rows += drone_latency(args.steps, folder)
        if args.drone_policy is not None:
            rows += drone_latency(args.steps, folder, args.drone_policy)
        flights = fly_three_ways(args.flights, folder) if args.flights else None
    result = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": __import__("os").cpu_count(),
        "torch": torch.__version__,
        "onnxruntime": __import__("onnxruntime").__version__,
        "threads": 1,
        "steps": args.steps,
        "rows": rows,
        "flights": flights,
    }
    out = Path(__file__).with_suffix(".json")
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(table(rows))
    if flights:
        for name, r in flights.items():
            print(f"{name}: success {r['success_rate']:.2f}, outcomes {r['outcomes']}")
    print(f"results: {out}")


if __name__ == "__main__":
    main()
