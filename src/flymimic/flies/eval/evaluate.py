"""The evaluation of one actor on a dataset's held-out split: the pipeline that both
``flymimic flies evaluate`` and the benchmark run.

From one set of closed-loop continuations (``samples`` of each of ``arenas`` seed sequences,
:mod:`~flymimic.flies.eval.continuation`): the Table 1 histogram L1 of their sampled part
(:mod:`~flymimic.flies.eval.histograms`; ``table1`` picks flymimic's protocol or the paper's);
the held-out NLL per step and its gap to the reference fly's floor, and for a latent-variable
model the particle count K of its estimate and the estimate at 4K on the first
``convergence_windows`` windows (:mod:`~flymimic.flies.eval.likelihood`); HDR coverage, KDE
log score, best-of-K displacement, energy score and CRPS per horizon, and how many forecasts
collapsed (:mod:`~flymimic.flies.eval.calibration`); and Figures 3, 4 and 5
(:mod:`~flymimic.flies.eval.figures`).

Every model is judged with the same seed: the continuations draw from one generator seeded by
``seed`` and the particle estimates from another, so two actors see the same seed sequences.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from flymimic.common.files import atomic_write_json
from flymimic.flies.data.dataset import Sequence, read_dataset, read_windows
from flymimic.flies.eval import calibration as cal
from flymimic.flies.eval import figures
from flymimic.flies.eval.continuation import Continuation, continue_sequences
from flymimic.flies.eval.histograms import BIN_SIZES, histogram_distances, paper_table1
from flymimic.flies.eval.likelihood import (
    floor_gap,
    log_likelihoods,
    nll_summary,
    particle_convergence,
)
from flymimic.flies.policies.actor import Actor
from flymimic.flies.policies.reference import reference_actor
from flymimic.flies.world.arena import Arena


@dataclass(frozen=True)
class EvalSettings:
    """How much of the held-out data one evaluation uses and how many continuations it draws."""

    seed_steps: int = 50
    steps: int = 200
    samples: int = 8
    arenas: int = 8
    best_of_k: int = 20
    split: str = "test"
    max_windows: int | None = None
    table1: Literal["ours", "paper"] = "ours"
    """Table 1's protocol (:mod:`~flymimic.flies.eval.histograms`): ``ours``, ten features
    against the held-out split, angles in degrees; ``paper``, the paper's six features against
    the training split in the data's units, bin size 1"""
    convergence_windows: int = 32
    """the first this many windows get the particle estimate at 4K beside the one at K"""

    def __post_init__(self) -> None:
        if self.best_of_k < 1:
            raise ValueError(f"--best-of-k: must be at least 1, got {self.best_of_k}")
        if self.table1 not in ("ours", "paper"):
            raise ValueError(f"--table1: expected ours or paper, got {self.table1!r}")
        if self.convergence_windows < 1:
            raise ValueError(
                f"--convergence-windows: must be at least 1, got {self.convergence_windows}"
            )


@dataclass
class HeldOut:
    """The split an evaluation judges on: its sequences, its windows and their clipped steps;
    the training split's sequences beside them (the paper's Table 1 compares with those)."""

    sequences: list[Sequence]
    windows: np.ndarray
    clipped: np.ndarray
    meta: dict[str, Any]
    training_tracks: list[np.ndarray] = field(default_factory=list)
    """the training split's tracks [F, T+1, 9], one array per sequence"""

    @property
    def arena(self) -> Arena:
        return Arena.from_meta(self.meta)

    @property
    def radii(self) -> list[float]:
        """Each held-out sequence's dish radius (the file's dish for one without its own)."""
        return [(s.arena or self.arena).radius for s in self.sequences]

    @property
    def vision(self) -> str:
        return str(self.meta.get("vision", "inverse"))

    @property
    def tracks(self) -> list[np.ndarray]:
        """Every held-out sequence's tracks [F, T+1, 9], one array each (never joined end to
        end, which would make a speed of the jump from one dish to the next): what rollouts
        are compared to."""
        return [s.state for s in self.sequences]


