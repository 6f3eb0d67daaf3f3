"""``flymimic drone``: collect, fly, select, synthesize, train, dagger, benchmark.

flymimic drone collect --env training_woods --flights 100 --out data/
flymimic drone fly --policy expert --env urban_patio --flights 20 --out runs/expert_patio
flymimic drone fly --policy expert --env training_woods --distances 10 20 30 45 --flights 5
flymimic drone fly --policy runs/a/policy runs/b/policy --reduce median --env urban_patio
flymimic drone select --policy runs/s{0,100,200,300}/dagger/cfc --env heldout_plaza --top 3
flymimic drone synthesize --data data/ --out synthetic/
flymimic drone train --model ncp --profile quick --data data/ --out runs/drone/ncp_quick
flymimic drone dagger --policy runs/drone/gru --data data_cmd/ --rounds 4 --out runs/gru_dagger
flymimic drone benchmark --profile quick --out runs/drone_benchmark
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flymimic.common.checks import at_least, more_than
from flymimic.common.cli import CommandFailed, UsageError
from flymimic.common.flags import (
    add_command,
    add_group,
    as_flag_error,
    flag_name,
    override_texts,
)
from flymimic.drone.benchmark.profiles import BenchmarkProfile
from flymimic.drone.world.scene import available_scenes
from flymimic.train.config import RunConfig

Renderer = Literal["auto", "gl", "tiny"]
"""auto: the OpenGL renderer where EGL works, else pybullet's; tiny: a fast stand-in (tests)"""
Reduce = Literal["mean", "median"]


@dataclass
class CollectOptions:
    """record expert demonstrations (long runs over the five targets + per-target slices)"""

    env: str = "training_woods"
    """a preset (see `flymimic drone --help`) or a scene .yaml"""
    flights: int = field(default=100, metadata=at_least(1))
    """number of long runs (the thesis has ~100)"""
    out: Path = Path("data/drone")
    """output folder; runs go to OUT/ENV/run_NNNN[_target]"""
    seed: int = 0
    """run i uses seed SEED + i"""
    renderer: Renderer = "auto"
    labels: Literal["imu", "command"] = "imu"
    """imu: measured velocities and yaw rate, as the thesis; command: the expert's commands"""
    time_per_target: float | None = field(default=None, metadata=more_than(0))
    """seconds the expert has to hold a target before it moves on (null: the collection's, 45)"""


@dataclass
class FlyOptions:
    """fly a policy under the closed-loop test protocol (Tables 5.1 / 5.2)"""

    policy: list[str]
    """'expert', 'hover', 'threshold' (the colour-threshold baseline), or a trained policy: a run
    folder, a checkpoint folder or an exported .onnx file; several folders fly as one ensemble"""
    reduce: Reduce | None = None
    """how an ensemble combines its members' commands (null: mean; needs two or more --policy)"""
    env: str = "training_woods"
    """a preset (see `flymimic drone --help`) or a scene .yaml"""
    flights: int = field(default=20, metadata=at_least(1))
    """flights per start distance (Table 5.1: 20)"""
    distances: list[float] = field(default_factory=lambda: [10.0], metadata=more_than(0))
    """start distances in m (range test: 10 20 30 45)"""
    out: Path | None = None
    """results folder (null: runs/fly/POLICY_ENV)"""
    seed: int = 0
    """flight i uses seed SEED + i"""
    workers: int | None = field(default=None, metadata=at_least(1))
    """flights at once, one worker process (or Ray task) and torch thread each (null: one per
    CPU, of this machine or of the Ray cluster); the results do not depend on it"""
    device: str = "cpu"
    """where a trained policy runs: cpu, cuda, cuda:N or auto (CUDA when present)"""
    video: bool = False
    """write an MP4 (or GIF) per flight: camera beside a top-down map"""
    renderer: Renderer = "auto"
    serve_rate: float = field(default=10.0, metadata=more_than(0))
    """an exported .onnx policy flies through the real-time runner of `drone serve` at this rate
    (Hz); its latency and deadline misses go into the results"""
    executor: Literal["local", "ray"] = "local"
    """local: worker processes on this machine; ray: one Ray task per flight (needs
    flymimic[cluster]), the policy's files sent to them, results and videos back in --out"""
    ray_address: str | None = None
    """with --executor ray: auto (the cluster this machine joined), ray://HOST:PORT (a Ray
    client) or HOST:PORT; default: a Ray started on this machine for the run"""

    def __post_init__(self) -> None:
        _check_executor_and_device(self.executor, self.ray_address, self.device)


