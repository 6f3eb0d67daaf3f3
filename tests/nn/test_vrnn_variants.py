"""VRNN-PI variants: the paper's proposal q(z | h, x), the conditional mixed latent
p(z_d) p(z_g | z_d), and the default (proposal ``action``, independent latent) unchanged."""

import itertools
import json
import math

import pytest
import torch

import flymimic
from flymimic.nn import build_policy
from flymimic.nn.vrnn import LatentSpace

X, Y = 4, 2
SMALL = {
    "hidden_size": 8,
    "head_units": 8,
    "recurrence_hparams": {"units": 8},
    "gaussian_size": 3,
    "discrete_size": 2,
}


def small(**hparams):
    return build_policy("vrnn", X, Y, **{**SMALL, **hparams})


def data(batch=2, steps=5, seed=1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, steps, X, generator=g), torch.randn(batch, steps, Y, generator=g)


def randomise_couplings(model, scale=1.0, seed=3):
    """Non-zero couplings (they start at zero), so that z_g really depends on z_d."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for coupling in (model.prior_coupling, model.proposal_coupling):
            coupling.weight.copy_(scale * torch.randn(coupling.weight.shape, generator=g))


def hand_log_weights(model, x, y, latents):
    """Σ_t log p(z_t|h_t) + log p(y_t|h_t,z_t) - log q(z_t|...) for given latents [B, K, T, Z]."""
    b, k, steps, _ = latents.shape
    state = model.initial_state(b * k)
    xs, ys = x.repeat_interleave(k, 0), y.repeat_interleave(k, 0)
    total = torch.zeros(b * k)
    for t in range(steps):
        z = latents[:, :, t].reshape(b * k, -1)
        state, terms = model.propose(xs[:, t], ys[:, t], state, z=z)
        total = total + terms["log_prior"] + terms["log_lik"] - terms["log_q"]
    return total.view(b, k)


# ----------------------------------------------------------------------------- default unchanged
# The default small model (seed 0) as the code before the proposal and coupling options gave it:
# bound(particles=3, generator seed 1) and the last sampled action (generator seed 2).
BEFORE = {
    "never": ([-15.65298843383789, -13.823463439941406], [-22.597671508789062, -26.81974983215332]),
    "ess": ([-16.082069396972656, -13.836578369140625], [-21.512645721435547, -24.51603126525879]),
    "sample": [-0.7699107527732849, 0.3929976224899292, -1.8340057134628296, -0.08952615410089493],
}


def default_numbers(model):
    g = torch.Generator().manual_seed(1)
    x, y = torch.randn(2, 5, X, generator=g), torch.randn(2, 5, Y, generator=g)
    out = {}
    with torch.no_grad():
        for resample in ("never", "ess"):
            e = model.bound(
                x, y, particles=3, resample=resample, generator=torch.Generator().manual_seed(1)
            )
            out[resample] = (e.log_marginal.tolist(), e.wake_phi.tolist())
        s, _ = model.sample(x, generator=torch.Generator().manual_seed(2))
    out["sample"] = s[:, -1].flatten().tolist()
    return out


def assert_numbers_equal(got, expected):
    for key in ("never", "ess"):
        for a, b in zip(got[key], expected[key], strict=True):
            torch.testing.assert_close(torch.tensor(a), torch.tensor(b), rtol=1e-6, atol=1e-5)
    torch.testing.assert_close(
        torch.tensor(got["sample"]), torch.tensor(expected["sample"]), rtol=1e-6, atol=1e-5
    )


def test_the_default_model_gives_the_numbers_it_gave_before_the_options():
    torch.manual_seed(0)
    model = small()
    assert model.config.proposal == "action" and model.config.latent_coupling == "independent"
    assert model.prior_coupling is None and model.proposal_coupling is None
    assert_numbers_equal(default_numbers(model), BEFORE)


def test_a_checkpoint_saved_without_the_new_fields_loads_as_the_default(tmp_path):
    torch.manual_seed(0)
    flymimic.save(small(), tmp_path / "vrnn")
    config_file = tmp_path / "vrnn" / "config.json"
    saved = json.loads(config_file.read_text())
    fields = next(d for d in _dicts(saved) if "latent_coupling" in d)
    del fields["proposal"], fields["latent_coupling"]  # as an older checkpoint wrote it
    config_file.write_text(json.dumps(saved))
    loaded = flymimic.load(tmp_path / "vrnn")
    assert loaded.config.proposal == "action"
    assert loaded.config.latent_coupling == "independent"
    assert_numbers_equal(default_numbers(loaded), BEFORE)


def _dicts(tree):
    if isinstance(tree, dict):
        yield tree
        for v in tree.values():
            yield from _dicts(v)


# ----------------------------------------------------------------------------- paper proposal
def test_the_paper_proposal_does_not_read_the_action():
    torch.manual_seed(0)
    paper, ours = small(proposal="paper"), small()
    assert paper.proposal[0].in_features == 8 + X  # [h_t, x_t]
    assert ours.proposal[0].in_features == 8 + X + Y  # [h_t, x_t, y_t]
    x, y = data(batch=4, steps=1)
    y_other = y + 3.0
    z = paper.latent.sample(torch.zeros(4, paper.latent.param_size), torch.Generator())
    for model, reads_y in ((paper, False), (ours, True)):
        state = model.initial_state(4)
        with torch.no_grad():
            a = model.propose(x[:, 0], y[:, 0], state, z=z)[1]
            b = model.propose(x[:, 0], y_other[:, 0], state, z=z)[1]
        assert torch.equal(a["log_q"], b["log_q"]) is not reads_y
        assert torch.equal(a["log_prior"], b["log_prior"])  # the prior never reads y_t
        assert not torch.equal(a["log_lik"], b["log_lik"])  # the decoder scores y_t


def test_the_paper_proposal_gives_the_elbo_with_one_particle_and_the_iwae_bound_with_k():
    torch.manual_seed(0)
    model = small(proposal="paper", decoder="mixture", mixture_components=2)
    x, y = data()
    with torch.no_grad():
        for particles, resample in ((1, "never"), (1, "ess"), (5, "never")):
            estimate = model.bound(
                x,
                y,
                particles=particles,
                resample=resample,
                return_latents=True,
                generator=torch.Generator().manual_seed(5),
            )
            log_w = hand_log_weights(model, x, y, estimate.latents)
            expected = log_w.logsumexp(-1) - math.log(particles)
            torch.testing.assert_close(estimate.log_marginal, expected, rtol=1e-5, atol=1e-4)


def exact_log_marginal(model, x, y):
    """log p(y | x) by summing over every latent path (one 3-class variable per step)."""
    steps = x.shape[1]
    paths = torch.tensor(list(itertools.product(range(3), repeat=steps)))
    n = len(paths)
    state, total = model.initial_state(n), torch.zeros(n)
    for t in range(steps):
        z = torch.nn.functional.one_hot(paths[:, t], 3).float()
        state, terms = model.propose(x[:, t].expand(n, -1), y[:, t].expand(n, -1), state, z=z)
        total = total + terms["log_prior"] + terms["log_lik"]
    return float(total.logsumexp(0))


@pytest.mark.parametrize("resample", ["never", "ess"])
def test_paper_proposal_estimates_of_p_are_unbiased(resample):
    """E[Ẑ] = p(y) (exact by enumeration over 27 latent paths) for IS and SMC with the paper's
    proposal: the mean of Ẑ / p over 1000 runs is 1 within 4 standard errors."""
    torch.manual_seed(0)
    model = small(
        proposal="paper",
        latent="discrete",
        gaussian_size=None,
        discrete_size=1,
        discrete_classes=3,
        discrete_kind="categorical",
    )
    with torch.no_grad():
        model.proposal[-1].weight.mul_(4)  # a poor proposal: a wide gap to log p(y)
        model.decoder[-1].weight.mul_(3)
    x, y = data(batch=1, steps=3)
    reps = 1000
    with torch.no_grad():
        exact = exact_log_marginal(model, x, y)
        estimate = model.bound(
            x.expand(reps, -1, -1),
            y.expand(reps, -1, -1),
            particles=4,
            resample=resample,
            generator=torch.Generator().manual_seed(11),
        )
    ratio = (estimate.log_marginal - exact).exp()
    assert abs(float(ratio.mean()) - 1.0) < 4 * float(ratio.std()) / math.sqrt(reps)


# ----------------------------------------------------------------------------- conditional latent
def conditional_space():
    """One Gaussian dimension given two binary variables (4 discrete configurations)."""
    space = LatentSpace(1, 2, 2, "bernoulli", 1e-3, conditional=True)
    coupling = space.new_coupling()
    with torch.no_grad():
        coupling.weight.copy_(torch.tensor([[2.0, -1.0, 0.5, 3.0], [0.3, -0.7, 1.1, 0.0]]))
    params = torch.tensor([[0.4, -0.2, 0.8, -1.3]])  # [mean | raw std | logit a1, a2]
    return space, coupling, params


def configurations():
    """The 4 one-hot codes of two binary variables, [4, 4]."""
    bits = torch.tensor(list(itertools.product(range(2), repeat=2)))
    return torch.nn.functional.one_hot(bits, 2).float().flatten(-2)


def test_the_conditional_latent_density_is_normalised_over_both_parts():
    """Σ over the 4 discrete configurations of ∫ p(z_g, z_d) dz_g = 1, and each configuration's
    integral is its categorical mass: the Gaussian given z_d is itself normalised."""
    space, coupling, params = conditional_space()
    grid = torch.linspace(-40, 40, 40001)
    masses, means = [], []
    with torch.no_grad():
        for code in configurations():
            z = torch.cat([grid.unsqueeze(-1), code.expand(len(grid), -1)], -1)
            density = space.log_prob(params.expand(len(grid), -1), z, coupling).exp()
            masses.append(float(torch.trapezoid(density, grid)))
            means.append(float(torch.trapezoid(density * grid, grid)) / masses[-1])
    logits = space._logits(params)[0]
    expected = [
        float(logits.log_softmax(-1)[0, i].exp() * logits.log_softmax(-1)[1, j].exp())
        for i, j in itertools.product(range(2), repeat=2)
    ]
    assert abs(sum(masses) - 1.0) < 1e-4
    for got, want in zip(masses, expected, strict=True):
        assert abs(got - want) < 1e-4
    assert max(means) - min(means) > 1.0  # z_g's mean does move with z_d


def test_conditional_samples_follow_the_conditional_density():
    """20,000 draws: each configuration's frequency and its z_g mean and std agree with the
    density's (4 standard errors)."""
    space, coupling, params = conditional_space()
    n = 20000
    with torch.no_grad():
        z = space.sample(params.expand(n, -1), torch.Generator().manual_seed(0), coupling)
    logits = space._logits(params)[0].log_softmax(-1).exp()
    for code in configurations():
        rows = (z[:, 1:] == code).all(-1)
        i, j = int(code[1]), int(code[3])
        p = float(logits[0, i] * logits[1, j])
        assert abs(float(rows.float().mean()) - p) < 4 * math.sqrt(p * (1 - p) / n)
        with torch.no_grad():
            mean, std = space._gaussian(params, code.unsqueeze(0), coupling)
        got = z[rows, 0]
        m = int(rows.sum())
        assert abs(float(got.mean()) - float(mean)) < 4 * float(std) / math.sqrt(m)
        assert abs(float(got.std()) / float(std) - 1.0) < 4 / math.sqrt(2 * m)


