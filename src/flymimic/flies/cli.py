"""``flymimic flies simulate | import | show | continue | evaluate | benchmark``."""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flymimic.common.checks import at_least, more_than
from flymimic.common.cli import UsageError
from flymimic.common.flags import POSITIONAL, add_command, add_group
from flymimic.train.config import RunConfig

_EPILOG = """examples:
  flymimic flies simulate --arenas 100 --steps 2000 --seed 0 --out data/flies.h5
  flymimic flies import movie-track.mat other/trx.mat --out data/real.h5
  flymimic flies train --data data/real.h5 --model vrnn_mixed --out runs/vrnn --train.steps 300
  flymimic flies show data/flies.h5 --png runs/flies.png
  flymimic flies continue --model runs/vrnn --data data/flies.h5 --seed-steps 50 --out runs/cont
  flymimic flies evaluate --model runs/vrnn --data data/flies.h5 --out runs/vrnn/eval
  flymimic flies benchmark --profile quick --out runs/bench-quick
"""


Profile = Literal["tiny", "demo", "quick", "long", "paper"]  # flies.benchmark.profiles.PROFILES


@dataclass
class SimulateOptions:
    """demonstrations from the reference fly -> HDF5"""

    arenas: int = field(metadata=at_least(1))
    """number of dishes N"""
    steps: int = field(metadata=at_least(1))
    """frames per dish T"""
    seed: int
    out: Path
    """output .h5 (must not exist)"""
    behaviour: str = "default"
    """preset name or YAML/JSON file"""
    arena_radius: float = field(default=65.0, metadata=more_than(0))
    """dish radius in px"""
    flies: int = field(default=2, metadata=at_least(1))
    """flies per dish"""
    window: int = field(default=200, metadata=at_least(1))
    """steps per training window"""


@dataclass
class ImportOptions:
    """FlyTracker *-track.mat / JAABA trx files -> HDF5, each chamber its own dish"""

    paths: list[Path] = field(metadata=POSITIONAL)
    """track files (v5/v7 or v7.3); every chamber of a file is a dish"""
    out: Path
    max_interp: int = field(default=5, metadata=at_least(0))
    """longest gap (frames) to interpolate"""
    min_length: int = field(default=200, metadata=at_least(1))
    """shortest stretch kept (frames)"""
    window: int = field(default=200, metadata=at_least(1))
    seed: int = 0
    """seed of the train/val/test split"""
    flies: int = field(default=2, metadata=at_least(1))
    """flies per dish; a chamber with another count is skipped and reported"""
    arena: tuple[float, float, float] | None = None
    """CX CY R in image px: the dish of every one-dish file (over its calibration/trx.arena)"""
    calibration: Path | None = None
    """FlyTracker calibration.mat for every track file (default: the file's sibling)"""
    wing_angles: Literal["auto", "both", "left"] = "auto"
    """trx without wing tips: wing_anglel/r negated both (FlyTracker2WingTracking) or left
    only (ConvertJCtrax2JAABA); auto: left if the file has originaltrackfile"""
    px_per_mm: str = "paper"
    """common scale: a px/mm, 'paper' (the median dish at the paper's 65 px radius) or 'keep'
    (the files' own pixels, which must agree)"""
    fps: str = "30"
    """common frame rate: a rate at or below every file's (faster files are resampled) or
    'keep' (the files' own, which must agree)"""

    def __post_init__(self) -> None:
        self.units()  # a bad --px-per-mm or --fps is refused before any file is read

    def units(self) -> Any:
        """The :class:`~flymimic.flies.data.units.Units` of --px-per-mm and --fps."""
        from flymimic.flies.data.units import Units

        return Units(
            _unit_value("--px-per-mm", self.px_per_mm, ("paper", "keep")),
            _unit_value("--fps", self.fps, ("keep",)),
        )


def _unit_value(flag: str, text: str, words: tuple[str, ...]) -> Any:
    """``text`` as one of ``words`` or a positive number; a UsageError otherwise."""
    if text in words:
        return text
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0 or math.isinf(value):
        allowed = " or ".join(repr(w) for w in words)
        raise UsageError(f"{flag}: expected a number > 0 or {allowed}, got {text!r}")
    return value


