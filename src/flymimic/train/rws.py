"""Objectives for stochastic policies: reweighted wake-sleep (IWAE or SMC), the relaxed
ELBO/IWAE, and the exact NLL of a policy that has one.

Reweighted wake-sleep (the flies paper, section 2.1, after Le et al. 2018) learns θ and φ by
two objectives and two optimisers (``optimisers()`` -> theta, phi):

* **wake-θ**: maximise the IWAE bound (eq. 5) with K particles z^k ~ q_φ,

      L_K = log (1/K) Σ_k w^k,   w^k = p_θ(z^k, y) / q_φ(z^k | y)     term ``loss`` = −L_K / frames

  The samples are exact draws with no gradient and q reads h_t through a stop-gradient
  (``VRNN.propose``), so ∇θ L_K = Σ_k w̄^k ∇θ log p_θ(z^k, y), w̄ = w / Σ w: no score term.
* **wake-φ**: minimise KL(p_θ(z|y) || q_φ(z|y)) (eq. 6-7), whose gradient is estimated with
  the self-normalised weights, detached:

      ∇φ ≈ −Σ_k w̄^k ∇φ log q_φ(z^k | y)                              term ``wake_phi_loss``

  The expectation is under p, not q, so there is no score-function term, even for discrete z.

``rws`` is the paper's trainer: plain importance sampling over the whole window
(``VRNN.bound(resample="never")``), K proposals per sequence, the self-normalised trajectory
weights in both gradients, no resampling (K = 1: w̄ = 1, the single-sample ELBO's θ gradient
and the wake-φ gradient of q's log-density at its own draw). Over 200 steps its weights
degenerate (the logged ``ess`` — ESS / K of the trajectory weights — falls towards 1/K).
``rws_smc`` is the sequential Monte Carlo version: particles are resampled
whenever ESS / K falls below ``ess_threshold``; the bound is the SMC estimate of log p(y) and
wake-φ uses each step's filtering weights (see ``VRNN.bound``); ``ess`` is then the mean over
steps of ESS / K before resampling and ``resample_rate`` the fraction of steps resampled.

``relaxed_iwae`` / ``relaxed_elbo`` (K = 1) are the comparison of the paper's section 2.1: one
optimiser, all parameters, reparameterised Gaussians and Concrete / Gumbel-softmax discrete
latents (temperature ``temperature``), the bound differentiated end to end.

``exact_nll``: −log p(y | x) per frame for a policy with an exact ``log_prob`` (the stochastic
RNN baseline, −log bin width included).

All terms are per real frame (``mask``), so they compare across window lengths.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from flymimic.train.objectives import OBJECTIVES, Objective


def _frames(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    return batch["mask"].sum().clamp_min(1.0)


def _timespans(model: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor | None:
    return batch["timespans"] if getattr(model, "continuous_time", False) else None


def _needs(model: nn.Module, method: str, objective: str) -> None:
    if not hasattr(model, method):
        raise TypeError(
            f"objective {objective!r} needs a model with `{method}` (vrnn, srnn); "
            f"got {type(model).__name__}"
        )


class ReweightedWakeSleep(Objective):
    """θ by the IWAE bound, φ by wake-φ; see the module docstring."""

    name = "rws"
    resample: Literal["never", "ess", "always"] = "never"

    def __init__(self, particles: int = 8, ess_threshold: float = 0.5):
        # K is not given in the paper; 8 keeps a 200-step window affordable on CPU
        self.particles = particles
        self.ess_threshold = ess_threshold

    def optimisers(self, model):
        _needs(model, "phi_parameters", self.name)
        return {
            "theta": (model.theta_parameters(), "loss"),
            "phi": (model.phi_parameters(), "wake_phi_loss"),
        }

    def __call__(self, model, batch):
        _needs(model, "bound", self.name)
        estimate = model.bound(
            batch["inputs"],
            batch["targets"],
            particles=self.particles,
            resample=self.resample,
            ess_threshold=self.ess_threshold,
            mask=batch["mask"],
            timespans=_timespans(model, batch),
        )
        frames = _frames(batch)
        if self.resample == "never":
            ess = estimate.final_ess.mean()
        else:
            real = batch["mask"]
            ess = (estimate.ess * real).sum() / frames
        return {
            "loss": -estimate.log_marginal.sum() / frames,
            "wake_phi_loss": -estimate.wake_phi.sum() / frames,
            "ess": ess.detach(),
            "resample_rate": ((estimate.resampled * batch["mask"]).sum() / frames).detach(),
        }


class ReweightedWakeSleepSMC(ReweightedWakeSleep):
    """Reweighted wake-sleep with SMC: resample when ESS / K < ``ess_threshold``."""

    name = "rws_smc"
    resample = "ess"


class RelaxedIWAE(Objective):
    """The relaxed (Concrete / Gumbel-softmax) IWAE bound, maximised over all parameters."""

    name = "relaxed_iwae"

    def __init__(self, particles: int = 8, temperature: float = 0.5):
        # temperature: Maddison et al. (2017) suggest 2/3 for q and 1/2 for the prior; one
        # shared value keeps p and q on the same relaxed space
        self.particles = particles
        self.temperature = temperature

    def __call__(self, model, batch):
        _needs(model, "bound", self.name)
        estimate = model.bound(
            batch["inputs"],
            batch["targets"],
            particles=self.particles,
            mask=batch["mask"],
            timespans=_timespans(model, batch),
            detach_proposal_input=False,
            relaxed_temperature=self.temperature,
        )
        return {
            "loss": -estimate.log_marginal.sum() / _frames(batch),
            "ess": estimate.final_ess.mean().detach(),
        }


class RelaxedELBO(RelaxedIWAE):
    """The relaxed ELBO: the relaxed IWAE bound with one particle."""

    name = "relaxed_elbo"

    def __init__(self, particles: int = 1, temperature: float = 0.5):
        super().__init__(particles, temperature)


class ExactNLL(Objective):
    """−log p(y | x) per frame for a policy with an exact ``log_prob(x, y) -> [B, T]``."""

    name = "exact_nll"

    def __call__(self, model, batch):
        _needs(model, "log_prob", self.name)
        log_p = model.log_prob(
            batch["inputs"], batch["targets"], timespans=_timespans(model, batch)
        )
        return {"loss": -(log_p * batch["mask"]).sum() / _frames(batch)}


STOCHASTIC_OBJECTIVES: tuple[type[Objective], ...] = (
    ReweightedWakeSleep,
    ReweightedWakeSleepSMC,
    RelaxedIWAE,
    RelaxedELBO,
    ExactNLL,
)
for _cls in STOCHASTIC_OBJECTIVES:
    OBJECTIVES.add(_cls.name, _cls)
