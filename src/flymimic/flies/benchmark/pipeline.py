"""``flymimic flies benchmark``: the paper's comparison (section 4) on one dataset, end to end.

    data      the reference fly simulates ``arenas`` dishes × ``steps`` frames (or ``--data``)
    train     on the same training windows (task ``flies``), each model for ``train_steps``
              optimiser steps:
                vrnn_mixed / vrnn_discrete / vrnn_gaussian   VRNN-PI, reweighted wake-sleep
                                                             with SMC (``rws_smc``)
                srnn                                         stochastic RNN, ``exact_nll``
                cfc                                          liquid deterministic policy with
                                                             a Gaussian head, ``gaussian_nll``
    evaluate  on the held-out (test) arenas, every model with the same seeds: Table 1
              histogram L1 of closed-loop continuations, held-out NLL per step against the
              reference fly's exact floor, HDR coverage per horizon and level
              (:mod:`flymimic.flies.eval.evaluate`), plus the KDE log score, best-of-K
              displacement, energy score and CRPS of x and of y
              (:mod:`flymimic.flies.eval.calibration`)
    report    ``DIR/metrics.json`` (the issue's shape), ``DIR/report.md`` with the tables and
              figures, ``DIR/figures/<model>_{continuation,histograms,kde}.png``,
              ``DIR/figures/reliability.png``; runs under ``DIR/runs/<model>``

Profiles: ``tiny`` (the test suite's end-to-end run, seconds), ``demo`` (``flymimic demo``'s:
about a minute on two cores, every horizon reached, enough training for the models to move
towards the floor and no further), ``quick`` (minutes on two cores; far too little training
to approach the paper's numbers) and ``paper`` (the paper's latent sizes, 200-step windows,
100 continuations per seed; hours). :func:`headline` is the short table the demo prints. The reference fly also
gets a row of its own under ``reference``: its histogram L1 is the Monte-Carlo floor of the
L1 at this amount of data, and its coverage is what a perfect model's would be.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.common.processes import map_in_processes
from flymimic.flies.eval.continuation import (
    Actor,
    ReferenceActor,
    continue_sequences,
    draw_continuation,
)
from flymimic.flies.eval.evaluate import (
    BIN_SIZES,
    FEATURES,
    HORIZONS,
    LEVELS,
    calibration,
    draw_histograms,
    floor_gap,
    held_out,
    histogram_distances,
    log_likelihoods,
    nll_summary,
)

MODELS = ("vrnn_mixed", "vrnn_discrete", "vrnn_gaussian", "srnn", "cfc")


@dataclass
class Profile:
    """One benchmark size. Every field is recorded under ``config.profile`` of metrics.json."""

    name: str
    # data (ignored with --data)
    arenas: int = 30
    sim_steps: int = 500
    window: int = 200  # section 4: 200-step training sequences
    split_fractions: tuple[float, float, float] = (0.7, 0.1, 0.2)
    # models
    hidden: int = 32
    """h_t of the VRNNs, units of srnn and cfc"""
    head_units: int = 32
    gaussian_size: dict[str, int] = field(default_factory=lambda: {"mixed": 8, "gaussian": 16})
    discrete_size: dict[str, int] = field(default_factory=lambda: {"mixed": 4, "discrete": 8})
    srnn_bins: int = 51  # issue 5: 51 percentile bins
    vrnn_hparams: dict[str, Any] = field(default_factory=dict)
    """more VRNNConfig fields for every VRNN variant (e.g. {decoder: mixture})"""
    # training
    train_steps: dict[str, int] = field(
        default_factory=lambda: {"vrnn": 200, "srnn": 400, "cfc": 400}
    )
    batch_size: int = 16
    lr: float = 5e-3
    lr_decay: float = 0.99
    particles: int = 4
    """K of rws_smc during training"""
    ess_threshold: float = 0.5
    max_episodes: int | None = None
    # evaluation
    eval_particles: int = 64
    seed_steps: int = 50
    steps: int = 100
    samples: int = 50
    eval_arenas: int = 6
    max_windows: int | None = None
    best_of_k: int = 20


# 300 dishes (19 s to simulate): on the first quick profile's 30, a cfc run's validation loss
# rose from 15 (step 600) to 77 nats/step (step 3,600) as its training loss fell, and no model
# learned to pull the wings back to rest (wing-angle L1 1.0-1.3); on 300, vrnn_discrete came
# within 1.4 nats/step of the floor in 800 steps, 1.2 with the mixture decoder (docs/flies.md)
QUICK = Profile(
    "quick",
    arenas=300,
    train_steps={"vrnn": 500, "srnn": 2000, "cfc": 3000},
    vrnn_hparams={"decoder": "mixture", "mixture_components": 3},
    eval_arenas=30,
    max_windows=96,
)

PROFILES: dict[str, Profile] = {
    "tiny": Profile(
        "tiny",
        arenas=6,
        sim_steps=130,
        window=60,
        split_fractions=(0.5, 0.17, 0.33),
        hidden=8,
        head_units=8,
        gaussian_size={"mixed": 2, "gaussian": 3},
        discrete_size={"mixed": 2, "discrete": 3},
        srnn_bins=7,
        train_steps={"vrnn": 3, "srnn": 3, "cfc": 3},
        batch_size=8,
        lr=1e-2,
        particles=2,
        max_episodes=16,
        eval_particles=4,
        seed_steps=10,
        steps=12,
        samples=4,
        eval_arenas=2,
        max_windows=4,
        best_of_k=4,
    ),
    # flymimic demo: ~50 s on 2 cores; 170-frame dishes hold two 80-step windows per fly, and
    # 51 sampled steps reach horizon 50
    "demo": Profile(
        "demo",
        arenas=12,
        sim_steps=170,
        window=80,
        split_fractions=(0.6, 0.1, 0.3),
        hidden=16,
        head_units=16,
        gaussian_size={"mixed": 4, "gaussian": 8},
        discrete_size={"mixed": 2, "discrete": 4},
        srnn_bins=21,
        train_steps={"vrnn": 40, "srnn": 120, "cfc": 120},
        batch_size=8,
        lr=1e-2,
        lr_decay=1.0,
        particles=2,
        eval_particles=16,
        seed_steps=20,
        steps=51,
        samples=20,
        eval_arenas=3,
        max_windows=12,
        best_of_k=10,
    ),
    "quick": QUICK,
    # quick's data and evaluation, trained three times longer: 40.5 min on 2 cores (measured
    # with another job on them for the first half); the VRNN-PI gaps fall to 0.73-0.82
    "long": replace(QUICK, name="long", train_steps={"vrnn": 1500, "srnn": 4000, "cfc": 3000}),
    # section 4: 120-d Gaussian, 60 binary, 60 + 30 mixed; GRU with 128 units (not given in
    # the paper: flymimic's default); 100 continuations per seed sequence
    "paper": Profile(
        "paper",
        arenas=200,
        sim_steps=2000,
        hidden=128,
        head_units=128,
        gaussian_size={"mixed": 60, "gaussian": 120},
        discrete_size={"mixed": 30, "discrete": 60},
        train_steps={"vrnn": 20000, "srnn": 20000, "cfc": 20000},
        batch_size=64,
        lr=1e-3,
        lr_decay=0.999,
        particles=16,
        vrnn_hparams=dict(QUICK.vrnn_hparams),
        eval_particles=512,
        seed_steps=50,
        steps=200,
        samples=100,
        eval_arenas=100,  # 200 seed sequences: a coverage of 0.5 to ±3.5 points (1 s.e.)
        best_of_k=100,
    ),
}


def model_spec(name: str, p: Profile) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """(zoo/policy name, hparams, objective section) of benchmark model ``name``."""
    if name.startswith("vrnn_"):
        latent = name.removeprefix("vrnn_")
        hparams: dict[str, Any] = {
            "latent": latent,
            "hidden_size": p.hidden,
            "head_units": p.head_units,
            "recurrence_hparams": {"units": p.hidden},
            **p.vrnn_hparams,
        }
        if latent in p.gaussian_size:
            hparams["gaussian_size"] = p.gaussian_size[latent]
        if latent in p.discrete_size:
            hparams["discrete_size"] = p.discrete_size[latent]
        return (
            "vrnn",
            hparams,
            {
                "name": "rws_smc",
                "options": {"particles": p.particles, "ess_threshold": p.ess_threshold},
            },
        )
    if name == "srnn":
        return (
            "srnn",
            {"units": p.hidden, "bins": p.srnn_bins, "recurrence_hparams": {"units": p.hidden}},
            {"name": "exact_nll"},
        )
    if name == "cfc":
        return (
            "cfc",
            {
                "units": p.hidden,
                "backbone_units": p.hidden,
                "backbone_layers": 1,
                "backbone_dropout": 0.0,
            },
            {"name": "gaussian_nll"},
        )
    raise ValueError(f"unknown benchmark model {name!r}; available: {', '.join(MODELS)}")


# ----------------------------------------------------------------------------- data
def make_data(p: Profile, out: Path, seed: int) -> Path:
    """Simulate the profile's dishes with the default reference fly -> ``out`` (HDF5)."""
    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset
    from flymimic.flies.reference.simulate import simulate

    rec = simulate(p.arenas, p.sim_steps, seed=seed)
    write_dataset(
        out,
        sequences_from_recording(rec),
        rec.meta,
        window=p.window,
        fractions=p.split_fractions,
        seed=seed,
    )
    return out