def test_a_conditional_latent_starts_as_the_independent_product():
    """The couplings start at zero and are built last: the same seed gives the same weights and
    the same estimates as the independent latent, until the couplings move."""
    torch.manual_seed(0)
    independent = small()
    torch.manual_seed(0)
    conditional = small(latent_coupling="conditional")
    x, y = data()
    kwargs = {"particles": 3, "resample": "ess"}
    with torch.no_grad():
        a = independent.bound(x, y, generator=torch.Generator().manual_seed(1), **kwargs)
        b = conditional.bound(x, y, generator=torch.Generator().manual_seed(1), **kwargs)
        randomise_couplings(conditional)
        c = conditional.bound(x, y, generator=torch.Generator().manual_seed(1), **kwargs)
    torch.testing.assert_close(a.log_marginal, b.log_marginal)
    assert not torch.allclose(a.log_marginal, c.log_marginal)


def test_conditional_bounds_are_the_log_mean_of_the_hand_built_weights():
    torch.manual_seed(0)
    model = small(latent_coupling="conditional", proposal="paper")
    randomise_couplings(model)
    x, y = data()
    with torch.no_grad():
        estimate = model.bound(
            x, y, particles=4, return_latents=True, generator=torch.Generator().manual_seed(2)
        )
        log_w = hand_log_weights(model, x, y, estimate.latents)
    torch.testing.assert_close(
        estimate.log_marginal, log_w.logsumexp(-1) - math.log(4), rtol=1e-5, atol=1e-4
    )


