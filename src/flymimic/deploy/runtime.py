"""An exported policy run by onnxruntime: numpy and onnxruntime only, never torch.

    policy = OnnxPolicy("cfc.onnx", kind="drone_policy")
    policy.reset()                                            # zero recurrent state
    out = policy.step({"frame": frame, "timespan": dt})       # {"command": [1, 4]}

The file's ``metadata_props`` (written by ``flymimic.export.exporter``) say what it is: its
kind (zoo_step, drone_policy, fly_policy), the flymimic version that wrote it, and its ports
(name, shape, dtype, role, units). :class:`OnnxPolicy` keeps the recurrent state between calls:
``step`` feeds the ``state_*`` inputs from the previous step's ``state_*_next`` outputs and
returns only the other outputs.

A fly policy that reads its last action takes the action the world executed as a
``feedback`` input (``executed``): give it in ``step``'s inputs, or call ``executed(action)``
after the world's step (as ``flies.policies.Actor.executed``); if neither, the policy's own
last output is fed back (its port's ``feeds_back``), and after ``reset`` the port's
``initial`` value. Inputs are checked before the session sees them, so a frame
of the wrong shape or dtype is refused in one line that names what was expected and found.
A file of another kind, or written by another flymimic major version, is refused when loaded.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

KINDS = ("zoo_step", "drone_policy", "fly_policy")


class PolicyFileError(ValueError):
    """The file is no exported flymimic policy of the kind and version asked for."""


class PolicyInputError(ValueError):
    """An input of the wrong name, shape or dtype."""


def _major(version: str) -> str:
    return version.split(".")[0]


def _describe(dtype: Any, shape: Any) -> str:
    return f"{np.dtype(dtype).name} [{', '.join(str(int(s)) for s in shape)}]"


def read_metadata(session: ort.InferenceSession, path: str | Path) -> dict[str, Any]:
    """The ``flymimic.*`` metadata of a session, JSON values decoded; refuses other files."""
    raw = session.get_modelmeta().custom_metadata_map
    if "flymimic.kind" not in raw:
        raise PolicyFileError(
            f"{path}: not an exported flymimic policy (no flymimic.kind metadata)"
        )
    meta = {}
    for key, value in raw.items():
        if not key.startswith("flymimic."):
            continue
        try:
            meta[key[len("flymimic.") :]] = json.loads(value)
        except json.JSONDecodeError:
            meta[key[len("flymimic.") :]] = value
    return meta


class OnnxPolicy:
    """One exported step graph and its recurrent state.

    kind: refuse a file of another kind (None: any). threads: onnxruntime's intra-op threads
    (1: one core, the real-time setting). version: the flymimic version to check the file's
    major version against (None: this installation's).
    """

    def __init__(
        self,
        path: str | Path,
        kind: str | None = None,
        threads: int = 1,
        version: str | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise PolicyFileError(f"{self.path}: no such file")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(
                str(self.path), options, providers=["CPUExecutionProvider"]
            )
        except Exception as err:  # noqa: BLE001  onnxruntime raises its own types for bad files
            first = str(err).splitlines()[0]
            raise PolicyFileError(f"{self.path}: not an ONNX file ({first})") from None
        self.metadata = read_metadata(self.session, self.path)
        self._check(kind, version)
        self.inputs = {p["name"]: p for p in self.metadata["inputs"]}
        self.outputs = [p["name"] for p in self.metadata["outputs"]]
        self.state_links = [(s["input"], s["output"]) for s in self.metadata["state"]]
        self.state: dict[str, np.ndarray] = {}
        self.feedback: dict[str, np.ndarray] = {}
        self.reset()

    def _check(self, kind: str | None, version: str | None) -> None:
        found = self.metadata["kind"]
        if kind is not None and found != kind:
            raise PolicyFileError(f"{self.path}: kind {found!r}; expected {kind!r}")
        if version is None:
            import flymimic

            version = flymimic.__version__
        written = str(self.metadata.get("version", "?"))
        if _major(written) != _major(version):
            raise PolicyFileError(
                f"{self.path}: written by flymimic {written}; this is flymimic {version} "
                f"(major version {_major(version)} expected); export it again"
            )

    @property
    def kind(self) -> str:
        return self.metadata["kind"]

    def ports(self, role: str) -> list[dict[str, Any]]:
        """The input ports of ``role``: observation, timespan, noise, feedback or state."""
        return [p for p in self.inputs.values() if p["role"] == role]

    def reset(self) -> None:
        """Zero the recurrent state and feed back the initial action (before each flight /
        episode)."""
        self.state = {
            p["name"]: np.zeros(p["shape"], dtype=np.float32) for p in self.ports("state")
        }
        self.feedback = {
            p["name"]: np.broadcast_to(np.float32(p["initial"]), p["shape"]).copy()
            for p in self.ports("feedback")
        }

    def executed(self, action: Any) -> None:
        """The world executed ``action`` (raw units, the shape of the output it replaces): the
        next step reads it as the policy's last action. A policy without a feedback input reads
        perceptions only and ignores it, as ``Actor.executed`` does."""
        array = np.asarray(action)
        array = array.astype(np.float32) if array.dtype.kind == "f" else array
        for p in self.ports("feedback"):
            self.feedback[p["name"]] = self._checked(p["name"], array)

    def _checked(self, name: str, value: Any) -> np.ndarray:
        port = self.inputs[name]
        array = np.asarray(value)
        want = np.dtype(port["dtype"])
        if port["role"] == "timespan" and array.dtype.kind == "f":  # seconds: any float will do
            array = array.astype(np.float32)
            array = array.reshape(port["shape"]) if array.size == 1 else array
        if array.dtype != want or tuple(array.shape) != tuple(port["shape"]):
            raise PolicyInputError(
                f"{self.path.name}: input {name!r}: expected {_describe(want, port['shape'])}, "
                f"found {_describe(array.dtype, array.shape)}"
            )
        return array

    def step(self, inputs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """One step: ``inputs`` holds every observation, timespan and noise input by name, and
        may hold a feedback input (else the one kept here); the state is kept here. Returns the
        outputs that are not state."""
        wanted = [n for n, p in self.inputs.items() if p["role"] not in ("state", "feedback")]
        optional = [p["name"] for p in self.ports("feedback")]
        missing = [n for n in wanted if n not in inputs]
        unknown = [n for n in inputs if n not in wanted and n not in optional]
        if missing or unknown:
            raise PolicyInputError(
                f"{self.path.name}: inputs {sorted(inputs)}; expected {wanted}"
                + (f" (missing {missing})" if missing else "")
                + (f" (unknown {unknown})" if unknown else "")
            )
        feed = {n: self._checked(n, inputs[n]) for n in wanted}
        feed.update({n: self._checked(n, inputs.get(n, self.feedback[n])) for n in optional})
        feed.update(self.state)
        values = dict(zip(self.outputs, self.session.run(self.outputs, feed), strict=True))
        self.state = {i: values.pop(o) for i, o in self.state_links}
        self.feedback = {p["name"]: values[p["feeds_back"]] for p in self.ports("feedback")}
        return values

    def draw_noise(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The noise inputs of a fly policy drawn from ``rng`` (normal, gumbel, uniform)."""
        draws = {}
        tiny, eps = np.finfo(np.float32).tiny, np.finfo(np.float32).eps
        for p in self.ports("noise"):
            if p["distribution"] == "normal":
                draws[p["name"]] = rng.standard_normal(p["shape"]).astype(np.float32)
                continue
            u = np.clip(rng.random(p["shape"]), tiny, 1.0 - eps).astype(np.float32)
            draws[p["name"]] = -np.log(-np.log(u)) if p["distribution"] == "gumbel" else u
        return draws
