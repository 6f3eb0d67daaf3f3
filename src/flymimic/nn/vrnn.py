"""VRNN-PI: a variational RNN with perceptual inputs, the flies paper's stochastic policy
(section 3.2).

Per agent and step t (paper's symbols -> this module's names)::

    h_t  = γ_ψ(h_{t-1}, [x_t, y_{t-1}, z_{t-1}])      self.recurrence  (any flymimic.nn model)
    z_t  ~ p_θ1(z_t | h_t)                             self.prior       -> LatentSpace params
    y_t  ~ p_θ2(y_t | h_t, z_t)                        self.decoder     -> ActionDecoder params
    q_φ(z_t | h_t, x_t, y_t)  (or | h_t, x_t)          self.proposal    -> LatentSpace params

    log p(y_{1:T} | x_{1:T}) = log E_q[ Π_t p(z_t|h_t) p(y_t|h_t,z_t) / q(z_t|h_t,x_t,y_t) ]
                                                                                (eq. 8, 9)

**What the proposal reads** (``proposal``). ``action`` (the default): q(z_t | h_t, x_t, y_t),
the action z_t has to explain included; ``paper``: q(z_t | h_t, x_t), eq. 9 as written. γ
already reads x_t, so the paper's q knows nothing the prior p(z_t | h_t) does not: wake-φ fits
it to the posterior averaged over the actions (the prior itself, for a model that fits the
data), and the importance weights (and SMC's resampling) do all the work of steering the
particles towards the action that was taken.

**Recurrence.** γ is built as ``flymimic.nn.build(recurrence, x + y + z_enc, hidden_size,
**recurrence_hparams)`` and h_t is its output (for ``gru`` with ``units == hidden_size``, the
default, the readout is the identity and h_t is the GRU state, as in the paper). CfC, LTC,
NCP or LSTM work the same way, which gives stochastic *liquid* policies; continuous-time
recurrences get the timespans.

**Latents** (``latent``; sizes from section 4, chosen so every variant feeds γ 120 numbers):

* ``gaussian``: a diagonal Gaussian of ``gaussian_size`` (120) dimensions;
* ``discrete``: ``discrete_size`` (60) variables of ``discrete_classes`` (2) classes, one-hot
  encoded. ``discrete_kind="bernoulli"`` (needs 2 classes) has one logit a per variable
  (categorical logits [0, a]); ``"categorical"`` has one logit per class (K-way groups);
* ``mixed``: a 60-d Gaussian and 30 binary variables; ``latent_coupling`` says how the two
  parts relate: ``independent`` (the default), the product p(z_g | h) p(z_d | h), or
  ``conditional``, p(z_d | h) p(z_g | h, z_d), the Gaussian's mean and scale moved by a linear
  map of the one-hot z_d (in the prior and in the proposal; see ``LatentSpace``).

**Action decoder** (``decoder``): a diagonal Gaussian, or a mixture of
``mixture_components`` diagonal Gaussians.

On top of the step interface of every ``flymimic.nn`` model this adds:

* ``step`` / ``forward`` / ``sample``: ancestral sampling from the prior (the policy acting);
  ``feed_back`` puts the action a world executed in place of the sampled one;
* ``propose``: one teacher-forced step with z_t drawn from (or given to) q, returning
  log p(z_t|h_t), log p(y_t|h_t,z_t), log q(z_t|...);
* ``bound``: the importance-sampling (IWAE, eq. 5) or SMC estimate of log p(y_{1:T}|x_{1:T})
  with K particles, the wake-φ surrogate (eq. 6-7) and the effective sample sizes. The
  training objectives of ``flymimic.train.rws`` are thin wrappers around it, and the same pass
  filters the latent state through q to seed a closed-loop continuation.

**SMC** (``bound(resample="ess")``): the weights accumulate, and after any step whose ESS / K
falls below ``ess_threshold`` that row's particles are resampled (systematic) and its weights
reset; log Ẑ = Σ over the segments between resamplings of log (1/K) Σ_k W^k (unbiased for
p(y) in Ẑ). Over 200 steps the trajectory weights degenerate, so wake_phi uses the filtering
weights of each step: Σ_t Σ_k w̄_t^k log q(z_t^k | ...), w̄_t ∝ W_{t-1}^k w_t^k — each
q(z_t|...) is fitted to p(z_t | z_{<t}, y_{≤t}), the best a proposal that sees y_t but not the
future can do. ``"always"`` resamples after every step. Gradients of log Ẑ hold the
resampling indices fixed (the usual biased-but-low-variance choice).

Built by ``flymimic.nn.build_policy("vrnn", input_size=|x|, output_size=|y|, **Config fields)``
(the stochastic-policy registry, ``flymimic.nn.policies``); checkpoints have kind
``stochastic_policy`` and ``flymimic.load`` rebuilds them. ``theta_parameters()`` (ψ and θ:
γ, prior, decoder) and ``phi_parameters()`` (the proposal) split the parameters for the two
optimisers of reweighted wake-sleep. γ counts as θ: the paper's γ_ψ belongs to the generative
model, and q only reads h_t (through a stop-gradient in wake-sleep, see ``propose``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from flymimic.nn.base import SequenceModel, State, build
from flymimic.nn.policies import gumbel, map_state, normal, register_policy, uniform

LOG_2PI = math.log(2 * math.pi)


# ----------------------------------------------------------------------------- config
@dataclass
class VRNNConfig:
    recurrence: str = "gru"  # section 3.2: γ is a GRU
    """the recurrence γ: any flymimic.nn model name (gru, lstm, cfc, ltc, ncp, ...)"""
    recurrence_hparams: dict[str, Any] = field(default_factory=dict)
    """fields of that model's Config (e.g. {units: 128})"""
    hidden_size: int = 128  # not given in the paper; the GRU's default width
    """size of h_t, γ's output"""
    latent: Literal["gaussian", "discrete", "mixed"] = "mixed"  # section 4: mixed is best
    gaussian_size: int | None = None
    """Gaussian latent dimensions; None: 120 (gaussian) or 60 (mixed), section 4"""
    discrete_size: int | None = None
    """discrete latent variables; None: 60 (discrete) or 30 (mixed), section 4"""
    discrete_classes: int = 2  # section 4: binary variables, one-hot encoded
    discrete_kind: Literal["bernoulli", "categorical"] = "bernoulli"
    """bernoulli: one logit per (binary) variable; categorical: one logit per class"""
    decoder: Literal["gaussian", "mixture"] = "gaussian"
    mixture_components: int = 5
    """components of the mixture-of-Gaussians action decoder"""
    head_units: int = 128
    """width of the hidden layers of the prior, proposal and decoder networks"""
    head_layers: int = 1
    """hidden layers of each of those networks (0: a linear map)"""
    min_std: float = 1e-3
    """floor added to every standard deviation (softplus(raw) + min_std)"""
    proposal: Literal["action", "paper"] = "action"
    """what q reads: action: q(z_t | h_t, x_t, y_t); paper: q(z_t | h_t, x_t), eq. 9"""
    latent_coupling: Literal["independent", "conditional"] = "independent"
    """mixed latent: independent: p(z_g) p(z_d); conditional: p(z_d) p(z_g | z_d)"""


