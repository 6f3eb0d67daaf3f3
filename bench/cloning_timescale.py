"""How fast an NCP's neurons follow their inputs, per frame, and what a lag that slow costs.

- ``--policy`` (NCP run folders): the solver's update per unfold is v <- (cm_t v + rest) /
  den, so a neuron keeps cm_t / den of its state; to the power of the unfolds, per frame.
  Measured over ``--slices`` recorded chair slices of ``BENCH/data``, through each policy's
  own head, at 10 Hz (timespans 0.1 s, divided by the policy's ``time_unit``); printed per
  layer (motor, command, inter) with the time constant -1 / ln(kept) in frames. ``fresh``
  is an untrained NCP (seed 0).
- the labels' lag cost: the training set's labels (recorded chair slices + Algorithm 1's
  sequences, z-scored by their std) passed through first-order low-passes that keep the
  given fractions per frame (one per layer, in turn), as a fraction of the label variance.
  An indication of how slow a layer is for the labels, not a bound (a network can sharpen
  its inputs before a slow layer).
- the range floor: the part of the label variance outside +-s (outputs confined to
  [-s, s], or the best shift of that range), for output scales s.

    python bench/cloning_timescale.py runs/bench26_dagger --policy fresh runs/ncp_s3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from flymimic.drone.data.frames import resize_frames

LAYERS = (("motor", 0, 4), ("command", 4, 16), ("inter", 16, 34))  # the thesis NCP's order
CASCADES = ((0.86,), (0.80, 0.86), (0.26,), (0.17, 0.26))
SCALES = (1, 1.5, 2, 3, 4, 5)


def labels(run: Path) -> np.ndarray:
    return np.loadtxt(
        run / "data_out.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3, 4), ndmin=2
    )


def training_labels(bench: Path) -> list[np.ndarray]:
    runs = sorted(bench.glob("data/*/run_*_red_camping_chair"))
    runs += sorted(p.parent for p in bench.glob("synthetic_red_camping_chair/**/data_out.csv"))
    return [labels(r) for r in runs]


def kept_per_frame(policy: str, bench: Path, slices: int) -> np.ndarray:
    """[34] mean fraction of its state each neuron keeps per frame."""
    from flymimic.drone.policies.learned import load_policy, pixel_policy_model

    if policy == "fresh":
        torch.manual_seed(0)
        model = pixel_policy_model("ncp", 72, 128)
    else:
        model = load_policy(policy).model
    model.eval()
    core, kept = model.core, []
    c = core.config
    with torch.no_grad():
        for run in sorted(bench.glob("data/*/run_*_red_camping_chair"))[:slices]:
            frames = np.stack(
                [np.asarray(Image.open(p).convert("RGB")) for p in sorted(run.glob("*.png"))]
            )
            frames = resize_frames(
                torch.from_numpy(frames), model.head.config.height, model.head.config.width
            )
            p = core._derived_tensors()
            num_s, den_s = core._sensory_terms(
                core.input_w * model.encode(frames[None]) + core.input_b, p
            )
            cm_t = p["cm"] / (0.1 / c.time_unit / c.ode_unfolds)
            v = torch.zeros(1, core.units)
            for t in range(frames.shape[0]):
                for _ in range(c.ode_unfolds):
                    s = torch.sigmoid(core.sigma * (v.unsqueeze(-1) - core.mu))
                    num = cm_t * v + p["a"] + (s * p["we"]).sum(1) + num_s[:, t]
                    den = cm_t + p["gleak"] + (s * p["w"]).sum(1) + den_s[:, t]
                    kept.append((cm_t / den)[0].numpy())
                    v = num / (den + c.epsilon)
    return np.mean(kept, 0) ** c.ode_unfolds


def lag_cost(
    runs: list[np.ndarray], mean: np.ndarray, std: np.ndarray, cascade: tuple
) -> np.ndarray:
    err = []
    for r in runs:
        z = x = (r - mean) / std
        for keep in cascade:
            v, out = x[0].copy(), []
            for row in x:
                v = keep * v + (1 - keep) * row
                out.append(v.copy())
            x = np.array(out)
        err.append((x - z) ** 2)
    return np.concatenate(err).mean(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bench", type=Path, help="a benchmark folder: data/ and its Algorithm 1 set")
    ap.add_argument("--policy", nargs="*", default=[], help="NCP run folders, or fresh")
    ap.add_argument("--slices", type=int, default=4)
    args = ap.parse_args()
    runs = training_labels(args.bench)
    y = np.concatenate(runs)
    mean, std = y.mean(0), y.std(0)
    z = (y - mean) / std
    print(f"{len(y)} training frames; max |z| per channel {np.abs(z).max(0).round(2)}")
    for s in SCALES:
        floor = ((z - np.clip(z, -s, s)) ** 2).mean(0) / z.var(0)
        shifted = min(
            (((z - np.clip(z, b - s, b + s)) ** 2).mean(0) / z.var(0)).mean()
            for b in np.linspace(-s, s, 81)
        )
        print(
            f"range +-{s}: floor {floor.round(3)} mean {floor.mean():.3f} "
            f"(best shift {shifted:.3f})"
        )
    for cascade in CASCADES:
        cost = lag_cost(runs, mean, std, cascade)
        print(f"low-pass keeping {cascade} per frame: {cost.round(3)} mean {cost.mean():.3f}")
    for policy in args.policy:
        kept = kept_per_frame(policy, args.bench, args.slices)
        for name, lo, hi in LAYERS:
            k = kept[lo:hi]
            tau = (-1 / np.log(k)).mean()
            print(
                f"{policy} {name}: keeps {k.mean():.3f} per frame "
                f"({k.min():.3f}-{k.max():.3f}), ~{tau:.1f} frames"
            )


if __name__ == "__main__":
    main()
