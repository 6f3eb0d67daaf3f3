"""Training throughput of every fly policy and objective, in sequences per second.

One training step is what the trainer does (:func:`flymimic.train.trainer.train`): the
objective's terms on a batch, one backward pass per optimiser on its own term (θ and φ apart
for reweighted wake-sleep), gradient clipping, every Adam step. The batch is the ``quick``
benchmark profile's (:mod:`flymimic.flies.benchmark.pipeline`): 16 windows of 200 steps of simulated
reference-fly data (151 perception values -> 9 actions, normalised as the trainer does), the
profile's model sizes and K = 4 particles. Rows:

    vrnn_{gaussian,discrete,mixed} x                VRNN-PI (relaxed_elbo: K = 1)
        {rws, rws_smc, relaxed_iwae, relaxed_elbo}
    srnn / exact_nll                                the paper's baseline
    cfc / gaussian_nll                              a liquid deterministic policy

Every model is timed once per round, in turn (the order reversed on odd rounds), so all see
the same machine load; the figure is the median over ``--repeats`` rounds after warm-up,
and ``vs srnn`` is each row's sequences/s over srnn's in the same run. One torch thread by
default, as ``flymimic flies benchmark`` trains. Writes bench/flies_policies.json.

``--reference`` also times every VRNN row with the step-by-step bound that ``VRNN.bound``
replaced (``reference_bound`` of tests/nn/test_vrnn_bound_parity.py, which holds the two to
the same numbers), in the same rounds; ``speedup`` is its step time over the row's.

    python bench/flies_policies.py [--repeats 7] [--models vrnn_mixed:rws_smc srnn] [--reference]
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import platform
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from timing import interleaved_medians  # bench/timing.py

from flymimic.flies.benchmark.profiles import PROFILES, model_spec
from flymimic.nn import build_any
from flymimic.train.objectives import make_objective
from flymimic.train.trainer import optimiser_groups

LATENTS = ("gaussian", "discrete", "mixed")
VRNN_OBJECTIVES = ("rws", "rws_smc", "relaxed_iwae", "relaxed_elbo")
ROWS = (
    *(f"vrnn_{z}:{o}" for z in LATENTS for o in VRNN_OBJECTIVES),
    "srnn:exact_nll",
    "cfc:gaussian_nll",
)
PEER = "srnn:exact_nll"
REFERENCE = " (step by step)"


def training_batch(profile, seed: int = 0) -> dict[str, torch.Tensor]:
    """One batch of ``profile.batch_size`` normalised training windows of simulated flies."""
    from flymimic.flies.data.dataset import sequences_from_recording, write_dataset
    from flymimic.flies.data.task import flies_task
    from flymimic.flies.reference.simulate import simulate
    from flymimic.train.data import Normaliser, WindowDataset, make_loader

    w, b = profile.window, profile.batch_size
    # two flies per dish and one window each, but the dataset balances fly identities and
    # may drop some: simulate twice the dishes needed
    rec = simulate(b, w + 1, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flies.h5"
        write_dataset(
            path,
            sequences_from_recording(rec),
            rec.meta,
            window=w,
            fractions=(1.0, 0.0, 0.0),
            seed=seed,
        )
        episodes = flies_task(str(path), "train").sources["demonstrations"]
    norm = Normaliser.fit(episodes, inputs=False, targets=True)
    dataset = WindowDataset(episodes, w, w, 1, "pad", norm)
    batch = next(iter(make_loader(dataset, b, shuffle=False)))
    if batch["inputs"].shape[0] < b:
        raise RuntimeError(f"simulated {batch['inputs'].shape[0]} windows, need {b}")
    return batch


def train_step(row: str, profile, batch: dict[str, torch.Tensor]) -> Callable[[], None]:
    """A closure taking one training step of ``row`` ("model:objective") on ``batch``."""
    from flymimic.nn.stochastic_rnn import percentile_edges

    name, objective_name = row.split(":")
    model_name, hparams, spec = model_spec(name, profile)
    options = spec.get("options", {}) if spec["name"] == objective_name else {}
    if objective_name in ("rws", "rws_smc", "relaxed_iwae"):
        options = {"particles": profile.particles, **options}
    if objective_name in ("rws", "rws_smc"):
        options.setdefault("ess_threshold", profile.ess_threshold)
    objective = make_objective(objective_name, **options)
    if model_name == "srnn":
        hparams["bin_edges"] = percentile_edges(batch["targets"].numpy(), profile.srnn_bins)
    torch.manual_seed(0)
    model = build_any(
        model_name,
        batch["inputs"].shape[-1],
        objective.output_size(batch["targets"].shape[-1]),
        **hparams,
    )
    model.train()
    groups = list(optimiser_groups(objective, model).values())
    optimisers = [torch.optim.Adam(params, lr=profile.lr) for params, _ in groups]

    def step() -> None:
        for opt in optimisers:
            opt.zero_grad(set_to_none=True)
        terms = objective(model, batch)
        for i, (params, term) in enumerate(groups):
            terms[term].backward(inputs=params, retain_graph=i < len(groups) - 1)
        for params, _ in groups:
            torch.nn.utils.clip_grad_norm_(params, 10.0)
        for opt in optimisers:
            opt.step()

    step.parameters = sum(p.numel() for p in model.parameters())  # type: ignore[attr-defined]
    step.model = model  # type: ignore[attr-defined]
    return step


def reference_bound():
    """The step-by-step VRNN bound of the parity test, with ``VRNN.bound``'s signature."""
    path = Path(__file__).parents[1] / "tests" / "nn" / "test_vrnn_bound_parity.py"
    spec = importlib.util.spec_from_file_location("vrnn_bound_parity", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]

    def bound(model, x, y, particles=8, resample="never", ess_threshold=0.5, mask=None, **kw):
        if kw.pop("timespans", None) is not None or kw.pop("state", None) is not None:
            raise ValueError("the step-by-step reference takes no timespans or state")
        return module.reference_bound(model, x, y, particles, resample, ess_threshold, mask, **kw)

    return bound


