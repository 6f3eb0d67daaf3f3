"""``flymimic drone benchmark``: the thesis's chapter 5, end to end, on the simulated world.

    flymimic drone benchmark --profile quick --out runs/drone_benchmark

Stages (each is skipped when its output is on disk already, so a stopped run resumes):

    data        expert demonstrations in ``train_env`` (training_woods unless set; ``collect_flights``
                long runs + their per-target slices, labelled ``labels``) into OUT/data, or ``--data``
    synthetic   Algorithm 1 once for every architecture: all targets (pretraining) and the
                red camping chair (fine-tuning), OUT/synthetic and OUT/synthetic_<target>
    train       Algorithm 2 per architecture, OUT/policies/<arch>; and the ablation without
                Algorithm 1 (``closed_loop=False``), OUT/policies_no_synthetic/<arch>;
                ``train_workers`` architectures at once, one thread each
    dagger      (ours, when ``dagger_rounds`` > 0) each trained policy fine-tuned on its own
                expert-labelled flights in ``train_env`` (:mod:`.dagger`), OUT/dagger/<arch> and
                OUT/dagger_no_synthetic/<arch>; the tables then fly DAgger's selected policy,
                and its round 0 (the cloned policy on its own flights) is behaviour cloning's
    fly         Table 5.1: the expert and every policy in the four environments, ``flights``
                each from ~10 m; Table 5.2: the range test in training_woods from 10/20/30/45 m,
                ``range_flights`` each (the thesis: n = 20 and n = 5); the no-synthetic
                policies in the four environments. OUT/flights/<table>/<arch>/<env>/
    stress      Figure 5-1 on the first 40 % of recorded chair slices (:mod:`.stress`)
    saliency    VisualBackProp overlays and the saliency mass inside the target's true box
                (:mod:`.attention`)
    openloop    every policy over the expert's own protocol flights in training_woods:
                agreement with the recorded labels per channel and the yaw lag (:mod:`.openloop`)
    report      OUT/metrics.json (shape below), OUT/report.md, OUT/figures/, a few videos

``metrics.json``::

    {"closed_loop": {"<arch>": {"<env>": {"success_rate", "flights", "ci95", "outcomes", "reached_radius",
                                          "lookalike_starts": {"flights", "successes"}}}},
     "range": {"<arch>": {"10": {...}, "20": ..., "30": ..., "45": ...}},
     "no_synthetic": {same as closed_loop}, "stress": {...}, "saliency_in_target": {...},
     "openloop": {"<arch>": {"vx": {"corr", "r2"}, ..., "yaw_lag_steps", "yaw_lag_corr"}},
     "training": {"<arch>": {...}}, "dagger": {"closed_loop": {"<arch>": {"successes": [per round],
     "selected_round", ...}}, "no_synthetic": {...}}, "config": {...}}

``expert`` is one of the archs of ``closed_loop`` and ``range``. Success rates carry a 95 %
Wilson score interval: with n = 20 an observed 50 % spans roughly 30-70 %, so differences of
less than ~30 points between two rows are not evidence of anything.
"""

from __future__ import annotations

import json
import platform
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from flymimic.common.processes import map_in_processes
from flymimic.common.stats import wilson_interval
from flymimic.drone.learn.training import FINETUNE_TARGET, train_drone_policy
from flymimic.drone.learn.training import PROFILES as TRAIN_PROFILES

ARCHS = (
    "lstm",
    "ctrnn",
    "gruode",
    "tcn",
    "ltc",
    "ncp",
    "cfc",
    "sparse_cfc",
)  # Table 5.1's rows + LTC
ENVIRONMENTS = ("training_woods", "alternative_woods", "urban_lawn", "urban_patio")

# Tables 5.1 and 5.2 of the thesis, for the report's side-by-side (CT-RNN is its "ODE-RNN";
# it has no LTC row and its range test has only LSTM and NCP)
THESIS_TABLE_5_1 = {
    "lstm": (75, 90, 70, 25),
    "gruode": (25, 5, 35, 15),
    "ctrnn": (65, 80, 15, 15),
    "tcn": (15, 0, 0, 0),
    "cfc": (95, 85, 65, 5),
    "sparse_cfc": (50, 90, 95, 65),
    "ncp": (100, 90, 55, 55),
}
THESIS_TABLE_5_2 = {"lstm": (80, 80, 20, 0), "ncp": (100, 100, 60, 100)}


