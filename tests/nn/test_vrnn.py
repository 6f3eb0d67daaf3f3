"""VRNN-PI: bounds against exact enumeration, sampling reproducibility, latent types,
checkpoints."""

import itertools
import math

import pytest
import torch
from torch.distributions.relaxed_categorical import ExpRelaxedCategorical

import flymimic
from flymimic.nn import available, available_policies, build_any, build_policy
from flymimic.nn.vrnn import ActionDecoder, LatentSpace, exp_concrete_log_prob

X, Y = 4, 2
SMALL = {"hidden_size": 8, "head_units": 8, "recurrence_hparams": {"units": 8}}


def small(**hparams):
    return build_policy("vrnn", X, Y, **{**SMALL, **hparams})


def sizes(latent):
    """Small latent sizes for each type (only the parts that type has)."""
    return {
        "gaussian": {"gaussian_size": 3},
        "discrete": {"discrete_size": 2},
        "mixed": {"gaussian_size": 3, "discrete_size": 2},
    }[latent]


def data(batch=3, steps=5, seed=1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, steps, X, generator=g), torch.randn(batch, steps, Y, generator=g)


def hand_log_weights(model, x, y, latents):
    """Σ_t log p(z_t|h_t) + log p(y_t|h_t,z_t) - log q(z_t|...) for given latents [B, K, T, Z]."""
    b, k, steps, _ = latents.shape
    state = model.initial_state(b * k)
    xs, ys = x.repeat_interleave(k, 0), y.repeat_interleave(k, 0)
    total = torch.zeros(b * k)
    for t in range(steps):
        state, terms = model.propose(
            xs[:, t], ys[:, t], state, z=latents[:, :, t].reshape(b * k, -1)
        )
        total = total + terms["log_prior"] + terms["log_lik"] - terms["log_q"]
    return total.view(b, k)


def exact_log_marginal(model, x, y, classes):
    """log p(y | x) by summing over every latent path (one categorical variable per step)."""
    steps = x.shape[1]
    paths = torch.tensor(list(itertools.product(range(classes), repeat=steps)))
    n = len(paths)
    state, total = model.initial_state(n), torch.zeros(n)
    for t in range(steps):
        z = torch.nn.functional.one_hot(paths[:, t], classes).float()
        state, terms = model.propose(x[:, t].expand(n, -1), y[:, t].expand(n, -1), state, z=z)
        total = total + terms["log_prior"] + terms["log_lik"]
    return float(total.logsumexp(0))


@pytest.fixture(scope="module")
def enumerable():
    """A 3-class, one-variable discrete VRNN whose proposal is deliberately poor (scaled up), so
    the gap between the bounds and log p(y) is wide; T = 3, so 27 latent paths."""
    torch.manual_seed(0)
    model = small(
        latent="discrete", discrete_size=1, discrete_classes=3, discrete_kind="categorical"
    )
    with torch.no_grad():
        model.proposal[-1].weight.mul_(4)
        model.proposal[-1].bias.mul_(4)
        model.decoder[-1].weight.mul_(3)
    x, y = data(batch=1, steps=3, seed=1)
    with torch.no_grad():
        exact = exact_log_marginal(model, x, y, 3)
    return model, x, y, exact


def test_policies_have_their_own_registry():
    assert {"vrnn", "srnn"} <= set(available_policies())
    assert "vrnn" not in available()  # the zoo's deterministic contract is not theirs
    assert type(build_any("vrnn", X, Y, **SMALL)).__name__ == "VRNN"
    with pytest.raises(ValueError, match="unknown sequence model 'nope'"):
        build_any("nope", X, Y)
    with pytest.raises(TypeError, match="vrnn hyperparameter latent_size: unknown key; allowed: "):
        build_policy("vrnn", X, Y, latent_size=3)


@pytest.mark.parametrize("latent", ["gaussian", "discrete", "mixed"])
def test_iwae_with_one_particle_equals_the_elbo(latent):
    torch.manual_seed(0)
    model = small(latent=latent, **sizes(latent))
    x, y = data()
    with torch.no_grad():
        for resample in ("never", "ess"):
            estimate = model.bound(
                x,
                y,
                particles=1,
                resample=resample,
                return_latents=True,
                generator=torch.Generator().manual_seed(5),
            )
            elbo = hand_log_weights(model, x, y, estimate.latents)[:, 0]
            torch.testing.assert_close(estimate.log_marginal, elbo, rtol=1e-5, atol=1e-4)


