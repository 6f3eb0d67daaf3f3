"""The benchmark's stage runners: each makes one stage's output, or finds it on disk.

A :class:`Bench` carries what every stage needs (the profile, the output folder, the seed, the
log, the stage clock and the executor); :mod:`.pipeline` composes the stages. Training runs as
one :class:`ArchJob` per architecture, Algorithm 2 (:func:`train_arch`) and then DAgger when
the profile has rounds (:func:`dagger_arch`), ``train_workers`` at once, each a job of
:func:`~flymimic.common.executors.map_with_files` (local processes or Ray tasks); flying runs
as flight cells (:mod:`flymimic.drone.eval.cells`), one cell after another, the flights of a
cell ``workers`` at once.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import torch

from flymimic.common.executors import Executor, Kind, map_with_files
from flymimic.common.files import atomic_write_json
from flymimic.common.progress import countdown_text, stage_line
from flymimic.common.stats import wilson_interval
from flymimic.drone.benchmark.profiles import BenchmarkProfile
from flymimic.drone.eval.cells import SCRIPTED, THRESHOLD, cell_key, fly_cell, policy_factory
from flymimic.drone.eval.protocol import (
    FlightResult,
    FlightSpec,
    ProtocolConfig,
    Shipped,
    balanced_flights,
    run_flights,
)
from flymimic.drone.eval.shipping import policy_files
from flymimic.drone.learn.collect import MAX_TIME_PER_TARGET
from flymimic.drone.learn.training import (
    FINETUNE_TARGET,
    TrainingSpec,
    resolve_profile,
    synthesize_cached,
    train_drone_policy,
)
from flymimic.drone.learn.training import PROFILES as TRAIN_PROFILES
from flymimic.drone.world.drone_world import WorldConfig

# A table row's policy: a trained policy's folder, a scripted policy's name, or None (the expert)
RowPolicy = Path | str | None
# the rows every table flies beside the trained policies: the expert (the demonstrator, with the
# truth) and the colour-threshold baseline (pixels only, no learning; a learned policy that does
# not beat it has learned nothing the task needs)
BASELINE_ROWS: dict[str, RowPolicy] = {"expert": None, THRESHOLD: THRESHOLD}


@dataclass
class Bench:
    """One invocation of a benchmark: its settings, log and per-stage seconds.

    A resumed benchmark's seconds are those of every invocation: each one's are kept in
    OUT/timings.json as its stages end, so a stopped run's finished stages still count."""

    p: BenchmarkProfile
    out: Path
    seed: int
    progress: bool = True
    factory: Callable[[RowPolicy], Any] = policy_factory  # a row's policy -> its flights' maker
    time_per_target: float = MAX_TIME_PER_TARGET  # the collection's (learn.collect)
    executor: Kind = "local"  # where trainings, DAgger runs and flights run
    ray_address: str | None = None  # with executor ray: the cluster (None: a Ray started here)
    stages: dict[str, float] = field(default_factory=dict)  # this invocation's
    runs: list[dict[str, float]] = field(init=False)  # every invocation's, this one's last
    wall: float | None = field(init=False)  # the training workers' clock (None: quiet)

    def __post_init__(self) -> None:
        self.wall = time.time() if self.progress else None
        file = self.out / "timings.json"
        self.runs = json.loads(file.read_text()) if file.is_file() else []
        self.runs.append(self.stages)

    def log(self, msg: str) -> None:
        stage_line(self.wall)(msg)

    def jobs(self, workers: int | None) -> Executor:
        """Where ``workers`` jobs at once run (None: one per CPU there is)."""
        return Executor(self.executor, workers, self.ray_address)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the block as stage ``name`` (added to its earlier blocks of this invocation)."""
        t0 = time.perf_counter()
        yield
        self.stages[name] = round(self.stages.get(name, 0.0) + time.perf_counter() - t0, 1)
        atomic_write_json(self.out / "timings.json", self.runs, indent=1)


def total_seconds(runs: list[dict[str, float]]) -> dict[str, float]:
    """Seconds per stage summed over the invocations of a (resumed) benchmark, and their total."""
    total: dict[str, float] = {}
    for r in runs:
        for k, v in r.items():
            if isinstance(v, int | float):  # an invocation may carry a note
                total[k] = round(total.get(k, 0.0) + v, 1)
    return {**total, "total": round(sum(total.values()), 1)}


# ---------------------------------------------------------------- data


def collect_data(
    out: Path,
    flights: int,
    seed: int,
    labels: str = "imu",
    env: str = "training_woods",
    time_per_target: float = MAX_TIME_PER_TARGET,
) -> Path:
    """Expert long runs + slices in ``env`` (a preset or scene file) under ``out/<scene name>``,
    labelled ``labels`` (kept if complete with those labels from that scene)."""
    from flymimic.drone.learn.collect import collect_runs
    from flymimic.drone.world.drone_world import DroneWorld

    done = out / "collected.json"
    if done.is_file():
        have = json.loads(done.read_text())
        have_env, have_labels = have.get("env", "training_woods"), have.get("labels", "imu")
        if have_labels != labels or have["flights"] != flights or have_env != env:
            raise ValueError(
                f"{out}: holds {have['flights']} {have_labels}-labelled runs from {have_env}, "
                f"this profile collects {flights} {labels}-labelled ones from {env}; "
                "choose another --out"
            )
        return out
    world = DroneWorld(env)
    try:
        collect_runs(world, out / world.spec.name, flights, seed, labels, time_per_target)
    finally:
        world.close()
    atomic_write_json(
        done, {"flights": flights, "seed": seed, "labels": labels, "env": env}, indent=None
    )
    return out


def synthetic_sets(b: Bench, data: Path) -> tuple[Path | None, Path | None]:
    """Algorithm 1 once for every architecture: all targets (for the first phase, when there is
    one) and the fine-tuning target."""
    per_run = TRAIN_PROFILES[b.p.train].synthetic_per_run
    syn = None
    if b.p.pretrain:
        syn = synthesize_cached(data, b.out / "synthetic", per_run, b.seed, None)
    folder = b.out / f"synthetic_{FINETUNE_TARGET}"
    syn_t = synthesize_cached(data, folder, per_run, b.seed + 1, FINETUNE_TARGET)
    return syn, syn_t


def chair_slices(data: Path, n: int) -> list[Path]:
    from flymimic.drone.learn.task import recorded_runs

    return [run for run, _ in recorded_runs(data, FINETUNE_TARGET)][:n]


# ---------------------------------------------------------------- training


def training_spec(
    p: BenchmarkProfile,
    data: Path,
    seed: int,
    closed_loop: bool,
    synthetic: Path | None,
    synthetic_target: Path | None,
    head_from: Path | None = None,
    shared_head: bool = False,
) -> TrainingSpec:
    """Algorithm 2 as ``p`` sizes it, for every architecture of one arm (``model`` is set per
    architecture); ``shared_head``: the sizes of the policy whose head the others share."""
    epochs, finetune_epochs, overrides = p.epochs, p.finetune_epochs, p.train_overrides
    if shared_head:
        epochs = p.head_epochs or p.epochs
        finetune_epochs = p.head_finetune_epochs or p.finetune_epochs
        overrides = overrides + p.head_overrides
    return TrainingSpec(
        model="",
        data=data,
        profile=resolve_profile(p.train, epochs, finetune_epochs, p.seeds),
        synthetic=synthetic,
        synthetic_target=synthetic_target,
        seed=seed,
        overrides=tuple(overrides),
        closed_loop=closed_loop,
        head_from=head_from,
        pretrain=p.pretrain,
        progress=False,
    )


@dataclass(frozen=True)
class DaggerJob:
    """DAgger from a trained policy (:func:`flymimic.drone.learn.dagger.dagger`'s arguments)."""

    out: Path
    rounds: int
    flights: int
    steps: int
    env: str
    overrides: list[str] | None


@dataclass(frozen=True)
class ArchJob:
    """One architecture's Algorithm 2 into ``run``, then its DAgger rounds; ``started``: the
    benchmark's ``time.time()`` at its start, for the log lines (None: quiet); ``threads``: the
    torch threads of a worker beside others (None: as it is)."""

    spec: TrainingSpec
    run: Path
    dagger: DaggerJob | None = None
    started: float | None = None
    threads: int | None = None

    def log(self, msg: str) -> None:
        stage_line(self.started)(msg)

    def done(self) -> bool:
        return (self.run / "summary.json").is_file() and (
            self.dagger is None or (self.dagger.out / "summary.json").is_file()
        )


def dagger_job(p: BenchmarkProfile, out: Path) -> DaggerJob:
    lr = [f"train.lr={p.dagger_lr}"] if p.dagger_lr is not None else None
    return DaggerJob(out, p.dagger_rounds, p.dagger_flights, p.dagger_steps, p.train_env, lr)


def train_arch(job: ArchJob, folder: Path, inputs: dict[str, Path]) -> None:
    """Algorithm 2 of one :class:`ArchJob` into ``folder/<arch>`` (a job of
    :func:`~flymimic.common.executors.map_with_files`), reading its recordings, Algorithm 1
    sets and shared head from ``inputs`` (copies on Ray, the driver's folders locally)."""
    spec = replace(
        job.spec,
        data=inputs["data"],
        synthetic=inputs.get("synthetic"),
        synthetic_target=inputs.get("synthetic_target"),
        head_from=inputs.get("head"),
    )
    head = f", frozen head of {job.spec.head_from}" if spec.head_from is not None else ""
    with_or_without = "with" if spec.closed_loop else "without"
    job.log(f"training {spec.model} ({with_or_without} Algorithm 1{head})")
    with _threads(job.threads):
        train_drone_policy(spec, folder / job.run.name)


def dagger_arch(job: ArchJob, folder: Path, inputs: dict[str, Path]) -> None:
    """DAgger from the policy :func:`train_arch` trained (under ``inputs["policies"]``) into
    ``folder/<arch>``; on Ray the copied policy's summary is pointed at the copied Algorithm 1
    set its fine-tuning reads."""
    from flymimic.drone.learn.dagger import dagger

    d, arch = job.dagger, job.spec.model
    assert d is not None
    run = inputs["policies"] / job.run.name
    if run != job.run:  # a copy: its summary names the driver's folders
        _point_at_copies(run, inputs)
    job.log(f"DAgger for {arch}: {d.rounds} rounds of {d.flights} flights and {d.steps} steps")
    with _threads(job.threads):
        s = dagger(
            run,
            inputs["data"],
            folder / d.out.name,
            rounds=d.rounds,
            flights=d.flights,
            steps=d.steps,
            env=d.env,
            progress=False,
            overrides=d.overrides,
        )
    successes = [r["outcomes"].get("success", 0) for r in s["rounds"]]
    job.log(f"DAgger for {arch}: successes per round {successes}, kept round {s['selected_round']}")


def _point_at_copies(run: Path, inputs: dict[str, Path]) -> None:
    """The copied run's summary.json with its Algorithm 1 set the copy of it (DAgger's
    fine-tuning reads it from there)."""
    file = run / "summary.json"
    summary = json.loads(file.read_text())
    if summary.get("synthetic_target") is not None and "synthetic_target" in inputs:
        summary["synthetic_target"] = str(inputs["synthetic_target"])
    atomic_write_json(file, summary)


@contextmanager
def _threads(threads: int | None) -> Iterator[None]:
    """torch on ``threads`` threads in the block (None: as it is), restored after (a job run
    in this process gives the caller its thread count back)."""
    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)  # the DAgger flights' act() too, beside the other worker
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _training_figures(run: Path, closed_loop: bool) -> dict[str, Any]:
    s = json.loads((run / "summary.json").read_text())
    return {
        "seconds": s["seconds"],
        "pretrain_train_loss": (s["pretrain"] or {}).get("train_loss"),
        "finetune_train_loss": s["finetune"]["best"].get("train_loss"),
        "selected_seed": s["finetune"]["selected_seed"],
        "closed_loop": closed_loop,
        "head_from": s.get("head_from"),
    }


