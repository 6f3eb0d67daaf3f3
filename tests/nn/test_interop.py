"""Parity with the reference implementation: ncps.torch LTC and CfC, weights copied by from_ncps."""

import pytest
import torch

ncps_torch = pytest.importorskip("ncps.torch")
ncps_wirings = pytest.importorskip("ncps.wirings")

from flymimic.nn import from_ncps  # noqa: E402

TOL = 1e-5


def _compare(ref, input_size, steps=12, seed=0):
    torch.manual_seed(seed)
    ref.eval()
    model = from_ncps(ref).eval()
    x = torch.randn(1, steps, input_size)
    ts = torch.rand(1, steps) * 1.5 + 0.1
    with torch.no_grad():
        y_ref, h_ref = ref(x, timespans=ts)
        y, h = model(x, timespans=ts)
    assert y.shape == y_ref.shape
    assert torch.allclose(y, y_ref, atol=TOL, rtol=0), (y - y_ref).abs().max()
    h_ref = h_ref if isinstance(h_ref, tuple) else (h_ref,)
    h = h if isinstance(h, tuple) else (h,)
    for a, b in zip(h, h_ref, strict=True):
        assert torch.allclose(a, b, atol=TOL, rtol=0), (a - b).abs().max()
    return model


@pytest.mark.parametrize("constraints", [True, False])
def test_ltc_matches_ncps(constraints):
    torch.manual_seed(1)
    _compare(ncps_torch.LTC(5, 8, implicit_param_constraints=constraints), 5)


def test_ltc_with_fewer_motor_neurons_matches_ncps():
    torch.manual_seed(2)
    _compare(ncps_torch.LTC(6, ncps_wirings.FullyConnected(9, output_dim=3)), 6)


@pytest.mark.parametrize("mapping", ["affine", "linear"])
def test_ncp_wired_ltc_matches_ncps(mapping):
    torch.manual_seed(3)
    wiring = ncps_wirings.NCP(6, 5, 3, 3, 2, 3, 2, seed=7)
    ref = ncps_torch.LTC(10, wiring, input_mapping=mapping, output_mapping=mapping, ode_unfolds=4)
    model = _compare(ref, 10)
    assert model.name == "ncp"


def test_ltc_mixed_memory_matches_ncps():
    torch.manual_seed(4)
    _compare(ncps_torch.LTC(5, ncps_wirings.AutoNCP(12, 3), mixed_memory=True), 5)


@pytest.mark.parametrize("mode", ["default", "no_gate", "pure"])
@pytest.mark.parametrize("layers", [0, 1, 2])
def test_cfc_matches_ncps(mode, layers):
    torch.manual_seed(5)
    ref = ncps_torch.CfC(
        7, 11, mode=mode, backbone_units=13, backbone_layers=layers, activation="silu"
    )
    _compare(ref, 7)


@pytest.mark.parametrize("activation", ["lecun_tanh", "relu", "tanh", "gelu"])
def test_cfc_activations_and_projection_match_ncps(activation):
    torch.manual_seed(6)
    ref = ncps_torch.CfC(4, 9, proj_size=3, activation=activation, backbone_units=8)
    model = _compare(ref, 4)
    assert model.output_size == 3


def test_cfc_mixed_memory_matches_ncps():
    torch.manual_seed(7)
    _compare(ncps_torch.CfC(5, 6, mixed_memory=True, backbone_units=8), 5)


@pytest.mark.parametrize("mode", ["default", "no_gate", "pure"])
def test_sparse_cfc_matches_ncps(mode):
    torch.manual_seed(8)
    wiring = ncps_wirings.NCP(7, 5, 3, 4, 3, 4, 3, seed=11)
    model = _compare(ncps_torch.CfC(9, wiring, mode=mode), 9)
    assert model.name == "sparse_cfc"


def test_sparse_cfc_mixed_memory_matches_ncps():
    torch.manual_seed(9)
    _compare(ncps_torch.CfC(6, ncps_wirings.AutoNCP(10, 2), mixed_memory=True), 6)


def test_thesis_ncp_matches_ncps_with_the_thesis_wiring():
    torch.manual_seed(10)
    wiring = ncps_wirings.NCP(18, 12, 4, 6, 4, 4, 6, seed=22224)
    _compare(ncps_torch.LTC(128, wiring), 128, steps=5)


def test_per_sample_timespans_are_where_ncps_differs():
    """ncps broadcasts [B] timespans over the units for B > 1; we apply them per sample.

    With batch == units ncps runs without error but mixes samples; our batched result equals
    running each sample alone (which is also what ncps computes at batch 1)."""
    torch.manual_seed(11)
    ref = ncps_torch.CfC(3, 4, backbone_units=5).eval()
    model = from_ncps(ref).eval()
    x = torch.randn(4, 6, 3)
    ts = torch.rand(4, 6) + 0.2
    with torch.no_grad():
        y, _ = model(x, timespans=ts)
        per_sample = torch.cat([ref(x[i : i + 1], timespans=ts[i : i + 1])[0] for i in range(4)])
        y_ncps_batched, _ = ref(x, timespans=ts)
    assert torch.allclose(y, per_sample, atol=TOL)
    assert not torch.allclose(y_ncps_batched, per_sample, atol=1e-3)


def test_from_ncps_refuses_other_modules():
    with pytest.raises(TypeError, match="expected ncps.torch.LTC or ncps.torch.CfC"):
        from_ncps(torch.nn.LSTM(3, 4))