@dataclass
class BenchmarkProfile:
    """One benchmark size; every field is recorded under ``config.profile`` of metrics.json."""

    name: str
    collect_flights: int = 100  # long runs (the thesis: ~100)
    train: str = "paper"  # a profile of flymimic.drone.learn.training
    train_overrides: list[str] = field(default_factory=list)
    epochs: int | None = None  # None: the training profile's
    finetune_epochs: int | None = None
    seeds: int | None = None
    head_epochs: int | None = (
        None  # the shared head's own training (None: epochs / finetune_epochs)
    )
    head_finetune_epochs: int | None = None
    head_overrides: list[str] = field(
        default_factory=list
    )  # after train_overrides, for the shared head
    pretrain: bool = True  # Algorithm 2's first phase on all runs (False: the target phase alone)
    labels: str = "imu"  # the collection's labels (drone collect --labels); DAgger needs "command"
    dagger_rounds: int = (
        0  # 0: the thesis (behaviour cloning alone); else DAgger rounds after Algorithm 2 (ours)
    )
    dagger_flights: int = 30  # expert-labelled flights of the policy per round
    dagger_steps: int = 200  # fine-tuning optimiser steps per round
    dagger_lr: float | None = (
        None  # DAgger's fine-tuning learning rate (None: the policy's training one)
    )
    train_env: str = "training_woods"  # where the demonstrations are collected and DAgger flies (preset or .yaml)
    shared_head: str | None = None
    """None: every architecture trains its own CNN head end to end (the thesis). A zoo name: a
    policy with that core is trained end to end once (with and once without Algorithm 1), and
    every architecture trains its core on that policy's frozen head, which costs a third as much"""
    archs: tuple[str, ...] = ARCHS
    no_synthetic_archs: tuple[str, ...] = ARCHS
    envs: tuple[str, ...] = ENVIRONMENTS
    flights: int = 20  # Table 5.1: n = 20
    range_env: str = "training_woods"
    range_distances: tuple[float, ...] = (10.0, 20.0, 30.0, 45.0)
    range_flights: int = 5  # Table 5.2: n = 5
    stress_runs: int = 5  # recorded chair slices perturbed
    stress_repeats: int = 10  # draws per perturbation and severity (Figure 5-1: 10 runs)
    saliency_steps: int = 40  # frames of the expert sequence per environment
    openloop_flights: int = 6  # expert protocol flights the open-loop agreement is measured on
    openloop_seconds: float = 8.0  # their first seconds (the approach, where the policies fail)
    videos: int = 1  # flight videos per environment of the best architecture
    workers: int = 2  # flight worker processes
    train_workers: int = 1  # architectures trained (and DAgger-ed) at once, one torch thread each


PROFILES: dict[str, BenchmarkProfile] = {
    "paper": BenchmarkProfile("paper"),
    # every architecture end to end on the chair's slices + Algorithm 1 (no pretraining: the
    # pretrained policies copied the drone's own turning, docs/drone.md), then 4 rounds of DAgger;
    # measured (README): cloning alone flew 0-1 of 30 for every core, DAgger made six of eight fly
    "quick": BenchmarkProfile(
        "quick",
        collect_flights=20,
        labels="command",
        train="quick",
        train_overrides=["data.window=32", "data.batch_size=8", "train.lr=2e-3", "train.steps=240"],
        finetune_epochs=4,
        seeds=1,
        pretrain=False,
        dagger_rounds=4,
        dagger_flights=30,
        dagger_steps=200,
        no_synthetic_archs=("cfc",),
        flights=20,
        range_flights=5,
        stress_runs=3,
        stress_repeats=10,
        train_workers=2,
    ),
    # the test suite's end-to-end run: one architecture, a flight or two everywhere
    "tiny": BenchmarkProfile(
        "tiny",
        collect_flights=1,
        labels="command",
        train="tiny",
        train_overrides=["data.window=16"],
        archs=("cfc",),
        no_synthetic_archs=("cfc",),
        shared_head="gru",
        dagger_rounds=1,
        dagger_flights=1,
        dagger_steps=2,
        envs=("training_woods", "urban_patio"),
        flights=1,
        range_distances=(10.0, 20.0),
        range_flights=1,
        stress_runs=1,
        stress_repeats=2,
        saliency_steps=3,
        openloop_flights=3,
        openloop_seconds=1.0,
        videos=0,
        workers=1,
    ),
}


# ---------------------------------------------------------------- stages


def collect_data(
    out: Path, flights: int, seed: int, labels: str = "imu", env: str = "training_woods"
) -> Path:
    """Expert long runs + slices in ``env`` (a preset or scene file) under ``out/<scene name>``,
    labelled ``labels`` (kept if complete with those labels from that scene)."""
    from flymimic.drone.learn.collect import collect_run
    from flymimic.drone.world.drone_world import DroneWorld

    done = out / "collected.json"
    if done.is_file():
        have = json.loads(done.read_text())
        have_env = have.get("env", "training_woods")
        if have.get("labels", "imu") != labels or have["flights"] != flights or have_env != env:
            raise ValueError(
                f"{out}: holds {have['flights']} {have.get('labels', 'imu')}-labelled runs from {have_env}, this "
                f"profile collects {flights} {labels}-labelled ones from {env}; choose another --out"
            )
        return out
    world = DroneWorld(env)
    try:
        for i in range(flights):
            collect_run(
                world, seed + i, out / world.spec.name / f"run_{seed + i:04d}", labels=labels
            )
    finally:
        world.close()
    done.write_text(json.dumps({"flights": flights, "seed": seed, "labels": labels, "env": env}))
    return out


def _synthetic(data: Path, out: Path, seed: int, target: str | None, per_run: int) -> Path | None:
    from flymimic.drone.learn.synthetic import synthesize

    if not (out / "summary.json").is_file():
        synthesize(data, out, per_run=per_run, seed=seed, target=target)
    return out if json.loads((out / "summary.json").read_text())["sequences"] > 0 else None