def _dagger_figures(out: Path) -> dict[str, Any]:
    d = json.loads((out / "summary.json").read_text())
    return {
        "successes": [r["outcomes"].get("success", 0) for r in d["rounds"]],
        "flights": d["flights_per_round"],
        "within_2m": [r["within_2m"] for r in d["rounds"]],
        "selected_round": d["selected_round"],
        "steps_per_round": d["steps_per_round"],
        "seconds": d["seconds"],
    }


def train_policies(
    p: BenchmarkProfile,
    spec: TrainingSpec,
    out: Path,
    archs: tuple[str, ...],
    dagger_out: Path | None = None,
    started: float | None = None,
    executor: Executor | None = None,
) -> dict[str, dict[str, Any]]:
    """``spec`` for each arch into ``out/<arch>`` and, with ``dagger_out``, DAgger from it into
    ``dagger_out/<arch>`` (a finished folder is reused, one stopped part-way is started
    again); ``executor`` (default: ``p.train_workers`` local processes) runs the trainings,
    then the DAgger runs, as its jobs, each on one torch thread beside others. Their inputs
    (recordings, Algorithm 1 sets, the shared head, the trained policies) are sent to them and
    their folders come back here. Returns each arch's training (and DAgger) figures."""
    executor = executor or Executor("local", p.train_workers)
    parallel = executor.kind == "ray" or executor.sized() > 1
    threads = ("train.threads=1",) if parallel else ()
    jobs = [
        ArchJob(
            replace(spec, model=arch, overrides=spec.overrides + threads),
            out / arch,
            dagger_job(p, dagger_out / arch) if dagger_out is not None else None,
            started,
            1 if parallel else None,
        )
        for arch in archs
    ]
    shared = {
        "data": spec.data,
        "synthetic": spec.synthetic,
        "synthetic_target": spec.synthetic_target,
        "head": spec.head_from,
    }
    inputs = {name: path for name, path in shared.items() if path is not None}
    trainings = [j for j in jobs if not (j.run / "summary.json").is_file()]
    _run_jobs(executor, train_arch, trainings, out, inputs, "trained", started)
    daggers = [j for j in jobs if j.dagger is not None and not j.done()]
    if daggers:
        inputs = {"data": spec.data, "policies": out}
        if spec.synthetic_target is not None:
            inputs["synthetic_target"] = spec.synthetic_target
        _run_jobs(executor, dagger_arch, daggers, dagger_out, inputs, "DAgger-ed", started)
    figures = {}
    for job in jobs:
        figures[job.spec.model] = _training_figures(job.run, spec.closed_loop)
        if job.dagger is not None:
            figures[job.spec.model]["dagger"] = _dagger_figures(job.dagger.out)
    return figures


