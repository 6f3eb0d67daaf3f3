"""Train one architecture as the drone benchmark's training stage would, without flying.

Algorithm 2 at a benchmark profile's training settings (``stages.training_spec``: for quick,
240 steps of batch 8 x 32 frames at 72x128, lr 2e-3, the target phase alone, 1 seed), on a
benchmark folder's recordings (``BENCH/data``) and its Algorithm 1 chair sequences
(``BENCH/synthetic_red_camping_chair``, shared, not remade), seed 0; extra dotted overrides
follow the profile's. Prints the target phase's figures (``finetune.best``: the benchmark's
fine-tune loss is its ``train_loss``).

    python bench/cloning_train.py runs/bench26_dagger ncp runs/ncp_s3 model.hparams.output_scale=3
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from flymimic.drone.benchmark.profiles import PROFILES
from flymimic.drone.benchmark.stages import training_spec
from flymimic.drone.learn.training import FINETUNE_TARGET, train_drone_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bench", type=Path, help="a benchmark folder: its data/ and Algorithm 1 set")
    ap.add_argument("model")
    ap.add_argument("out", type=Path)
    ap.add_argument("overrides", nargs="*", help="dotted keys after the profile's")
    ap.add_argument("--profile", default="quick", choices=sorted(PROFILES))
    args = ap.parse_intermixed_args()
    synthetic = args.bench / f"synthetic_{FINETUNE_TARGET}"
    spec = training_spec(PROFILES[args.profile], args.bench / "data", 0, True, None, synthetic)
    spec = replace(spec, model=args.model, overrides=(*spec.overrides, *args.overrides))
    summary = train_drone_policy(replace(spec, progress=True), args.out)
    print(args.model, summary["finetune"]["best"], f"{summary['seconds']} s")


if __name__ == "__main__":
    main()
