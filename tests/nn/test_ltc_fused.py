"""The hand-derived backward of the fused LTC solver against autograd and finite differences."""

import pytest
import torch

from flymimic.nn import build
from flymimic.nn.ltc_fused import LTCRecurrence, SparseLTCRecurrence


def _inputs(n=4, batch=2, steps=3, seed=0):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, low=0.0, high=1.0):
        return (
            torch.rand(*shape, generator=g, dtype=torch.double) * (high - low) + low
        ).requires_grad_()

    return dict(
        num_s=r(steps, batch, n, low=-1, high=1),
        den_s=r(steps, batch, n, low=0.1, high=1),
        cm_t=r(steps, batch, n, low=1, high=4),
        v0=r(batch, n, low=-1, high=1),
        g=r(n, low=0.1, high=1),
        a=r(n, low=-0.2, high=0.2),
        w=r(n, n, low=0.0, high=1.0),
        we=r(n, n, low=-1.0, high=1.0),
        sigma=r(n, n, low=3, high=8),
        mu=r(n, n, low=0.3, high=0.8),
    )


def test_dense_recurrence_gradcheck():
    args = _inputs()
    assert torch.autograd.gradcheck(
        lambda *a: LTCRecurrence.apply(*a, 3, 1e-8), tuple(args.values()), eps=1e-6, atol=1e-6
    )


def test_sparse_recurrence_gradcheck():
    args = _inputs(n=5)
    src = torch.tensor([0, 1, 1, 3, 4, 2, 0])
    dst = torch.tensor([1, 1, 2, 0, 4, 3, 4])
    edge = [args.pop(k)[src, dst].detach().requires_grad_() for k in ("w", "we", "sigma", "mu")]
    inputs = (*args.values(), *edge)
    assert torch.autograd.gradcheck(
        lambda *a: SparseLTCRecurrence.apply(*a, src, dst, 2, 1e-8), inputs, eps=1e-6, atol=1e-6
    )


@pytest.mark.parametrize("name, hparams", [("ltc", {"units": 7}), ("ncp", {})])
def test_fused_solver_equals_autograd_solver(name, hparams):
    torch.manual_seed(0)
    model = build(name, 20, 3, **hparams).double()
    if name == "ncp":
        assert model.sparse_recurrent and model.sparse_sensory
    x = torch.randn(3, 6, 20, dtype=torch.double)
    ts = torch.rand(3, 6, dtype=torch.double) + 0.2
    results = {}
    for fused in (True, False):
        model.config.fused = fused
        model.zero_grad()
        y, h = model(x, timespans=ts)
        ((y**2).sum() + (h**3).sum()).backward()
        results[fused] = (y.detach(), {n: p.grad.clone() for n, p in model.named_parameters()})
    assert torch.allclose(results[True][0], results[False][0], atol=1e-12)
    for n, grad in results[True][1].items():
        assert torch.allclose(grad, results[False][1][n], atol=1e-10), n


def test_dense_synapse_sums_gradcheck_across_chunks():
    from flymimic.nn.ltc_fused import DenseSynapseSums

    g = torch.Generator().manual_seed(3)
    u = torch.randn(7, 4, generator=g, dtype=torch.double, requires_grad=True)
    w = torch.rand(4, 3, generator=g, dtype=torch.double, requires_grad=True)
    we = (torch.rand(4, 3, generator=g, dtype=torch.double) * 2 - 1).requires_grad_()
    sigma = (torch.rand(4, 3, generator=g, dtype=torch.double) * 5 + 3).requires_grad_()
    mu = (torch.rand(4, 3, generator=g, dtype=torch.double) * 0.5 + 0.3).requires_grad_()
    # chunk of 3 rows: 7 rows exercise full and partial blocks
    assert torch.autograd.gradcheck(
        lambda *a: DenseSynapseSums.apply(*a, 3), (u, w, we, sigma, mu), eps=1e-6, atol=1e-6
    )
