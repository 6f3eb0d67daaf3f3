"""``flymimic drone benchmark``: the thesis's chapter 5, end to end, on the simulated world.

    flymimic drone benchmark --profile quick --out runs/drone_benchmark

Stages (each is skipped when its output is on disk already, so a stopped run resumes):

    data        expert demonstrations in ``train_env`` (training_woods unless set;
                ``collect_flights`` long runs + their per-target slices, labelled ``labels``)
                into OUT/data, or ``--data``
    synthetic   Algorithm 1 once for every architecture: all targets (pretraining) and the
                red camping chair (fine-tuning), OUT/synthetic and OUT/synthetic_<target>
    train       Algorithm 2 per architecture, OUT/policies/<arch>; and the ablation without
                Algorithm 1 (``closed_loop=False``), OUT/policies_no_synthetic/<arch>;
                ``train_workers`` architectures at once, one thread each
    dagger      (ours, when ``dagger_rounds`` > 0) each trained policy fine-tuned on its own
                expert-labelled flights in ``train_env`` (:mod:`flymimic.drone.learn.dagger`),
                OUT/dagger/<arch> and OUT/dagger_no_synthetic/<arch>; the tables then fly
                DAgger's selected policy,
                and its round 0 (the cloned policy on its own flights) is behaviour cloning's
    fly         Table 5.1: the expert, the colour-threshold baseline
                (:mod:`flymimic.drone.policies.threshold`) and every policy in the four
                environments, ``flights`` each from ~10 m; Table 5.2: the range test in
                training_woods from 10/20/30/45 m, ``range_flights`` each (the thesis: n = 20
                and n = 5); the no-synthetic policies in the four environments.
                OUT/flights/<table>/<arch>/<env>/
    stress      Figure 5-1 on closed-loop flights of the policies, ``stress_flights`` in
                each of ``stress_envs`` (:mod:`flymimic.drone.eval.stress`)
    saliency    VisualBackProp overlays and the saliency mass inside the target's true box
                (:mod:`flymimic.drone.eval.attention`)
    openloop    every policy over the expert's own protocol flights in training_woods:
                agreement with the recorded labels per channel and the yaw lag
                (:mod:`flymimic.drone.eval.openloop`)
    report      OUT/metrics.json (shape below), OUT/report.md, OUT/figures/, a few videos

``metrics.json``::

    {"closed_loop": {"<arch>": {"<env>": {"success_rate", "flights", "ci95", "outcomes",
                                          "reached_radius",
                                          "lookalike_starts": {"flights", "successes"}}}},
     "range": {"<arch>": {"10": {...}, "20": ..., "30": ..., "45": ...}},
     "no_synthetic": {same as closed_loop}, "stress": {...}, "saliency_in_target": {...},
     "openloop": {"<arch>": {"vx": {"corr", "r2"}, ..., "yaw_lag_steps", "yaw_lag_corr"}},
     "training": {"<arch>": {...}}, "dagger": {"closed_loop": {"<arch>": {"successes": [per round],
     "selected_round", ...}}, "no_synthetic": {...}}, "config": {...}}

``expert`` and ``threshold`` (the baselines) are rows of ``closed_loop`` and ``range``, and the
report names the learned rows that beat the threshold baseline. Success rates carry a 95 %
Wilson score interval: with n = 20 an observed 50 % spans roughly 30-70 %, so differences of
less than ~30 points between two rows are not evidence of anything.

This module composes the stages; each stage's runner is in :mod:`.stages`, the sizes in
:mod:`.profiles` and the report's sections in :mod:`.report`.
"""

from __future__ import annotations

import platform
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from flymimic.common.executors import Kind, executor_session
from flymimic.common.files import atomic_write_json, atomic_write_text
from flymimic.common.html_report import write_html_report
from flymimic.drone.benchmark import stages
from flymimic.drone.benchmark.profiles import (
    ARCHS,
    ENVIRONMENTS,
    PROFILES,
    BenchmarkProfile,
    with_archs,
)
from flymimic.drone.benchmark.report import render_report
from flymimic.drone.benchmark.stages import Bench, RowPolicy
from flymimic.drone.eval.cells import policy_factory
from flymimic.drone.learn.collect import MAX_TIME_PER_TARGET
from flymimic.drone.learn.training import FINETUNE_TARGET
from flymimic.drone.learn.training import PROFILES as TRAIN_PROFILES

__all__ = ["ARCHS", "ENVIRONMENTS", "PROFILES", "BenchmarkProfile", "benchmark"]