@dataclass
class SelectOptions:
    """fly trained policies (seeds of one recipe) in a validation scene, rank them, keep the
    top k"""

    policy: list[str]
    """candidate trained policies (run or checkpoint folders); ties keep this order"""
    env: str
    """the validation scene: a preset or scene .yaml that is neither the training scene nor the
    test"""
    flights: int = field(default=100, metadata=at_least(1))
    """flights per candidate, the same starts for each"""
    seed: int = 0
    """flight i uses seed SEED + i"""
    top: int = field(default=3, metadata=at_least(1))
    """how many to keep"""
    reduce: Reduce = "median"
    """how the printed command combines the chosen"""
    out: Path = Path("runs/select")
    """output folder: candidate_NN/ flights, selection.json (a stopped selection resumes)"""
    workers: int | None = field(default=None, metadata=at_least(1))
    """flights at once, one worker process (or Ray task) and torch thread each (null: one per
    CPU, of this machine or of the Ray cluster)"""
    renderer: Renderer = "auto"
    executor: Literal["local", "ray"] = "local"
    """local: worker processes on this machine; ray: one Ray task per flight (needs
    flymimic[cluster]), each candidate's checkpoint sent to them, results back in --out"""
    ray_address: str | None = None
    """with --executor ray: auto, ray://HOST:PORT or HOST:PORT; default: a Ray started here"""
    device: str = "cpu"
    """where the candidates run: cpu, cuda, cuda:N or auto (CUDA when present)"""

    def __post_init__(self) -> None:
        _check_executor_and_device(self.executor, self.ray_address, self.device)


@dataclass
class SynthesizeOptions:
    """closed-loop synthetic sequences from recordings (Algorithm 1), training-only"""

    data: Path = Path("data/drone")
    """folder of run folders (searched recursively)"""
    out: Path = Path("data/synthetic")
    """output folder: OUT/ENV/syn_RUN_K, summary.json, crops.png (Figure 4-1E)"""
    per_run: int = field(default=2, metadata=at_least(1))
    """sequences per run"""
    target: str | None = None
    """only frames of this target (the fine-tuning set, e.g. red_camping_chair)"""
    boxes: Path | None = None
    """CSV of target boxes for real recordings: run,frame,x0,y0,x1,y1 (null: each run's
    boxes.csv, else the simulator's meta)"""
    seed: int = 0


@dataclass
class TrainOptions:
    """train a policy from pixels (Algorithm 2): all runs + synthetic, fine-tune on one target,
    best of S seeds

    Dotted run-config flags (--train.lr 3e-4, data.batch_size=8) apply to both phases."""

    model: str = "ncp"
    """sequence model of the zoo after the CNN head (ncp, cfc, sparse_cfc, ltc, ctrnn, gruode,
    lstm, tcn)"""
    profile: Literal["tiny", "quick", "paper"] = "quick"
    """tiny: the test suite's, learns nothing; quick: 72x128, few epochs and seeds; paper:
    Tables 4.3/4.4"""
    data: Path = Path("data/drone")
    """folder of recorded runs: ours (long runs + per-target slices) or the thesis's layout
    (DATA/stats/ label statistics, used to normalise the labels when there; numbered folders 0/,
    1/, ... without meta.json are Algorithm 1's and only ever train)"""
    synthetic: Path | None = None
    """synthetic runs for the first phase, those without meta.json too (null: the numbered
    folders under --data, else generate OUT/synthetic)"""
    target: str = "red_camping_chair"
    """the fine-tuning target: the slices whose meta.json names it"""
    finetune_runs: list[str] | None = None
    """instead of --target's slices, the runs that fine-tune: folder globs relative to --data
    (recordings without meta.json, such as the thesis's)"""
    dataset: Path | None = None
    """a dataset file (JSON) in place of --finetune-runs: {"finetune": [GLOB, ...],
    "reverse_channels": false}, or a thesis dataset JSON (NAME: [FOLDER, REVERSE, CSV])"""
    reverse_channels: bool = False
    """the frames are stored with their channels reversed (the thesis's flight logs); also set
    by the dataset file"""
    closed_loop: bool = True
    """Algorithm 1's synthetic sequences in both phases (--no-closed-loop: the recordings
    alone)"""
    out: Path | None = None
    """run folder (null: runs/drone/MODEL_PROFILE)"""
    seed: int = 0
    epochs: int | None = field(default=None, metadata=at_least(1))
    """first-phase epochs (null: the profile's)"""
    finetune_epochs: int | None = field(default=None, metadata=at_least(1))
    """fine-tuning epochs (null: the profile's)"""
    seeds: int | None = field(default=None, metadata=at_least(1))
    """fine-tuning seeds S, lowest training loss kept (null: the profile's)"""
    pretrain: bool = True
    """the first phase on all runs (--no-pretrain: the target's slices + synthetic sequences
    alone)"""


