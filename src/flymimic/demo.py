"""``flymimic demo``: train every sequence model briefly on a small continuous-time task, then
run a small fly-policy benchmark.

The task: a damped oscillator driven by a piecewise-constant 2-d input, observed at irregular
times. Inputs are the drive and the elapsed time between samples: continuous-time models get
it as ``timespans``, discrete-time ones (LSTM, GRU, TCN) as a third input feature, so every
model sees the same information. The target is the oscillator's position; a model has to
learn the dynamics, not a lookup.

Each model trains for ``--steps`` Adam steps on fresh batches and is scored by its MSE on
held-out sequences against two references: predicting zero, and the best linear map of the
current input. The table is printed and written to ``runs/demo/results.json``.

Then the flies: ``flymimic flies benchmark``'s ``demo`` profile (about a minute on two cores;
:mod:`flymimic.flies.benchmark.pipeline`) trains the VRNN-PI variants, the stochastic RNN and CfC on a
few simulated dishes, evaluates them against the reference fly and writes its report to
``runs/demo/flies`` (``report.md``, ``metrics.json``, figures); the demo prints its headline
table. A rerun replaces the benchmark folder a previous demo wrote (it carries ``DEMO_MARK``),
and only that: any other non-empty folder there is left alone and the flies part refused.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from pathlib import Path

import torch

from flymimic.nn import available, build, model_class
from flymimic.train.synthetic import oscillator_batch

# small sizes so that the whole zoo trains in about a minute on a laptop CPU
DEMO_SIZES = {
    "cfc": {"units": 24, "backbone_units": 32, "backbone_layers": 1, "backbone_dropout": 0.0},
    "sparse_cfc": {
        "inter_neurons": 10,
        "command_neurons": 8,
        "sensory_fanout": 4,
        "inter_fanout": 3,
        "motor_fanin": 4,
    },
    "ctrnn": {"units": 32},
    "gruode": {"units": 32},
    "ltc": {"units": 16},
    "ncp": {
        "inter_neurons": 10,
        "command_neurons": 8,
        "sensory_fanout": 4,
        "inter_fanout": 3,
        "motor_fanin": 4,
    },
    "lstm": {"units": 32, "dropout": 0.0},
    "gru": {"units": 32},
    "tcn": {"filters": 24, "dilations": [1, 2, 4, 8], "dropout": 0.0},
}


# the file that marks a flies benchmark folder as the demo's own, so a rerun may replace it
DEMO_MARK = "written-by-flymimic-demo.txt"


def linear_baseline_mse(
    u: torch.Tensor, y: torch.Tensor, u_test: torch.Tensor, y_test: torch.Tensor
) -> float:
    """MSE of the least-squares affine map from the current input to the target."""
    a = torch.cat([u.reshape(-1, 2), torch.ones(u.shape[0] * u.shape[1], 1)], 1)
    coef = torch.linalg.lstsq(a, y.reshape(-1, 1)).solution
    a_test = torch.cat([u_test.reshape(-1, 2), torch.ones(u_test.shape[0] * u_test.shape[1], 1)], 1)
    return float(((a_test @ coef - y_test.reshape(-1, 1)) ** 2).mean())


def train_one(name: str, steps: int, batch: int, length: int, seed: int, test) -> dict:
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    continuous = model_class(name).continuous_time
    model = build(name, 2 if continuous else 3, 1, **DEMO_SIZES.get(name, {}))

    def run(u: torch.Tensor, dt: torch.Tensor) -> torch.Tensor:
        if continuous:
            return model(u, timespans=dt)[0]
        return model(torch.cat([u, dt.unsqueeze(-1)], -1))[0]

    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    u_test, dt_test, y_test = test
    first_loss = last_loss = math.nan
    start = time.perf_counter()
    model.train()
    for step in range(steps):
        u, dt, y = oscillator_batch(batch, length, generator)
        pred = run(u, dt)
        loss = torch.nn.functional.mse_loss(pred, y)
        optimiser.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimiser.step()
        if hasattr(model, "apply_weight_constraints"):
            model.apply_weight_constraints()
        if step == 0:
            first_loss = loss.item()
        last_loss = loss.item()
    seconds = time.perf_counter() - start
    model.eval()
    with torch.no_grad():
        pred = run(u_test, dt_test)
        test_mse = float(torch.nn.functional.mse_loss(pred, y_test))
    return {
        "model": name,
        "parameters": sum(p.numel() for p in model.parameters() if p.requires_grad),
        "elapsed_time_as": "timespans" if continuous else "input",
        "first_train_mse": first_loss,
        "last_train_mse": last_loss,
        "test_mse": test_mse,
        "ms_per_step": 1000 * seconds / max(steps, 1),
    }


def run_demo(
    models: list[str], steps: int, batch: int, length: int, seed: int, out: Path | None
) -> list[dict]:
    test = oscillator_batch(64, length, torch.Generator().manual_seed(10_000 + seed))
    train_ref = oscillator_batch(256, length, torch.Generator().manual_seed(20_000 + seed))
    zero_mse = float((test[2] ** 2).mean())
    linear_mse = linear_baseline_mse(train_ref[0], train_ref[2], test[0], test[2])
    rows = []
    print(
        f"Driven damped oscillator, irregular sampling: {steps} Adam steps of {batch} x {length}, "
        f"seed {seed}"
    )
    print(
        f"references on the test set: predict zero {zero_mse:.4f}, "
        f"best affine map of the current input {linear_mse:.4f}"
    )
    print(
        f"{'model':<11} {'params':>7} {'dt as':>9} {'train mse':>19} {'test mse':>9} {'ms/step':>8}"
    )
    for name in models:
        r = train_one(name, steps, batch, length, seed, test)
        rows.append(r)
        print(
            f"{r['model']:<11} {r['parameters']:>7,} {r['elapsed_time_as']:>9} "
            f"{r['first_train_mse']:>8.4f} -> {r['last_train_mse']:<7.4f} {r['test_mse']:>9.4f} "
            f"{r['ms_per_step']:>8.1f}"
        )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        summary = {
            "task": "driven damped oscillator",
            "steps": steps,
            "batch": batch,
            "length": length,
            "seed": seed,
            "zero_mse": zero_mse,
            "linear_mse": linear_mse,
            "rows": rows,
        }
        (out / "results.json").write_text(json.dumps(summary, indent=2))
        print(f"wrote {out / 'results.json'}")
    return rows


def _check_flies_out(out: Path) -> None:
    """Refuse a non-empty ``out`` that a previous demo did not write."""
    if out.exists() and any(out.iterdir()) and not (out / DEMO_MARK).is_file():
        raise SystemExit(
            f"{out} exists and was not written by `flymimic demo`; remove it or "
            "choose another --flies-out"
        )


def run_flies_demo(
    out: Path, profile: str = "demo", seed: int = 0, models: tuple[str, ...] | None = None
) -> dict:
    """The flies benchmark's ``profile`` into ``out``; prints its headline table and returns
    its metrics. ``out`` must be new, empty or a previous demo's (then it is replaced)."""
    from flymimic.flies.benchmark.pipeline import MODELS, benchmark, headline

    _check_flies_out(out)
    if out.exists():
        shutil.rmtree(out)  # empty, or a previous demo's
    print(f"\nFly policies: `flymimic flies benchmark` profile {profile!r}, seed {seed} -> {out}")
    start = time.perf_counter()
    result = benchmark(profile, out, seed=seed, models=models or MODELS)
    (out / DEMO_MARK).write_text("written by `flymimic demo`; its next run replaces this folder\n")
    print(headline(result))
    print(f"{time.perf_counter() - start:.0f} s; tables and figures in {out / 'report.md'}")
    return result


