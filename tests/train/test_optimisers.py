"""An objective with two optimisers (the shape of the VRNN's wake-sleep objective: θ and φ,
each minimising its own named term) through the trainer: one Adam each, each stepping only its
own parameters on the gradient of its own term, both states checkpointed and restored, and
exact resume."""

import json

import pytest
import torch
from safetensors.torch import load_file

from flymimic.train import checkpoints
from flymimic.train.data import make_loader
from flymimic.train.objectives import OBJECTIVES, Objective, masked_mean, run_model
from flymimic.train.trainer import (
    build_model,
    optimiser_groups,
    prepare_data,
    read_metrics,
    train,
    with_overrides,
)

# no dropout: the first step can then be recomputed here without replaying the RNG
NO_DROPOUT = (
    "model.hparams={units: 8, backbone_units: 8, backbone_layers: 1, backbone_dropout: 0.0}"
)


def is_theta(name):
    return name.startswith("readout.")


class TwoTerms(Objective):
    """θ (the readout) minimises ``fit``; φ (the cell) minimises ``sleep``, another target.

    There is deliberately no ``loss`` term (selection is by ``selection_term``), and the
    parameters are given as generators (the trainer must not spend them)."""

    name = "two_terms_test"
    selection_term = "fit"

    def optimisers(self, model):
        theta = (p for n, p in model.named_parameters() if is_theta(n))
        phi = (p for n, p in model.named_parameters() if not is_theta(n))
        return {"theta": (theta, "fit"), "phi": (phi, "sleep")}

    def __call__(self, model, batch):
        y = run_model(model, batch)
        return {
            "fit": masked_mean((y - batch["targets"]) ** 2, batch["mask"]),
            "sleep": masked_mean((y + 1.0) ** 2, batch["mask"]),
        }


@pytest.fixture
def two_terms(tiny_config):
    OBJECTIVES.add(TwoTerms.name, TwoTerms)

    def make(*overrides):
        return with_overrides(
            tiny_config(NO_DROPOUT, *overrides), objective={"name": TwoTerms.name}
        )

    yield make
    OBJECTIVES.remove(TwoTerms.name)


def named_params(model):
    theta = [(n, p) for n, p in model.named_parameters() if is_theta(n)]
    phi = [(n, p) for n, p in model.named_parameters() if not is_theta(n)]
    return {"theta": theta, "phi": phi}


def assert_same_tensors(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def clipped(grads, clip):
    if clip is None:
        return grads
    norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
    return [g * min(1.0, clip / (float(norm) + 1e-6)) for g in grads]


@pytest.mark.parametrize("clip", [None, 1e-3])
def test_each_optimiser_steps_only_its_parameters_on_its_own_term(two_terms, tmp_path, clip):
    config = two_terms(
        "train.steps=1", "train.lr=0.01", *([f"train.grad_clip={clip}"] if clip else [])
    )
    result = train(config, tmp_path / "run")
    assert result.step == 1
    last = tmp_path / "run" / "checkpoints" / "last"
    saved = load_file(str(last / "training_state" / "tensors.safetensors"))
    meta = json.loads((last / "training_state" / "state.json").read_text())
    assert set(meta["optimisers"]) == {"theta", "phi"}

    # the first step, recomputed: same seed, same model, same first batch
    prepared = prepare_data(config)
    torch.manual_seed(config.seed)
    model = build_model(config, prepared)
    initial = {n: p.detach().clone() for n, p in model.named_parameters()}
    batch = next(
        iter(
            make_loader(
                prepared.train_set, config.data.batch_size, shuffle=True, seed=config.seed, epoch=0
            )
        )
    )
    terms = TwoTerms()(model, batch)
    groups = named_params(model)
    grad = {}
    for name, term in (("theta", "fit"), ("phi", "sleep")):
        params = [p for _, p in groups[name]]
        own = torch.autograd.grad(terms[term], params, retain_graph=True)
        other = torch.autograd.grad(
            terms["sleep" if term == "fit" else "fit"], params, retain_graph=True
        )
        # the two terms pull differently, so the test can tell which one was used
        assert not all(torch.allclose(a, b, rtol=0.1) for a, b in zip(own, other, strict=True))
        grad[name] = clipped(list(own), clip)

    weights = load_file(str(last / "model.safetensors"))
    for name in ("theta", "phi"):
        assert len(meta["optimisers"][name]["param_groups"][0]["params"]) == len(groups[name])
        for i, ((pname, _), g) in enumerate(zip(groups[name], grad[name], strict=True)):
            # Adam after one step: m = (1 - b1) g, v = (1 - b2) g^2, w -= lr g / (|g| + eps)
            m = saved[f"optimiser/{name}/{i}/exp_avg"]
            assert torch.allclose(m, 0.1 * g, rtol=1e-4, atol=1e-9), (name, pname)
            v = saved[f"optimiser/{name}/{i}/exp_avg_sq"]
            assert torch.allclose(v, 0.001 * g**2, rtol=1e-4, atol=1e-12), (name, pname)
            expected = initial[pname] - 0.01 * g / (g.abs() + 1e-8)
            assert torch.allclose(weights[pname], expected, rtol=1e-5, atol=1e-6), (name, pname)
    # logged and selected by the selection term; every term is logged
    row = result.history[-1]
    assert row["train_loss"] == row["train_fit"] and "train_sleep" in row
    assert row["val_loss"] == row["val_fit"] and "val_sleep" in row


def test_both_optimiser_states_are_saved_and_restored(two_terms, tmp_path):
    config = two_terms("train.steps=3")
    train(config, tmp_path / "run")
    last = tmp_path / "run" / "checkpoints" / "last"
    saved = load_file(str(last / "training_state" / "tensors.safetensors"))
    prepared = prepare_data(config)
    model = build_model(config, prepared)
    groups = optimiser_groups(prepared.objective, model)
    assert {k: len(p) for k, (p, _) in groups.items()} == {"theta": 2, "phi": 5}
    for name, (params, _) in groups.items():
        for i in range(len(params)):
            for field in ("exp_avg", "exp_avg_sq", "step"):
                assert f"optimiser/{name}/{i}/{field}" in saved

    optimisers = {n: torch.optim.Adam(p, lr=1.0) for n, (p, _) in groups.items()}
    state = checkpoints.restore(last, model, optimisers)
    assert state["step"] == 3
    for name, optimiser in optimisers.items():
        restored = optimiser.state_dict()
        assert restored["param_groups"][0]["lr"] == config.train.lr  # the saved lr, not 1.0
        assert len(restored["state"]) == len(groups[name][0])
        for i, entry in restored["state"].items():
            for field in ("exp_avg", "exp_avg_sq"):
                assert torch.equal(entry[field], saved[f"optimiser/{name}/{i}/{field}"])
            assert float(entry["step"]) == 3
    with pytest.raises(ValueError, match="psi"):
        checkpoints.restore(
            last,
            model,
            {**optimisers, "psi": torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))])},
        )


