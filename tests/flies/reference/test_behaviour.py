from __future__ import annotations

import copy
import itertools

import pytest
import torch

from flymimic.flies.reference.behaviour import BehaviourConfig, ReferenceFly, load_behaviour
from flymimic.flies.reference.forward import forward_log_likelihood
from flymimic.flies.reference.simulate import simulate


@pytest.fixture(scope="module")
def rec():
    return simulate(n_arenas=8, n_steps=120, seed=3)


def _brute_force(log_init, log_trans, log_emit, observed):
    T, K = log_emit.shape
    total = []
    for path in itertools.product(range(K), repeat=T):
        lp = log_init[path[0]] + log_emit[0, path[0]] * observed[0]
        for t in range(1, T):
            lp = lp + log_trans[t, path[t - 1], path[t]] + log_emit[t, path[t]] * observed[t]
        total.append(lp)
    return torch.logsumexp(torch.stack(total), dim=0)


@pytest.mark.slow
def test_forward_algorithm_equals_brute_force_enumeration(rec):
    fly = ReferenceFly("default")
    x = torch.as_tensor(rec.perception[0, 0, 40:45])
    y = torch.as_tensor(rec.action[0, 0, 40:45])
    log_init, log_trans = fly.log_transitions(x)
    log_emit = fly.log_emission(x, y)
    observed = torch.tensor([True, True, False, True, True])
    ll = forward_log_likelihood(log_init[0], log_trans, log_emit, observed)
    brute = _brute_force(log_init[0], log_trans, log_emit, observed.double())
    assert ll.item() == pytest.approx(brute.item(), rel=1e-10)
    # and the model method agrees with the generic recursion
    assert fly.log_likelihood(x, y, observed).item() == pytest.approx(ll.item(), rel=1e-12)


def test_forward_algorithm_random_chain_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    T, K = 4, 3
    log_init = torch.log_softmax(torch.randn(K, generator=g, dtype=torch.float64), -1)
    log_trans = torch.log_softmax(torch.randn(T, K, K, generator=g, dtype=torch.float64), -1)
    log_emit = torch.randn(T, K, generator=g, dtype=torch.float64)
    obs = torch.ones(T, dtype=torch.bool)
    assert forward_log_likelihood(log_init, log_trans, log_emit).item() == pytest.approx(
        _brute_force(log_init, log_trans, log_emit, obs.double()).item(), rel=1e-12
    )


def test_true_model_scores_its_samples_higher_than_perturbed_models(rec):
    x = torch.as_tensor(rec.perception)
    y = torch.as_tensor(rec.action)
    obs = torch.as_tensor(~rec.clipped)
    true = ReferenceFly("default").log_likelihood(x, y, obs).mean()
    for change in ("speed", "sigma", "transitions"):
        cfg = copy.deepcopy(load_behaviour("default"))
        if change == "speed":
            for m in cfg.modes:
                m.speed *= 1.3
        elif change == "sigma":
            for m in cfg.modes:
                m.sigma = [s * 1.5 for s in m.sigma]
        else:
            cfg.transitions = [[v + 2.0 for v in row] for row in cfg.transitions]
        other = ReferenceFly(cfg).log_likelihood(x, y, obs).mean()
        assert true > other, change


def test_reference_fly_tracks_show_the_described_behaviours():
    r = simulate(n_arenas=16, n_steps=400, seed=0)
    names = r.meta["mode_names"]
    occ = {n: float((r.mode == k).mean()) for k, n in enumerate(names)}
    assert occ["idle"] == max(occ.values())  # mostly idle
    assert all(v > 0.005 for v in occ.values())  # every behaviour occurs
    speed = abs(r.action[..., 1])
    assert (
        speed[r.mode == names.index("run")].mean() > 2 * speed[r.mode == names.index("walk")].mean()
    )
    wing = abs(r.state[:, :, 1:, 6])
    assert (
        wing[r.mode == names.index("threat")].mean()
        > 2 * wing[r.mode == names.index("idle")].mean()
    )
    assert r.clipped_fraction < 0.005


def test_simulation_is_reproducible_from_its_seed():
    a = simulate(n_arenas=2, n_steps=30, seed=9)
    b = simulate(n_arenas=2, n_steps=30, seed=9)
    c = simulate(n_arenas=2, n_steps=30, seed=10)
    assert (a.action == b.action).all() and not (a.action == c.action).all()


def test_config_refuses_unknown_keys_and_reads_yaml(tmp_path):
    d = load_behaviour("default").to_dict()
    d["speeed"] = 1
    with pytest.raises(ValueError, match="speeed"):
        BehaviourConfig.from_dict(d)
    import yaml

    good = load_behaviour("default").to_dict()
    good["modes"][1]["speed"] = 0.9
    p = tmp_path / "b.yaml"
    p.write_text(yaml.safe_dump(good))
    cfg = load_behaviour(p)
    assert cfg.modes[1].speed == 0.9
    bad = load_behaviour("default").to_dict()
    bad["modes"][0]["colour"] = "red"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match=r"b.yaml.*modes\[0\].*colour"):
        load_behaviour(p)
    with pytest.raises(ValueError, match="neither a preset"):
        load_behaviour("no-such-preset")