def _run(args: argparse.Namespace) -> int:
    from flymimic.flies.benchmark.pipeline import PROFILES

    torch.set_num_threads(args.threads)
    unknown = sorted(set(args.models) - set(available()))
    if unknown:
        raise SystemExit(
            f"unknown model(s) {', '.join(unknown)}; available: {', '.join(available())}"
        )
    if args.flies_profile != "none" and args.flies_profile not in PROFILES:
        raise SystemExit(
            f"--flies-profile {args.flies_profile!r}: not a profile; available: "
            f"{', '.join(PROFILES)}, none"
        )
    flies_out = Path(args.flies_out) if args.flies_out else Path(args.out) / "flies"
    if args.flies_profile != "none":
        _check_flies_out(flies_out)  # before the oscillator's minute, not after
    if args.models:
        run_demo(args.models, args.steps, args.batch, args.length, args.seed, Path(args.out))
    if args.flies_profile != "none":
        run_flies_demo(flies_out, args.flies_profile, args.seed)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="train every sequence model briefly on a small continuous-time task, "
        "then run a small fly-policy benchmark",
    )
    parser.add_argument(
        "--models",
        nargs="*",
        default=available(),
        help="models to train on the oscillator (none: skip it)",
    )
    parser.add_argument("--steps", type=int, default=150, help="Adam steps per model")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=48, help="sequence length")
    parser.add_argument("--seed", type=int, default=0)
    # one thread: these models are small, and on a 2-core machine with anything else running
    # a second OpenMP thread waits on the busy core (cfc: 22 ms/step on 1, 1.8 s on 2)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--out", default="runs/demo", help="folder for results.json")
    parser.add_argument(
        "--flies-profile",
        default="demo",
        help="`flymimic flies benchmark` profile to run after the oscillator "
        "(demo: about a minute; tiny: seconds), or 'none'",
    )
    parser.add_argument(
        "--flies-out",
        default=None,
        help="folder of the flies benchmark (default: OUT/flies); a previous demo's "
        "benchmark there is replaced, any other non-empty folder refused",
    )
    parser.set_defaults(run=_run)
