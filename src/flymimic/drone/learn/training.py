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

``pretrain=False`` leaves out steps 1-2: the target phase starts from fresh weights. Measured
on the simulated world (docs/drone.md): a policy pretrained on the long runs copies the drone's
own turning (visible in the frames, and during the searches the best predictor of the label)
and turns past the target in closed loop; policies trained on the chair's slices and
Algorithm 1 alone steered to the chair in most flights, though they did not stop at it.

Both phases warm the learning rate up over their first ``WARMUP_STEPS`` (ours): without it
Adam's first steps killed the CNN head's last ReLU layer in some runs. Cloned policies still did
not succeed in closed loop; ``flymimic drone dagger`` (:mod:`flymimic.drone.learn.dagger`) fine-tunes
one on its own flights labelled by the expert, and those did.

Synthetic sequences are train-only in both phases. Target t is the red camping chair, the
thesis's test target. Learning rate and decay per architecture are Table 4.1's; the cores'
other hyperparameters are the zoo's defaults (Table 4.1 too). Profiles:

    paper   144x256 frames, 100 + 100 epochs, 5 seeds, batch 128 (Tables 4.3, 4.4)
    quick   72x128 frames, 3 + 2 epochs, 2 seeds, batch 16, frames cached in memory: sized so
            that the eight architectures train in well under an hour on 2 cores for a small
            collection (`drone collect --flights 4`); 72x128 leaves the CNN head a 1x5x16
            feature map (61x61 is the least it takes)

Any field of the run configuration can be overridden for both phases with dotted keys
(``train.epochs=5``, ``data.batch_size=8``); ``epochs`` / ``finetune_epochs`` / ``seeds``
are the profile's own.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from flymimic.common.files import copy_folder
from flymimic.drone.learn.synthetic import SyntheticConfig, synthesize
from flymimic.train.config import RunConfig, apply_overrides, from_dict, parse_overrides
from flymimic.train.multiseed import train_seeds
from flymimic.train.trainer import train

