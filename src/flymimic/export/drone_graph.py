"""A drone policy as one step graph: camera frame in, command in physical units out.

Per step, what :class:`flymimic.drone.policies.learned.LearnedPolicy` computes in ``act``::

    p  = resize_frames(frame, head.height, head.width)   frame: uint8 [B, H, W, 3], camera size
    y, state = model.step(float(p), state, timespan)     CNN head (pixels normalised inside), core
    command  = y * target_std + target_mean              vx, vy, vz (m/s), omega_z (rad/s)

``timespan`` is an input [B] (seconds since the previous frame) when the core is continuous-time
and the policy feeds it the true dt; a policy flown with a constant timespan has it folded into
the graph, and a discrete-time core has none.

**The pixel normalisation is folded into the first convolution** (``fold=True``, the default).
The head computes x = (p / 255 - m_c) / s_c per channel c (s_c = sqrt(max(var_c, 1e-7))) and
then conv1(x) = Σ_{c,k} W[o,c,k] x[c,k] + b[o]. Both are linear, so with

    W'[o,c,k] = W[o,c,k] / (255 s_c)          b'[o] = b[o] - Σ_{c,k} W[o,c,k] m_c / s_c

conv1(x) = Σ W'[o,c,k] p[c,k] + b'[o] exactly (valid padding: every window lies inside the
frame, so no zero padding would have been normalised differently). The resize (antialiased
bilinear, weights summing to one) is linear and keeps constants, so it commutes with the
normalisation: the folded graph resizes the raw pixels, in NCHW, and feeds them to conv1'.
The frame is transposed to NCHW as uint8 (a quarter of the bytes of the float) and cast once.
This removes three elementwise passes over the frame and two transposes; W' and b' are
computed in float64 and stored in float32. ``fold=False`` keeps the graph op for op as the
eager model computes it (the latency benchmark's "before").
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from flymimic.drone.data.frames import resize_frames
from flymimic.export.graphs import (
    Port,
    StepGraph,
    StepModule,
    core_state_names,
    frozen,
    state_ports,
    step_metadata,
)

CAMERA_SIZE = (144, 256)  # the thesis's frames, the world camera's default (drone/world/camera.py)
COMMAND_UNITS = "vx, vy, vz: m/s; omega_z: rad/s (body frame)"


def folded_first_conv(head: Any) -> nn.Conv2d:
    """The head's first convolution with the pixel normalisation folded in: it takes raw pixels
    p in [0, 255] (NCHW, float) and gives what the head's conv1 gives for the normalised frame
    (the module docstring has the algebra)."""
    conv = head.convs[0]
    mean = head.mean.to(torch.float64)
    scale = torch.sqrt(torch.clamp(head.var, min=1e-7)).to(torch.float64)
    weight = conv.weight.detach().to(torch.float64)
    bias = conv.bias.detach().to(torch.float64)
    folded = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride)
    per_channel = (mean / scale).view(1, -1, 1, 1)
    folded.weight.data = (weight / (255.0 * scale.view(1, -1, 1, 1))).to(torch.float32)
    folded.bias.data = (bias - (weight * per_channel).sum((1, 2, 3))).to(torch.float32)
    return frozen(folded)


class _FoldedHead(nn.Module):
    """The CNN head from uint8 frames [B, H, W, C] at the camera's size: transposed to NCHW as
    bytes, cast, resized to the head's size (if it differs), conv1 with the normalisation
    folded in, then the head's other layers (dropout is off in eval)."""

    def __init__(self, head: Any, frame_size: tuple[int, int]) -> None:
        super().__init__()
        self.head_size = (head.config.height, head.config.width)
        self.resize = tuple(frame_size) != self.head_size
        self.first = folded_first_conv(head)
        self.rest = head.convs[1:]
        self.dense = head.dense

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        x = frame.permute(0, 3, 1, 2).to(torch.float32)
        if self.resize:  # as drone.data.frames.resize_frames, without its two transposes
            x = F.interpolate(
                x, size=self.head_size, mode="bilinear", antialias=True, align_corners=False
            )
        x = torch.relu(self.first(x))
        for conv in self.rest:
            x = torch.relu(conv(x))
        return self.dense(x.flatten(1))


class _DroneStep(StepModule):
    def __init__(
        self, policy: Any, frame_size: tuple[int, int], state: Any, fold: bool = True
    ) -> None:
        model = policy.model
        self.feeds_dt = bool(model.continuous_time) and policy.timespan == "dt"
        super().__init__(state, 2 if self.feeds_dt else 1)
        self.model = model
        self.head_size = (model.head.config.height, model.head.config.width)
        self.resize = tuple(frame_size) != self.head_size
        self.folded = _FoldedHead(model.head, frame_size) if fold else None
        self.constant_timespan = None if policy.timespan == "dt" else float(policy.timespan)
        self.denormalise = policy.mean is not None
        if self.denormalise:
            self.register_buffer("target_mean", policy.mean.clone())
            self.register_buffer("target_std", policy.std.clone())

    def compute(self, frame, *rest):
        if self.feeds_dt:
            timespan = rest[0]
        elif self.constant_timespan is not None:
            timespan = torch.full((frame.shape[0],), self.constant_timespan)
        else:
            timespan = None  # a discrete-time core ignores it
        if self.folded is not None:
            y, state = self.model.core.step(self.folded(frame), rest[-1], timespan)
        else:
            frames = resize_frames(frame, *self.head_size) if self.resize else frame
            y, state = self.model.step(frames.to(torch.float32), rest[-1], timespan)
        if self.denormalise:
            y = y * self.target_std + self.target_mean
        return (y,), state


def drone_policy_graph(
    policy: Any, frame_size: tuple[int, int] = CAMERA_SIZE, batch: int = 1, fold: bool = True
) -> StepGraph:
    """The step graph of a :class:`~flymimic.drone.policies.learned.LearnedPolicy` for frames
    of ``frame_size`` (height, width) pixels; ``fold``: the pixel normalisation folded into the
    first convolution (the module docstring)."""
    frozen(policy.model)
    height, width = (int(v) for v in frame_size)
    state = policy.model.initial_state(batch)
    module = _DroneStep(policy, (height, width), state, fold)
    inputs = [
        Port(
            "frame",
            (batch, height, width, 3),
            "uint8",
            "observation",
            "camera frame, RGB, channels last, pixels 0-255",
        )
    ]
    if module.feeds_dt:
        inputs.append(
            Port("timespan", (batch,), "float32", "timespan", "seconds since the last frame", "s")
        )
    s_in, s_out = state_ports(core_state_names(policy.model.core), state)
    outputs = [
        Port("command", (batch, 4), "float32", "output", "vx, vy, vz, omega_z", COMMAND_UNITS)
    ]
    head = module.head_size
    meta = step_metadata(
        "drone_policy",
        policy.model.name,
        inputs + s_in,
        outputs + s_out,
        batch=batch,
        frame_size=[height, width],
        head_size=list(head),
        timespan=policy.timespan,
    )
    return StepGraph(module, inputs + s_in, outputs + s_out, meta)
