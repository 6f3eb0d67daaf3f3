"""A fly policy's sampled step as a step graph, its random draws made explicit inputs.

The actors of ``flymimic.flies.policies.learned`` draw from a ``torch.Generator`` inside
``act``; here each draw is a ``noise_*`` input of a named distribution, so the caller samples
(with any generator, on any machine) and the graph is deterministic. Per step, raw units
outside, the training's normalisation inside (x' = (x - mean) / std, y = y' std + mean):

VRNN-PI (``nn/vrnn.py``), with G Gaussian and D discrete (C classes) latents, M components::

    y'_{t-1} = (executed - target_mean) / target_std    the action the world executed last step
    h, recurrent = γ(state, [x', y'_{t-1}, z_{t-1}])
    z  = [mean_p + std_p ε_z | one_hot(argmax(logits_p + g_z))]   ε_z ~ N(0, 1) [B, G]
                                                                   g_z ~ Gumbel [B, D, C]
    k  = argmax(logits_y + g_k)                                    g_k ~ Gumbel [B, M] (M > 1)
    y' = mean_k + std_k ε_y                                        ε_y ~ N(0, 1) [B, 9]

the stochastic RNN (``nn/stochastic_rnn.py``): layer 1 reads [x', y'_{t-1}] (y'_{t-1} the
executed action, normalised, as above), a bin b = argmax(logits + g) (g ~ Gumbel
[B, 9, bins]), then y' = lower_b + width_b u (u ~ U(0, 1) [B, 9]); a Gaussian head (a zoo
model trained by ``gaussian_nll``): y' = mean + exp(log_var / 2) ε (ε ~ N(0, 1) [B, 9]).

**The executed action is an input.** VRNN-PI and the stochastic RNN read their last action,
and in a closed loop that is the action the world *executed* (a wall may have clipped the
one asked for), as they read the recorded, executed actions in training
(``flies.policies.Actor.executed``). So their graphs take ``executed`` [B, 9] (raw units)
in place of a ``y`` state part: the caller feeds back what the world did. Its port says which
output it echoes (``feeds_back: action``) and its value at a fresh start (``initial``: the raw
action whose normalised value is the models' initial zero), so ``deploy.runtime.OnnxPolicy``
feeds the policy's own last action when the caller does not give the executed one. A Gaussian
head reads perceptions only and has no such input.

:func:`draw_noise` draws the inputs in the order the eager actor draws them, so one seed gives
the same action on both sides.
"""

from __future__ import annotations

from typing import Any

import torch

from flymimic.export.graphs import (
    Normalisation,
    Port,
    StepGraph,
    StepModule,
    core_state_names,
    frozen,
    state_ports,
    step_metadata,
)


def _one_hot_argmax(scores: torch.Tensor) -> torch.Tensor:
    """[..., C] -> one-hot of the argmax over the last axis (as ``F.one_hot(argmax)``)."""
    index = scores.argmax(-1, keepdim=True)
    classes = torch.arange(scores.shape[-1], device=scores.device)
    return (index == classes).to(scores.dtype)


def _without_action(state: Any) -> tuple:
    """A VRNN or stochastic-RNN state without its last part, y_{t-1} (an input instead)."""
    return tuple(state)[:-1]


class _VRNNStep(StepModule):
    """compute(x, executed, *noise, (recurrent, z)) -> (action,), (recurrent, z)."""

    def __init__(self, model: Any, normaliser: Any, state: Any, noise: list[str]) -> None:
        super().__init__(_without_action(state), 2 + len(noise))
        self.model = model
        self.noise = noise
        self.norm = Normalisation(normaliser, model.input_size, model.output_size)

    def compute(self, x, executed, *rest):
        from flymimic.nn.vrnn import VRNNState

        m, noise = self.model, dict(zip(self.noise, rest[:-1], strict=True))
        recurrent, z_prev = rest[-1]
        last = VRNNState(recurrent, z_prev, self.norm.normalise_targets(executed))
        h, recurrent = m._advance(self.norm.normalise(x), last, None)
        mean, std, logits = m.latent._split(m.prior(h))
        parts = []
        if m.latent.gaussian:
            parts.append(mean + std * noise["noise_latent_normal"])
        if m.latent.discrete:
            parts.append(_one_hot_argmax(logits + noise["noise_latent_gumbel"]).flatten(-2))
        z = torch.cat(parts, -1)
        weights, means, stds = m.action._split(m.decoder(torch.cat([h, z], -1)))
        if m.action.components > 1:
            pick = _one_hot_argmax(weights + noise["noise_component_gumbel"]).unsqueeze(-1)
            means, stds = (means * pick).sum(-2), (stds * pick).sum(-2)
        else:
            means, stds = means[..., 0, :], stds[..., 0, :]
        y = means + stds * noise["noise_action_normal"]
        return (self.norm.denormalise(y),), (recurrent, z)


class _SRNNStep(StepModule):
    """compute(x, executed, gumbel, uniform, (s1, s2)) -> (action,), (s1, s2)."""

    def __init__(self, model: Any, normaliser: Any, state: Any) -> None:
        super().__init__(_without_action(state), 4)
        self.model = model
        self.norm = Normalisation(normaliser, model.input_size, model.output_size)

    def compute(self, x, executed, gumbel, uniform, state):
        m = self.model
        s1, s2 = state
        y_prev = self.norm.normalise_targets(executed)
        h1, s1 = m.layer1.step(torch.cat([self.norm.normalise(x), y_prev], -1), s1, None)
        h2, s2 = m.layer2.step(h1, s2, None)
        pick = _one_hot_argmax(m._logits(h1, h2) + gumbel)  # [B, D, bins]
        lower = (m.edges[:, :-1] * pick).sum(-1)
        width = (m.widths * pick).sum(-1)
        y = lower + width * uniform
        return (self.norm.denormalise(y),), (s1, s2)


