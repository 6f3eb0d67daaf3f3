"""How the flights of a benchmark's policies end: outcomes and what the commands did.

For every flight cell under a benchmark's ``flights/<table>/<row>/<env>/flights`` (one JSON per
flight, with per-step ``path`` [t, x, y, z, yaw] and ``commands`` [vx, vy, vz, omega_z]):
outcomes, the closest distance to the target, the forward command over the first 2 s and over
the whole flight, the share of steps with vx < 0.2 m/s, the share of steps with the target in
view and the bearing error (target bearing minus heading) at the end. Prints one line per cell.

    python bench/cloning_flights.py runs/bc_base [runs/other ...]
"""

from __future__ import annotations

import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np


def flight_figures(f: dict) -> dict[str, float]:
    """One flight's figures (see the module docstring)."""
    cmd = np.asarray(f["commands"], dtype=float)
    path = np.asarray(f["path"], dtype=float)
    tx, ty = f["target"][0], f["target"][1]
    early = cmd[path[:, 0] <= 2.0, 0] if len(path) == len(cmd) else cmd[:20, 0]
    x, y, yaw = path[-1, 1], path[-1, 2], path[-1, 4]
    bearing = math.atan2(ty - y, tx - x) - yaw
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return {
        "closest": f["closest_distance"],
        "final_dist": math.hypot(tx - x, ty - y),
        "vx_2s": float(early.mean()) if len(early) else float("nan"),
        "vx_mean": float(cmd[:, 0].mean()),
        "slow": float((cmd[:, 0] < 0.2).mean()),
        "in_view": float(np.mean(f["in_view"])),
        "bearing_end_deg": math.degrees(abs(bearing)),
        "wz_abs": float(np.abs(cmd[:, 3]).mean()),
        "time": f["time"],
    }


def cell_line(cell: Path) -> str:
    flights = [json.loads(p.read_text()) for p in sorted((cell / "flights").glob("*.json"))]
    outcomes = Counter(f["outcome"] for f in flights)
    figs = [flight_figures(f) for f in flights]
    med = {k: float(np.median([g[k] for g in figs])) for k in figs[0]}
    out = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
    return (
        f"{cell}: n={len(flights)} [{out}] median closest {med['closest']:.2f} m, final "
        f"{med['final_dist']:.2f} m; vx first 2 s {med['vx_2s']:.2f}, mean {med['vx_mean']:.2f} "
        f"m/s; vx<0.2 {med['slow']:.0%} of steps; |wz| {med['wz_abs']:.2f} rad/s; target in "
        f"view {med['in_view']:.0%}; end bearing error {med['bearing_end_deg']:.0f} deg; "
        f"time {med['time']:.1f} s"
    )


def main(roots: list[str]) -> None:
    for root in roots:
        for cell in sorted(Path(root).glob("flights/*/*/*")):
            if (cell / "flights").is_dir() and any((cell / "flights").glob("*.json")):
                print(cell_line(cell))


if __name__ == "__main__":
    main(sys.argv[1:])