def _run_jobs(
    executor: Executor,
    task: Callable[[ArchJob, Path, dict[str, Path]], None],
    todo: list[ArchJob],
    out: Path,
    inputs: dict[str, Path],
    what: str,
    started: float | None,
) -> None:
    """``task`` of every job, its ``folder/<arch>`` landing in ``out/<arch>`` (emptied first:
    a folder stopped part-way is started again), a line as each one ends."""
    say, jobs_started, finished = stage_line(started), time.time(), []
    for job in todo:
        shutil.rmtree(out / job.spec.model, ignore_errors=True)

    def count(index: int, result: None) -> None:
        finished.append(index)
        left = countdown_text(len(finished), len(todo), jobs_started, "jobs")
        say(f"{todo[index].spec.model} {what}: {left}")

    map_with_files(executor, task, todo, out, inputs, on_done=count)


# ---------------------------------------------------------------- flying


def table_cell(
    policy: RowPolicy,
    env: str,
    flights: list[FlightSpec],
    out: Path,
    workers: int | None,
    video: bool = False,
    factory: Callable[[RowPolicy], Any] = policy_factory,
    fly: Callable[..., list[FlightResult]] = run_flights,
    executor: Kind = "local",
    ray_address: str | None = None,
) -> dict[str, Any]:
    """One table cell (``policy``: a :data:`RowPolicy`) flown into OUT (a flight cell, reused
    only for the same policy files, scene, renderer and starts), as rate, n, 95 % interval,
    outcomes, the flights that came within the success radius (held or not) and look-alike
    starts. ``workers`` flights at once (None: one per CPU), Ray tasks with ``executor`` ray
    (a trained policy's checkpoint sent to them: ``factory`` must pickle)."""
    key = cell_key(policy, env, WorldConfig().renderer)
    maker = factory(policy)
    if executor == "ray":
        maker = _shipped_row(policy, factory)
        fly = partial(fly, executor=executor, ray_address=ray_address)
    s = fly_cell(out, key, maker, flights, out.parent.name, workers=workers, video=video, fly=fly)
    radius = ProtocolConfig().success_radius
    cell = {
        "success_rate": s["success_rate"],
        "flights": s["flights"],
        "ci95": list(wilson_interval(s["outcomes"]["success"], s["flights"])),
        "outcomes": s["outcomes"],
        "mean_time_s": s["mean_time_s"],
        "reached_radius": sum(f["closest_distance"] <= radius for f in s["per_flight"]),
    }
    if all("lookalikes_in_view" in f for f in s["per_flight"]):  # flown by a version counting them
        twins = [f for f in s["per_flight"] if f["lookalikes_in_view"]]
        cell["lookalike_starts"] = {
            "flights": len(twins),
            "successes": sum(f["outcome"] == "success" for f in twins),
        }
    return cell