@dataclass
class DaggerOptions:
    """DAgger (ours, beyond the thesis): fly a trained policy, label its frames with the
    expert's commands, fine-tune, repeat

    Dotted run-config flags (--train.lr 1e-3) apply to the fine-tuning."""

    policy: Path
    """a `drone train` output folder (trained on --labels command recordings)"""
    data: Path
    """the recordings the policy was trained on (collected with --labels command)"""
    out: Path
    """output folder: onpolicy/ flights, round<i>/ runs, checkpoints/best, summary.json"""
    rounds: int = field(default=4, metadata=at_least(1))
    flights: int = field(default=30, metadata=at_least(1))
    """protocol flights per round (seeds 20000 + 1000 i + k)"""
    steps: int = field(default=200, metadata=at_least(1))
    """fine-tuning optimiser steps per round"""
    env: str = "training_woods"
    """environment the policy flies in (a preset name or a scene YAML)"""
    renderer: Renderer = "auto"


@dataclass
class ServeOptions:
    """serve an exported policy in real time over ZeroMQ: the newest camera frame in, commands
    out at a fixed rate (late frames dropped, deadline misses counted)

    Frames arrive on a PULL socket (--frames) and commands leave on a PUSH socket (--commands);
    the message format is in flymimic.deploy.realtime. A one-part 'end' message stops it."""

    policy: Path
    """an exported drone policy (.onnx, from `flymimic export`)"""
    rate: float = field(default=10.0, metadata=more_than(0))
    """steps per second (Hz)"""
    frames: str = "tcp://127.0.0.1:5555"
    """ZeroMQ endpoint the frames arrive on (bound here)"""
    commands: str = "tcp://127.0.0.1:5556"
    """ZeroMQ endpoint the commands leave on (bound here)"""
    steps: int | None = field(default=None, metadata=at_least(1))
    """stop after this many steps (null: until ended)"""
    duration: float | None = field(default=None, metadata=more_than(0))
    """stop after this many seconds (null: until ended)"""
    threads: int = field(default=1, metadata=at_least(1))
    """onnxruntime's intra-op threads"""
    stats: Path | None = None
    """a JSON file for the run's latency and deadline statistics"""