# ----------------------------------------------------------------------------- train
def _srnn_edges(data: Path, p: Profile) -> list[list[float]]:
    """Percentile bin edges of the *normalised* training targets (the trainer normalises with
    the same statistics: all training episodes, validation_split 0)."""
    from flymimic.flies.data.task import flies_task
    from flymimic.nn.stochastic_rnn import percentile_edges
    from flymimic.train.data import Normaliser

    episodes = flies_task(str(data), "train", p.max_episodes).sources["demonstrations"]
    norm = Normaliser.fit(episodes, inputs=False, targets=True)
    y = np.concatenate(
        [norm.normalise_targets(np.asarray(e.targets, np.float64)) for e in episodes]
    )
    return percentile_edges(y, p.srnn_bins)


def train_model(
    name: str, data: Path, p: Profile, run_dir: Path, seed: int
) -> tuple[Path, dict[str, Any]]:
    """Train benchmark model ``name`` on ``data``'s training windows; (run dir, its record)."""
    from flymimic.train.config import (
        DataSection,
        ModelSection,
        ObjectiveSection,
        RunConfig,
        TrainSection,
    )
    from flymimic.train.trainer import train

    model, hparams, objective = model_spec(name, p)
    if model == "srnn":
        hparams["bin_edges"] = _srnn_edges(data, p)
    kind = "vrnn" if model == "vrnn" else model
    options: dict[str, Any] = {"path": str(data), "split": "train"}
    if p.max_episodes is not None:
        options["max_episodes"] = p.max_episodes
    # checkpoints/best is the lowest loss on the file's val arenas (never trained on): with
    # 80-odd training windows a long run overfits (cfc, 4,000 steps: train loss 7.5, test
    # NLL 27 nats/step above the floor), and the evaluation is on the test arenas
    validate = _window_counts(data)["val"] > 0
    if validate:
        options["validation_split"] = "val"
    config = RunConfig(
        name=name,
        seed=seed,
        model=ModelSection(model, hparams),
        data=DataSection(
            task="flies",
            options=options,
            window=p.window,
            shift=p.window,
            validation_split=0.0,
            validation_sources=["validation"] if validate else [],
            normalise_targets=True,
            batch_size=p.batch_size,
        ),
        objective=ObjectiveSection(objective["name"], objective.get("options", {})),
        train=TrainSection(
            epochs=10**6,
            steps=p.train_steps[kind],
            lr=p.lr,
            lr_decay=p.lr_decay,
            grad_clip=10.0,
            select_by="val" if validate else "train",
            progress=False,
            threads=1,
        ),
    )
    torch.manual_seed(seed)
    start = time.perf_counter()
    result = train(config, run_dir)
    seconds = time.perf_counter() - start
    sequences = result.step * p.batch_size
    record = {
        "model": model,
        "hparams": {k: v for k, v in hparams.items() if k != "bin_edges"},
        "objective": objective,
        "train_steps": result.step,
        "train_seconds": seconds,
        "train_sequences_per_second": sequences / seconds if seconds > 0 else math.nan,
        "final_train_loss": result.best.get("train_loss"),
        "selected_by": "val" if validate else "train",
        "best_epoch": result.best_epoch,
        "best_val_loss": result.best.get("val_loss"),
    }
    ess = result.history[-1].get("train_ess") if result.history else None
    if ess is not None:
        record["train_ess"] = ess
    return run_dir, record