@dataclass(frozen=True)
class Arm:
    """One arm of the comparison: Algorithm 2 with Algorithm 1's sequences (``closed_loop``) or
    the ablation without them (``no_synthetic``), each with its own shared head."""

    kind: str
    closed_loop: bool
    archs: tuple[str, ...]
    synthetic: Path | None = None
    synthetic_target: Path | None = None

    @property
    def suffix(self) -> str:
        return "" if self.closed_loop else "_no_synthetic"


@dataclass
class TrainedArm:
    """An arm's training figures, the policy folder whose head its cores share (or None), and
    the folder of the policies the tables fly (DAgger's selected ones when there are rounds)."""

    training: dict[str, Any]
    head: Path | None
    head_figures: dict[str, Any] | None
    flown: Path

    def rows(self, b: Bench, baselines: bool) -> dict[str, stages.RowPolicy]:
        """The table's rows: (the expert and the threshold baseline,) every architecture, the
        shared head's own policy."""
        rows = dict(stages.BASELINE_ROWS) if baselines else {}
        rows.update({a: self.flown / a for a in self.training})
        if self.head is not None:  # the end-to-end policy whose head the others share
            rows[f"{b.p.shared_head}_head"] = self.head
        return rows


def _shared_head(b: Bench, data: Path, arm: Arm) -> tuple[Path | None, dict[str, Any] | None]:
    """Train (or find) the end-to-end policy whose frozen head the cores of ``arm`` share."""
    if not b.p.shared_head:
        return None, None
    spec = stages.training_spec(
        b.p, data, b.seed, arm.closed_loop, arm.synthetic, arm.synthetic_target, shared_head=True
    )
    out = b.out / "heads" / arm.kind
    trainer = b.jobs(b.p.train_workers)
    figures = stages.train_policies(b.p, spec, out, (b.p.shared_head,), None, b.wall, trainer)
    return out / b.p.shared_head, figures


def train_arm(b: Bench, data: Path, arm: Arm) -> TrainedArm:
    """The shared head (if any), then Algorithm 2 (and DAgger) for every architecture of ``arm``."""
    with b.stage("train"):
        head, head_figures = _shared_head(b, data, arm)
        spec = stages.training_spec(
            b.p, data, b.seed, arm.closed_loop, arm.synthetic, arm.synthetic_target, head
        )
        # with DAgger the tables fly DAgger's selected policy; without, Algorithm 2's
        dagger = b.out / f"dagger{arm.suffix}" if b.p.dagger_rounds else None
        policies = b.out / f"policies{arm.suffix}"
        trainer = b.jobs(b.p.train_workers)
        training = stages.train_policies(b.p, spec, policies, arm.archs, dagger, b.wall, trainer)
    return TrainedArm(training, head, head_figures, dagger or policies)


def _tests(b: Bench, data: Path, main: TrainedArm) -> dict[str, Any]:
    """Stress test, saliency and open-loop agreement of the main arm's policies."""
    from flymimic.drone.policies.learned import load_policy

    figures = b.out / "figures"
    with b.stage("stress"):
        b.log("stress test (Figure 5-1)")
        figures.mkdir(parents=True, exist_ok=True)
        policies = {a: load_policy(main.flown / a) for a in b.p.archs}  # one load for three stages
        stress = stages.stress(b, data, policies, figures)
    with b.stage("saliency"):
        b.log("saliency (VisualBackProp)")
        saliency = stages.saliency(b, policies, figures)
    with b.stage("openloop"):
        b.log("open-loop agreement on expert flights")
        if main.head is not None:
            policies[f"{b.p.shared_head}_head"] = load_policy(main.head)
        openloop = stages.openloop(b, policies, figures)
    return {"stress": stress, "saliency": saliency, "openloop": openloop}


def _best(p: BenchmarkProfile, closed: dict[str, Any]) -> str:
    """The architecture with the best success in the first environment (then over all)."""
    return max(
        p.archs,
        key=lambda a: (
            closed[a][p.envs[0]]["success_rate"],
            sum(c["success_rate"] for c in closed[a].values()),
        ),
    )


def _config(b: Bench, data: Path) -> dict[str, Any]:
    return {
        "profile": asdict(b.p),
        "seed": b.seed,
        "data": str(data),
        "target": FINETUNE_TARGET,
        "train_profile": asdict(TRAIN_PROFILES[b.p.train]),
        "machine": {
            "platform": platform.platform(),
            "cpus": torch.get_num_threads(),
            "torch": torch.__version__,
        },
        "seconds": stages.total_seconds(b.runs),
        "invocations": len(b.runs),
    }