FINETUNE_TARGET = "red_camping_chair"  # the thesis's test target (chapter 5)
# optimiser steps of linear learning-rate warmup in both phases (ours, not the thesis's): without
# it, Adam's first steps turned off every unit of the head's last ReLU layer in some runs
WARMUP_STEPS = 50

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
    CNN head this one starts from and keeps frozen)."""
    table = TABLE_4_1.get(model, {})
    hparams: dict[str, Any] = {"head": {"height": profile.height, "width": profile.width}}
    if init_from is not None:
        hparams["init_from"] = str(init_from)
    if head_from is not None:
        hparams.update(head_from=str(head_from), freeze_head=True)
    data = {
        "name": name,
        "seed": seed,
        "seeds": seeds,
        "model": {"name": model, "hparams": hparams},
        "data": {
            "task": "drone",
            "options": options,
            "train_only_sources": [k for k in ("synthetic", "onpolicy") if k in options],
            "normalise_inputs": False,  # the CNN head normalises pixels itself (Table 4.3)
            "normalise_targets": True,
            "batch_size": profile.batch_size,
        },
        "objective": {"name": "drone_mse"},
        "train": {
            "epochs": epochs,
            "select_by": "train",
            "progress": progress,
            "warmup_steps": WARMUP_STEPS,
            **table,
        },
    }
    return from_dict(RunConfig, apply_overrides(data, overrides))


def publish_best(checkpoint: Path, out: Path) -> None:
    """Copy ``checkpoint`` to ``out/checkpoints/best``, where ``drone fly --policy OUT`` looks
    (through a temporary folder, so a reader never sees half a checkpoint)."""
    copy_folder(checkpoint, out / "checkpoints" / "best")


def _synthesize(data: Path, out: Path, per_run: int, seed: int, target: str | None) -> Path | None:
    """Algorithm 1 into ``out`` (kept if there already); None when no frame allowed a sequence."""
    if not (out / "summary.json").is_file():
        synthesize(data, out, per_run=per_run, seed=seed, config=SyntheticConfig(), target=target)
    return out if json.loads((out / "summary.json").read_text())["sequences"] > 0 else None


def train_drone_policy(
    model: str,
    data: str | Path,
    out: str | Path,
    profile: str | Profile = "quick",
    synthetic: str | Path | None = None,
    target: str = FINETUNE_TARGET,
    synthetic_target: str | Path | None = None,
    seed: int = 0,
    overrides: list[str] | None = None,
    epochs: int | None = None,
    finetune_epochs: int | None = None,
    seeds: int | None = None,
    progress: bool = True,
    closed_loop: bool = True,
    head_from: str | Path | None = None,
    pretrain: bool = True,
) -> dict[str, Any]:
    """Run Algorithm 2 into ``out`` (see the module docstring); returns ``out/summary.json``'s dict.

    ``synthetic`` / ``synthetic_target``: Algorithm 1 sequences made already (all targets / the
    fine-tuning target), e.g. shared by every architecture of a benchmark; by default they are
    made in ``out``. ``head_from``: train the core alone on the frozen CNN head of that trained
    policy (both phases). ``closed_loop=False`` leaves Algorithm 1 out of both phases (the thesis's ablation: policies
    trained on the recordings alone, "none of which flew"). ``pretrain=False``: the target phase
    alone, from fresh weights."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    prof = replace(
        prof,
        **{
            k: v
            for k, v in (("epochs", epochs), ("finetune_epochs", finetune_epochs), ("seeds", seeds))
            if v is not None
        },
    )
    data, out = Path(data), Path(out)
    if (out / "summary.json").is_file():
        raise FileExistsError(f"{out}: holds a trained policy already; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    pairs = parse_overrides(list(overrides or []))
    frames = {"height": prof.height, "width": prof.width, "cache": prof.cache}
    started = time.perf_counter()

    # 1-2: all runs + synthetic sequences of every target
    if not closed_loop or not pretrain:
        syn = None
    elif synthetic is not None:
        syn = Path(synthetic)
    else:
        syn = _synthesize(data, out / "synthetic", prof.synthetic_per_run, seed, None)
    options = {"data": str(data), **frames, **({"synthetic": str(syn)} if syn else {})}
    head = Path(head_from) if head_from is not None else None
    first = None
    if pretrain:
        pre = phase_config(
            model,
            prof,
            f"{out.name}/pretrain",
            seed,
            options,
            prof.epochs,
            1,
            pairs,
            progress,
            head_from=head,
        )
        first = train(pre, out / "pretrain")
    t_pretrain = time.perf_counter() - started

    # 3-4: fresh synthetic sequences of the target only; its slices; S seeds from pi
    if not closed_loop:
        syn_t = None
    elif synthetic_target is not None:
        syn_t = Path(synthetic_target)
    else:
        syn_t = _synthesize(
            data, out / f"synthetic_{target}", prof.synthetic_per_run, seed + 1, target
        )
    options = {
        "data": str(data),
        "target": target,
        **frames,
        **({"synthetic": str(syn_t)} if syn_t else {}),
    }
    fine = phase_config(
        model,
        prof,
        f"{out.name}/finetune",
        seed,
        options,
        prof.finetune_epochs,
        prof.seeds,
        pairs,
        progress,
        init_from=out / "pretrain" if pretrain else None,
        head_from=head,
    )
    finetune = train_seeds(fine, out / "finetune")
    seconds = time.perf_counter() - started

    # 5: the chosen checkpoint where `drone fly --policy OUT` looks
    publish_best(out / "finetune" / "checkpoints" / "best", out)
    summary = {
        "model": model,
        "profile": asdict(prof),
        "target": target,
        "seed": seed,
        "overrides": list(overrides or []),
        "closed_loop": closed_loop,
        "head_from": str(head) if head is not None else None,
        "synthetic": str(syn) if syn else None,
        "synthetic_target": str(syn_t) if syn_t else None,
        "pretrain": {
            "best_epoch": first.best_epoch,
            **first.best,
            "epochs": first.epochs,
            "steps": first.step,
            "seconds": round(t_pretrain, 1),
        }
        if first is not None
        else None,
        "finetune": {k: finetune[k] for k in ("selected_seed", "best", "best_epoch", "seeds")},
        "seconds": round(seconds, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
