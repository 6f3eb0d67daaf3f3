"""Reweighted wake-sleep and the other stochastic-policy objectives: gradients against
hand-built surrogates, and training through the real trainer."""

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from flymimic import load
from flymimic.nn import build_any, build_policy
from flymimic.nn.stochastic_rnn import percentile_edges
from flymimic.train import load_trained
from flymimic.train.objectives import OBJECTIVES, make_objective
from flymimic.train.rws import ReweightedWakeSleep, ReweightedWakeSleepSMC
from flymimic.train.synthetic import oscillator_task
from flymimic.train.trainer import read_metrics, train, with_overrides

X, Y = 4, 2
TINY_VRNN = {
    "hidden_size": 8,
    "head_units": 8,
    "recurrence_hparams": {"units": 8},
    "gaussian_size": 2,
    "discrete_size": 3,
}


def batch(b=3, steps=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "inputs": torch.randn(b, steps, X, generator=g),
        "targets": torch.randn(b, steps, Y, generator=g),
        "mask": torch.ones(b, steps),
        "timespans": torch.ones(b, steps),
    }


def particle_terms(model, data, latents):
    """log p_θ(z^k, y) and log q_φ(z^k | y), [B, K], recomputed for the given latents."""
    b, k, steps, _ = latents.shape
    x, y = data["inputs"].repeat_interleave(k, 0), data["targets"].repeat_interleave(k, 0)
    state = model.initial_state(b * k)
    log_p, log_q = torch.zeros(b * k), torch.zeros(b * k)
    for t in range(steps):
        state, terms = model.propose(x[:, t], y[:, t], state, z=latents[:, :, t].reshape(b * k, -1))
        log_p = log_p + terms["log_prior"] + terms["log_lik"]
        log_q = log_q + terms["log_q"]
    return log_p.view(b, k), log_q.view(b, k)


def grads(loss, params):
    return torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)


def assert_grads_close(a, b):
    for ga, gb in zip(a, b, strict=True):
        torch.testing.assert_close(ga, gb, rtol=1e-4, atol=1e-6)


def test_objectives_are_registered():
    for name in ("rws", "rws_smc", "relaxed_iwae", "relaxed_elbo", "exact_nll"):
        assert make_objective(name).name == name
    assert {"mse", "gaussian_nll", "categorical_nll"} <= set(OBJECTIVES)  # appended, not replaced


def test_wake_phi_and_wake_theta_gradients_carry_no_score_function_term():
    """The objective's gradients equal those of hand-built surrogates with the normalised weights
    w̄ detached: φ gets −Σ w̄ ∇φ log q (eq. 6-7) and θ gets −Σ w̄ ∇θ log p_θ(z, y); letting the
    weights carry gradient, or adding the score-function term, gives something else."""
    torch.manual_seed(0)
    model = build_policy("vrnn", X, Y, **TINY_VRNN)
    data = batch()
    objective = ReweightedWakeSleep(particles=4)
    theta, phi = model.theta_parameters(), model.phi_parameters()
    torch.manual_seed(7)
    terms = objective(model, data)
    got_phi, got_theta = grads(terms["wake_phi_loss"], phi), grads(terms["loss"], theta)

    torch.manual_seed(7)  # the same draws again, now keeping the latents
    latents = model.bound(
        data["inputs"], data["targets"], particles=4, mask=data["mask"], return_latents=True
    ).latents
    log_p, log_q = particle_terms(model, data, latents)
    frames = data["mask"].sum()
    w = (log_p - log_q).softmax(-1)
    torch.testing.assert_close(
        -((log_p - log_q).logsumexp(-1) - np.log(4)).sum() / frames,
        terms["loss"],
        rtol=1e-5,
        atol=1e-5,
    )
    assert_grads_close(got_phi, grads(-(w.detach() * log_q).sum() / frames, phi))
    assert_grads_close(got_theta, grads(-(w.detach() * log_p).sum() / frames, theta))

    not_stopped = grads(-(w * log_q).sum() / frames, phi)
    score = grads(
        -(w.detach() * log_q).sum() / frames
        - ((log_p - log_q).detach().logsumexp(-1) * log_q.sum(-1)).sum() / frames,
        phi,
    )
    for other in (not_stopped, score):
        assert any(
            not torch.allclose(a, b, rtol=1e-3, atol=1e-6)
            for a, b in zip(got_phi, other, strict=True)
        )
    # the proposal's inputs are stopped: the φ term reaches no θ parameter at all
    assert all(g is None or not g.abs().sum() for g in grads(terms["wake_phi_loss"], theta))


