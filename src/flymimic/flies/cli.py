"""``flymimic flies simulate | import | show | continue | evaluate | benchmark``."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from flymimic.common.cli import UsageError

_EPILOG = """examples:
  flymimic flies simulate --arenas 100 --steps 2000 --seed 0 --out data/flies.h5
  flymimic flies import movie-track.mat other/trx.mat --out data/real.h5
  flymimic flies show data/flies.h5 --png runs/flies.png
  flymimic flies continue --model runs/vrnn --data data/flies.h5 --seed-steps 50 --out runs/cont
  flymimic flies evaluate --model runs/vrnn --data data/flies.h5 --out runs/vrnn/eval
  flymimic flies benchmark --profile quick --out runs/bench-quick
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "flies",
        help="the fly world: simulate, import, show",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="flies_command", metavar="SUBCOMMAND")
    p.set_defaults(run=lambda args: (p.print_help(), 2)[1])
    _add_simulate(sub)
    _add_import(sub)
    _add_show(sub)
    _add_continue(sub)
    _add_evaluate(sub)
    _add_benchmark(sub)


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("simulate", help="demonstrations from the reference fly -> HDF5")
    s.add_argument("--arenas", type=int, required=True, help="number of dishes N")
    s.add_argument("--steps", type=int, required=True, help="frames per dish T")
    s.add_argument("--behaviour", default="default", help="preset name or YAML/JSON file")
    s.add_argument("--arena-radius", type=float, default=65.0, help="dish radius in px")
    s.add_argument("--flies", type=int, default=2, help="flies per dish")
    s.add_argument("--seed", type=int, required=True)
    s.add_argument("--window", type=int, default=200, help="steps per training window")
    s.add_argument("--out", type=Path, required=True, help="output .h5 (must not exist)")
    s.set_defaults(run=run_simulate)


def _add_import(sub: argparse._SubParsersAction) -> None:
    i = sub.add_parser("import", help="FlyTracker *-track.mat / JAABA trx files -> HDF5")
    i.add_argument("paths", nargs="+", type=Path, help="track files, one dish each")
    i.add_argument("--max-interp", type=int, default=5, help="longest gap (frames) to interpolate")
    i.add_argument("--min-length", type=int, default=200, help="shortest stretch kept (frames)")
    i.add_argument("--window", type=int, default=200)
    i.add_argument("--seed", type=int, default=0, help="seed of the train/val/test split")
    i.add_argument("--out", type=Path, required=True)
    i.set_defaults(run=run_import)


def _add_show(sub: argparse._SubParsersAction) -> None:
    w = sub.add_parser("show", help="tracks in the dish and both flies' vision -> PNG")
    w.add_argument("path", type=Path)
    w.add_argument("--seq", type=int, default=0)
    w.add_argument("--frame", type=int, default=None)
    w.add_argument("--steps", type=int, default=300, help="track length drawn")
    w.add_argument("--png", type=Path, default=None, help="default: PATH with .png")
    w.set_defaults(run=run_show)


def _add_continue(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "continue", help="closed-loop continuations of held-out seeds -> tracks, PNG"
    )
    _model_args(c)
    c.add_argument("--seed-steps", type=int, default=50, help="true steps S that seed the policy")
    c.add_argument("--steps", type=int, default=200, help="sampled steps after the seed")
    c.add_argument("--samples", type=int, default=100, help="continuations per seed sequence")
    c.set_defaults(run=run_continue)


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("evaluate", help="Table 1 histogram L1 + held-out NLL vs the floor")
    _model_args(e)
    e.add_argument("--seed-steps", type=int, default=50)
    e.add_argument("--steps", type=int, default=200)
    e.add_argument("--samples", type=int, default=8, help="continuations per seed sequence")
    e.add_argument("--particles", type=int, default=256, help="VRNN: particles of the bound")
    e.add_argument("--max-windows", type=int, default=None, help="score at most this many")
    e.add_argument("--best-of-k", type=int, default=20, help="K of the best-of-K displacement")
    e.set_defaults(run=run_evaluate)


def _add_benchmark(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser(
        "benchmark",
        help="train the paper's models on one dataset, evaluate "
        "all -> metrics.json, report.md, figures",
    )
    b.add_argument(
        "--profile",
        choices=("tiny", "demo", "quick", "long", "paper"),
        default="quick",
        help="tiny: seconds (tests); demo: the `make demo` run, ~30 s; quick: < 15 min "
        "on 2 cores; long: quick trained 3x longer, ~40 min; paper: its sizes",
    )
    b.add_argument(
        "--data",
        type=Path,
        default=None,
        help="dataset .h5 (simulate/import) instead of generating one",
    )
    b.add_argument("--seed", type=int, default=0)
    b.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="models trained at once, one process and thread each (default: "
        "2, or 1 on a one-core machine); the numbers do not depend on it",
    )
    b.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    b.set_defaults(run=run_benchmark)


def _model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        required=True,
        help="run folder or checkpoint (vrnn, srnn, gaussian_nll zoo model), "
        "or 'reference' for the data's own reference fly",
    )
    p.add_argument("--data", type=Path, required=True, help="dataset .h5 (simulate/import)")
    p.add_argument("--split", default="test", help="held-out split (falls back if empty)")
    p.add_argument("--arenas", type=int, default=4, help="seed sequences (one per arena)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output folder")