def train_policies(
    p: BenchmarkProfile,
    data: Path,
    out: Path,
    archs: tuple[str, ...],
    closed_loop: bool,
    seed: int,
    synthetic: Path | None,
    synthetic_target: Path | None,
    head_from: Path | None = None,
    epochs: int | None = None,
    finetune_epochs: int | None = None,
    overrides: list[str] | None = None,
    dagger_out: Path | None = None,
    started: float | None = None,
) -> dict[str, dict[str, Any]]:
    """Algorithm 2 for each arch into ``out/<arch>`` and, with ``dagger_out``, DAgger from it into
    ``dagger_out/<arch>`` (a finished folder is reused); ``p.train_workers`` archs at once.
    ``started``: the benchmark's ``time.time()`` at its start, for the workers' log lines (None: quiet)."""
    parallel = p.train_workers > 1
    jobs = [
        dict(
            p=p,
            data=data,
            run=out / arch,
            arch=arch,
            closed_loop=closed_loop,
            seed=seed,
            synthetic=synthetic,
            synthetic_target=synthetic_target,
            head_from=head_from,
            epochs=epochs or p.epochs,
            finetune_epochs=finetune_epochs or p.finetune_epochs,
            overrides=p.train_overrides
            + list(overrides or [])
            + (["train.threads=1"] if parallel else []),
            dagger_out=dagger_out / arch if dagger_out is not None else None,
            started=started,
            threads=1 if parallel else None,
        )
        for arch in archs
    ]
    map_in_processes(
        _train_arch_job,
        [j for j in jobs if not _trained(j["run"], j["dagger_out"])],
        p.train_workers,
    )
    figures = {}
    for arch in archs:
        s = json.loads((out / arch / "summary.json").read_text())
        figures[arch] = {
            "seconds": s["seconds"],
            "pretrain_train_loss": (s["pretrain"] or {}).get("train_loss"),
            "finetune_train_loss": s["finetune"]["best"].get("train_loss"),
            "selected_seed": s["finetune"]["selected_seed"],
            "closed_loop": closed_loop,
            "head_from": s.get("head_from"),
        }
        if dagger_out is not None:
            d = json.loads((dagger_out / arch / "summary.json").read_text())
            figures[arch]["dagger"] = {
                "successes": [r["outcomes"].get("success", 0) for r in d["rounds"]],
                "flights": d["flights_per_round"],
                "within_2m": [r["within_2m"] for r in d["rounds"]],
                "selected_round": d["selected_round"],
                "steps_per_round": d["steps_per_round"],
                "seconds": d["seconds"],
            }
    return figures


def _train_arch_job(job: dict[str, Any]) -> None:
    _train_arch(**job)


def _trained(run: Path, dagger_out: Path | None) -> bool:
    return (run / "summary.json").is_file() and (
        dagger_out is None or (dagger_out / "summary.json").is_file()
    )


def _train_arch(
    p: BenchmarkProfile,
    data: Path,
    run: Path,
    arch: str,
    closed_loop: bool,
    seed: int,
    synthetic: Path | None,
    synthetic_target: Path | None,
    head_from: Path | None,
    epochs: int | None,
    finetune_epochs: int | None,
    overrides: list[str],
    dagger_out: Path | None,
    started: float | None,
    threads: int | None,
) -> None:
    """One architecture's Algorithm 2, then its DAgger rounds; in a worker process or not (a
    folder stopped part-way is started again)."""
    import shutil

    def log(msg: str) -> None:
        if started is not None:
            print(f"[{time.time() - started:7.0f} s] {msg}", flush=True)

    previous = torch.get_num_threads()  # run in-process, the caller gets its thread count back
    if threads is not None:
        torch.set_num_threads(threads)  # the DAgger flights' act() too, beside the other worker
    try:
        if not (run / "summary.json").is_file():
            head = f", frozen head of {head_from}" if head_from is not None else ""
            log(f"training {arch} ({'with' if closed_loop else 'without'} Algorithm 1{head})")
            shutil.rmtree(run, ignore_errors=True)
            train_drone_policy(
                arch,
                data,
                run,
                p.train,
                synthetic=synthetic,
                synthetic_target=synthetic_target,
                seed=seed,
                overrides=overrides,
                epochs=epochs,
                finetune_epochs=finetune_epochs,
                seeds=p.seeds,
                progress=False,
                closed_loop=closed_loop,
                head_from=head_from,
                pretrain=p.pretrain,
            )
        if dagger_out is not None and not (dagger_out / "summary.json").is_file():
            from flymimic.drone.learn.dagger import dagger

            log(
                f"DAgger for {arch}: {p.dagger_rounds} rounds of {p.dagger_flights} flights and {p.dagger_steps} steps"
            )
            shutil.rmtree(dagger_out, ignore_errors=True)
            d = dagger(
                run,
                data,
                dagger_out,
                rounds=p.dagger_rounds,
                flights=p.dagger_flights,
                steps=p.dagger_steps,
                env=p.train_env,
                progress=False,
                overrides=[f"train.lr={p.dagger_lr}"] if p.dagger_lr is not None else None,
            )
            log(
                f"DAgger for {arch}: successes per round {[r['outcomes'].get('success', 0) for r in d['rounds']]}, "
                f"kept round {d['selected_round']}"
            )
    finally:
        torch.set_num_threads(previous)