@dataclass
class ShowOptions:
    """tracks in the dish and both flies' vision -> PNG"""

    path: Path = field(metadata=POSITIONAL)
    seq: int = field(default=0, metadata=at_least(0))
    frame: int | None = field(default=None, metadata=at_least(0))
    steps: int = field(default=300, metadata=at_least(1))
    """track length drawn"""
    png: Path | None = None
    """default: PATH with .png"""


@dataclass
class HeldOutOptions:
    """A trained fly policy and the held-out dishes it is judged on."""

    model: str
    """run folder or checkpoint (vrnn, srnn, gaussian_nll zoo model), or 'reference' for the
    data's own reference fly"""
    data: Path
    """dataset .h5 (simulate/import)"""
    out: Path
    """output folder"""
    split: str = "test"
    """held-out split (falls back if empty)"""
    arenas: int = field(default=4, metadata=at_least(1))
    """seed sequences (one per arena)"""
    seed: int = 0
    seed_steps: int = field(default=50, metadata=at_least(1))
    """true steps S that seed the policy"""
    steps: int = field(default=200, metadata=at_least(1))
    """sampled steps after the seed"""
    device: str = "cpu"
    """where the policy runs: cpu, cuda, cuda:N or auto (CUDA when present)"""

    def __post_init__(self) -> None:
        from flymimic.nn.device import resolve_device  # torch: only once the command runs

        resolve_device(self.device, "device")  # cuda where there is none: refused now


@dataclass
class ContinueOptions(HeldOutOptions):
    """closed-loop continuations of held-out seeds -> tracks, PNG"""

    samples: int = field(default=100, metadata=at_least(1))
    """continuations per seed sequence"""


@dataclass
class EvaluateOptions(HeldOutOptions):
    """Table 1 histogram L1 + held-out NLL vs the floor"""

    samples: int = field(default=8, metadata=at_least(1))
    """continuations per seed sequence"""
    particles: int = field(default=256, metadata=at_least(1))
    """VRNN: particles of the bound"""
    max_windows: int | None = field(default=None, metadata=at_least(1))
    """score at most this many"""
    best_of_k: int = field(default=20, metadata=at_least(1))
    """K of the best-of-K displacement"""
    table1: Literal["ours", "paper"] = "ours"
    """Table 1's protocol: ours (the held-out split, ten features, degrees) or the paper's
    (the training set, its six features, bin size 1)"""
    convergence_windows: int = field(default=32, metadata=at_least(1))
    """windows a particle likelihood is also estimated on with 4x the particles (its looseness)"""
    json: bool = False
    """print the metrics as JSON instead of the headline table"""


FlyModel = Literal["vrnn_mixed", "vrnn_discrete", "vrnn_gaussian", "srnn", "cfc"]  # MODELS


@dataclass
class TrainOptions:
    """train a fly policy on a dataset (simulate/import) by one of the benchmark's recipes

    Dotted run-config flags (--train.lr 3e-4, --train.steps 500, --model.hparams.hidden_size 64)
    override the recipe; --print-config shows the result."""

    data: Path
    """dataset .h5 (simulate/import); trains on its train split, selects by its val split"""
    out: Path
    """run folder (must not exist, unless --resume)"""
    model: FlyModel = "vrnn_mixed"
    """the recipe: the paper's VRNN-PI with mixed, discrete or Gaussian latents, the stochastic
    RNN baseline (srnn) or a CfC with a Gaussian head"""
    profile: Profile = "quick"
    """the recipe's sizes and budget, as flies benchmark --profile"""
    seed: int = 0
    device: str = "cpu"
    """cpu, cuda, cuda:N or auto (CUDA when present)"""
    resume: bool = False
    """continue OUT from its last checkpoint, with its own config.yaml (+ the flags given)"""
    print_config: bool = False
    """print the resolved run config and stop"""

    def __post_init__(self) -> None:
        from flymimic.nn.device import resolve_device  # torch: only once the command runs

        resolve_device(self.device, "device")


