"""The policy makers the flight commands send to their workers, with the files they load.

    factory = shipped_policy(["runs/a/policy", "runs/b/policy"], reduce="median")
    run_flights("urban_patio", factory, flights, executor="ray")

A scripted policy (``expert``, ``hover``, ``threshold``) is its code and travels as it is. A
trained policy travels as its checkpoint folder (a run folder's ``checkpoints/best``: the only
files :func:`~flymimic.drone.policies.learned.load_policy` reads), an exported one as its
``.onnx`` file, an ensemble as every member's checkpoint; each is a
:class:`~flymimic.drone.eval.protocol.Shipped` maker, built in the worker from the copies
there, so the flights need no filesystem shared with this machine.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flymimic.drone.eval.cells import SCRIPTED, policy_factory
from flymimic.drone.eval.protocol import Shipped
from flymimic.train.checkpoints import trained_checkpoint


def shipped_policy(
    names: Sequence[str | Path | None],
    reduce: str | None = None,
    device: str = "cpu",
    serve_rate: float = 10.0,
) -> Any:
    """The maker of ``names``' policy: one policy (None or a scripted name: the scripted
    maker itself; a trained folder or an ``.onnx`` file: shipped), or an ensemble of trained
    folders combined by ``reduce`` (null: mean). A trained policy runs on ``device``, an
    ``.onnx`` one through the real-time runner at ``serve_rate`` Hz."""
    if len(names) > 1:
        return Shipped(_ensemble, tuple(policy_files(n) for n in names), (reduce or "mean",))
    (name,) = names
    if name is None or str(name) in SCRIPTED:
        return policy_factory(name)
    return Shipped(_one, (policy_files(name),), (device, serve_rate))


def policy_files(name: str | Path) -> str:
    """What a trained policy loads: an ``.onnx`` file, or the checkpoint folder it names."""
    path = Path(name)
    return str(path if path.is_file() else trained_checkpoint(path))


def _one(copies: list[Path], device: str, serve_rate: float) -> Any:
    return policy_factory(copies[0], device, serve_rate)


def _ensemble(copies: list[Path], reduce: str) -> Any:
    from flymimic.drone.policies.ensemble import EnsembleFactory

    return EnsembleFactory(copies, reduce)
