"""The benchmark's sizes (profiles) and its models: which policy, hyperparameters and
objective each benchmark model name stands for."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from flymimic.flies.eval.evaluate import EvalSettings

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
    srnn_bins: int = 51  # percentile bins per action of the stochastic RNN
    vrnn_hparams: dict[str, Any] = field(default_factory=dict)
    """more VRNNConfig fields for every VRNN variant (e.g. {decoder: mixture})"""
    # training
    train_steps: dict[str, int] = field(
        default_factory=lambda: {"vrnn": 200, "srnn": 400, "cfc": 400}
    )
    batch_size: int = 16
    lr: float = 5e-3
    lr_decay: float = 0.99
    vrnn_objective: str = "rws_smc"
    """the VRNN-PI variants' objective: rws_smc (SMC, resampling when ESS / K < ess_threshold)
    or rws (the paper's: IWAE weights over the whole window, no resampling)"""
    particles: int = 4
    """K of the VRNN objective during training"""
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

    def eval_settings(self) -> EvalSettings:
        """The evaluation of every model (and of the reference fly) on the test split."""
        return EvalSettings(
            seed_steps=self.seed_steps,
            steps=self.steps,
            samples=self.samples,
            arenas=self.eval_arenas,
            best_of_k=self.best_of_k,
            split="test",
            max_windows=self.max_windows,
        )


# 300 dishes: on a few dozen the models overfit and none learns to pull the wings back to
# rest; the mixture decoder brings VRNN-PI closest to the floor (docs/experiments/flies.md).
# VRNN-PI 1,000 steps: what 500 cost before the bound's loop kept only the recurrence
# (docs/experiments/flies-speed.md); the whole run takes about 17 min on 2 idle cores
QUICK = Profile(
    "quick",
    arenas=300,
    train_steps={"vrnn": 1000, "srnn": 2000, "cfc": 3000},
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
        eval_particles=256,
        seed_steps=20,
        steps=51,
        samples=20,
        eval_arenas=3,
        max_windows=12,
        best_of_k=10,
    ),
    "quick": QUICK,
    # quick's data and evaluation, trained longer: VRNN-PI 1.5x quick's steps (3x quick's
    # 500 before the faster bound, when this profile took about 40 min on 2 cores), srnn 2x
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


def _vrnn_objective_options(p: Profile) -> dict[str, Any]:
    """K (and the resampling threshold, which plain ``rws`` ignores) of the VRNN objective."""
    if p.vrnn_objective not in ("rws", "rws_smc"):
        raise ValueError(
            f"profile {p.name}: vrnn_objective must be rws or rws_smc, got {p.vrnn_objective!r}"
        )
    return {"particles": p.particles, "ess_threshold": p.ess_threshold}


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
            {"name": p.vrnn_objective, "options": _vrnn_objective_options(p)},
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