def test_the_couplings_split_into_theta_and_phi_and_the_relaxed_bound_reaches_them():
    torch.manual_seed(0)
    model = small(latent_coupling="conditional")
    theta = {id(p) for p in model.theta_parameters()}
    phi = {id(p) for p in model.phi_parameters()}
    assert id(model.prior_coupling.weight) in theta
    assert id(model.proposal_coupling.weight) in phi
    assert len(theta) + len(phi) == len(list(model.parameters()))
    x, y = data()
    estimate = model.bound(x, y, particles=2, detach_proposal_input=False, relaxed_temperature=0.5)
    estimate.log_marginal.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert not missing


def test_conditional_coupling_options_are_refused_by_name():
    with pytest.raises(ValueError, match="latent_coupling 'conditional' needs a Gaussian"):
        small(latent="discrete", gaussian_size=None, latent_coupling="conditional")
    with pytest.raises(TypeError, match="latent_coupling: expected one of"):
        small(latent_coupling="joint")
    with pytest.raises(TypeError, match="proposal: expected one of"):
        small(proposal="posterior")


def test_a_conditional_latent_has_no_gaussian_parameters_before_its_discrete_draw():
    """Code that reads (mean, std, logits) at once (the step-graph exporter) is refused, not
    given the independent product's numbers."""
    space, _, params = conditional_space()
    with pytest.raises(ValueError, match="no Gaussian parameters before its discrete draw"):
        space._split(params)


def test_the_variants_round_trip_through_a_checkpoint(tmp_path):
    torch.manual_seed(0)
    model = small(proposal="paper", latent_coupling="conditional")
    randomise_couplings(model)
    flymimic.save(model, tmp_path / "vrnn")
    loaded = flymimic.load(tmp_path / "vrnn")
    assert loaded.config == model.config
    x, y = data()
    with torch.no_grad():
        a = model.bound(x, y, particles=3, generator=torch.Generator().manual_seed(1))
        b = loaded.bound(x, y, particles=3, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a.log_marginal, b.log_marginal)