def test_iwae_bound_is_the_log_mean_of_the_particle_weights():
    torch.manual_seed(0)
    model = small(decoder="mixture", mixture_components=3, gaussian_size=3, discrete_size=2)
    x, y = data()
    with torch.no_grad():
        estimate = model.bound(
            x, y, particles=6, return_latents=True, generator=torch.Generator().manual_seed(2)
        )
        log_w = hand_log_weights(model, x, y, estimate.latents)
    torch.testing.assert_close(
        estimate.log_marginal, log_w.logsumexp(-1) - math.log(6), rtol=1e-5, atol=1e-4
    )
    torch.testing.assert_close(estimate.log_weights, log_w, rtol=1e-5, atol=1e-4)


def test_bound_increases_with_particles_in_expectation_and_stays_below_log_p(enumerable):
    """Each K gets 400 independent estimates of the same sequence. Tolerance: the means must
    differ by more than 3 standard errors of their difference, and stay below the exact log p(y)
    (from enumeration) within 3 standard errors: a false failure has odds of about 1 in 700."""
    model, x, y, exact = enumerable
    reps = 400
    means, errors = [], []
    with torch.no_grad():
        for k in (1, 4, 16):
            lz = model.bound(
                x.expand(reps, -1, -1),
                y.expand(reps, -1, -1),
                particles=k,
                generator=torch.Generator().manual_seed(k),
            ).log_marginal
            means.append(float(lz.mean()))
            errors.append(float(lz.std()) / math.sqrt(reps))
    for i in range(2):
        assert means[i + 1] - means[i] > 3 * math.hypot(errors[i], errors[i + 1]), (means, errors)
    for m, e in zip(means, errors, strict=True):
        assert m < exact + 3 * e, (means, exact)
    assert exact - means[-1] < exact - means[0]  # and it closes the gap towards log p(y)


@pytest.mark.parametrize("resample", ["never", "ess", "always"])
def test_the_estimate_of_p_is_unbiased_for_importance_sampling_and_smc(enumerable, resample):
    """E[Ẑ] = p(y) for IS and for SMC (with or without adaptive resampling): the mean of
    Ẑ / p over 1000 runs is 1 within 4 standard errors."""
    model, x, y, exact = enumerable
    reps = 1000
    with torch.no_grad():
        estimate = model.bound(
            x.expand(reps, -1, -1),
            y.expand(reps, -1, -1),
            particles=4,
            resample=resample,
            generator=torch.Generator().manual_seed(11),
        )
    ratio = (estimate.log_marginal - exact).exp()
    assert abs(float(ratio.mean()) - 1.0) < 4 * float(ratio.std()) / math.sqrt(reps)
    if resample == "always":
        assert float(estimate.resampled[:, :-1].min()) == 1.0
    if resample == "never":
        assert float(estimate.resampled.max()) == 0.0


def test_smc_that_never_resamples_is_importance_sampling():
    torch.manual_seed(0)
    model = small(gaussian_size=3, discrete_size=2)
    x, y = data()
    with torch.no_grad():
        iwae = model.bound(x, y, particles=5, generator=torch.Generator().manual_seed(3))
        smc = model.bound(
            x,
            y,
            particles=5,
            resample="ess",
            ess_threshold=0.0,
            generator=torch.Generator().manual_seed(3),
        )
    torch.testing.assert_close(iwae.log_marginal, smc.log_marginal)
    assert float(smc.resampled.sum()) == 0.0
    assert ((smc.ess > 0) & (smc.ess <= 1 + 1e-6)).all()


def test_padding_frames_do_not_count():
    torch.manual_seed(0)
    model = small(gaussian_size=3, discrete_size=2)
    x, y = data(steps=6)
    mask = torch.ones(3, 6)
    mask[:, 4:] = 0
    with torch.no_grad():
        full = model.bound(
            x[:, :4],
            y[:, :4],
            particles=3,
            return_latents=True,
            generator=torch.Generator().manual_seed(4),
        )
        padded = model.bound(
            x, y, particles=3, mask=mask, generator=torch.Generator().manual_seed(4)
        )
    # the first four steps draw the same latents; the padded two add nothing to the weights
    assert torch.isfinite(padded.log_marginal).all()
    assert full.latents.shape[2] == 4
    # draws after step 4 shift the RNG, not the weights: recompute the padded run's latents
    with torch.no_grad():
        redo = model.bound(
            x,
            y,
            particles=3,
            mask=mask,
            return_latents=True,
            generator=torch.Generator().manual_seed(4),
        )
        log_w = hand_log_weights(model, x[:, :4], y[:, :4], redo.latents[:, :, :4])
    torch.testing.assert_close(
        padded.log_marginal, log_w.logsumexp(-1) - math.log(3), rtol=1e-5, atol=1e-4
    )