@dataclass
class BenchmarkOptions:
    """chapter 5 end to end: train every architecture, Tables 5.1/5.2 (+ no-synthetic ablation),
    stress test, saliency, report

    Every field of the profile is a flag too (--flights 5, --dagger-rounds 0, --envs
    training_woods urban_lawn), given in place of the profile's value; the defaults the profile
    flags show are the paper profile's (--profile tiny or quick starts from its own)."""

    profile: Literal["tiny", "quick", "paper"] = "quick"
    """quick: about 2.5 h on this 2-core machine, most of it DAgger (45 min with
    --dagger-rounds 0); paper: the thesis's sizes"""
    out: Path = Path("runs/drone_benchmark")
    """output folder (a stopped run resumes where it was)"""
    data: Path | None = None
    """recorded runs to train on (null: collect OUT/data)"""
    archs: list[str] | None = None
    """only these architectures (null: all eight)"""
    seed: int = 0
    executor: Literal["local", "ray"] = "local"
    """local: worker processes on this machine; ray: each training (with its DAgger rounds)
    and each table cell a Ray task (needs flymimic[cluster]), their inputs sent to them and
    their folders back in --out"""
    ray_address: str | None = None
    """with --executor ray: auto, ray://HOST:PORT or HOST:PORT; default: a Ray started here"""
    device: str = "cpu"
    """where the trainings and DAgger runs train: cpu, cuda, cuda:N or auto (as train.device
    in every training); the flights' policies run on the CPU workers"""

    def __post_init__(self) -> None:
        _check_executor_and_device(self.executor, self.ray_address, self.device)


def _check_executor_and_device(executor: str, address: str | None, device: str = "cpu") -> None:
    """Refuse a bad --executor / --ray-address, or cuda where there is none, now (on Ray the
    device is the workers', not this machine's)."""
    from flymimic.common.executors import check_executor

    check_executor(executor, address)
    if executor == "local":
        from flymimic.nn.device import resolve_device  # torch: only once the command runs

        resolve_device(device, "device")


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = add_group(
        subparsers,
        "drone",
        help="the simulated drone world: collect demonstrations, fly the closed-loop protocol",
        description=__doc__,
        epilog=f"scene presets: {', '.join(available_scenes())}",
    )
    add_command(sub, "collect", run_collect, CollectOptions)
    add_command(sub, "fly", run_fly, FlyOptions)
    add_command(sub, "serve", run_serve, ServeOptions)
    add_command(sub, "select", run_select, SelectOptions)
    add_command(sub, "synthesize", run_synthesize, SynthesizeOptions)
    add_command(sub, "train", run_train, TrainOptions, RunConfig, sections_only=True)
    add_command(sub, "dagger", run_dagger, DaggerOptions, RunConfig, sections_only=True)
    add_command(
        sub, "benchmark", run_benchmark, BenchmarkOptions, BenchmarkProfile, skip=("name", "archs")
    )


def run_collect(args: CollectOptions) -> int:
    from flymimic.drone.learn.collect import MAX_TIME_PER_TARGET, collect_runs
    from flymimic.drone.world.drone_world import DroneWorld, WorldConfig

    _check_scene(args.env)
    world = DroneWorld(args.env, WorldConfig(renderer=args.renderer))
    root = Path(args.out) / world.spec.name
    limit = MAX_TIME_PER_TARGET if args.time_per_target is None else args.time_per_target
    try:
        metas = collect_runs(
            world, root, args.flights, args.seed, args.labels, limit, progress=True
        )
    finally:
        world.close()
    held = sum(s["held"] for m in metas for s in m["segments"])
    total = sum(len(m["segments"]) for m in metas)
    print(
        f"wrote {args.flights} runs and {total} per-target slices to {root} "
        f"({held}/{total} targets held)"
    )
    return 0


def _policy_factory(name: str, device: str = "cpu", serve_rate: float = 10.0) -> Any:
    """:func:`flymimic.drone.eval.cells.policy_factory` of ``--policy NAME``, a trained policy
    loaded once here so that a bad folder fails now, named, and not in a worker."""
    from flymimic.drone.eval.cells import SCRIPTED, policy_factory

    if name in SCRIPTED:
        return policy_factory(name)
    path = Path(name)
    if not path.exists():
        scripted = ", ".join(repr(s) for s in SCRIPTED)
        raise UsageError(f"--policy {name!r} is neither one of {scripted} nor an existing folder")
    if path.suffix == ".onnx":
        from flymimic.drone.policies.onnx import load_onnx_policy

        try:
            load_onnx_policy(path)
        except ValueError as err:
            raise UsageError(f"--policy {name}: {err}") from None
        return policy_factory(path, serve_rate=serve_rate)
    from flymimic.drone.policies.learned import load_policy

    try:
        load_policy(path, device=device)
    except (OSError, ValueError) as err:
        raise UsageError(f"--policy {name}: {err}") from None
    return policy_factory(path, device)