# ----------------------------------------------------------------------------- distributions
def _std(raw: torch.Tensor, min_std: float) -> torch.Tensor:
    return F.softplus(raw) + min_std


def _gaussian_log_prob(z: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Σ over the last axis of log N(z; mean, std²)."""
    return (-0.5 * ((z - mean) / std) ** 2 - std.log() - 0.5 * LOG_2PI).sum(-1)


def exp_concrete_log_prob(
    value: torch.Tensor, logits: torch.Tensor, temperature: float
) -> torch.Tensor:
    """log density of the ExpConcrete (log-space Gumbel-softmax) distribution, summed over groups.

    value, logits: [..., groups, classes]; value lies on the log-simplex (logsumexp = 0).
    Maddison et al. (2017), appendix: log (K-1)! + (K-1) log τ + Σ_k (α_k - τ v_k)
    - K logsumexp_k(α_k - τ v_k), with α = log-softmax(logits).
    """
    k = logits.shape[-1]
    a = logits.log_softmax(-1) - temperature * value
    log_p = math.lgamma(k) + (k - 1) * math.log(temperature) + a.sum(-1) - k * a.logsumexp(-1)
    return log_p.sum(-1)


class LatentSpace:
    """The latent z_t: [gaussian part | discrete part one-hot encoded], and its distributions.

    Parameters (what prior and proposal output), per row: [mean G | raw std G | logits], with
    D logits (bernoulli) or D*C logits (categorical). The encoding fed to γ and the decoder is
    [z_gauss G | one-hot D*C]. A Bernoulli variable with logit a is the 2-class categorical with
    logits [0, a], so sampling, densities and the Concrete relaxation share one code path.

    **Coupling.** ``conditional=False``: the product p(z_g) p(z_d) of the two parts.
    ``conditional=True`` (needs both parts): p(z_d) p(z_g | z_d), the Gaussian's
    [mean | raw std] being the network's plus a linear map of the one-hot z_d::

        [mean | raw std](z_d) = params[:2G] + A onehot(z_d)           A: [2G, D*C]

    A is the ``coupling`` module (:meth:`new_coupling`), one for the prior and one for the
    proposal, passed to every method below. That is the density a head whose last linear layer
    reads [hidden features, onehot(z_d)] for its Gaussian outputs would have: each discrete
    configuration moves the Gaussian's mean and scale. Sampling draws z_d, then z_g given it;
    log p(z) = log p(z_d) + log N(z_g; mean(z_d), std(z_d)²), normalised for every z_d.
    """

    def __init__(
        self,
        gaussian: int,
        discrete: int,
        classes: int,
        kind: str,
        min_std: float,
        conditional: bool = False,
    ):
        if gaussian < 0 or discrete < 0 or gaussian + discrete == 0:
            raise ValueError(
                f"vrnn: the latent needs at least one variable, got "
                f"gaussian_size={gaussian}, discrete_size={discrete}"
            )
        if discrete and classes < 2:
            raise ValueError(f"vrnn: discrete_classes must be >= 2, got {classes}")
        if kind == "bernoulli" and discrete and classes != 2:
            raise ValueError(
                f"vrnn: discrete_kind 'bernoulli' needs discrete_classes=2, got "
                f"{classes}; use discrete_kind 'categorical' for K-way groups"
            )
        if conditional and not (gaussian and discrete):
            raise ValueError(
                f"vrnn: latent_coupling 'conditional' needs a Gaussian and a discrete part "
                f"(latent 'mixed'), got gaussian_size={gaussian}, discrete_size={discrete}"
            )
        self.gaussian, self.discrete, self.classes, self.kind = gaussian, discrete, classes, kind
        self.min_std, self.conditional = min_std, conditional
        logits = discrete if kind == "bernoulli" else discrete * classes
        self.param_size = 2 * gaussian + logits
        self.size = gaussian + discrete * classes

    def new_coupling(self) -> nn.Linear | None:
        """A fresh map A: onehot(z_d) [D*C] -> shift of [mean G | raw std G], zero at the start
        (the conditional latent starts as the independent product); None when independent."""
        if not self.conditional:
            return None
        coupling = nn.Linear(self.discrete * self.classes, 2 * self.gaussian, bias=False)
        nn.init.zeros_(coupling.weight)
        return coupling

    def _logits(self, params: torch.Tensor) -> torch.Tensor:
        """The discrete part's logits [..., D, C]."""
        logits = params[..., 2 * self.gaussian :]
        if self.kind == "bernoulli":
            return torch.stack([torch.zeros_like(logits), logits], -1)
        return logits.reshape(*logits.shape[:-1], self.discrete, self.classes)

    def _gaussian(
        self,
        params: torch.Tensor,
        one_hot: torch.Tensor | None = None,
        coupling: nn.Module | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The Gaussian part's (mean, std) [..., G], given the discrete part's (relaxed) one-hot
        [..., D*C] when the latent is conditional."""
        g = self.gaussian
        raw = params[..., : 2 * g]
        if self.conditional:
            if coupling is None or one_hot is None:
                raise ValueError("vrnn: a conditional latent needs its coupling and z_d")
            raw = raw + coupling(one_hot)
        return raw[..., :g], _std(raw[..., g:], self.min_std)

    def _split(self, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mean, std, logits) of an independent latent; a conditional latent's Gaussian has no
        parameters before its discrete part is drawn, so it is refused."""
        if self.conditional:
            raise ValueError(
                "vrnn: a latent with latent_coupling 'conditional' has no Gaussian parameters "
                "before its discrete draw; this reader handles the independent latent only"
            )
        mean, std = self._gaussian(params)
        return mean, std, self._logits(params)

    def _one_hot(self, z: torch.Tensor) -> torch.Tensor:
        return z[..., self.gaussian :].reshape(*z.shape[:-1], self.discrete, self.classes)

    def sample(
        self,
        params: torch.Tensor,
        generator: torch.Generator | None = None,
        coupling: nn.Module | None = None,
    ) -> torch.Tensor:
        """An exact (not reparameterised) sample, encoded: [N, size]; no gradient flows. The
        Gaussian noise is drawn before the discrete part's, whatever the coupling."""
        params = params.detach()
        noise = None
        if self.gaussian:
            noise = normal((*params.shape[:-1], self.gaussian), params, generator)
        one_hot = None
        if self.discrete:
            logits = self._logits(params)
            index = (logits + gumbel(logits.shape, logits, generator)).argmax(-1)
            one_hot = F.one_hot(index, self.classes).to(params.dtype).flatten(-2)
        parts = []
        if self.gaussian:
            with torch.no_grad():
                mean, std = self._gaussian(params, one_hot, coupling)
            parts.append(mean + std * noise)
        if one_hot is not None:
            parts.append(one_hot)
        return torch.cat(parts, -1)

    def log_prob(
        self, params: torch.Tensor, z: torch.Tensor, coupling: nn.Module | None = None
    ) -> torch.Tensor:
        """log density (Gaussian part, given z_d if conditional) times mass (discrete part) of
        encoded z: [N]."""
        g = self.gaussian
        if not self.conditional:
            return _latent_log_density(self, params, z) - 0.5 * g * LOG_2PI
        mean, std = self._gaussian(params, z[..., g:], coupling)
        return _gaussian_log_prob(z[..., :g], mean, std) + _discrete_log_mass(
            self, params[..., 2 * g :], z
        )

    def relaxed_sample(
        self,
        params: torch.Tensor,
        temperature: float,
        generator: torch.Generator | None = None,
        coupling: nn.Module | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised sample: (encoded z [N, size], the value its density is of).

        The Gaussian part is mean + std ε; each discrete group is the Gumbel-softmax
        softmax((logits + g) / τ), whose density is taken in log space (ExpConcrete) on
        v = log_softmax((logits + g) / τ), the stable form of Maddison et al. (2017).
        value: [N, G + D*C] = [z_gauss | v]. A conditional Gaussian reads the relaxed one-hot
        exp(v) (a proper density on (v, z_gauss) all the same).
        """
        noise = None
        if self.gaussian:
            noise = normal((*params.shape[:-1], self.gaussian), params, generator)
        soft, v = None, None
        if self.discrete:
            logits = self._logits(params)
            g = gumbel(logits.shape, logits, generator)
            v = ((logits + g) / temperature).log_softmax(-1).flatten(-2)
            soft = v.exp()
        parts, encoded = [], []
        if self.gaussian:
            mean, std = self._gaussian(params, soft, coupling)
            z_gauss = mean + std * noise
            parts.append(z_gauss)
            encoded.append(z_gauss)
        if v is not None:
            parts.append(v)
            encoded.append(soft)
        return torch.cat(encoded, -1), torch.cat(parts, -1)

    def relaxed_log_prob(
        self,
        params: torch.Tensor,
        value: torch.Tensor,
        temperature: float,
        coupling: nn.Module | None = None,
    ) -> torch.Tensor:
        """log density of a ``relaxed_sample`` value under these parameters: [N]."""
        total = params.new_zeros(params.shape[:-1])
        v = value[..., self.gaussian :]
        if self.gaussian:
            mean, std = self._gaussian(params, v.exp() if self.discrete else None, coupling)
            total = total + _gaussian_log_prob(value[..., : self.gaussian], mean, std)
        if self.discrete:
            logits = self._logits(params)
            total = total + exp_concrete_log_prob(v.reshape(logits.shape), logits, temperature)
        return total


class ActionDecoder:
    """p(y_t | h_t, z_t): a diagonal Gaussian [mean D | raw std D], or a mixture of M of them
    [logits M | means M*D | raw stds M*D]."""

    def __init__(self, size: int, kind: str, components: int, min_std: float):
        if kind == "mixture" and components < 1:
            raise ValueError(f"vrnn: mixture_components must be >= 1, got {components}")
        self.size, self.kind, self.min_std = size, kind, min_std
        self.components = components if kind == "mixture" else 1
        self.param_size = 2 * size if kind == "gaussian" else components * (1 + 2 * size)

    def _split(self, params: torch.Tensor):
        if self.kind == "gaussian":
            mean, raw = params.chunk(2, -1)
            return (
                params.new_zeros(*params.shape[:-1], 1),
                mean.unsqueeze(-2),
                _std(raw, self.min_std).unsqueeze(-2),
            )
        m, d = self.components, self.size
        logits = params[..., :m]
        mean = params[..., m : m + m * d].reshape(*params.shape[:-1], m, d)
        std = _std(params[..., m + m * d :], self.min_std).reshape(*params.shape[:-1], m, d)
        return logits, mean, std

    def log_prob(self, params: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """log p(y): [N] for params [N, param_size], y [N, size]."""
        return _action_log_density(self, params, y)

    def mean(self, params: torch.Tensor) -> torch.Tensor:
        logits, mean, _ = self._split(params)
        return (logits.softmax(-1).unsqueeze(-1) * mean).sum(-2)

    def sample(
        self, params: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        logits, mean, std = self._split(params.detach())
        if self.components > 1:
            k = (logits + gumbel(logits.shape, logits, generator)).argmax(-1)
            index = k[..., None, None].expand(*k.shape, 1, self.size)
            mean, std = mean.gather(-2, index), std.gather(-2, index)
        mean, std = mean[..., 0, :], std[..., 0, :]
        return mean + std * normal(mean.shape, mean, generator)


def _mlp(inputs: int, outputs: int, units: int, layers: int) -> nn.Module:
    modules: list[nn.Module] = []
    for _ in range(layers):
        modules += [nn.Linear(inputs, units), nn.ELU()]
        inputs = units
    modules.append(nn.Linear(inputs, outputs))
    return nn.Sequential(*modules)


# ----------------------------------------------------------------------------- state helpers
class VRNNState(NamedTuple):
    """What step t needs from step t-1: γ's state, z_{t-1} (encoded) and y_{t-1}."""

    recurrent: State
    z: torch.Tensor
    y: torch.Tensor


@dataclass
class ParticleEstimate:
    """What :meth:`VRNN.bound` returns, per sequence (B rows) unless said otherwise."""

    log_marginal: torch.Tensor
    """[B] the estimate log Ẑ of log p(y_{1:T} | x_{1:T}): IWAE (eq. 5) or SMC; a lower bound
    in expectation; differentiable in θ (and in φ for the relaxed objective)"""
    wake_phi: torch.Tensor
    """[B] Σ w̄ log q: the wake-φ surrogate (eq. 6-7) with the weights w̄ detached"""
    log_weights: torch.Tensor
    """[B, K] final (unnormalised) log weights, detached"""
    ess: torch.Tensor
    """[B, T] effective sample size / K of the normalised weights after each step"""
    resampled: torch.Tensor
    """[B, T] 1 where the particles were resampled after that step"""
    state: VRNNState
    """state of all B*K particles after the last step (rows b*K .. b*K+K-1 belong to row b)"""
    latents: torch.Tensor | None = None
    """[B, K, T, z_enc] the sampled z of each step (before resampling), if asked"""

    @property
    def final_ess(self) -> torch.Tensor:
        """[B] ESS / K of the final weights (for IWAE: of the whole-trajectory weights)."""
        w = self.log_weights.softmax(-1)
        return 1.0 / (w**2).sum(-1) / w.shape[-1]


def normalised_ess(log_w: torch.Tensor) -> torch.Tensor:
    """ESS / K = 1 / (K Σ w̄²) of log weights [B, K]."""
    return _ess_of_weights(log_w.softmax(-1))


def _ess_of_weights(w: torch.Tensor) -> torch.Tensor:
    """:func:`normalised_ess` of normalised weights w [B, K]."""
    return 1.0 / (w**2).sum(-1) / w.shape[-1]


def systematic_resample(
    log_w: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Ancestor indices [B, K] by systematic resampling of the normalised weights of log_w."""
    return _systematic_ancestors(log_w.softmax(-1), generator)


def _systematic_ancestors(w: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """:func:`systematic_resample` of normalised weights w [B, K]."""
    b, k = w.shape
    cdf = w.cumsum(-1)
    cdf[:, -1] = 1.0
    u = (uniform((b, 1), w, generator) + torch.arange(k, device=w.device, dtype=w.dtype)) / k
    return torch.searchsorted(cdf, u).clamp_max(k - 1)


class _ParticleHeads:
    """q's draw and, for SMC, the detached log weights, inside :meth:`VRNN.bound`'s loop over
    steps (no gradients: call under no_grad). The first layers of q, the prior and the decoder
    all read h_t: their h_t columns are one product; q's [x_t, y_t] columns come precomputed
    (``proposal_rest`` [T, B*K, head]) and the decoder's z_t columns are added once z_t is
    drawn. The layers are called as functions, skipping the modules' call machinery."""

    def __init__(self, model: VRNN, proposal_rest: torch.Tensor, weights: bool):
        self.model, h = model, model.units
        with torch.no_grad():
            firsts = [model.proposal[0].weight[:, :h]]
            self.widths = [firsts[0].shape[0]]
            rest = [proposal_rest.detach()]
            if weights:
                prior, decoder = model.prior[0], model.decoder[0]
                firsts += [prior.weight, decoder.weight[:, :h]]
                self.widths += [prior.weight.shape[0], decoder.weight.shape[0]]
                steps, rows = proposal_rest.shape[:2]
                rest += [b.expand(steps, rows, -1) for b in (prior.bias, decoder.bias)]
                self.decoder_z = decoder.weight[:, h:].t().detach()
            self.first_h = torch.cat(firsts).t().detach()
            self.first_rest = torch.cat(rest, -1).unbind(0)
        self.proposal, self.prior, self.decoder = (
            [_as_function(m) for m in list(net)[1:]]
            for net in (model.proposal, model.prior, model.decoder)
        )

    def first_layers(self, t: int, h: torch.Tensor):
        """(q's parameters [BK, param], the prior's and the decoder's first-layer partial sums
        (None without weights)) for step t."""
        pre = torch.addmm(self.first_rest[t], h, self.first_h)
        parts = pre.split(self.widths, 1) if len(self.widths) > 1 else (pre, None, None)
        return (_apply(self.proposal, parts[0]), *parts[1:])

    def log_weight(
        self,
        q_params: torch.Tensor,
        prior_pre: torch.Tensor,
        decoder_pre: torch.Tensor,
        z: torch.Tensor,
        y_t: torch.Tensor,
    ) -> torch.Tensor:
        """log p(z_t|h_t) - log q(z_t|...) + log p(y_t|h_t,z_t) [BK], the densities of
        ``LatentSpace.log_prob`` and ``ActionDecoder.log_prob`` in fewer operations (this
        loop is where the time goes): an independent latent is scored under the prior and q
        at once, their parameters stacked, the Gaussians' −½ log 2π cancelling between the
        two; a binary variable with logit a has log p(s) = log σ((2s − 1) a)."""
        model, latent = self.model, self.model.latent
        p_params = _apply(self.prior, prior_pre)
        if latent.conditional:
            log_ratio = latent.log_prob(p_params, z, model.prior_coupling) - latent.log_prob(
                q_params, z, model.proposal_coupling
            )
        else:
            log_p, log_q = _latent_log_density(latent, torch.stack([p_params, q_params]), z)
            log_ratio = log_p - log_q
        decoded = _apply(self.decoder, torch.addmm(decoder_pre, z, self.decoder_z))
        return log_ratio + _action_log_density(model.action, decoded, y_t)


def _gaussian_nll(z: torch.Tensor, mean: torch.Tensor, raw: torch.Tensor, min_std: float):
    """−log N(z; mean, std²) − ½ log 2π per dimension, summed over the last axis, with
    std = softplus(raw) + min_std."""
    std = F.softplus(raw) + min_std
    u = (z - mean) / std
    return torch.addcmul(std.log(), u, u, value=0.5).sum(-1)


def _latent_log_density(latent: LatentSpace, params: torch.Tensor, z: torch.Tensor):
    """log N(z_g; mean, std²) + log p(z_d; logits) of encoded z under an independent latent's
    parameters [mean G | raw std G | logits], less G/2 log 2π (the bound's fast form; with the
    constant it is ``LatentSpace.log_prob``): [..., N]."""
    g = latent.gaussian
    mean, raw, logits = params.split([g, g, params.shape[-1] - 2 * g], -1)
    total = -_gaussian_nll(z[..., :g], mean, raw, latent.min_std) if g else 0.0
    if latent.discrete:
        total = total + _discrete_log_mass(latent, logits, z)
    return total


def _discrete_log_mass(latent: LatentSpace, logits: torch.Tensor, z: torch.Tensor):
    """log mass of the discrete part of encoded z under its logits [..., D] (Bernoulli: a
    binary variable with logit a has log p(s) = log σ((2s − 1) a)) or [..., D*C]: [..., N]."""
    if latent.kind == "bernoulli":
        sign = z[..., latent.gaussian + 1 :: 2] * 2 - 1  # the one-hot's second column: s
        return F.logsigmoid(logits * sign).sum(-1)
    log_p = logits.unflatten(-1, (latent.discrete, latent.classes)).log_softmax(-1)
    return (latent._one_hot(z) * log_p).sum((-1, -2))


def _action_log_density(action: ActionDecoder, params: torch.Tensor, y: torch.Tensor):
    """``action.log_prob(params, y)``: [N]."""
    m, d = action.components, action.size
    constant = 0.5 * d * LOG_2PI
    if action.kind == "gaussian":
        mean, raw = params.chunk(2, -1)
        return -_gaussian_nll(y, mean, raw, action.min_std) - constant
    logits, mean, raw = params.split([m, m * d, m * d], -1)
    nll = _gaussian_nll(
        y.unsqueeze(-2), mean.unflatten(-1, (m, d)), raw.unflatten(-1, (m, d)), action.min_std
    )
    return (logits.log_softmax(-1) - nll).logsumexp(-1) - constant


def _as_function(module: nn.Module):
    """A head layer (Linear or ELU, see ``_mlp``) as a plain function of its input."""
    if isinstance(module, nn.Linear):
        weight, bias = module.weight, module.bias
        return lambda v: F.linear(v, weight, bias)
    if isinstance(module, nn.ELU):
        return F.elu
    return module


def _apply(layers, v: torch.Tensor) -> torch.Tensor:
    for layer in layers:
        v = layer(v)
    return v


# ----------------------------------------------------------------------------- model
@register_policy("vrnn")
class VRNN(SequenceModel):
    Config = VRNNConfig

    def __init__(self, input_size: int, output_size: int, config: VRNNConfig):
        super().__init__(input_size, output_size, config)
        c = config
        gaussian = {"gaussian": 120, "discrete": 0, "mixed": 60}[c.latent]
        discrete = {"gaussian": 0, "discrete": 60, "mixed": 30}[c.latent]
        if c.gaussian_size is not None:
            if c.latent == "discrete" and c.gaussian_size:
                raise ValueError(
                    "vrnn: a 'discrete' latent has no Gaussian part; "
                    "use latent 'mixed' or leave gaussian_size unset"
                )
            gaussian = c.gaussian_size if c.latent != "discrete" else 0
        if c.discrete_size is not None:
            if c.latent == "gaussian" and c.discrete_size:
                raise ValueError(
                    "vrnn: a 'gaussian' latent has no discrete part; "
                    "use latent 'mixed' or leave discrete_size unset"
                )
            discrete = c.discrete_size if c.latent != "gaussian" else 0
        self.latent = LatentSpace(
            gaussian,
            discrete,
            c.discrete_classes,
            c.discrete_kind,
            c.min_std,
            conditional=c.latent_coupling == "conditional",
        )
        self.action = ActionDecoder(output_size, c.decoder, c.mixture_components, c.min_std)
        self.units = c.hidden_size
        z = self.latent.size
        self.recurrence = build(
            c.recurrence, input_size + output_size + z, c.hidden_size, **c.recurrence_hparams
        )
        self.continuous_time = self.recurrence.continuous_time
        self.prior = _mlp(c.hidden_size, self.latent.param_size, c.head_units, c.head_layers)
        self.decoder = _mlp(c.hidden_size + z, self.action.param_size, c.head_units, c.head_layers)
        reads_action = c.proposal == "action"
        self.proposal = _mlp(
            c.hidden_size + input_size + (output_size if reads_action else 0),
            self.latent.param_size,
            c.head_units,
            c.head_layers,
        )
        # built last, so the modules above draw the same initial weights with either coupling
        self.prior_coupling = self.latent.new_coupling()
        self.proposal_coupling = self.latent.new_coupling()

    # ----------------------------------------------------------------- parameter groups
    def phi_parameters(self) -> list[nn.Parameter]:
        """φ: the proposal network q_φ (and its coupling, for a conditional latent)."""
        params = list(self.proposal.parameters())
        if self.proposal_coupling is not None:
            params += list(self.proposal_coupling.parameters())
        return params

    def theta_parameters(self) -> list[nn.Parameter]:
        """θ (and ψ): the recurrence γ, the prior and the action decoder."""
        phi = {id(p) for p in self.phi_parameters()}
        return [p for p in self.parameters() if id(p) not in phi]

    def apply_weight_constraints(self) -> None:
        """Pass the trainer's after-step hook on to γ (LTC-type recurrences clip there)."""
        self.recurrence.apply_weight_constraints()

    # ----------------------------------------------------------------- state
    def initial_state(self, batch_size, device=None, dtype=None) -> VRNNState:
        return VRNNState(
            self.recurrence.initial_state(batch_size, device=device, dtype=dtype),
            self.zeros(batch_size, self.latent.size, device=device, dtype=dtype),
            self.zeros(batch_size, self.output_size, device=device, dtype=dtype),
        )

    def _state(self, state: VRNNState | None, x: torch.Tensor) -> VRNNState:
        if state is None:
            return self.initial_state(x.shape[0], device=x.device, dtype=x.dtype)
        if not isinstance(state, VRNNState):
            state = VRNNState(*state)
        return state

    def _advance(self, x_t: torch.Tensor, state: VRNNState, timespan) -> tuple[torch.Tensor, State]:
        """h_t = γ(h_{t-1}, [x_t, y_{t-1}, z_{t-1}])."""
        return self._advance_inputs(
            torch.cat([x_t, state.y, state.z], -1), state.recurrent, timespan
        )

    def _advance_inputs(
        self, inputs: torch.Tensor, recurrent: State, timespan
    ) -> tuple[torch.Tensor, State]:
        """γ on its input [x_t, y_{t-1}, z_{t-1}] already put together."""
        if not self.continuous_time:
            timespan = None
        return self.recurrence.step(inputs, recurrent, timespan)

    # ----------------------------------------------------------------- generation
    def step(
        self,
        x_t: torch.Tensor,
        state: VRNNState | None = None,
        timespan: torch.Tensor | float | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, VRNNState]:
        """The policy acting: z_t ~ p(z_t | h_t), y_t ~ p(y_t | h_t, z_t); x_t [B, input_size]
        -> y_t [B, output_size]. ``generator`` fixes the draws (None: the global RNG)."""
        self._check_step_input(x_t)
        state = self._state(state, x_t)
        h, recurrent = self._advance(x_t, state, timespan)
        z = self.latent.sample(self.prior(h), generator, self.prior_coupling)
        y = self.action.sample(self.decoder(torch.cat([h, z], -1)), generator)
        return y, VRNNState(recurrent, z, y)

    def forward(
        self,
        x: torch.Tensor,
        state: VRNNState | None = None,
        timespans: torch.Tensor | float | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, VRNNState]:
        """Sample actions for a given perception sequence (open loop): x [B, T, input_size] ->
        y [B, T, output_size]; the same draws as ``step`` T times with the same generator."""
        self._check_input(x)
        state = self._state(state, x)
        timespans = self._check_timespans(timespans, x.shape[0], x.shape[1], x)
        ys = []
        for t in range(x.shape[1]):
            dt = None if timespans is None else timespans[:, t]
            y, state = self.step(x[:, t], state, dt, generator)
            ys.append(y)
        return torch.stack(ys, 1), state

    sample = forward

    def feed_back(self, state: VRNNState, y_t: torch.Tensor) -> VRNNState:
        """``state`` with y_t [B, output_size] as the action of the step it follows: in a closed
        loop whose world can change an action (a wall that stops a fly), γ must read the
        executed action at the next step, as it read the recorded ones in training (``propose``
        feeds the data's y_t). z_t stays the prior draw that asked for the action."""
        state = VRNNState(*state)
        return VRNNState(state.recurrent, state.z, y_t.to(state.y.dtype))

    # ----------------------------------------------------------------- inference
    def propose(
        self,
        x_t: torch.Tensor,
        y_t: torch.Tensor,
        state: VRNNState,
        timespan: torch.Tensor | float | None = None,
        z: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        detach_proposal_input: bool = True,
        relaxed_temperature: float | None = None,
    ) -> tuple[VRNNState, dict[str, torch.Tensor]]:
        """One teacher-forced step: z_t ~ q(z_t | h_t, x_t, y_t) (or the given ``z``), scored.

        Returns the next state and [N] tensors ``log_prior`` = log p(z_t|h_t), ``log_lik`` =
        log p(y_t|h_t,z_t), ``log_q`` = log q(z_t|h_t,x_t,y_t) and ``z`` [N, z_enc].

        ``detach_proposal_input``: q reads h_t through a stop-gradient, so that θ (which owns
        γ) gets exactly the wake-θ gradient Σ w̄ ∇θ log p_θ(z, y) and nothing through log q.
        ``relaxed_temperature``: draw z by the reparameterised Concrete relaxation and score
        it with relaxed densities (the relaxed ELBO/IWAE); otherwise z is an exact sample with
        no gradient (reweighted wake-sleep needs none).
        """
        h, recurrent = self._advance(x_t, state, timespan)
        h_q = h.detach() if detach_proposal_input else h
        q_params = self.proposal(self._proposal_input(h_q, x_t, y_t))
        p_params = self.prior(h)
        q_coupling, p_coupling = self.proposal_coupling, self.prior_coupling
        latent, tau = self.latent, relaxed_temperature
        if tau is not None:
            if z is not None:
                raise ValueError("vrnn.propose: a given z cannot be scored by relaxed densities")
            z, value = latent.relaxed_sample(q_params, tau, generator, q_coupling)
            log_q = latent.relaxed_log_prob(q_params, value, tau, q_coupling)
            log_prior = latent.relaxed_log_prob(p_params, value, tau, p_coupling)
        else:
            if z is None:
                z = latent.sample(q_params, generator, q_coupling)
            log_q = latent.log_prob(q_params, z, q_coupling)
            log_prior = latent.log_prob(p_params, z, p_coupling)
        log_lik = self.action.log_prob(self.decoder(torch.cat([h, z], -1)), y_t)
        terms = {"log_prior": log_prior, "log_lik": log_lik, "log_q": log_q, "z": z}
        return VRNNState(recurrent, z, y_t), terms

    def _proposal_input(
        self, h: torch.Tensor, x_t: torch.Tensor, y_t: torch.Tensor
    ) -> torch.Tensor:
        """What q reads: [h_t, x_t, y_t] (``proposal: action``) or [h_t, x_t] (``paper``,
        eq. 9: y_t is not read at all)."""
        if self.config.proposal == "paper":
            return torch.cat([h, x_t], -1)
        return torch.cat([h, x_t, y_t], -1)

    def _check_bound(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        particles: int,
        resample: str,
        relaxed_temperature: float | None,
    ) -> None:
        if particles < 1:
            raise ValueError(f"vrnn.bound: particles must be >= 1, got {particles}")
        if resample not in ("never", "ess", "always"):
            raise ValueError(f"vrnn.bound: resample must be never, ess or always, got {resample!r}")
        if relaxed_temperature is not None and resample != "never":
            raise ValueError("vrnn.bound: the relaxed bound is an IWAE bound; use resample='never'")
        self._check_input(x)
        b, steps = x.shape[0], x.shape[1]
        if y.shape != (b, steps, self.output_size):
            raise ValueError(
                f"vrnn.bound: expected y of shape [{b}, {steps}, "
                f"{self.output_size}], got {tuple(y.shape)}"
            )

    def bound(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        particles: int = 8,
        resample: Literal["never", "ess", "always"] = "never",
        ess_threshold: float = 0.5,
        mask: torch.Tensor | None = None,
        timespans: torch.Tensor | float | None = None,
        state: VRNNState | None = None,
        generator: torch.Generator | None = None,
        detach_proposal_input: bool = True,
        relaxed_temperature: float | None = None,
        return_latents: bool = False,
    ) -> ParticleEstimate:
        """Estimate log p(y_{1:T} | x_{1:T}) with K = ``particles`` proposals per sequence.

        x [B, T, input_size], y [B, T, output_size], mask [B, T] (0 on padding: that step's
        weight is 1). Incremental log weight of particle k at step t:

            log w_t^k = log p(z_t^k|h_t^k) + log p(y_t|h_t^k,z_t^k) - log q(z_t^k|h_t^k,x_t,y_t)

        ``resample="never"``: importance sampling, log Ẑ = log (1/K) Σ_k Π_t w_t^k (IWAE,
        eq. 5; K = 1 is the ELBO). wake_phi = Σ_k w̄^k Σ_t log q(z_t^k) with the normalised
        trajectory weights w̄ (eq. 6-7). ``resample="ess"`` / ``"always"``: SMC, see the module
        docstring. ``relaxed_temperature`` (only with resample "never"): the relaxed ELBO/IWAE, see
        :meth:`propose`. All weights in ``wake_phi`` are detached; no score-function term.

        **How it is computed.** The numbers are those of :meth:`propose` applied step by step
        (``tests/nn/test_vrnn_bound_parity.py`` holds the two together), but only what the
        recurrence needs runs inside the loop over t: γ (with gradients), q and the draw of
        z_t (no gradient: exact samples carry none; q's first layer applies its [x_t, y_t]
        columns to all steps at once, on the B rows rather than the B*K particles) and, for
        SMC, the detached weights that decide the resampling. The densities that enter the
        bound (prior, decoder, q) are evaluated once after the loop on the stacked h_{1:T},
        z_{1:T}, so their graph and backward pass are a few large operations instead of T
        small ones; the SMC estimate sums each weight segment (the steps between two
        resamplings of a row) from the recorded resampling steps.
        """
        self._check_bound(x, y, particles, resample, relaxed_temperature)
        b, steps, k = x.shape[0], x.shape[1], particles
        mask = x.new_ones(b, steps) if mask is None else mask.to(x.dtype)
        timespans = self._check_timespans(timespans, b, steps, x)
        state = self._state(state, x)
        gamma = self._teacher_forced_recurrence(x, y, state.y, timespans, k)
        proposal_rest = self._proposal_rest(x, y, k)  # [T, B*K, head]
        rest_steps = proposal_rest.unbind(0)  # (a full-size zero gradient per slice [t])
        rep_steps = lambda t: t.transpose(0, 1).repeat_interleave(k, 1)  # noqa: E731 [B,T,.]->[T,BK,.]
        xs, ys = rep_steps(x), rep_steps(y)
        offsets = torch.arange(b, device=x.device).unsqueeze(1) * k
        keep = torch.arange(k, device=x.device).expand(b, k)  # the ancestors of no resampling
        latent, tau, smc = self.latent, relaxed_temperature, resample != "never"
        q_coupling, p_coupling = self.proposal_coupling, self.prior_coupling
        recurrent = map_state(lambda s: s.repeat_interleave(k, 0), state.recurrent)
        z = state.z.repeat_interleave(k, 0)
        hs, zs, q_steps, values = [], [], [], []
        # SMC only: log weights since the last resampling, filtering weights, ESS, resamplings
        log_w = x.new_zeros(b, k)
        filtering, ess, resampled = [], [], []
        heads = None if tau is not None else _ParticleHeads(self, proposal_rest, smc)
        mask_steps = mask.t().unsqueeze(-1).unbind(0)  # [B, 1] per step
        # [B] per step: may resample (never on padding, and never after the last step: the
        # final segment is closed after the loop)
        due = ((mask > 0) & (torch.arange(steps, device=x.device) < steps - 1)).t().unbind(0)
        for t in range(steps):
            h, recurrent = gamma(t, z, recurrent)
            hs.append(h)
            if tau is not None:
                h_q = h.detach() if detach_proposal_input else h
                q_params = self._proposal_head(h_q, rest_steps[t])
                z, value = latent.relaxed_sample(q_params, tau, generator, q_coupling)
                q_steps.append(q_params)
                values.append(value)
                zs.append(z)
                continue
            with torch.no_grad():
                q_params, p_pre, d_pre = heads.first_layers(t, h.detach())
                z = latent.sample(q_params, generator, q_coupling)
                zs.append(z)
                if not smc:
                    continue
                m = mask_steps[t]
                log_w = log_w + heads.log_weight(q_params, p_pre, d_pre, z, ys[t]).view(b, k) * m
                w = log_w.softmax(-1)
                filtering.append(w)
                step_ess = _ess_of_weights(w)
                ess.append(step_ess)
                now = due[t] if resample == "always" else (step_ess < ess_threshold) & due[t]
                resampled.append(now)
                if not bool(now.any()):
                    continue
                # rows where ``now`` is set continue from their systematic resampling's
                # ancestors and restart their weights; the other rows keep their particles
                now = now.unsqueeze(1)
                ancestors = torch.where(now, _systematic_ancestors(w, generator), keep)
                flat = (ancestors + offsets).view(-1)
                z = z.index_select(0, flat)
                log_w = log_w.masked_fill(now, 0.0)
            # γ's state carries gradients: select its rows outside no_grad
            recurrent = map_state(lambda s, rows=flat: s.index_select(0, rows), recurrent)

        # the terms of every step at once: [T, B*K, .] -> log densities [T, B, K]
        h_all, z_all = torch.stack(hs), torch.stack(zs)
        p_params = self.prior(h_all)
        log_lik = self.action.log_prob(self.decoder(torch.cat([h_all, z_all], -1)), ys)
        if tau is not None:
            q_params, value = torch.stack(q_steps), torch.stack(values)
            log_q = latent.relaxed_log_prob(q_params, value, tau, q_coupling)
            log_prior = latent.relaxed_log_prob(p_params, value, tau, p_coupling)
        else:
            h_q = h_all.detach() if detach_proposal_input else h_all
            q_params = self.proposal(self._proposal_input(h_q, xs, ys))
            log_q = latent.log_prob(q_params, z_all, q_coupling)
            log_prior = latent.log_prob(p_params, z_all, p_coupling)
        real = mask.t().unsqueeze(-1)  # [T, B, 1]
        incr = (log_prior + log_lik - log_q).view(steps, b, k) * real
        log_q = log_q.view(steps, b, k) * real
        if smc:
            resampled_t = torch.stack(resampled).to(x.dtype)  # [T, B]
            log_z = _segment_log_means(incr, resampled_t)
            wake_phi = (torch.stack(filtering) * log_q).sum(-1).sum(0)
            ess_t = torch.stack(ess)
        else:
            path = incr.cumsum(0)  # log w after each step
            log_w = path[-1]
            log_z = log_w.logsumexp(-1) - math.log(k)
            wake_phi = (log_w.detach().softmax(-1) * log_q.sum(0)).sum(-1)
            ess_t = normalised_ess(path.detach())
            resampled_t = torch.zeros_like(ess_t)
        return ParticleEstimate(
            log_marginal=log_z,
            wake_phi=wake_phi,
            log_weights=log_w.detach(),
            ess=ess_t.t(),
            resampled=resampled_t.t(),
            state=VRNNState(recurrent, z, ys[-1]),
            latents=z_all.view(steps, b, k, -1).permute(1, 2, 0, 3) if return_latents else None,
        )

    def _proposal_rest(self, x: torch.Tensor, y: torch.Tensor, k: int) -> torch.Tensor:
        """The part of q's first layer that reads [x_t, y_t] (or x_t) and its bias, for all
        steps, repeated over the K particles of each row: [T, B*K, head]. q's first layer reads
        [h_t, x_t, y_t]; its h_t columns are applied by :meth:`_proposal_head`."""
        first = self.proposal[0]
        rest = x if self.config.proposal == "paper" else torch.cat([x, y], -1)
        pre = F.linear(rest, first.weight[:, self.units :], first.bias)
        return pre.transpose(0, 1).repeat_interleave(k, 1)

    def _proposal_head(self, h: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
        """q's parameters from h_t [BK, hidden] and its first layer's other part ``rest``
        (from :meth:`_proposal_rest`): the same as ``self.proposal(self._proposal_input(...))``."""
        first = torch.addmm(rest, h, self.proposal[0].weight[:, : self.units].t())
        return _apply(list(self.proposal)[1:], first)

    def _teacher_forced_recurrence(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        y_before: torch.Tensor,
        timespans: torch.Tensor | None,
        k: int,
    ):
        """γ over a teacher-forced window for K particles per row: a function (t, z_{t-1} [BK, z],
        state) -> (h_t [BK, hidden], state) equal to :meth:`_advance` on [x_t, y_{t-1}, z_{t-1}],
        with y_{-1} = ``y_before`` [B, output_size].

        A GRU steps by ``torch.gru_cell`` (the cell ``nn.GRU`` runs, the same numbers), which
        skips the sequence model's per-call checks and state packing; other recurrences step
        as in :meth:`_advance`.
        """
        from flymimic.nn.rnn import GRU

        y_prev = torch.cat([y_before.unsqueeze(1), y[:, :-1]], 1)
        xy = torch.cat([x, y_prev], -1).transpose(0, 1).repeat_interleave(k, 1).unbind(0)
        gru = self.recurrence
        if not isinstance(gru, GRU) or (gru.training and gru.dropout.p > 0):
            spans = None if timespans is None else timespans.repeat_interleave(k, 0)

            def step(t: int, z: torch.Tensor, state: State) -> tuple[torch.Tensor, State]:
                dt = None if spans is None else spans[:, t]
                return self._advance_inputs(torch.cat([xy[t], z], -1), state, dt)

            return step

        rnn = gru.rnn
        weights = (rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)

        def gru_step(t: int, z: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            s = torch.gru_cell(torch.cat([xy[t], z], -1), s, *weights)
            return gru.readout(s), s

        return gru_step


def _segment_log_means(incr: torch.Tensor, resampled: torch.Tensor) -> torch.Tensor:
    """The SMC estimate log Ẑ [B] = Σ over the weight segments of log (1/K) Σ_k W^k.

    incr [T, B, K]: incremental log weights; resampled [T, B]: 1 after the steps that closed a
    segment (the last segment closes at the end). W^k is the sum of a segment's incr, added in
    the order of the steps, as the loop over t accumulates it.
    """
    steps, b, k = incr.shape
    segment = (resampled.cumsum(0) - resampled).long()  # [T, B] the segment each step is in
    index = (torch.arange(b, device=incr.device) * steps + segment).reshape(-1)
    sums = incr.new_zeros(b * steps, k).index_add(0, index, incr.reshape(steps * b, k))
    used = torch.zeros(b * steps, dtype=torch.bool, device=incr.device)
    used[index] = True
    closed = torch.where(used, sums.logsumexp(-1) - math.log(k), torch.zeros_like(sums[:, 0]))
    return closed.view(b, steps).sum(-1)