@pytest.mark.parametrize(
    "recurrence,hparams",
    [
        ("gru", {"units": 8}),
        ("cfc", {"units": 8, "backbone_units": 8, "backbone_layers": 1}),
    ],
)
def test_step_by_step_sampling_equals_batched_sampling(recurrence, hparams):
    torch.manual_seed(0)
    model = small(
        recurrence=recurrence,
        recurrence_hparams=hparams,
        decoder="mixture",
        gaussian_size=3,
        discrete_size=2,
    ).eval()  # eval: no dropout noise in γ
    x, _ = data(steps=7)
    dt = 0.1 + torch.rand(3, 7)
    with torch.no_grad():
        batched, final = model.sample(x, timespans=dt, generator=torch.Generator().manual_seed(9))
        g = torch.Generator().manual_seed(9)
        state, steps = None, []
        for t in range(7):
            y_t, state = model.step(x[:, t], state, dt[:, t], generator=g)
            steps.append(y_t)
        g = torch.Generator().manual_seed(9)
        first, mid = model(x[:, :3], timespans=dt[:, :3], generator=g)
        second, _ = model(x[:, 3:], mid, timespans=dt[:, 3:], generator=g)
    assert torch.equal(batched, torch.stack(steps, 1))
    assert torch.equal(batched, torch.cat([first, second], 1))
    assert torch.equal(final.y, batched[:, -1])
    torch.manual_seed(3)  # the global RNG works the same way
    a, _ = model.sample(x)
    torch.manual_seed(3)
    b = torch.stack([y for y, _ in _steps(model, x)], 1)
    assert torch.equal(a, b)
    assert model.continuous_time == (recurrence == "cfc")


def _steps(model, x):
    state = None
    for t in range(x.shape[1]):
        y_t, state = model.step(x[:, t], state)
        yield y_t, state


@pytest.mark.parametrize(
    "latent,kind,classes,size,groups",
    [
        ("gaussian", "bernoulli", 2, 120, 0),
        ("discrete", "bernoulli", 2, 120, 60),
        ("mixed", "bernoulli", 2, 120, 30),
        ("discrete", "categorical", 4, 40, 10),
    ],
)
def test_latent_types_and_paper_sizes(latent, kind, classes, size, groups):
    sizes = {"discrete_size": 10} if classes == 4 else {}
    model = build_policy(
        "vrnn",
        X,
        Y,
        latent=latent,
        discrete_kind=kind,
        discrete_classes=classes,
        hidden_size=8,
        head_units=8,
        recurrence_hparams={"units": 8},
        **sizes,
    )
    assert model.latent.size == size  # section 4: every paper variant feeds γ 120 numbers
    with torch.no_grad():
        _, state = model.step(torch.randn(5, X))
    one_hot = state.z[:, model.latent.gaussian :].reshape(5, groups, classes) if groups else None
    if one_hot is not None:
        assert torch.equal(one_hot.sum(-1), torch.ones(5, groups))
        assert set(one_hot.unique().tolist()) <= {0.0, 1.0}


def test_an_independent_mixed_latent_s_log_prob_is_torch_s_normal_times_categorical():
    """G = 2 Gaussians (std = softplus(raw) + min_std) and D = 3 groups of C = 4 classes."""
    space = LatentSpace(2, 3, 4, "categorical", 1e-3)
    params = torch.randn(6, space.param_size, dtype=torch.float64)
    z = space.sample(params, torch.Generator().manual_seed(0))
    mean, raw, logits = params.split([2, 2, 12], -1)
    std = torch.nn.functional.softplus(raw) + 1e-3
    gaussian = torch.distributions.Normal(mean, std).log_prob(z[:, :2]).sum(-1)
    index = z[:, 2:].view(6, 3, 4).argmax(-1)
    categorical = torch.distributions.Categorical(logits=logits.view(6, 3, 4))
    expected = gaussian + categorical.log_prob(index).sum(-1)
    torch.testing.assert_close(space.log_prob(params, z), expected)