def _require_trained(names: list[str], refusal: str) -> None:
    """Refuse the first of ``names`` that is not a trained policy folder that loads."""
    from flymimic.drone.policies.learned import PolicyFactory

    for name in names:
        if not isinstance(_policy_factory(name), PolicyFactory):
            raise UsageError(f"{refusal}, not {name!r}")


def _ensemble_factory(names: list[str], reduce: str) -> Any:
    from flymimic.drone.policies.ensemble import EnsembleFactory

    _require_trained(names, "an ensemble is of trained policies")
    return EnsembleFactory(names, reduce)


def _check_scene(env: str, flag: str = "--env") -> None:
    """A clear error for a bad ``flag`` (a scene) here, not in a worker."""
    from flymimic.drone.world.scene import load_scene

    try:
        load_scene(env)
    except (ValueError, OSError) as err:
        raise UsageError(f"{flag} {env}: {err}") from None


def _fly_factory(args: FlyOptions) -> tuple[Any, str]:
    """The policy maker of ``--policy`` (one policy, or an ensemble of trained ones) and its
    name in the results."""
    if len(args.policy) == 1:
        if args.reduce is not None:  # silently flying one policy would hide a forgotten member
            raise UsageError(
                "--reduce combines an ensemble's members; give two or more --policy folders"
            )
        factory = _policy_factory(args.policy[0], args.device, args.serve_rate)
        return factory, Path(args.policy[0]).name
    reduce = args.reduce or "mean"
    name = f"ensemble_{reduce}_{len(args.policy)}"
    return _ensemble_factory(args.policy, reduce), name


def run_fly(args: FlyOptions) -> int:
    from flymimic.drone.eval.cells import fly_key
    from flymimic.drone.eval.protocol import (
        balanced_flights,
        run_flights,
        summarise,
        summary_table,
        write_results,
    )
    from flymimic.drone.eval.shipping import shipped_policy
    from flymimic.drone.world.drone_world import WorldConfig

    _check_scene(args.env)
    _, name = _fly_factory(args)  # a bad --policy is refused here, not in a worker
    out = args.out or Path("runs") / "fly" / f"{name}_{Path(args.env).stem}"
    flights = [f for d in args.distances for f in balanced_flights(args.flights, args.seed, d)]
    results = run_flights(
        args.env,
        # the files travel to a worker
        shipped_policy(args.policy, args.reduce, args.device, args.serve_rate),
        flights,
        world_cfg=WorldConfig(renderer=args.renderer),
        workers=args.workers,
        video_dir=Path(out) / "videos" if args.video else None,
        progress=True,
        out_dir=Path(out),  # each flight written as it ends; a rerun flies only the rest
        key=fly_key(args.policy, args.env, args.renderer, args.reduce, args.serve_rate),
        executor=args.executor,
        ray_address=args.ray_address,
    )
    summary = summarise(results, Path(args.env).stem, name)
    if len(args.policy) > 1:
        summary["members"] = [str(p) for p in args.policy]
    path = write_results(out, results, summary)
    print(summary_table(summary))
    print(f"results: {path}")
    return 0


def run_serve(args: ServeOptions) -> int:
    import json

    from flymimic.common.files import atomic_write_json
    from flymimic.drone.policies.onnx import load_onnx_policy, serve

    if args.policy.suffix != ".onnx":
        raise UsageError(f"--policy {args.policy}: expected an exported .onnx file")
    try:
        load_onnx_policy(args.policy)
    except ValueError as err:
        raise UsageError(f"--policy {args.policy}: {err}") from None
    print(
        f"serving {args.policy} at {args.rate:g} Hz: frames {args.frames}, commands {args.commands}"
    )
    try:
        stats = serve(
            args.policy,
            args.rate,
            args.frames,
            args.commands,
            args.steps,
            args.duration,
            args.threads,
        )
    except OSError as err:  # zmq.ZMQError is an OSError: an endpoint in use or malformed
        raise CommandFailed(f"drone serve: {err}") from None
    summary = stats.summary()
    print(json.dumps(summary))
    if args.stats is not None:
        atomic_write_json(args.stats, summary)
    return 0


