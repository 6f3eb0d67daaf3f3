"""What the quick benchmark's fine-tuning set teaches: its label statistics and contradictions.

For one benchmark folder (its ``data/`` recordings and ``synthetic_red_camping_chair/``, the
set the target phase of Algorithm 2 trains on) prints:

- frames of the recorded chair slices and of Algorithm 1's sequences, each source's label mean
  and standard deviation, and the zero-labelled (still) synthetic frames;
- the forward speed the synthetic frames' looming implies (a crop of fraction c of the frame,
  upscaled, shows the target from D c: the apparent distance falls from D c_0 to D c_T over the
  T moving frames) against the labelled one;
- with ``--policy`` (an NCP or Sparse-CfC run folder): the outputs its motor neurons can reach
  (output_b -/+ |output_w| in normalised units, states in (-1, 1); at initialisation
  -/+ output_scale) in m/s and rad/s, and the loss floor that range sets, per channel, as a
  fraction of the training labels' variance.

    python bench/cloning_labels.py runs/bc_base [--data DATA] [--policy runs/bc_base/policies/ncp]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image

CHANNELS = ("vx", "vy", "vz", "omega_z")


def labels(run: Path) -> np.ndarray:
    """[T, 5] (t, vx, vy, vz, omega_z) of one run folder."""
    return np.loadtxt(run / "data_out.csv", delimiter=",", skiprows=1, ndmin=2)


def fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.3f}" for x in v)


def label_report(root: Path, data: Path) -> tuple[np.ndarray, np.ndarray]:
    rec = [labels(p.parent) for p in sorted(data.glob("*/run_*_red_camping_chair/meta.json"))]
    syn_dirs = sorted(p.parent for p in root.glob("synthetic_red_camping_chair/*/*/meta.json"))
    syn = [labels(d) for d in syn_dirs]
    r, s = np.concatenate(rec)[:, 1:], np.concatenate(syn)[:, 1:]
    a = np.concatenate([r, s])
    print(f"recorded chair slices {len(rec)} ({len(r)} frames), synthetic {len(syn)} ({len(s)})")
    for name, x in (("recorded", r), ("synthetic", s), ("both", a)):
        print(f"  {name:9s} mean {fmt(x.mean(0))}  std {fmt(x.std(0))}  ({', '.join(CHANNELS)})")
    zero = int((np.abs(s).sum(1) == 0).sum())
    print(f"  zero-labelled synthetic frames {zero} ({zero / len(a):.0%} of the set)")
    quantiles = fmt(np.quantile(r[:, 0], [0.05, 0.25, 0.5, 0.75, 0.95]))
    print(f"  recorded vx quantiles 5/25/50/75/95 %: {quantiles}")
    implied, labelled, still_law = [], [], []
    for d, lab in zip(syn_dirs, syn, strict=True):
        m = json.loads((d / "meta.json").read_text())
        moving = m["length"] - m["still"]
        dt = float(np.diff(lab[:, 0]).mean())
        crops = np.asarray(json.loads(m["crops"]) if isinstance(m["crops"], str) else m["crops"])
        frame_width = Image.open(next(iter(sorted(d.glob("*.png"))))).width
        # pinhole: a crop of fraction c of the frame, upscaled, shows the target from D c
        shown = m["target_distance"] * (crops[:, 2] - crops[:, 0]) / frame_width
        implied.append((shown[0] - shown[moving - 1]) / (moving * dt))
        labelled.append(lab[:moving, 1].mean())
        # the expert's approach law (mid gains: 0.7 /s, stand-off 1.4 m, cruise 1.9 m/s) where
        # the still frames show the target
        still_law += [float(np.clip(0.7 * (shown[-1] - 1.4), 0, 1.9))] * m["still"]
    ratio = np.asarray(labelled) / np.asarray(implied)
    print(
        f"  synthetic looming implies a median approach of {np.median(implied):.2f} m/s;"
        f" labelled vx median {np.median(labelled):.2f} m/s, "
        f"{np.median(ratio):.1f}x"
    )
    law = np.asarray(still_law)
    print(
        f"  still frames (label 0): the expert's law where they show the target, quantiles "
        f"0/25/50/75/100 %: {fmt(np.quantile(law, [0, 0.25, 0.5, 0.75, 1]))} m/s; a policy that "
        f"follows it pays {(law**2).sum() / len(a) / a[:, 0].var():.3f} of the vx variance there"
    )
    return r, a


def output_range(policy: Path, rec: np.ndarray, both: np.ndarray) -> None:
    from safetensors.torch import load_file

    norm = json.loads((policy / "checkpoints/best/normalisation.json").read_text())
    mean, std = np.asarray(norm["target_mean"]), np.asarray(norm["target_std"])
    w = load_file(str(policy / "checkpoints/best/model.safetensors"))
    config = json.loads((policy / "checkpoints/best/config.json").read_text())
    scale = config["hparams"].get("output_scale", 1.0)
    # the NCP's output map, or the Sparse-CfC's (an ElementwiseAffine readout)
    keys = (
        ("core.output_w", "core.output_b")
        if "core.output_w" in w
        else ("core.readout.weight", "core.readout.bias")
    )
    gain, bias = (w[k].numpy() for k in keys)
    for name, (g, b) in (
        ("at initialisation", (np.full(4, scale), np.zeros(4))),
        ("trained", (gain, bias)),
    ):
        lo, hi = b - np.abs(g), b + np.abs(g)
        reach = ", ".join(
            f"{c} {x:.2f}..{y:.2f}"
            for c, x, y in zip(CHANNELS, lo * std + mean, hi * std + mean, strict=True)
        )
        print(f"{policy} {name}: motor range {reach}")
        for src, x in (("training frames", both), ("recorded frames", rec)):
            z = (x - mean) / std
            floor = ((z - np.clip(z, lo, hi)) ** 2).mean(0)
            print(f"  loss floor on {src}: {fmt(floor)} (mean {floor.mean():.3f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--policy", type=Path)
    ap.add_argument("--data", type=Path, help="the recordings (default: ROOT/data)")
    args = ap.parse_args()
    rec, both = label_report(args.root, args.data or args.root / "data")
    if args.policy is not None:
        output_range(args.policy, rec, both)


if __name__ == "__main__":
    main()