def _shipped_row(policy: RowPolicy, factory: Callable[[RowPolicy], Any]) -> Any:
    """``factory(policy)``, built in the flights' workers from a copy of a trained policy's
    files (a scripted row as it is)."""
    if policy is None or str(policy) in SCRIPTED:
        return factory(policy)
    return Shipped(_row_maker, (policy_files(policy),), (factory,))


def _row_maker(copies: list[Path], factory: Callable[[RowPolicy], Any]) -> Any:
    return factory(copies[0])


def fly_table(
    b: Bench,
    rows: dict[str, RowPolicy],
    cells: dict[str, tuple[str, list[FlightSpec], str]],
    out: Path,
) -> dict[str, Any]:
    """Each row (name -> :data:`RowPolicy`) flown in every cell (column -> (env,
    flights, folder name)), written under ``out/<row>/<folder>``."""
    table: dict[str, Any] = {}
    for name, policy in rows.items():
        table[name] = {}
        for column, (env, flights, folder) in cells.items():
            b.log(f"flying {name}: {env}, {column}")
            cell = out / name / folder
            table[name][column] = table_cell(
                policy,
                env,
                flights,
                cell,
                b.p.workers,
                factory=b.factory,
                executor=b.executor,
                ray_address=b.ray_address,
            )
    return table