def test_bernoulli_is_the_two_class_categorical_with_logits_zero_and_a():
    space = LatentSpace(0, 3, 2, "bernoulli", 1e-3)
    a = torch.randn(7, 3)
    z = space.sample(a, torch.Generator().manual_seed(0))
    bit = z.view(7, 3, 2)[..., 1]
    expected = (
        bit * torch.nn.functional.logsigmoid(a) + (1 - bit) * torch.nn.functional.logsigmoid(-a)
    ).sum(-1)
    torch.testing.assert_close(space.log_prob(a, z), expected)


def test_bad_latent_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="bernoulli' needs discrete_classes=2"):
        small(latent="discrete", discrete_classes=3)
    with pytest.raises(ValueError, match="'gaussian' latent has no discrete part"):
        small(latent="gaussian", discrete_size=4)


def test_exp_concrete_density_matches_torch():
    logits = torch.randn(5, 3, 4)
    value = ExpRelaxedCategorical(torch.tensor(0.7), logits=logits).sample()
    expected = ExpRelaxedCategorical(torch.tensor(0.7), logits=logits).log_prob(value).sum(-1)
    torch.testing.assert_close(exp_concrete_log_prob(value, logits, 0.7), expected)


@pytest.mark.parametrize("kind", ["gaussian", "mixture"])
def test_action_density_integrates_to_one(kind):
    decoder = ActionDecoder(1, kind, 3, 1e-3)
    params = torch.randn(1, decoder.param_size)
    grid = torch.linspace(-25, 25, 20001).unsqueeze(-1)
    density = decoder.log_prob(params.expand(len(grid), -1), grid).exp()
    assert abs(float(torch.trapezoid(density, grid[:, 0])) - 1.0) < 1e-3


def test_relaxed_bound_reaches_every_parameter():
    torch.manual_seed(0)
    model = small(gaussian_size=3, discrete_size=2)
    x, y = data()
    estimate = model.bound(x, y, particles=2, detach_proposal_input=False, relaxed_temperature=0.5)
    estimate.log_marginal.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert not missing
    with pytest.raises(ValueError, match="relaxed bound is an IWAE bound"):
        model.bound(x, y, resample="ess", relaxed_temperature=0.5)


def test_parameters_split_into_theta_and_phi():
    model = small()
    theta, phi = model.theta_parameters(), model.phi_parameters()
    assert len(theta) + len(phi) == len(list(model.parameters()))
    assert {id(p) for p in phi} == {id(p) for p in model.proposal.parameters()}


def test_save_load_round_trips(tmp_path):
    torch.manual_seed(0)
    model = small(
        recurrence="lstm",
        recurrence_hparams={"units": 8},
        decoder="mixture",
        gaussian_size=3,
        discrete_size=4,
        discrete_kind="categorical",
        discrete_classes=2,
    )
    flymimic.save(model, tmp_path / "vrnn")
    loaded = flymimic.load(tmp_path / "vrnn")
    assert type(loaded) is type(model) and loaded.config == model.config
    model.eval(), loaded.eval()  # the LSTM's dropout would draw from the RNG
    x, y = data()
    with torch.no_grad():
        a = model.bound(x, y, particles=3, generator=torch.Generator().manual_seed(1))
        b = loaded.bound(x, y, particles=3, generator=torch.Generator().manual_seed(1))
        sa, _ = model.sample(x, generator=torch.Generator().manual_seed(2))
        sb, _ = loaded.sample(x, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a.log_marginal, b.log_marginal) and torch.equal(sa, sb)


def test_feed_back_puts_the_executed_action_where_the_next_step_reads_it():
    # a step after feed_back(y_exec) is the step of a state whose last action was y_exec: the
    # same as teacher-forcing y_exec through propose with the same z
    torch.manual_seed(0)
    m = small(**sizes("mixed")).double()
    x = torch.randn(3, 2, X, dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    _, state = m.step(x[:, 0], generator=g)
    y_exec = torch.randn(3, Y, dtype=torch.float64)
    fed = m.feed_back(state, y_exec)
    assert torch.equal(fed.y, y_exec) and torch.equal(fed.z, state.z)
    forced = m.propose(x[:, 0], y_exec, m.initial_state(3, dtype=torch.float64), z=state.z)[0]
    a = m.step(x[:, 1], fed, generator=torch.Generator().manual_seed(2))
    b = m.step(x[:, 1], forced, generator=torch.Generator().manual_seed(2))
    torch.testing.assert_close(a[0], b[0])
    assert not torch.allclose(
        a[0], m.step(x[:, 1], state, generator=torch.Generator().manual_seed(2))[0]
    )
