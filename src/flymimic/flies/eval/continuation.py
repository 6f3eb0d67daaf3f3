r"""Closed-loop continuation: the factored multi-agent rollout of the paper's section 3.2.

Seed with the true first S steps, then let every fly act from its own samples:

    seed:      condition each fly's policy on (x_{0:S-1}, y_{0:S-1}) of the data
               (VRNN-PI: filter the latent state through q with an SMC particle cloud of M
               particles and resample it by the final weights, so each of the M continuations
               starts from one posterior draw; srnn and Gaussian zoo models: run the recurrence
               on the true inputs, their state is deterministic given the data)
    for t = S .. S+T-1, for every fly f of every arena at once:
               x_{t,f} = ζ(state_t)                 the world perceives (DishWorld)
               y_{t,f} ~ π(· | x_{≤t,f}, own past)   the fly's own sample
               state_{t+1} = confine(apply(state_t, y_t))

Batched over A arenas × M samples × F flies: the world holds A·M dishes, the policy A·F·M
rows (row (a·F + f)·M + m), so one ``step`` call moves everyone. All draws come from one
``torch.Generator`` seeded by ``seed``: the same seed gives the same rollout.

A policy enters through an :class:`Actor` (``seed``, ``act``, ``log_prob``); the runner never
reaches into a model. Actors exist for ``vrnn``, ``srnn``, a zoo model with a Gaussian head
trained by ``gaussian_nll`` (output [mean | log variance]), and the reference fly itself
(its mode posterior is filtered by the forward algorithm and sampled), which gives the
ground-truth policy a row of its own. Actors take and return *raw* units; a trained model's
normalisation (``normalisation.json``) is applied inside, and log-densities of normalised
targets get the Jacobian −Σ_d log σ_d back so they are densities of raw actions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flymimic.common.figures import save_figure
from flymimic.flies.reference.behaviour import BehaviourConfig, ReferenceFly
from flymimic.flies.world.arena import Arena
from flymimic.flies.world.dish_world import DishWorld
from flymimic.flies.world.state import FlyState

LOG_2PI = math.log(2 * math.pi)


# ----------------------------------------------------------------------------- actors
class Actor:
    """A fly policy as the runner sees it. Rows are independent flies; units are raw.

    seed(x [R, S, 151], y [R, S, 9], observed bool [R, S], samples M, generator)
        -> state of R·M rows (row r·M + m), conditioned on the seed
    act(x_t [N, 151], state, generator) -> (y_t [N, 9], state)
    log_prob(x [R, T, 151], y [R, T, 9], observed [R, T], generator) -> [R] nats: the exact
        log p(y_obs | x) or, for a latent-variable model, its particle estimate
    """

    exact: bool = True
    name: str = "actor"

    def seed(self, x, y, observed, samples, generator):  # pragma: no cover - interface
        raise NotImplementedError

    def act(self, x_t, state, generator):  # pragma: no cover - interface
        raise NotImplementedError

    def log_prob(self, x, y, observed, generator=None):  # pragma: no cover - interface
        raise NotImplementedError


def _map_state(fn, state: Any) -> Any:
    from flymimic.nn.policies import map_state

    return map_state(fn, state)


class _ModelActor(Actor):
    """Shared normalisation for actors around a trained ``flymimic.nn`` model."""

    def __init__(self, model: torch.nn.Module, normaliser: Any = None):
        from flymimic.train.data import Normaliser

        self.model = model.eval()
        self.normaliser = normaliser if normaliser is not None else Normaliser()
        self.dtype = next(model.parameters()).dtype
        self.name = getattr(model, "name", type(model).__name__)

    def _x(self, x: torch.Tensor) -> torch.Tensor:
        return self.normaliser.normalise_inputs(torch.as_tensor(x).to(torch.float64)).to(self.dtype)

    def _y(self, y: torch.Tensor) -> torch.Tensor:
        return self.normaliser.normalise_targets(torch.as_tensor(y).to(torch.float64)).to(
            self.dtype
        )

    def _y_raw(self, y: torch.Tensor) -> torch.Tensor:
        return self.normaliser.denormalise_targets(y.to(torch.float64))

    def _log_jacobian(self, observed: torch.Tensor) -> torch.Tensor:
        """[R]: Σ over observed steps of −Σ_d log σ_d (raw density from normalised density)."""
        std = self.normaliser.target_std
        if std is None:
            return torch.zeros(observed.shape[0], dtype=torch.float64)
        per_step = -float(np.log(np.asarray(std, dtype=np.float64)).sum())
        return observed.to(torch.float64).sum(-1) * per_step

    @torch.no_grad()
    def act(self, x_t, state, generator):
        """One sampled action of a stochastic policy (vrnn, srnn) in raw units."""
        y, state = self.model.step(self._x(x_t), state, generator=generator)
        return self._y_raw(y), state


class VRNNActor(_ModelActor):
    """VRNN-PI: seeded by SMC filtering through q; ``log_prob`` is the IWAE/SMC estimate."""

    exact = False

    def __init__(
        self,
        model,
        normaliser=None,
        particles: int = 256,
        resample: str = "ess",
        ess_threshold: float = 0.5,
    ):
        super().__init__(model, normaliser)
        self.particles, self.resample, self.ess_threshold = particles, resample, ess_threshold

    @torch.no_grad()
    def seed(self, x, y, observed, samples, generator):
        from flymimic.nn.vrnn import systematic_resample

        rows = x.shape[0]
        if x.shape[1] == 0:
            return self.model.initial_state(rows * samples, dtype=self.dtype)
        est = self.model.bound(
            self._x(x),
            self._y(y),
            particles=samples,
            resample="ess",
            ess_threshold=self.ess_threshold,
            mask=observed,
            generator=generator,
        )
        # one posterior draw per continuation: resample the final cloud by its weights
        ancestors = systematic_resample(est.log_weights, generator)
        flat = (ancestors + torch.arange(rows).unsqueeze(1) * samples).reshape(-1)
        return _map_state(lambda s: s.index_select(0, flat), est.state)

    @torch.no_grad()
    def log_prob(self, x, y, observed, generator=None):
        est = self.model.bound(
            self._x(x),
            self._y(y),
            particles=self.particles,
            resample=self.resample,
            ess_threshold=self.ess_threshold,
            mask=observed,
            generator=generator,
        )
        self.last_ess = est.ess.mean().item()
        return est.log_marginal.to(torch.float64) + self._log_jacobian(observed)


class SRNNActor(_ModelActor):
    """The stochastic RNN baseline: teacher-forced seed, exact binned density."""

    @torch.no_grad()
    def seed(self, x, y, observed, samples, generator):
        xs, ys = self._x(x), self._y(y)
        state = self.model.initial_state(x.shape[0], dtype=self.dtype)
        for t in range(x.shape[1]):
            _, (s1, s2, _) = self.model.step(xs[:, t], state, generator=generator)
            state = (s1, s2, ys[:, t])  # feed the true action, not the sample
        return _map_state(lambda s: s.repeat_interleave(samples, 0), state)

    @torch.no_grad()
    def log_prob(self, x, y, observed, generator=None):
        lp = self.model.log_prob(self._x(x), self._y(y)).to(torch.float64)
        return (lp * observed).sum(-1) + self._log_jacobian(observed)


class GaussianActor(_ModelActor):
    """A deterministic zoo model with a Gaussian head (``gaussian_nll``): y ~ N(mean, e^{lv})."""

    @staticmethod
    def _split(out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_var = out.chunk(2, -1)
        return mean, log_var.clamp(-12.0, 12.0)  # the clamp of objectives.GaussianNLL

    @torch.no_grad()
    def seed(self, x, y, observed, samples, generator):
        if x.shape[1] == 0:
            state = self.model.initial_state(x.shape[0], dtype=self.dtype)
        else:
            _, state = self.model(self._x(x))
        return _map_state(lambda s: s.repeat_interleave(samples, 0), state)

    @torch.no_grad()
    def act(self, x_t, state, generator):
        out, state = self.model.step(self._x(x_t), state)
        mean, log_var = self._split(out)
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return self._y_raw(mean + (0.5 * log_var).exp() * eps), state

    @torch.no_grad()
    def log_prob(self, x, y, observed, generator=None):
        out, _ = self.model(self._x(x))
        mean, log_var = self._split(out.to(torch.float64))
        yn = self._y(y).to(torch.float64)
        lp = -0.5 * (log_var + (yn - mean) ** 2 / log_var.exp() + LOG_2PI)
        return (lp.sum(-1) * observed).sum(-1) + self._log_jacobian(observed)


class ReferenceActor(Actor):
    """The reference fly as a policy: its mode posterior after the seed is filtered exactly
    (forward algorithm) and sampled; ``log_prob`` is its exact likelihood (the floor)."""

    def __init__(self, behaviour: BehaviourConfig | str = "default"):
        self.fly = ReferenceFly(behaviour)
        self.name = "reference"

    @torch.no_grad()
    def seed(self, x, y, observed, samples, generator):
        x, y = torch.as_tensor(x, dtype=torch.float64), torch.as_tensor(y, dtype=torch.float64)
        if x.shape[1] == 0:
            return None
        log_init, log_trans = self.fly.log_transitions(x)
        emit = self.fly.log_emission(x, y) * observed[..., None].to(torch.float64)
        alpha = log_init[:, 0] + emit[:, 0]
        for t in range(1, x.shape[1]):
            alpha = torch.logsumexp(alpha[..., :, None] + log_trans[:, t], dim=-2) + emit[:, t]
        logits = alpha.log_softmax(-1).repeat_interleave(samples, 0)
        u = torch.rand(logits.shape, generator=generator, dtype=torch.float64)
        return torch.argmax(logits - torch.log(-torch.log(u.clamp_min(1e-300))), dim=-1)

    @torch.no_grad()
    def act(self, x_t, state, generator):
        return self.fly.act(torch.as_tensor(x_t, dtype=torch.float64), state, generator)

    @torch.no_grad()
    def log_prob(self, x, y, observed, generator=None):
        return self.fly.log_likelihood(
            torch.as_tensor(x, dtype=torch.float64),
            torch.as_tensor(y, dtype=torch.float64),
            observed,
        )


def actor_for(model: torch.nn.Module, normaliser: Any = None, particles: int = 256) -> Actor:
    """The actor of a trained model: vrnn, srnn, or a zoo model with a Gaussian head."""
    name = getattr(model, "name", "")
    if name == "vrnn":
        return VRNNActor(model, normaliser, particles=particles)
    if name == "srnn":
        return SRNNActor(model, normaliser)
    if getattr(model, "output_size", None) == 18:
        return GaussianActor(model, normaliser)
    raise ValueError(
        f"model {name!r} has {getattr(model, 'output_size', '?')} outputs; a "
        "deterministic model needs a Gaussian head (18 = [mean | log variance] "
        "of the 9 actions, objective gaussian_nll) to be sampled and scored"
    )


def actor_from_run(run: str | Path, particles: int = 256) -> Actor:
    """Load a run folder (or checkpoint) with ``flymimic.train.load_trained``; wrap it."""
    from flymimic.train import load_trained

    trained = load_trained(run)
    return actor_for(trained.model, trained.normaliser, particles=particles)


# ----------------------------------------------------------------------------- rollout
@dataclass
class Continuation:
    """Tracks of A seed sequences × M samples × F flies (numpy, float64).

    state [A, M, F, S+T+1, 9] (steps 0..S are the data's, then the samples');
    action [A, M, F, S+T, 9] (actual, after the wall); clipped [A, M, F, S+T];
    truth [A, F, L+1, 9] the data's own states for comparison (L <= S+T);
    """

    state: np.ndarray
    action: np.ndarray
    clipped: np.ndarray
    truth: np.ndarray
    seed_steps: int
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        import json

        path = Path(path)
        np.savez_compressed(
            path,
            state=self.state,
            action=self.action,
            clipped=self.clipped,
            truth=self.truth,
            seed_steps=self.seed_steps,
            meta=json.dumps(self.meta),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> Continuation:
        import json

        with np.load(path) as z:
            return cls(
                z["state"],
                z["action"],
                z["clipped"],
                z["truth"],
                int(z["seed_steps"]),
                json.loads(str(z["meta"])),
            )


def continue_tracks(
    actor: Actor,
    state: np.ndarray,
    perception: np.ndarray,
    action: np.ndarray,
    clipped: np.ndarray,
    seed_steps: int,
    steps: int,
    samples: int = 1,
    seed: int = 0,
    arena: Arena | None = None,
    vision: str = "inverse",
) -> Continuation:
    """Seed with the first ``seed_steps`` of each sequence and roll ``steps`` further.

    state [A, F, T0+1, 9], perception [A, F, T0, 151], action [A, F, T0, 9], clipped
    [A, F, T0] of A sequences (T0 >= seed_steps). Returns a :class:`Continuation`.
    """
    A, F, T0 = action.shape[:3]
    S, M = int(seed_steps), int(samples)
    if not 0 <= S <= T0:
        raise ValueError(f"seed_steps must be in [0, {T0}] (the data's length), got {S}")
    if M < 1 or steps < 0:
        raise ValueError(f"samples must be >= 1 and steps >= 0, got {M}, {steps}")
    arena = Arena() if arena is None else arena
    g = torch.Generator().manual_seed(int(seed))
    rows = lambda a: torch.as_tensor(np.ascontiguousarray(a[:, :, :S])).flatten(0, 1)  # noqa: E731
    policy_state = actor.seed(
        rows(perception).to(torch.float64), rows(action).to(torch.float64), ~rows(clipped), M, g
    )

    start = np.repeat(state[:, None, :, S], M, axis=1).reshape(A * M, F, 9)
    world = DishWorld(arena, vision)
    x = world.reset(seed, state=FlyState.from_stacked(torch.as_tensor(start, dtype=torch.float64)))
    states = np.empty((A, M, F, S + steps + 1, 9))
    actions = np.empty((A, M, F, S + steps, 9))
    clips = np.zeros((A, M, F, S + steps), dtype=bool)
    states[:, :, :, : S + 1] = state[:, None, :, : S + 1]
    actions[:, :, :, :S] = action[:, None, :, :S]
    clips[:, :, :, :S] = clipped[:, None, :, :S]
    for t in range(steps):
        # world order (a, m, f) <-> policy order (a, f, m)
        x_rows = x.view(A, M, F, -1).transpose(1, 2).reshape(A * F * M, -1)
        y, policy_state = actor.act(x_rows, policy_state, g)
        y_world = y.to(torch.float64).view(A, F, M, 9).transpose(1, 2).reshape(A * M, F, 9)
        x = world.step(y_world)
        assert world.state is not None and world.actual_actions is not None
        states[:, :, :, S + t + 1] = world.state.stack().numpy().reshape(A, M, F, 9)
        actions[:, :, :, S + t] = world.actual_actions.numpy().reshape(A, M, F, 9)
        clips[:, :, :, S + t] = world.clipped.numpy().reshape(A, M, F)
    L = min(T0, S + steps)
    meta = {
        "policy": actor.name,
        "seed": int(seed),
        "samples": M,
        "steps": int(steps),
        "seed_steps": S,
        "arena_radius": arena.radius,
        "arena_margin": arena.margin,
        "vision": vision,
    }
    return Continuation(states, actions, clips, np.array(state[:, :, : L + 1]), S, meta)


def continue_sequences(
    actor: Actor,
    seqs: list,
    seed_steps: int,
    steps: int,
    samples: int = 1,
    seed: int = 0,
    arena: Arena | None = None,
    vision: str = "inverse",
) -> Continuation:
    """:func:`continue_tracks` on dataset sequences (``flies.dataset.Sequence``), all cut to
    the length of the shortest, from their first frame."""
    T0 = min(s.action.shape[1] for s in seqs)
    stack = lambda name, n: np.stack([getattr(s, name)[:, :n] for s in seqs])  # noqa: E731
    return continue_tracks(
        actor,
        stack("state", T0 + 1),
        stack("perception", T0),
        stack("action", T0),
        stack("clipped", T0),
        seed_steps,
        steps,
        samples,
        seed,
        arena,
        vision,
    )


# ----------------------------------------------------------------------------- figure 3
def draw_continuation(c: Continuation, out: str | Path, sample: int = 0, columns: int = 4) -> Path:
    """Figure 3 of the paper: per seed sequence (column), one sampled continuation (top)
    and the data's own continuation (bottom), both flies in the dish."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    A = min(c.state.shape[0], columns)
    S = c.seed_steps
    R = float(c.meta.get("arena_radius", 65.0))
    styles = [  # (start arrow, seed track, continuation, end marker) per fly, as in Figure 3
        ("red", "black", "purple", "red"),
        ("blue", "gray", "orange", "blue"),
    ]
    fig, axes = plt.subplots(2, A, figsize=(3.0 * A, 6.2), squeeze=False, dpi=90)
    for a in range(A):
        for row, (tracks, label) in enumerate(
            [
                (c.state[a, sample], f"{c.meta.get('policy', 'model')} (sample {sample})"),
                (c.truth[a], "ground truth"),
            ]
        ):
            ax = axes[row, a]
            ax.add_patch(Circle((0, 0), R, fill=False, color="k", lw=1))
            for f in range(tracks.shape[0]):
                arrow, seed_c, cont_c, end_c = styles[f % 2]
                xy = tracks[f, :, :2]
                ax.plot(xy[: S + 1, 0], xy[: S + 1, 1], ".-", color=seed_c, ms=2, lw=0.8)
                ax.plot(xy[S:, 0], xy[S:, 1], ".-", color=cont_c, ms=2, lw=0.8)
                o = tracks[f, 0, 2]
                ax.annotate(
                    "",
                    xy=(xy[0, 0] + 6 * math.cos(o), xy[0, 1] + 6 * math.sin(o)),
                    xytext=(xy[0, 0], xy[0, 1]),
                    arrowprops={"arrowstyle": "->", "color": arrow, "lw": 1.5},
                )
                ax.plot(xy[-1, 0], xy[-1, 1], "x", color=end_c, ms=8, mew=2)
            ax.set_xlim(-R * 1.05, R * 1.05)
            ax.set_ylim(-R * 1.05, R * 1.05)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if a == 0:
                ax.set_ylabel(label)
            if row == 0:
                ax.set_title(f"seed sequence {a}", fontsize=9)
    fig.suptitle(f"{S} seed steps, {c.state.shape[3] - 1 - S} sampled steps", fontsize=10)
    return save_figure(fig, out)