def fly_cell(
    factory: Any, env: str, flights: list[Any], out: Path, workers: int, video: bool = False
) -> dict[str, Any]:
    """One table cell: fly, write OUT/summary.json, return rate, n, 95 % interval, outcomes.

    A cell on disk is reused only if it holds exactly these flights, so a run resumed with
    another ``flights`` or ``seed`` flies its cells again instead of reporting the old ones."""
    from flymimic.drone.eval.protocol import (
        ProtocolConfig,
        flight_starts,
        run_flights,
        summarise,
        write_results,
    )

    file = out / "summary.json"
    s = json.loads(file.read_text()) if file.is_file() else None
    if s is None or flight_starts(s["per_flight"]) != flight_starts([asdict(f) for f in flights]):
        shutil.rmtree(
            out / "flights", ignore_errors=True
        )  # a re-flown cell keeps no files of its old starts
        results = run_flights(
            env, factory, flights, workers=workers, video_dir=out / "videos" if video else None
        )
        write_results(out, results, summarise(results, env, out.parent.name))
        s = json.loads(file.read_text())
    k = s["outcomes"]["success"]
    radius = ProtocolConfig().success_radius
    reached = sum(f["closest_distance"] <= radius for f in s["per_flight"])
    cell = {
        "success_rate": s["success_rate"],
        "flights": s["flights"],
        "ci95": list(wilson_interval(k, s["flights"])),
        "outcomes": s["outcomes"],
        "mean_time_s": s["mean_time_s"],
        "reached_radius": reached,
    }  # flights that came within the success radius, held or not
    if all(
        "lookalikes_in_view" in f for f in s["per_flight"]
    ):  # flown by a version that counts them
        twins = [f for f in s["per_flight"] if f["lookalikes_in_view"]]
        cell["lookalike_starts"] = {
            "flights": len(twins),
            "successes": sum(f["outcome"] == "success" for f in twins),
        }
    return cell


def _factory(policy: Path | None) -> Any:
    """A picklable policy maker for the flight workers; None: the expert."""
    if policy is None:
        from flymimic.drone.policies.expert import ExpertFactory

        return ExpertFactory()
    from flymimic.drone.policies.learned import PolicyFactory

    return PolicyFactory(policy)


def fly_table(
    p: BenchmarkProfile,
    rows: dict[str, Path | None],
    cells: dict[str, tuple[str, list[Any], str]],
    out: Path,
    log: Any,
) -> dict[str, Any]:
    """Each row (name -> policy folder; None: the expert) flown in every cell (column -> (env,
    flights, folder name)), written under ``out/<row>/<folder>``."""
    table: dict[str, Any] = {}
    for name, policy in rows.items():
        table[name] = {}
        for column, (env, flights, folder) in cells.items():
            log(f"flying {name}: {env}, {column}")
            table[name][column] = fly_cell(
                _factory(policy), env, flights, out / name / folder, p.workers
            )
    return table


def closed_loop_table(
    p: BenchmarkProfile, rows: dict[str, Path | None], out: Path, seed: int, log: Any
) -> dict[str, Any]:
    """Table 5.1: every row in every environment from ~10 m."""
    from flymimic.drone.eval.protocol import balanced_flights

    return fly_table(
        p, rows, {env: (env, balanced_flights(p.flights, seed), env) for env in p.envs}, out, log
    )


def range_table(
    p: BenchmarkProfile, rows: dict[str, Path | None], out: Path, seed: int, log: Any
) -> dict[str, Any]:
    """Table 5.2: every row from each start distance in ``range_env``."""
    from flymimic.drone.eval.protocol import balanced_flights

    cells = {
        f"{d:g}": (p.range_env, balanced_flights(p.range_flights, seed, d), f"{d:g}m")
        for d in p.range_distances
    }
    return fly_table(p, rows, cells, out, log)


def _videos(p: BenchmarkProfile, arch: str, policies: Path, out: Path, seed: int) -> list[str]:
    """A few flight videos of one architecture, one environment after another."""
    from flymimic.drone.eval.protocol import balanced_flights

    paths: list[str] = []
    for env in p.envs:
        cell = out / arch / env
        if not list(cell.glob("videos/*")):
            fly_cell(
                _factory(policies / arch),
                env,
                balanced_flights(p.videos, seed),
                cell,
                1,
                video=True,
            )
        paths += sorted(str(v) for v in cell.glob("videos/*"))
    return paths


def _chair_slices(data: Path, n: int) -> list[Path]:
    from flymimic.drone.learn.task import recorded_runs

    return [run for run, _ in recorded_runs(data, FINETUNE_TARGET)][:n]


# ---------------------------------------------------------------- the whole benchmark


