r"""The reference fly: a switching policy on the 151 perceptual values with an exact likelihood.

Each fly carries a discrete behaviour mode a_t (idle, walk, run, turn left/right, chase,
threat, climb in the ``default`` preset). From the perception x_t (paper's "inverse"
vision) it reads a few egocentric features

    d_wall  = 1 / max_k s^wall_k           distance to the nearest wall
    θ_wall  = centre angle of that slice    (egocentric, counter-clockwise from the heading)
    d_front = 1 / max_{k in 30..41} s^wall_k   wall distance within ±30° of the heading
    d_fly, θ_fly, d_fly_front               the same for the other fly (∞ if unseen)
    φ = (near_wall, near_fly, fly_ahead) = (relu(1 - d_wall/L_w), exp(-d_fly/L_f),
                                            near_fly · relu(cos θ_fly))

Modes switch with perception-dependent probabilities

    p(a_t = k | a_{t-1} = j, x_t) = softmax_k( log T_jk + Σ_m φ_m W_mk )
    p(a_1 = k | x_1)              = softmax_k( log π_k + Σ_m φ_m W_mk )

and the action is Gaussian with a mode- and perception-dependent mean, diagonal covariance:

    y_t | a_t=k, x_t ~ N(μ_k(x_t), diag σ_k(x_t)^2)
    μ_dori = turn_k + steer_fly_k θ_fly + steer_wall_k near_wall (θ_wall - sign(θ_wall) π/2)
    μ_fwd  = speed_k · brake,   brake = clip((d_front - stop)/slow, 0, 1)
                                     · clip((d_fly_front - fly_stop)/fly_slow, 0, 1)
    μ_lat  = -wall_repel_k near_wall sin θ_wall           (away from a wall at the side)
    μ_wing = κ_w (target_k - current),  μ_axis = κ_b (rest · scale_k - current)
    σ_fwd, σ_lat scaled by max(brake, brake_floor)       (slows down and steadies near a wall)

so wall following, approach/chase, wing threat when close, bouts and abrupt turns come from
the modes. Because the mode chain is the only hidden variable and the perception is given,
:meth:`ReferenceFly.log_likelihood` sums the modes out exactly
(:mod:`flymimic.flies.reference.forward`).
Steps where the wall clipped the motion are marked and left out (their y is marginalised).

Parameters live in :class:`BehaviourConfig`; ``PRESETS`` holds named ones, and
:func:`load_behaviour` reads one from YAML or JSON (unknown keys are refused by name).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from flymimic.common.config import ConfigError, from_dict, read_file
from flymimic.flies.reference.forward import forward_log_likelihood
from flymimic.flies.world.perception import FLIES, N_SLICES, SLICE_WIDTH, WALL

_LOG_2PI = math.log(2 * math.pi)
N_FEATURES = 3  # near_wall, near_fly, fly_ahead


@dataclass
class Mode:
    """One behaviour mode: its action mean, noise, and how perception drives entering it."""

    name: str
    speed: float = 0.0  # px/frame forward at full brake
    turn: float = 0.0  # rad/frame constant turn
    steer_fly: float = 0.0  # gain on θ_fly
    steer_wall: float = 0.0  # gain keeping the wall at the side
    wall_repel: float = 0.0  # px/frame lateral push off a wall at the side
    wing_ang: float = 0.2  # target wing angle magnitude (rad from the tail axis)
    wing_len: float = 6.0  # target wing length (px)
    major_scale: float = 1.0  # target major / rest major
    minor_scale: float = 1.0
    # σ of (d_ori, fwd, lat, d_wing_l_len, d_wing_l_ang, d_wing_r_len, d_wing_r_ang, d_major,
    # d_minor)
    sigma: list[float] = field(
        default_factory=lambda: [0.02, 0.05, 0.03, 0.1, 0.02, 0.1, 0.02, 0.05, 0.03]
    )
    initial: float = 1.0  # unnormalised p(a_1)
    drive: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # W[:, k] over φ


@dataclass
class BehaviourConfig:
    """A reference-fly regime. Lengths in pixels, angles in radians, one step = one frame."""

    modes: list[Mode]
    transitions: list[list[float]]  # T[j][k], rows need not be normalised
    wall_scale: float = 8.0  # L_w: near_wall grows inside this distance of the wall
    fly_scale: float = 8.0  # L_f
    stop: float = 1.5  # d_front at which forward motion stops
    slow: float = 8.0  # braking distance beyond ``stop``
    fly_stop: float = 6.0  # centre-to-body distance at which a fly stops before another
    fly_slow: float = 6.0
    brake_floor: float = 0.05
    wing_rate: float = 0.3  # κ_w per frame
    axis_rate: float = 0.1  # κ_b per frame
    rest_major: float = 10.0
    rest_minor: float = 4.0

    def __post_init__(self) -> None:
        K = len(self.modes)
        if K < 1:
            raise ConfigError("modes: at least one mode is needed")
        if len(self.transitions) != K or any(len(r) != K for r in self.transitions):
            raise ConfigError(f"transitions: must be {K}x{K} (one row per mode)")
        if any(v < 0 for r in self.transitions for v in r):
            raise ConfigError("transitions: entries must be >= 0")
        for i, m in enumerate(self.modes):
            if len(m.sigma) != 9 or min(m.sigma) <= 0:
                raise ConfigError(f"modes[{i}].sigma: mode {m.name!r} needs 9 positive values")
            if len(m.drive) != N_FEATURES:
                raise ConfigError(f"modes[{i}].drive: mode {m.name!r} needs {N_FEATURES} values")

    @property
    def mode_names(self) -> list[str]:
        return [m.name for m in self.modes]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "config") -> BehaviourConfig:
        """Build from plain data, strictly (:mod:`flymimic.common.config`)."""
        return from_dict(cls, d, where=source)


def _default_modes() -> list[Mode]:
    # Hand-set so tracks show the qualitative statistics the paper describes for Fly-vs-Fly
    # males (mostly idle, slow/fast bouts, abrupt turns, wall following, chasing, threat,
    # climbing); not fitted to data.
    s = [0.02, 0.05, 0.03, 0.08, 0.02, 0.08, 0.02, 0.03, 0.02]
    modes = [
        Mode("idle", sigma=[0.01, 0.02, 0.01, 0.05, 0.01, 0.05, 0.01, 0.02, 0.01], initial=5.0),
        Mode(
            "walk",
            speed=0.6,
            steer_wall=0.15,
            wall_repel=0.1,
            sigma=[0.06, 0.15, 0.05, *s[3:]],
            initial=2.0,
            drive=[1.0, 0.0, 0.0],
        ),
        Mode(
            "run",
            speed=2.5,
            steer_wall=0.25,
            wall_repel=0.2,
            sigma=[0.05, 0.4, 0.08, *s[3:]],
            initial=0.5,
            drive=[0.5, 0.0, 0.0],
        ),
        Mode("turn_left", turn=0.5, speed=0.1, sigma=[0.12, 0.05, 0.03, *s[3:]], initial=0.3),
        Mode("turn_right", turn=-0.5, speed=0.1, sigma=[0.12, 0.05, 0.03, *s[3:]], initial=0.3),
        Mode(
            "chase",
            speed=1.8,
            steer_fly=0.4,
            steer_wall=0.1,
            wall_repel=0.1,
            sigma=[0.08, 0.35, 0.08, *s[3:]],
            initial=0.2,
            drive=[0.0, 1.0, 2.0],
        ),
        Mode(
            "threat",
            speed=0.05,
            steer_fly=0.3,
            wing_ang=1.2,
            wing_len=7.0,
            sigma=[0.05, 0.05, 0.03, 0.15, 0.06, 0.15, 0.06, 0.03, 0.02],
            initial=0.1,
            drive=[0.0, 2.5, 0.5],
        ),
        Mode(
            "climb",
            speed=0.2,
            major_scale=0.7,
            minor_scale=1.15,
            sigma=[0.03, 0.08, 0.03, *s[3:7], 0.1, 0.05],
            initial=0.1,
            drive=[2.0, 0.0, 0.0],
        ),
    ]
    return modes


# Rows: from-mode; sticky diagonals give bouts of ~1/(1-p) frames.
_DEFAULT_TRANSITIONS = (
    # idle walk  run  tl   tr   chase threat climb
    [98.0, 1.0, 0.2, 0.3, 0.3, 0.1, 0.05, 0.05],  # idle
    [1.5, 95.0, 1.0, 1.0, 1.0, 0.3, 0.1, 0.1],  # walk
    [0.8, 2.5, 94.0, 1.0, 1.0, 0.5, 0.1, 0.1],  # run
    [10.0, 25.0, 5.0, 60.0, 0.0, 0.0, 0.0, 0.0],  # turn_left
    [10.0, 25.0, 5.0, 0.0, 60.0, 0.0, 0.0, 0.0],  # turn_right
    [3.0, 2.0, 1.0, 0.5, 0.5, 90.0, 1.0, 0.0],  # chase
    [4.0, 2.0, 1.0, 0.5, 0.5, 1.0, 90.0, 0.0],  # threat
    [1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 97.5],  # climb
)


def _default() -> BehaviourConfig:
    transitions = [list(row) for row in _DEFAULT_TRANSITIONS]
    return BehaviourConfig(modes=_default_modes(), transitions=transitions)


def _aggressive() -> BehaviourConfig:
    cfg = _default()
    for m in cfg.modes:
        if m.name == "chase":
            m.drive = [0.0, 2.5, 3.0]
        if m.name == "threat":
            m.drive = [0.0, 4.0, 1.0]
    return cfg


PRESETS = {"default": _default, "aggressive": _aggressive}


def load_behaviour(spec: str | Path) -> BehaviourConfig:
    """A preset by name (``PRESETS``) or a YAML/JSON file of :class:`BehaviourConfig` fields."""
    if str(spec) in PRESETS:
        return PRESETS[str(spec)]()
    path = Path(spec)
    if not path.exists():
        raise ConfigError(
            f"behaviour {str(spec)!r} is neither a preset {sorted(PRESETS)} nor a file"
        )
    data = read_file(path)
    return BehaviourConfig.from_dict(data, source=str(path))


def _slice_angle(k: torch.Tensor) -> torch.Tensor:
    """Egocentric centre angle of slice index ``k``, wrapped into [-π, π)."""
    a = math.pi - (k.to(torch.float64) + 0.5) * SLICE_WIDTH
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


class ReferenceFly:
    """Switching policy on perception ``x`` [..., 151]; sampling and exact log-likelihood."""

    def __init__(self, config: BehaviourConfig | str = "default") -> None:
        self.config = load_behaviour(config) if isinstance(config, str) else config
        c = self.config
        self.K = len(c.modes)
        t = torch.tensor(c.transitions, dtype=torch.float64)
        self.log_T = torch.log(t / t.sum(dim=1, keepdim=True))
        pi = torch.tensor([m.initial for m in c.modes], dtype=torch.float64)
        self.log_pi = torch.log(pi / pi.sum())
        self.W = torch.tensor([m.drive for m in c.modes], dtype=torch.float64).T  # [3, K]
        self.sigma = torch.tensor([m.sigma for m in c.modes], dtype=torch.float64)  # [K, 9]
        col = lambda name: torch.tensor([getattr(m, name) for m in c.modes], dtype=torch.float64)  # noqa: E731
        self.p = {
            n: col(n)
            for n in (
                "speed",
                "turn",
                "steer_fly",
                "steer_wall",
                "wall_repel",
                "wing_ang",
                "wing_len",
                "major_scale",
                "minor_scale",
            )
        }

    # -- perception features -------------------------------------------------------------
    def features(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Egocentric features of ``x`` [..., 151] (each [...])."""
        c = self.config
        x = x.to(torch.float64)
        wall, fly = x[..., WALL], x[..., FLIES]
        w_max, w_arg = wall.max(dim=-1)
        d_wall = 1.0 / w_max.clamp_min(1e-9)
        d_front = 1.0 / wall[..., 30:42].amax(dim=-1).clamp_min(1e-9)
        f_max, f_arg = fly.max(dim=-1)
        seen = f_max > 0
        d_fly = torch.where(seen, 1.0 / f_max.clamp_min(1e-9), torch.full_like(f_max, math.inf))
        th_wall = _slice_angle(w_arg)
        th_fly = torch.where(seen, _slice_angle(f_arg), torch.zeros_like(f_max))
        near_wall = torch.relu(1.0 - d_wall / c.wall_scale)
        near_fly = torch.exp(-d_fly / c.fly_scale)
        fly_ahead = near_fly * torch.relu(torch.cos(th_fly))
        brake = torch.clamp((d_front - c.stop) / c.slow, 0.0, 1.0)
        f_front = fly[..., 30:42].amax(dim=-1)
        d_fly_front = torch.where(
            f_front > 0, 1.0 / f_front.clamp_min(1e-9), torch.full_like(f_front, math.inf)
        )
        brake = brake * torch.clamp((d_fly_front - c.fly_stop) / c.fly_slow, 0.0, 1.0)
        return {
            "phi": torch.stack([near_wall, near_fly, fly_ahead], dim=-1),
            "near_wall": near_wall,
            "th_wall": th_wall,
            "th_fly": th_fly,
            "brake": brake,
            "body": x[..., 2 * N_SLICES :],
        }

    def log_transitions(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(log p(a_1 | x) [..., K], log p(a_t | a_{t-1}, x) [..., K, K] indexed [j, k])."""
        drive = self.features(x)["phi"] @ self.W  # [..., K]
        log_init = torch.log_softmax(self.log_pi + drive, dim=-1)
        log_trans = torch.log_softmax(self.log_T + drive[..., None, :], dim=-1)
        return log_init, log_trans

    def emission(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-mode Gaussian mean and σ of the action, each [..., K, 9]."""
        c, p = self.config, self.p
        f = self.features(x)
        body = f["body"]  # ori, wl_len, wl_ang, wr_len, wr_ang, major, minor
        nw, thw, thf, brake = (f[k][..., None] for k in ("near_wall", "th_wall", "th_fly", "brake"))
        side = torch.where(thw >= 0, 1.0, -1.0)
        d_ori = p["turn"] + p["steer_fly"] * thf + p["steer_wall"] * nw * (thw - side * math.pi / 2)
        fwd = p["speed"] * brake
        lat = -p["wall_repel"] * nw * torch.sin(thw)
        kw, kb = c.wing_rate, c.axis_rate
        mean = torch.stack(
            [
                d_ori,
                fwd,
                lat,
                kw * (p["wing_len"] - body[..., 1:2]),
                kw * (-p["wing_ang"] - body[..., 2:3]),
                kw * (p["wing_len"] - body[..., 3:4]),
                kw * (p["wing_ang"] - body[..., 4:5]),
                kb * (c.rest_major * p["major_scale"] - body[..., 5:6]),
                kb * (c.rest_minor * p["minor_scale"] - body[..., 6:7]),
            ],
            dim=-1,
        )
        scale = torch.ones_like(mean)
        steady = torch.clamp(brake, min=c.brake_floor)[..., None]
        scale[..., 1:3] = steady.expand(*steady.shape[:-1], 2)
        return mean, self.sigma * scale

    def log_emission(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """log N(y | μ_k(x), σ_k(x)) for every mode: x [..., 151], y [..., 9] -> [..., K]."""
        mean, sd = self.emission(x)
        z = (y.to(torch.float64)[..., None, :] - mean) / sd
        return (-0.5 * z * z - torch.log(sd) - 0.5 * _LOG_2PI).sum(dim=-1)

    # -- sampling ------------------------------------------------------------------------
    def act(
        self, x: torch.Tensor, prev_mode: torch.Tensor | None, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample (action [..., 9], mode [...] int64) given x [..., 151] and the previous mode."""
        log_init, log_trans = self.log_transitions(x)
        if prev_mode is None:
            logits = log_init
        else:
            idx = prev_mode[..., None, None].expand(*prev_mode.shape, 1, self.K)
            logits = torch.gather(log_trans, -2, idx).squeeze(-2)
        u = torch.rand(logits.shape, generator=generator, dtype=torch.float64)
        mode = torch.argmax(logits - torch.log(-torch.log(u.clamp_min(1e-300))), dim=-1)
        mean, sd = self.emission(x)
        gi = mode[..., None, None].expand(*mode.shape, 1, 9)
        mu = torch.gather(mean, -2, gi).squeeze(-2)
        s = torch.gather(sd, -2, gi).squeeze(-2)
        eps = torch.randn(mu.shape, generator=generator, dtype=torch.float64)
        return mu + s * eps, mode

    # -- likelihood ----------------------------------------------------------------------
    def log_likelihood(
        self, x: torch.Tensor, y: torch.Tensor, observed: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Exact log p(y_{1:T} | x_{1:T}) with modes summed out.

        x: [..., T, 151], y: [..., T, 9], observed: bool [..., T] (False = clipped step, its
        y left out). Returns [...] in nats.
        """
        log_init, log_trans = self.log_transitions(x)
        return forward_log_likelihood(
            log_init[..., 0, :], log_trans, self.log_emission(x, y), observed
        )
