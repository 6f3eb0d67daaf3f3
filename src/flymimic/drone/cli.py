"""``flymimic drone``: collect, fly, select, synthesize, train, dagger, benchmark.

flymimic drone collect --env training_woods --flights 100 --out data/
flymimic drone fly --policy expert --env urban_patio --flights 20 --out runs/expert_patio
flymimic drone fly --policy expert --env training_woods --distances 10 20 30 45 --flights 5
flymimic drone fly --policy runs/a/policy runs/b/policy --reduce median --env urban_patio
flymimic drone select --policy runs/s{0,100,200,300}/dagger/cfc --env heldout_plaza.yaml --top 3
flymimic drone synthesize --data data/ --out synthetic/
flymimic drone train --model ncp --profile quick --data data/ --out runs/drone/ncp_quick
flymimic drone dagger --policy runs/drone/gru --data data_cmd/ --rounds 4 --out runs/gru_dagger
flymimic drone benchmark --profile quick --out runs/drone_benchmark
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flymimic.common.cli import CommandFailed, UsageError
from flymimic.drone.world.scene import available_scenes

RENDERERS = ["auto", "gl", "tiny"]


def _add_collect(sub: argparse._SubParsersAction, envs: str) -> None:
    c = sub.add_parser(
        "collect",
        help="record expert demonstrations (long runs over the five targets + per-target slices)",
    )
    c.add_argument("--env", default="training_woods", help=f"preset ({envs}) or scene .yaml")
    c.add_argument(
        "--flights", type=int, default=100, help="number of long runs (the thesis has ~100)"
    )
    c.add_argument(
        "--out",
        type=Path,
        default=Path("data/drone"),
        help="output folder; runs go to OUT/ENV/run_NNNN[_target]",
    )
    c.add_argument("--seed", type=int, default=0, help="run i uses seed SEED + i")
    c.add_argument("--renderer", default="auto", choices=RENDERERS)
    c.add_argument(
        "--labels",
        default="imu",
        choices=["imu", "command"],
        help="imu: measured velocities and yaw rate, as the thesis (default); "
        "command: the expert's commands",
    )
    c.add_argument(
        "--time-per-target",
        type=float,
        default=None,
        help="seconds the expert has to hold a target before it moves on (default: the "
        "collection's, 45)",
    )
    c.set_defaults(run=run_collect)


def _add_fly(sub: argparse._SubParsersAction, envs: str) -> None:
    f = sub.add_parser(
        "fly", help="fly a policy under the closed-loop test protocol (Tables 5.1 / 5.2)"
    )
    f.add_argument(
        "--policy",
        required=True,
        nargs="+",
        help="'expert', 'hover', or a trained policy: a run folder or a checkpoint folder; "
        "several folders fly as one ensemble",
    )
    f.add_argument(
        "--reduce",
        choices=["mean", "median"],
        help="how an ensemble combines its members' commands (default mean; needs two or more "
        "--policy)",
    )
    f.add_argument("--env", default="training_woods", help=f"preset ({envs}) or scene .yaml")
    f.add_argument(
        "--flights", type=int, default=20, help="flights per start distance (Table 5.1: 20)"
    )
    f.add_argument(
        "--distances",
        type=float,
        nargs="+",
        default=[10.0],
        help="start distances in m (range test: 10 20 30 45)",
    )
    f.add_argument(
        "--out", type=Path, default=None, help="results folder (default runs/fly/POLICY_ENV)"
    )
    f.add_argument("--seed", type=int, default=0, help="flight i uses seed SEED + i")
    f.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    f.add_argument(
        "--video",
        action="store_true",
        help="write an MP4 (or GIF) per flight: camera beside a top-down map",
    )
    f.add_argument("--renderer", default="auto", choices=RENDERERS)
    f.set_defaults(run=run_fly)


def _add_select(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "select",
        help="fly trained policies (seeds of one recipe) in a validation scene, rank them, "
        "keep the top k",
    )
    s.add_argument(
        "--policy",
        required=True,
        nargs="+",
        help="candidate trained policies (run or checkpoint folders); ties keep this order",
    )
    s.add_argument(
        "--env",
        required=True,
        help="the validation scene: a preset or scene .yaml that is neither the training scene "
        "nor the test",
    )
    s.add_argument(
        "--flights", type=int, default=100, help="flights per candidate, the same starts for each"
    )
    s.add_argument("--seed", type=int, default=0, help="flight i uses seed SEED + i")
    s.add_argument("--top", type=int, default=3, help="how many to keep")
    s.add_argument(
        "--reduce",
        choices=["mean", "median"],
        default="median",
        help="how the printed command combines the chosen",
    )
    s.add_argument(
        "--out",
        type=Path,
        default=Path("runs/select"),
        help="output folder: candidate_NN/ flights, selection.json (a stopped selection resumes)",
    )
    s.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    s.add_argument("--renderer", default="auto", choices=RENDERERS)
    s.set_defaults(run=run_select)


def _add_synthesize(sub: argparse._SubParsersAction) -> None:
    y = sub.add_parser(
        "synthesize",
        help="closed-loop synthetic sequences from recordings (Algorithm 1), training-only",
    )
    y.add_argument(
        "--data",
        type=Path,
        default=Path("data/drone"),
        help="folder of run folders (searched recursively)",
    )
    y.add_argument(
        "--out",
        type=Path,
        default=Path("data/synthetic"),
        help="output folder: OUT/ENV/syn_RUN_K, summary.json, crops.png (Figure 4-1E)",
    )
    y.add_argument("--per-run", type=int, default=2, help="sequences per run")
    y.add_argument(
        "--target",
        default=None,
        help="only frames of this target (the fine-tuning set, e.g. red_camping_chair)",
    )
    y.add_argument(
        "--boxes",
        type=Path,
        default=None,
        help="CSV of target boxes for real recordings: run,frame,x0,y0,x1,y1 (default: each "
        "run's boxes.csv, else the simulator's meta)",
    )
    y.add_argument("--seed", type=int, default=0)
    y.set_defaults(run=run_synthesize)


def _add_train(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser(
        "train",
        help="train a policy from pixels (Algorithm 2): all runs + synthetic, fine-tune on one "
        "target, best of S seeds",
    )
    t.add_argument(
        "--model",
        default="ncp",
        help="sequence model of the zoo after the CNN head (ncp, cfc, sparse_cfc, ltc, ctrnn, "
        "gruode, lstm, tcn)",
    )
    t.add_argument(
        "--profile",
        default="quick",
        choices=["tiny", "quick", "paper"],
        help="tiny: the test suite's, learns nothing; quick: 72x128, few epochs and seeds; "
        "paper: Tables 4.3/4.4",
    )
    t.add_argument(
        "--data",
        type=Path,
        default=Path("data/drone"),
        help="folder of recorded runs (long runs + per-target slices)",
    )
    t.add_argument(
        "--synthetic",
        type=Path,
        default=None,
        help="synthetic runs for the first phase (default: generate OUT/synthetic)",
    )
    t.add_argument("--target", default="red_camping_chair", help="the fine-tuning target")
    t.add_argument(
        "--out", type=Path, default=None, help="run folder (default runs/drone/MODEL_PROFILE)"
    )
    t.add_argument("--seed", type=int, default=0)
    t.add_argument(
        "--epochs", type=int, default=None, help="first-phase epochs (default: the profile's)"
    )
    t.add_argument(
        "--finetune-epochs",
        type=int,
        default=None,
        help="fine-tuning epochs (default: the profile's)",
    )
    t.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="fine-tuning seeds S, lowest training loss kept (default: the profile's)",
    )
    t.add_argument(
        "--no-pretrain",
        action="store_true",
        help="leave out the first phase (all runs): train on the target's slices + synthetic "
        "sequences alone",
    )
    t.add_argument(
        "overrides",
        nargs="*",
        help="dotted config overrides for both phases, e.g. data.batch_size=8 train.threads=1",
    )
    t.set_defaults(run=run_train)


def _add_dagger(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser(
        "dagger",
        help="DAgger (ours, beyond the thesis): fly a trained policy, label its frames with the "
        "expert's commands, fine-tune, repeat",
    )
    g.add_argument(
        "--policy",
        type=Path,
        required=True,
        help="a `drone train` output folder (trained on --labels command recordings)",
    )
    g.add_argument(
        "--data",
        type=Path,
        required=True,
        help="the recordings the policy was trained on (collected with --labels command)",
    )
    g.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: onpolicy/ flights, round<i>/ runs, checkpoints/best, summary.json",
    )
    g.add_argument("--rounds", type=int, default=4)
    g.add_argument(
        "--flights",
        type=int,
        default=30,
        help="protocol flights per round (seeds 20000 + 1000 i + k)",
    )
    g.add_argument("--steps", type=int, default=200, help="fine-tuning optimiser steps per round")
    g.add_argument(
        "--env",
        default="training_woods",
        help="environment the policy flies in (a preset name or a scene YAML)",
    )
    g.add_argument("--renderer", default="auto", choices=RENDERERS)
    g.add_argument(
        "overrides",
        nargs="*",
        help="dotted config overrides for the fine-tuning, e.g. train.lr=1e-3",
    )
    g.set_defaults(run=run_dagger)


def _add_benchmark(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser(
        "benchmark",
        help="chapter 5 end to end: train every architecture, Tables 5.1/5.2 (+ no-synthetic "
        "ablation), stress test, saliency, report",
    )
    b.add_argument(
        "--profile",
        default="quick",
        choices=["tiny", "quick", "paper"],
        help="quick: this 2-core machine in under 90 min; paper: the thesis's sizes",
    )
    b.add_argument(
        "--out",
        type=Path,
        default=Path("runs/drone_benchmark"),
        help="output folder (a stopped run resumes where it was)",
    )
    b.add_argument(
        "--data",
        type=Path,
        default=None,
        help="recorded runs to train on (default: collect OUT/data)",
    )
    b.add_argument(
        "--archs", nargs="+", default=None, help="only these architectures (default: all eight)"
    )
    b.add_argument("--seed", type=int, default=0)
    b.add_argument(
        "--train-env",
        default=None,
        help="where demonstrations are collected and DAgger flies: a preset or a scene .yaml "
        "(default: the profile's, training_woods)",
    )
    b.add_argument(
        "--dagger-rounds",
        type=int,
        default=None,
        help="DAgger rounds after Algorithm 2 (default: the profile's; 0: cloning alone)",
    )
    b.add_argument(
        "--dagger-lr",
        type=float,
        default=None,
        help="DAgger's fine-tuning learning rate (default: the training's)",
    )
    b.add_argument(
        "--flights",
        type=int,
        default=None,
        help="Table 5.1's flights per cell (default: the profile's, 20 as the thesis; starts "
        "SEED .. SEED+N-1)",
    )
    b.set_defaults(run=run_benchmark)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "drone",
        help="the simulated drone world: collect demonstrations, fly the closed-loop protocol",
    )
    sub = p.add_subparsers(dest="drone_command", metavar="SUBCOMMAND")
    envs = ", ".join(available_scenes())
    _add_collect(sub, envs)
    _add_fly(sub, envs)
    _add_select(sub)
    _add_synthesize(sub)
    _add_train(sub)
    _add_dagger(sub)
    _add_benchmark(sub)
    p.set_defaults(run=lambda args: (p.print_help(), 2)[1])


def run_collect(args: argparse.Namespace) -> int:
    from flymimic.drone.learn.collect import MAX_TIME_PER_TARGET, collect_runs
    from flymimic.drone.world.drone_world import DroneWorld, WorldConfig

    _check_scene(args.env)
    world = DroneWorld(args.env, WorldConfig(renderer=args.renderer))
    root = Path(args.out) / world.spec.name
    limit = MAX_TIME_PER_TARGET if args.time_per_target is None else args.time_per_target
    if limit <= 0:
        raise UsageError(f"--time-per-target: must be more than 0 seconds, got {limit}")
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


def _policy_factory(name: str) -> Any:
    """:func:`flymimic.drone.eval.cells.policy_factory` of ``--policy NAME``, a trained policy
    loaded once here so that a bad folder fails now, named, and not in a worker."""
    from flymimic.drone.eval.cells import EXPERT, HOVER, policy_factory

    if name in (EXPERT, HOVER):
        return policy_factory(name)
    path = Path(name)
    if not path.exists():
        raise UsageError(f"--policy {name!r} is neither 'expert', 'hover' nor an existing folder")
    from flymimic.drone.policies.learned import load_policy

    try:
        load_policy(path)
    except (OSError, ValueError) as err:
        raise UsageError(f"--policy {name}: {err}") from None
    return policy_factory(path)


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


def _fly_factory(args: argparse.Namespace) -> tuple[Any, str]:
    """The policy maker of ``--policy`` (one policy, or an ensemble of trained ones) and its
    name in the results."""
    if len(args.policy) == 1:
        if args.reduce is not None:  # silently flying one policy would hide a forgotten member
            raise UsageError(
                "--reduce combines an ensemble's members; give two or more --policy folders"
            )
        return _policy_factory(args.policy[0]), Path(args.policy[0]).name
    reduce = args.reduce or "mean"
    name = f"ensemble_{reduce}_{len(args.policy)}"
    return _ensemble_factory(args.policy, reduce), name


def run_fly(args: argparse.Namespace) -> int:
    from flymimic.drone.eval.protocol import (
        balanced_flights,
        run_flights,
        summarise,
        summary_table,
        write_results,
    )
    from flymimic.drone.world.drone_world import WorldConfig

    _check_scene(args.env)
    factory, name = _fly_factory(args)
    out = args.out or Path("runs") / "fly" / f"{name}_{Path(args.env).stem}"
    flights = [f for d in args.distances for f in balanced_flights(args.flights, args.seed, d)]
    results = run_flights(
        args.env,
        factory,
        flights,
        world_cfg=WorldConfig(renderer=args.renderer),
        workers=args.workers,
        video_dir=Path(out) / "videos" if args.video else None,
        progress=True,
    )
    summary = summarise(results, Path(args.env).stem, name)
    if len(args.policy) > 1:
        summary["members"] = [str(p) for p in args.policy]
    path = write_results(out, results, summary)
    print(summary_table(summary))
    print(f"results: {path}")
    return 0


def run_select(args: argparse.Namespace) -> int:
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
    )
    print(selection_table(selection))
    print(f"results: {Path(args.out) / 'selection.json'}")
    return 0


def run_synthesize(args: argparse.Namespace) -> int:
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


def train_spec(args: argparse.Namespace) -> Any:
    """``drone train``'s arguments as Algorithm 2's :class:`TrainingSpec`."""
    from flymimic.drone.learn.training import TrainingSpec, resolve_profile

    profile = resolve_profile(args.profile, args.epochs, args.finetune_epochs, args.seeds)
    return TrainingSpec(
        model=args.model,
        data=Path(args.data),
        profile=profile,
        synthetic=args.synthetic,
        target=args.target,
        seed=args.seed,
        overrides=tuple(args.overrides),
        pretrain=not args.no_pretrain,
    )


def run_train(args: argparse.Namespace, train: Any = None) -> int:
    """``train``: Algorithm 2's runner (default :func:`train_drone_policy`)."""
    from flymimic.drone.learn.training import train_drone_policy

    out = args.out or Path("runs") / "drone" / f"{args.model}_{args.profile}"
    # a RecordingError or ConfigError (both ValueErrors) or FileExistsError is the user's
    s = (train or train_drone_policy)(train_spec(args), out)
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