# ----------------------------------------------------------------------------- evaluate
def evaluate_actor(
    actor: Actor,
    data: Path,
    p: Profile,
    figures: Path,
    label: str,
    seed: int,
    floor_lp: np.ndarray | None,
) -> tuple[dict[str, Any], Any]:
    """The evaluation of :func:`flymimic.flies.eval.evaluate.evaluate` from one set of
    continuations, plus the KDE log score and best-of-K displacement; (metrics, continuation)."""
    from flymimic.flies.eval.calibration import (
        best_of_k_displacement,
        crps,
        draw_kde_heatmaps,
        energy_score,
        kde_log_score,
    )
    from flymimic.flies.world.arena import Arena

    seqs, windows, clipped, meta = held_out(data, "test")
    if p.max_windows is not None:
        windows, clipped = windows[: p.max_windows], clipped[: p.max_windows]
    arena = Arena(
        radius=float(meta.get("arena_radius", 65.0)), margin=float(meta.get("arena_margin", 1.0))
    )
    c = continue_sequences(
        actor,
        seqs[: p.eval_arenas],
        p.seed_steps,
        p.steps,
        p.samples,
        seed,
        arena,
        str(meta.get("vision", "inverse")),
    )
    truth = np.concatenate([s.state for s in seqs], axis=1)[None]
    rollouts = c.state[:, :, :, p.seed_steps :]
    m: dict[str, Any] = {"hist_l1": histogram_distances(rollouts, truth, arena.radius)}
    log_p, n = log_likelihoods(actor, windows, clipped, seed=seed)
    m["nll_per_step"], m["nll_stderr"] = nll_summary(log_p, n)
    m["likelihood"] = "exact" if actor.exact else "particle estimate (SMC)"
    if not actor.exact:
        m["eval_particles"] = getattr(actor, "particles", None)
        m["eval_ess"] = getattr(actor, "last_ess", None)
    if floor_lp is not None:
        m.update(floor_gap(log_p, floor_lp, n))
    m["coverage"] = calibration(c)
    m["kde_log_score"] = kde_log_score(c)
    m["best_of_k_displacement"] = best_of_k_displacement(c, min(p.best_of_k, p.samples))
    m["energy_score"] = energy_score(c)
    m["crps"] = crps(c)
    draw_histograms(rollouts, truth, arena.radius, figures / f"{label}_histograms.png", label)
    c.meta["policy"] = label
    draw_continuation(c, figures / f"{label}_continuation.png")
    draw_kde_heatmaps(c, figures / f"{label}_kde.png")
    return m, c