def run_select(args: SelectOptions) -> int:
    from flymimic.drone.eval.selection import select_policies, selection_table
    from flymimic.drone.world.drone_world import WorldConfig

    _check_scene(args.env)
    _require_trained(args.policy, "candidates are trained policies")
    selection = select_policies(  # a ValueError (e.g. --top out of range) is the user's
        args.policy,
        args.env,
        args.out,
        flights=args.flights,
        seed=args.seed,
        top=args.top,
        reduce=args.reduce,
        workers=args.workers,
        world_cfg=WorldConfig(renderer=args.renderer),
        progress=True,
        executor=args.executor,
        ray_address=args.ray_address,
        device=args.device,
    )
    print(selection_table(selection))
    print(f"results: {Path(args.out) / 'selection.json'}")
    return 0


def run_synthesize(args: SynthesizeOptions) -> int:
    from flymimic.drone.learn.synthetic import synthesize

    # a RecordingError (a ValueError) or FileExistsError is the user's: run_command reports it
    s = synthesize(
        args.data,
        args.out,
        per_run=args.per_run,
        seed=args.seed,
        target=args.target,
        boxes=args.boxes,
        progress=True,
    )
    b = s["balance"]
    print(
        f"wrote {s['sequences']} synthetic sequences ({s['frames']} frames) from {s['runs']} runs "
        f"to {args.out}; mean yaw {b['yaw_mean']:+.4f} rad/s, mean throttle "
        f"{b['throttle_mean']:+.4f} m/s; crops: {args.out / 'crops.png'}"
    )
    return 0


def train_spec(args: TrainOptions, overrides: list[tuple[str, Any]]) -> Any:
    """``drone train``'s options and run-config overrides as Algorithm 2's
    :class:`TrainingSpec`."""
    from flymimic.drone.learn.training import TrainingSpec, resolve_profile

    profile = resolve_profile(args.profile, args.epochs, args.finetune_epochs, args.seeds)
    finetune, reverse = _finetune_selection(args)
    return TrainingSpec(
        model=args.model,
        data=Path(args.data),
        profile=profile,
        synthetic=args.synthetic,
        target=args.target,
        seed=args.seed,
        overrides=tuple(override_texts(overrides)),
        pretrain=args.pretrain,
        closed_loop=args.closed_loop,
        finetune_runs=tuple(finetune),
        reverse_channels=reverse,
    )


def _finetune_selection(args: TrainOptions) -> tuple[list[str], bool]:
    """The fine-tuning globs and channel order of ``--finetune-runs`` / ``--dataset`` /
    ``--reverse-channels``, each glob checked to select a run under ``--data`` (a ConfigError
    naming the flag or the file)."""
    from flymimic.drone.data.dataset_file import check_globs, read_dataset_file
    from flymimic.drone.data.recording import list_runs

    if args.dataset is not None and args.finetune_runs:
        raise UsageError("--finetune-runs and --dataset both say which runs fine-tune; give one")
    if args.dataset is not None:
        dataset = read_dataset_file(args.dataset)
        check_globs(dataset.finetune, list_runs(args.data), args.data, f"{args.dataset}: finetune")
        return dataset.finetune, args.reverse_channels or dataset.reverse_channels
    if args.finetune_runs:
        check_globs(args.finetune_runs, list_runs(args.data), args.data, "--finetune-runs")
    return list(args.finetune_runs or []), args.reverse_channels


