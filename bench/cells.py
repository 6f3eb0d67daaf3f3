"""Speed of every sequence model against its peer in the same run (ncps.torch, torch.nn.LSTM).

Forward + backward on batch 32 x sequence 64 x input 128 at the thesis sizes (Table 4.1),
and single-step closed-loop inference at batch 1, with torch.set_num_threads(2); the median
of repeats after warm-up, ours and the peer timed in alternation so that both see the same
machine load. Peers get the same weights (``from_ncps``) and the script checks that their
outputs agree. Writes bench/cells.json and prints a table with the ratios.

    python bench/cells.py [--repeats 7] [--models ncp cfc]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch

from flymimic.nn import available, build, from_ncps

BATCH, STEPS, INPUT, OUTPUT = 32, 64, 128, 4


def ncps_peer(name: str):
    """The ncps module with the thesis configuration of `name`, or None."""
    try:
        from ncps.torch import LTC, CfC
        from ncps.wirings import NCP, FullyConnected
    except ImportError:
        return None
    thesis_ncp = lambda: NCP(18, 12, OUTPUT, 6, 4, 4, 6, seed=22224)  # noqa: E731
    if name == "ltc":
        return LTC(INPUT, FullyConnected(69, OUTPUT))
    if name == "ncp":
        return LTC(INPUT, thesis_ncp())
    if name == "cfc":
        return CfC(
            INPUT,
            193,
            proj_size=OUTPUT,
            activation="silu",
            backbone_units=147,
            backbone_layers=2,
            backbone_dropout=0.1,
        )
    if name == "sparse_cfc":
        return CfC(INPUT, thesis_ncp())
    return None


class LSTMWithReadout(torch.nn.Module):
    """torch.nn.LSTM + a linear readout: the plain-PyTorch peer of flymimic's `lstm`."""

    def __init__(self):
        super().__init__()
        self.lstm = torch.nn.LSTM(INPUT, 193, batch_first=True)
        self.readout = torch.nn.Linear(193, OUTPUT)

    def forward(self, x, state=None):
        y, state = self.lstm(x, state)
        return self.readout(y), state


def interleaved_medians(first, second, repeats: int, warmup: int = 2) -> tuple[float, float]:
    """Median seconds of two callables timed in alternation, so both see the same load."""
    for _ in range(warmup):
        first()
        if second is not None:
            second()
    times_a, times_b = [], []
    for i in range(repeats):
        pair = [(first, times_a), (second, times_b)]
        for fn, times in pair if i % 2 == 0 else pair[::-1]:
            if fn is None:
                continue
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    return statistics.median(times_a), statistics.median(times_b) if times_b else float("nan")


def train_step(module, x):
    def run():
        module.zero_grad(set_to_none=True)
        y = module(x)[0]
        y.square().mean().backward()

    return run


def inference_step(module, x_t, state, ncps_style: bool):
    @torch.no_grad()
    def run():
        if ncps_style:  # ncps modules have no step(): one-step sequences
            module(x_t.unsqueeze(1), state)
        else:
            module.step(x_t, state)

    return run


def measure(name: str, repeats: int) -> dict:
    torch.manual_seed(0)
    peer = ncps_peer(name)
    if peer is not None:
        ours = from_ncps(peer)
        peer_name = f"ncps.torch.{type(peer).__name__}"
    else:
        ours = build(name, INPUT, OUTPUT)
        peer = LSTMWithReadout() if name == "lstm" else None
        peer_name = "torch.nn.LSTM + Linear" if peer is not None else None
    x = torch.randn(BATCH, STEPS, INPUT)
    row = {"model": name, "peer": peer_name}
    if peer is not None and peer_name.startswith("ncps"):
        peer.eval(), ours.eval()
        with torch.no_grad():
            row["max_abs_output_diff"] = float((peer(x)[0] - ours(x)[0]).abs().max())
    ours.train()
    if peer is not None:
        peer.train()
    a, b = interleaved_medians(
        train_step(ours, x), train_step(peer, x) if peer is not None else None, repeats
    )
    row["train_ms"], row["peer_train_ms"] = 1000 * a, 1000 * b
    ours.eval()
    x_t = torch.randn(1, INPUT)
    peer_step = None
    if peer is not None:
        peer.eval()
        if peer_name.startswith("ncps"):
            peer_step = inference_step(peer, x_t, torch.zeros(1, peer.state_size), True)
        else:
            h0 = (torch.zeros(1, 1, 193), torch.zeros(1, 1, 193))
            peer_step = inference_step(peer, x_t, h0, True)
    a, b = interleaved_medians(
        inference_step(ours, x_t, ours.initial_state(1), False), peer_step, 20 * repeats
    )
    row["step_ms"], row["peer_step_ms"] = 1000 * a, 1000 * b
    if peer is None:
        del row["peer_train_ms"], row["peer_step_ms"]
    else:
        row["train_speedup"] = row["peer_train_ms"] / row["train_ms"]
        row["step_speedup"] = row["peer_step_ms"] / row["step_ms"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--models", nargs="*", default=available())
    parser.add_argument("--out", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    torch.set_num_threads(2)
    rows = [measure(name, args.repeats) for name in args.models]
    print(
        f"B={BATCH} T={STEPS} I={INPUT}, thesis sizes, {torch.get_num_threads()} threads, "
        f"torch {torch.__version__}; median of {args.repeats}"
    )
    print(
        f"{'model':<11} {'train ms':>9} {'peer ms':>9} {'speedup':>8} {'step ms':>8} "
        f"{'peer step':>9} {'speedup':>8}  peer (max |dy|)"
    )
    for r in rows:

        def f(key, fmt, r=r):
            return format(r[key], fmt) if key in r else "-"

        diff = f" ({r['max_abs_output_diff']:.1e})" if "max_abs_output_diff" in r else ""
        print(
            f"{r['model']:<11} {f('train_ms', '9.1f')} {f('peer_train_ms', '9.1f'):>9} "
            f"{f('train_speedup', '7.2f'):>7}x {f('step_ms', '8.3f')} "
            f"{f('peer_step_ms', '9.3f'):>9} "
            f"{f('step_speedup', '7.2f'):>7}x  {r['peer'] or '-'}{diff}"
        )
    meta = {
        "batch": BATCH,
        "steps": STEPS,
        "input": INPUT,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "machine": platform.machine(),
        "processor": platform.processor(),
        "repeats": args.repeats,
    }
    Path(args.out).write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