def _refuse_existing(out: Path) -> None:
    if out.exists():
        raise UsageError(f"{out} exists; choose another --out or remove it first")


def _one_thread() -> None:
    # Batched world tensors are small; intra-op threads cost more than they give (see bench).
    import torch

    torch.set_num_threads(1)


def run_simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset
    from flymimic.flies.reference.simulate import simulate
    from flymimic.flies.world.arena import Arena

    _refuse_existing(args.out)
    _one_thread()
    with tqdm(total=args.steps, desc="simulate", unit="step") as bar:
        rec = simulate(
            args.arenas,
            args.steps,
            args.behaviour,
            Arena(radius=args.arena_radius),
            args.seed,
            args.flies,
            progress=lambda k: bar.update(1),
        )
    counts = write_dataset(
        args.out, sequences_from_recording(rec), rec.meta, window=args.window, seed=args.seed
    )
    print(
        json.dumps(
            {"out": str(args.out), "windows": counts, "clipped_fraction": rec.clipped_fraction}
        )
    )
    return 0


def run_import(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from flymimic.flies.data.dataset import sequences_from_tracks, write_dataset
    from flymimic.flies.data.formats import GapPolicy, load_tracks

    _refuse_existing(args.out)
    _one_thread()
    policy = GapPolicy(max_interp=args.max_interp, min_length=args.min_length)
    seqs, reports, arena = [], {}, None
    with tqdm(total=len(args.paths), desc="import", unit="file") as bar:
        try:
            for k, p in enumerate(args.paths):
                tracks = load_tracks(p)  # a TrackFormatError (a ValueError) goes to run_command
                s, rep = sequences_from_tracks(tracks, arena_id=k, gaps=policy)
                seqs += s
                reports[str(p)] = {**rep, **tracks.report}
                arena = arena or tracks.arena
                bar.update(1)
        except BaseException:
            bar.leave = False  # the bar is cleared: the error's one line is what stays on screen
            raise
    if not seqs:
        raise UsageError("no stretch long enough survived the gap policy; lower --min-length")
    assert arena is not None
    meta = {
        "source": "import",
        "files": [str(p) for p in args.paths],
        "gaps": reports,
        "gap_policy": {"max_interp": args.max_interp, "min_length": args.min_length},
        "arena_radius": arena.radius,
        "ppm": arena.ppm,
        "fps": arena.fps,
        "units": "px",
        "vision": "inverse",
    }
    counts = write_dataset(args.out, seqs, meta, window=args.window, seed=args.seed)
    print(json.dumps({"out": str(args.out), "windows": counts, "gaps": reports}))
    return 0


def run_show(args: argparse.Namespace) -> int:
    from flymimic.flies.eval.show import draw

    png = args.png or args.path.with_suffix(".png")
    try:
        out = draw(args.path, png, seq=args.seq, frame=args.frame, steps=args.steps)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    print(out)
    return 0


def run_continue(args: argparse.Namespace) -> int:
    from flymimic.flies.eval.evaluate import EvalSettings, continuations, load_held_out
    from flymimic.flies.eval.figures import draw_continuation
    from flymimic.flies.policies.loading import load_actor

    _one_thread()
    settings = EvalSettings(args.seed_steps, args.steps, args.samples, args.arenas)
    try:
        held = load_held_out(args.data, args.split)
        c = continuations(load_actor(args.model, held.meta), held, settings, args.seed)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    args.out.mkdir(parents=True, exist_ok=True)
    c.meta.update(
        {"model": str(args.model), "data": str(args.data), "split": held.meta["evaluated_split"]}
    )
    tracks = c.save(args.out / "tracks.npz")
    png = draw_continuation(c, args.out / "continuation.png")
    print(json.dumps({"tracks": str(tracks), "png": str(png), "shape": list(c.state.shape)}))
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
    from flymimic.flies.data.dataset import read_meta
    from flymimic.flies.eval.evaluate import EvalSettings, evaluate
    from flymimic.flies.policies.loading import load_actor

    _one_thread()
    settings = EvalSettings(
        seed_steps=args.seed_steps,
        steps=args.steps,
        samples=args.samples,
        arenas=args.arenas,
        best_of_k=args.best_of_k,
        split=args.split,
        max_windows=args.max_windows,
    )
    try:
        actor = load_actor(args.model, read_meta(args.data), args.particles)
        result = evaluate(actor, args.data, args.out, settings, args.seed)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    print(json.dumps(result, indent=2))
    return 0


def run_benchmark(args: argparse.Namespace) -> int:
    from flymimic.flies.benchmark.pipeline import benchmark

    _refuse_existing(args.out)
    if args.data is not None and not args.data.is_file():
        raise UsageError(f"--data {args.data}: no such file")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    try:
        result = benchmark(args.profile, args.out, args.data, args.seed, workers=args.workers)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    summary = {
        k: {
            "nll_per_step": m["nll_per_step"],
            "hist_l1_mean": sum(m["hist_l1"].values()) / max(len(m["hist_l1"]), 1),
        }
        for k, m in result["models"].items()
    }
    print(
        json.dumps(
            {
                "out": str(args.out),
                "floor_nll_per_step": result["floor_nll_per_step"],
                "models": summary,
            },
            indent=2,
        )
    )
    return 0
