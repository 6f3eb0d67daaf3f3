"""Algorithm 2: train a drone policy, fine-tune it on one target, keep the best of S seeds.

    flymimic drone train --model ncp --profile quick --data data/drone --out runs/drone/ncp_quick

Steps (thesis chapter 4, Fine-tuning, Checkpoint Selection):

    1. A  = Algorithm 1 on D (all targets)                  OUT/synthetic/     (unless --synthetic)
    2. pi = Algorithm 3 on D + A: long runs, slices, A      OUT/pretrain/      one seed
    3. A' = Algorithm 1 on D, target t only, new offsets    OUT/synthetic_<t>/
    4. Algorithm 3 on t's slices + A', from pi's weights,   OUT/finetune/      S seeds
       S times; keep the lowest training loss (Table 4.4, "Checkpoint Selection")
    5. OUT/checkpoints/best = the chosen seed's best checkpoint, so `flymimic drone fly
       --policy OUT` flies it; OUT/summary.json has both phases' figures and timings.

``pretrain=False`` leaves out steps 1-2: the target phase starts from fresh weights. The long
runs' frames show the drone's own turning, which during the searches predicts the label best,
so a policy pretrained on them can learn to copy that turning rather than steer to the target.

Both phases warm the learning rate up linearly over their first ``WARMUP_STEPS`` (ours), so
Adam's first, largest steps cannot turn off every unit of the CNN head's last ReLU layer.
``flymimic drone dagger`` (:mod:`flymimic.drone.learn.dagger`) fine-tunes a cloned policy on
its own flights labelled by the expert.

Synthetic sequences are train-only in both phases. Target t is the red camping chair, the
thesis's test target. Learning rate and decay per architecture are Table 4.1's; the cores'
other hyperparameters are the zoo's defaults (Table 4.1 too). Profiles:

    paper   144x256 frames, 100 + 100 epochs, 5 seeds, batch 128 (Tables 4.3, 4.4)
    quick   72x128 frames, 3 + 2 epochs, 2 seeds, batch 16, frames cached in memory: sized so
            that the eight architectures train in well under an hour on 2 cores for a small
            collection (`drone collect --flights 4`); 72x128 leaves the CNN head a 1x5x16
            feature map (61x61 is the least it takes)

Recordings in the thesis's layout (no ``meta.json``: :mod:`flymimic.drone.data.recording`)
name no target, so ``finetune_runs`` (folder globs, relative to ``data``) says which runs step 4
trains on, recorded runs and Algorithm 1 folders alike. The thesis code's numbered Algorithm 1
folders found among the recordings are the synthetic set of step 2 (nothing is generated) and
only ever train. With label statistics at ``data/stats/`` (the thesis's
``training_output_{means,stds}.csv``), both phases train on ``(label - mean) / std`` like the
thesis, with no statistics fitted of their own, and the published ``checkpoints/best`` carries
those statistics in its ``normalisation.json`` so that it flies in m/s and rad/s (the phases'
own checkpoints, in ``pretrain/`` and ``finetune/``, output the normalised labels).
``reverse_channels``: the recordings' frames hold their channels reversed.

Any field of the run configuration can be overridden for both phases with dotted keys
(``train.epochs=5``, ``data.batch_size=8``); ``epochs`` / ``finetune_epochs`` / ``seeds``
are the profile's own.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.files import atomic_write_json, atomic_write_text, replace_folder
from flymimic.common.progress import stage_line
from flymimic.drone.data.dataset_file import check_globs
from flymimic.drone.data.recording import list_runs, read_label_stats
from flymimic.drone.learn.synthetic import SyntheticConfig, synthesize
from flymimic.drone.learn.task import SYN, runs_of_kind, select_runs, synthetic_in
from flymimic.train.config import RunConfig, apply_overrides, from_dict, parse_overrides
from flymimic.train.data import Normaliser
from flymimic.train.multiseed import train_seeds
from flymimic.train.trainer import train

FINETUNE_TARGET = "red_camping_chair"  # the thesis's test target (chapter 5)
# optimiser steps of linear learning-rate warmup in both phases (ours, not the thesis's): Adam's
# first steps at the full rate can turn off every unit of the head's last ReLU layer
WARMUP_STEPS = 50

# the wired cores' settings on the drone task beyond the zoo's (ncps's) defaults, chosen by
# measurement in docs/experiments/drone-cloning.md (model.hparams.KEY=1 restores ncps's):
#   output_scale  their outputs are their motor neurons' states, in about (-1, 1), while the
#                 z-scored labels reach 3-6 std (the recordings' vy, vz); at 3 the outputs
#                 start able to reach all but a few per cent of the label variance
#   time_unit     the LTC's initial time constants are about one unit of the ODE's time and
#                 the task's timespans are seconds at 10 Hz: at 0.1 a unit is one frame, as
#                 in ncps's unit steps, instead of ten
CORE_HPARAMS: dict[str, dict[str, float]] = {
    "ncp": {"output_scale": 3.0, "time_unit": 0.1},
    "sparse_cfc": {"output_scale": 3.0},
}


def core_hparams(model: str, init_from: Path | None = None) -> dict[str, float]:
    """``model``'s :data:`CORE_HPARAMS`; for a run that starts from the weights of
    ``init_from``, those that checkpoint was trained with instead (a checkpoint written without
    one of them was trained at the zoo's default, which then stays)."""
    defaults = dict(CORE_HPARAMS.get(model, {}))
    if init_from is None or not defaults:
        return defaults
    from flymimic.nn.checkpoint import CONFIG_FILE, read_config
    from flymimic.train.checkpoints import trained_checkpoint

    path = trained_checkpoint(init_from)
    if not (path / CONFIG_FILE).is_file():
        return defaults  # the trainer says what is missing
    trained = read_config(path)["hparams"]
    return {k: trained[k] for k in defaults if k in trained}


# Table 4.1: learning rate and its per-epoch decay for each architecture
TABLE_4_1: dict[str, dict[str, float]] = {
    "ncp": {"lr": 2.91e-4, "lr_decay": 0.97},
    "cfc": {"lr": 1.83e-4, "lr_decay": 0.91, "weight_decay": 4.23e-8},
    "sparse_cfc": {"lr": 4.79e-4, "lr_decay": 0.96},
    "ctrnn": {"lr": 2.92e-4, "lr_decay": 0.85},
    "gruode": {"lr": 9.25e-4, "lr_decay": 0.93},
    "ltc": {"lr": 5.06e-4, "lr_decay": 0.85},
    "lstm": {"lr": 2.90e-4, "lr_decay": 0.98},
    "tcn": {"lr": 2.90e-4, "lr_decay": 0.98},
}


@dataclass
class Profile:
    height: int = 144  # Table 4.3
    width: int = 256
    epochs: int = 100  # Table 4.4, initial train epochs
    finetune_epochs: int = 100  # Table 4.4, fine tune epochs
    seeds: int = 5  # "each model was trained 5 times" (Checkpoint Selection)
    batch_size: int = 128  # Table 4.4
    synthetic_per_run: int = 2  # Algorithm 1 sequences per recorded run
    cache: bool = False  # keep resized frames in memory (small collections only)


PROFILES: dict[str, Profile] = {
    "paper": Profile(),
    "quick": Profile(
        height=72, width=128, epochs=3, finetune_epochs=2, seeds=2, batch_size=16, cache=True
    ),
    # the test suite's: seconds, learns nothing
    "tiny": Profile(
        height=64,
        width=96,
        epochs=1,
        finetune_epochs=1,
        seeds=1,
        batch_size=4,
        synthetic_per_run=1,
        cache=True,
    ),
}


def phase_config(
    model: str,
    profile: Profile,
    name: str,
    seed: int,
    options: dict[str, Any],
    epochs: int,
    seeds: int,
    overrides: list[tuple[str, Any]],
    progress: bool,
    init_from: Path | None = None,
    head_from: Path | None = None,
) -> RunConfig:
    """The run configuration of one phase of Algorithm 2 (``head_from``: a trained policy whose
    CNN head this one starts from and keeps frozen). Its learning rate, per-epoch decay and
    weight decay are ``model``'s in :data:`TABLE_4_1` (the run config's defaults for a core
    the table lacks), and a wired core has its :data:`CORE_HPARAMS` (:func:`core_hparams`),
    unless ``overrides`` set them: the overrides are applied last."""
    table = TABLE_4_1.get(model, {})
    hparams: dict[str, Any] = {"head": {"height": profile.height, "width": profile.width}}
    hparams.update(core_hparams(model, init_from))
    start: dict[str, Any] = {}
    if init_from is not None:
        start["init_from"] = str(init_from)
    if head_from is not None:
        start.update(head_from=str(head_from), freeze_head=True)
    data = {
        "name": name,
        "seed": seed,
        "seeds": seeds,
        "model": {"name": model, "hparams": hparams},
        "data": {
            "task": "drone",
            "options": options,
            "train_only_sources": [
                k
                for k in ("synthetic", "onpolicy")
                if k in options or (k == SYN and options.get("synthetic_from_data"))
            ],
            "normalise_inputs": False,  # the CNN head normalises pixels itself (Table 4.3)
            # the data set's own label statistics normalise in the task (as the thesis did)
            "normalise_targets": "label_stats" not in options,
            "batch_size": profile.batch_size,
        },
        "objective": {"name": "drone_mse"},
        "train": {
            "epochs": epochs,
            "select_by": "train",
            "progress": progress,
            "warmup_steps": WARMUP_STEPS,
            **table,
            **start,
        },
    }
    return from_dict(RunConfig, apply_overrides(data, overrides))


def publish_best(
    checkpoint: Path, out: Path, label_stats: dict[str, list[float]] | None = None
) -> None:
    """Copy ``checkpoint`` to ``out/checkpoints/best``, where ``drone fly --policy OUT`` looks
    (through a temporary folder, so a reader never sees half a checkpoint). ``label_stats``:
    the statistics the task normalised the labels with, composed into the copy's
    ``normalisation.json`` (:func:`with_label_stats`) so that its outputs are in m/s and rad/s."""

    def fill(tmp: Path) -> None:
        shutil.copytree(checkpoint, tmp, dirs_exist_ok=True)
        if label_stats is not None:
            norm = with_label_stats(Normaliser.read(tmp), label_stats)
            atomic_write_text(tmp / Normaliser.FILE, norm.to_json(str(tmp / Normaliser.FILE)))

    replace_folder(out / "checkpoints" / "best", fill)


def with_label_stats(norm: Normaliser, label_stats: dict[str, list[float]]) -> Normaliser:
    """The one affine map of the two: labels y were normalised y' = (y - m) / s by the data
    set's statistics (m, s), then by ``norm``'s (m', s') if any, z = (y' - m') / s'; so
    y = z s s' + (m + s m'), i.e. mean m + s m' and std s s'."""
    m, s = (np.asarray(label_stats[k], np.float64) for k in ("means", "stds"))
    m2 = np.asarray(norm.target_mean if norm.target_mean is not None else np.zeros_like(m))
    s2 = np.asarray(norm.target_std if norm.target_std is not None else np.ones_like(s))
    return replace(norm, target_mean=(m + s * m2).tolist(), target_std=(s * s2).tolist())


def synthesize_cached(
    data: Path, out: Path, per_run: int, seed: int, target: str | None, progress: bool = False
) -> Path | None:
    """Algorithm 1 into ``out`` (kept if there already); None when no frame allowed a sequence."""
    if not (out / "summary.json").is_file():
        config = SyntheticConfig()
        synthesize(data, out, per_run, seed, config=config, target=target, progress=progress)
    return out if json.loads((out / "summary.json").read_text())["sequences"] > 0 else None


def resolve_profile(
    profile: str | Profile,
    epochs: int | None = None,
    finetune_epochs: int | None = None,
    seeds: int | None = None,
) -> Profile:
    """A profile by name (or itself), the sizes that are given (not None) in place of its own."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    given = (("epochs", epochs), ("finetune_epochs", finetune_epochs), ("seeds", seeds))
    return replace(prof, **{k: v for k, v in given if v is not None})


@dataclass(frozen=True)
class TrainingSpec:
    """One run of Algorithm 2: a core of the zoo trained on the recordings in ``data``.

    ``synthetic`` / ``synthetic_target``: Algorithm 1 sequences made already (all targets / the
    fine-tuning target), e.g. shared by every architecture of a benchmark; None: made in the run
    folder. ``head_from``: train the core alone on the frozen CNN head of that trained policy
    (both phases). ``closed_loop=False`` leaves Algorithm 1 out of both phases (the thesis's
    ablation: policies trained on the recordings alone, "none of which flew"). ``pretrain=False``:
    the target phase alone, from fresh weights. ``overrides``: dotted keys for both phases.
    ``finetune_runs``: folder globs (relative to ``data``) of the runs the target phase trains on,
    in place of ``target``'s slices (recordings without ``meta.json``); ``reverse_channels``: the
    recordings' frames hold their channels reversed."""

    model: str
    data: Path
    profile: Profile = field(default_factory=lambda: PROFILES["quick"])
    synthetic: Path | None = None
    synthetic_target: Path | None = None
    target: str = FINETUNE_TARGET
    seed: int = 0
    overrides: tuple[str, ...] = ()
    closed_loop: bool = True
    head_from: Path | None = None
    pretrain: bool = True
    progress: bool = True
    finetune_runs: tuple[str, ...] = ()
    reverse_channels: bool = False


def _pretrain_synthetic(spec: TrainingSpec, out: Path) -> Path | None:
    """Step 1: Algorithm 1's sequences of every target, for the first phase (none made where
    the recordings hold the thesis's Algorithm 1 folders already: :func:`synthetic_in`)."""
    if not spec.closed_loop or not spec.pretrain:
        return None
    if spec.synthetic is not None:
        return Path(spec.synthetic)
    if synthetic_in(spec.data):
        return None
    per_run = spec.profile.synthetic_per_run
    return synthesize_cached(spec.data, out / "synthetic", per_run, spec.seed, None, spec.progress)


def _target_synthetic(spec: TrainingSpec, out: Path) -> Path | None:
    """Step 3: fresh sequences of the target only (new offsets: the next seed)."""
    if not spec.closed_loop:
        return None
    if spec.synthetic_target is not None or spec.finetune_runs:
        # with finetune_runs, the synthetic runs those globs select (_synthetic_options)
        return None if spec.synthetic_target is None else Path(spec.synthetic_target)
    folder = out / f"synthetic_{spec.target}"
    per_run = spec.profile.synthetic_per_run
    return synthesize_cached(spec.data, folder, per_run, spec.seed + 1, spec.target, spec.progress)


def frame_options(profile: Profile) -> dict[str, Any]:
    """The drone task's options for the frames a profile trains on."""
    return {"height": profile.height, "width": profile.width, "cache": profile.cache}


def data_options(spec: TrainingSpec, label_stats: dict[str, list[float]] | None) -> dict[str, Any]:
    """The drone task's options for the recordings themselves: their channel order and label
    statistics (none for a data set that has neither: flymimic's own)."""
    return {
        **({"reverse_channels": True} if spec.reverse_channels else {}),
        **({"label_stats": label_stats} if label_stats is not None else {}),
    }


def _synthetic_options(spec: TrainingSpec, phase: str, synthetic: Path | None) -> dict[str, Any]:
    """Where a phase's synthetic runs come from: the folder ``synthetic`` (given or made), and
    the thesis's numbered Algorithm 1 folders among the recordings (:func:`synthetic_in`); in
    the target phase with ``finetune_runs``, those of both that the globs select."""
    if not spec.closed_loop:
        return {}
    in_data = bool(synthetic_in(spec.data))
    if phase == "finetune" and spec.finetune_runs:
        globs = list(spec.finetune_runs)
        given = spec.synthetic_target or spec.synthetic
        if given is not None and not select_runs(runs_of_kind(given, SYN), globs, spec.data):
            given = None
        synthetic = Path(given) if given is not None else None
        in_data = bool(select_runs(synthetic_in(spec.data), globs, spec.data))
    elif phase == "finetune":
        in_data = False  # the target's own sequences (step 3)
    return {
        **({"synthetic": str(synthetic)} if synthetic is not None else {}),
        **({"synthetic_from_data": True} if in_data else {}),
    }


def _phase(
    spec: TrainingSpec,
    out: Path,
    phase: str,
    synthetic: Path | None,
    epochs: int,
    seeds: int,
    init_from: Path | None = None,
    label_stats: dict[str, list[float]] | None = None,
) -> RunConfig:
    """The configuration of one phase: "pretrain" (every run) or "finetune" (the target's slices,
    or the runs ``finetune_runs`` selects), with Algorithm 1's ``synthetic`` sequences when there
    are any."""
    select: dict[str, Any] = {}
    if phase == "finetune":
        select = (
            {"finetune_runs": list(spec.finetune_runs)}
            if spec.finetune_runs
            else {"target": spec.target}
        )
    options = {
        "data": str(spec.data),
        **select,
        **frame_options(spec.profile),
        **_synthetic_options(spec, phase, synthetic),
        **data_options(spec, label_stats),
    }
    pairs = parse_overrides(list(spec.overrides))
    name = f"{out.name}/{phase}"
    return phase_config(
        spec.model,
        spec.profile,
        name,
        spec.seed,
        options,
        epochs,
        seeds,
        pairs,
        spec.progress,
        init_from=init_from,
        head_from=spec.head_from,
    )


def _summary(
    spec: TrainingSpec, first: Any, finetune: dict[str, Any], sources: dict[str, Any]
) -> dict[str, Any]:
    """summary.json: the spec, both phases' figures and ``sources`` (synthetic sets, seconds)."""
    pretrain = None
    if first is not None:
        pretrain = {
            "best_epoch": first.best_epoch,
            **first.best,
            "epochs": first.epochs,
            "steps": first.step,
            "seconds": sources.pop("pretrain_seconds"),
        }
    return {
        "model": spec.model,
        "profile": asdict(spec.profile),
        "target": spec.target,
        "seed": spec.seed,
        "overrides": list(spec.overrides),
        "closed_loop": spec.closed_loop,
        "head_from": str(spec.head_from) if spec.head_from is not None else None,
        "synthetic": sources["synthetic"],
        "synthetic_target": sources["synthetic_target"],
        "synthetic_in_data": sources["synthetic_in_data"],
        "finetune_runs": list(spec.finetune_runs),
        "reverse_channels": spec.reverse_channels,
        "label_stats": sources["label_stats"],
        "pretrain": pretrain,
        "finetune": {k: finetune[k] for k in ("selected_seed", "best", "best_epoch", "seeds")},
        "seconds": sources["seconds"],
    }


def dataset_label_stats(data: Path) -> dict[str, list[float]] | None:
    """The label statistics at ``data/stats/`` ({means, stds}: 4 numbers each), or None."""
    stats = read_label_stats(data, f"--data {data}")
    return None if stats is None else {k: v.tolist() for k, v in stats.items()}


def train_drone_policy(spec: TrainingSpec, out: str | Path) -> dict[str, Any]:
    """Run Algorithm 2 into ``out`` (see the module docstring); returns ``out/summary.json``'s
    dict."""
    out = Path(out)
    if (out / "summary.json").is_file():
        raise FileExistsError(f"{out}: holds a trained policy already; choose another --out")
    stats = dataset_label_stats(spec.data)
    if spec.finetune_runs:
        check_globs(spec.finetune_runs, list_runs(spec.data), spec.data, "finetune_runs")
    elif not runs_of_kind(spec.data, "recorded", spec.target):
        raise ValueError(
            f"--data {spec.data}: no recorded run's meta.json names target {spec.target!r} "
            "(recordings without meta.json, such as the thesis's, name none); say which runs "
            "fine-tune with --finetune-runs GLOB ... or --dataset FILE.json"
        )
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    say = stage_line(time.time() if spec.progress else None)
    prof = spec.profile
    # 1-2: one seed on every run and Algorithm 1's sequences of every target
    syn = _pretrain_synthetic(spec, out)
    first = None
    if spec.pretrain:
        cfg = _phase(spec, out, "pretrain", syn, prof.epochs, 1, label_stats=stats)
        say(f"{spec.model}: first phase on every run, {prof.epochs} epochs (frames load first)")
        first = train(cfg, out / "pretrain")
    t_pretrain = time.perf_counter() - started
    # 3-4: S seeds on the target's slices and its sequences, from the first phase's weights
    syn_t = _target_synthetic(spec, out)
    init = out / "pretrain" if spec.pretrain else None
    cfg = _phase(spec, out, "finetune", syn_t, prof.finetune_epochs, prof.seeds, init, stats)
    say(f"{spec.model}: fine-tuning, {prof.seeds} seed(s) x {prof.finetune_epochs} epochs")
    finetune = train_seeds(cfg, out / "finetune")
    seconds = time.perf_counter() - started
    # step 5: the chosen checkpoint where `drone fly --policy OUT` looks, in m/s and rad/s
    publish_best(out / "finetune" / "checkpoints" / "best", out, stats)
    sources = {
        "synthetic": str(syn) if syn else None,
        "synthetic_target": str(syn_t) if syn_t else None,
        "synthetic_in_data": len(synthetic_in(spec.data)) if spec.closed_loop else 0,
        "label_stats": stats,
        "pretrain_seconds": round(t_pretrain, 1),
        "seconds": round(seconds, 1),
    }
    summary = _summary(spec, first, finetune, sources)
    atomic_write_json(out / "summary.json", summary)
    return summary