def test_smc_objective_reports_ess_and_resamples_below_the_threshold():
    torch.manual_seed(0)
    model = build_policy("vrnn", X, Y, **TINY_VRNN)
    data = batch(steps=12)
    with torch.no_grad():
        never = ReweightedWakeSleepSMC(particles=6, ess_threshold=0.0)(model, data)
        often = ReweightedWakeSleepSMC(particles=6, ess_threshold=1.0)(model, data)
        iwae = ReweightedWakeSleep(particles=6)(model, data)
    assert float(never["resample_rate"]) == 0.0 and float(often["resample_rate"]) > 0.5
    for terms in (never, often, iwae):
        assert 1 / 6 - 1e-6 <= float(terms["ess"]) <= 1 + 1e-6
        assert torch.isfinite(terms["loss"]) and torch.isfinite(terms["wake_phi_loss"])


@pytest.fixture
def vrnn_config(tiny_config):
    def make(objective, model="vrnn", hparams=None, *overrides):
        config = tiny_config("train.epochs=6", "train.lr=0.02", *overrides)
        return with_overrides(
            config,
            objective={"name": objective},
            model={"name": model, "hparams": hparams or TINY_VRNN},
        )

    return make


@pytest.mark.slow  # three VRNN trainings, ~6 s: CI runs it after the default suite
@pytest.mark.parametrize("objective", ["rws", "rws_smc", "relaxed_elbo"])
def test_vrnn_trains_through_the_trainer_and_the_loss_goes_down(vrnn_config, tmp_path, objective):
    torch.manual_seed(0)
    result = train(vrnn_config(objective), tmp_path / "run")
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    assert result.status == "finished" and len(rows) == 6
    assert rows[-1]["train_loss"] < rows[0]["train_loss"] - 0.1, [r["train_loss"] for r in rows]
    assert all(np.isfinite(r["val_loss"]) for r in rows)
    state = load_file(
        str(tmp_path / "run" / "checkpoints" / "last" / "training_state" / "tensors.safetensors")
    )
    optimisers = {k.split("/")[1] for k in state if k.startswith("optimiser/")}
    assert optimisers == ({"main"} if objective == "relaxed_elbo" else {"theta", "phi"})
    if objective != "relaxed_elbo":
        assert 0.0 < rows[-1]["train_ess"] <= 1.0
    policy = load_trained(tmp_path / "run")  # the checkpoint is a stochastic_policy folder
    assert type(policy.model).__name__ == "VRNN"
    y, _ = policy(torch.randn(2, 5, 3))
    assert y.shape == (2, 5, 1)


def test_both_theta_and_phi_are_trained(vrnn_config, tmp_path):
    """After three trainer steps both parameter groups have moved from their initial values
    (that each optimiser steps only its own group is tests/train/test_optimisers.py's)."""
    torch.manual_seed(0)
    train(vrnn_config("rws", "vrnn", None, "train.steps=3"), tmp_path / "run")
    model = load(tmp_path / "run" / "checkpoints" / "last")
    torch.manual_seed(0)
    fresh = build_policy("vrnn", 3, 1, **TINY_VRNN)
    for group in ("theta_parameters", "phi_parameters"):
        moved = [
            not torch.equal(a, b)
            for a, b in zip(getattr(model, group)(), getattr(fresh, group)(), strict=True)
        ]
        assert any(moved), group


def test_stochastic_rnn_trains_by_exact_nll_with_percentile_bins(vrnn_config, tmp_path):
    task = oscillator_task(episodes=12, min_length=20, max_length=40)
    targets = np.concatenate([e.targets for e in task.sources["demonstrations"]])
    hparams = {
        "units": 8,
        "recurrence_hparams": {"units": 8},
        "bins": 11,
        "bin_edges": percentile_edges(targets, 11),
    }
    torch.manual_seed(0)
    train(vrnn_config("exact_nll", "srnn", hparams), tmp_path / "run")
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    assert rows[-1]["train_loss"] < rows[0]["train_loss"] - 0.1, [r["train_loss"] for r in rows]
    loaded = load(tmp_path / "run" / "checkpoints" / "best")
    assert torch.allclose(loaded.edges, torch.tensor(hparams["bin_edges"]))


def test_rws_refuses_a_model_without_a_proposal():
    model = build_any("gru", X, Y, units=4)
    with pytest.raises(TypeError, match="needs a model with `phi_parameters`"):
        ReweightedWakeSleep().optimisers(model)


def test_a_config_file_selects_wake_sleep_with_its_options(tiny_config):
    """objective.name and objective.options come from YAML/CLI like every other key."""
    from flymimic.train.config import ConfigError
    from flymimic.train.trainer import prepare_data

    config = tiny_config(
        "objective.name=rws_smc", "objective.options={particles: 3, ess_threshold: 0.25}"
    )
    prepared = prepare_data(config)
    assert prepared.objective.particles == 3
    assert prepared.objective.ess_threshold == 0.25
    bad = tiny_config("objective.name=rws", "objective.options={temperature: 2.0}")
    with pytest.raises(ConfigError, match="objective.options"):
        prepare_data(bad)