def _metrics(
    b: Bench, data: Path, arms: dict[str, TrainedArm], tables: dict[str, Any]
) -> dict[str, Any]:
    """metrics.json's dict (the module docstring has its shape)."""
    saliency = tables.pop("saliency")
    heads = {k: t.head_figures for k, t in arms.items() if t.head_figures is not None}
    training = {k: t.training for k, t in arms.items()}
    return {
        **{k: tables[k] for k in ("closed_loop", "range", "no_synthetic", "stress")},
        "saliency_in_target": {a: v for a, v in saliency.items() if a != "figure"},
        "openloop": tables["openloop"],
        "training": {**training, "shared_heads": heads},
        "dagger": {
            kind: {a: t["dagger"] for a, t in table.items() if "dagger" in t}
            for kind, table in training.items()
        },
        "best": tables["best"],
        "videos": [str(Path(v).relative_to(b.out)) for v in tables["videos"]],
        "figures": {"stress": "figures/stress.png", "saliency": saliency.get("figure")},
        "config": _config(b, data),
    }


def _data(b: Bench, data: str | Path | None) -> tuple[Path, Path | None, Path | None]:
    """The recordings (collected into OUT/data unless given) and Algorithm 1's two sets."""
    p = b.p
    with b.stage("data"):
        if data is None:
            if not (b.out / "data" / "collected.json").is_file():
                runs = f"{p.collect_flights} {p.labels}-labelled expert runs"
                b.log(f"collecting {runs} in {p.train_env}")
            data = stages.collect_data(
                b.out / "data", p.collect_flights, b.seed, p.labels, p.train_env, b.time_per_target
            )
        data = Path(data)
        syn, syn_t = stages.synthetic_sets(b, data)
    return data, syn, syn_t


def benchmark(
    profile: str | BenchmarkProfile,
    out: str | Path,
    data: str | Path | None = None,
    seed: int = 0,
    archs: list[str] | None = None,
    progress: bool = True,
    factory: Callable[[RowPolicy], Any] = policy_factory,
    time_per_target: float = MAX_TIME_PER_TARGET,
    executor: Kind = "local",
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Run every stage into ``out`` (see the module docstring); returns metrics.json's dict.
    ``factory``: a table row's policy (:data:`~.stages.RowPolicy`) -> its flights' policy maker;
    ``time_per_target``: the collection's (:mod:`flymimic.drone.learn.collect`); ``executor``
    ray: the trainings, DAgger runs and flights are Ray tasks on the Ray at ``ray_address``
    (one Ray for the whole run; their inputs sent to them, their folders back in ``out``)."""
    p = with_archs(PROFILES[profile] if isinstance(profile, str) else profile, archs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    b = Bench(p, out, seed, progress, factory, time_per_target, executor, ray_address)
    with executor_session(executor, ray_address):
        return _stages(b, data)


def _stages(b: Bench, data: str | Path | None) -> dict[str, Any]:
    """Every stage of ``b``, one after another."""
    p, out, seed = b.p, b.out, b.seed
    data, syn, syn_t = _data(b, data)
    flights = out / "flights"
    main = train_arm(b, data, Arm("closed_loop", True, p.archs, syn, syn_t))
    with b.stage("fly"):
        tables = {
            "closed_loop": stages.closed_loop_table(b, main.rows(b, True), flights / "closed_loop"),
            "range": stages.range_table(b, main.rows(b, True), flights / "range"),
        }
    ablation = train_arm(b, data, Arm("no_synthetic", False, p.no_synthetic_archs))
    with b.stage("fly"):
        rows = ablation.rows(b, False)
        tables["no_synthetic"] = stages.closed_loop_table(b, rows, flights / "no_synthetic")
    tables.update(_tests(b, data, main))
    tables["best"] = best = _best(p, tables["closed_loop"])
    with b.stage("videos"):
        videos = flights / "videos"
        tables["videos"] = (
            stages.videos(b, best, main.flown, videos, seed + 1000) if p.videos else []
        )
    result = _metrics(b, data, {"closed_loop": main, "no_synthetic": ablation}, tables)
    atomic_write_json(out / "metrics.json", result, indent=2)
    atomic_write_text(out / "report.md", render_report(result))
    write_html_report(out / "report.md")  # the same, self-contained, for a browser
    b.log(f"wrote {out / 'report.md'}, report.html and {out / 'metrics.json'}")
    return result