def run_dagger(args: argparse.Namespace) -> int:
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
            overrides=args.overrides,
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


def benchmark_profile(args: argparse.Namespace) -> Any:
    """``--profile`` with the flags that are given in place of its fields; a bad flag is
    refused here, before the first stage."""
    from dataclasses import replace

    from flymimic.drone.benchmark.profiles import PROFILES

    if args.train_env is not None:  # a misspelt scene fails now, not after the first stage
        _check_scene(args.train_env, "--train-env")
    if (args.dagger_rounds or 0) < 0:
        raise UsageError(f"--dagger-rounds must be 0 or more, got {args.dagger_rounds}")
    if args.dagger_lr is not None and not args.dagger_lr > 0:
        raise UsageError(f"--dagger-lr must be positive, got {args.dagger_lr}")
    if args.flights is not None and args.flights < 1:
        raise UsageError(f"--flights must be 1 or more, got {args.flights}")
    given = (
        ("train_env", args.train_env),
        ("dagger_rounds", args.dagger_rounds),
        ("dagger_lr", args.dagger_lr),
        ("flights", args.flights),
    )
    return replace(PROFILES[args.profile], **{k: v for k, v in given if v is not None})


def run_benchmark(args: argparse.Namespace, benchmark: Any = None, **options: Any) -> int:
    """``benchmark``: the benchmark's runner (default :func:`pipeline.benchmark`), given
    ``options`` beside the profile (e.g. ``time_per_target``)."""
    from flymimic.drone.benchmark import pipeline

    run = benchmark or pipeline.benchmark
    try:  # a RecordingError or ConfigError (ValueErrors) goes to run_command as it is
        profile = benchmark_profile(args)
        r = run(profile, args.out, data=args.data, seed=args.seed, archs=args.archs, **options)
    except (FileNotFoundError, FileExistsError):
        raise  # the user's: run_command says so, exit 2
    except OSError as err:  # the disk or the system failed at run time: one line, exit 1
        raise CommandFailed(str(err)) from None
    env = r["config"]["profile"]["envs"][0]
    for arch, row in r["closed_loop"].items():
        print(f"{arch:>12}: {100 * row[env]['success_rate']:.0f}% in {env}")
    print(f"report: {args.out / 'report.md'}")
    return 0
