"""One closed-loop step of a trained policy as a pure function of named tensors.

An exported policy keeps no state of its own: every step reads the recurrent state and
returns the next one, so the caller (``runtime.OnnxPolicy``) carries it from step to step::

    outputs..., next_state... = step(observation, [timespan], [noise...], state...)

Three kinds, each a :class:`StepGraph` (the module, its ports in argument order, metadata):

* ``zoo_step`` (:func:`zoo_step_graph`): a zoo model's ``step``, x [B, in] -> y [B, out];
  continuous-time models take ``timespan`` [B] (seconds), discrete-time ones none. The
  normalisation of a training run (``normalisation.json``), when given, is applied inside.
* ``drone_policy`` (:func:`drone_policy_graph`): uint8 ``frame`` [B, H, W, 3] at the camera's
  resolution -> ``command`` [B, 4] = vx, vy, vz (m/s), omega_z (rad/s); the resize to the CNN
  head's resolution (``drone.data.frames.resize_frames``), the pixel normalisation, the CNN head,
  the core and the de-normalisation with the training's target statistics are all inside,
  exactly what :class:`flymimic.drone.policies.learned.LearnedPolicy` computes.
* ``fly_policy`` (:func:`fly_policy_graph`): a fly actor's ``act``, perception x [B, 151] ->
  ``action`` [B, 9] in raw units. The random draws of one step are explicit inputs
  (``noise_*``, each with its distribution: normal, gumbel, uniform), so sampling stays with the
  caller; :func:`draw_noise` draws them from a ``torch.Generator`` in the order the eager
  actor does, so both give the same action for the same seed. A policy that reads its last
  action (VRNN-PI, the stochastic RNN) takes the one the world executed, ``executed`` [B, 9].

State parts are named after what they hold: ``h`` (and ``c`` for an (h, c) pair), ``buffer<i>``
(a TCN's ring buffers), ``recurrent_h`` / ``z`` (VRNN-PI), ``layer1_h`` / ``layer2_h`` (the
stochastic RNN; both take their last action as the ``executed`` input instead, see
``fly_graph``). Input ``state_<part>`` goes in, output ``state_<part>_next`` comes out.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

import flymimic

FORMAT_VERSION = 1
KINDS = ("zoo_step", "drone_policy", "fly_policy")


@dataclass
class Port:
    """One named tensor of a step graph."""

    name: str
    shape: tuple[int, ...]
    dtype: str  # numpy name: float32, uint8
    role: str  # observation, timespan, noise, feedback, state (inputs); output, state (outputs)
    doc: str
    units: str | None = None
    distribution: str | None = None  # noise only: normal, gumbel, uniform
    feeds_back: str | None = None  # feedback only: the output it takes the place of next step
    initial: list[float] | None = None  # feedback only: its value at a fresh start, per row

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass
class StepGraph:
    """``module(*inputs) -> (*outputs)`` with the ports in argument / result order."""

    module: nn.Module
    inputs: list[Port]
    outputs: list[Port]
    metadata: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.module.eval()

    def example_inputs(self) -> tuple[torch.Tensor, ...]:
        """Zeros (ones for timespans) of every input's shape and dtype."""
        return tuple(
            (torch.ones if p.role == "timespan" else torch.zeros)(
                p.shape, dtype=getattr(torch, p.dtype)
            )
            for p in self.inputs
        )


# ----------------------------------------------------------------------------- state helpers
def _skeleton(state: Any) -> Any:
    """The structure of a (nested tuple / NamedTuple) state with every tensor replaced by None."""
    if isinstance(state, torch.Tensor):
        return None
    parts = [_skeleton(s) for s in state]
    return type(state)(*parts) if hasattr(state, "_fields") else tuple(parts)


def flatten_state(state: Any) -> list[torch.Tensor]:
    """The tensors of a state, depth first."""
    if isinstance(state, torch.Tensor):
        return [state]
    return [t for part in state for t in flatten_state(part)]


def _rebuild(skeleton: Any, tensors: Iterator[torch.Tensor]) -> Any:
    if skeleton is None:
        return next(tensors)
    parts = [_rebuild(s, tensors) for s in skeleton]
    return type(skeleton)(*parts) if hasattr(skeleton, "_fields") else tuple(parts)


def core_state_names(model: Any) -> list[str]:
    """Names of a zoo model's state parts: h, (h, c) for a pair, buffer<i> for a TCN."""
    state = model.initial_state(1)
    if isinstance(state, torch.Tensor):
        return ["h"]
    if model.state_is_pair:
        return ["h", "c"]
    return [f"buffer{i}" for i in range(len(flatten_state(state)))]