def with_reference_bound(step: Callable[[], None], model) -> Callable[[], None]:
    """``step`` with ``model.bound`` the step-by-step reference."""
    model.bound = functools.partial(reference_bound(), model)
    return step


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument(
        "--models",
        nargs="*",
        default=list(ROWS),
        help=f"rows as model:objective; default all: {' '.join(ROWS)}",
    )
    parser.add_argument(
        "--profile",
        default="quick",
        choices=sorted(PROFILES),
        help="benchmark profile whose window, batch and sizes are used",
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--reference",
        action="store_true",
        help="also time every VRNN row with the step-by-step bound it replaced",
    )
    parser.add_argument("--out", default=str(Path(__file__).with_suffix(".json")))
    return parser.parse_args()


def _print_table(profile, results: list[dict], repeats: int) -> None:
    print(
        f"profile {profile.name}: B={profile.batch_size} T={profile.window} "
        f"K={profile.particles} hidden={profile.hidden}, {torch.get_num_threads()} thread(s), "
        f"torch {torch.__version__}; median of {repeats}"
    )
    print(
        f"{'model':<14} {'objective':<13} {'params':>7} {'step ms':>8} {'seq/s':>7} {'vs srnn':>8}"
        + ("  step-by-step ms  speedup" if any("speedup" in r for r in results) else "")
    )
    for r in results:
        line = (
            f"{r['model']:<14} {r['objective']:<13} {r['parameters']:>7,} "
            f"{r['step_ms']:>8.0f} {r['sequences_per_s']:>7.1f} {r['vs_srnn']:>7.2f}x"
        )
        if "speedup" in r:
            line += f"  {r['reference_step_ms']:>15.0f}  {r['speedup']:>6.2f}x"
        print(line)


def main() -> None:
    args = _arguments()
    torch.set_num_threads(args.threads)
    profile = PROFILES[args.profile]
    rows = list(dict.fromkeys([*args.models, PEER]))  # srnn is the peer of every row
    batch = training_batch(profile)
    steps = {r: train_step(r, profile, batch) for r in rows}
    if args.reference:
        for r in [r for r in rows if r.startswith("vrnn")]:
            reference = train_step(r, profile, batch)
            steps[r + REFERENCE] = with_reference_bound(reference, reference.model)
    seconds = interleaved_medians(steps, args.repeats)
    b = profile.batch_size
    results = []
    for r in rows:
        name, objective = r.split(":")
        rate = b / seconds[r]
        results.append(
            {
                "model": name,
                "objective": objective,
                "parameters": steps[r].parameters,  # type: ignore[attr-defined]
                "step_ms": 1000 * seconds[r],
                "sequences_per_s": rate,
                "vs_srnn": rate / (b / seconds[PEER]),
            }
        )
        if r + REFERENCE in seconds:
            results[-1]["reference_step_ms"] = 1000 * seconds[r + REFERENCE]
            results[-1]["speedup"] = seconds[r + REFERENCE] / seconds[r]
    _print_table(profile, results, args.repeats)
    meta = {
        "profile": profile.name,
        "batch": b,
        "window": profile.window,
        "particles": profile.particles,
        "hidden": profile.hidden,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "machine": platform.machine(),
        "processor": platform.processor(),
        "repeats": args.repeats,
        "peer": PEER,
        "reference": "step-by-step VRNN bound" if args.reference else None,
    }
    Path(args.out).write_text(json.dumps({"meta": meta, "rows": results}, indent=2))


if __name__ == "__main__":
    main()