def held_out(path: str | Path, split: str = "test") -> tuple[list, np.ndarray, np.ndarray, dict]:
    """(sequences of the split's arenas, windows, clipped, meta) of a dataset file; an empty
    split falls back to val, then train (small files)."""
    return _held_out(path, split, *read_dataset(path))


def _held_out(
    path: str | Path, split: str, seqs: list[Sequence], meta: dict[str, Any]
) -> tuple[list, np.ndarray, np.ndarray, dict]:
    """:func:`held_out` of the file's sequences ``seqs`` and ``meta``, already read."""
    order = [split] + [s for s in ("test", "val", "train") if s != split]
    for name in order:
        windows, _, clipped = read_windows(path, name)
        arenas = set(meta.get("splits", {}).get(name, []))
        chosen = [s for s in seqs if s.arena_id in arenas]
        if len(windows) and chosen:
            meta = {**meta, "evaluated_split": name}
            return chosen, windows, clipped, meta
    raise ValueError(f"{path}: no split with windows")


def load_held_out(path: str | Path, split: str = "test", max_windows: int | None = None) -> HeldOut:
    """:func:`held_out` as a :class:`HeldOut`, its windows cut to the first ``max_windows``."""
    all_seqs, file_meta = read_dataset(path)
    seqs, windows, clipped, meta = _held_out(path, split, all_seqs, file_meta)
    if max_windows is not None:
        windows, clipped = windows[:max_windows], clipped[:max_windows]
    train = set(meta.get("splits", {}).get("train", []))
    training = [s.state for s in all_seqs if s.arena_id in train]
    return HeldOut(seqs, windows, clipped, meta, training)


def floor(held: HeldOut) -> tuple[np.ndarray | None, dict[str, Any]]:
    """(the reference fly's log p of every held-out window, or None for real data; the floor's
    NLL per step and standard error as metrics.json records them)."""
    reference = reference_actor(held.meta)
    if reference is None:
        return None, {"floor_nll_per_step": None}
    floor_lp, n = log_likelihoods(reference, held.windows, held.clipped)
    nll, se = nll_summary(floor_lp, n)
    return floor_lp, {"floor_nll_per_step": nll, "floor_stderr": se}


def continuations(actor: Actor, held: HeldOut, settings: EvalSettings, seed: int) -> Continuation:
    """``settings.samples`` continuations of each of the first ``settings.arenas`` held-out
    sequences, seeded with their first ``settings.seed_steps``."""
    return continue_sequences(
        actor,
        held.sequences[: settings.arenas],
        settings.seed_steps,
        settings.steps,
        settings.samples,
        seed,
        held.arena,
        held.vision,
    )


def table1(
    rollouts: np.ndarray, held: HeldOut, protocol: str, radii: list[float] | None = None
) -> dict[str, float]:
    """Table 1 of ``rollouts`` [A, ..., F, T+1, 9] (seed sequence a in a dish of radius
    ``radii[a]``, default the file's dish) by ``protocol``: ``ours`` against the held-out
    tracks, each in its own dish, ``paper`` against the training split's (empty when the file
    has none)."""
    if protocol == "paper":
        return paper_table1(rollouts, held.training_tracks) if held.training_tracks else {}
    model_radii = held.arena.radius if radii is None else radii
    return histogram_distances(rollouts, held.tracks, model_radii, truth_radius=held.radii)


def score(
    actor: Actor,
    held: HeldOut,
    c: Continuation,
    settings: EvalSettings,
    seed: int,
    floor_lp: np.ndarray | None,
) -> dict[str, Any]:
    """The metrics of one actor from its continuations ``c`` and the held-out windows."""
    rollouts = c.state[:, :, :, settings.seed_steps :]  # sampled part, from the last seed state
    m: dict[str, Any] = {"hist_l1": table1(rollouts, held, settings.table1, c.radii)}
    m["table1"] = settings.table1
    m.update(likelihood_metrics(actor, held, settings, seed, floor_lp))
    m["coverage"] = cal.calibration(c)
    m["collapsed_forecasts"] = cal.collapsed_counts(c)
    m["kde_log_score"] = cal.kde_log_score(c)
    m["best_of_k_displacement"] = cal.best_of_k_displacement(
        c, min(settings.best_of_k, settings.samples)
    )
    m["energy_score"] = cal.energy_score(c)
    m["crps"] = cal.crps(c)
    return m


