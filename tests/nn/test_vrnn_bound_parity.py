"""VRNN.bound computes its terms after the loop over time steps; these tests hold it to the
straightforward per-step computation it replaced (``reference_bound`` below: ``propose`` at
every step, the weights accumulated and resampled inside the loop): the same estimates, ESS,
resamplings, final state and gradients under the same random draws."""

import math

import pytest
import torch

from flymimic.nn import build_policy
from flymimic.nn.policies import map_state
from flymimic.nn.vrnn import ParticleEstimate, normalised_ess, systematic_resample

X, Y = 5, 3


def reference_bound(
    model,
    x,
    y,
    particles,
    resample="never",
    ess_threshold=0.5,
    mask=None,
    generator=None,
    detach_proposal_input=True,
    relaxed_temperature=None,
):
    """VRNN.bound as it was written before the restructuring: everything inside the loop."""
    b, steps, k = x.shape[0], x.shape[1], particles
    mask = x.new_ones(b, steps) if mask is None else mask.to(x.dtype)
    rep = lambda t: t.repeat_interleave(k, 0)  # noqa: E731
    state = map_state(rep, model.initial_state(b))
    xs, ys = rep(x), rep(y)
    offsets = torch.arange(b).unsqueeze(1) * k
    log_w, log_q_path = x.new_zeros(b, k), x.new_zeros(b, k)
    log_z, wake_phi = x.new_zeros(b), x.new_zeros(b)
    ess, resampled, latents = [], [], []
    for t in range(steps):
        state, terms = model.propose(
            xs[:, t],
            ys[:, t],
            state,
            generator=generator,
            detach_proposal_input=detach_proposal_input,
            relaxed_temperature=relaxed_temperature,
        )
        m = mask[:, t : t + 1]
        incr = (terms["log_prior"] + terms["log_lik"] - terms["log_q"]).view(b, k) * m
        log_q = terms["log_q"].view(b, k) * m
        latents.append(terms["z"].view(b, k, -1))
        log_w = log_w + incr
        step_ess = normalised_ess(log_w.detach())
        ess.append(step_ess)
        if resample == "never":
            log_q_path = log_q_path + log_q
            resampled.append(torch.zeros_like(log_z))
            continue
        wake_phi = wake_phi + (log_w.detach().softmax(-1) * log_q).sum(-1)
        due = torch.ones_like(step_ess, dtype=torch.bool) if resample == "always" else None
        now = (step_ess < ess_threshold if due is None else due) & (m[:, 0] > 0)
        now = now & (t < steps - 1)
        resampled.append(now.to(x.dtype))
        if bool(now.any()):
            log_z = log_z + torch.where(now, log_w.logsumexp(-1) - math.log(k), 0.0)
            ancestors = systematic_resample(log_w.detach(), generator)
            keep = torch.arange(k).expand(*log_w.shape)
            flat = (torch.where(now.unsqueeze(1), ancestors, keep) + offsets).reshape(-1)
            state = map_state(lambda s, rows=flat: s.index_select(0, rows), state)
            log_w = torch.where(now.unsqueeze(1), torch.zeros_like(log_w), log_w)
    log_z = log_z + log_w.logsumexp(-1) - math.log(k)
    if resample == "never":
        wake_phi = (log_w.detach().softmax(-1) * log_q_path).sum(-1)
    return ParticleEstimate(
        log_marginal=log_z,
        wake_phi=wake_phi,
        log_weights=log_w.detach(),
        ess=torch.stack(ess, 1),
        resampled=torch.stack(resampled, 1),
        state=state,
        latents=torch.stack(latents, 2),
    )


def model_and_data(seed=0, **hparams):
    torch.manual_seed(seed)
    base = {"hidden_size": 6, "head_units": 7, "recurrence_hparams": {"units": 6}}
    latent = hparams.get("latent", "mixed")
    if latent != "discrete":
        base["gaussian_size"] = 3
    if latent != "gaussian":
        base["discrete_size"] = 2
    model = build_policy("vrnn", X, Y, **{**base, **hparams})
    g = torch.Generator().manual_seed(seed + 1)
    x, y = torch.randn(3, 12, X, generator=g), torch.randn(3, 12, Y, generator=g)
    mask = torch.ones(3, 12)
    mask[1, 9:] = 0  # one padded row
    return model, x, y, mask


def gradients(model, value):
    params = list(model.parameters())
    grads = torch.autograd.grad(value, params, allow_unused=True, retain_graph=True)
    return [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads, strict=True)]