@dataclass
class BenchmarkOptions:
    """train the paper's models on one dataset, evaluate all -> metrics.json, report.md,
    figures"""

    out: Path
    """output folder (must not exist)"""
    profile: Profile = "quick"
    """tiny: seconds (tests); demo: the `make demo` run, ~30 s; quick: ~17 min on 2 cores;
    long: quick trained longer (VRNN-PI 1.5x, srnn 2x); paper: its sizes"""
    data: Path | None = None
    """dataset .h5 (simulate/import) instead of generating one"""
    seed: int = 0
    workers: int = field(default=min(2, os.cpu_count() or 1), metadata=at_least(1))
    """models trained at once, one process (or Ray task) and thread each (2, or 1 on a one-core
    machine); the numbers do not depend on it"""
    json: bool = False
    """print the metrics as JSON instead of the headline table"""
    device: str = "cpu"
    """where the models train and run: cpu, cuda, cuda:N or auto (CUDA when present); with
    --executor ray each model on cuda asks the cluster for a GPU"""
    executor: Literal["local", "ray"] = "local"
    """local: worker processes on this machine; ray: Ray tasks (needs flymimic[cluster]), each
    model's files sent back here, no shared filesystem needed"""
    ray_address: str | None = None
    """with --executor ray: auto (the cluster this machine joined), ray://HOST:PORT (a Ray
    client) or HOST:PORT; default: a Ray started on this machine for the run"""
    vrnn_objective: Literal["rws_smc", "rws"] = "rws_smc"
    """how the VRNN-PIs train: rws_smc (wake-sleep on SMC particle weights, ours) or rws (the
    paper's reweighted wake-sleep with IWAE weights)"""
    proposal: Literal["action", "paper"] = "action"
    """the VRNN-PIs' proposal: action q(z|h,x,y) (ours) or paper q(z|h,x) (eq. 9)"""

    def recipe(self) -> Any:
        """The profile with the VRNN-PIs' trainer and proposal given."""
        from dataclasses import replace

        from flymimic.flies.benchmark.profiles import PROFILES

        p = PROFILES[self.profile]
        if self.proposal != "action":
            p = replace(p, vrnn_hparams={**p.vrnn_hparams, "proposal": self.proposal})
        return replace(p, vrnn_objective=self.vrnn_objective)

    def __post_init__(self) -> None:
        from flymimic.common.executors import check_executor
        from flymimic.nn.device import resolve_device  # torch: only once the command runs

        check_executor(self.executor, self.ray_address)
        if self.executor == "local":  # on Ray the device is the workers', not this machine's
            resolve_device(self.device, "device")  # cuda where there is none: refused now


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = add_group(
        subparsers, "flies", help="the fly world: simulate, import, train, evaluate", epilog=_EPILOG
    )
    add_command(sub, "simulate", run_simulate, SimulateOptions)
    add_command(sub, "import", run_import, ImportOptions)
    add_command(sub, "show", run_show, ShowOptions)
    add_command(sub, "train", run_train, TrainOptions, RunConfig, sections_only=True)
    add_command(sub, "continue", run_continue, ContinueOptions)
    add_command(sub, "evaluate", run_evaluate, EvaluateOptions)
    add_command(sub, "benchmark", run_benchmark, BenchmarkOptions)


def _refuse_existing(out: Path) -> None:
    if out.exists():
        raise UsageError(f"{out} exists; choose another --out or remove it first")


def _one_thread() -> None:
    # Batched world tensors are small; intra-op threads cost more than they give (see bench).
    import torch

    torch.set_num_threads(1)