def likelihood_metrics(
    actor: Actor, held: HeldOut, settings: EvalSettings, seed: int, floor_lp: np.ndarray | None
) -> dict[str, Any]:
    """Held-out NLL per step with its standard error and gap to the floor; for a particle
    estimate also K, the ESS and the convergence check at 4K (``convergence``)."""
    log_p, n = log_likelihoods(actor, held.windows, held.clipped, seed=seed)
    m: dict[str, Any] = {}
    m["nll_per_step"], m["nll_stderr"] = nll_summary(log_p, n)
    m["likelihood"] = "exact" if actor.exact else "particle estimate (SMC)"
    if not actor.exact:
        m["eval_particles"] = getattr(actor, "particles", None)
        m["eval_ess"] = getattr(actor, "last_ess", None)
        m["convergence"] = particle_convergence(
            actor, held.windows, held.clipped, log_p, settings.convergence_windows, seed + 1
        )
    if floor_lp is not None:
        m.update(floor_gap(log_p, floor_lp, n))
    return m


def draw(held: HeldOut, c: Continuation, seed_steps: int, folder: Path, prefix: str, label: str):
    """Figures 3, 4 and 5 of actor ``label``: ``folder/{prefix}{continuation,histograms,
    kde}.png``."""
    rollouts = c.state[:, :, :, seed_steps:]
    name = lambda figure: folder / f"{prefix}{figure}"  # noqa: E731
    figures.draw_histograms(
        rollouts, held.tracks, c.radii, name("histograms.png"), label, truth_radius=held.radii
    )
    c.meta["policy"] = label
    figures.draw_continuation(c, name("continuation.png"))
    figures.draw_kde_heatmaps(c, name("kde.png"))


def evaluate_actor(
    actor: Actor,
    held: HeldOut,
    settings: EvalSettings,
    seed: int,
    folder: Path,
    label: str,
    floor_lp: np.ndarray | None,
    prefix: str = "",
) -> tuple[dict[str, Any], Continuation]:
    """Continue ``settings.arenas`` seed sequences, score and draw them into ``folder`` (file
    names start with ``prefix``); (metrics, continuation)."""
    c = continuations(actor, held, settings, seed)
    m = score(actor, held, c, settings, seed, floor_lp)
    draw(held, c, settings.seed_steps, folder, prefix, label)
    return m, c


def evaluate(
    actor: Actor, data: str | Path, out: str | Path, settings: EvalSettings, seed: int = 0
) -> dict[str, Any]:
    """``flymimic flies evaluate``: one actor on a dataset file; writes ``metrics.json`` and the
    figures under ``out``; returns the metrics (the benchmark's keys, one model)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    held = load_held_out(data, settings.split, settings.max_windows)
    floor_lp, result = floor(held)
    model, _ = evaluate_actor(actor, held, settings, seed, out, actor.name, floor_lp)
    result = {"models": {actor.name: model}, **result}
    result["config"] = {
        "data": str(data),
        "split": held.meta["evaluated_split"],
        "windows": int(len(held.windows)),
        "seed_steps": settings.seed_steps,
        "steps": settings.steps,
        "samples": settings.samples,
        "arenas": len(held.sequences[: settings.arenas]),
        "best_of_k": min(settings.best_of_k, settings.samples),
        "seed": seed,
        "bin_sizes": BIN_SIZES,
        "table1": settings.table1,
        "convergence_windows": settings.convergence_windows,
    }
    result = finite_json(result)
    atomic_write_json(out / "metrics.json", result)
    return result


def finite_json(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with every number that is not finite as None (JSON null: a bare NaN is not
    JSON), the dotted keys of those listed under ``non_finite`` so none goes unseen."""
    bad: list[str] = []

    def clean(v: Any, key: str) -> Any:
        if isinstance(v, dict):
            return {k: clean(x, f"{key}.{k}" if key else str(k)) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x, f"{key}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, float | np.floating) and not np.isfinite(v):
            bad.append(key)
            return None
        return v

    out = clean(result, "")
    if bad:
        out["non_finite"] = bad
    return out