def _train_and_evaluate(job: tuple) -> dict[str, Any]:
    """One model of the benchmark: train it, then evaluate it (a worker process's task)."""
    from flymimic.flies.eval.continuation import actor_from_run

    name, data, p, out, seed, floor_lp = job
    torch.set_num_threads(1)
    run_dir, record = train_model(name, data, p, out / "runs" / name, seed)
    actor = actor_from_run(run_dir, particles=p.eval_particles)
    m, _ = evaluate_actor(actor, data, p, out / "figures", name, seed, floor_lp)
    m.update(record)
    return m


def benchmark(
    profile: str | Profile,
    out: str | Path,
    data: str | Path | None = None,
    seed: int = 0,
    models: tuple[str, ...] = MODELS,
    workers: int = 1,
) -> dict[str, Any]:
    """Run the benchmark into ``out`` (which should be new or empty); returns metrics.json.
    ``workers`` > 1 trains and evaluates that many models at once, one process each."""
    from flymimic.flies.data.dataset import read_meta
    from flymimic.flies.eval.calibration import draw_reliability
    from flymimic.flies.reference.behaviour import BehaviourConfig

    p = PROFILES[profile] if isinstance(profile, str) else profile
    out = Path(out)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    wall = time.perf_counter()
    if data is None:
        start = time.perf_counter()
        data = make_data(p, out / "flies.h5", seed)
        data_seconds = time.perf_counter() - start
    else:
        data, data_seconds = Path(data), 0.0
    meta = read_meta(data)
    _, windows, clipped, held_meta = held_out(data, "test")
    if p.max_windows is not None:
        windows, clipped = windows[: p.max_windows], clipped[: p.max_windows]

    result: dict[str, Any] = {"models": {}, "floor_nll_per_step": None}
    floor_lp = None
    reference = None
    if "behaviour" in meta:
        reference = ReferenceActor(BehaviourConfig.from_dict(meta["behaviour"]))
        floor_lp, n = log_likelihoods(reference, windows, clipped)
        result["floor_nll_per_step"], result["floor_stderr"] = nll_summary(floor_lp, n)
    coverages = {}
    jobs = [(name, data, p, out, seed, floor_lp) for name in models]
    # one model per process, each on one thread; every model seeds its own draws, so the
    # numbers are those of a sequential run
    rows = map_in_processes(_train_and_evaluate, jobs, workers)
    for name, m in zip(models, rows, strict=True):
        result["models"][name] = m
        coverages[name] = m["coverage"]
    if reference is not None:
        ref, _ = evaluate_actor(reference, data, p, figures, "reference", seed, floor_lp)
        result["reference"] = ref
        coverages["reference"] = ref["coverage"]
    draw_reliability(coverages, figures / "reliability.png")
    result["config"] = {
        "profile": asdict(p),
        "data": str(data),
        "generated_data": data_seconds > 0,
        "data_seconds": data_seconds,
        "data_windows": _window_counts(data),
        "evaluated_split": held_meta["evaluated_split"],
        "eval_windows": int(len(windows)),
        "horizons": list(HORIZONS),
        "levels": list(LEVELS),
        "bin_sizes": BIN_SIZES,
        "seed": seed,
        "torch_threads": 1,
        "workers": workers,
        "torch": torch.__version__,
        "machine": platform.machine(),
        "wall_seconds": time.perf_counter() - wall,
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2, default=_json_default))
    (out / "report.md").write_text(render_report(result))
    return result