class StepModule(nn.Module):
    """forward(*tensors): the ``leading`` non-state inputs, then the flat state; returns the
    outputs, then the flat next state. Subclasses implement ``compute(*leading, state)``."""

    def __init__(self, template_state: Any, leading: int) -> None:
        super().__init__()
        self.skeleton = _skeleton(template_state)
        self.leading = leading

    def compute(self, *args: Any) -> tuple[tuple[torch.Tensor, ...], Any]:
        raise NotImplementedError

    def forward(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        lead = tensors[: self.leading]
        state = _rebuild(self.skeleton, iter(tensors[self.leading :]))
        outputs, state = self.compute(*lead, state)
        return (*outputs, *flatten_state(state))


def _buffer(values: Any, size: int) -> torch.Tensor:
    return torch.as_tensor(values, dtype=torch.float64).reshape(size).to(torch.float32)


class Normalisation(nn.Module):
    """x -> (x - mean) / std on the inputs and y -> y std + mean on the outputs, either side
    skipped when the training did not normalise it (``flymimic.train.data.Normaliser``)."""

    def __init__(self, normaliser: Any, inputs: int, outputs: int) -> None:
        super().__init__()
        n = normaliser
        self.inputs = n is not None and n.input_mean is not None
        self.targets = n is not None and n.target_mean is not None
        if self.inputs:
            self.register_buffer("input_mean", _buffer(n.input_mean, inputs))
            self.register_buffer("input_std", _buffer(n.input_std, inputs))
        if self.targets:
            self.register_buffer("target_mean", _buffer(n.target_mean, outputs))
            self.register_buffer("target_std", _buffer(n.target_std, outputs))

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.input_mean) / self.input_std if self.inputs else x

    def normalise_targets(self, y: torch.Tensor) -> torch.Tensor:
        """A raw action in the model's units (an action fed back to it)."""
        return (y - self.target_mean) / self.target_std if self.targets else y

    def denormalise(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.target_std + self.target_mean if self.targets else y


def state_ports(names: list[str], state: Any) -> tuple[list[Port], list[Port]]:
    tensors = flatten_state(state)
    ins, outs = [], []
    for name, t in zip(names, tensors, strict=True):
        shape = tuple(t.shape)
        ins.append(Port(f"state_{name}", shape, "float32", "state", f"recurrent state part {name}"))
        outs.append(Port(f"state_{name}_next", shape, "float32", "state", f"next {name}"))
    return ins, outs


def step_metadata(kind: str, model: str, inputs: list[Port], outputs: list[Port], **extra: Any):
    state = [
        {"input": i.name, "output": o.name, "shape": list(i.shape)}
        for i, o in zip(
            [p for p in inputs if p.role == "state"],
            [p for p in outputs if p.role == "state"],
            strict=True,
        )
    ]
    units = {p.name: p.units for p in (*inputs, *outputs) if p.units}
    meta = {
        "flymimic.kind": kind,
        "flymimic.version": flymimic.__version__,
        "flymimic.format_version": str(FORMAT_VERSION),
        "flymimic.model": model,
        "flymimic.inputs": json.dumps([p.as_dict() for p in inputs]),
        "flymimic.outputs": json.dumps([p.as_dict() for p in outputs]),
        "flymimic.state": json.dumps(state),
        "flymimic.units": json.dumps(units),
    }
    meta.update(
        {f"flymimic.{k}": v if isinstance(v, str) else json.dumps(v) for k, v in extra.items()}
    )
    return meta


def frozen(model: nn.Module) -> nn.Module:
    """Eval mode (no dropout) and no gradients, so the export traces the inference path."""
    return model.eval().requires_grad_(False)


# ----------------------------------------------------------------------------- (a) zoo model
class _ZooStep(StepModule):
    def __init__(self, model: Any, normaliser: Any, continuous: bool, state: Any) -> None:
        super().__init__(state, 2 if continuous else 1)
        self.model = model
        self.norm = Normalisation(normaliser, model.input_size, model.output_size)
        self.continuous = continuous

    def compute(self, x, *rest):
        timespan = rest[0] if self.continuous else None
        y, state = self.model.step(self.norm.normalise(x), rest[-1], timespan)
        return (self.norm.denormalise(y),), state


def zoo_step_graph(model: Any, normaliser: Any = None, batch: int = 1) -> StepGraph:
    """A zoo model's ``step`` (any of ``flymimic.nn.available()``) as a step graph."""
    model = frozen(model)
    state = model.initial_state(batch)
    continuous = bool(model.continuous_time)
    inputs = [Port("x", (batch, model.input_size), "float32", "observation", "x_t [B, input_size]")]
    if continuous:
        inputs.append(
            Port("timespan", (batch,), "float32", "timespan", "time since the last step", "s")
        )
    s_in, s_out = state_ports(core_state_names(model), state)
    outputs = [Port("y", (batch, model.output_size), "float32", "output", "y_t [B, output_size]")]
    module = _ZooStep(model, normaliser, continuous, state)
    meta = step_metadata("zoo_step", model.name, inputs + s_in, outputs + s_out, batch=batch)
    return StepGraph(module, inputs + s_in, outputs + s_out, meta)
