"""Writing matplotlib figures: the one way every picture of either task reaches disk."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def save_figure(fig: Any, out: str | Path, tight: bool = True, dpi: float | None = None) -> Path:
    """Lay out (optionally), write ``fig`` to ``out`` (parent folders made), close it."""
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)  # None: matplotlib's default (100)
    plt.close(fig)
    return out