def closed_loop_table(b: Bench, rows: dict[str, RowPolicy], out: Path) -> dict[str, Any]:
    """Table 5.1: every row in every environment from ~10 m."""
    flights = balanced_flights(b.p.flights, b.seed)
    return fly_table(b, rows, {env: (env, flights, env) for env in b.p.envs}, out)


def range_table(b: Bench, rows: dict[str, RowPolicy], out: Path) -> dict[str, Any]:
    """Table 5.2: every row from each start distance in ``range_env``."""
    p = b.p
    cells = {
        f"{d:g}": (p.range_env, balanced_flights(p.range_flights, b.seed, d), f"{d:g}m")
        for d in p.range_distances
    }
    return fly_table(b, rows, cells, out)


def videos(b: Bench, arch: str, policies: Path, out: Path, seed: int) -> list[str]:
    """A few flight videos of one architecture, one environment after another."""
    paths: list[str] = []
    for env in b.p.envs:
        cell = out / arch / env
        if not list(cell.glob("videos/*")):
            flights = balanced_flights(b.p.videos, seed)
            table_cell(
                policies / arch,
                env,
                flights,
                cell,
                b.p.workers,
                video=True,
                factory=b.factory,
                executor=b.executor,
                ray_address=b.ray_address,
            )
        paths += sorted(str(v) for v in cell.glob("videos/*"))
    return paths


# ---------------------------------------------------------------- the trained policies' tests


def stress(b: Bench, data: Path, policies: dict[str, Any], figures: Path) -> dict[str, Any]:
    """Figure 5-1 (kept if on disk): on ``stress_flights`` closed-loop flights in each of
    ``stress_envs`` (the policies' own, or pooled as in the thesis), or on the first
    ``stress_flights`` recorded chair slices (``stress_source`` expert)."""
    from flymimic.drone.eval.stress import closed_loop_sequences, stress_figure, stress_test

    file = figures / "stress.json"
    if file.is_file():
        return json.loads(file.read_text())
    p = b.p
    if p.stress_source == "expert":
        runs: Any = chair_slices(data, p.stress_flights)
    else:
        runs = closed_loop_sequences(policies, p.stress_envs, p.stress_flights, p.stress_source)
    result = stress_test(policies, runs, repeats=p.stress_repeats, seed=b.seed, progress=False)
    result["config"]["source"] = p.stress_source
    stress_figure(result, figures / "stress.png")
    atomic_write_json(file, result, indent=1)
    return result


def openloop(b: Bench, policies: dict[str, Any], figures: Path) -> dict[str, Any]:
    """Open-loop agreement over the expert's own protocol flights (kept if on disk)."""
    from flymimic.drone.eval.openloop import expert_sequences, openloop_report

    file = figures / "openloop.json"
    if file.is_file():
        return json.loads(file.read_text())
    sequences = expert_sequences(b.p.range_env, b.p.openloop_flights, b.p.openloop_seconds)
    result = {a: openloop_report(pol, sequences) for a, pol in policies.items()}
    atomic_write_json(file, result, indent=1)
    return result


def saliency(b: Bench, policies: dict[str, Any], figures: Path) -> dict[str, Any]:
    """VisualBackProp in every environment (kept if on disk), its figure's path relative to the
    benchmark folder, wherever it was run from."""
    from flymimic.drone.eval.attention import saliency_report

    file = figures / "saliency.json"  # written by saliency_report
    if file.is_file():
        result = json.loads(file.read_text())
    else:
        envs = list(b.p.envs)
        result = saliency_report(policies, envs, figures, steps=b.p.saliency_steps, seed=b.seed)
    result["figure"] = f"{figures.name}/{Path(result['figure']).name}"
    return result
