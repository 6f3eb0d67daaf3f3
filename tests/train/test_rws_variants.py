"""Reweighted wake-sleep with the VRNN variants: the paper's IWAE-weighted trainer (``rws``) at
K = 1 is the ELBO's surrogate, both trainers work with the paper's proposal and the conditional
latent, and the benchmark's profiles select the trainer."""

from dataclasses import replace

import pytest
import torch

from flymimic.flies.benchmark.profiles import PROFILES, model_spec
from flymimic.nn import build_policy
from flymimic.train.rws import ReweightedWakeSleep, ReweightedWakeSleepSMC
from tests.train.test_rws import (
    TINY_VRNN,
    X,
    Y,
    assert_grads_close,
    batch,
    grads,
    particle_terms,
)

VARIANTS = [
    {},
    {"proposal": "paper"},
    {"latent_coupling": "conditional"},
    {"proposal": "paper", "latent_coupling": "conditional"},
]


def model_of(variant):
    torch.manual_seed(0)
    model = build_policy("vrnn", X, Y, **TINY_VRNN, **variant)
    if model.prior_coupling is not None:  # start them away from zero: z_g depends on z_d
        with torch.no_grad():
            for c in (model.prior_coupling, model.proposal_coupling):
                c.weight.normal_()
    return model


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(v.values()) or "default")
def test_iwae_wake_sleep_with_one_particle_is_the_elbo_surrogate(variant):
    """K = 1: the self-normalised weight is 1, so the θ loss is −ELBO (one sample), its gradient
    −∇θ log p_θ(z, y), and the φ gradient −∇φ log q_φ(z) at q's own draw."""
    model = model_of(variant)
    data = batch()
    theta, phi = model.theta_parameters(), model.phi_parameters()
    torch.manual_seed(7)
    terms = ReweightedWakeSleep(particles=1)(model, data)
    torch.manual_seed(7)  # the same draws again, keeping the latents
    latents = model.bound(
        data["inputs"], data["targets"], particles=1, mask=data["mask"], return_latents=True
    ).latents
    log_p, log_q = particle_terms(model, data, latents)
    frames = data["mask"].sum()
    elbo = (log_p - log_q).sum() / frames
    torch.testing.assert_close(terms["loss"], -elbo, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(terms["wake_phi_loss"], -log_q.sum() / frames, rtol=1e-5, atol=1e-5)
    assert float(terms["ess"]) == 1.0
    assert_grads_close(grads(terms["loss"], theta), grads(-log_p.sum() / frames, theta))
    assert_grads_close(grads(terms["wake_phi_loss"], phi), grads(-log_q.sum() / frames, phi))
    assert_grads_close(grads(terms["loss"], theta), grads(-elbo, theta))  # log q: no θ in it


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(v.values()) or "default")
def test_iwae_wake_sleep_gradients_are_the_self_normalised_surrogates(variant):
    """K = 4: θ gets −Σ w̄ ∇θ log p_θ(z, y) and φ −Σ w̄ ∇φ log q, w̄ detached, whatever q reads
    and however the latent's parts are coupled."""
    model = model_of(variant)
    data = batch()
    theta, phi = model.theta_parameters(), model.phi_parameters()
    torch.manual_seed(7)
    terms = ReweightedWakeSleep(particles=4)(model, data)
    torch.manual_seed(7)
    latents = model.bound(
        data["inputs"], data["targets"], particles=4, mask=data["mask"], return_latents=True
    ).latents
    log_p, log_q = particle_terms(model, data, latents)
    frames = data["mask"].sum()
    w = (log_p - log_q).softmax(-1).detach()
    assert_grads_close(grads(terms["loss"], theta), grads(-(w * log_p).sum() / frames, theta))
    assert_grads_close(grads(terms["wake_phi_loss"], phi), grads(-(w * log_q).sum() / frames, phi))
    assert all(g is not None and g.abs().sum() > 0 for g in grads(terms["wake_phi_loss"], phi))


@pytest.mark.parametrize("variant", VARIANTS[1:], ids=lambda v: "-".join(v.values()))
def test_smc_wake_sleep_trains_every_variant(variant):
    """rws_smc with each variant: finite terms, both groups get a gradient, and a few Adam
    steps on the θ loss raise the bound on the batch they see."""
    model = model_of(variant)
    data = batch(steps=8)
    objective = ReweightedWakeSleepSMC(particles=3, ess_threshold=0.9)
    groups = objective.optimisers(model)
    optimisers = {k: torch.optim.Adam(p, lr=0.02) for k, (p, _) in groups.items()}
    first = None
    for step in range(10):
        torch.manual_seed(step)
        terms = objective(model, data)
        first = float(terms["loss"].detach()) if first is None else first
        assert torch.isfinite(terms["loss"]) and torch.isfinite(terms["wake_phi_loss"])
        assert float(terms["resample_rate"]) > 0
        for name, (params, term) in groups.items():
            optimisers[name].zero_grad()
            terms[term].backward(inputs=params, retain_graph=name != list(groups)[-1])
            optimisers[name].step()
    torch.manual_seed(99)
    with torch.no_grad():
        last = float(objective(model, data)["loss"])
    assert last < first - 0.1, (first, last)


def test_a_profile_selects_the_vrnn_trainer():
    quick = PROFILES["quick"]
    assert model_spec("vrnn_mixed", quick)[2]["name"] == "rws_smc"  # the benchmark's default
    paper_trainer = replace(quick, vrnn_objective="rws")
    spec = model_spec("vrnn_mixed", paper_trainer)[2]
    assert spec["name"] == "rws" and spec["options"]["particles"] == quick.particles
    hparams = model_spec("vrnn_mixed", replace(quick, vrnn_hparams={"proposal": "paper"}))[1]
    assert hparams["proposal"] == "paper"
    with pytest.raises(ValueError, match="vrnn_objective must be rws or rws_smc"):
        model_spec("vrnn_mixed", replace(quick, vrnn_objective="relaxed"))


@pytest.mark.slow
def test_the_trainers_register_whichever_module_is_imported_first():
    """rws.py builds on objectives.py and registers itself there: importing either first (in a
    fresh interpreter) gives the same registry."""
    import subprocess
    import sys

    names = []
    for first in ("flymimic.train.rws", "flymimic.train.objectives"):
        registry = "from flymimic.train.objectives import OBJECTIVES; print(list(OBJECTIVES))"
        code = f"import {first}; {registry}"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        names.append(out.stdout)
    assert names[0] == names[1] and "'rws'" in names[0] and "'rws_smc'" in names[0]