def test_exact_resume_with_two_optimisers(two_terms, tmp_path):
    # step 5 is mid-epoch (a few steps per epoch), as in the one-optimiser resume test
    straight = train(two_terms("train.steps=10", "train.grad_clip=0.5"), tmp_path / "straight")
    half = train(two_terms("train.steps=5", "train.grad_clip=0.5"), tmp_path / "split")
    assert half.status == "step_budget" and half.step == 5
    resumed = train(
        two_terms("train.steps=10", "train.grad_clip=0.5"), tmp_path / "split", resume=True
    )
    assert straight.step == resumed.step == 10
    a, b = (tmp_path / r / "checkpoints" / "last" for r in ("straight", "split"))
    assert_same_tensors(
        load_file(str(a / "model.safetensors")), load_file(str(b / "model.safetensors"))
    )
    state_a = load_file(str(a / "training_state" / "tensors.safetensors"))
    state_b = load_file(str(b / "training_state" / "tensors.safetensors"))
    assert any(k.startswith("optimiser/phi/") for k in state_a)
    assert any(k.startswith("optimiser/theta/") for k in state_a)
    assert_same_tensors(state_a, state_b)
    full = [r for r in read_metrics(tmp_path / "straight" / "metrics.csv") if r["complete"]]
    split = [r for r in read_metrics(tmp_path / "split" / "metrics.csv") if r["complete"]]
    assert [(r["train_fit"], r["train_sleep"]) for r in full] == [
        (r["train_fit"], r["train_sleep"]) for r in split
    ]


def test_bad_optimiser_groups_are_refused_by_name(two_terms, tmp_path):
    config = two_terms()
    prepared = prepare_data(config)
    model = build_model(config, prepared)

    class Overlap(TwoTerms):
        def optimisers(self, model):
            return {
                "theta": (list(model.parameters()), "fit"),
                "phi": (list(model.readout.parameters()), "sleep"),
            }

    with pytest.raises(ValueError, match="'theta' and 'phi'"):
        optimiser_groups(Overlap(), model)

    class MissingTerm(TwoTerms):
        name = "missing_term_test"

        def optimisers(self, model):
            groups = super().optimisers(model)
            return {**groups, "phi": (groups["phi"][0], "wake")}

    OBJECTIVES.add(MissingTerm.name, MissingTerm)
    try:
        with pytest.raises(KeyError, match="'wake'.*fit, sleep"):
            train(
                with_overrides(config, objective={"name": MissingTerm.name}, train={"steps": 1}),
                tmp_path / "missing",
            )
    finally:
        OBJECTIVES.remove(MissingTerm.name)