def _window_counts(path: Path) -> dict[str, int]:
    import h5py

    with h5py.File(path, "r") as h:
        return {k: int(h["windows"][k].shape[0]) for k in ("train", "val", "test")}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# ----------------------------------------------------------------------------- report
def _f(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}"


def render_report(result: dict[str, Any]) -> str:
    """report.md: Table 1, likelihood against the floor, calibration, figures."""
    models = dict(result["models"])
    rows = {
        **models,
        **(
            {"reference (truth's own policy)": result["reference"]} if "reference" in result else {}
        ),
    }
    p = result["config"]["profile"]
    lines = [
        f"# Fly-policy benchmark, profile `{p['name']}`",
        "",
        f"Data: `{result['config']['data']}` (windows {result['config']['data_windows']}); "
        f"evaluated on the `{result['config']['evaluated_split']}` split, "
        f"{p['eval_arenas']} seed sequences × {p['samples']} continuations of "
        f"{p['steps']} steps after {p['seed_steps']} seed steps. Wall time "
        f"{result['config']['wall_seconds']:.0f} s.",
        "",
        "## Table 1: histogram L1 (0 = same, 2 = disjoint)",
        "",
    ]
    feats = [f for f in FEATURES if any(f in m["hist_l1"] for m in rows.values())]
    lines += ["| model | " + " | ".join(feats) + " |", "|---" * (len(feats) + 1) + "|"]
    lines += [
        f"| {k} | " + " | ".join(_f(m["hist_l1"].get(f)) for f in feats) + " |"
        for k, m in rows.items()
    ]
    floor = result.get("floor_nll_per_step")
    lines += [
        "",
        "## Held-out NLL per step (nats)",
        "",
        f"Reference-fly floor: {_f(floor, 3)} ± {_f(result.get('floor_stderr'), 3)}.",
        "",
        "| model | objective | NLL/step | ± s.e. | gap to floor | ± s.e. | above floor? | "
        "likelihood | train s | seq/s | train ESS/K |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, m in models.items():
        lines.append(
            f"| {k} | {m['objective']['name']} | {_f(m['nll_per_step'], 3)} | "
            f"{_f(m['nll_stderr'], 3)} | {_f(m.get('gap_nats_per_step'), 3)} | "
            f"{_f(m.get('gap_stderr'), 3)} | {'**yes (bug)**' if m.get('above_floor') else 'no'}"
            f" | {m['likelihood']} | {_f(m['train_seconds'], 0)} | "
            f"{_f(m['train_sequences_per_second'], 1)} | {_f(m.get('train_ess'))} |"
        )
    horizons = sorted({h for m in rows.values() for h in m["coverage"]}, key=int)
    levels = [str(a) for a in LEVELS]
    lines += [
        "",
        "## Calibration of future positions",
        "",
        "Coverage of the 50/80/95 % highest-density regions of a KDE over the sampled "
        "positions (nominal: 0.50/0.80/0.95); KDE log score (nats, higher is better) and "
        f"best-of-{min(p['best_of_k'], p['samples'])} displacement, energy score and "
        "CRPS of x / of y (px, lower is better) per horizon.",
        "",
        "| model | "
        + " | ".join(f"h={h} cov" for h in horizons)
        + " | "
        + " | ".join(f"h={h} log score" for h in horizons)
        + " | "
        + " | ".join(f"h={h} minADE" for h in horizons)
        + " | "
        + " | ".join(f"h={h} energy" for h in horizons)
        + " | "
        + " | ".join(f"h={h} CRPS x / y" for h in horizons)
        + " |",
        "|---" * (5 * len(horizons) + 1) + "|",
    ]
    for k, m in rows.items():
        cov = [" / ".join(_f(m["coverage"].get(h, {}).get(a)) for a in levels) for h in horizons]
        ls = [_f(m["kde_log_score"].get(h)) for h in horizons]
        de = [_f(m["best_of_k_displacement"].get(h)) for h in horizons]
        es = [_f(m["energy_score"].get(h)) for h in horizons]
        cr = [" / ".join(_f(m.get("crps", {}).get(h, {}).get(xy)) for xy in "xy") for h in horizons]
        lines.append(f"| {k} | " + " | ".join(cov + ls + de + es + cr) + " |")
    lines += ["", "![reliability](figures/reliability.png)", "", "## Figures", ""]
    for k in rows:
        label = "reference" if k.startswith("reference") else k
        lines += [
            f"### {k}",
            "",
            f"![{label} continuations](figures/{label}_continuation.png)",
            "",
            f"![{label} histograms](figures/{label}_histograms.png)",
            "",
            f"![{label} future-position KDE](figures/{label}_kde.png)",
            "",
        ]
    lines += ["## Configuration", "", "```json", json.dumps(p, indent=1), "```", ""]
    return "\n".join(lines)


def headline(result: dict[str, Any], horizon: str = "10") -> str:
    """The benchmark in a few columns (plain text): per model its objective, NLL per step and
    gap to the reference-fly floor, mean Table-1 L1, HDR coverage and CRPS of x / y at
    ``horizon`` steps (the longest reached if that one is not), training seconds."""
    rows = {
        **result["models"],
        **({"reference": result["reference"]} if "reference" in result else {}),
    }
    reached = sorted({h for m in rows.values() for h in m["coverage"]}, key=int)
    if reached and horizon not in reached:
        horizon = reached[-1]
    lines = [
        f"{'model':<14} {'objective':<13} {'NLL/step':>9} {'gap':>7} {'L1 mean':>8} "
        f"{f'cov@{horizon} 50/80/95':>20} {f'CRPS@{horizon} x/y':>14} {'train s':>8}"
    ]
    for k, m in rows.items():
        l1 = sum(m["hist_l1"].values()) / max(len(m["hist_l1"]), 1)
        cov = "/".join(_f(m["coverage"].get(horizon, {}).get(str(a))) for a in LEVELS)
        crps = "/".join(_f(m.get("crps", {}).get(horizon, {}).get(xy)) for xy in "xy")
        objective = m["objective"]["name"] if "objective" in m else "–"
        lines.append(
            f"{k:<14} {objective:<13} {_f(m['nll_per_step']):>9} "
            f"{_f(m.get('gap_nats_per_step')):>7} {_f(l1):>8} {cov:>20} {crps:>14} "
            f"{_f(m.get('train_seconds'), 0):>8}"
        )
    floor = result.get("floor_nll_per_step")
    lines.append(
        f"reference-fly floor {_f(floor)} nats/step; gap = NLL - floor (0 is the best "
        "possible); L1: 0 = same histograms, 2 = disjoint"
    )
    return "\n".join(lines)