def run_train(args: TrainOptions, overrides: list[tuple[str, Any]] = (), train: Any = None) -> int:
    """``train``: Algorithm 2's runner (default :func:`train_drone_policy`)."""
    from flymimic.drone.learn.training import train_drone_policy

    out = args.out or Path("runs") / "drone" / f"{args.model}_{args.profile}"
    # a RecordingError or ConfigError (both ValueErrors) or FileExistsError is the user's
    s = (train or train_drone_policy)(train_spec(args, list(overrides)), out)
    f = s["finetune"]
    first = (
        f"pretrain train loss {s['pretrain']['train_loss']:.4f}; "
        if s["pretrain"]
        else "no pretraining; "
    )
    print(
        f"trained {args.model} ({args.profile}) in {s['seconds']:.0f} s: {first}fine-tuned seed "
        f"{f['selected_seed']} train loss {f['best']['train_loss']:.4f}"
    )
    print(f"policy: {out} (flymimic drone fly --policy {out})")
    return 0


def run_dagger(args: DaggerOptions, overrides: list[tuple[str, Any]] = ()) -> int:
    from flymimic.drone.learn.dagger import dagger
    from flymimic.drone.world.drone_world import WorldConfig

    try:  # a RecordingError or ConfigError (ValueErrors) goes to run_command as it is
        s = dagger(
            args.policy,
            args.data,
            args.out,
            rounds=args.rounds,
            flights=args.flights,
            steps=args.steps,
            env=args.env,
            overrides=override_texts(overrides),
            world_config=WorldConfig(renderer=args.renderer),
        )
    except (FileNotFoundError, FileExistsError):
        raise  # the user's: run_command says so, exit 2
    except OSError as err:  # the disk or the system failed at run time: one line, exit 1
        raise CommandFailed(str(err)) from None
    for r in s["rounds"]:
        print(
            f"round {r['round']}: {r['outcomes'].get('success', 0)}/{r['flights']} successes, "
            f"{r['within_2m']} within 2 m"
        )
    print(f"policy: {args.out} (flymimic drone fly --policy {args.out})")
    return 0


def benchmark_profile(
    args: BenchmarkOptions, overrides: list[tuple[str, Any]] = ()
) -> BenchmarkProfile:
    """``--profile`` with the profile fields given as flags in place of its own; a bad value is
    refused here, before the first stage."""
    from dataclasses import asdict, replace

    from flymimic.common.config import apply_overrides, from_dict
    from flymimic.drone.benchmark.profiles import PROFILES

    try:
        data = apply_overrides(asdict(PROFILES[args.profile]), list(overrides))
        profile = from_dict(BenchmarkProfile, data)
    except ValueError as e:
        raise UsageError(str(as_flag_error(e))) from None
    given = dict(overrides)  # a misspelt scene fails now, not after the first stage
    for key, scenes in (
        ("train_env", [profile.train_env]),
        ("range_env", [profile.range_env]),
        ("envs", profile.envs),
    ):
        for scene in scenes if key in given else ():
            _check_scene(scene, flag_name(key))
    if args.device != "cpu":  # the CPU default leaves the profile (and its runs' keys) as it is
        device = [f"train.device={args.device}"]
        profile = replace(profile, train_overrides=[*profile.train_overrides, *device])
    return profile


def run_benchmark(
    args: BenchmarkOptions,
    overrides: list[tuple[str, Any]] = (),
    benchmark: Any = None,
    **options: Any,
) -> int:
    """``benchmark``: the benchmark's runner (default :func:`pipeline.benchmark`), given
    ``options`` beside the profile (e.g. ``time_per_target``)."""
    from flymimic.drone.benchmark import pipeline

    run = benchmark or pipeline.benchmark
    try:  # a RecordingError or ConfigError (ValueErrors) goes to run_command as it is
        profile = benchmark_profile(args, overrides)
        where = {"executor": args.executor, "ray_address": args.ray_address}
        r = run(
            profile, args.out, data=args.data, seed=args.seed, archs=args.archs, **where, **options
        )
    except (FileNotFoundError, FileExistsError):
        raise  # the user's: run_command says so, exit 2
    except OSError as err:  # the disk or the system failed at run time: one line, exit 1
        raise CommandFailed(str(err)) from None
    env = r["config"]["profile"]["envs"][0]
    for arch, row in r["closed_loop"].items():
        print(f"{arch:>12}: {100 * row[env]['success_rate']:.0f}% in {env}")
    print(f"report: {args.out / 'report.md'}")
    return 0