def benchmark(
    profile: str | BenchmarkProfile,
    out: str | Path,
    data: str | Path | None = None,
    seed: int = 0,
    archs: list[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run every stage into ``out`` (see the module docstring); returns metrics.json's dict."""
    p = PROFILES[profile] if isinstance(profile, str) else profile
    if archs:
        unknown = sorted(set(archs) - set(ARCHS))
        if unknown:
            raise ValueError(f"unknown architectures {unknown}; choose from {', '.join(ARCHS)}")
        p = replace(
            p,
            archs=tuple(archs),
            no_synthetic_archs=tuple(a for a in archs if a in p.no_synthetic_archs),
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    wall = time.time() if progress else None  # the training workers' clock
    stages: dict[str, float] = {}

    def log(msg: str) -> None:
        if progress:
            print(f"[{time.perf_counter() - started:7.0f} s] {msg}", flush=True)

    # a resumed benchmark's seconds are those of every invocation: each one's are kept in
    # timings.json as its stages end, so a stopped run's finished stages still count
    timings_file = out / "timings.json"
    runs = json.loads(timings_file.read_text()) if timings_file.is_file() else []
    runs.append(stages)

    def stage(name: str, t0: float) -> None:
        stages[name] = round(stages.get(name, 0.0) + time.perf_counter() - t0, 1)
        timings_file.write_text(json.dumps(runs, indent=1))

    t0 = time.perf_counter()
    if data is None:
        if not (out / "data" / "collected.json").is_file():
            log(f"collecting {p.collect_flights} {p.labels}-labelled expert runs in {p.train_env}")
        data = collect_data(out / "data", p.collect_flights, seed, p.labels, p.train_env)
    data = Path(data)
    per_run = TRAIN_PROFILES[p.train].synthetic_per_run
    syn = (
        _synthetic(data, out / "synthetic", seed, None, per_run) if p.pretrain else None
    )  # the first phase's
    syn_t = _synthetic(
        data, out / f"synthetic_{FINETUNE_TARGET}", seed + 1, FINETUNE_TARGET, per_run
    )
    stage("data", t0)

    t0 = time.perf_counter()
    heads: dict[str, Any] = {}

    def shared_head(
        kind: str, closed_loop: bool, synthetic: Path | None, synthetic_target: Path | None
    ) -> Path | None:
        """Train (or find) the end-to-end policy whose frozen head the cores of ``kind`` share."""
        if not p.shared_head:
            return None
        heads[kind] = train_policies(
            p,
            data,
            out / "heads" / kind,
            (p.shared_head,),
            closed_loop,
            seed,
            synthetic,
            synthetic_target,
            epochs=p.head_epochs,
            finetune_epochs=p.head_finetune_epochs,
            overrides=p.head_overrides,
            started=wall,
        )
        return out / "heads" / kind / p.shared_head

    head = shared_head("closed_loop", True, syn, syn_t)
    # with DAgger the tables fly DAgger's selected policy; without, Algorithm 2's
    flown = out / "dagger" if p.dagger_rounds else out / "policies"
    training = train_policies(
        p,
        data,
        out / "policies",
        p.archs,
        True,
        seed,
        syn,
        syn_t,
        head_from=head,
        dagger_out=flown if p.dagger_rounds else None,
        started=wall,
    )
    stage("train", t0)
    t0 = time.perf_counter()
    rows: dict[str, Path | None] = {"expert": None, **{a: flown / a for a in p.archs}}
    if head is not None:
        rows[f"{p.shared_head}_head"] = head  # the end-to-end policy whose head the others share
    closed = closed_loop_table(p, rows, out / "flights" / "closed_loop", seed, log)
    ranges = range_table(p, rows, out / "flights" / "range", seed, log)
    stage("fly", t0)

    t0 = time.perf_counter()
    head_no_syn = shared_head("no_synthetic", False, None, None)
    flown_no_syn = out / "dagger_no_synthetic" if p.dagger_rounds else out / "policies_no_synthetic"
    ablation = train_policies(
        p,
        data,
        out / "policies_no_synthetic",
        p.no_synthetic_archs,
        False,
        seed,
        None,
        None,
        head_from=head_no_syn,
        dagger_out=flown_no_syn if p.dagger_rounds else None,
        started=wall,
    )
    stage("train", t0)
    t0 = time.perf_counter()
    rows = {a: flown_no_syn / a for a in p.no_synthetic_archs}
    if head_no_syn is not None:
        rows[f"{p.shared_head}_head"] = head_no_syn
    no_syn = closed_loop_table(p, rows, out / "flights" / "no_synthetic", seed, log)
    stage("fly", t0)

    from flymimic.drone.policies.learned import load_policy

    t0 = time.perf_counter()
    log("stress test (Figure 5-1)")
    (out / "figures").mkdir(parents=True, exist_ok=True)
    policies = {a: load_policy(flown / a) for a in p.archs}  # one load for the three stages
    stress = _stress(p, data, policies, out / "figures", seed)
    stage("stress", t0)
    t0 = time.perf_counter()
    log("saliency (VisualBackProp)")
    saliency = _saliency(p, policies, out / "figures", seed)
    stage("saliency", t0)
    t0 = time.perf_counter()
    log("open-loop agreement on expert flights")
    if head is not None:
        policies[f"{p.shared_head}_head"] = load_policy(head)
    openloop = _openloop(p, policies, out / "figures")
    stage("openloop", t0)

    best = max(
        p.archs,
        key=lambda a: (
            closed[a][p.envs[0]]["success_rate"],
            sum(c["success_rate"] for c in closed[a].values()),
        ),
    )
    t0 = time.perf_counter()
    videos = _videos(p, best, flown, out / "flights" / "videos", seed + 1000) if p.videos else []
    stage("videos", t0)

    result = {
        "closed_loop": closed,
        "range": ranges,
        "no_synthetic": no_syn,
        "stress": stress,
        "saliency_in_target": {a: v for a, v in saliency.items() if a != "figure"},
        "openloop": openloop,
        "training": {"closed_loop": training, "no_synthetic": ablation, "shared_heads": heads},
        "dagger": {
            kind: {a: t["dagger"] for a, t in table.items() if "dagger" in t}
            for kind, table in (("closed_loop", training), ("no_synthetic", ablation))
        },
        "best": best,
        "videos": [str(Path(v).relative_to(out)) for v in videos],
        "figures": {"stress": "figures/stress.png", "saliency": saliency.get("figure")},
        "config": {
            "profile": asdict(p),
            "seed": seed,
            "data": str(data),
            "target": FINETUNE_TARGET,
            "train_profile": asdict(TRAIN_PROFILES[p.train]),
            "machine": {
                "platform": platform.platform(),
                "cpus": torch.get_num_threads(),
                "torch": torch.__version__,
            },
            "seconds": _total_seconds(runs),
            "invocations": len(runs),
        },
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    (out / "report.md").write_text(render_report(result))
    log(f"wrote {out / 'report.md'} and {out / 'metrics.json'}")
    return result


def _total_seconds(runs: list[dict[str, float]]) -> dict[str, float]:
    """Seconds per stage summed over the invocations of a (resumed) benchmark, and their total."""
    total: dict[str, float] = {}
    for r in runs:
        for k, v in r.items():
            if isinstance(v, int | float):  # an invocation may carry a note
                total[k] = round(total.get(k, 0.0) + v, 1)
    return {**total, "total": round(sum(total.values()), 1)}


def _stress(
    p: BenchmarkProfile, data: Path, policies: dict[str, Any], figures: Path, seed: int
) -> dict[str, Any]:
    from flymimic.drone.eval.stress import stress_figure, stress_test

    file = figures / "stress.json"
    if file.is_file():
        return json.loads(file.read_text())
    result = stress_test(
        policies,
        _chair_slices(data, p.stress_runs),
        repeats=p.stress_repeats,
        seed=seed,
        progress=False,
    )
    stress_figure(result, figures / "stress.png")
    file.write_text(json.dumps(result, indent=1))
    return result


def _openloop(p: BenchmarkProfile, policies: dict[str, Any], figures: Path) -> dict[str, Any]:
    from flymimic.drone.eval.openloop import expert_sequences, openloop_report

    file = figures / "openloop.json"
    if file.is_file():
        return json.loads(file.read_text())
    sequences = expert_sequences(p.range_env, p.openloop_flights, p.openloop_seconds)
    result = {a: openloop_report(pol, sequences) for a, pol in policies.items()}
    file.write_text(json.dumps(result, indent=1))
    return result


def _saliency(
    p: BenchmarkProfile, policies: dict[str, Any], figures: Path, seed: int
) -> dict[str, Any]:
    from flymimic.drone.eval.attention import saliency_report

    file = figures / "saliency.json"  # written by saliency_report
    if file.is_file():
        result = json.loads(file.read_text())
    else:
        result = saliency_report(policies, list(p.envs), figures, steps=p.saliency_steps, seed=seed)
    result["figure"] = (
        f"{figures.name}/{Path(result['figure']).name}"  # relative to the benchmark folder, wherever it was run from
    )
    return result


# ---------------------------------------------------------------- report


def _cell(c: dict[str, Any]) -> str:
    lo, hi = c["ci95"]
    return f"{100 * c['success_rate']:.0f}% [{100 * lo:.0f}–{100 * hi:.0f}]"


def _rate_table(
    table: dict[str, Any],
    columns: list[str],
    header: list[str],
    thesis: dict[str, tuple[int, ...]] | None = None,
) -> list[str]:
    lines = ["| policy | " + " | ".join(header) + " |", "|---|" + "---:|" * len(header)]
    for arch, row in table.items():
        lines.append(f"| {arch} | " + " | ".join(_cell(row[c]) for c in columns) + " |")
    if thesis:
        lines += [
            "",
            "The thesis (real drone, same protocol): ",
            "",
            "| policy | " + " | ".join(header) + " |",
            "|---|" + "---:|" * len(header),
        ]
        lines += [
            f"| {a} | " + " | ".join(f"{v}%" for v in vals) + " |"
            for a, vals in thesis.items()
            if a in table
        ]
    return lines


def render_report(r: dict[str, Any]) -> str:
    p = r["config"]["profile"]
    train_env = p.get(
        "train_env", "training_woods"
    )  # absent from runs before the field (they used it)
    tp = r["config"]["train_profile"]
    envs = list(p["envs"])
    dists = [f"{d:g}" for d in p["range_distances"]]
    sec = r["config"]["seconds"]
    lines = [
        f"# Drone benchmark ({p['name']} profile)",
        "",
        f"Trained on {p['collect_flights']} expert long runs in {train_env} (+ their per-target slices; labels: "
        f"{p.get('labels', 'imu')}) with the `{p['train']}` training profile ({tp['height']}x{tp['width']} frames; overrides "
        f"{p['train_overrides'] or 'none'}; "
        + (
            f"epochs {p['epochs'] or tp['epochs']} + {p['finetune_epochs'] or tp['finetune_epochs']}, seeds {p['seeds'] or tp['seeds']}), "
            f"fine-tuned on the {r['config']['target']}. "
            if p.get("pretrain", True)
            else f"no first phase: {p['finetune_epochs'] or tp['finetune_epochs']} epochs on the {r['config']['target']}'s slices and "
            f"Algorithm 1's sequences of it, seeds {p['seeds'] or tp['seeds']}). "
        )
        + (
            f"Then **DAgger** (ours, beyond the thesis): {p['dagger_rounds']} rounds, each {p['dagger_flights']} flights in "
            f"{train_env} labelled by the expert and {p['dagger_steps']} fine-tuning steps"
            + (f" at lr {p['dagger_lr']:g}" if p.get("dagger_lr") is not None else "")
            + "; the tables fly the policy "
            "whose own flights went best (round 0 is the cloned policy: behaviour cloning's score). "
            if p.get("dagger_rounds")
            else ""
        )
        + (
            f"Every architecture trains its core on the frozen CNN head of one `{p['shared_head']}` policy trained end to end "
            f"({p['head_epochs']} + {p['head_finetune_epochs']} epochs, overrides {p['head_overrides']}; row `{p['shared_head']}_head`; "
            "one head with and one without Algorithm 1), so the architectures differ only in their cores here, and their "
            "saliency maps are the shared head's. "
            if p["shared_head"]
            else "Every architecture trains its own CNN head end to end. "
        )
        + f"Success rates with 95 % Wilson intervals; n = {p['flights']} flights per cell "
        f"({p['range_flights']} per distance in the range test) is small: intervals of two rows that overlap do "
        "not separate them. Seconds per stage: "
        + ", ".join(f"{k} {v:.0f}" for k, v in sec.items())
        + ".",
        "",
        "## Table 5.1: closed-loop success from ~10 m",
        "",
        *_rate_table(
            r["closed_loop"],
            envs,
            envs,
            {a: v for a, v in THESIS_TABLE_5_1.items()} if envs == list(ENVIRONMENTS) else None,
        ),
        "",
        f"## Table 5.2: range test in {p['range_env']}",
        "",
        *_rate_table(
            r["range"],
            dists,
            [f"{d} m" for d in dists],
            THESIS_TABLE_5_2 if dists == ["10", "20", "30", "45"] else None,
        ),
        "",
        "## Without closed-loop augmentation (Algorithm 1 left out of training)",
        "",
        *_rate_table(r["no_synthetic"], envs, envs),
        "",
        "## Outcomes (Table 5.1 flights)",
        "",
        "Outcomes of each flight, and how many came within the 2 m success radius at all (held or not).",
        "",
        "| policy | env | success | lost target | timeout | crash | within 2 m |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for arch, row in r["closed_loop"].items():
        for env, c in row.items():
            o = c["outcomes"]
            lines.append(
                f"| {arch} | {env} | {o['success']} | {o['lost_target']} | {o['timeout']} | {o['crash']} | {c['reached_radius']} |"
            )
    lines += _lookalike_table(r["closed_loop"])
    lines += [
        "",
        "## Training",
        "",
        "| policy | closed-loop aug. | seconds | pretrain loss | fine-tune loss |",
        "|---|---|---:|---:|---:|",
    ]
    trained = [
        (f"{a}_head", t)
        for kind in ("closed_loop", "no_synthetic")
        for a, t in r["training"]["shared_heads"].get(kind, {}).items()
    ]
    trained += [
        (a, t) for kind in ("closed_loop", "no_synthetic") for a, t in r["training"][kind].items()
    ]
    for arch, t in trained:
        first = "–" if t["pretrain_train_loss"] is None else f"{t['pretrain_train_loss']:.4f}"
        lines.append(
            f"| {arch} | {'yes' if t['closed_loop'] else 'no'} | {t['seconds']:.0f} | {first} | {t['finetune_train_loss']:.4f} |"
        )
    for kind, title in (("closed_loop", ""), ("no_synthetic", ", without Algorithm 1")):
        rows = r.get("dagger", {}).get(kind)
        if not rows:
            continue
        lines += [
            "",
            f"## DAgger rounds{title} (ours): successes on each round's own flights in {train_env}",
            "",
            "Round 0 is the policy Algorithm 2 trained (behaviour cloning alone); round i the one after i "
            "rounds of fine-tuning on the flights so far. Flights per round: seeds 20000 + 1000 i + k, never the "
            "tables' 0-19. The kept policy is the one whose flights went best (latest on a tie).",
            "",
            "| policy | "
            + " | ".join(f"round {i}" for i in range(p["dagger_rounds"] + 1))
            + " | kept | seconds |",
            "|---|" + "---:|" * (p["dagger_rounds"] + 3),
        ]
        for arch, d in rows.items():
            lines.append(
                f"| {arch} | "
                + " | ".join(f"{k}/{d['flights']}" for k in d["successes"])
                + f" | round {d['selected_round']} | {d['seconds']:.0f} |"
            )
    lines += [
        "",
        "## Stress test (Figure 5-1)",
        "",
        _stress_table(r["stress"]),
        "",
        f"![stress test]({r['figures']['stress']})",
        "",
    ]
    lines += [
        "## Saliency inside the target's box (VisualBackProp)",
        "",
        "Fraction of saliency mass inside the target's true screen box, with the box's share of the image "
        "(what a uniform map would score) in brackets.",
        "",
        "| policy | " + " | ".join(envs) + " |",
        "|---|" + "---:|" * len(envs),
    ]
    for arch, row in r["saliency_in_target"].items():
        lines.append(
            f"| {arch} | "
            + " | ".join(f"{row[e]['in_box']:.3f} [{row[e]['box_area']:.3f}]" for e in envs)
            + " |"
        )
    if r["figures"].get("saliency"):
        lines += ["", f"![saliency]({r['figures']['saliency']})"]
    if r.get("openloop"):
        lines += [
            "",
            f"## Open-loop agreement on the expert's flights ({p['range_env']})",
            "",
            f"Each policy run over the frames of {p['openloop_flights']} expert protocol flights (first "
            f"{p['openloop_seconds']:g} s from ~10 m), against the labels a recording would hold: correlation / R² "
            "per channel, and the delay (steps of 0.1 s) at which the policy's yaw rate best matches the label's — "
            "a policy that copies the drone's own recent turning, visible as image motion, instead of reacting to "
            "the target has a lag of several steps, and keeps turning past the target in closed loop.",
            "",
            "| policy | vx | vy | vz | yaw rate | yaw lag (steps) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for arch, o in r["openloop"].items():
            cells = " | ".join(
                f"{o[c]['corr']:.2f} / {o[c]['r2']:.2f}" for c in ("vx", "vy", "vz", "omega_z")
            )
            lines.append(
                f"| {arch} | {cells} | {o['yaw_lag_steps']} (corr {o['yaw_lag_corr']:.2f}) |"
            )
    if r["videos"]:
        lines += ["", f"## Flight videos ({r['best']})", ""] + [
            f"- [{Path(v).name}]({v})" for v in r["videos"]
        ]
    return "\n".join(lines) + "\n"


def _lookalike_table(table: dict[str, Any]) -> list[str]:
    """Successes split by whether a look-alike of the target was in the first frame, for the
    environments where any flight began so (lookalike.py); empty when none did."""
    envs = [
        e
        for e in next(iter(table.values()), {})
        if any(row[e].get("lookalike_starts", {}).get("flights") for row in table.values())
    ]
    if not envs:
        return []
    lines = [
        "",
        "## Flights that began with a look-alike of the target in view",
        "",
        "A distractor of the target's type and colour (any size: from one camera size trades against distance) "
        "in the first frame. Successes with such a twin in view / without, per environment.",
        "",
        "| policy | " + " | ".join(f"{e}: with | {e}: without" for e in envs) + " |",
        "|---|" + "---:|---:|" * len(envs),
    ]
    for arch, row in table.items():
        cells = []
        for e in envs:
            c, t = row[e], row[e].get("lookalike_starts")
            if t is None:
                cells += ["–", "–"]
                continue
            cells += [
                f"{t['successes']}/{t['flights']}",
                f"{c['outcomes']['success'] - t['successes']}/{c['flights'] - t['flights']}",
            ]
        lines.append(f"| {arch} | " + " | ".join(cells) + " |")
    return lines


def _stress_table(stress: dict[str, Any]) -> str:
    """Final-position divergence (m) at each perturbation's largest severity, per architecture."""
    # keys are severity_key strings ("0.5", "3.25"): compare them as numbers
    archs = [a for a in stress if a != "config"]
    if not archs:
        return "(no architectures)"
    kinds = list(stress[archs[0]])
    top = {k: max(stress[archs[0]][k], key=float) for k in kinds}
    lines = [
        "| policy | " + " | ".join(f"{k} @ {top[k]}" for k in kinds) + " |",
        "|---|" + "---:|" * len(kinds),
    ]
    for a in archs:
        lines.append(
            f"| {a} | "
            + " | ".join(
                f"{stress[a][k][top[k]]['mean']:.3g} ± {stress[a][k][top[k]]['std']:.2g}"
                for k in kinds
            )
            + " |"
        )
    return "\n".join(lines)
