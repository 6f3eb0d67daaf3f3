"""The hand-derived backward of the fused CfC against autograd and finite differences."""

import pytest
import torch

from flymimic.nn import build


def _grads(model, x, ts):
    model.zero_grad()
    y, h = model(x, timespans=ts)
    ((y**2).sum() + (h**3).sum()).backward()
    return y.detach(), {n: p.grad.clone() for n, p in model.named_parameters()}


@pytest.mark.parametrize("mode", ["default", "no_gate", "pure"])
@pytest.mark.parametrize(
    "layers, activation",
    [(0, "lecun_tanh"), (1, "silu"), (2, "lecun_tanh"), (2, "gelu"), (3, "relu"), (1, "tanh")],
)
def test_fused_cfc_equals_autograd(mode, layers, activation):
    torch.manual_seed(0)
    model = build(
        "cfc",
        5,
        3,
        units=6,
        mode=mode,
        backbone_layers=layers,
        backbone_units=7,
        backbone_activation=activation,
        backbone_dropout=0.0,
    ).double()
    x = torch.randn(2, 6, 5, dtype=torch.double)
    ts = torch.rand(2, 6, dtype=torch.double) + 0.2
    model.config.fused = True
    y_f, g_f = _grads(model, x, ts)
    model.config.fused = False
    y_a, g_a = _grads(model, x, ts)
    assert torch.allclose(y_f, y_a, atol=1e-12)
    for n in g_a:
        assert torch.allclose(g_f[n], g_a[n], atol=1e-10), n


@pytest.mark.parametrize("mode", ["default", "pure"])
def test_fused_sparse_cfc_equals_autograd(mode):
    torch.manual_seed(1)
    model = build(
        "sparse_cfc",
        8,
        2,
        inter_neurons=5,
        command_neurons=4,
        sensory_fanout=2,
        inter_fanout=2,
        motor_fanin=2,
        mode=mode,
    ).double()
    x = torch.randn(3, 5, 8, dtype=torch.double)
    ts = torch.rand(3, 5, dtype=torch.double) + 0.2
    model.config.fused = True
    y_f, g_f = _grads(model, x, ts)
    model.config.fused = False
    y_a, g_a = _grads(model, x, ts)
    assert torch.allclose(y_f, y_a, atol=1e-12)
    for n in g_a:
        assert torch.allclose(g_f[n], g_a[n], atol=1e-10), n


def test_fused_cfc_gradcheck_with_dropout():
    """Dropout masks are drawn inside the node; reseeding makes each call draw the same ones."""
    torch.manual_seed(2)
    model = (
        build("cfc", 3, 2, units=4, backbone_layers=2, backbone_units=5, backbone_dropout=0.3)
        .double()
        .train()
    )
    x = torch.randn(2, 4, 3, dtype=torch.double, requires_grad=True)
    h0 = torch.randn(2, 4, dtype=torch.double, requires_grad=True)

    def run(x, h0):
        torch.manual_seed(123)
        return model(x, h0)[0]

    assert torch.autograd.gradcheck(run, (x, h0), eps=1e-6, atol=1e-6)
    torch.manual_seed(123)
    a = model(x, h0)[0]
    torch.manual_seed(124)
    b = model(x, h0)[0]
    assert not torch.allclose(a, b)  # dropout really drops