def assert_same(model, fused, reference):
    close = {"rtol": 1e-5, "atol": 1e-5}
    torch.testing.assert_close(fused.log_marginal, reference.log_marginal, **close)
    torch.testing.assert_close(fused.wake_phi, reference.wake_phi, **close)
    torch.testing.assert_close(fused.log_weights, reference.log_weights, **close)
    torch.testing.assert_close(fused.ess, reference.ess, **close)
    torch.testing.assert_close(fused.resampled, reference.resampled, rtol=0, atol=0)
    torch.testing.assert_close(fused.latents, reference.latents, **close)
    for a, b in zip(fused.state, reference.state, strict=True):
        torch.testing.assert_close(a, b, **close)
    for term in ("log_marginal", "wake_phi"):
        got = gradients(model, getattr(fused, term).sum())
        expected = gradients(model, getattr(reference, term).sum())
        for (name, _), a, b in zip(model.named_parameters(), got, expected, strict=True):
            # float32 sums in another order: tolerances scaled to the gradient's size
            scale = max(float(b.abs().max()), 1.0)
            torch.testing.assert_close(
                a, b, rtol=1e-4, atol=1e-5 * scale, msg=f"d {term} / d {name}"
            )


CASES = [
    {"latent": "mixed"},
    {"latent": "discrete"},
    {"latent": "gaussian"},
    {"latent": "mixed", "decoder": "mixture", "mixture_components": 3},
    {"latent": "discrete", "discrete_kind": "categorical", "discrete_classes": 3},
    {"latent": "mixed", "latent_coupling": "conditional"},
    {"latent": "mixed", "proposal": "paper"},
    {"latent": "mixed", "head_layers": 0},
    {"latent": "mixed", "head_layers": 2},
    {"latent": "mixed", "recurrence_hparams": {"units": 4}},  # a linear readout after the GRU
    {"latent": "mixed", "recurrence": "lstm", "recurrence_hparams": {"units": 6, "dropout": 0}},
    {
        "latent": "mixed",
        "recurrence": "cfc",
        "recurrence_hparams": {"units": 6, "backbone_dropout": 0.0},
    },
]


@pytest.mark.parametrize("hparams", CASES, ids=lambda h: "-".join(map(str, h.values())))
@pytest.mark.parametrize("resample", ["never", "ess", "always"])
def test_the_bound_equals_the_per_step_computation(hparams, resample):
    model, x, y, mask = model_and_data(**hparams)
    if "coupling" in str(hparams):
        with torch.no_grad():
            for coupling in (model.prior_coupling, model.proposal_coupling):
                coupling.weight.normal_()
    options = {"particles": 4, "resample": resample, "ess_threshold": 0.7, "mask": mask}
    fused = model.bound(
        x, y, generator=torch.Generator().manual_seed(5), return_latents=True, **options
    )
    reference = reference_bound(model, x, y, generator=torch.Generator().manual_seed(5), **options)
    if resample == "ess":  # the case must exercise partial resampling
        assert 0 < reference.resampled.sum() < reference.resampled[:, :-1].numel()
    assert_same(model, fused, reference)


@pytest.mark.parametrize("detach", [True, False])
@pytest.mark.parametrize("latent", ["mixed", "discrete", "gaussian"])
def test_the_relaxed_bound_equals_the_per_step_computation(latent, detach):
    model, x, y, mask = model_and_data(latent=latent)
    options = {
        "particles": 3,
        "mask": mask,
        "detach_proposal_input": detach,
        "relaxed_temperature": 0.5,
    }
    fused = model.bound(
        x, y, generator=torch.Generator().manual_seed(5), return_latents=True, **options
    )
    reference = reference_bound(model, x, y, generator=torch.Generator().manual_seed(5), **options)
    assert_same(model, fused, reference)


def test_the_bound_in_training_mode_with_gru_dropout_equals_the_per_step_computation():
    model, x, y, mask = model_and_data(recurrence_hparams={"units": 6, "dropout": 0.3})
    model.train()
    options = {"particles": 2, "resample": "ess", "mask": mask}
    torch.manual_seed(9)  # dropout draws from the global generator
    fused = model.bound(
        x, y, generator=torch.Generator().manual_seed(5), return_latents=True, **options
    )
    torch.manual_seed(9)
    reference = reference_bound(model, x, y, generator=torch.Generator().manual_seed(5), **options)
    assert_same(model, fused, reference)