def run_simulate(args: SimulateOptions) -> int:
    from tqdm import tqdm

    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset
    from flymimic.flies.reference.behaviour import load_behaviour
    from flymimic.flies.reference.simulate import simulate
    from flymimic.flies.world.arena import Arena

    _refuse_existing(args.out)
    load_behaviour(args.behaviour)  # a bad one is refused before the bar starts
    _one_thread()
    with tqdm(total=args.steps, desc="simulate", unit="step") as bar:
        rec = simulate(
            args.arenas,
            args.steps,
            args.behaviour,  # by name: the dataset's meta records the preset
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


def run_import(args: ImportOptions) -> int:
    from tqdm import tqdm

    from flymimic.flies.data.dataset import write_dataset
    from flymimic.flies.data.formats import GapPolicy
    from flymimic.flies.data.importing import (
        ImportSettings,
        import_tracks,
        median_radius,
        radii,
        summary_table,
    )

    _refuse_existing(args.out)
    if args.arena is not None and not args.arena[2] > 0:
        raise UsageError(f"--arena: the radius (third value) must be > 0, got {args.arena[2]}")
    _one_thread()
    policy = GapPolicy(max_interp=args.max_interp, min_length=args.min_length)
    settings = ImportSettings(
        policy, args.flies, args.arena, args.wing_angles, args.calibration, args.units()
    )
    with tqdm(total=len(args.paths), desc="import", unit="file") as bar:
        try:  # a TrackFormatError (a ValueError) goes to run_command as one line
            result = import_tracks(args.paths, settings, progress=lambda: bar.update(1))
        except BaseException:
            bar.leave = False  # the bar is cleared: the error's one line is what stays on screen
            raise
    summary = result.summary
    if not result.dishes:
        why = "; ".join(
            f"{Path(s['file']).name} chamber {s['chamber'] + 1}: {s['reason']}"
            for s in summary["skipped"]
        )
        raise UsageError(f"no dish to import: {why}")
    if not result.sequences:
        raise UsageError(
            f"no stretch of --min-length frames survived the gaps: {_gap_counts(summary)}"
        )
    first = result.dishes[0].arena
    meta = {
        "source": "import",
        "files": [str(p) for p in args.paths],
        "import_summary": summary,
        "gap_policy": {"max_interp": args.max_interp, "min_length": args.min_length},
        "arena_radius": median_radius(result.dishes),  # each sequence keeps its own
        "arena_radii": radii(result.dishes),
        "ppm": first.ppm,  # the common units (flies.data.units)
        "fps": first.fps,
        "units": "px",
        "vision": "inverse",
    }
    counts = write_dataset(args.out, result.sequences, meta, window=args.window, seed=args.seed)
    print(summary_table(summary))
    print(json.dumps({"out": str(args.out), "windows": counts, **summary["totals"]}))
    return 0


def _gap_counts(summary: dict) -> str:
    """Per dish, its frames, those without a usable position and those dropped as too short
    a stretch (for the one-line refusal when no stretch is long enough)."""
    keys = ("bad_frames", "infinite_values", "dropped_short")
    return "; ".join(
        f"{Path(r['dish']).name}: frames {r['frames']}, "
        + ", ".join(f"{k.replace('_', ' ')} {r[k]}" for k in keys)
        for r in summary["dishes"]
    )


def train_config(args: TrainOptions, overrides: list[tuple[str, Any]]) -> Any:
    """The run config of ``flies train``: the recipe on ``--data``, then the overrides; with
    --resume, the run's own config.yaml and the overrides."""
    from flymimic.flies.benchmark.profiles import PROFILES
    from flymimic.flies.benchmark.training import run_config
    from flymimic.train.config import RunConfig, apply_overrides, from_dict, read_file, to_dict

    if args.resume:
        saved = args.out / "config.yaml"
        if not saved.is_file():
            raise UsageError(f"--resume: {saved} not found (train OUT without --resume first)")
        return from_dict(RunConfig, apply_overrides(read_file(saved), overrides))
    _refuse_existing(args.out)
    window = _window_length(args.data)
    config, _ = run_config(args.model, args.data, PROFILES[args.profile], args.seed, args.device)
    recipe = to_dict(config)
    recipe["name"] = args.out.name
    recipe["train"]["progress"] = True
    recipe["data"].update(window=window, shift=window)  # whole windows, as the file cut them
    return from_dict(RunConfig, apply_overrides(recipe, overrides))


def _window_length(path: Path) -> int:
    """The length of the training windows of dataset ``path`` (a UsageError unless it is a
    dataset file with training windows)."""
    from flymimic.flies.data.dataset import window_shapes

    if not path.is_file():
        raise UsageError(f"--data {path}: no such file")
    shape = window_shapes(path)["train"]  # a ConfigError names the file and what is missing
    if not shape[0]:
        raise UsageError(f"--data {path}: its train split has no windows")
    return shape[1]


def run_train(args: TrainOptions, overrides: list[tuple[str, Any]] = ()) -> int:
    import torch

    from flymimic.train.config import to_dict
    from flymimic.train.trainer import train

    config = train_config(args, list(overrides))  # a ConfigError goes to run_command
    if args.print_config:
        print(json.dumps(to_dict(config), indent=2))
        return 0
    torch.manual_seed(config.seed)
    r = train(config, args.out, resume=args.resume)
    b = r.best
    what = config.name if args.resume else f"{args.model} ({args.profile})"
    print(
        f"{what} {r.status} after {r.step} steps; best epoch "
        f"{r.best_epoch} by {config.train.select_by}: train {b['train_loss']:.4g}  "
        f"val {b['val_loss']:.4g}"
    )
    print(f"policy: {args.out} (flymimic flies evaluate --model {args.out} --data {args.data})")
    return 0


def run_show(args: ShowOptions) -> int:
    from flymimic.flies.eval.show import draw

    png = args.png or args.path.with_suffix(".png")
    try:
        out = draw(args.path, png, seq=args.seq, frame=args.frame, steps=args.steps)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    print(out)
    return 0


def run_continue(args: ContinueOptions) -> int:
    from flymimic.flies.eval.evaluate import EvalSettings, continuations, load_held_out
    from flymimic.flies.eval.figures import draw_continuation
    from flymimic.flies.eval.video import write_rollout_gif
    from flymimic.flies.policies.loading import load_actor

    _one_thread()
    settings = EvalSettings(args.seed_steps, args.steps, args.samples, args.arenas)
    try:
        held = load_held_out(args.data, args.split)
        actor = load_actor(args.model, held.meta, device=args.device)
        c = continuations(actor, held, settings, args.seed)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    args.out.mkdir(parents=True, exist_ok=True)
    c.meta.update(
        {"model": str(args.model), "data": str(args.data), "split": held.meta["evaluated_split"]}
    )
    tracks = c.save(args.out / "tracks.npz")
    png = draw_continuation(c, args.out / "continuation.png")
    gif = write_rollout_gif(c, args.out / "rollout.gif")
    files = {"tracks": str(tracks), "png": str(png), "gif": str(gif)}
    print(json.dumps({**files, "shape": list(c.state.shape)}))
    return 0


def run_evaluate(args: EvaluateOptions) -> int:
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
        table1=args.table1,
        convergence_windows=args.convergence_windows,
    )
    try:
        actor = load_actor(args.model, read_meta(args.data), args.particles, device=args.device)
        result = evaluate(actor, args.data, args.out, settings, args.seed)
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    _print_result(result, args.json, args.out / "metrics.json")
    return 0


def _print_result(result: dict, as_json: bool, path: Path) -> None:
    """The headline table (or, with --json, the metrics) and where the full metrics are."""
    from flymimic.flies.benchmark.report import headline

    print(json.dumps(result, indent=2) if as_json else headline(result))
    print(f"metrics: {path}")


def run_benchmark(args: BenchmarkOptions) -> int:
    from flymimic.flies.benchmark.pipeline import benchmark

    _refuse_existing(args.out)
    if args.data is not None and not args.data.is_file():
        raise UsageError(f"--data {args.data}: no such file")
    try:
        result = benchmark(
            args.recipe(),
            args.out,
            args.data,
            args.seed,
            workers=args.workers,
            progress=True,
            device=args.device,
            executor=args.executor,
            ray_address=args.ray_address,
        )
    except OSError as e:  # e.g. not an HDF5 file; a ValueError goes to run_command as it is
        raise UsageError(str(e)) from None
    _print_result(result, args.json, args.out / "metrics.json")
    print(f"report: {args.out / 'report.md'}")
    return 0