class _GaussianStep(StepModule):
    def __init__(self, model: Any, normaliser: Any, state: Any) -> None:
        super().__init__(state, 2)
        self.model = model
        self.norm = Normalisation(normaliser, model.input_size, model.output_size // 2)

    def compute(self, x, eps, state):
        out, state = self.model.step(self.norm.normalise(x), state)
        mean, log_var = out.chunk(2, -1)
        y = mean + (0.5 * log_var.clamp(-12.0, 12.0)).exp() * eps  # objectives.GaussianNLL's clamp
        return (self.norm.denormalise(y),), state


def _noise(name: str, shape: tuple[int, ...], distribution: str, doc: str) -> Port:
    return Port(name, shape, "float32", "noise", doc, distribution=distribution)


def _vrnn_noise(model: Any, batch: int) -> list[Port]:
    lat, act = model.latent, model.action
    ports = []
    if lat.gaussian:
        ports.append(_noise("noise_latent_normal", (batch, lat.gaussian), "normal", "ε_z"))
    if lat.discrete:
        shape = (batch, lat.discrete, lat.classes)
        ports.append(_noise("noise_latent_gumbel", shape, "gumbel", "g_z"))
    if act.components > 1:
        ports.append(_noise("noise_component_gumbel", (batch, act.components), "gumbel", "g_k"))
    ports.append(_noise("noise_action_normal", (batch, act.size), "normal", "ε_y"))
    return ports


FEEDS_BACK = ("vrnn", "srnn")  # the fly policies that read their last (executed) action


def _state_names(model: Any) -> list[str]:
    if model.name == "vrnn":
        return [f"recurrent_{n}" for n in core_state_names(model.recurrence)] + ["z"]
    if model.name == "srnn":
        return [
            *(f"layer1_{n}" for n in core_state_names(model.layer1)),
            *(f"layer2_{n}" for n in core_state_names(model.layer2)),
        ]
    return core_state_names(model)


def _executed_port(normaliser: Any, batch: int, actions: int) -> Port:
    """The executed-action input; ``initial``: raw units of the normalised zero a model starts
    from (the target mean, or zero when the training did not normalise its targets)."""
    n = normaliser
    mean = n.target_mean if n is not None and n.target_mean is not None else [0.0] * actions
    return Port(
        "executed",
        (batch, actions),
        "float32",
        "feedback",
        "the action the world executed at the previous step (the wall may have clipped the "
        "action asked for); the policy's own last action where nothing clipped it",
        "raw",
        feeds_back="action",
        initial=[float(v) for v in mean],
    )


def _step_module(model: Any, normaliser: Any, state: Any, batch: int, actions: int):
    """The step module and its noise ports for the three actor kinds."""
    if model.name == "vrnn":
        noise = _vrnn_noise(model, batch)
        return _VRNNStep(model, normaliser, state, [p.name for p in noise]), noise
    if model.name == "srnn":
        bins = model.config.bins
        noise = [
            _noise("noise_bin_gumbel", (batch, actions, bins), "gumbel", "g"),
            _noise("noise_bin_uniform", (batch, actions), "uniform", "u"),
        ]
        return _SRNNStep(model, normaliser, state), noise
    noise = [_noise("noise_action_normal", (batch, actions), "normal", "ε")]
    return _GaussianStep(model, normaliser, state), noise


def fly_policy_graph(actor: Any, batch: int = 1) -> StepGraph:
    """The step graph of a fly actor (VRNNActor, SRNNActor or GaussianActor) for ``batch``
    flies at once."""
    model = frozen(actor.model)
    name = model.name
    actions = model.output_size // 2 if name not in ("vrnn", "srnn") else model.output_size
    state = model.initial_state(batch)
    module, noise = _step_module(model, actor.normaliser, state, batch, actions)
    perception = Port(
        "x", (batch, model.input_size), "float32", "observation", "perception x_t per fly"
    )
    feedback = [_executed_port(actor.normaliser, batch, actions)] if name in FEEDS_BACK else []
    inputs = [perception, *feedback, *noise]
    if name in FEEDS_BACK:
        state = _without_action(state)
    s_in, s_out = state_ports(_state_names(model), state)
    outputs = [Port("action", (batch, actions), "float32", "output", "y_t per fly, raw units")]
    meta = step_metadata("fly_policy", name, inputs + s_in, outputs + s_out, batch=batch)
    return StepGraph(module, inputs + s_in, outputs + s_out, meta)


def draw_noise(graph: StepGraph, generator: torch.Generator) -> list[torch.Tensor]:
    """The graph's noise inputs, drawn from ``generator`` in the eager actor's order (the
    uniform kept off 0 and 1 as ``nn.policies.uniform`` does)."""
    draws = []
    for p in (p for p in graph.inputs if p.role == "noise"):
        if p.distribution == "normal":
            draws.append(torch.randn(p.shape, generator=generator))
            continue
        u = torch.rand(p.shape, generator=generator)
        u = u.clamp(torch.finfo(u.dtype).tiny, 1.0 - torch.finfo(u.dtype).eps)
        draws.append(-torch.log(-torch.log(u)) if p.distribution == "gumbel" else u)
    return draws
