"""The benchmark's sizes, its rows and columns, and the thesis's numbers to compare against.

A :class:`BenchmarkProfile` is everything a benchmark run is sized by; it is written whole under
``config.profile`` of metrics.json, so a report states what it measured. ``archs`` are Table
5.1's rows (with LTC), ``envs`` its four environments, ``range_distances`` Table 5.2's starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from flymimic.common.checks import at_least, more_than
from flymimic.common.flags import MAY_BE_EMPTY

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
    collect_flights: int = field(default=100, metadata=at_least(1))
    """long runs of expert demonstrations (the thesis: ~100)"""
    train: str = "paper"
    """a profile of flymimic.drone.learn.training (tiny, quick, paper)"""
    train_overrides: list[str] = field(default_factory=list)
    """dotted run-config overrides of the training, e.g. data.batch_size=8; without train.lr,
    train.lr_decay or train.weight_decay each core trains at its own Table 4.1 value
    (learn.training.TABLE_4_1), with one of them every core trains at that value"""
    epochs: int | None = field(default=None, metadata=at_least(1))
    """first-phase epochs (null: the training profile's)"""
    finetune_epochs: int | None = field(default=None, metadata=at_least(1))
    """fine-tuning epochs (null: the training profile's)"""
    seeds: int | None = field(default=None, metadata=at_least(1))
    """fine-tuning seeds, lowest training loss kept (null: the training profile's)"""
    head_epochs: int | None = field(default=None, metadata=at_least(1))
    """the shared head's own first-phase epochs (null: epochs)"""
    head_finetune_epochs: int | None = field(default=None, metadata=at_least(1))
    """the shared head's own fine-tuning epochs (null: finetune_epochs)"""
    head_overrides: list[str] = field(default_factory=list)
    """after train_overrides, for the shared head"""
    pretrain: bool = True
    """Algorithm 2's first phase on all runs (no: the target phase alone)"""
    labels: Literal["imu", "command"] = "imu"
    """the collection's labels (drone collect --labels); DAgger needs command"""
    dagger_rounds: int = field(default=0, metadata=at_least(0))
    """0: the thesis (behaviour cloning alone); else DAgger rounds after Algorithm 2 (ours)"""
    dagger_flights: int = field(default=30, metadata=at_least(1))
    """expert-labelled flights of the policy per round"""
    dagger_steps: int = field(default=200, metadata=at_least(1))
    """fine-tuning optimiser steps per round"""
    dagger_lr: float | None = field(default=None, metadata=more_than(0))
    """DAgger's fine-tuning learning rate (null: the policy's training one)"""
    train_env: str = "training_woods"
    """where the demonstrations are collected and DAgger flies (preset or .yaml)"""
    shared_head: str | None = None
    """null: every architecture trains its own CNN head end to end (the thesis). A zoo name: a
    policy with that core is trained end to end once (with and once without Algorithm 1), and
    every architecture trains its core on that policy's frozen head, which costs a third as much"""
    archs: tuple[str, ...] = ARCHS
    """Table 5.1's rows"""
    no_synthetic_archs: tuple[str, ...] = field(default=ARCHS, metadata=MAY_BE_EMPTY)
    """the architectures also trained without Algorithm 1 (the ablation; the flag alone: none)"""
    envs: tuple[str, ...] = ENVIRONMENTS
    """Table 5.1's environments"""
    flights: int = field(default=20, metadata=at_least(1))
    """flights per cell of Table 5.1 (the thesis: 20)"""
    range_env: str = "training_woods"
    """the range test's environment"""
    range_distances: tuple[float, ...] = field(
        default=(10.0, 20.0, 30.0, 45.0), metadata=more_than(0)
    )
    """the range test's start distances in m (Table 5.2)"""
    range_flights: int = field(default=5, metadata=at_least(1))
    """flights per start distance (Table 5.2: 5)"""
    stress_source: Literal["own", "pooled", "expert"] = "pooled"
    """the stress test's sequences: pooled (the thesis code: one set of closed-loop flights,
    flown in turn by the policies, every policy perturbed on all, so all see the same
    images), own (each policy perturbed on its own flights) or expert (the first recorded
    chair slices of the training data)"""
    stress_envs: tuple[str, ...] = ("training_woods", "urban_patio")
    """where the stress test's flights are flown (Figure 5-1: the training woods and urban)"""
    stress_flights: int = field(default=5, metadata=at_least(1))
    """stress test flights per environment (Figure 5-1: 5 + 5); expert: the chair slices"""
    stress_repeats: int = field(default=10, metadata=at_least(1))
    """draws per perturbation and severity (Figure 5-1: 10 runs)"""
    saliency_steps: int = field(default=40, metadata=at_least(1))
    """frames of the expert sequence per environment"""
    openloop_flights: int = field(default=6, metadata=at_least(1))
    """expert protocol flights the open-loop agreement is measured on"""
    openloop_seconds: float = field(default=8.0, metadata=more_than(0))
    """their first seconds (the approach, where the policies fail)"""
    videos: int = field(default=1, metadata=at_least(0))
    """flight videos per environment of the best architecture"""
    workers: int | None = field(default=None, metadata=at_least(1))
    """flights at once, one worker process (or Ray task) and torch thread each (null: one per
    CPU, of this machine or of the Ray cluster)"""
    train_workers: int | None = field(default=None, metadata=at_least(1))
    """architectures trained (and DAgger-ed) at once, one torch thread each (null: one per
    CPU, of this machine or of the Ray cluster)"""


PROFILES: dict[str, BenchmarkProfile] = {
    "paper": BenchmarkProfile("paper"),
    # every architecture end to end on the chair's slices + Algorithm 1 (no pretraining: the
    # long runs teach copying the drone's own turning, learn.training), then 4 rounds of DAgger
    # to correct the cloned policies on their own flights. train.lr=2e-3 trains every core at
    # one rate (each keeps its Table 4.1 decay); at Table 4.1's rates instead, give the list
    # without it: --train-overrides data.window=32 data.batch_size=8 train.steps=240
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
        stress_flights=5,
        stress_repeats=10,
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
        stress_flights=1,
        stress_repeats=2,
        saliency_steps=3,
        openloop_flights=3,
        openloop_seconds=1.0,
        videos=0,
        workers=1,
        train_workers=1,
    ),
}


def with_archs(p: BenchmarkProfile, archs: list[str] | None) -> BenchmarkProfile:
    """``p`` limited to ``archs`` (None or empty: all of ``p``'s); unknown names are refused."""
    if not archs:
        return p
    unknown = sorted(set(archs) - set(ARCHS))
    if unknown:
        raise ValueError(f"unknown architectures {unknown}; choose from {', '.join(ARCHS)}")
    return replace(
        p,
        archs=tuple(archs),
        no_synthetic_archs=tuple(a for a in archs if a in p.no_synthetic_archs),
    )
